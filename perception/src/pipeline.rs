//! The per-frame pipeline: colour (+ depth) frame -> dough state in D, or a typed failure.
//!
//! 1. Overexposure: too many clipped pixels and the colours cannot be trusted.
//! 2. ArUco `DICT_4X4_50` markers, detected on a half-size image (4x fewer pixels, the markers are
//!    still ~30 px wide) and their corners refined on the full image.
//! 3. Homography image -> plate from all corners found (>= 3 markers = 12 points), with its
//!    reprojection error; the camera pose follows from it and the intrinsics.
//! 4. Warp (nearest-neighbour) to a coarse top view of the whole plate (plate frame D, twice
//!    `top_view_resolution`): clipped-white share, HSV segmentation, opening + closing, exactly
//!    one blob of plausible size.
//! 5. Warp the blob's box (+4 mm) alone to the metric top view (`top_view_resolution` m/px) and
//!    segment it the same way: the dough is the largest blob there. Only the band of 4 mm either
//!    side of the coarse outline is warped and tested ([`crate::warp`], one pass); inside it is
//!    dough, outside not. A fine outline that leaves the band's middle has the whole box done.
//! 6. Parallax: the homography is exact on the plate (z = 0) only. Seen from a tilted camera the
//!    top face of a dough of thickness h lands farther out than its base; the silhouette mapped to
//!    z = 0 contains the base outline, mapped to z = h it contains the top outline. For a slab both
//!    are the outline S, so S = (silhouette at z = 0) AND (silhouette at z = h); between the two
//!    planes a pinhole view is a scaling about the camera's nadir by Z / (Z - h), one
//!    nearest-neighbour pass over the blob's box.
//! 7. Describe: centroid, theta, radii ([`crate::describe`]); thickness from depth
//!    ([`crate::depth`]) or dough volume / area, iterated with step 6.
//!
//! Buffers are kept across frames, so the steady state re-allocates only OpenCV's own temporaries
//! (and the fine box's buffers when its size changes).

use crate::depth::{fit_plane, interquartile_mean, DepthView, Pinhole};
use crate::describe::{describe, MaskView, TopView};
use crate::warp::{warp_row, ColourImage, DoughColour};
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

/// Smallest marker perimeter searched, as a rate of the half-size image's larger side (13 px at
/// 640 x 480: the far markers of a shallow view).
const MIN_MARKER_PERIMETER_RATE: f64 = 0.02;
/// Largest, likewise (OpenCV's default).
const MAX_MARKER_PERIMETER_RATE: f64 = 4.0;

/// Half-width of the band around the coarse outline where the fine view is looked at, coarse
/// pixels (4 mm, chessboard): the band's middle plus the reach of the mask clean-up (opening and
/// closing with a 3x3 kernel: 4 fine pixels, 2 coarse).
const BAND_PX: usize = 4;
/// Half-width of the band's middle, coarse pixels: where the fine outline must lie for the band's
/// mask to be the whole box's there (a coarse outline is off by a pixel or so).
const SAFE_PX: usize = 2;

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
    /// Largest share of the dough blob's area that the other plausible blobs may hold together
    /// and still be fragments of it (a strip torn off by a pass, a dropped piece): within it the
    /// largest blob is the dough and the rest are counted in [`Quality::fragments`]; beyond it
    /// which blob is the dough would be a guess, and the frame is [`PerceptionError::SeveralBlobs`].
    pub max_fragment_share: f64,
    /// Image scale at which markers are searched (1 = full size).
    pub marker_search_scale: f64,
    /// Intrinsics assumed for frames that carry none, at `default_size` (scaled to the frame).
    pub default_intrinsics: [f64; 4],
    /// Image size `default_intrinsics` belongs to.
    pub default_size: [u32; 2],
    /// Track the plate across the frames of one stream: search the markers only near where the
    /// last frame's homography puts them, and search the whole frame when that finds fewer
    /// markers than the last frame or than `min_markers`, or when the fit is off by more than
    /// `track_max_reprojection_px`. Off: every frame is searched whole.
    pub track_plate: bool,
    /// Margin around a marker's predicted corners searched on a tracked frame, full-size image
    /// pixels: how far the image may move between two frames (the camera's neck) and still be
    /// tracked.
    pub track_margin_px: f64,
    /// Largest reprojection error of a tracked frame's homography, pixels; above it the frame is
    /// searched whole (a marker found in its window but displaced, or a wrong fit).
    pub track_max_reprojection_px: f64,
    /// Largest reprojection error of a whole-frame homography, pixels. Above it the fit leaves
    /// out, in turn, each marker (while `min_markers` remain) and keeps the best subset within
    /// the bound; with none, the frame is refused ([`PerceptionError::MarkersDisagree`]) instead
    /// of warped through a wrong plate.
    pub max_reprojection_px: f64,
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
            // A torn strip or a dropped piece is a small part of the dough, two doughs side by
            // side are of comparable size (the test scene of two pieces: 64 %); a quarter lies
            // between the two.
            max_fragment_share: 0.25,
            marker_search_scale: 0.5,
            default_intrinsics: cam.intrinsics,
            default_size: [cam.width, cam.height],
            track_plate: true,
            // About a marker width at the head camera's distance (a 4 cm marker is ~60 px wide):
            // ten times what the plate moves in the image between two frames at 30 Hz while the
            // neck turns at 10 deg/s, and four windows of ~190 px a side are a tenth of the frame
            // (120 px: 0.3 ms more per frame, single-threaded).
            track_margin_px: 64.0,
            // The accuracy scenes fit at 0.1-0.4 px; a full search of a sound view stays below 1.
            track_max_reprojection_px: 1.0,
            // The tracked frames' bound: a full search of a sound view fits below 1 px (the
            // accuracy scenes at 0.1-0.4 px). Four markers absorb less of one marker's error
            // than three: one marker 1 cm off gives 4.3 px with four, while with three fitted
            // another marker 1.2 cm off still gives only 1.7 px (and radii 4 mm off), which a
            // bound of 2 px would have let through.
            max_reprojection_px: 1.0,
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
    /// Other plausible blobs on the plate, smaller than the dough by
    /// [`PerceptionConfig::max_fragment_share`] together (0 for one blob): not described, not in
    /// `area`.
    pub fragments: usize,
    /// Their area, m^2 (coarse top view).
    pub fragment_area: f64,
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

/// How the last frame's markers were searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlateSearch {
    /// The whole frame: the first frame of a stream, tracking off, or the frame after one where
    /// the plate was not found.
    #[default]
    Full,
    /// Only the windows around the markers the last frame's homography predicts.
    Tracked,
    /// The windows, then the whole frame: the windows gave fewer markers than needed or than the
    /// last frame, or a fit above `track_max_reprojection_px`.
    TrackLost,
}

/// What a tracked frame starts from: the last frame's plate.
#[derive(Debug, Clone, Copy)]
struct PlateTrack {
    /// Frame size it was found in.
    size: (usize, usize),
    /// Image -> plate homography.
    h_ip: Matrix3<f64>,
    /// Markers it was fitted to.
    markers: usize,
}

/// What the last frame went through, for the debug picture.
#[derive(Debug, Default)]
pub struct Trace {
    /// Detected marker corners (full image) and ids.
    pub markers: Vec<MarkerCorners>,
    /// Top-view contour of the final blob, pixels.
    pub contour: Vec<[f64; 2]>,
    /// Microseconds spent in each stage, in the order of [`STAGES`].
    pub stage_us: [f64; 6],
    /// How the markers were searched.
    pub plate_search: PlateSearch,
    /// Whether the fine view was looked at whole (its box or the whole view), not only in the
    /// band around the coarse outline.
    pub dense_fine_view: bool,
}

/// Camera pose from the homography: rotation plate -> camera and translation (X_c = R X_d + t).
#[derive(Debug, Clone, Copy)]
struct Pose {
    r: Matrix3<f64>,
    t: Vector3<f64>,
    k: Pinhole,
}

