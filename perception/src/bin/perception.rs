//! The `perception` process (DESIGN.md section 1): frames from a camera source in, `DoughState`
//! on iceoryx2 out, one state per frame, at the camera's rate, stamped with the frame's timestamp.
//! A frame that gives no trustworthy state publishes its status code (no plate, too few markers,
//! no dough, several blobs, touches the edge, overexposed, bad frame) with the shape zeroed.
//!
//! ```text
//! perception --source iceoryx2                 # RgbdFrame from the simulated camera / plant
//! perception --source file:plate.png --rate 5  # one image, republished (bench, bring-up)
//! perception --source video:run.mp4
//! perception --source v4l2:/dev/video0 --intrinsics 1060,1060,640,480
//! ```
//!
//! Statistics (frames, states, failures by status, processing time p50/p99/max) go to stderr every
//! few seconds; Ctrl-C or SIGTERM ends it.

use clap::Parser;
use hw_config::plate::{CameraConfig, PlateConfig};
use ipc_schema::{ports, service, DoughState, PerceptionStatus, RgbdFrame};
use perception::source::{Capture, SourceSpec};
use perception::{fill_dough_state, ChannelOrder, FrameView, Perception, PerceptionConfig};
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(about = "dough state from a camera source to iceoryx2")]
struct Args {
    /// iceoryx2 | file:PATH | video:PATH | v4l2:/dev/videoN
    #[arg(long, default_value = "iceoryx2")]
    source: SourceSpec,
    /// Hardware map (TOML): perception takes its plate and its descriptor's radius count
    /// (`[plate]`, `[dough] n_radii`), as the planner does; `--plate` and `--bins` override.
    #[arg(long)]
    map: Option<std::path::PathBuf>,
    /// Plate description (TOML, the layout of hw_config/config/plate.toml); default: the map's
    /// plate, else the DESIGN.md plate.
    #[arg(long)]
    plate: Option<String>,
    /// Number of radii N; default: the map's `[dough] n_radii`, else 36.
    #[arg(long)]
    bins: Option<usize>,
    /// Frame rate of file and video sources (a camera sets its own), Hz.
    #[arg(long, default_value_t = CameraConfig::default().fps)]
    rate: f64,
    /// Intrinsics `fx,fy,cx,cy` of a file/video/V4L2 source (iceoryx2 frames carry their own).
    #[arg(long)]
    intrinsics: Option<String>,
    /// Stop after this many frames (0: run until stopped).
    #[arg(long, default_value_t = 0)]
    max_frames: u64,
    /// Prefix of both service names (tests and side-by-side runs; empty in production).
    #[arg(long, default_value = "")]
    prefix: String,
    /// Seconds with no frame before a source counts as lost (iceoryx2 only, logged).
    #[arg(long, default_value_t = 2.0)]
    stale_after: f64,
}

/// Running counts for the stderr report.
struct Stats {
    frames: u64,
    by_status: [u64; 8],
    times_us: Vec<f64>,
    last_report: Instant,
}

impl Stats {
    fn new() -> Stats {
        Stats {
            frames: 0,
            by_status: [0; 8],
            times_us: Vec::with_capacity(1024),
            last_report: Instant::now(),
        }
    }

    fn record(&mut self, status: PerceptionStatus, us: f64) {
        self.frames += 1;
        self.by_status[(status.code() as usize).min(7)] += 1;
        self.times_us.push(us);
        if self.last_report.elapsed() >= Duration::from_secs(5) {
            self.report();
        }
    }

    fn report(&mut self) {
        let mut t = std::mem::take(&mut self.times_us);
        t.sort_by(|a, b| a.total_cmp(b));
        let pct = |q: f64| {
            if t.is_empty() {
                f64::NAN
            } else {
                t[((q * t.len() as f64).ceil() as usize).clamp(1, t.len()) - 1]
            }
        };
        let failures: Vec<String> = PerceptionStatus::ALL
            .iter()
            .filter(|s| **s != PerceptionStatus::Ok && self.by_status[s.code() as usize] > 0)
            .map(|s| format!("{s:?} {}", self.by_status[s.code() as usize]))
            .collect();
        eprintln!(
            "perception: {} frames, {} states, failures [{}], processing p50 {:.1} ms p99 {:.1} ms max {:.1} ms",
            self.frames,
            self.by_status[0],
            failures.join(", "),
            pct(0.5) / 1e3,
            pct(0.99) / 1e3,
            t.last().copied().unwrap_or(f64::NAN) / 1e3
        );
        self.last_report = Instant::now();
        t.clear();
        self.times_us = t;
    }
}

