//! The simulated RGB-D head camera: renders the plate with its ArUco markers and the dough through
//! a pinhole camera, with lighting variation and noise, and knows the exact ground truth.
//!
//! Data flow: the dough plant (or a test) describes a [`Scene`] (plate, doughs, occluders,
//! lighting), picks a [`Camera`] (intrinsics and pose, by default the head camera of
//! `hw_config::plate::CameraConfig`) and calls [`render`] into caller-owned buffers, typically the
//! `rgb` and `depth_mm` arrays of a loaned `ipc_schema::RgbdFrame`, so a frame goes to perception
//! without a copy. [`write_rgb_png`] / [`write_depth_png`] store a frame as 8-bit RGB and 16-bit
//! millimetre depth PNGs, the formats `rodyman perceive` reads.
//!
//! The renderer is a ray caster (one ray per sub-sample, `supersample^2` per pixel, so edges carry
//! partial coverage the way a real sensor integrates them). Surfaces: the plate and table at z = 0,
//! dough as a slab of a [`DoughShape`] (vertical walls, flat top), a ball resting on the plate, or a
//! height field (the SPH plant's surface), and axis-aligned boxes as occluders (a hand, a tool).
//! Marker bit patterns are the real `DICT_4X4_50` codes, taken from OpenCV's dictionary at
//! construction so they cannot drift from what the detector expects.

use hw_config::dough::{DoughShape, ScalarGrid};
use hw_config::plate::{CameraConfig, PlateConfig};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::Path;

/// Errors of the renderer.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A caller buffer is smaller than the image.
    #[error("{what} buffer holds {got} elements, the {width}x{height} image needs {need}")]
    BufferTooSmall {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        got: usize,
        /// Required length.
        need: usize,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
    },
    /// Camera intrinsics or pose that cannot form an image.
    #[error("bad camera: {0}")]
    BadCamera(String),
    /// The plate names a dictionary or marker id the renderer cannot draw.
    #[error("bad plate markers: {0}")]
    BadMarkers(String),
    /// OpenCV failed to produce a marker pattern.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    /// Writing a PNG failed.
    #[error("writing {path}: {msg}")]
    Png {
        /// File.
        path: String,
        /// What went wrong.
        msg: String,
    },
}

/// A pinhole camera without distortion, OpenCV axes (x right, y down, z along the optical axis).
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// fx, fy, cx, cy in pixels (pixel centres at integer coordinates).
    pub intrinsics: [f64; 4],
    /// Columns: the camera's x, y, z axes expressed in the plate frame D.
    pub rotation: Matrix3<f64>,
    /// Optical centre in D, metres.
    pub position: Vector3<f64>,
}

impl Camera {
    /// The head camera as configured.
    pub fn from_config(c: &CameraConfig) -> Result<Camera, RenderError> {
        Camera::look_at(
            c.width as usize,
            c.height as usize,
            c.intrinsics,
            c.position_in_plate,
            c.look_at_in_plate,
        )
    }

    /// A camera at `position` whose optical axis goes through `target`; the image's up direction
    /// is the projection of +z of D (or +y of D when looking straight down), so the plate's far
    /// edge is at the top of the image.
    pub fn look_at(
        width: usize,
        height: usize,
        intrinsics: [f64; 4],
        position: [f64; 3],
        target: [f64; 3],
    ) -> Result<Camera, RenderError> {
        if width == 0 || height == 0 {
            return Err(RenderError::BadCamera(format!(
                "image size {width}x{height}"
            )));
        }
        if !intrinsics.iter().all(|v| v.is_finite()) || intrinsics[0] <= 0.0 || intrinsics[1] <= 0.0
        {
            return Err(RenderError::BadCamera(format!(
                "intrinsics {intrinsics:?} (fx, fy must be positive)"
            )));
        }
        let p = Vector3::from(position);
        let f = Vector3::from(target) - p;
        if f.norm().is_nan() || f.norm() <= 1e-9 {
            return Err(RenderError::BadCamera(
                "position and look-at point coincide".into(),
            ));
        }
        let z = f.normalize();
        let mut x = z.cross(&Vector3::z());
        if x.norm() < 1e-6 {
            x = z.cross(&Vector3::y());
        }
        let x = x.normalize();
        let y = z.cross(&x);
        Ok(Camera {
            width,
            height,
            intrinsics,
            rotation: Matrix3::from_columns(&[x, y, z]),
            position: p,
        })
    }

