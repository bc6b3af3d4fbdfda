//! Renders one simulated head-camera frame to a PNG pair and prints its ground truth, for looking
//! at what perception sees and for feeding `rodyman perceive`:
//!
//! ```text
//! cargo run --release -p sim_camera --example render -- --out /tmp/frame \
//!     --ellipse 0.12,0.08,30 --thickness 0.01 --camera 0.1,-0.35,0.5
//! rodyman perceive --image /tmp/frame.png --depth /tmp/frame_depth.png \
//!     --intrinsics 1060,1060,640,480
//! ```
//!
//! Writes `OUT.png` (8-bit RGB), `OUT_depth.png` (16-bit, mm along the optical axis) and prints
//! `{"truth": state, "intrinsics": [...]}` as JSON.

use anyhow::Context;
use clap::Parser;
use hw_config::dough::DoughShape;
use hw_config::plate::{CameraConfig, PlateConfig};
use sim_camera::{render, Camera, Dough, RenderOptions, Scene};

#[derive(Parser, Debug)]
struct Args {
    /// Output path prefix.
    #[arg(long)]
    out: String,
    /// Dough ellipse `A,B,DEG`: semi-axes in metres, long axis DEG from +x of D.
    #[arg(long, default_value = "0.11,0.08,25")]
    ellipse: String,
    /// Dough centre `X,Y` in D.
    #[arg(long, default_value = "0.01,-0.005")]
    center: String,
    /// Slab thickness, metres.
    #[arg(long, default_value_t = 0.01)]
    thickness: f64,
    /// Render the default 300 cm^3 ball instead of a slab.
    #[arg(long)]
    ball: bool,
    /// Camera position `X,Y,Z` in D (looks at the plate centre); default: the head camera.
    #[arg(long)]
    camera: Option<String>,
    /// Noise seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn floats(s: &str, n: usize, what: &str) -> anyhow::Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--{what} `{s}` is not a comma-separated list of numbers"))?;
    anyhow::ensure!(v.len() == n, "--{what} `{s}` needs {n} numbers");
    Ok(v)
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let e = floats(&a.ellipse, 3, "ellipse")?;
    let c = floats(&a.center, 2, "center")?;
    let cfg = CameraConfig::default();
    let pos = match &a.camera {
        Some(s) => {
            let p = floats(s, 3, "camera")?;
            [p[0], p[1], p[2]]
        }
        None => cfg.position_in_plate,
    };
    let cam = Camera::look_at(
        cfg.width as usize,
        cfg.height as usize,
        cfg.intrinsics,
        pos,
        [0.0; 3],
    )?;
    let dough = if a.ball {
        Dough::Ball {
            center: [c[0], c[1]],
            radius: hw_config::plate::DoughConfig::default().ball_radius(),
        }
    } else {
        Dough::Slab(DoughShape::ellipse(
            [c[0], c[1]],
            e[0],
            e[1],
            e[2].to_radians(),
            36,
            a.thickness,
        ))
    };
    let truth = dough.ground_truth(36)?;
    let mut scene = Scene::new(PlateConfig::default())?.with_dough(dough);
    scene.depth_noise = cfg.depth_noise;
    let (w, h) = (cam.width, cam.height);
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![0u16; w * h];
    let opts = RenderOptions {
        seed: a.seed,
        ..RenderOptions::default()
    };
    render(&scene, &cam, &opts, &mut rgb, Some(&mut depth))?;
    sim_camera::write_rgb_png(format!("{}.png", a.out).as_ref(), w, h, &rgb)?;
    sim_camera::write_depth_png(format!("{}_depth.png", a.out).as_ref(), w, h, &depth)?;
    println!(
        "{}",
        serde_json::json!({ "truth": truth, "intrinsics": cam.intrinsics })
    );
    Ok(())
}
