//! `rodyman perceive` (DESIGN.md section 9): the dough state of one camera image, and optionally
//! its depth image, as JSON on stdout:
//!
//! ```text
//! rodyman perceive --image FILE [--depth FILE --intrinsics fx,fy,cx,cy] [--bins N] [--plate FILE]
//!                  [--debug-image FILE]
//! {"center": [cx, cy], "theta": rad, "radii": [...], "thickness": m, "area": m2}
//! ```
//!
//! Depth is a 16-bit PNG in millimetres along the optical axis, pixel-aligned with the image. No
//! plate, no dough (or any other perception failure) is an error with one line on stderr, never a
//! guessed state. `--debug-image` writes the picture of what perception saw (markers, top view,
//! contour, radii), also when it fails. Simulated test frames: `cargo run --release -p sim_camera
//! --example render -- --out /tmp/frame`.

use anyhow::Context;
use clap::Parser;
use hw_config::plate::PlateConfig;
use perception::{ChannelOrder, FrameView, Perception, PerceptionConfig};

/// Arguments of `rodyman perceive`.
#[derive(Parser, Debug)]
#[command(about = "dough state from a camera image (and depth)")]
pub struct Args {
    /// Colour image of the plate (PNG, JPEG, ...).
    #[arg(long)]
    image: String,
    /// Depth image: 16-bit PNG, millimetres along the optical axis, aligned with the image.
    #[arg(long, requires = "intrinsics")]
    depth: Option<String>,
    /// Pinhole intrinsics `fx,fy,cx,cy` in pixels (default: the head camera's, scaled).
    #[arg(long)]
    intrinsics: Option<String>,
    /// Number of radii N.
    #[arg(long, default_value_t = hw_config::dough::DEFAULT_RADII)]
    bins: usize,
    /// Plate description (TOML, hw_config PlateConfig); default: the DESIGN.md plate.
    #[arg(long)]
    plate: Option<String>,
    /// Writes the debug picture (markers, top view, contour, radii) to this file.
    #[arg(long)]
    debug_image: Option<String>,
}

/// The printed state, fields in the contract's order.
#[derive(Debug, serde::Serialize)]
pub struct Output {
    /// Area centroid in D, metres.
    pub center: [f64; 2],
    /// Angle of the longest ray, radians.
    pub theta: f64,
    /// Radii, longest first, clockwise.
    pub radii: Vec<f64>,
    /// Thickness, metres.
    pub thickness: f64,
    /// Area, m^2.
    pub area: f64,
}

