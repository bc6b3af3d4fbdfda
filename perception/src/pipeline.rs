//! The per-frame pipeline: colour (+ depth) frame -> dough state in D, or a typed failure.
//!
//! 1. Overexposure: too many clipped pixels and the colours cannot be trusted.
//! 2. ArUco `DICT_4X4_50` markers, detected on a half-size image (4x fewer pixels, the markers are
//!    still ~30 px wide) and their corners refined on the full image.
//! 3. Homography image -> plate from all corners found (>= 3 markers = 12 points), with its
//!    reprojection error; the camera pose follows from it and the intrinsics.
//! 4. Warp to a coarse top view of the whole plate (plate frame D, twice `top_view_resolution`):
//!    clipped-white share, HSV segmentation, opening + closing, exactly one blob of plausible size.
//! 5. Warp the blob's box (+4 mm) alone to the metric top view (`top_view_resolution` m/px) and
//!    segment it the same way: the dough is the largest blob there.
//! 6. Parallax: the homography is exact on the plate (z = 0) only. Seen from a tilted camera the
//!    top face of a dough of thickness h lands farther out than its base; the silhouette mapped to
//!    z = 0 contains the base outline, mapped to z = h it contains the top outline. For a slab both
//!    are the outline S, so S = (silhouette at z = 0) AND (silhouette at z = h); between the two
//!    planes a pinhole view is a scaling about the camera's nadir by Z / (Z - h), one `warpAffine`.
//! 7. Describe: centroid, theta, radii ([`crate::describe`]); thickness from depth
//!    ([`crate::depth`]) or dough volume / area, iterated with step 6.
//!
//! Buffers are kept across frames, so the steady state re-allocates only OpenCV's small vectors.

use crate::depth::{fit_plane, interquartile_mean, DepthView, Pinhole};
use crate::describe::{describe, MaskView, TopView};
use crate::PerceptionError;
use hw_config::dough::DoughShape;
use hw_config::plate::{CameraConfig, DoughConfig, PlateConfig};
use nalgebra::{Matrix3, Vector3};
use opencv::core::{self as cvcore, Mat, Point, Point2f, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{aruco, calib3d, imgproc};

/// The dough's interior, where its thickness is measured: at least 3 mm inside the outline.
const INTERIOR: [f64; 2] = [0.003, f64::INFINITY];
/// The dough's rim, whose height sets the parallax of the outline: 1.5 to 4 mm inside it.
const RIM: [f64; 2] = [0.0015, 0.004];

/// The coarse top view (the whole plate, for the checks that need all of it) has this many fine
/// pixels per pixel along each axis.
const COARSE: i32 = 2;
/// Margin around the coarse blob's box of the fine top view, fine pixels (4 mm: a coarse outline
/// is off by a pixel or two at most).
const FINE_MARGIN_PX: i32 = 8;

/// Table shown around the plate in the top view, metres.
pub const TABLE_MARGIN: f64 = 0.015;

/// Settings of the pipeline.
#[derive(Debug, Clone, PartialEq)]
pub struct PerceptionConfig {
    /// Plate, markers, colours, top-view resolution, edge margin.
    pub plate: PlateConfig,
    /// Dough volume (thickness without depth) and N.
    pub dough: DoughConfig,
    /// Radii N of the state.
    pub n_radii: usize,
    /// Fewest markers for a homography.
    pub min_markers: usize,
    /// Largest share of the plate's top-view pixels that may be clipped white.
    pub max_saturated_fraction: f64,
    /// Largest share of the whole frame that may be clipped white (checked before the markers,
    /// so a blown-out frame is reported as such, not as "no plate").
    pub max_saturated_frame_fraction: f64,
    /// Smallest blob counted as dough, m^2 (crumbs and specks are smaller).
    pub min_blob_area: f64,
    /// Image scale at which markers are searched (1 = full size).
    pub marker_search_scale: f64,
    /// Intrinsics assumed for frames that carry none, at `default_size` (scaled to the frame).
    pub default_intrinsics: [f64; 4],
    /// Image size `default_intrinsics` belongs to.
    pub default_size: [u32; 2],
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        let cam = CameraConfig::default();
        let dough = DoughConfig::default();
        PerceptionConfig {
            plate: PlateConfig::default(),
            n_radii: dough.n_radii,
            dough,
            min_markers: 3,
            max_saturated_fraction: 0.2,
            max_saturated_frame_fraction: 0.5,
            min_blob_area: 4e-4,
            marker_search_scale: 0.5,
            default_intrinsics: cam.intrinsics,
            default_size: [cam.width, cam.height],
        }
    }
}

/// Byte order of a colour frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelOrder {
    /// R, G, B (iceoryx2 frames, PNG decoded by the `png` crate).
    Rgb,
    /// B, G, R (OpenCV's imread and VideoCapture).
    Bgr,
}

/// One borrowed camera frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Interleaved 8-bit colour, `width * height * 3` bytes.
    pub color: &'a [u8],
    /// Channel order of `color`.
    pub order: ChannelOrder,
    /// Depth along the optical axis in mm (0 = none), `width * height`.
    pub depth_mm: Option<&'a [u16]>,
    /// fx, fy, cx, cy of this frame, when known.
    pub intrinsics: Option<[f64; 4]>,
}

/// How much to trust a state.
#[derive(Debug, Clone, PartialEq)]
pub struct Quality {
    /// Markers used for the homography.
    pub markers_used: usize,
    /// Their ids.
    pub marker_ids: Vec<u32>,
    /// RMS distance of the detected corners from the homography's reprojection, pixels.
    pub reprojection_error_px: f64,
    /// Dough mask area, top-view pixels.
    pub mask_area_px: f64,
    /// Blob area over its convex hull's area (1 for a convex blob).
    pub convexity: f64,
    /// Whether the thickness came from depth (else volume / area).
    pub thickness_from_depth: bool,
}

/// A perceived dough.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// The state C_Y in D.
    pub shape: DoughShape,
    /// Dough area, m^2 (mask area).
    pub area: f64,
    /// Quality.
    pub quality: Quality,
}

/// Stage names of [`Trace::stage_us`].
pub const STAGES: [&str; 6] = [
    "gray+exposure",
    "markers",
    "homography+warp",
    "segmentation",
    "thickness+parallax",
    "describe",
];

