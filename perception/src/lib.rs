//! Plate and dough recognition (chapter section 9.4, DESIGN.md section 6): from one camera frame
//! (colour, optionally depth) to the dough state C_Y of eq. 9.1/9.2 in the plate frame D.
//!
//! Data flow: camera (V4L2, files, or `RgbdFrame` from the simulated camera) -> [`Perception`]
//! -> [`Observation`] (a `hw_config::dough::DoughShape` plus quality) -> `ipc_schema::DoughState`
//! for the planner. A frame that cannot give a trustworthy state returns a [`PerceptionError`]
//! whose [`PerceptionError::status`] is published instead: the planner waits, it never acts on a
//! guess.
//!
//! The pipeline ([`pipeline`]): ArUco markers -> image-to-plate homography -> metric top view ->
//! HSV segmentation -> one plausible blob -> parallax correction of the dough's height -> radii
//! ([`describe`]) -> thickness from depth ([`depth`]) or volume / area.

pub mod debug;
pub mod depth;
pub mod describe;
pub mod pipeline;
pub mod source;
pub mod warp;

pub use pipeline::{ChannelOrder, FrameView, Observation, Perception, PerceptionConfig, Quality};

/// Keeps freed heap memory in the process instead of returning it to the kernel (glibc
/// `mallopt`: no mmap for large blocks, no trimming). OpenCV allocates and frees its temporaries
/// on every frame; with glibc's defaults the larger ones are mmapped and unmapped each time, about
/// 270 page faults per 1280x960 frame, which in this VM land in the latency tail. A process that
/// runs the pipeline at the camera rate (the `perception` process, `rodyman bench perception`)
/// calls this once at start; a library user decides for their own process. Returns whether
/// glibc accepted both settings.
pub fn keep_heap() -> bool {
    // 1 GiB: above any frame temporary, so nothing is mmapped or trimmed per frame; the heap then
    // stays at its high-water mark (tens of MB for this pipeline).
    const LIMIT: libc::c_int = 1 << 30;
    // SAFETY: mallopt only sets glibc allocator parameters; called before the pipeline runs.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, LIMIT) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, LIMIT) == 1
    }
}

use ipc_schema::PerceptionStatus;

/// Why a frame gave no state. Each variant maps to the status code published in its place.
#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    /// No plate marker in view.
    #[error("no plate: none of the plate's ArUco markers was found")]
    NoPlate,
    /// Some markers, not enough for a trustworthy homography.
    #[error("too few plate markers: found {found} (ids {ids:?}), need {need}")]
    TooFewMarkers {
        /// Markers found.
        found: usize,
        /// Their ids.
        ids: Vec<u32>,
        /// Markers needed.
        need: usize,
    },
    /// The markers found do not lie where the plate puts them: their homography misses the
    /// corners by more than the bound, with all of them and with any one left out (a marker
    /// misread, moved, or a second plate in view). Published as TooFewMarkers: too few markers
    /// that agree.
    #[error(
        "plate markers disagree: their homography misses the corners by {rms_px:.1} px RMS \
         (bound {bound_px:.1} px), and by more than the bound with any one of the {found} \
         left out"
    )]
    MarkersDisagree {
        /// RMS reprojection error of all markers, pixels.
        rms_px: f64,
        /// `PerceptionConfig::max_reprojection_px`.
        bound_px: f64,
        /// Markers found.
        found: usize,
    },
    /// No dough-coloured blob of plausible size on the plate.
    #[error("no dough: no dough-coloured blob of at least {min_area_cm2:.1} cm^2 on the plate")]
    NoDough {
        /// Smallest blob area accepted, cm^2.
        min_area_cm2: f64,
    },
    /// More than one plausible blob and none that dominates: which one is the dough is a guess.
    #[error(
        "several dough blobs: {count} blobs of at least {min_area_cm2:.1} cm^2, the others \
         together {rest_percent:.0} % of the largest (fragments may hold up to \
         max_fragment_share of it)"
    )]
    SeveralBlobs {
        /// Blobs found.
        count: usize,
        /// Smallest blob area counted, cm^2.
        min_area_cm2: f64,
        /// Area of all but the largest over the largest's, percent.
        rest_percent: f64,
    },
    /// The dough reaches the plate edge or a marker: part of its outline is not seen.
    #[error("the dough touches the plate edge or a marker (within {margin_mm:.1} mm)")]
    TouchesEdge {
        /// Margin of the edge zone, mm.
        margin_mm: f64,
    },
    /// Too much of the frame is clipped white to trust the colours.
    #[error("overexposed frame: {percent:.0} % of the pixels are saturated (limit {limit:.0} %)")]
    Overexposed {
        /// Saturated share of the pixels, percent.
        percent: f64,
        /// Limit, percent.
        limit: f64,
    },
    /// The frame itself is unusable (size, buffer lengths, format).
    #[error("bad frame: {0}")]
    BadFrame(String),
    /// An OpenCV call failed (a bug or an exotic input, reported as a bad frame).
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

