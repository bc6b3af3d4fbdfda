//! `rodyman bench perception`: simulated 1280x960 frames of the tilted head camera to dough states
//! (issue 6 goal: p99 <= 10 ms on this machine), with depth (the full state, thickness included)
//! and from colour alone.
//!
//! The frames are a stream, as the perception process sees them: one scene (plate and dough
//! fixed), the camera on the head's neck swaying a few millimetres, and each frame with its own
//! lighting and pixel and depth noise. They are rendered by `sim_camera` before timing and fed in
//! a loop (the sway is periodic over the stream, so the loop has no jump). The pipeline tracks the
//! plate between frames ([`perception::PerceptionConfig::track_plate`]); reported apart:
//! - the stream's first frame, searched whole (cold: nothing to track yet, buffers allocated);
//! - the tracked frames (the headline figures, what the process pays per frame);
//! - the same frames with tracking off, every frame searched whole (the pipeline without the
//!   tracking), timed in alternating blocks with the tracked run so both see the same machine.
//!
//! Baseline measured in the same run: the colour conversion of a frame alone (`cv::cvtColor`
//! RGB -> gray, what any OpenCV pipeline pays before it starts). The median time of each pipeline
//! stage is reported too, tracked and searched whole.

use std::hint::black_box;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use hw_config::dough::DoughShape;
use hw_config::plate::{CameraConfig, DoughConfig, PlateConfig};
use opencv::prelude::*;
use perception::pipeline::PlateSearch;
use perception::{ChannelOrder, FrameView, Observation, Perception, PerceptionConfig};
use sim_camera::{Camera, Dough, Lighting, RenderOptions, Scene};

use crate::bench::stats::{summarize, Summary};

/// Goal of issue 6, milliseconds.
pub const GOAL_P99_MS: f64 = 10.0;

/// Frames timed per block before switching between the tracked and the whole-frame run.
const BLOCK: usize = 25;

#[derive(Parser, Debug)]
#[command(about = "Simulated 1280x960 tilted frames to dough states: p50/p99/max ms")]
struct Args {
    /// Print JSON (default: a table).
    #[arg(long)]
    json: bool,
    /// Timed frames per variant (RGB-D tracked and searched whole, RGB, baseline).
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Untimed frames first.
    #[arg(long, default_value_t = 10)]
    warmup: usize,
    /// Distinct frames rendered for the stream (one sway period), fed in a loop.
    #[arg(long, default_value_t = 16)]
    stream: usize,
}

/// One rendered frame of the stream.
pub struct Frame {
    rgb: Vec<u8>,
    depth: Vec<u16>,
    cam: Camera,
}

impl std::fmt::Debug for Frame {
    // The pixels are megabytes: say what the frame is, not what it holds.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Frame({}x{} RGB-D)", self.cam.width, self.cam.height)
    }
}

/// The dough of every frame: a slab of the default dough volume as an ellipse off the plate
/// centre.
fn truth() -> DoughShape {
    let mut truth = DoughShape::ellipse([0.01, -0.01], 0.12, 0.085, 0.4, 36, 0.0);
    truth.thickness = DoughConfig::default().volume / truth.area();
    truth
}

/// Frame `k` of a stream of `n`: the head camera as configured, its position and aim swaying
/// by up to 4 mm (one period over the stream), exposure, light direction and gradient varying,
/// pixel and depth noise seeded per frame. Frame 0 is the configured camera, default lighting and
/// seed (the frame this benchmark timed alone before it ran a stream), so its state check reads
/// as before.
fn frame(k: usize, n: usize) -> anyhow::Result<Frame> {
    let cfg = CameraConfig::default();
    let phase = std::f64::consts::TAU * k as f64 / n as f64;
    // Both vanish at frame 0.
    let (s, c) = (phase.sin(), 1.0 - phase.cos());
    let sway = 0.004;
    let p = cfg.position_in_plate;
    let t = cfg.look_at_in_plate;
    let cam = Camera::look_at(
        cfg.width as usize,
        cfg.height as usize,
        cfg.intrinsics,
        [
            p[0] + sway * s,
            p[1] + 0.5 * sway * c,
            p[2] + 0.5 * sway * s * c,
        ],
        [t[0] - 0.5 * sway * c, t[1] + 0.5 * sway * s, t[2]],
    )
    .context("camera")?;
    let mut scene = Scene::new(PlateConfig::default())
        .context("scene")?
        .with_dough(Dough::Slab(truth()));
    scene.depth_noise = cfg.depth_noise;
    let base = Lighting::default();
    scene.lighting = Lighting {
        exposure: base.exposure * (1.0 + 0.04 * (2.0 * phase).sin()),
        light_dir: [
            base.light_dir[0] + 0.1 * c,
            base.light_dir[1] + 0.1 * s,
            base.light_dir[2],
        ],
        gradient: [0.3 * s, -0.2 * c],
        ..base
    };
    let opts = RenderOptions {
        seed: 1 + k as u64,
        ..RenderOptions::default()
    };
    let img = sim_camera::render_owned(&scene, &cam, &opts)
        .with_context(|| format!("rendering frame {k}"))?;
    Ok(Frame {
        rgb: img.rgb,
        depth: img.depth_mm,
        cam,
    })
}