/// Why a command-line value was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
enum ArgError {
    /// `--rate` gives no usable frame period.
    #[error(
        "--rate must be a finite frame rate in Hz > 0 whose period 1/rate fits a duration, got {0}"
    )]
    Rate(f64),
    /// `--stale-after` gives no usable time.
    #[error("--stale-after must be a finite time in seconds > 0 that fits a duration, got {0}")]
    StaleAfter(f64),
}

/// The frame period of `--rate`. A rate that is positive but so small that 1/rate overflows (or
/// is infinite) is refused with the others: `Duration::from_secs_f64` would panic on it.
fn frame_period(rate: f64) -> Result<Duration, ArgError> {
    if !(rate.is_finite() && rate > 0.0) {
        return Err(ArgError::Rate(rate));
    }
    Duration::try_from_secs_f64(1.0 / rate).map_err(|_| ArgError::Rate(rate))
}

/// The time of `--stale-after`. Zero is refused too: every 2 ms poll without a frame would count
/// as a lost source.
fn stale_after(secs: f64) -> Result<Duration, ArgError> {
    if !(secs.is_finite() && secs > 0.0) {
        return Err(ArgError::StaleAfter(secs));
    }
    Duration::try_from_secs_f64(secs).map_err(|_| ArgError::StaleAfter(secs))
}

/// The image size of an iceoryx2 `RgbdFrame` from its header, or why the frame cannot be read: a
/// frame of another schema version may lay its fields out differently, and a size beyond the
/// payload's arrays would slice past them (a panic, not a status). Any size within them goes to
/// the pipeline, which refuses what it cannot use with its own reason.
fn frame_size(
    version: u32,
    width: u32,
    height: u32,
) -> Result<(usize, usize), perception::PerceptionError> {
    if version != ipc_schema::SCHEMA_VERSION {
        return Err(perception::PerceptionError::BadFrame(format!(
            "RgbdFrame schema version {version} (this build reads {})",
            ipc_schema::SCHEMA_VERSION
        )));
    }
    let (w, h) = (width as usize, height as usize);
    if w > ipc_schema::MAX_IMAGE_WIDTH || h > ipc_schema::MAX_IMAGE_HEIGHT {
        return Err(perception::PerceptionError::BadFrame(format!(
            "RgbdFrame of {width}x{height} exceeds the {}x{} payload",
            ipc_schema::MAX_IMAGE_WIDTH,
            ipc_schema::MAX_IMAGE_HEIGHT
        )));
    }
    Ok((w, h))
}

