//! `rodyman bench perception`: one simulated 1280x960 frame of the tilted head camera to a dough
//! state (issue 6 goal: p99 <= 10 ms on this machine), with depth (the full state, thickness
//! included) and from colour alone. Baseline measured in the same run: the colour conversion of
//! the same frame alone (`cv::cvtColor` RGB -> gray, what any OpenCV pipeline pays before it
//! starts). The frame is rendered once by `sim_camera` before timing; the median time of each
//! pipeline stage is reported too.
//!
//! The same frame set-up as the criterion bench `tools/benches/perception.rs`, as a plain timing
//! loop: warm-up, N samples, [`summarize`].

use std::hint::black_box;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use hw_config::dough::DoughShape;
use hw_config::plate::{CameraConfig, DoughConfig, PlateConfig};
use opencv::prelude::*;
use perception::{ChannelOrder, FrameView, Perception, PerceptionConfig};
use sim_camera::{render, Camera, Dough, RenderOptions, Scene};

use crate::bench::stats::{summarize, Summary};

/// Goal of issue 6, milliseconds.
pub const GOAL_P99_MS: f64 = 10.0;

#[derive(Parser, Debug)]
#[command(about = "One simulated 1280x960 tilted frame to a dough state: p50/p99/max ms")]
struct Args {
    /// Print JSON (default: a table).
    #[arg(long)]
    json: bool,
    /// Timed frames per variant (RGB-D, RGB, baseline).
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Untimed frames first.
    #[arg(long, default_value_t = 10)]
    warmup: usize,
}

struct Frame {
    rgb: Vec<u8>,
    depth: Vec<u16>,
    cam: Camera,
    truth: DoughShape,
}

/// The head camera as configured (behind and above the plate, tilted), a slab of the default
/// dough volume as an ellipse off the plate centre, depth with the configured noise.
fn frame() -> anyhow::Result<Frame> {
    let cfg = CameraConfig::default();
    let cam = Camera::from_config(&cfg).context("camera")?;
    let mut truth = DoughShape::ellipse([0.01, -0.01], 0.12, 0.085, 0.4, 36, 0.0);
    truth.thickness = DoughConfig::default().volume / truth.area();
    let mut scene = Scene::new(PlateConfig::default())
        .context("scene")?
        .with_dough(Dough::Slab(truth.clone()));
    scene.depth_noise = cfg.depth_noise;
    let (w, h) = (cam.width, cam.height);
    let (mut rgb, mut depth) = (vec![0u8; w * h * 3], vec![0u16; w * h]);
    render(
        &scene,
        &cam,
        &RenderOptions::default(),
        &mut rgb,
        Some(&mut depth),
    )
    .context("rendering the frame")?;
    Ok(Frame {
        rgb,
        depth,
        cam,
        truth,
    })
}

fn view(f: &Frame, depth: bool) -> FrameView<'_> {
    FrameView {
        width: f.cam.width,
        height: f.cam.height,
        color: &f.rgb,
        order: ChannelOrder::Rgb,
        depth_mm: depth.then_some(&f.depth[..]),
        intrinsics: Some(f.cam.intrinsics),
    }
}

fn to_gray(f: &Frame, gray: &mut opencv::core::Mat) -> anyhow::Result<()> {
    let flat = opencv::core::Mat::new_rows_cols_with_data(
        f.cam.height as i32,
        (f.cam.width * 3) as i32,
        &f.rgb[..],
    )?;
    let color = flat.reshape(3, f.cam.height as i32)?;
    opencv::imgproc::cvt_color(&color, gray, opencv::imgproc::COLOR_RGB2GRAY, 0)?;
    Ok(())
}