    /// Pixel coordinates of point `p` of D, or `None` behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        let c = self.rotation.transpose() * (Vector3::from(p) - self.position);
        if c.z <= 1e-9 {
            return None;
        }
        let [fx, fy, cx, cy] = self.intrinsics;
        Some([fx * c.x / c.z + cx, fy * c.y / c.z + cy])
    }

    /// Direction in D of the ray through pixel coordinates (u, v), scaled so that its component
    /// along the optical axis is 1 (the ray parameter is then the depth along that axis).
    fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let [fx, fy, cx, cy] = self.intrinsics;
        self.rotation * Vector3::new((u - cx) / fx, (v - cy) / fy, 1.0)
    }
}

/// One piece of dough in the scene.
#[derive(Debug, Clone, PartialEq)]
pub enum Dough {
    /// A sheet: the star polygon of the state, extruded to its thickness.
    Slab(DoughShape),
    /// The initial ball resting on the plate.
    Ball {
        /// Contact point on the plate, D.
        center: [f64; 2],
        /// Radius, metres.
        radius: f64,
    },
    /// A surface given as heights (metres) over the plate, e.g. from SPH particles; dough is where
    /// the bilinearly interpolated height reaches `min_height`.
    HeightField {
        /// Heights.
        heights: ScalarGrid,
        /// Height below which the plate shows through.
        min_height: f64,
    },
}

impl Dough {
    /// The state this dough is, with `n` radii: exact for a slab and a ball; for a height field the
    /// outline where the height crosses `min_height`, thickness = volume / area.
    pub fn ground_truth(&self, n: usize) -> Result<DoughShape, hw_config::dough::DoughError> {
        match self {
            Dough::Slab(s) => Ok(s.clone()),
            Dough::Ball { center, radius } => {
                Ok(DoughShape::disk(*center, *radius, n, 2.0 * radius))
            }
            Dough::HeightField {
                heights,
                min_height,
            } => {
                // Occupancy h / (2 h_min): its bilinear 0.5 crossing is where the bilinear height
                // crosses h_min, the same boundary the renderer draws.
                let mut occ = heights.clone();
                for v in occ.data.iter_mut() {
                    *v = (*v as f64 / (2.0 * min_height)) as f32;
                }
                let mut s = DoughShape::from_grid(&occ, n, 0.0)?;
                let volume: f64 = heights
                    .data
                    .iter()
                    .map(|&h| (h as f64).max(0.0))
                    .sum::<f64>()
                    * heights.cell
                    * heights.cell;
                let a = s.area();
                s.thickness = if a > 0.0 { volume / a } else { 0.0 };
                Ok(s)
            }
        }
    }
}

/// An axis-aligned box in D standing in for whatever covers part of the plate.
#[derive(Debug, Clone, PartialEq)]
pub struct Occluder {
    /// Lower corner (x, y, z), metres.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
    /// Colour, 8-bit RGB.
    pub rgb: [u8; 3],
}

/// Light and sensor response.
#[derive(Debug, Clone, PartialEq)]
pub struct Lighting {
    /// Overall gain (1 keeps albedo; a real camera exposes white at about 0.85).
    pub exposure: f64,
    /// Ambient share of the light, 0..1.
    pub ambient: f64,
    /// Direction toward the light, D (normalised internally).
    pub light_dir: [f64; 3],
    /// Relative gain change per metre along x and y of D (uneven illumination).
    pub gradient: [f64; 2],
    /// Darkening at the image corners, relative (0 = none).
    pub vignetting: f64,
    /// Pixel noise, standard deviation in 8-bit units.
    pub noise: f64,
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting {
            exposure: 0.88,
            ambient: 0.35,
            light_dir: [0.2, -0.3, 1.0],
            gradient: [0.0, 0.0],
            vignetting: 0.0,
            noise: 2.0,
        }
    }
}