/// The stream of `n` frames (see `frame`: the head camera swaying), rendered on both cores
/// (rendering is not timed); the criterion bench `tools/benches/perception.rs` times the same
/// frames.
pub fn stream(n: usize) -> anyhow::Result<Vec<Frame>> {
    std::thread::scope(|sc| {
        let half: Vec<_> = (0..2)
            .map(|t| {
                sc.spawn(move || {
                    (t..n)
                        .step_by(2)
                        .map(|k| frame(k, n).map(|f| (k, f)))
                        .collect::<anyhow::Result<Vec<_>>>()
                })
            })
            .collect();
        let mut all = Vec::with_capacity(n);
        for h in half {
            all.extend(
                h.join()
                    .map_err(|_| anyhow::anyhow!("a render thread panicked"))??,
            );
        }
        all.sort_by_key(|(k, _)| *k);
        Ok(all.into_iter().map(|(_, f)| f).collect())
    })
}

/// The pipeline's view of a frame, with or without its depth image.
pub fn view(f: &Frame, depth: bool) -> FrameView<'_> {
    FrameView {
        width: f.cam.width,
        height: f.cam.height,
        color: &f.rgb,
        order: ChannelOrder::Rgb,
        depth_mm: depth.then_some(&f.depth[..]),
        intrinsics: Some(f.cam.intrinsics),
    }
}

/// Centre error (mm) and area error (%) of a state against the stream's dough.
fn state_error(obs: &Observation, truth: &DoughShape) -> (f64, f64) {
    let c = ((obs.shape.center[0] - truth.center[0]).powi(2)
        + (obs.shape.center[1] - truth.center[1]).powi(2))
    .sqrt()
        * 1e3;
    (c, (obs.area / truth.area() - 1.0) * 100.0)
}

/// The baseline: the frame's colour conversion alone.
pub fn to_gray(f: &Frame, gray: &mut opencv::core::Mat) -> anyhow::Result<()> {
    let flat = opencv::core::Mat::new_rows_cols_with_data(
        f.cam.height as i32,
        (f.cam.width * 3) as i32,
        &f.rgb[..],
    )?;
    let color = flat.reshape(3, f.cam.height as i32)?;
    opencv::imgproc::cvt_color(&color, gray, opencv::imgproc::COLOR_RGB2GRAY, 0)?;
    Ok(())
}

/// One timed run over the stream: times each frame, counts how its plate was searched and
/// gathers the stage times.
struct Run {
    p: Perception,
    depth: bool,
    ms: Vec<f64>,
    stages: Vec<Vec<f64>>,
    searches: [usize; 3],
    /// Frames whose fine view was looked at whole, not in the band around the coarse outline.
    dense: usize,
    next: usize,
}

impl Run {
    fn new(track: bool, depth: bool) -> anyhow::Result<Run> {
        let p = Perception::new(PerceptionConfig {
            track_plate: track,
            ..PerceptionConfig::default()
        })
        .context("perception")?;
        Ok(Run {
            p,
            depth,
            ms: Vec::new(),
            stages: vec![Vec::new(); perception::pipeline::STAGES.len()],
            searches: [0; 3],
            dense: 0,
            next: 0,
        })
    }