/// Publishes the result of one frame.
fn publish(
    publisher: &ports::Publisher<DoughState>,
    result: &Result<perception::Observation, perception::PerceptionError>,
    seq: u64,
    frame_ts: u64,
) -> anyhow::Result<()> {
    let mut sample = ports::loan_default(publisher)?;
    fill_dough_state(sample.payload_mut(), result, seq, frame_ts);
    sample.send().map_err(ports::IpcError::Send)?;
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("perception: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> anyhow::Result<()> {
    let a = hw_config::cli::parse_or_exit::<Args>("perception");
    // Before anything else runs or prints: a bad value gets its one line.
    let period = frame_period(a.rate)?;
    let stale = stale_after(a.stale_after)?;
    let map = a
        .map
        .as_deref()
        .map(|m| hw_config::map::HardwareMap::load_validated(Some(m)))
        .transpose()?;
    let plate = match (&a.plate, &map) {
        (Some(p), _) => PlateConfig::load(std::path::Path::new(p))?,
        (None, Some(m)) => m.plate.clone(),
        (None, None) => PlateConfig::default(),
    };
    let bins = a
        .bins
        .or(map.as_ref().map(|m| m.dough.n_radii))
        .unwrap_or(hw_config::dough::DEFAULT_RADII);
    let intrinsics = a
        .intrinsics
        .as_deref()
        .map(perception::source::parse_intrinsics)
        .transpose()?;
    if !perception::keep_heap() {
        eprintln!(
            "perception: warning: the allocator settings were refused (page faults per frame)"
        );
    }
    let mut p = Perception::new(PerceptionConfig {
        plate,
        n_radii: bins,
        ..PerceptionConfig::default()
    })?;
    let node = ports::open_node("perception")?;
    let state_service = format!("{}{}", a.prefix, service::DOUGH_STATE);
    let frame_service = format!("{}{}", a.prefix, service::RGBD_FRAME);
    let publisher = ports::publisher::<DoughState>(&node, &state_service)?;
    let mut stats = Stats::new();
    let mut seq = 0u64;
    let done = |seq: u64| a.max_frames > 0 && seq >= a.max_frames;

    match &a.source {
        SourceSpec::Iceoryx2 => {
            let sub = ports::subscriber::<RgbdFrame>(&node, &frame_service)?;
            eprintln!("perception: waiting for RgbdFrame on {frame_service}");
            let mut last_frame = Instant::now();
            let mut warned = false;
            while !done(seq) {
                // Frames arrive at 15-30 Hz: a 2 ms poll costs nothing and keeps latency low.
                if node.wait(Duration::from_millis(2)).is_err() {
                    break;
                }
                let Some(sample) = ports::receive_latest(&sub)? else {
                    if !warned && last_frame.elapsed() > stale {
                        eprintln!("perception: no frame for {:.1} s", stale.as_secs_f64());
                        warned = true;
                    }
                    continue;
                };
                last_frame = Instant::now();
                warned = false;
                let f: &RgbdFrame = sample.payload();
                let t0 = Instant::now();
                let result = frame_size(f.version, f.width, f.height).and_then(|(w, h)| {
                    p.process(&FrameView {
                        width: w,
                        height: h,
                        color: &f.rgb[..w * h * 3],
                        order: ChannelOrder::Rgb,
                        depth_mm: (f.has_depth != 0).then(|| &f.depth_mm[..w * h]),
                        intrinsics: Some(f.intrinsics),
                    })
                });
                let status = result
                    .as_ref()
                    .map(|_| PerceptionStatus::Ok)
                    .unwrap_or_else(|e| e.status());
                seq += 1;
                publish(&publisher, &result, seq, f.timestamp_ns)?;
                stats.record(status, t0.elapsed().as_secs_f64() * 1e6);
            }
        }
        SourceSpec::File(path) => {
            let img = perception::source::read_image(path)?;
            let mut next = Instant::now();
            while !done(seq) {
                let ts = ipc_schema::monotonic_ns();
                let t0 = Instant::now();
                let result = p.process(&FrameView {
                    width: img.width,
                    height: img.height,
                    color: &img.bgr,
                    order: ChannelOrder::Bgr,
                    depth_mm: None,
                    intrinsics,
                });
                let status = result
                    .as_ref()
                    .map(|_| PerceptionStatus::Ok)
                    .unwrap_or_else(|e| e.status());
                seq += 1;
                publish(&publisher, &result, seq, ts)?;
                stats.record(status, t0.elapsed().as_secs_f64() * 1e6);
                next += period;
                if node
                    .wait(next.saturating_duration_since(Instant::now()))
                    .is_err()
                {
                    break;
                }
            }
        }
        SourceSpec::Video(_) | SourceSpec::V4l2(_) => {
            let (mut cap, paced) = match &a.source {
                SourceSpec::Video(path) => (Capture::video(path)?, true),
                SourceSpec::V4l2(dev) => (Capture::v4l2(dev)?, false),
                SourceSpec::Iceoryx2 | SourceSpec::File(_) => unreachable!("matched above"),
            };
            let mut next = Instant::now();
            while !done(seq) {
                // A camera blocks in read() until its next exposure; a file is paced at --rate.
                let Some(img) = cap.read_frame()? else {
                    eprintln!("perception: end of video");
                    break;
                };
                let ts = ipc_schema::monotonic_ns();
                let t0 = Instant::now();
                let result = p.process(&FrameView {
                    width: img.width,
                    height: img.height,
                    color: &img.bgr,
                    order: ChannelOrder::Bgr,
                    depth_mm: None,
                    intrinsics,
                });
                let status = result
                    .as_ref()
                    .map(|_| PerceptionStatus::Ok)
                    .unwrap_or_else(|e| e.status());
                seq += 1;
                publish(&publisher, &result, seq, ts)?;
                stats.record(status, t0.elapsed().as_secs_f64() * 1e6);
                if paced {
                    next += period;
                    if node
                        .wait(next.saturating_duration_since(Instant::now()))
                        .is_err()
                    {
                        break;
                    }
                }
            }
        }
    }
    stats.report();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rate_without_a_usable_period_is_refused_and_a_usual_one_gives_its_period() {
        assert_eq!(frame_period(5.0), Ok(Duration::from_millis(200)));
        // 5e-324 is positive and finite, but 1/rate is infinite; 1e-300 overflows a Duration.
        for bad in [0.0, -0.0, -5.0, f64::NAN, f64::INFINITY, 5e-324, 1e-300] {
            let e = frame_period(bad).unwrap_err();
            let ArgError::Rate(got) = e.clone() else {
                panic!("{e:?} is not a rate error");
            };
            assert_eq!(got.to_bits(), bad.to_bits());
            assert!(e.to_string().starts_with("--rate must be"), "{e}");
        }
    }

    #[test]
    fn a_stale_after_that_is_no_usable_time_is_refused_and_a_usual_one_is_kept() {
        assert_eq!(stale_after(2.0), Ok(Duration::from_secs(2)));
        assert_eq!(stale_after(0.25), Ok(Duration::from_millis(250)));
        for bad in [
            0.0,
            -0.0,
            -2.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1e300,
        ] {
            let e = stale_after(bad).unwrap_err();
            let ArgError::StaleAfter(got) = e.clone() else {
                panic!("{e:?} is not a stale-after error");
            };
            assert_eq!(got.to_bits(), bad.to_bits());
            assert!(e.to_string().starts_with("--stale-after must be"), "{e}");
        }
    }

    #[test]
    fn a_frame_of_another_schema_version_is_a_bad_frame_naming_both_versions() {
        let v = ipc_schema::SCHEMA_VERSION;
        // Older, newer and the zero of a payload nobody stamped: each is refused, even with a
        // size that fits, since its fields may not be where this build reads them.
        for bad in [v - 1, v + 1, 0, u32::MAX] {
            let e = frame_size(bad, 640, 480).unwrap_err();
            assert_eq!(e.status(), PerceptionStatus::BadFrame, "{e}");
            assert!(
                e.to_string()
                    .contains(&format!("schema version {bad} (this build reads {v})")),
                "{e}"
            );
        }
    }

    #[test]
    fn a_frame_larger_than_the_payload_is_a_bad_frame_and_the_largest_that_fits_is_read() {
        let (mw, mh) = (
            ipc_schema::MAX_IMAGE_WIDTH as u32,
            ipc_schema::MAX_IMAGE_HEIGHT as u32,
        );
        let v = ipc_schema::SCHEMA_VERSION;
        // One pixel too wide, one too tall, both, and the widest a u32 holds.
        for (w, h) in [(mw + 1, mh), (mw, mh + 1), (mw + 1, mh + 1), (u32::MAX, 1)] {
            let e = frame_size(v, w, h).unwrap_err();
            assert_eq!(e.status(), PerceptionStatus::BadFrame, "{e}");
            assert!(
                e.to_string().contains(&format!(
                    "RgbdFrame of {w}x{h} exceeds the {mw}x{mh} payload"
                )),
                "{e}"
            );
        }
        // The limits themselves are the payload's size and must be read, as must a small frame
        // (which the pipeline, not this check, refuses as too small).
        assert_eq!(frame_size(v, mw, mh).unwrap(), (mw as usize, mh as usize));
        assert_eq!(frame_size(v, 8, 8).unwrap(), (8, 8));
    }
}