/// Everything in front of the camera.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Plate geometry and colours.
    pub plate: PlateConfig,
    /// Dough pieces (usually one).
    pub doughs: Vec<Dough>,
    /// Boxes covering parts of the view.
    pub occluders: Vec<Occluder>,
    /// Lighting.
    pub lighting: Lighting,
    /// Colour of the table around the plate.
    pub table_rgb: [u8; 3],
    /// Depth noise, standard deviation in metres.
    pub depth_noise: f64,
    /// 6x6 cells (border + 4x4 bits) per marker of `plate.markers`, row 0 toward +y; true = white.
    marker_cells: Vec<[bool; 36]>,
}

impl Scene {
    /// A scene of `plate` with no dough, default lighting and no depth noise. Reads the marker
    /// patterns from OpenCV's predefined dictionary named in the plate config.
    pub fn new(plate: PlateConfig) -> Result<Scene, RenderError> {
        use opencv::aruco::PREDEFINED_DICTIONARY_NAME as D;
        use opencv::prelude::*;
        let (dict_name, bits) = match plate.marker_dictionary.as_str() {
            "DICT_4X4_50" => (D::DICT_4X4_50, 4),
            "DICT_4X4_100" => (D::DICT_4X4_100, 4),
            "DICT_4X4_250" => (D::DICT_4X4_250, 4),
            "DICT_4X4_1000" => (D::DICT_4X4_1000, 4),
            other => {
                return Err(RenderError::BadMarkers(format!(
                    "dictionary `{other}` is not one the renderer draws (DICT_4X4_*)"
                )))
            }
        };
        let dict = opencv::aruco::get_predefined_dictionary(dict_name)?;
        let n_codes = dict.bytes_list().rows();
        let side = bits + 2;
        let mut marker_cells = Vec::with_capacity(plate.markers.len());
        for m in &plate.markers {
            if m.id as i32 >= n_codes {
                return Err(RenderError::BadMarkers(format!(
                    "marker id {} is not in {} ({} codes)",
                    m.id, plate.marker_dictionary, n_codes
                )));
            }
            let mut img = opencv::core::Mat::default();
            opencv::aruco::draw_marker(&dict, m.id as i32, side, &mut img, 1)?;
            let mut cells = [false; 36];
            for r in 0..side {
                for c in 0..side {
                    cells[(r * side + c) as usize] = *img.at_2d::<u8>(r, c)? > 127;
                }
            }
            marker_cells.push(cells);
        }
        Ok(Scene {
            plate,
            doughs: Vec::new(),
            occluders: Vec::new(),
            lighting: Lighting::default(),
            table_rgb: [92, 74, 62],
            depth_noise: 0.0,
            marker_cells,
        })
    }

    /// Adds a dough piece.
    pub fn with_dough(mut self, d: Dough) -> Scene {
        self.doughs.push(d);
        self
    }

    /// Albedo of the plate/table surface at `(x, y)` of D.
    fn ground_albedo(&self, x: f64, y: f64) -> [f64; 3] {
        let p = &self.plate;
        let s = p.marker_size;
        for (m, cells) in p.markers.iter().zip(&self.marker_cells) {
            let gx = (x - (m.center[0] - 0.5 * s)) / s;
            let gy = ((m.center[1] + 0.5 * s) - y) / s;
            if (0.0..1.0).contains(&gx) && (0.0..1.0).contains(&gy) {
                let c = (gx * 6.0) as usize;
                let r = (gy * 6.0) as usize;
                // Printed black is not perfectly black.
                return if cells[r * 6 + c] {
                    rgbf(p.plate_rgb)
                } else {
                    [18.0, 18.0, 20.0]
                };
            }
        }
        if x.abs() <= 0.5 * p.width && y.abs() <= 0.5 * p.height {
            rgbf(p.plate_rgb)
        } else {
            rgbf(self.table_rgb)
        }
    }
}