    /// Feeds the next `n` frames of the stream (timed when `timed`).
    fn feed(&mut self, frames: &[Frame], n: usize, timed: bool) -> anyhow::Result<()> {
        for _ in 0..n {
            let f = &frames[self.next % frames.len()];
            self.next += 1;
            let t0 = Instant::now();
            black_box(self.p.process(&view(f, self.depth))?);
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            if timed {
                self.ms.push(ms);
                let tr = self.p.trace();
                for (k, v) in tr.stage_us.iter().enumerate() {
                    self.stages[k].push(*v / 1e3);
                }
                self.dense += usize::from(tr.dense_fine_view);
                self.searches[match tr.plate_search {
                    PlateSearch::Full => 0,
                    PlateSearch::Tracked => 1,
                    PlateSearch::TrackLost => 2,
                }] += 1;
            }
        }
        Ok(())
    }

    fn stage_p50(&self) -> Vec<f64> {
        self.stages.iter().map(|v| summarize(v).p50).collect()
    }

    fn searches_json(&self) -> serde_json::Value {
        let [full, tracked, lost] = self.searches;
        serde_json::json!({"full": full, "tracked": tracked, "track_lost": lost, "dense_fine_view": self.dense})
    }
}

fn summary_json(s: &Summary) -> serde_json::Value {
    serde_json::json!({"p50": s.p50, "p90": s.p90, "p99": s.p99, "p999": s.p999, "max": s.max, "mean": s.mean, "n": s.n})
}