/// Runs the command on parsed arguments.
pub fn perceive(a: &Args) -> anyhow::Result<Output> {
    if let Some(path) = &a.debug_image {
        // Checked first: OpenCV refuses an unknown extension only when writing, after the work,
        // and in several lines of its own.
        const WRITABLE: [&str; 8] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff", "ppm", "webp"];
        let ext = std::path::Path::new(path)
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        anyhow::ensure!(
            ext.as_deref().is_some_and(|e| WRITABLE.contains(&e)),
            "--debug-image `{path}`: the picture is written by its extension, one of {}",
            WRITABLE.join(", ")
        );
    }
    let plate = match &a.plate {
        Some(p) => PlateConfig::load(std::path::Path::new(p))?,
        None => PlateConfig::default(),
    };
    let intrinsics = a
        .intrinsics
        .as_deref()
        .map(perception::source::parse_intrinsics)
        .transpose()?;
    let img = perception::source::read_image(&a.image)?;
    let depth = match &a.depth {
        Some(d) => Some(perception::source::read_depth_png(
            d, img.width, img.height,
        )?),
        None => None,
    };
    let cfg = PerceptionConfig {
        plate,
        n_radii: a.bins,
        ..PerceptionConfig::default()
    };
    let mut p = Perception::new(cfg)?;
    let frame = FrameView {
        width: img.width,
        height: img.height,
        color: &img.bgr,
        order: ChannelOrder::Bgr,
        depth_mm: depth.as_deref(),
        intrinsics,
    };
    let result = p.process(&frame);
    if let Some(path) = &a.debug_image {
        let line = match &result {
            Ok(o) => format!(
                "ok: {} markers, reprojection {:.2} px, convexity {:.3}, thickness from {}",
                o.quality.markers_used,
                o.quality.reprojection_error_px,
                o.quality.convexity,
                if o.quality.thickness_from_depth {
                    "depth"
                } else {
                    "volume/area"
                }
            ),
            Err(e) => e.to_string(),
        };
        let pic = perception::debug::debug_image(&p, &frame, result.as_ref().ok(), &line)?;
        let ok = opencv::imgcodecs::imwrite(path, &pic, &opencv::core::Vector::new())
            .with_context(|| format!("writing debug image `{path}`"))?;
        anyhow::ensure!(
            ok,
            "cannot write debug image `{path}` (unknown extension or unwritable)"
        );
        eprintln!("perceive: debug picture written to {path}");
    }
    let o = result.with_context(|| format!("image `{}`", a.image))?;
    if o.quality.fragments > 0 {
        eprintln!(
            "perceive: {} smaller blob(s) of {:.1} cm^2 together beside the dough, not part of it",
            o.quality.fragments,
            o.quality.fragment_area * 1e4
        );
    }
    Ok(Output {
        center: o.shape.center,
        theta: o.shape.theta,
        radii: o.shape.radii,
        thickness: o.shape.thickness,
        area: o.area,
    })
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a: Args = crate::cli::parse("perceive", args)?;
    let out = perceive(&a)?;
    crate::outln!("{}", serde_json::to_string(&out)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use hw_config::dough::DoughShape;
    use sim_camera::{Camera, Dough, RenderOptions, Scene};
    use std::path::PathBuf;

    fn dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("rodyman-perceive-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Renders the default head-camera view of `dough` into `d` as image.png and depth.png.
    fn frame(d: &std::path::Path, dough: Option<Dough>) -> Camera {
        let cam = Camera::from_config(&hw_config::plate::CameraConfig::default()).unwrap();
        let mut scene = Scene::new(PlateConfig::default()).unwrap();
        scene.doughs.extend(dough);
        scene.depth_noise = 0.0005;
        let (w, h) = (cam.width, cam.height);
        let sim_camera::RgbdImage {
            rgb,
            depth_mm: depth,
        } = sim_camera::render_owned(&scene, &cam, &RenderOptions::default()).unwrap();
        sim_camera::write_rgb_png(&d.join("image.png"), w, h, &rgb).unwrap();
        sim_camera::write_depth_png(&d.join("depth.png"), w, h, &depth).unwrap();
        cam
    }

    fn args(v: &[&str]) -> anyhow::Result<Args> {
        let v: Vec<String> = v.iter().map(|s| s.to_string()).collect();
        crate::cli::parse("perceive", &v)
    }

    #[test]
    fn an_image_with_depth_gives_the_rendered_state_as_the_contract_json() {
        let d = dir("ok");
        let truth = DoughShape::ellipse([0.01, -0.01], 0.1, 0.07, 0.5, 36, 0.012);
        frame(&d, Some(Dough::Slab(truth.clone())));
        let img = d.join("image.png");
        let dep = d.join("depth.png");
        let dbg = d.join("debug.png");
        let a = args(&[
            "--image",
            img.to_str().unwrap(),
            "--depth",
            dep.to_str().unwrap(),
            "--intrinsics",
            "1060,1060,640,480",
            "--bins",
            "24",
            "--debug-image",
            dbg.to_str().unwrap(),
        ])
        .unwrap();
        let o = perceive(&a).unwrap();
        assert_eq!(o.radii.len(), 24);
        assert!(
            (o.center[0] - 0.01).abs() < 1e-3 && (o.center[1] + 0.01).abs() < 1e-3,
            "{o:?}"
        );
        assert!((o.thickness - 0.012).abs() < 1e-3, "{o:?}");
        assert!((o.area - truth.area()).abs() / truth.area() < 0.02, "{o:?}");
        let json = serde_json::to_string(&o).unwrap();
        assert!(
            json.starts_with("{\"center\":[") && json.contains("\"theta\":"),
            "{json}"
        );
        let keys: Vec<String> =
            serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(&json)
                .unwrap()
                .keys()
                .cloned()
                .collect();
        let mut want = vec!["area", "center", "radii", "theta", "thickness"];
        want.sort();
        assert_eq!(keys, want);
        assert!(std::fs::metadata(&dbg).unwrap().len() > 10_000);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn no_dough_and_no_plate_are_errors_not_guesses() {
        let d = dir("nodough");
        frame(&d, None);
        let img = d.join("image.png");
        let e = perceive(&args(&["--image", img.to_str().unwrap()]).unwrap()).unwrap_err();
        assert!(format!("{e:#}").contains("no dough"), "{e:#}");
        // A grey picture has no plate.
        let grey = d.join("grey.png");
        let m = opencv::core::Mat::new_rows_cols_with_default(
            480,
            640,
            opencv::core::CV_8UC3,
            opencv::core::Scalar::all(120.0),
        )
        .unwrap();
        opencv::imgcodecs::imwrite(grey.to_str().unwrap(), &m, &opencv::core::Vector::new())
            .unwrap();
        let e = perceive(&args(&["--image", grey.to_str().unwrap()]).unwrap()).unwrap_err();
        assert!(format!("{e:#}").contains("no plate"), "{e:#}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn bad_arguments_and_files_are_one_line_errors_naming_the_culprit() {
        let d = dir("bad");
        frame(&d, None);
        let img = d.join("image.png");
        let img = img.to_str().unwrap();
        // Depth without intrinsics.
        let dep = d.join("depth.png");
        assert!(args(&["--image", img, "--depth", dep.to_str().unwrap()]).is_err());
        let e = perceive(&args(&["--image", img, "--intrinsics", "1,2,x,4"]).unwrap()).unwrap_err();
        assert!(e.to_string().contains("1,2,x,4"), "{e}");
        let e = perceive(&args(&["--image", "/nonexistent.png"]).unwrap()).unwrap_err();
        assert!(e.to_string().contains("/nonexistent.png"), "{e}");
        // The colour image given as depth: wrong format.
        let e = perceive(
            &args(&[
                "--image",
                img,
                "--depth",
                img,
                "--intrinsics",
                "1060,1060,640,480",
            ])
            .unwrap(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("16-bit"), "{e}");
        let e = perceive(&args(&["--image", img, "--bins", "1"]).unwrap()).unwrap_err();
        assert!(e.to_string().contains("1 radii"), "{e}");
        let e = perceive(&args(&["--image", img, "--debug-image", "/tmp/dbg.xyz"]).unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("--debug-image `/tmp/dbg.xyz`: the picture is written by its extension")
                && !e.contains('\n'),
            "{e}"
        );
        let plate = d.join("plate.toml");
        std::fs::write(&plate, "width = 0.4\nhieght = 0.3\n").unwrap();
        let e = perceive(&args(&["--image", img, "--plate", plate.to_str().unwrap()]).unwrap())
            .unwrap_err();
        let e = format!("{e:#}");
        assert!(e.contains("plate.toml:2: ") && e.contains("hieght"), "{e}");
        assert_eq!(e.lines().count(), 1, "{e}");
        std::fs::remove_dir_all(&d).ok();
    }
}