impl Pose {
    /// Image point of `p` (in D). The per-frame loops project rows of points incrementally
    /// instead (`HeightLookup::row`); this is the reference they follow, checked in the tests.
    #[cfg(test)]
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
    /// The plane fit's 4 mm sample grid outside the edge zone, fixed by the plate: rows
    /// `(j, range in plate_grid_cols)`, so a frame does not read `edge_zone` at every sample.
    plate_grid_rows: GridRows,
    /// Columns of the rows of `plate_grid_rows`.
    plate_grid_cols: Vec<usize>,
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
    /// HSV, raw dough mask and morphology temporary of the coarse view and of the fine box:
    /// one set each, so that neither is reallocated at the other's size twice a frame.
    coarse_hsv: Mat,
    coarse_raw: Mat,
    coarse_tmp: Mat,
    fine_raw: Mat,
    fine_tmp: Mat,
    mask0: Mat,
    blob0: Mat,
    /// Where `blob0` may be non-zero.
    blob0_dirty: cvcore::Rect,
    /// Source column of each box column of the parallax scaling, kept across frames.
    cols: Vec<usize>,
    final_mask: Mat,
    /// Where `final_mask` may be non-zero.
    final_dirty: cvcore::Rect,
    /// Bounding box of the dough blob in the top view (+4 px).
    roi: cvcore::Rect,
    /// Height samples of the interior and the rim, kept across frames.
    heights: [Vec<f64>; 2],
    /// Bare-plate points of the plane fit, kept across frames.
    plane_pts: Vec<Vector3<f64>>,
    /// Clipped pixels of the half-size image.
    small_tmp: Mat,
    /// The last frame's plate, when it was found (a hint where to look, never a result).
    track: Option<PlateTrack>,
    /// The dough's colour for RGB and for BGR frames.
    colour_rgb: DoughColour,
    colour_bgr: DoughColour,
    /// The band around the coarse outline, this frame's.
    band: CoarseBand,
    /// Look at the whole fine box on every frame (the reference the band is tested against).
    dense_fine_view_only: bool,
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
        params.set_min_marker_perimeter_rate(MIN_MARKER_PERIMETER_RATE);
        params.set_max_marker_perimeter_rate(MAX_MARKER_PERIMETER_RATE);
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
        let (plate_grid_rows, plate_grid_cols) = plate_grid(&view, &edge_zone)?;
        // Coarse pixel (i, j) covers fine pixels 2i..2i+1, 2j..2j+1 (one more column or row of
        // table when the fine view's size is odd).
        let coarse = TopView {
            res: view.res * COARSE as f64,
            nx: view.nx.div_ceil(COARSE as usize),
            ny: view.ny.div_ceil(COARSE as usize),
            ..view
        };
        let hsv = cfg.plate.dough_hsv.clone();
        Ok(Perception {
            cfg,
            view,
            coarse,
            plate_px,
            plate_grid_rows,
            plate_grid_cols,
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
            coarse_hsv: Mat::default(),
            coarse_raw: Mat::default(),
            coarse_tmp: Mat::default(),
            fine_raw: Mat::default(),
            fine_tmp: Mat::default(),
            mask0: Mat::default(),
            blob0: Mat::default(),
            blob0_dirty: cvcore::Rect::default(),
            cols: Vec::new(),
            final_mask: Mat::default(),
            final_dirty: cvcore::Rect::default(),
            roi: cvcore::Rect::default(),
            heights: [Vec::new(), Vec::new()],
            plane_pts: Vec::new(),
            small_tmp: Mat::default(),
            track: None,
            colour_rgb: DoughColour::new(hsv.low, hsv.high, ChannelOrder::Rgb),
            colour_bgr: DoughColour::new(hsv.low, hsv.high, ChannelOrder::Bgr),
            band: CoarseBand::default(),
            dense_fine_view_only: false,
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

    /// The last frame's fine top view of the dough's box (in the frame's channel order; black
    /// away from the outline unless the whole box was looked at, see
    /// [`Trace::dense_fine_view`]) with the box in top-view pixels, and the final dough mask (the
    /// whole top view).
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

    /// Forgets the last frame's plate: the next frame is searched whole (a new stream, or a
    /// jump in the one fed).
    pub fn reset_tracking(&mut self) {
        self.track = None;
    }

    /// Runs the pipeline on one frame (of a stream: with `track_plate`, the markers are searched
    /// near where the last frame had them first).
    pub fn process(&mut self, f: &FrameView) -> Result<Observation, PerceptionError> {
        self.trace = Trace::default();
        self.top_transform = None;
        // Taken now, put back only once this frame's own markers gave a homography: a frame that
        // fails before that leaves nothing for the next to start from.
        let prior = self.track.take().filter(|_| self.cfg.track_plate);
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
            &mut self.small_tmp,
            249.0,
            255.0,
            imgproc::THRESH_BINARY,
        )?;
        let sat = cvcore::count_non_zero(&self.small_tmp)? as f64 / self.small.total() as f64;
        if sat > self.cfg.max_saturated_frame_fraction {
            return Err(PerceptionError::Overexposed {
                percent: 100.0 * sat,
                limit: 100.0 * self.cfg.max_saturated_frame_fraction,
            });
        }

        lap(&mut self.trace, 0);
        // 2./3. Markers and homography (the fit decides whether a tracked search holds).
        let (markers, h_ip, reproj) = self.locate_plate(scale, (w, h), prior)?;
        self.track = Some(PlateTrack {
            size: (w, h),
            h_ip,
            markers: markers.len(),
        });
        lap(&mut self.trace, 1);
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
        // Nearest-neighbour: the coarse view only finds the one blob, its box, the clipped share
        // and the bare plate; the outline is measured on the fine view, bilinear. Its 1 mm
        // pixels sample the ~0.6 mm image pixels sparsely either way, and nearest costs about
        // half of bilinear (0.5 -> 0.3 ms). On the accuracy scenes the states moved by ~1 um
        // (thickness, via the plane fit's bare-plate samples), both ways.
        imgproc::warp_perspective(
            &color,
            &mut self.coarse_top,
            &mat3(&t_coarse)?,
            Size::new(self.coarse.nx as i32, self.coarse.ny as i32),
            imgproc::INTER_NEAREST,
            cvcore::BORDER_CONSTANT,
            Scalar::all(0.0),
        )?;
        lap(&mut self.trace, 2);
        imgproc::cvt_color(&self.coarse_top, &mut self.coarse_hsv, hsv_code, 0)?;
        // Clipped white on the plate (low saturation, value at the top): edge pixels that mix
        // dough and clipped plate shift the outline, so such a frame is refused.
        cvcore::in_range(
            &self.coarse_hsv,
            &Scalar::new(0.0, 0.0, 250.0, 0.0),
            &Scalar::new(180.0, 40.0, 255.0, 0.0),
            &mut self.coarse_tmp,
        )?;
        let clipped = cvcore::count_non_zero(&self.coarse_tmp)? as f64 * (COARSE * COARSE) as f64
            / self.plate_px;
        if clipped > self.cfg.max_saturated_fraction {
            return Err(PerceptionError::Overexposed {
                percent: 100.0 * clipped,
                limit: 100.0 * self.cfg.max_saturated_fraction,
            });
        }
        cvcore::in_range(&self.coarse_hsv, &lo, &hi, &mut self.coarse_raw)?;
        clean_mask(
            &self.coarse_raw,
            &mut self.coarse_tmp,
            &mut self.mask0,
            &self.kernel,
        )?;
        let (coarse_blob, fragments) = one_blob(
            &self.mask0,
            self.cfg.min_blob_area,
            self.cfg.max_fragment_share,
            self.coarse.res,
        )?;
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
        // Where the fine outline can be: the band of `BAND_PX` coarse pixels either side of the
        // coarse blob's outline. Inside it the fine mask is dough, outside not; only the band
        // is warped and tested.
        self.coarse_band(&coarse_blob, cb)?;
        let image = ColourImage {
            data: &f.color[..w * h * 3],
            width: w,
            height: h,
        };
        let colour = match f.order {
            ChannelOrder::Rgb => &self.colour_rgb,
            ChannelOrder::Bgr => &self.colour_bgr,
        };
        let mut fr = fr;
        let mut dense = self.dense_fine_view_only;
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
            // The inverse map as warpPerspective takes it (cv::invert of the forward map).
            let mut inv = Mat::default();
            cvcore::invert(&mat3(&(shift * t_fine))?, &mut inv, cvcore::DECOMP_LU)?;
            let mut m = [0.0; 9];
            for (i, v) in m.iter_mut().enumerate() {
                *v = *inv.at_2d::<f64>(i as i32 / 3, i as i32 % 3)?;
            }
            sized(&mut self.top, fr.height, fr.width, cvcore::CV_8UC3)?;
            sized(&mut self.fine_raw, fr.height, fr.width, cvcore::CV_8UC1)?;
            {
                let rgb = self.top.data_bytes_mut()?;
                let raw = self.fine_raw.data_bytes_mut()?;
                let (bw, bh) = (fr.width as usize, fr.height as usize);
                for y in 0..bh {
                    let (rgb, raw) = (
                        &mut rgb[y * bw * 3..(y + 1) * bw * 3],
                        &mut raw[y * bw..(y + 1) * bw],
                    );
                    if dense {
                        warp_row(&image, &m, y, 0, bw, colour, rgb, raw);
                        continue;
                    }
                    // Runs of one class along the row, a coarse pixel (COARSE fine ones) at a
                    // time; off the band's box, far outside.
                    let (codes, ox) = self.band.row(fr.y as usize + y);
                    let cx0 = fr.x as usize / COARSE as usize;
                    let class = |cx: usize| {
                        cx.checked_sub(ox)
                            .and_then(|i| codes.get(i))
                            .map_or(0, |&c| c & (INSIDE | OUTLINE))
                    };
                    let last = (fr.x as usize + bw - 1) / COARSE as usize;
                    let fine =
                        |cx: usize| (cx * COARSE as usize).saturating_sub(fr.x as usize).min(bw);
                    let mut cx = cx0;
                    while cx <= last {
                        let c = class(cx);
                        let mut cy = cx + 1;
                        while cy <= last && class(cy) == c {
                            cy += 1;
                        }
                        let (a, b) = (fine(cx), fine(cy));
                        if c == OUTLINE {
                            warp_row(
                                &image,
                                &m,
                                y,
                                a,
                                b,
                                colour,
                                &mut rgb[3 * a..3 * b],
                                &mut raw[a..b],
                            );
                        } else {
                            rgb[3 * a..3 * b].fill(0);
                            raw[a..b].fill(if c == INSIDE { 255 } else { 0 });
                        }
                        cx = cy;
                    }
                }
            }
            clean_mask(
                &self.fine_raw,
                &mut self.fine_tmp,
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
            });
            // The band's mask is the whole box's wherever the mask clean-up (4 px) does not
            // reach the assumed inside or outside. An outline that leaves the band's middle
            // (`SAFE_PX`) may continue where nothing was looked at (a notch, a thin tail the
            // coarse opening took off): the whole box, then.
            if !dense
                && !c.as_ref().is_some_and(|c| {
                    c.iter()
                        .all(|p| self.band.safe((fr.x + p.x) as usize, (fr.y + p.y) as usize))
                })
            {
                dense = true;
                continue;
            }
            let c = c.ok_or(PerceptionError::NoDough {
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
                dense = true;
                continue;
            }
            self.trace.dense_fine_view = dense;
            break c;
        };
        let bb = imgproc::bounding_rect(&contour0)?;
        let bb = cvcore::Rect::new(bb.x + fr.x, bb.y + fr.y, bb.width, bb.height);
        zeroed(
            &mut self.blob0,
            self.view.ny as i32,
            self.view.nx as i32,
            &mut self.blob0_dirty,
        )?;
        // The filled contour lies in its bounding box.
        self.blob0_dirty = bb;
        fill_contour(&mut self.blob0, &contour0, Point::new(fr.x, fr.y))?;
        self.roi = cvcore::Rect::new(bb.x - 4, bb.y - 4, bb.width + 8, bb.height + 8) & full;

        // 6./7. Thickness and parallax, two rounds: each thickness estimate sharpens the outline,
        // the sharper outline the next estimate.
        let depth = f.depth_mm.map(|mm| DepthView {
            mm,
            width: w,
            height: h,
        });
        let plane = match (&depth, &pose) {
            (Some(d), Some(p)) => self.plate_plane(d, p)?,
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
            &mut self.final_dirty,
        )?;
        self.final_dirty = roi;
        // Fixed point: outline(rim height) -> heights. Converges in 2 to 4 rounds.
        let mut rim = top;
        let mut settled = false;
        for _ in 0..8 {
            correct_parallax(
                &self.blob0,
                &mut self.final_mask,
                &mut self.cols,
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
                &mut self.cols,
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
        if overlap(&self.final_mask, &self.edge_zone, roi)? {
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
                fragments: fragments.count,
                fragment_area: fragments.area,
                thickness_from_depth: from_depth,
            },
        })
    }