fn stages_json(p50: &[f64]) -> serde_json::Value {
    perception::pipeline::STAGES
        .iter()
        .zip(p50)
        .map(|(name, v)| (name.to_string(), serde_json::json!(v)))
        .collect::<serde_json::Map<_, _>>()
        .into()
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a: Args = crate::cli::parse("bench perception", args)?;
    if a.frames == 0 {
        anyhow::bail!("--frames must be at least 1");
    }
    if a.stream == 0 {
        anyhow::bail!("--stream must be at least 1");
    }
    // As the perception process does (see perception::keep_heap).
    let kept = perception::keep_heap();
    eprintln!(
        "bench perception: rendering a stream of {} 1280x960 frames ...",
        a.stream
    );
    let frames = stream(a.stream)?;
    let truth = truth();

    // The cold frame: a fresh pipeline, the stream's first frame.
    let mut tracked = Run::new(true, true)?;
    let t0 = Instant::now();
    let first = tracked
        .p
        .process(&view(&frames[0], true))
        .context("the stream's first frame gives no dough state")?;
    let cold_ms = t0.elapsed().as_secs_f64() * 1e3;
    tracked.next = 1;
    // The state found, checked against the rendered truth on every frame of the stream, tracked
    // and searched whole: a benchmark of a pipeline that finds nothing would time the early exit,
    // and a tracked frame must find what a whole search does.
    let (c0, a0) = state_error(&first, &truth);
    let (mut c_max, mut a_max) = (c0, a0.abs());
    let mut check = Perception::new(PerceptionConfig::default()).context("perception")?;
    let mut check_full = Perception::new(PerceptionConfig {
        track_plate: false,
        ..PerceptionConfig::default()
    })
    .context("perception")?;
    let mut max_diff_mm: f64 = 0.0;
    for (k, f) in frames.iter().chain(frames.iter()).enumerate() {
        let o = check
            .process(&view(f, true))
            .with_context(|| format!("stream frame {k} gives no dough state"))?;
        let w = check_full
            .process(&view(f, true))
            .with_context(|| format!("stream frame {k} gives no dough state"))?;
        let (c, ar) = state_error(&o, &truth);
        c_max = c_max.max(c);
        a_max = a_max.max(ar.abs());
        let d = ((o.shape.center[0] - w.shape.center[0]).powi(2)
            + (o.shape.center[1] - w.shape.center[1]).powi(2))
        .sqrt()
            * 1e3;
        max_diff_mm = max_diff_mm.max(d);
    }

    eprintln!(
        "bench perception: {} frames per variant, tracked and whole-frame runs alternating ...",
        a.frames
    );
    let mut full = Run::new(false, true)?;
    tracked.feed(&frames, a.warmup, false)?;
    full.feed(&frames, a.warmup, false)?;
    while tracked.ms.len() < a.frames {
        let n = BLOCK.min(a.frames - tracked.ms.len());
        tracked.feed(&frames, n, true)?;
        full.feed(&frames, n, true)?;
    }
    let mut rgb = Run::new(true, false)?;
    rgb.feed(&frames, a.warmup, false)?;
    rgb.feed(&frames, a.frames, true)?;
    let mut gray = opencv::core::Mat::default();
    let mut base = Vec::with_capacity(a.frames);
    for i in 0..a.warmup + a.frames {
        let t0 = Instant::now();
        to_gray(&frames[i % frames.len()], &mut gray)?;
        if i >= a.warmup {
            base.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    black_box(gray.rows());

    let (rgbd, whole, rgb_s, base) = (
        summarize(&tracked.ms),
        summarize(&full.ms),
        summarize(&rgb.ms),
        summarize(&base),
    );
    let (st_tracked, st_full) = (tracked.stage_p50(), full.stage_p50());
    let out = serde_json::json!({
        "frame": {
            "width": frames[0].cam.width,
            "height": frames[0].cam.height,
            "camera_position_in_plate": CameraConfig::default().position_in_plate,
            "camera": "head camera as configured (tilted, looking at the plate centre), swaying up to 4 mm over the stream; sim_camera render with lighting varying and pixel and depth noise seeded per frame",
            "stream_frames": frames.len(),
        },
        "frames": a.frames,
        "heap_kept": kept,
        "first_frame_cold_ms": cold_ms,
        "frame_to_state_rgbd_ms": summary_json(&rgbd),
        "frame_to_state_rgbd_searches": tracked.searches_json(),
        "frame_to_state_rgbd_full_search_ms": summary_json(&whole),
        "frame_to_state_rgbd_full_search_searches": full.searches_json(),
        "frame_to_state_rgb_ms": summary_json(&rgb_s),
        "frame_to_state_rgb_searches": rgb.searches_json(),
        "baseline_rgb_to_gray_ms": summary_json(&base),
        "baseline": "cv::cvtColor RGB -> gray of the same frames (colour conversion alone)",
        "stages_p50_ms": stages_json(&st_tracked),
        "stages_p50_ms_full_search": stages_json(&st_full),
        "state_check": {
            "center_error_mm": c0,
            "area_error_pct": a0,
            "stream_max_center_error_mm": c_max,
            "stream_max_abs_area_error_pct": a_max,
            "stream_max_tracked_vs_full_center_mm": max_diff_mm,
        },
        "goal_p99_ms": GOAL_P99_MS,
        "goals": {
            "rgbd_p99_le_10ms": rgbd.p99 <= GOAL_P99_MS,
            "rgb_p99_le_10ms": rgb_s.p99 <= GOAL_P99_MS,
            "rgbd_full_search_p99_le_10ms": whole.p99 <= GOAL_P99_MS,
        },
    });
    if a.json {
        crate::outln!("{}", serde_json::to_string_pretty(&out)?)?;
    } else {
        let line = |name: &str, s: &Summary| {
            crate::outln!(
                "{name:<34} p50 {:7.3} ms  p99 {:7.3} ms  max {:7.3} ms",
                s.p50,
                s.p99,
                s.max
            )
        };
        crate::outln!("{:<34} {cold_ms:7.3} ms", "first frame, cold (RGB-D)")?;
        line("frame -> state (RGB-D, tracked)", &rgbd)?;
        line("frame -> state (RGB-D, full search)", &whole)?;
        line("frame -> state (RGB, tracked)", &rgb_s)?;
        line("baseline RGB -> gray", &base)?;
        let [f, t, l] = tracked.searches;
        crate::outln!(
            "  RGB-D tracked run: {t} tracked, {l} track lost, {f} full searches; {} fine views looked at whole",
            tracked.dense
        )?;
        crate::outln!(
            "  {:<26} {:>9} {:>12}",
            "stage p50 (ms)",
            "tracked",
            "full search"
        )?;
        for (k, name) in perception::pipeline::STAGES.iter().enumerate() {
            crate::outln!("  {name:<26} {:9.3} {:12.3}", st_tracked[k], st_full[k])?;
        }
        crate::outln!(
            "goal p99 <= {GOAL_P99_MS} ms: RGB-D {}, RGB {}; state check: centre off by {c0:.2} mm, area {a0:+.2} % (stream: <= {c_max:.2} mm, <= {a_max:.2} %; tracked vs full <= {max_diff_mm:.4} mm)",
            if rgbd.p99 <= GOAL_P99_MS { "met" } else { "missed" },
            if rgb_s.p99 <= GOAL_P99_MS { "met" } else { "missed" },
        )?;
    }
    Ok(())
}