/// A detected marker: its id and four image corners in ArUco order.
pub type MarkerCorners = (u32, [[f64; 2]; 4]);

/// What the last frame went through, for the debug picture.
#[derive(Debug, Default)]
pub struct Trace {
    /// Detected marker corners (full image) and ids.
    pub markers: Vec<MarkerCorners>,
    /// Top-view contour of the final blob, pixels.
    pub contour: Vec<[f64; 2]>,
    /// Microseconds spent in each stage, in the order of [`STAGES`].
    pub stage_us: [f64; 6],
}

/// Camera pose from the homography: rotation plate -> camera and translation (X_c = R X_d + t).
#[derive(Debug, Clone, Copy)]
struct Pose {
    r: Matrix3<f64>,
    t: Vector3<f64>,
    k: Pinhole,
}

impl Pose {
    fn project(&self, p: Vector3<f64>) -> Option<[f64; 2]> {
        let c = self.r * p + self.t;
        (c.z > 1e-6).then(|| {
            [
                self.k.fx * c.x / c.z + self.k.cx,
                self.k.fy * c.y / c.z + self.k.cy,
            ]
        })
    }
    /// Camera centre in D.
    fn centre(&self) -> Vector3<f64> {
        -(self.r.transpose() * self.t)
    }
}

/// The pipeline with its reusable buffers. One per camera stream.
pub struct Perception {
    cfg: PerceptionConfig,
    view: TopView,
    /// The whole plate at `COARSE` times the pixel size of `view`.
    coarse: TopView,
    dict: cvcore::Ptr<aruco::Dictionary>,
    params: cvcore::Ptr<aruco::DetectorParameters>,
    kernel: Mat,
    /// Top-view pixels where dough means "touches the edge": off the plate, the edge band and the
    /// markers.
    edge_zone: Mat,
    /// Top-view pixels of the plate inside the edge band.
    plate_px: f64,
    gray: Mat,
    small: Mat,
    /// The whole top view at the coarse resolution.
    coarse_top: Mat,
    /// The fine top view of the box `top_roi` only.
    top: Mat,
    top_roi: cvcore::Rect,
    /// Image -> fine top-view pixels of the last frame.
    top_transform: Option<Matrix3<f64>>,
    /// The cleaned dough mask of `top`.
    fine_mask: Mat,
    hsv: Mat,
    raw_mask: Mat,
    mask0: Mat,
    blob0: Mat,
    blob_h: Mat,
    final_mask: Mat,
    /// Bounding box of the dough blob in the top view (+4 px).
    roi: cvcore::Rect,
    /// Height samples of the interior and the rim, kept across frames.
    heights: [Vec<f64>; 2],
    tmp: Mat,
    trace: Trace,
}

impl std::fmt::Debug for Perception {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Perception")
            .field("cfg", &self.cfg)
            .field("view", &self.view)
            .finish_non_exhaustive()
    }
}

fn dictionary(name: &str) -> Result<cvcore::Ptr<aruco::Dictionary>, PerceptionError> {
    use aruco::PREDEFINED_DICTIONARY_NAME as D;
    let d = match name {
        "DICT_4X4_50" => D::DICT_4X4_50,
        "DICT_4X4_100" => D::DICT_4X4_100,
        "DICT_4X4_250" => D::DICT_4X4_250,
        "DICT_5X5_50" => D::DICT_5X5_50,
        "DICT_5X5_100" => D::DICT_5X5_100,
        "DICT_6X6_50" => D::DICT_6X6_50,
        "DICT_6X6_100" => D::DICT_6X6_100,
        "DICT_ARUCO_ORIGINAL" => D::DICT_ARUCO_ORIGINAL,
        other => {
            return Err(PerceptionError::BadFrame(format!(
                "plate marker dictionary `{other}` is not supported"
            )))
        }
    };
    Ok(aruco::get_predefined_dictionary(d)?)
}