fn time_ms(
    warmup: usize,
    n: usize,
    mut f: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<Vec<f64>> {
    for _ in 0..warmup {
        f()?;
    }
    let mut t = Vec::with_capacity(n);
    for _ in 0..n {
        let t0 = Instant::now();
        f()?;
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    Ok(t)
}

fn summary_json(s: &Summary) -> serde_json::Value {
    serde_json::json!({"p50": s.p50, "p90": s.p90, "p99": s.p99, "p999": s.p999, "max": s.max, "mean": s.mean, "n": s.n})
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a: Args = crate::cli::parse("bench perception", args)?;
    if a.frames == 0 {
        anyhow::bail!("--frames must be at least 1");
    }
    // As the perception process does (see perception::keep_heap).
    let kept = perception::keep_heap();
    eprintln!("bench perception: rendering one 1280x960 frame ...");
    let f = frame()?;
    let mut p = Perception::new(PerceptionConfig::default()).context("perception")?;
    // The state found, checked against the rendered truth: a benchmark of a pipeline that finds
    // nothing would time the early exit.
    let obs = p
        .process(&view(&f, true))
        .context("the simulated frame gives no dough state")?;
    let center_error_mm = ((obs.shape.center[0] - f.truth.center[0]).powi(2)
        + (obs.shape.center[1] - f.truth.center[1]).powi(2))
    .sqrt()
        * 1e3;
    let area_error_pct = (obs.area / f.truth.area() - 1.0) * 100.0;

    eprintln!("bench perception: {} frames per variant ...", a.frames);
    let rgbd = time_ms(a.warmup, a.frames, || {
        black_box(p.process(&view(&f, true))?);
        Ok(())
    })?;
    // Median per stage, from the trace of the same RGB-D frames.
    let mut per: Vec<Vec<f64>> = vec![Vec::new(); perception::pipeline::STAGES.len()];
    for _ in 0..a.frames.min(60) {
        p.process(&view(&f, true))?;
        for (k, v) in p.trace().stage_us.iter().enumerate() {
            if let Some(s) = per.get_mut(k) {
                s.push(*v / 1e3);
            }
        }
    }
    let rgb = time_ms(a.warmup, a.frames, || {
        black_box(p.process(&view(&f, false))?);
        Ok(())
    })?;
    let mut gray = opencv::core::Mat::default();
    let base = time_ms(a.warmup, a.frames, || to_gray(&f, &mut gray))?;
    black_box(gray.rows());

    let (rgbd, rgb, base) = (summarize(&rgbd), summarize(&rgb), summarize(&base));
    let stages: serde_json::Map<String, serde_json::Value> = perception::pipeline::STAGES
        .iter()
        .zip(&per)
        .map(|(name, v)| (name.to_string(), serde_json::json!(summarize(v).p50)))
        .collect();
    let out = serde_json::json!({
        "frame": {
            "width": f.cam.width,
            "height": f.cam.height,
            "camera_position_in_plate": CameraConfig::default().position_in_plate,
            "camera": "head camera as configured (tilted, looking at the plate centre), sim_camera render with depth noise",
        },
        "frames": a.frames,
        "heap_kept": kept,
        "frame_to_state_rgbd_ms": summary_json(&rgbd),
        "frame_to_state_rgb_ms": summary_json(&rgb),
        "baseline_rgb_to_gray_ms": summary_json(&base),
        "baseline": "cv::cvtColor RGB -> gray of the same frame (colour conversion alone)",
        "stages_p50_ms": stages,
        "state_check": {"center_error_mm": center_error_mm, "area_error_pct": area_error_pct},
        "goal_p99_ms": GOAL_P99_MS,
        "goals": {
            "rgbd_p99_le_10ms": rgbd.p99 <= GOAL_P99_MS,
            "rgb_p99_le_10ms": rgb.p99 <= GOAL_P99_MS,
        },
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        let line = |name: &str, s: &Summary| {
            println!(
                "{name:<28} p50 {:7.3} ms  p99 {:7.3} ms  max {:7.3} ms",
                s.p50, s.p99, s.max
            )
        };
        line("frame -> state (RGB-D)", &rgbd);
        line("frame -> state (RGB)", &rgb);
        line("baseline RGB -> gray", &base);
        for (name, v) in perception::pipeline::STAGES.iter().zip(&per) {
            println!("  stage {name:<20} p50 {:7.3} ms", summarize(v).p50);
        }
        println!(
            "goal p99 <= {GOAL_P99_MS} ms: RGB-D {}, RGB {}; state check: centre off by {center_error_mm:.2} mm, area {area_error_pct:+.2} %",
            if rgbd.p99 <= GOAL_P99_MS { "met" } else { "missed" },
            if rgb.p99 <= GOAL_P99_MS { "met" } else { "missed" },
        );
    }
    Ok(())
}