    /// The plate's markers in this frame, the homography they give and its reprojection error.
    ///
    /// With a `prior` (the last frame's plate, same frame size) the markers are searched first in
    /// windows around the corners its homography predicts, on the same half-size image with the
    /// same detector settings as the whole-frame search: a marker well inside its window gives
    /// the same candidates, the same corners and so the same fit as a whole-frame search. That
    /// result is kept only if it is as good as the last frame's: at least as many markers (and
    /// `min_markers`) and a reprojection error within `track_max_reprojection_px`. Anything less
    /// (the camera moved more than the margin, a marker covered, a wrong plate) is searched whole,
    /// whose result, a failure included, is the frame's.
    fn locate_plate(
        &mut self,
        scale: f64,
        size: (usize, usize),
        prior: Option<PlateTrack>,
    ) -> Result<(Vec<MarkerCorners>, Matrix3<f64>, f64), PerceptionError> {
        if let Some(prior) = prior.filter(|t| t.size == size) {
            let windows = self.marker_windows(&prior, scale)?;
            let mut found = Vec::new();
            for r in &windows {
                self.detect_markers(scale, Some(*r), &mut found)?;
            }
            let found = unique_markers(found);
            if found.len() >= self.cfg.min_markers.max(prior.markers) {
                // A degenerate fit is not an answer here: the whole frame decides.
                if let Ok((h, e)) = self.homography(&found) {
                    if e <= self.cfg.track_max_reprojection_px {
                        self.trace.plate_search = PlateSearch::Tracked;
                        self.trace.markers = found.clone();
                        return Ok((found, h, e));
                    }
                }
            }
            self.trace.plate_search = PlateSearch::TrackLost;
        }
        let mut found = Vec::new();
        self.detect_markers(scale, None, &mut found)?;
        let markers = unique_markers(found);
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
        let (h, e) = self.homography(&markers)?;
        if e <= self.cfg.max_reprojection_px {
            return Ok((markers, h, e));
        }
        // One marker off (misread, moved, another plate's): the best fit without it. A fit
        // left degenerate by the removal is no candidate.
        let mut best: Option<(Vec<MarkerCorners>, Matrix3<f64>, f64)> = None;
        if markers.len() > self.cfg.min_markers {
            for i in 0..markers.len() {
                let mut subset = markers.clone();
                subset.remove(i);
                if let Ok((h2, e2)) = self.homography(&subset) {
                    if e2 <= self.cfg.max_reprojection_px && best.as_ref().is_none_or(|b| e2 < b.2)
                    {
                        best = Some((subset, h2, e2));
                    }
                }
            }
        }
        match best {
            // The trace keeps every marker detected; the observation's quality names those fitted.
            Some(b) => Ok(b),
            None => Err(PerceptionError::MarkersDisagree {
                rms_px: e,
                bound_px: self.cfg.max_reprojection_px,
                found: markers.len(),
            }),
        }
    }

    /// Search windows on the half-size image: each plate marker's corners by the prior's
    /// homography, their box grown by `track_margin_px`, clipped to the image; windows that
    /// overlap are merged, so that no marker is found twice (which would read as a reflection).
    fn marker_windows(
        &self,
        prior: &PlateTrack,
        scale: f64,
    ) -> Result<Vec<cvcore::Rect>, PerceptionError> {
        let (sw, sh) = (self.small.cols(), self.small.rows());
        let Some(h_pi) = prior.h_ip.try_inverse() else {
            return Ok(Vec::new());
        };
        let margin = self.cfg.track_margin_px.max(0.0) * scale;
        let mut windows: Vec<cvcore::Rect> = Vec::new();
        for m in &self.cfg.plate.markers {
            let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            let mut in_front = true;
            for c in self.cfg.plate.marker_corners(m) {
                let v = h_pi * Vector3::new(c[0], c[1], 1.0);
                in_front &= v.z.abs() > 1e-12;
                // Full-size pixel -> half-size pixel, about pixel centres.
                let p = [
                    (v.x / v.z + 0.5) * scale - 0.5,
                    (v.y / v.z + 0.5) * scale - 0.5,
                ];
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            if !(in_front && lo.iter().chain(&hi).all(|v| v.is_finite())) {
                continue;
            }
            let x0 = (lo[0] - margin).floor().clamp(0.0, sw as f64) as i32;
            let y0 = (lo[1] - margin).floor().clamp(0.0, sh as f64) as i32;
            let x1 = (hi[0] + margin).ceil().clamp(0.0, sw as f64) as i32;
            let y1 = (hi[1] + margin).ceil().clamp(0.0, sh as f64) as i32;
            // Too small for a marker: predicted off the image.
            if x1 - x0 >= 8 && y1 - y0 >= 8 {
                windows.push(cvcore::Rect::new(x0, y0, x1 - x0, y1 - y0));
            }
        }
        // Merge overlapping windows until none overlap (four markers: a few passes at most).
        let mut merged = true;
        while merged {
            merged = false;
            'outer: for i in 0..windows.len() {
                for j in i + 1..windows.len() {
                    if (windows[i] & windows[j]).area() > 0 {
                        // `|` is the bounding rectangle of the two.
                        windows[i] = windows[i] | windows[j];
                        windows.swap_remove(j);
                        merged = true;
                        break 'outer;
                    }
                }
            }
        }
        Ok(windows)
    }