impl Perception {
    /// Builds the pipeline; refuses a config it cannot run (bad resolution, dictionary, N).
    pub fn new(cfg: PerceptionConfig) -> Result<Perception, PerceptionError> {
        let p = &cfg.plate;
        if !(p.top_view_resolution > 0.0 && p.width > 0.0 && p.height > 0.0)
            || p.width / p.top_view_resolution > 8000.0
            || p.height / p.top_view_resolution > 8000.0
        {
            return Err(PerceptionError::BadFrame(format!(
                "plate {} x {} m at {} m/px is not a usable top view",
                p.width, p.height, p.top_view_resolution
            )));
        }
        if !(3..=hw_config::dough::MAX_RADII).contains(&cfg.n_radii) {
            return Err(PerceptionError::BadFrame(format!(
                "{} radii requested, a state has 3 to {}",
                cfg.n_radii,
                hw_config::dough::MAX_RADII
            )));
        }
        let dict = dictionary(&p.marker_dictionary)?;
        let mut params = aruco::DetectorParameters::create()?;
        // Two threshold scales cover the marker sizes this camera sees at half resolution.
        params.set_adaptive_thresh_win_size_min(5);
        params.set_adaptive_thresh_win_size_max(15);
        params.set_adaptive_thresh_win_size_step(10);
        params.set_min_marker_perimeter_rate(0.02);
        // The view reaches past the plate so that a dough hanging over the edge (or the parallax
        // of a thick one near it) is seen whole, and the edge check below is a real test.
        let view = TopView::of_plate(p.width, p.height, TABLE_MARGIN, p.top_view_resolution);
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_ELLIPSE,
            Size::new(3, 3),
            Point::new(-1, -1),
        )?;
        let mut edge_zone = Mat::new_rows_cols_with_default(
            view.ny as i32,
            view.nx as i32,
            cvcore::CV_8UC1,
            Scalar::all(0.0),
        )?;
        // Edge zone: everything outside the plate shrunk by the edge margin.
        let white = Scalar::all(255.0);
        edge_zone.set_to(&white, &cvcore::no_array())?;
        let a = view.to_px(
            -0.5 * p.width + p.edge_margin,
            0.5 * p.height - p.edge_margin,
        );
        let b = view.to_px(
            0.5 * p.width - p.edge_margin,
            -0.5 * p.height + p.edge_margin,
        );
        let inner = cvcore::Rect::new(
            a[0].ceil() as i32,
            a[1].ceil() as i32,
            (b[0].floor() - a[0].ceil()) as i32 + 1,
            (b[1].floor() - a[1].ceil()) as i32 + 1,
        );
        imgproc::rectangle(
            &mut edge_zone,
            inner,
            Scalar::all(0.0),
            -1,
            imgproc::LINE_8,
            0,
        )?;
        let plate_px = inner.area().max(1) as f64;
        for mk in &p.markers {
            let c = p.marker_corners(mk);
            let a = view.to_px(c[0][0] - p.edge_margin, c[0][1] + p.edge_margin);
            let b = view.to_px(c[2][0] + p.edge_margin, c[2][1] - p.edge_margin);
            let r = cvcore::Rect::new(
                a[0].floor() as i32,
                a[1].floor() as i32,
                (b[0] - a[0]).ceil() as i32 + 1,
                (b[1] - a[1]).ceil() as i32 + 1,
            );
            imgproc::rectangle(&mut edge_zone, r, white, -1, imgproc::LINE_8, 0)?;
        }
        // Coarse pixel (i, j) covers fine pixels 2i..2i+1, 2j..2j+1 (one more column or row of
        // table when the fine view's size is odd).
        let coarse = TopView {
            res: view.res * COARSE as f64,
            nx: view.nx.div_ceil(COARSE as usize),
            ny: view.ny.div_ceil(COARSE as usize),
            ..view
        };
        Ok(Perception {
            cfg,
            view,
            coarse,
            plate_px,
            dict,
            params,
            kernel,
            edge_zone,
            gray: Mat::default(),
            small: Mat::default(),
            coarse_top: Mat::default(),
            top: Mat::default(),
            top_roi: cvcore::Rect::default(),
            top_transform: None,
            fine_mask: Mat::default(),
            hsv: Mat::default(),
            raw_mask: Mat::default(),
            mask0: Mat::default(),
            blob0: Mat::default(),
            blob_h: Mat::default(),
            final_mask: Mat::default(),
            roi: cvcore::Rect::default(),
            heights: [Vec::new(), Vec::new()],
            tmp: Mat::default(),
            trace: Trace::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PerceptionConfig {
        &self.cfg
    }

    /// The top-view geometry.
    pub fn top_view(&self) -> &TopView {
        &self.view
    }

    /// The last frame's fine top view of the dough's box (in the frame's channel order) with the
    /// box in top-view pixels, and the final dough mask (the whole top view).
    pub fn last_top_view(&self) -> (&Mat, cvcore::Rect, &Mat) {
        (&self.top, self.top_roi, &self.final_mask)
    }

    /// The whole top view of `color` (the last frame's image) by the last frame's homography, for
    /// the debug picture; `None` before a frame with a homography.
    pub fn top_view_image(
        &self,
        color: &impl cvcore::ToInputArray,
    ) -> Result<Option<Mat>, PerceptionError> {
        let Some(t) = self.top_transform else {
            return Ok(None);
        };
        let mut out = Mat::default();
        imgproc::warp_perspective(
            color,
            &mut out,
            &mat3(&t)?,
            Size::new(self.view.nx as i32, self.view.ny as i32),
            imgproc::INTER_LINEAR,
            cvcore::BORDER_CONSTANT,
            Scalar::all(0.0),
        )?;
        Ok(Some(out))
    }

    /// The last frame's markers and contour.
    pub fn trace(&self) -> &Trace {
        &self.trace
    }

    /// Runs the pipeline on one frame.
    pub fn process(&mut self, f: &FrameView) -> Result<Observation, PerceptionError> {
        self.trace = Trace::default();
        self.top_transform = None;
        let mut clock = std::time::Instant::now();
        let mut lap = |trace: &mut Trace, i: usize| {
            let now = std::time::Instant::now();
            trace.stage_us[i] = (now - clock).as_secs_f64() * 1e6;
            clock = now;
        };
        let (w, h) = (f.width, f.height);
        if w < 16 || h < 16 || w > 16384 || h > 16384 {
            return Err(PerceptionError::BadFrame(format!("image size {w}x{h}")));
        }
        if f.color.len() < w * h * 3 {
            return Err(PerceptionError::BadFrame(format!(
                "colour buffer has {} bytes, a {w}x{h} RGB image needs {}",
                f.color.len(),
                w * h * 3
            )));
        }
        if let Some(d) = f.depth_mm {
            if d.len() < w * h {
                return Err(PerceptionError::BadFrame(format!(
                    "depth buffer has {} samples, a {w}x{h} image needs {}",
                    d.len(),
                    w * h
                )));
            }
        }
        let k = match f.intrinsics {
            Some(k) => {
                if !(k.iter().all(|v| v.is_finite()) && k[0] > 0.0 && k[1] > 0.0) {
                    return Err(PerceptionError::BadFrame(format!("intrinsics {k:?}")));
                }
                Pinhole::new(k)
            }
            None => {
                let s = w as f64 / self.cfg.default_size[0] as f64;
                let d = self.cfg.default_intrinsics;
                Pinhole::new([d[0] * s, d[1] * s, d[2] * s, d[3] * s])
            }
        };
        let flat = Mat::new_rows_cols_with_data(h as i32, (w * 3) as i32, &f.color[..w * h * 3])?;
        let color = flat.reshape(3, h as i32)?;
        let (gray_code, hsv_code) = match f.order {
            ChannelOrder::Rgb => (imgproc::COLOR_RGB2GRAY, imgproc::COLOR_RGB2HSV),
            ChannelOrder::Bgr => (imgproc::COLOR_BGR2GRAY, imgproc::COLOR_BGR2HSV),
        };
        imgproc::cvt_color(&color, &mut self.gray, gray_code, 0)?;

        // 1. Overexposure, counted on the half-size image (same share, a quarter of the work).
        let scale = self.cfg.marker_search_scale.clamp(0.2, 1.0);
        if scale < 1.0 {
            imgproc::resize(
                &self.gray,
                &mut self.small,
                Size::new(0, 0),
                scale,
                scale,
                imgproc::INTER_AREA,
            )?;
        } else {
            self.gray.copy_to(&mut self.small)?;
        }
        imgproc::threshold(
            &self.small,
            &mut self.tmp,
            249.0,
            255.0,
            imgproc::THRESH_BINARY,
        )?;
        let sat = cvcore::count_non_zero(&self.tmp)? as f64 / self.small.total() as f64;
        if sat > self.cfg.max_saturated_frame_fraction {
            return Err(PerceptionError::Overexposed {
                percent: 100.0 * sat,
                limit: 100.0 * self.cfg.max_saturated_frame_fraction,
            });
        }

        lap(&mut self.trace, 0);
        // 2. Markers.
        let markers = self.detect_markers(scale)?;
        self.trace.markers = markers.clone();
        if markers.is_empty() {
            return Err(PerceptionError::NoPlate);
        }
        if markers.len() < self.cfg.min_markers {
            return Err(PerceptionError::TooFewMarkers {
                found: markers.len(),
                ids: markers.iter().map(|m| m.0).collect(),
                need: self.cfg.min_markers,
            });
        }

        lap(&mut self.trace, 1);
        // 3. Homography and pose.
        let (h_ip, reproj) = self.homography(&markers)?;
        let pose = pose_from_homography(&h_ip, k);

        // 4./5. Top view and segmentation, coarse to fine. The whole plate at COARSE x the
        // resolution for what needs all of it (the share of clipped pixels, exactly one plausible
        // blob, bare plate for the plane fit); then only the blob's box, with a margin, at the
        // metric resolution the outline is measured at. Top-view pixels = plate_to_px * H_ip.
        let hsv = &self.cfg.plate.dough_hsv;
        let lo = Scalar::new(hsv.low[0] as f64, hsv.low[1] as f64, hsv.low[2] as f64, 0.0);
        let hi = Scalar::new(
            hsv.high[0] as f64,
            hsv.high[1] as f64,
            hsv.high[2] as f64,
            0.0,
        );
        let t_coarse = Matrix3::from_fn(|r, c| self.coarse.plate_to_px()[r][c]) * h_ip;
        imgproc::warp_perspective(
            &color,
            &mut self.coarse_top,
            &mat3(&t_coarse)?,
            Size::new(self.coarse.nx as i32, self.coarse.ny as i32),
            imgproc::INTER_LINEAR,
            cvcore::BORDER_CONSTANT,
            Scalar::all(0.0),
        )?;
        lap(&mut self.trace, 2);
        imgproc::cvt_color(&self.coarse_top, &mut self.hsv, hsv_code, 0)?;
        // Clipped white on the plate (low saturation, value at the top): edge pixels that mix
        // dough and clipped plate shift the outline, so such a frame is refused.
        cvcore::in_range(
            &self.hsv,
            &Scalar::new(0.0, 0.0, 250.0, 0.0),
            &Scalar::new(180.0, 40.0, 255.0, 0.0),
            &mut self.tmp,
        )?;
        let clipped =
            cvcore::count_non_zero(&self.tmp)? as f64 * (COARSE * COARSE) as f64 / self.plate_px;
        if clipped > self.cfg.max_saturated_fraction {
            return Err(PerceptionError::Overexposed {
                percent: 100.0 * clipped,
                limit: 100.0 * self.cfg.max_saturated_fraction,
            });
        }
        cvcore::in_range(&self.hsv, &lo, &hi, &mut self.raw_mask)?;
        clean_mask(&self.raw_mask, &mut self.tmp, &mut self.mask0, &self.kernel)?;
        let coarse_blob = one_blob(&self.mask0, self.cfg.min_blob_area, self.coarse.res)?;
        let cb = imgproc::bounding_rect(&coarse_blob)?;
        let full = cvcore::Rect::new(0, 0, self.view.nx as i32, self.view.ny as i32);
        let m = FINE_MARGIN_PX;
        let fr = cvcore::Rect::new(
            cb.x * COARSE - m,
            cb.y * COARSE - m,
            cb.width * COARSE + 2 * m,
            cb.height * COARSE + 2 * m,
        ) & full;
        let t_fine = Matrix3::from_fn(|r, c| self.view.plate_to_px()[r][c]) * h_ip;
        self.top_transform = Some(t_fine);
        let mut fr = fr;
        let contour0 = loop {
            let shift = Matrix3::new(
                1.0,
                0.0,
                -fr.x as f64,
                0.0,
                1.0,
                -fr.y as f64,
                0.0,
                0.0,
                1.0,
            );
            self.top_roi = fr;
            imgproc::warp_perspective(
                &color,
                &mut self.top,
                &mat3(&(shift * t_fine))?,
                Size::new(fr.width, fr.height),
                imgproc::INTER_LINEAR,
                cvcore::BORDER_CONSTANT,
                Scalar::all(0.0),
            )?;
            imgproc::cvt_color(&self.top, &mut self.hsv, hsv_code, 0)?;
            cvcore::in_range(&self.hsv, &lo, &hi, &mut self.raw_mask)?;
            clean_mask(
                &self.raw_mask,
                &mut self.tmp,
                &mut self.fine_mask,
                &self.kernel,
            )?;
            // The dough is the one plausible blob of the coarse view; in its box at full
            // resolution it is the largest (a crumb next to it is not dough).
            let c = largest_contour(
                &self.fine_mask,
                cvcore::Rect::new(0, 0, fr.width, fr.height),
            )?
            .filter(|c| {
                imgproc::contour_area(c, false).unwrap_or(0.0) * self.view.res * self.view.res
                    >= 0.5 * self.cfg.min_blob_area
            })
            .ok_or(PerceptionError::NoDough {
                min_area_cm2: self.cfg.min_blob_area * 1e4,
            })?;
            // A blob reaching a side of the box that is not the view's has a part the coarse
            // view did not see (a thin tail its opening took off): the whole view, then.
            let b = imgproc::bounding_rect(&c)?;
            let cut = (b.x <= 0 && fr.x > 0)
                || (b.y <= 0 && fr.y > 0)
                || (b.x + b.width >= fr.width && fr.x + fr.width < full.width)
                || (b.y + b.height >= fr.height && fr.y + fr.height < full.height);
            if cut {
                fr = full;
                continue;
            }
            break c;
        };
        zeroed(&mut self.blob0, self.view.ny as i32, self.view.nx as i32)?;
        fill_contour(&mut self.blob0, &contour0, Point::new(fr.x, fr.y))?;
        let bb = imgproc::bounding_rect(&contour0)?;
        let bb = cvcore::Rect::new(bb.x + fr.x, bb.y + fr.y, bb.width, bb.height);
        self.roi = cvcore::Rect::new(bb.x - 4, bb.y - 4, bb.width + 8, bb.height + 8) & full;

        // 6./7. Thickness and parallax, two rounds: each thickness estimate sharpens the outline,
        // the sharper outline the next estimate.
        let depth = f.depth_mm.map(|mm| DepthView {
            mm,
            width: w,
            height: h,
        });
        let plane = match (&depth, &pose) {
            (Some(d), Some(p)) => self.plate_plane(d, p, &k)?,
            _ => None,
        };
        lap(&mut self.trace, 3);
        // Two heights: the top face's (the thickness, central mean over the interior) and the
        // rim's (over a band just inside the outline), which sets the parallax of the outline:
        // equal for a slab, lower for a rounded edge, so a dome is not over-corrected.
        let roi = self.roi;
        let lookup = match (&depth, &plane, &pose) {
            (Some(d), Some(plane), Some(pose)) => Some(HeightLookup {
                view: &self.view,
                d,
                pose,
                plane,
            }),
            _ => None,
        };
        let measured = match &lookup {
            Some(q) => dough_heights(&self.blob0, roi, q, 0.0, None, &mut self.heights)?.0,
            None => None,
        };
        let from_depth = measured.is_some();
        let volume = self.cfg.dough.volume;
        let px_area = self.view.res * self.view.res;
        let mut top = match measured {
            Some(h) => h,
            None => volume / (count_in(&self.blob0, roi)?.max(1) as f64 * px_area),
        };
        // final_mask is zero outside the box from here on; each round rewrites the box only.
        zeroed(
            &mut self.final_mask,
            self.view.ny as i32,
            self.view.nx as i32,
        )?;
        // Fixed point: outline(rim height) -> heights. Converges in 2 to 4 rounds.
        let mut rim = top;
        let mut settled = false;
        for _ in 0..8 {
            correct_parallax(
                &self.blob0,
                &mut self.final_mask,
                &mut self.blob_h,
                roi,
                &self.view,
                pose.as_ref(),
                rim,
            )?;
            let next = match &lookup {
                Some(q) if from_depth => {
                    let (t, r) =
                        dough_heights(&self.final_mask, roi, q, top, Some(rim), &mut self.heights)?;
                    top = t.unwrap_or(top);
                    r.unwrap_or(top)
                }
                _ => {
                    let n = count_in(&self.final_mask, roi)?.max(1) as f64;
                    top = volume / (n * px_area);
                    top
                }
            };
            let done = (next - rim).abs() < 2e-5;
            rim = next;
            if done {
                settled = true;
                break;
            }
        }
        if !settled {
            correct_parallax(
                &self.blob0,
                &mut self.final_mask,
                &mut self.blob_h,
                roi,
                &self.view,
                pose.as_ref(),
                rim,
            )?;
        }
        let contour = largest_contour(&self.final_mask, roi)?.ok_or(PerceptionError::NoDough {
            min_area_cm2: self.cfg.min_blob_area * 1e4,
        })?;
        let thickness = top;

        lap(&mut self.trace, 4);
        // Edge check on the corrected outline: the parallax of a thick dough must not make a dough
        // 5 mm from the edge look like it touches it.
        // (final_mask is empty outside the box.)
        cvcore::bitwise_and(
            &Mat::roi(&self.final_mask, roi)?,
            &Mat::roi(&self.edge_zone, roi)?,
            &mut self.tmp,
            &cvcore::no_array(),
        )?;
        if cvcore::count_non_zero(&self.tmp)? > 0 {
            return Err(PerceptionError::TouchesEdge {
                margin_mm: self.cfg.plate.edge_margin * 1e3,
            });
        }

        let pts: Vec<[f64; 2]> = contour.iter().map(|p| [p.x as f64, p.y as f64]).collect();
        let area_px = count_in(&self.final_mask, roi)? as f64;
        // Described on the box (the mask is empty outside it): the same pixels, the view shifted.
        let stride = self.final_mask.step1(0)?;
        let (bx, by) = (roi.x.max(0) as usize, roi.y.max(0) as usize);
        let mask = MaskView {
            data: &self.final_mask.data_bytes()?[by * stride + bx..],
            width: roi.width.max(0) as usize,
            height: roi.height.max(0) as usize,
            stride,
        };
        let sub = TopView {
            x_left: self.view.x_left + bx as f64 * self.view.res,
            y_top: self.view.y_top - by as f64 * self.view.res,
            nx: mask.width,
            ny: mask.height,
            ..self.view
        };
        let local: Vec<[f64; 2]> = pts
            .iter()
            .map(|p| [p[0] - bx as f64, p[1] - by as f64])
            .collect();
        let shape = describe(&mask, &sub, &local, self.cfg.n_radii, thickness)
            .map_err(|e| PerceptionError::BadFrame(format!("describing the dough: {e}")))?;
        let mut hull = Vector::<Point>::new();
        imgproc::convex_hull(&contour, &mut hull, false, true)?;
        let hull_area = imgproc::contour_area(&hull, false)?;
        let convexity = if hull_area > 0.0 {
            (imgproc::contour_area(&contour, false)? / hull_area).min(1.0)
        } else {
            0.0
        };
        self.trace.contour = pts;
        lap(&mut self.trace, 5);
        Ok(Observation {
            shape,
            area: area_px * px_area,
            quality: Quality {
                markers_used: markers.len(),
                marker_ids: markers.iter().map(|m| m.0).collect(),
                reprojection_error_px: reproj,
                mask_area_px: area_px,
                convexity,
                thickness_from_depth: from_depth,
            },
        })
    }

    /// Plate markers found in the frame: id and the four corners (ArUco order) on the full image.
    fn detect_markers(&mut self, scale: f64) -> Result<Vec<MarkerCorners>, PerceptionError> {
        let mut corners = Vector::<Vector<Point2f>>::new();
        let mut ids = Vector::<i32>::new();
        let mut rejected = Vector::<Vector<Point2f>>::new();
        aruco::detect_markers(
            &self.small,
            &self.dict,
            &mut corners,
            &mut ids,
            &self.params,
            &mut rejected,
        )?;
        let mut out: Vec<MarkerCorners> = Vec::new();
        let mut seen = std::collections::HashMap::<u32, usize>::new();
        for (i, id) in ids.iter().enumerate() {
            if id < 0 || !self.cfg.plate.markers.iter().any(|m| m.id == id as u32) {
                continue;
            }
            *seen.entry(id as u32).or_default() += 1;
            let c = corners.get(i)?;
            let mut pts = Vector::<Point2f>::new();
            for p in c.iter() {
                // Corner coordinates scale about pixel centres: (x + 0.5) / s - 0.5.
                pts.push(Point2f::new(
                    ((p.x as f64 + 0.5) / scale - 0.5) as f32,
                    ((p.y as f64 + 0.5) / scale - 0.5) as f32,
                ));
            }
            imgproc::corner_sub_pix(
                &self.gray,
                &mut pts,
                Size::new(4, 4),
                Size::new(-1, -1),
                cvcore::TermCriteria::new(
                    cvcore::TermCriteria_COUNT + cvcore::TermCriteria_EPS,
                    30,
                    0.01,
                )?,
            )?;
            let mut q = [[0.0; 2]; 4];
            for (j, p) in pts.iter().take(4).enumerate() {
                q[j] = [p.x as f64, p.y as f64];
            }
            out.push((id as u32, q));
        }
        // A marker id seen twice is a reflection or a second plate: neither copy can be trusted.
        out.retain(|m| seen[&m.0] == 1);
        out.sort_by_key(|m| m.0);
        Ok(out)
    }

    /// Least-squares homography image -> plate over all corners, and its RMS reprojection error
    /// in image pixels.
    fn homography(
        &self,
        markers: &[MarkerCorners],
    ) -> Result<(Matrix3<f64>, f64), PerceptionError> {
        let mut img = Vector::<cvcore::Point2d>::new();
        let mut plate = Vector::<cvcore::Point2d>::new();
        for (id, c) in markers {
            let Some(m) = self.cfg.plate.markers.iter().find(|m| m.id == *id) else {
                continue;
            };
            let pc = self.cfg.plate.marker_corners(m);
            for j in 0..4 {
                img.push(cvcore::Point2d::new(c[j][0], c[j][1]));
                plate.push(cvcore::Point2d::new(pc[j][0], pc[j][1]));
            }
        }
        let hm = calib3d::find_homography(&img, &plate, &mut cvcore::no_array(), 0, 3.0)?;
        if hm.rows() != 3 || hm.cols() != 3 {
            return Err(PerceptionError::BadFrame(
                "the marker corners give no homography (degenerate layout)".into(),
            ));
        }
        let h = Matrix3::from_fn(|r, c| *hm.at_2d::<f64>(r as i32, c as i32).unwrap_or(&f64::NAN));
        let Some(hinv) = h.try_inverse() else {
            return Err(PerceptionError::BadFrame("singular homography".into()));
        };
        let mut sum = 0.0;
        for i in 0..img.len() {
            let p = plate.get(i)?;
            let q = img.get(i)?;
            let v = hinv * Vector3::new(p.x, p.y, 1.0);
            sum += (v.x / v.z - q.x).powi(2) + (v.y / v.z - q.y).powi(2);
        }
        Ok((h, (sum / img.len() as f64).sqrt()))
    }

    /// The plate plane from depth at bare-plate top-view pixels (not dough, not markers, not the
    /// edge band), every 4 mm.
    fn plate_plane(
        &self,
        d: &DepthView,
        pose: &Pose,
        k: &Pinhole,
    ) -> Result<Option<crate::depth::Plane>, PerceptionError> {
        let step = ((0.004 / self.view.res).round() as usize).max(1);
        // Dough is looked for on the coarse mask (mask0), a guard of 10 mm around it.
        let guard = ((0.01 / self.coarse.res).round() as i64).max(1);
        let mask = self.mask0.data_bytes()?;
        let zone = self.edge_zone.data_bytes()?;
        let (nx, ny) = (self.view.nx, self.view.ny);
        let (cx, cy) = (self.coarse.nx, self.coarse.ny);
        let near_dough = |i: usize, j: usize| {
            let (i, j) = (i / COARSE as usize, j / COARSE as usize);
            for (di, dj) in [(0, 0), (guard, 0), (-guard, 0), (0, guard), (0, -guard)] {
                let (a, b) = (i as i64 + di, j as i64 + dj);
                if a >= 0
                    && b >= 0
                    && (a as usize) < cx
                    && (b as usize) < cy
                    && mask[b as usize * cx + a as usize] != 0
                {
                    return true;
                }
            }
            false
        };
        let mut pts = Vec::new();
        for j in (0..ny).step_by(step) {
            for i in (0..nx).step_by(step) {
                if zone[j * nx + i] != 0 || near_dough(i, j) {
                    continue;
                }
                let p = self.view.to_plate(i as f64, j as f64);
                let Some(uv) = pose.project(Vector3::new(p[0], p[1], 0.0)) else {
                    continue;
                };
                if let Some(z) = d.at(uv[0], uv[1]) {
                    pts.push(k.backproject(uv[0], uv[1], z));
                }
            }
        }
        Ok(if pts.len() >= 50 {
            fit_plane(&pts)
        } else {
            None
        })
    }
}

/// `final_mask` = `blob0` AND (`blob0` mapped from z = 0 to z = h), written on the box `roi` only:
/// `blob0` is empty outside it and `final_mask` must be too (the caller zeroes it once a frame).
fn correct_parallax(
    blob0: &Mat,
    final_mask: &mut Mat,
    blob_h: &mut Mat,
    roi: cvcore::Rect,
    view: &TopView,
    pose: Option<&Pose>,
    h: f64,
) -> Result<(), PerceptionError> {
    let src = Mat::roi(blob0, roi)?;
    let mut dst = Mat::roi_mut(final_mask, roi)?;
    let Some(p) = pose else {
        src.copy_to(&mut dst)?;
        return Ok(());
    };
    let c = p.centre();
    if !(h > 0.0 && c.z > h * 1.5) {
        src.copy_to(&mut dst)?;
        return Ok(());
    }
    // A point at height h seen at top-view pixel q on the plate really lies above
    // n + (q - n) (Z - h) / Z; the top-h mask at pixel x reads blob0 at n + (x - n) Z / (Z - h).
    // Only the blob's bounding box can be non-zero (the scaling maps outward from the nadir
    // and blob0 is empty outside the box), so the work is done on that box alone.
    let kk = c.z / (c.z - h);
    let n = view.to_px(c.x, c.y);
    let (nx, ny) = (n[0] - roi.x as f64, n[1] - roi.y as f64);
    let m = Mat::from_slice_2d(&[[kk, 0.0, (1.0 - kk) * nx], [0.0, kk, (1.0 - kk) * ny]])?;
    imgproc::warp_affine(
        &src,
        blob_h,
        &m,
        Size::new(roi.width, roi.height),
        imgproc::INTER_NEAREST | imgproc::WARP_INVERSE_MAP,
        cvcore::BORDER_CONSTANT,
        Scalar::all(0.0),
    )?;
    cvcore::bitwise_and(&src, &*blob_h, &mut dst, &cvcore::no_array())?;
    Ok(())
}

/// `m` as a zeroed `rows x cols` 8-bit mask, reusing its buffer when the size is right.
fn zeroed(m: &mut Mat, rows: i32, cols: i32) -> Result<(), PerceptionError> {
    if m.rows() == rows && m.cols() == cols && m.typ() == cvcore::CV_8UC1 {
        m.set_to(&Scalar::all(0.0), &cvcore::no_array())?;
    } else {
        *m = Mat::new_rows_cols_with_default(rows, cols, cvcore::CV_8UC1, Scalar::all(0.0))?;
    }
    Ok(())
}

/// Non-zero pixels of `m` inside `roi`.
fn count_in(m: &Mat, roi: cvcore::Rect) -> Result<i32, PerceptionError> {
    Ok(cvcore::count_non_zero(&Mat::roi(m, roi)?)?)
}

/// Where [`dough_heights`] looks heights up: the depth image seen by the camera at `pose`, heights
/// measured above `plane`.
struct HeightLookup<'a> {
    view: &'a TopView,
    d: &'a DepthView<'a>,
    pose: &'a Pose,
    plane: &'a crate::depth::Plane,
}

/// Median heights above the plate plane of the dough's top face over the top-view pixels of
/// `mask`, on the 2 mm grid of the whole view: `.0` over the interior (at least `INTERIOR[0]`
/// metres inside the outline), looked up in the image where a point at height `top_prior` above
/// them projects; `.1`, when `rim_prior` is given, over the band between `RIM[0]` and `RIM[1]`
/// inside the outline, looked up at height `rim_prior`. `None` for fewer than 20 readings.
///
/// Only `roi` is visited (the mask is empty outside it); the sample grid is the whole view's, so
/// the result does not depend on where the box starts. `buf` holds the samples between calls.
fn dough_heights(
    mask: &Mat,
    roi: cvcore::Rect,
    q: &HeightLookup,
    top_prior: f64,
    rim_prior: Option<f64>,
    buf: &mut [Vec<f64>; 2],
) -> Result<(Option<f64>, Option<f64>), PerceptionError> {
    let data = mask.data_bytes()?;
    let stride = mask.step1(0)?;
    let view = q.view;
    let (nx, ny) = (view.nx as i64, view.ny as i64);
    let step = ((0.002 / view.res).round() as i64).max(1);
    let inset = ((INTERIOR[0] / view.res).round() as i64).max(1);
    let rim_inset = ((RIM[0] / view.res).round() as i64).max(1);
    let rim_outer = (RIM[1] / view.res).round() as i64;
    let inside = |i: i64, j: i64| {
        i >= 0 && j >= 0 && i < nx && j < ny && data[j as usize * stride + i as usize] != 0
    };
    let cross = |a: i64, b: i64, r: i64| {
        inside(a + r, b) && inside(a - r, b) && inside(a, b + r) && inside(a, b - r)
    };
    let lookup = |x: f64, y: f64, h: f64, out: &mut Vec<f64>| {
        if let Some(uv) = q.pose.project(Vector3::new(x, y, h)) {
            if let Some(z) = q.d.at(uv[0], uv[1]) {
                out.push(q.plane.height(&q.pose.k.backproject(uv[0], uv[1], z)));
            }
        }
    };
    let [top, rim] = buf;
    top.clear();
    rim.clear();
    // First grid line at or after the box's first row / column.
    let first = |lo: i32| (lo.max(0) as i64 + step - 1) / step * step;
    let (i_end, j_end) = (
        ((roi.x + roi.width) as i64).min(nx),
        ((roi.y + roi.height) as i64).min(ny),
    );
    let mut b = first(roi.y);
    while b < j_end {
        let mut a = first(roi.x);
        while a < i_end {
            if inside(a, b) {
                let p = view.to_plate(a as f64, b as f64);
                if cross(a, b, inset) {
                    lookup(p[0], p[1], top_prior, top);
                }
                if let Some(h) = rim_prior {
                    if cross(a, b, rim_inset) && !cross(a, b, rim_outer) {
                        lookup(p[0], p[1], h, rim);
                    }
                }
            }
            a += step;
        }
        b += step;
    }
    let med = |v: &mut Vec<f64>| (v.len() >= 20).then(|| interquartile_mean(v).max(0.0));
    Ok((med(top), med(rim)))
}

/// Exactly one plausible blob in `mask`: its contour, or the failure.
fn one_blob(mask: &Mat, min_blob_area: f64, res: f64) -> Result<Vector<Point>, PerceptionError> {
    let mut contours = Vector::<Vector<Point>>::new();
    imgproc::find_contours(
        mask,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_NONE,
        Point::new(0, 0),
    )?;
    let min_px = min_blob_area / (res * res);
    let mut blobs = Vec::new();
    for c in contours.iter() {
        if imgproc::contour_area(&c, false)? >= min_px {
            blobs.push(c);
        }
    }
    let min_area_cm2 = min_blob_area * 1e4;
    match blobs.len() {
        0 => Err(PerceptionError::NoDough { min_area_cm2 }),
        1 => Ok(blobs.pop().unwrap_or_default()),
        count => Err(PerceptionError::SeveralBlobs {
            count,
            min_area_cm2,
        }),
    }
}

/// The outer contour (in whole-mask pixels) of the largest blob of `mask`, which is empty outside
/// `roi`.
fn largest_contour(
    mask: &Mat,
    roi: cvcore::Rect,
) -> Result<Option<Vector<Point>>, PerceptionError> {
    let mut contours = Vector::<Vector<Point>>::new();
    imgproc::find_contours(
        &Mat::roi(mask, roi)?,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_NONE,
        Point::new(roi.x, roi.y),
    )?;
    let mut best: Option<(f64, Vector<Point>)> = None;
    for c in contours.iter() {
        let a = imgproc::contour_area(&c, false)?;
        if best.as_ref().is_none_or(|b| a > b.0) {
            best = Some((a, c));
        }
    }
    Ok(best.map(|b| b.1))
}

fn fill_contour(dst: &mut Mat, c: &Vector<Point>, offset: Point) -> Result<(), PerceptionError> {
    let mut cs = Vector::<Vector<Point>>::new();
    cs.push(c.clone());
    imgproc::draw_contours(
        dst,
        &cs,
        0,
        Scalar::all(255.0),
        -1,
        imgproc::LINE_8,
        &cvcore::no_array(),
        i32::MAX,
        offset,
    )?;
    Ok(())
}

/// `out` = `raw` opened then closed with `kernel` (specks off, pinholes filled); `tmp` between.
fn clean_mask(
    raw: &Mat,
    tmp: &mut Mat,
    out: &mut Mat,
    kernel: &Mat,
) -> Result<(), PerceptionError> {
    let border = imgproc::morphology_default_border_value()?;
    imgproc::morphology_ex(
        raw,
        tmp,
        imgproc::MORPH_OPEN,
        kernel,
        Point::new(-1, -1),
        1,
        cvcore::BORDER_CONSTANT,
        border,
    )?;
    imgproc::morphology_ex(
        &*tmp,
        out,
        imgproc::MORPH_CLOSE,
        kernel,
        Point::new(-1, -1),
        1,
        cvcore::BORDER_CONSTANT,
        border,
    )?;
    Ok(())
}

fn mat3(m: &Matrix3<f64>) -> Result<Mat, PerceptionError> {
    Ok(Mat::from_slice_2d(&[
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ])?)
}

/// Camera pose from the image -> plate homography and the intrinsics (Zhang's decomposition of
/// the plate -> image homography K [r1 r2 t], re-orthonormalised). `None` when degenerate.
fn pose_from_homography(h_ip: &Matrix3<f64>, k: Pinhole) -> Option<Pose> {
    let h_pi = h_ip.try_inverse()?;
    let kmat = Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
    let m = kmat.try_inverse()? * h_pi;
    let (m1, m2, m3) = (
        m.column(0).into_owned(),
        m.column(1).into_owned(),
        m.column(2).into_owned(),
    );
    let mut lambda = 2.0 / (m1.norm() + m2.norm());
    // The plate origin must be in front of the camera.
    if m3.z * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = m1 * lambda;
    let r2 = m2 * lambda;
    let t = m3 * lambda;
    let r3 = r1.cross(&r2);
    let raw = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = raw.svd(true, true);
    let r = svd.u? * svd.v_t?;
    if !(r.determinant() > 0.0 && t.iter().all(|v| v.is_finite())) {
        return None;
    }
    Some(Pose { r, t, k })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pose_of_a_synthetic_homography_is_recovered() {
        // Camera 0.6 m above the plate centre, tilted 30 degrees about x.
        let k = Pinhole::new([1000.0, 1000.0, 640.0, 480.0]);
        let a = 30f64.to_radians();
        // Rows: camera axes in D (x right = +x, y down, z forward toward the plate).
        let r = Matrix3::new(
            1.0,
            0.0,
            0.0,
            0.0,
            -a.cos(),
            -a.sin(),
            0.0,
            a.sin(),
            -a.cos(),
        );
        let c = Vector3::new(0.0, -0.6 * a.sin(), 0.6 * a.cos());
        let t = -(r * c);
        let kmat = Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
        let h_pi =
            kmat * Matrix3::from_columns(&[r.column(0).into_owned(), r.column(1).into_owned(), t]);
        let h_ip = h_pi.try_inverse().unwrap() * 3.7; // any scale
        let p = pose_from_homography(&h_ip, k).unwrap();
        assert!((p.centre() - c).norm() < 1e-9, "{:?}", p.centre());
        let uv = p.project(Vector3::new(0.0, 0.0, 0.0)).unwrap();
        assert!((uv[0] - 640.0).abs() < 1e-6 && (uv[1] - 480.0).abs() < 1e-6);
    }

    #[test]
    fn a_config_with_an_unknown_dictionary_or_bad_resolution_is_refused() {
        let mut cfg = PerceptionConfig::default();
        cfg.plate.marker_dictionary = "DICT_NOPE".into();
        let e = Perception::new(cfg).unwrap_err();
        assert!(e.to_string().contains("DICT_NOPE"), "{e}");
        let mut cfg = PerceptionConfig::default();
        cfg.plate.top_view_resolution = 0.0;
        assert!(Perception::new(cfg).is_err());
        let cfg = PerceptionConfig {
            n_radii: 200,
            ..PerceptionConfig::default()
        };
        assert!(Perception::new(cfg).is_err());
    }

    #[test]
    fn a_frame_with_short_buffers_is_a_bad_frame() {
        let mut p = Perception::new(PerceptionConfig::default()).unwrap();
        let color = vec![0u8; 100];
        let f = FrameView {
            width: 64,
            height: 48,
            color: &color,
            order: ChannelOrder::Rgb,
            depth_mm: None,
            intrinsics: None,
        };
        let e = p.process(&f).unwrap_err();
        assert_eq!(e.status(), ipc_schema::PerceptionStatus::BadFrame);
        assert!(e.to_string().contains("colour buffer has 100 bytes"), "{e}");
        let color = vec![0u8; 64 * 48 * 3];
        let depth = vec![0u16; 10];
        let f = FrameView {
            depth_mm: Some(&depth),
            color: &color,
            ..f
        };
        assert!(p
            .process(&f)
            .unwrap_err()
            .to_string()
            .contains("depth buffer"));
    }

    #[test]
    fn a_blank_frame_has_no_plate() {
        let mut p = Perception::new(PerceptionConfig::default()).unwrap();
        let color = vec![128u8; 320 * 240 * 3];
        let f = FrameView {
            width: 320,
            height: 240,
            color: &color,
            order: ChannelOrder::Rgb,
            depth_mm: None,
            intrinsics: None,
        };
        assert!(matches!(p.process(&f), Err(PerceptionError::NoPlate)));
    }
}