fn rgbf(c: [u8; 3]) -> [f64; 3] {
    [c[0] as f64, c[1] as f64, c[2] as f64]
}

/// How to render.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Sub-samples per pixel along each axis (1 = one ray per pixel).
    pub supersample: usize,
    /// Seed of the pixel and depth noise.
    pub seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            supersample: 2,
            seed: 1,
        }
    }
}

/// A ray hit: ray parameter (depth along the optical axis), albedo and surface normal.
struct Hit {
    t: f64,
    albedo: [f64; 3],
    normal: Vector3<f64>,
}

/// A rendered RGB-D image in buffers of its own.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdImage {
    /// Row-major RGB, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis, millimetres (0 = no surface), `width * height`.
    pub depth_mm: Vec<u16>,
}

/// [`render`] into new buffers of the camera's size (tests, tools; the simulated camera
/// renders into loaned shared memory instead).
pub fn render_owned(
    scene: &Scene,
    camera: &Camera,
    opts: &RenderOptions,
) -> Result<RgbdImage, RenderError> {
    let n = camera.width * camera.height;
    let mut img = RgbdImage {
        rgb: vec![0; n * 3],
        depth_mm: vec![0; n],
    };
    render(scene, camera, opts, &mut img.rgb, Some(&mut img.depth_mm))?;
    Ok(img)
}

/// Renders `scene` through `camera` into `rgb` (row-major RGB, `width * height * 3` bytes) and,
/// when given, `depth_mm` (depth along the optical axis in millimetres, 0 = no surface).
pub fn render(
    scene: &Scene,
    camera: &Camera,
    opts: &RenderOptions,
    rgb: &mut [u8],
    depth_mm: Option<&mut [u16]>,
) -> Result<(), RenderError> {
    let (w, h) = (camera.width, camera.height);
    let need = w * h * 3;
    if rgb.len() < need {
        return Err(RenderError::BufferTooSmall {
            what: "rgb",
            got: rgb.len(),
            need,
            width: w,
            height: h,
        });
    }
    let rgb = &mut rgb[..need];
    let ctx = Ctx::new(scene, camera, opts);
    match depth_mm {
        Some(d) => {
            if d.len() < w * h {
                return Err(RenderError::BufferTooSmall {
                    what: "depth",
                    got: d.len(),
                    need: w * h,
                    width: w,
                    height: h,
                });
            }
            rgb.par_chunks_mut(w * 3)
                .zip(d[..w * h].par_chunks_mut(w))
                .enumerate()
                .for_each(|(v, (row, drow))| ctx.row(v, row, Some(drow)));
        }
        None => rgb
            .par_chunks_mut(w * 3)
            .enumerate()
            .for_each(|(v, row)| ctx.row(v, row, None)),
    }
    Ok(())
}

/// Per-frame constants shared by the row workers.
struct Ctx<'a> {
    scene: &'a Scene,
    cam: &'a Camera,
    s: usize,
    seed: u64,
    light: Vector3<f64>,
    /// Per dough: (inner, outer) bounding radius around the centre of a slab for quick rejection;
    /// (largest height, 0) of a height field.
    bounds: Vec<(f64, f64)>,
}

impl<'a> Ctx<'a> {
    fn new(scene: &'a Scene, cam: &'a Camera, opts: &RenderOptions) -> Self {
        let l = Vector3::from(scene.lighting.light_dir);
        let light = if l.norm() > 0.0 {
            l.normalize()
        } else {
            Vector3::z()
        };
        let bounds = scene
            .doughs
            .iter()
            .map(|d| match d {
                Dough::Slab(s) => (
                    s.radii.iter().cloned().fold(f64::INFINITY, f64::min),
                    s.radii.iter().cloned().fold(0.0, f64::max),
                ),
                Dough::HeightField { heights, .. } => (
                    heights.data.iter().cloned().fold(0.0f32, f32::max) as f64,
                    0.0,
                ),
                Dough::Ball { .. } => (0.0, 0.0),
            })
            .collect();
        Ctx {
            scene,
            cam,
            s: opts.supersample.max(1),
            seed: opts.seed,
            light,
            bounds,
        }
    }