    /// Plate markers found in `window` of the half-size image (the whole of it for `None`),
    /// appended to `out`: id and the four corners (ArUco order), refined on the full image.
    fn detect_markers(
        &mut self,
        scale: f64,
        window: Option<cvcore::Rect>,
        out: &mut Vec<MarkerCorners>,
    ) -> Result<(), PerceptionError> {
        let mut corners = Vector::<Vector<Point2f>>::new();
        let mut ids = Vector::<i32>::new();
        let mut rejected = Vector::<Vector<Point2f>>::new();
        let full = cvcore::Rect::new(0, 0, self.small.cols(), self.small.rows());
        let r = window.unwrap_or(full);
        // The detector's perimeter limits are rates of the searched image's larger side: scaled
        // so that a window keeps the whole image's limits in pixels, hence its candidates.
        let rate = full.width.max(full.height) as f64 / r.width.max(r.height).max(1) as f64;
        self.params
            .set_min_marker_perimeter_rate(MIN_MARKER_PERIMETER_RATE * rate);
        self.params
            .set_max_marker_perimeter_rate(MAX_MARKER_PERIMETER_RATE * rate);
        let image = Mat::roi(&self.small, r)?;
        aruco::detect_markers(
            &image,
            &self.dict,
            &mut corners,
            &mut ids,
            &self.params,
            &mut rejected,
        )?;
        let (ox, oy) = (r.x as f64, r.y as f64);
        for (i, id) in ids.iter().enumerate() {
            if id < 0 || !self.cfg.plate.markers.iter().any(|m| m.id == id as u32) {
                continue;
            }
            let c = corners.get(i)?;
            let mut pts = Vector::<Point2f>::new();
            for p in c.iter() {
                // Corner coordinates scale about pixel centres: (x + 0.5) / s - 0.5.
                pts.push(Point2f::new(
                    ((p.x as f64 + ox + 0.5) / scale - 0.5) as f32,
                    ((p.y as f64 + oy + 0.5) / scale - 0.5) as f32,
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
        Ok(())
    }

    /// Classifies the coarse pixels around `blob` (its box `cb`) into [`Self::band`]: the
    /// filled blob, and the chessboard distances to its outline inside and outside.
    fn coarse_band(
        &mut self,
        blob: &Vector<Point>,
        cb: cvcore::Rect,
    ) -> Result<(), PerceptionError> {
        let pad = (BAND_PX + 2) as i32;
        let r = cvcore::Rect::new(
            cb.x - pad,
            cb.y - pad,
            cb.width + 2 * pad,
            cb.height + 2 * pad,
        ) & cvcore::Rect::new(0, 0, self.coarse.nx as i32, self.coarse.ny as i32);
        let (w, h) = (r.width.max(0) as usize, r.height.max(0) as usize);
        sized(&mut self.band.fill, r.height, r.width, cvcore::CV_8UC1)?;
        self.band
            .fill
            .set_to(&Scalar::all(0.0), &cvcore::no_array())?;
        fill_contour(&mut self.band.fill, blob, Point::new(-r.x, -r.y))?;
        let b = &mut self.band;
        b.origin = (r.x.max(0) as usize, r.y.max(0) as usize);
        b.size = (w, h);
        // Square (chessboard) neighbourhoods of the blob: grown and shrunk by the band's and its
        // middle's half-widths.
        let fill = b.fill.data_bytes()?;
        let [grown, shrunk, grown_safe, shrunk_safe, tmp] = &mut b.scratch;
        square_filters(fill, grown_safe, grown, tmp, w, h, u8::max);
        square_filters(fill, shrunk_safe, shrunk, tmp, w, h, u8::min);
        b.codes.clear();
        b.codes.resize(w * h, 0);
        // The masks are 0 or 255: the codes' bits by ANDs, branch-free (it vectorises).
        for ((((c, &g), &s), &gs), &ss) in b
            .codes
            .iter_mut()
            .zip(grown.iter())
            .zip(shrunk.iter())
            .zip(grown_safe.iter())
            .zip(shrunk_safe.iter())
        {
            *c = (s & INSIDE) | (g & !s & OUTLINE) | (gs & !ss & SAFE);
        }
        Ok(())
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
        &mut self,
        d: &DepthView,
        pose: &Pose,
    ) -> Result<Option<crate::depth::Plane>, PerceptionError> {
        // Dough is looked for on the coarse mask (mask0), a guard of 10 mm around it.
        let guard = ((0.01 / self.coarse.res).round() as i64).max(1);
        let mask = self.mask0.data_bytes()?;
        let (cx, cy) = (self.coarse.nx, self.coarse.ny);
        let coarse_row = |b: i64| -> &[u8] {
            if b >= 0 && (b as usize) < cy {
                &mask[b as usize * cx..(b as usize + 1) * cx]
            } else {
                &[]
            }
        };
        let k = &pose.k;
        let pts = &mut self.plane_pts;
        pts.clear();
        for (j, cols) in &self.plate_grid_rows {
            let j = *j;
            let b = (j / COARSE as usize) as i64;
            let (here, up, down) = (coarse_row(b), coarse_row(b - guard), coarse_row(b + guard));
            // Camera-frame point of column i on the plate: c0 + i dc (see HeightLookup::row).
            let p0 = self.view.to_plate(0.0, j as f64);
            let c0 = pose.r * Vector3::new(p0[0], p0[1], 0.0) + pose.t;
            let dc = pose.r.column(0) * self.view.res;
            for &i in &self.plate_grid_cols[cols.clone()] {
                let a = (i / COARSE as usize) as i64;
                let near_dough = px(here, a)
                    | px(here, a + guard)
                    | px(here, a - guard)
                    | px(down, a)
                    | px(up, a);
                if near_dough != 0 {
                    continue;
                }
                let c = c0 + dc * i as f64;
                if c.z <= 1e-6 {
                    continue;
                }
                let inv = 1.0 / c.z;
                if let Some(z) = d.at(k.fx * c.x * inv + k.cx, k.fy * c.y * inv + k.cy) {
                    // The back-projection of the reading: on c's ray, at depth z.
                    let s = z * inv;
                    pts.push(Vector3::new(c.x * s, c.y * s, z));
                }
            }
        }
        Ok(if pts.len() >= 50 {
            fit_plane(pts)
        } else {
            None
        })
    }
}

/// The plate's markers of `found`, by id; a marker id seen twice is a reflection or a second
/// plate, and neither copy can be trusted.
fn unique_markers(mut found: Vec<MarkerCorners>) -> Vec<MarkerCorners> {
    found.sort_by_key(|m| m.0);
    let mut out: Vec<MarkerCorners> = Vec::with_capacity(found.len());
    let mut i = 0;
    while i < found.len() {
        let j = found[i..].iter().take_while(|m| m.0 == found[i].0).count();
        if j == 1 {
            out.push(found[i]);
        }
        i += j;
    }
    out
}

/// Band codes of a coarse pixel: bit 0 inside (more than `BAND_PX` coarse pixels inside the
/// coarse outline, in the chessboard metric), bit 1 the outline band (within `BAND_PX` of it),
/// bit 2 the band's middle (within `SAFE_PX`); none: farther outside.
const INSIDE: u8 = 1;
const OUTLINE: u8 = 2;
const SAFE: u8 = 4;

/// `out` = the max (or min) of `src` (`w x h`, row-major) over each pixel's square of half-width
/// `r`, clipped to the image: a grey dilation (erosion) by a square, done as two 1-D passes of
/// whole-row operations (`tmp` between them). The reference [`square_filters`] is tested against.
#[cfg(test)]
fn square_filter(
    src: &[u8],
    out: &mut Vec<u8>,
    tmp: &mut Vec<u8>,
    w: usize,
    h: usize,
    r: usize,
    op: fn(u8, u8) -> u8,
) {
    tmp.clear();
    tmp.extend_from_slice(&src[..w * h]);
    for (row, t) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        for k in 1..=r.min(w.saturating_sub(1)) {
            for (a, &b) in t[..w - k].iter_mut().zip(&row[k..]) {
                *a = op(*a, b);
            }
            for (a, &b) in t[k..].iter_mut().zip(&row[..w - k]) {
                *a = op(*a, b);
            }
        }
    }
    out.clear();
    out.resize(w * h, 0);
    for y in 0..h {
        let o = &mut out[y * w..(y + 1) * w];
        o.copy_from_slice(&tmp[y * w..(y + 1) * w]);
        for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
            if yy != y {
                for (a, &b) in o.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                    *a = op(*a, b);
                }
            }
        }
    }
}

/// [`square_filter`] of `src` (0 / 255 values or any) by half-widths 2 and 4 at once
/// (`SAFE_PX` and `BAND_PX`), into `out2` and `out4`, by doubling: a window of half-width 2r is
/// the op of two of half-width r, r apart on either side, and a window reaching past the border
/// is the op of the one at the border (clipped windows, as [`square_filter`]). Eight row passes
/// per op instead of about 26 (tested against [`square_filter`]).
fn square_filters<F: Fn(u8, u8) -> u8 + Copy>(
    src: &[u8],
    out2: &mut Vec<u8>,
    out4: &mut Vec<u8>,
    tmp: &mut Vec<u8>,
    w: usize,
    h: usize,
    op: F,
) {
    const _: () = assert!(SAFE_PX == 2 && BAND_PX == 4);
    let n = w * h;
    out2.clear();
    out2.resize(n, 0);
    out4.clear();
    out4.resize(n, 0);
    if n == 0 {
        return;
    }
    tmp.clear();
    tmp.resize(2 * n, 0);
    let (t1, t2) = tmp.split_at_mut(n);
    // `o[x]` = op(`s[x - d]`, `s[x + d]`) along one row, the indices clamped to the row: the
    // middle as whole-slice operations (they vectorise), the ends apart.
    let row = |s: &[u8], o: &mut [u8], d: usize| {
        let w = s.len();
        if w > 2 * d {
            for ((o, &a), &b) in o[d..w - d].iter_mut().zip(&s[..w - 2 * d]).zip(&s[2 * d..]) {
                *o = op(a, b);
            }
        }
        for x in (0..d.min(w)).chain(w.saturating_sub(d).max(d.min(w))..w) {
            o[x] = op(s[x.saturating_sub(d)], s[(x + d).min(w - 1)]);
        }
    };
    // The same between rows `d` apart, clamped to the image.
    let col = |s: &[u8], o: &mut [u8], d: usize| {
        for y in 0..h {
            let (a, b) = (y.saturating_sub(d), (y + d).min(h - 1));
            let (ra, rb) = (&s[a * w..(a + 1) * w], &s[b * w..(b + 1) * w]);
            for ((o, &p), &q) in o[y * w..(y + 1) * w].iter_mut().zip(ra).zip(rb) {
                *o = op(p, q);
            }
        }
    };
    // `a` = op(`a`, `b`).
    let with = |a: &mut [u8], b: &[u8]| {
        for (a, &b) in a.iter_mut().zip(b) {
            *a = op(*a, b);
        }
    };
    // Rows: half-width 1 (x - 1, x + 1, then x), 2, 4.
    for ((s, o1), o2) in src[..n]
        .chunks_exact(w)
        .zip(t1.chunks_exact_mut(w))
        .zip(t2.chunks_exact_mut(w))
    {
        row(s, o1, 1);
        with(o1, s);
        row(o1, o2, 1);
    }
    for (s, o) in t2.chunks_exact(w).zip(out4.chunks_exact_mut(w)) {
        row(s, o, 2);
    }
    // Columns of the half-width 2 rows: 1, 2 -> out2.
    col(t2, t1, 1);
    with(t1, t2);
    col(t1, out2, 1);
    // Columns of the half-width 4 rows: 1, 2, 4 -> out4.
    col(out4, t1, 1);
    with(t1, out4);
    col(t1, t2, 1);
    col(t2, out4, 2);
}

/// The coarse blob of the frame on a box of the coarse view around it, each pixel coded by its
/// distance to the outline.
#[derive(Debug, Default)]
struct CoarseBand {
    /// The filled blob on the box.
    fill: Mat,
    /// The blob grown and shrunk by `BAND_PX` and by `SAFE_PX`, and a temporary.
    scratch: [Vec<u8>; 5],
    /// Top-left coarse pixel and size of the box.
    origin: (usize, usize),
    size: (usize, usize),
    /// Band code of each pixel of the box, row-major.
    codes: Vec<u8>,
}

impl CoarseBand {
    /// The codes of the coarse row under fine row `y` with the coarse column of its first
    /// entry (an empty row off the box: all far outside).
    fn row(&self, y: usize) -> (&[u8], usize) {
        let cy = y / COARSE as usize;
        let (ox, oy) = self.origin;
        if cy >= oy && cy - oy < self.size.1 {
            let i = (cy - oy) * self.size.0;
            (&self.codes[i..i + self.size.0], ox)
        } else {
            (&[], ox)
        }
    }