impl PerceptionError {
    /// The status code published for this failure.
    pub fn status(&self) -> PerceptionStatus {
        match self {
            PerceptionError::NoPlate => PerceptionStatus::NoPlate,
            PerceptionError::TooFewMarkers { .. } | PerceptionError::MarkersDisagree { .. } => {
                PerceptionStatus::TooFewMarkers
            }
            PerceptionError::NoDough { .. } => PerceptionStatus::NoDough,
            PerceptionError::SeveralBlobs { .. } => PerceptionStatus::SeveralBlobs,
            PerceptionError::TouchesEdge { .. } => PerceptionStatus::TouchesEdge,
            PerceptionError::Overexposed { .. } => PerceptionStatus::Overexposed,
            PerceptionError::BadFrame(_) | PerceptionError::OpenCv(_) => PerceptionStatus::BadFrame,
        }
    }
}

/// Fills a `DoughState` payload from a perception result (a failure publishes only its status,
/// the state fields zeroed, so nobody can read a stale shape as current).
pub fn fill_dough_state(
    out: &mut ipc_schema::DoughState,
    result: &Result<Observation, PerceptionError>,
    seq: u64,
    frame_timestamp_ns: u64,
) {
    out.version = ipc_schema::SCHEMA_VERSION;
    out.seq = seq;
    out.frame_timestamp_ns = frame_timestamp_ns;
    out.radii = [0.0; ipc_schema::MAX_RADII];
    out.center = [0.0; 2];
    out.theta = 0.0;
    out.thickness = 0.0;
    out.area = 0.0;
    out.n_radii = 0;
    out.markers_used = 0;
    out.reprojection_error_px = 0.0;
    out.mask_area_px = 0.0;
    out.convexity = 0.0;
    out.fragment_area = 0.0;
    out.fragments = 0;
    match result {
        Ok(obs) => {
            out.status = PerceptionStatus::Ok.code();
            let n = obs.shape.radii.len().min(ipc_schema::MAX_RADII);
            out.n_radii = n as u32;
            out.radii[..n].copy_from_slice(&obs.shape.radii[..n]);
            out.center = obs.shape.center;
            out.theta = obs.shape.theta;
            out.thickness = obs.shape.thickness;
            out.area = obs.area;
            out.markers_used = obs.quality.markers_used as u32;
            out.reprojection_error_px = obs.quality.reprojection_error_px;
            out.mask_area_px = obs.quality.mask_area_px;
            out.convexity = obs.quality.convexity;
            out.fragment_area = obs.quality.fragment_area;
            out.fragments = obs.quality.fragments as u64;
        }
        Err(e) => {
            out.status = e.status().code();
            if let PerceptionError::TooFewMarkers { found, .. } = e {
                out.markers_used = *found as u32;
            }
        }
    }
    out.timestamp_ns = ipc_schema::monotonic_ns();
}