    fn row(&self, v: usize, row: &mut [u8], mut depth: Option<&mut [u16]>) {
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.seed ^ (v as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let o = self.cam.position;
        let s = self.s;
        let lt = &self.scene.lighting;
        let (w, h) = (self.cam.width as f64, self.cam.height as f64);
        let rmax2 = 0.25 * (w * w + h * h);
        for u in 0..self.cam.width {
            let mut acc = [0.0f64; 3];
            for sj in 0..s {
                for si in 0..s {
                    let du = (si as f64 + 0.5) / s as f64 - 0.5;
                    let dv = (sj as f64 + 0.5) / s as f64 - 0.5;
                    let d = self.cam.ray(u as f64 + du, v as f64 + dv);
                    let c = self.shade(o, d);
                    for k in 0..3 {
                        acc[k] += c[k];
                    }
                }
            }
            let n = (s * s) as f64;
            let (x, y) = (u as f64 - 0.5 * w, v as f64 - 0.5 * h);
            let vig = 1.0 - lt.vignetting * (x * x + y * y) / rmax2;
            for k in 0..3 {
                let val = acc[k] / n * vig + lt.noise * gauss(&mut rng);
                row[u * 3 + k] = val.round().clamp(0.0, 255.0) as u8;
            }
            if let Some(drow) = depth.as_deref_mut() {
                let d = self.cam.ray(u as f64, v as f64);
                drow[u] = match self.hit(o, d) {
                    Some(hit) => {
                        let z = hit.t + self.scene.depth_noise * gauss(&mut rng);
                        (z * 1000.0).round().clamp(0.0, u16::MAX as f64) as u16
                    }
                    None => 0,
                };
            }
        }
    }

    /// Colour seen along the ray (before vignetting and noise).
    fn shade(&self, o: Vector3<f64>, d: Vector3<f64>) -> [f64; 3] {
        let Some(hit) = self.hit(o, d) else {
            return [0.0; 3];
        };
        let lt = &self.scene.lighting;
        let p = o + d * hit.t;
        let lambert = hit.normal.dot(&self.light).max(0.0);
        let gain = lt.exposure
            * (lt.ambient + (1.0 - lt.ambient) * lambert)
            * (1.0 + lt.gradient[0] * p.x + lt.gradient[1] * p.y).max(0.0);
        [
            hit.albedo[0] * gain,
            hit.albedo[1] * gain,
            hit.albedo[2] * gain,
        ]
    }

    /// Nearest surface along the ray.
    fn hit(&self, o: Vector3<f64>, d: Vector3<f64>) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut consider = |h: Option<Hit>| {
            if let Some(h) = h {
                if h.t > 0.0 && best.as_ref().is_none_or(|b| h.t < b.t) {
                    best = Some(h);
                }
            }
        };
        if d.z < 0.0 {
            let t0 = -o.z / d.z;
            let p = o + d * t0;
            consider(Some(Hit {
                t: t0,
                albedo: self.scene.ground_albedo(p.x, p.y),
                normal: Vector3::z(),
            }));
        }
        let dough_rgb = rgbf(self.scene.plate.dough_rgb);
        for (dough, &(rmin, rmax)) in self.scene.doughs.iter().zip(&self.bounds) {
            let h = match dough {
                Dough::Slab(s) => slab_hit(s, rmin, rmax, o, d),
                Dough::Ball { center, radius } => ball_hit(*center, *radius, o, d),
                Dough::HeightField {
                    heights,
                    min_height,
                } => heightfield_hit(heights, rmin, *min_height, o, d),
            };
            consider(h.map(|(t, normal)| Hit {
                t,
                albedo: dough_rgb,
                normal,
            }));
        }
        for b in &self.scene.occluders {
            consider(box_hit(b, o, d));
        }
        best
    }
}

/// Standard normal sample (Box-Muller; one of the pair is enough here).
fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