    /// Code of fine pixel (x, y), 0 off the box.
    fn code(&self, x: usize, y: usize) -> u8 {
        let (row, ox) = self.row(y);
        (x / COARSE as usize)
            .checked_sub(ox)
            .and_then(|i| row.get(i))
            .copied()
            .unwrap_or(0)
    }

    /// Whether fine pixel (x, y) is in the band's middle.
    fn safe(&self, x: usize, y: usize) -> bool {
        self.code(x, y) & SAFE != 0
    }
}

/// `m` as a `rows x cols` matrix of type `typ`, its buffer reused when it already is one
/// (contents undefined).
fn sized(m: &mut Mat, rows: i32, cols: i32, typ: i32) -> Result<(), PerceptionError> {
    if !(m.rows() == rows && m.cols() == cols && m.typ() == typ && m.is_continuous()) {
        *m = Mat::new_rows_cols_with_default(rows, cols, typ, Scalar::all(0.0))?;
    }
    Ok(())
}

/// Rows of a sample grid: the row and its range of columns in a separate column list.
type GridRows = Vec<(usize, std::ops::Range<usize>)>;

/// The 4 mm grid of top-view pixels outside `zone` (the plane fit's samples), by rows.
fn plate_grid(view: &TopView, zone: &Mat) -> Result<(GridRows, Vec<usize>), PerceptionError> {
    let step = ((0.004 / view.res).round() as usize).max(1);
    let data = zone.data_bytes()?;
    let (mut rows, mut cols) = (Vec::new(), Vec::new());
    for j in (0..view.ny).step_by(step) {
        let start = cols.len();
        cols.extend(
            (0..view.nx)
                .step_by(step)
                .filter(|&i| data[j * view.nx + i] == 0),
        );
        if cols.len() > start {
            rows.push((j, start..cols.len()));
        }
    }
    Ok((rows, cols))
}

/// Byte `i` of `row`, 0 outside it (rows off the image are empty slices): neighbourhood tests
/// as a few ANDs or ORs of bytes, without a branch per neighbour.
fn px(row: &[u8], i: i64) -> u8 {
    usize::try_from(i)
        .ok()
        .and_then(|i| row.get(i))
        .copied()
        .unwrap_or(0)
}

/// OpenCV's `saturate_cast<int>(double)`: round half to even.
fn cv_round(v: f64) -> i32 {
    v.round_ties_even() as i32
}

/// `final_mask` = `blob0` AND (`blob0` mapped from z = 0 to z = h), written on the box `roi` only:
/// `blob0` is empty outside it and `final_mask` must be too (the caller zeroes it once a frame).
///
/// The mapping is a scaling about the camera's nadir, read nearest-neighbour. It is done here in
/// one pass, lookup and AND together, instead of `warpAffine` + `bitwise_and` into a temporary:
/// on the bench frame's 0.19 Mpx box that took 0.27-0.30 ms a round against about 0.1 ms now
/// (measured side by side on the loaded machine), and the loop runs two or more rounds a frame.
/// The source pixels are the ones OpenCV's `warpAffine(INTER_NEAREST | WARP_INVERSE_MAP)`
/// picks (each term `cvRound`ed to 1/1024 px, then rounded half up), so the mask is the one the
/// warp gave, pixel for pixel (checked against it on the accuracy scenes).
fn correct_parallax(
    blob0: &Mat,
    final_mask: &mut Mat,
    cols: &mut Vec<usize>,
    roi: cvcore::Rect,
    view: &TopView,
    pose: Option<&Pose>,
    h: f64,
) -> Result<(), PerceptionError> {
    let p = match pose {
        Some(p) => p,
        None => return copy_roi(blob0, final_mask, roi),
    };
    let c = p.centre();
    if !(h > 0.0 && c.z > h * 1.5) {
        return copy_roi(blob0, final_mask, roi);
    }
    // A point at height h seen at top-view pixel q on the plate really lies above
    // n + (q - n) (Z - h) / Z; the top-h mask at pixel x reads blob0 at n + (x - n) Z / (Z - h).
    // Only the blob's bounding box can be non-zero (the scaling maps outward from the nadir
    // and blob0 is empty outside the box), so the work is done on that box alone.
    let kk = c.z / (c.z - h);
    let n = view.to_px(c.x, c.y);
    let (nx, ny) = (n[0] - roi.x as f64, n[1] - roi.y as f64);
    let (m2, m5) = ((1.0 - kk) * nx, (1.0 - kk) * ny);
    let (w, hh) = (roi.width.max(0) as usize, roi.height.max(0) as usize);
    const AB_BITS: i32 = 10;
    const AB_SCALE: f64 = (1 << AB_BITS) as f64;
    const ROUND: i32 = 1 << (AB_BITS - 1);
    // Source column of each box column (usize::MAX: outside the box, reads 0).
    let x0 = cv_round(m2 * AB_SCALE) + ROUND;
    cols.clear();
    cols.extend((0..w).map(|x| {
        let sx = (x0 + cv_round(kk * x as f64 * AB_SCALE)) >> AB_BITS;
        if sx >= 0 && (sx as usize) < w {
            sx as usize
        } else {
            usize::MAX
        }
    }));
    let stride = blob0.step1(0)?;
    debug_assert_eq!(stride, final_mask.step1(0)?);
    let base = roi.y.max(0) as usize * stride + roi.x.max(0) as usize;
    let src = &blob0.data_bytes()?[base..];
    let dst = &mut final_mask.data_bytes_mut()?[base..];
    for y in 0..hh {
        let out = &mut dst[y * stride..y * stride + w];
        let sy = (cv_round((kk * y as f64 + m5) * AB_SCALE) + ROUND) >> AB_BITS;
        if sy < 0 || sy as usize >= hh {
            out.fill(0);
            continue;
        }
        let row = &src[y * stride..y * stride + w];
        let top = &src[sy as usize * stride..sy as usize * stride + w];
        for ((o, &a), &sx) in out.iter_mut().zip(row).zip(cols.iter()) {
            *o = if sx == usize::MAX { 0 } else { a & top[sx] };
        }
    }
    Ok(())
}

/// `dst` = `src` on the box `roi`.
fn copy_roi(src: &Mat, dst: &mut Mat, roi: cvcore::Rect) -> Result<(), PerceptionError> {
    let s = Mat::roi(src, roi)?;
    let mut d = Mat::roi_mut(dst, roi)?;
    s.copy_to(&mut d)?;
    Ok(())
}

/// `m` as a zeroed `rows x cols` 8-bit mask, reusing its buffer when the size is right. `dirty`
/// holds what may be non-zero in `m` (it is zero outside): only that box is cleared, not the
/// whole 0.6 Mpx view; it is empty afterwards.
fn zeroed(
    m: &mut Mat,
    rows: i32,
    cols: i32,
    dirty: &mut cvcore::Rect,
) -> Result<(), PerceptionError> {
    if m.rows() == rows && m.cols() == cols && m.typ() == cvcore::CV_8UC1 {
        let d = *dirty & cvcore::Rect::new(0, 0, cols, rows);
        if d.area() > 0 {
            Mat::roi_mut(m, d)?.set_to(&Scalar::all(0.0), &cvcore::no_array())?;
        }
    } else {
        *m = Mat::new_rows_cols_with_default(rows, cols, cvcore::CV_8UC1, Scalar::all(0.0))?;
    }
    *dirty = cvcore::Rect::default();
    Ok(())
}

/// Whether `a` and `b` (same-size 8-bit masks) are both non-zero at some pixel of `roi`.
fn overlap(a: &Mat, b: &Mat, roi: cvcore::Rect) -> Result<bool, PerceptionError> {
    let r = roi & cvcore::Rect::new(0, 0, a.cols(), a.rows());
    let (sa, sb) = (a.step1(0)?, b.step1(0)?);
    let (da, db) = (a.data_bytes()?, b.data_bytes()?);
    let (x0, x1) = (r.x.max(0) as usize, (r.x + r.width).max(0) as usize);
    Ok(
        (r.y.max(0) as usize..(r.y + r.height).max(0) as usize).any(|y| {
            da[y * sa + x0..y * sa + x1]
                .iter()
                .zip(&db[y * sb + x0..y * sb + x1])
                .any(|(&p, &q)| p & q != 0)
        }),
    )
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

impl HeightLookup<'_> {
    /// The camera-frame points of grid row `j` at height `h` above the plate: column `i` is at
    /// `c0 + i dc`. The camera frame is affine in the plate point, so a row costs one product
    /// and each pixel two multiply-adds per axis.
    fn row(&self, j: i64, h: f64) -> (Vector3<f64>, Vector3<f64>) {
        let p = self.view.to_plate(0.0, j as f64);
        let c0 = self.pose.r * Vector3::new(p[0], p[1], h) + self.pose.t;
        (c0, self.pose.r.column(0) * self.view.res)
    }

    /// Height above the plane of the depth reading where camera-frame point `c` projects.
    ///
    /// The reading's back-projection is `c * z / c.z` (the pixel's ray is `c`'s), so the height
    /// is `z / c.z * (n . c) - offset`: one division per lookup, none in the back-projection.
    fn height(&self, c: &Vector3<f64>) -> Option<f64> {
        if c.z <= 1e-6 {
            return None;
        }
        let inv = 1.0 / c.z;
        let k = &self.pose.k;
        let z = self
            .d
            .at(k.fx * c.x * inv + k.cx, k.fy * c.y * inv + k.cy)?;
        Some(z * inv * self.plane.normal.dot(c) - self.plane.offset)
    }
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
    // Mask rows as slices (empty off the view) and pixels as bytes (0 off the row): the four
    // neighbours of a cross are ANDed without a branch each.
    let row = |j: i64| -> &[u8] {
        if j >= 0 && j < ny {
            &data[j as usize * stride..j as usize * stride + nx as usize]
        } else {
            &[]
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
        let mid = row(b);
        let (iu, id) = (row(b - inset), row(b + inset));
        let (ru, rd) = (row(b - rim_inset), row(b + rim_inset));
        let (ou, od) = (row(b - rim_outer), row(b + rim_outer));
        let cross = |a: i64, r: i64, up: &[u8], down: &[u8]| {
            px(mid, a - r) & px(mid, a + r) & px(up, a) & px(down, a) != 0
        };
        let (t0, dt) = q.row(b, top_prior);
        let (r0, dr) = q.row(b, rim_prior.unwrap_or(0.0));
        let mut a = first(roi.x);
        while a < i_end {
            if px(mid, a) != 0 {
                let fa = a as f64;
                if cross(a, inset, iu, id) {
                    if let Some(v) = q.height(&(t0 + dt * fa)) {
                        top.push(v);
                    }
                }
                if rim_prior.is_some()
                    && cross(a, rim_inset, ru, rd)
                    && !cross(a, rim_outer, ou, od)
                {
                    if let Some(v) = q.height(&(r0 + dr * fa)) {
                        rim.push(v);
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

/// Plausible blobs besides the dough.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Fragments {
    /// How many.
    count: usize,
    /// Their area together, m^2.
    area: f64,
}

/// The dough's blob in `mask`: the one plausible blob, or the largest when the others together
/// hold at most `max_fragment_share` of its area (fragments, counted); else the failure.
fn one_blob(
    mask: &Mat,
    min_blob_area: f64,
    max_fragment_share: f64,
    res: f64,
) -> Result<(Vector<Point>, Fragments), PerceptionError> {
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
        let a = imgproc::contour_area(&c, false)?;
        if a >= min_px {
            blobs.push((a, c));
        }
    }
    let min_area_cm2 = min_blob_area * 1e4;
    // Largest first; contour areas are finite, so the order is total.
    blobs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let Some((largest, _)) = blobs.first() else {
        return Err(PerceptionError::NoDough { min_area_cm2 });
    };
    let rest: f64 = blobs[1..].iter().map(|b| b.0).sum();
    if rest > max_fragment_share * largest {
        return Err(PerceptionError::SeveralBlobs {
            count: blobs.len(),
            min_area_cm2,
            rest_percent: 100.0 * rest / largest,
        });
    }
    let fragments = Fragments {
        count: blobs.len() - 1,
        area: rest * res * res,
    };
    Ok((blobs.swap_remove(0).1, fragments))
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
        let Pose { r, t, k } = tilted_pose();
        let a = 30f64.to_radians();
        let c = Vector3::new(0.0, -0.6 * a.sin(), 0.6 * a.cos());
        let kmat = Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
        let h_pi =
            kmat * Matrix3::from_columns(&[r.column(0).into_owned(), r.column(1).into_owned(), t]);
        let h_ip = h_pi.try_inverse().unwrap() * 3.7; // any scale
        let p = pose_from_homography(&h_ip, k).unwrap();
        assert!((p.centre() - c).norm() < 1e-9, "{:?}", p.centre());
        let uv = p.project(Vector3::new(0.0, 0.0, 0.0)).unwrap();
        assert!((uv[0] - 640.0).abs() < 1e-6 && (uv[1] - 480.0).abs() < 1e-6);
    }

    /// A camera 0.6 m above the plate, tilted 30 degrees about x. Rows of `r`: the camera axes
    /// in D (x right = +x, y down, z forward toward the plate).
    fn tilted_pose() -> Pose {
        let k = Pinhole::new([1000.0, 1000.0, 640.0, 480.0]);
        let a = 30f64.to_radians();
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
        Pose { r, t: -(r * c), k }
    }

    #[test]
    fn the_parallax_pass_gives_the_mask_of_warp_affine_and_bitwise_and() {
        let view = TopView::of_plate(0.40, 0.30, TABLE_MARGIN, 0.0005);
        let pose = tilted_pose();
        let (nx, ny) = (view.nx as i32, view.ny as i32);
        let mut blob0 =
            Mat::new_rows_cols_with_default(ny, nx, cvcore::CV_8UC1, Scalar::all(0.0)).unwrap();
        imgproc::ellipse(
            &mut blob0,
            Point::new(470, 300),
            Size::new(230, 160),
            20.0,
            0.0,
            360.0,
            Scalar::all(255.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
        let roi = cvcore::Rect::new(220, 120, 500, 360);
        let mut cols = Vec::new();
        for h in [0.004, 0.0087, 0.025] {
            let mut fast =
                Mat::new_rows_cols_with_default(ny, nx, cvcore::CV_8UC1, Scalar::all(0.0)).unwrap();
            correct_parallax(&blob0, &mut fast, &mut cols, roi, &view, Some(&pose), h).unwrap();
            // The reference: the scaling as an OpenCV warp, then the AND.
            let c = pose.centre();
            let kk = c.z / (c.z - h);
            let n = view.to_px(c.x, c.y);
            let (cx, cy) = (n[0] - roi.x as f64, n[1] - roi.y as f64);
            let m = Mat::from_slice_2d(&[[kk, 0.0, (1.0 - kk) * cx], [0.0, kk, (1.0 - kk) * cy]])
                .unwrap();
            let src = Mat::roi(&blob0, roi).unwrap();
            let mut warped = Mat::default();
            imgproc::warp_affine(
                &src,
                &mut warped,
                &m,
                Size::new(roi.width, roi.height),
                imgproc::INTER_NEAREST | imgproc::WARP_INVERSE_MAP,
                cvcore::BORDER_CONSTANT,
                Scalar::all(0.0),
            )
            .unwrap();
            let mut want = Mat::default();
            cvcore::bitwise_and(&src, &warped, &mut want, &cvcore::no_array()).unwrap();
            let got = Mat::roi(&fast, roi).unwrap().try_clone().unwrap();
            assert_eq!(
                got.data_bytes().unwrap(),
                want.data_bytes().unwrap(),
                "h = {h}"
            );
            assert!(cvcore::count_non_zero(&want).unwrap() > 50_000);
            // Nothing is written outside the box.
            let total = cvcore::count_non_zero(&fast).unwrap();
            assert_eq!(total, cvcore::count_non_zero(&got).unwrap());
        }
    }

    #[test]
    fn row_lookups_read_the_depth_pixels_of_the_projection_and_back_projection() {
        let view = TopView::of_plate(0.40, 0.30, TABLE_MARGIN, 0.0005);
        let pose = tilted_pose();
        let (w, h) = (1280, 960);
        let mm: Vec<u16> = (0..w * h).map(|i| 500 + (i % 997) as u16 / 4).collect();
        let d = DepthView {
            mm: &mm,
            width: w,
            height: h,
        };
        let plane = crate::depth::Plane {
            normal: Vector3::new(0.1, -0.4, -0.9).normalize(),
            offset: -0.5,
        };
        let q = HeightLookup {
            view: &view,
            d: &d,
            pose: &pose,
            plane: &plane,
        };
        let mut n = 0;
        for j in (0..view.ny as i64).step_by(7) {
            for hgt in [0.0, 0.012] {
                let (c0, dc) = q.row(j, hgt);
                for i in (0..view.nx).step_by(5) {
                    let got = q.height(&(c0 + dc * i as f64));
                    // The per-point computation the row form replaces.
                    let p = view.to_plate(i as f64, j as f64);
                    let want = pose.project(Vector3::new(p[0], p[1], hgt)).and_then(|uv| {
                        d.at(uv[0], uv[1])
                            .map(|z| plane.height(&pose.k.backproject(uv[0], uv[1], z)))
                    });
                    match (got, want) {
                        (Some(a), Some(b)) => {
                            assert!((a - b).abs() < 1e-12, "{a} vs {b} at {i}, {j}");
                            n += 1;
                        }
                        (a, b) => assert_eq!(a.is_some(), b.is_some(), "at {i}, {j}"),
                    }
                }
            }
        }
        assert!(n > 10_000, "{n} lookups compared");
    }

    /// The plate's scene with markers `moved` (id, shift in D, metres) from where the plate
    /// description puts them, rendered by the default head camera with a slab, and perceived
    /// with the plate description unchanged.
    fn perceive_with_moved_markers(
        moved: &[(u32, [f64; 2])],
        truth: &DoughShape,
    ) -> (Result<Observation, PerceptionError>, usize) {
        use hw_config::plate::{CameraConfig, PlateConfig};
        use sim_camera::{Camera, Dough, RenderOptions, Scene};
        let mut drawn = PlateConfig::default();
        for (id, d) in moved {
            let m = drawn.markers.iter_mut().find(|m| m.id == *id).unwrap();
            m.center = [m.center[0] + d[0], m.center[1] + d[1]];
        }
        let cam = Camera::from_config(&CameraConfig::default()).unwrap();
        let scene = Scene::new(drawn)
            .unwrap()
            .with_dough(Dough::Slab(truth.clone()));
        let (w, h) = (cam.width, cam.height);
        let sim_camera::RgbdImage {
            rgb,
            depth_mm: depth,
        } = sim_camera::render_owned(&scene, &cam, &RenderOptions::default()).unwrap();
        let mut p = Perception::new(PerceptionConfig::default()).unwrap();
        let r = p.process(&FrameView {
            width: w,
            height: h,
            color: &rgb,
            order: ChannelOrder::Rgb,
            depth_mm: Some(&depth),
            intrinsics: Some(cam.intrinsics),
        });
        let detected = p.trace().markers.len();
        (r, detected)
    }

    #[test]
    fn a_marker_off_its_place_is_left_out_of_the_fit_and_two_refuse_the_frame() {
        let truth = DoughShape::disk([0.01, -0.005], 0.08, 36, 0.012);
        // All in place: every marker in the fit.
        let (r, detected) = perceive_with_moved_markers(&[], &truth);
        let o = r.unwrap();
        assert_eq!((detected, o.quality.marker_ids.len()), (4, 4));
        assert!(
            o.quality.reprojection_error_px < 1.0,
            "{}",
            o.quality.reprojection_error_px
        );
        // Marker 1 one centimetre off (toward the plate's middle, still seen): the fit without
        // it, and the state as accurate as with a sound plate (the accuracy targets: centre
        // within 2 mm, radius within 1 mm).
        let (r, detected) = perceive_with_moved_markers(&[(1, [-0.01, 0.0])], &truth);
        let o = r.unwrap_or_else(|e| panic!("one marker off: {e}"));
        assert_eq!(detected, 4, "the moved marker is seen");
        assert_eq!(o.quality.marker_ids, [0, 2, 3]);
        assert!(o.quality.reprojection_error_px <= 1.0);
        let s = &o.shape;
        assert!(
            (s.center[0] - 0.01).abs() < 2e-3 && (s.center[1] + 0.005).abs() < 2e-3,
            "centre {:?}",
            s.center
        );
        assert!((s.radii[0] - 0.08).abs() < 1e-3, "radius {}", s.radii[0]);
        // Two off: no three markers agree, and the frame is refused, not warped.
        let (r, detected) =
            perceive_with_moved_markers(&[(1, [-0.01, 0.0]), (3, [0.0, 0.012])], &truth);
        assert_eq!(detected, 4);
        let e = r.unwrap_err();
        assert!(
            matches!(e, PerceptionError::MarkersDisagree { found: 4, .. }),
            "{e}"
        );
        assert_eq!(e.status(), ipc_schema::PerceptionStatus::TooFewMarkers);
        assert!(e.to_string().starts_with("plate markers disagree"), "{e}");
    }

    /// The fine view looked at in the band around the coarse outline gives the state of the
    /// whole box, on slabs thin and thick, round and elongated, from tilted views.
    #[test]
    fn the_band_gives_the_state_of_the_whole_fine_box() {
        use hw_config::plate::{CameraConfig, PlateConfig};
        use sim_camera::{render, Camera, Dough, RenderOptions, Scene};
        let cfg = CameraConfig::default();
        let doughs = [
            DoughShape::ellipse([0.012, -0.008], 0.13, 0.085, 0.44, 36, 0.0086),
            DoughShape::ellipse([-0.02, 0.01], 0.068, 0.056, -0.87, 36, 0.025),
            DoughShape::disk([0.03, 0.0], 0.06, 36, 0.012),
        ];
        let mut banded = 0;
        for (i, (d, pos)) in doughs
            .iter()
            .zip([
                [0.0, -0.32, 0.55],
                [0.30, -0.18, 0.50],
                [-0.26, -0.30, 0.45],
            ])
            .enumerate()
        {
            let cam = Camera::look_at(
                cfg.width as usize,
                cfg.height as usize,
                cfg.intrinsics,
                pos,
                [0.0; 3],
            )
            .unwrap();
            let mut scene = Scene::new(PlateConfig::default())
                .unwrap()
                .with_dough(Dough::Slab(d.clone()));
            scene.depth_noise = cfg.depth_noise;
            let (w, h) = (cam.width, cam.height);
            let (mut rgb, mut depth) = (vec![0u8; w * h * 3], vec![0u16; w * h]);
            let opts = RenderOptions {
                seed: 20 + i as u64,
                ..RenderOptions::default()
            };
            render(&scene, &cam, &opts, &mut rgb, Some(&mut depth)).unwrap();
            let f = FrameView {
                width: w,
                height: h,
                color: &rgb,
                order: ChannelOrder::Rgb,
                depth_mm: Some(&depth),
                intrinsics: Some(cam.intrinsics),
            };
            let mut band = Perception::new(PerceptionConfig::default()).unwrap();
            let mut whole = Perception::new(PerceptionConfig::default()).unwrap();
            whole.dense_fine_view_only = true;
            let got = band.process(&f).unwrap();
            banded += usize::from(!band.trace().dense_fine_view);
            let want = whole.process(&f).unwrap();
            assert!(whole.trace().dense_fine_view);
            assert_eq!(got, want, "dough {i}");
            assert_eq!(
                band.last_top_view().2.data_bytes().unwrap(),
                whole.last_top_view().2.data_bytes().unwrap(),
                "dough {i}: final masks differ"
            );
        }
        assert_eq!(banded, doughs.len(), "every scene was done in the band");
    }

    /// The doubling filters against the plain square filter (itself against a brute-force
    /// window), on random binary masks and blobs of all small sizes, borders included.
    #[test]
    fn the_doubling_square_filters_are_the_plain_ones() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for (w, h) in [
            (1, 1),
            (1, 7),
            (9, 1),
            (3, 4),
            (5, 5),
            (17, 12),
            (64, 40),
            (251, 183),
        ] {
            for density in [0.05, 0.5, 0.95] {
                let src: Vec<u8> = (0..w * h)
                    .map(|_| if rng.random_bool(density) { 255 } else { 0 })
                    .collect();
                for op in [u8::max as fn(u8, u8) -> u8, u8::min] {
                    let (mut a2, mut a4, mut tmp) = (Vec::new(), Vec::new(), Vec::new());
                    square_filters(&src, &mut a2, &mut a4, &mut tmp, w, h, op);
                    for (r, got) in [(2usize, &a2), (4, &a4)] {
                        let mut want = Vec::new();
                        square_filter(&src, &mut want, &mut tmp, w, h, r, op);
                        assert_eq!(got, &want, "{w}x{h} r {r} density {density}");
                        // Brute force on a few pixels.
                        for _ in 0..20 {
                            let (x, y) = (rng.random_range(0..w), rng.random_range(0..h));
                            let mut v = src[y * w + x];
                            for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                                for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                                    v = op(v, src[yy * w + xx]);
                                }
                            }
                            assert_eq!(want[y * w + x], v);
                        }
                    }
                }
            }
        }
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

    /// A grey frame of `w` x `h` with every buffer complete, so that only the checked property
    /// (size or intrinsics) can make it a bad frame; one that passes the checks has no plate.
    fn grey_frame(p: &mut Perception, w: usize, h: usize, k: Option<[f64; 4]>) -> PerceptionError {
        let color = vec![128u8; w * h * 3];
        let depth = vec![0u16; w * h];
        p.process(&FrameView {
            width: w,
            height: h,
            color: &color,
            order: ChannelOrder::Rgb,
            depth_mm: Some(&depth),
            intrinsics: k,
        })
        .unwrap_err()
    }

    #[test]
    fn a_frame_smaller_than_16_or_larger_than_16384_pixels_a_side_is_a_bad_frame() {
        let mut p = Perception::new(PerceptionConfig::default()).unwrap();
        for (w, h) in [(8, 8), (15, 64), (64, 15), (0, 0), (16385, 16), (16, 16385)] {
            let e = grey_frame(&mut p, w, h, None);
            assert_eq!(
                e.status(),
                ipc_schema::PerceptionStatus::BadFrame,
                "{w}x{h}: {e}"
            );
            assert!(
                e.to_string().contains(&format!("image size {w}x{h}")),
                "{e}"
            );
        }
        // The limits themselves are usable sizes: the grey frame gets as far as the markers.
        for (w, h) in [(16, 16), (16384, 16), (16, 16384)] {
            let e = grey_frame(&mut p, w, h, None);
            assert!(matches!(e, PerceptionError::NoPlate), "{w}x{h}: {e}");
        }
    }

    #[test]
    fn intrinsics_with_a_non_finite_value_or_a_focal_length_not_above_zero_are_a_bad_frame() {
        let mut p = Perception::new(PerceptionConfig::default()).unwrap();
        let good = [1060.0, 1060.0, 640.0, 480.0];
        for i in 0..4 {
            for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut k = good;
                k[i] = v;
                let e = grey_frame(&mut p, 64, 48, Some(k));
                assert_eq!(
                    e.status(),
                    ipc_schema::PerceptionStatus::BadFrame,
                    "{k:?}: {e}"
                );
                assert!(e.to_string().contains("intrinsics"), "{e}");
            }
        }
        for k in [
            [0.0, 1060.0, 640.0, 480.0],
            [-1060.0, 1060.0, 640.0, 480.0],
            [1060.0, 0.0, 640.0, 480.0],
            [1060.0, -1.0, 640.0, 480.0],
        ] {
            let e = grey_frame(&mut p, 64, 48, Some(k));
            assert_eq!(
                e.status(),
                ipc_schema::PerceptionStatus::BadFrame,
                "{k:?}: {e}"
            );
            assert!(e.to_string().contains(&format!("intrinsics {k:?}")), "{e}");
        }
        // A principal point off the image (or negative) is a usable camera, not a bad frame.
        for k in [good, [1060.0, 1060.0, -5.0, 1e6]] {
            let e = grey_frame(&mut p, 64, 48, Some(k));
            assert!(matches!(e, PerceptionError::NoPlate), "{k:?}: {e}");
        }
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