fn inside(s: &DoughShape, rmin: f64, rmax: f64, x: f64, y: f64) -> bool {
    let (dx, dy) = (x - s.center[0], y - s.center[1]);
    let r2 = dx * dx + dy * dy;
    if r2 <= rmin * rmin {
        return true;
    }
    if r2 > rmax * rmax {
        return false;
    }
    s.contains([x, y])
}

/// Ray against the extruded star polygon: the top face at z = h, else the first wall crossing
/// between the ray's passage through z = h and z = 0.
fn slab_hit(
    s: &DoughShape,
    rmin: f64,
    rmax: f64,
    o: Vector3<f64>,
    d: Vector3<f64>,
) -> Option<(f64, Vector3<f64>)> {
    if d.z >= 0.0 || o.z <= 0.0 {
        return None;
    }
    let h = s.thickness.min(o.z);
    let th = (h - o.z) / d.z;
    let t0 = -o.z / d.z;
    let ph = o + d * th;
    if inside(s, rmin, rmax, ph.x, ph.y) {
        return Some((th, Vector3::z()));
    }
    // Reject rays whose passage through the slab's height range stays clear of the bound circle.
    let p0 = o + d * t0;
    let (ax, ay) = (ph.x - s.center[0], ph.y - s.center[1]);
    let (ex, ey) = (p0.x - ph.x, p0.y - ph.y);
    let len2 = ex * ex + ey * ey;
    let tproj = if len2 > 0.0 {
        (-(ax * ex + ay * ey) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (ax + tproj * ex, ay + tproj * ey);
    if qx * qx + qy * qy > rmax * rmax {
        return None;
    }
    // March along the passage in 0.2 mm steps, then bisect the first crossing.
    let steps = (len2.sqrt() / 0.0002).ceil().max(1.0) as usize;
    let mut prev = th;
    for i in 1..=steps {
        let t = th + (t0 - th) * i as f64 / steps as f64;
        let p = o + d * t;
        if inside(s, rmin, rmax, p.x, p.y) {
            let (mut lo, mut hi) = (prev, t);
            for _ in 0..20 {
                let mid = 0.5 * (lo + hi);
                let q = o + d * mid;
                if inside(s, rmin, rmax, q.x, q.y) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            let q = o + d * hi;
            let n = Vector3::new(q.x - s.center[0], q.y - s.center[1], 0.0);
            let n = if n.norm() > 0.0 {
                n.normalize()
            } else {
                Vector3::z()
            };
            return Some((hi, n));
        }
        prev = t;
    }
    None
}

fn ball_hit(c: [f64; 2], r: f64, o: Vector3<f64>, d: Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
    let centre = Vector3::new(c[0], c[1], r);
    let oc = o - centre;
    let a = d.dot(&d);
    let b = oc.dot(&d);
    let cc = oc.dot(&oc) - r * r;
    let disc = b * b - a * cc;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    if t <= 0.0 {
        return None;
    }
    Some((t, (o + d * t - centre).normalize()))
}

/// Ray against a height field whose largest height is `hmax`.
fn heightfield_hit(
    g: &ScalarGrid,
    hmax: f64,
    min_h: f64,
    o: Vector3<f64>,
    d: Vector3<f64>,
) -> Option<(f64, Vector3<f64>)> {
    if d.z >= 0.0 {
        return None;
    }
    if hmax < min_h || o.z <= hmax {
        return None;
    }
    let t_top = (hmax - o.z) / d.z;
    let t0 = -o.z / d.z;
    let height = |p: Vector3<f64>| {
        let v = g.sample([p.x, p.y]);
        if v >= min_h {
            v
        } else {
            0.0
        }
    };
    let xy = (d.x * d.x + d.y * d.y).sqrt();
    let steps = if xy > 0.0 {
        (((t0 - t_top) * xy) / (0.5 * g.cell)).ceil().max(1.0) as usize
    } else {
        1
    };
    let mut prev = t_top;
    for i in 1..=steps {
        let t = t_top + (t0 - t_top) * i as f64 / steps as f64;
        let p = o + d * t;
        let hp = height(p);
        if hp > 0.0 && p.z <= hp {
            let (mut lo, mut hi) = (prev, t);
            for _ in 0..16 {
                let mid = 0.5 * (lo + hi);
                let q = o + d * mid;
                let hq = height(q);
                if hq > 0.0 && q.z <= hq {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            let q = o + d * hi;
            let e = g.cell;
            let gx = (g.sample([q.x + e, q.y]) - g.sample([q.x - e, q.y])) / (2.0 * e);
            let gy = (g.sample([q.x, q.y + e]) - g.sample([q.x, q.y - e])) / (2.0 * e);
            return Some((hi, Vector3::new(-gx, -gy, 1.0).normalize()));
        }
        prev = t;
    }
    None
}

fn box_hit(b: &Occluder, o: Vector3<f64>, d: Vector3<f64>) -> Option<Hit> {
    let (mut tmin, mut tmax) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut axis = 2;
    for k in 0..3 {
        if d[k].abs() < 1e-15 {
            if o[k] < b.min[k] || o[k] > b.max[k] {
                return None;
            }
            continue;
        }
        let (t1, t2) = ((b.min[k] - o[k]) / d[k], (b.max[k] - o[k]) / d[k]);
        let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
        if lo > tmin {
            tmin = lo;
            axis = k;
        }
        tmax = tmax.min(hi);
    }
    if tmin > tmax || tmin <= 0.0 {
        return None;
    }
    let mut n = Vector3::zeros();
    n[axis] = -d[axis].signum();
    Some(Hit {
        t: tmin,
        albedo: rgbf(b.rgb),
        normal: n,
    })
}

/// Writes row-major 8-bit RGB as a PNG.
pub fn write_rgb_png(
    path: &Path,
    width: usize,
    height: usize,
    rgb: &[u8],
) -> Result<(), RenderError> {
    write_png(
        path,
        width,
        height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &rgb[..width * height * 3],
    )
}

/// Writes depth in millimetres as a 16-bit grey PNG (big-endian samples, as PNG stores them).
pub fn write_depth_png(
    path: &Path,
    width: usize,
    height: usize,
    depth_mm: &[u16],
) -> Result<(), RenderError> {
    let bytes: Vec<u8> = depth_mm[..width * height]
        .iter()
        .flat_map(|v| v.to_be_bytes())
        .collect();
    write_png(
        path,
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )
}

fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), RenderError> {
    let err = |m: String| RenderError::Png {
        path: path.display().to_string(),
        msg: m,
    };
    let f = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), width as u32, height as u32);
    enc.set_color(color);
    enc.set_depth(depth);
    enc.set_compression(png::Compression::Fast);
    let mut wr = enc.write_header().map_err(|e| err(e.to_string()))?;
    wr.write_image_data(data).map_err(|e| err(e.to_string()))?;
    wr.finish().map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Camera {
        Camera::from_config(&CameraConfig::default()).unwrap()
    }

    #[test]
    fn plate_centre_projects_to_the_principal_point_of_the_looking_camera() {
        let c = cam();
        let p = c.project([0.0, 0.0, 0.0]).unwrap();
        assert!((p[0] - 640.0).abs() < 1e-9 && (p[1] - 480.0).abs() < 1e-9);
        // The far edge (+y) is above the near edge in the image, +x is to the right.
        let far = c.project([0.0, 0.1, 0.0]).unwrap();
        let right = c.project([0.1, 0.0, 0.0]).unwrap();
        assert!(far[1] < 480.0 && right[0] > 640.0);
    }

    #[test]
    fn depth_of_the_plate_matches_the_pinhole_geometry() {
        let c = cam();
        let scene = Scene::new(PlateConfig::default()).unwrap();
        let (w, h) = (c.width, c.height);
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth = vec![0u16; w * h];
        render(
            &scene,
            &c,
            &RenderOptions::default(),
            &mut rgb,
            Some(&mut depth),
        )
        .unwrap();
        // Principal point looks at the plate centre: depth = distance to it.
        let dist = (0.32f64.powi(2) + 0.55f64.powi(2)).sqrt();
        let got = depth[480 * w + 640] as f64 / 1000.0;
        assert!((got - dist).abs() <= 0.0005, "{got} vs {dist}");
        // The plate is brighter than the table, a black marker cell darker than both.
        let at = |p: [f64; 3]| {
            let q = c.project(p).unwrap();
            let i = (q[1].round() as usize * w + q[0].round() as usize) * 3;
            rgb[i] as i32
        };
        assert!(at([0.0, 0.0, 0.0]) > 180);
        assert!(at([0.0, 0.17, 0.0]) < 120, "table beyond the far edge");
        // The outer border ring of a marker is black.
        let m = &scene.plate.markers[0];
        assert!(at([m.center[0] - 0.0166, m.center[1], 0.0]) < 60);
    }

    #[test]
    fn a_too_small_buffer_is_refused_with_its_size() {
        let c = cam();
        let scene = Scene::new(PlateConfig::default()).unwrap();
        let mut rgb = vec![0u8; 10];
        let e = render(&scene, &c, &RenderOptions::default(), &mut rgb, None).unwrap_err();
        assert!(e.to_string().contains("rgb buffer holds 10"), "{e}");
    }

    #[test]
    fn a_marker_id_outside_the_dictionary_is_refused() {
        let mut p = PlateConfig::default();
        p.markers[1].id = 77;
        let e = Scene::new(p).unwrap_err();
        assert!(e.to_string().contains("marker id 77"), "{e}");
        let p = PlateConfig {
            marker_dictionary: "DICT_BOGUS".into(),
            ..PlateConfig::default()
        };
        assert!(Scene::new(p).is_err());
    }

    #[test]
    fn a_degenerate_camera_is_refused() {
        assert!(
            Camera::look_at(640, 480, [500.0, 500.0, 320.0, 240.0], [0.0; 3], [0.0; 3]).is_err()
        );
        assert!(Camera::look_at(
            640,
            480,
            [0.0, 500.0, 320.0, 240.0],
            [0.0, 0.0, 1.0],
            [0.0; 3]
        )
        .is_err());
    }

    #[test]
    fn a_vertical_ray_meets_the_slab_top_and_a_grazing_ray_its_wall() {
        let s = DoughShape::disk([0.0, 0.0], 0.05, 36, 0.01);
        let (rmin, rmax) = (0.05, 0.05);
        let (t, n) = slab_hit(
            &s,
            rmin,
            rmax,
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.0, 0.0, -1.0),
        )
        .unwrap();
        assert!((t - 0.99).abs() < 1e-12 && n.z == 1.0);
        // Horizontal-ish ray at z = 5 mm toward the disk from +x hits the wall at x = 0.05.
        let o = Vector3::new(0.2, 0.0, 0.0051);
        let d = Vector3::new(-1.0, 0.0, -0.0001);
        let (t, n) = slab_hit(&s, rmin, rmax, o, d).unwrap();
        let p = o + d * t;
        assert!((p.x - 0.05).abs() < 1e-6, "{}", p.x);
        assert!(n.x > 0.99);
    }

    #[test]
    fn ground_truth_of_a_height_field_is_its_outline_and_volume() {
        let e = DoughShape::ellipse([0.01, 0.0], 0.09, 0.06, 0.3, 36, 0.012);
        let mut occ = ScalarGrid::centered(0.40, 0.30, 0.001);
        e.rasterize(&mut occ, 3);
        let mut hf = occ.clone();
        for v in hf.data.iter_mut() {
            *v *= 0.012;
        }
        let d = Dough::HeightField {
            heights: hf,
            min_height: 0.006,
        };
        let gt = d.ground_truth(36).unwrap();
        assert!((gt.center[0] - 0.01).abs() < 3e-4 && gt.center[1].abs() < 3e-4);
        assert!((gt.area() - e.area()).abs() / e.area() < 0.01);
        assert!((gt.thickness - 0.012).abs() < 3e-4, "{}", gt.thickness);
    }
}
