//! `rodyman plant`: the world of the simulated demo (DESIGN.md section 1). It stands where the real
//! dough, plate and head camera are: it reads the measured rolling-pin pose from RobotState,
//! detects when the pin rolls over the dough, deforms the dough with the SPH simulator (the LUT
//! generator's, run with the plant's own scenario so that the LUT's predictions are not exact),
//! and publishes RGB-D frames of the plate with its markers at the camera rate.
//!
//! While a pass is being simulated no frame is published: a planner waiting for a fresh
//! observation then waits for the deformed dough instead of seeing the old one. The camera does
//! not see the robot (the renderer draws plate and dough only).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use dough_sim::scenario::{InitialShape, Scenario};
use dough_sim::transition::{simulate_transition, Action};
use hw_config::dough::{DoughShape, ScalarGrid};
use hw_config::map::HardwareMap;
use ipc_schema::ports;
use ipc_schema::{service, RgbdFrame, RobotState, MAX_IMAGE_PIXELS};
use nalgebra::Point3;
use sim_camera::{Camera, Dough, RenderOptions, Scene};

use crate::demo::pass_detector::{Pass, PassDetector};

#[derive(clap::Parser, Debug)]
#[command(about = "Simulated dough, plate and head camera of the demo")]
struct Args {
    /// Hardware map (camera, plate, plate pose, pin radius).
    #[arg(long)]
    map: Option<PathBuf>,
    /// SPH scenario of the plant. Default: the simulator parameters the LUT was made with
    /// (`--lut`), with another viscosity (`--viscosity-scale`) and optionally another resolution
    /// (`--particle-scale`), so that the LUT's predictions are
    /// close but not exact (DESIGN.md section 1).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// LUT whose simulator parameters the plant starts from (default: the shipped LUT).
    #[arg(long)]
    lut: Option<PathBuf>,
    /// Particle radius of the plant relative to the LUT's (ignored with --scenario).
    #[arg(long, default_value_t = 1.0)]
    particle_scale: f64,
    /// Viscosity of the plant's dough relative to the LUT's (ignored with --scenario): the real
    /// dough is never the one the table was made with.
    #[arg(long, default_value_t = 1.2)]
    viscosity_scale: f64,
    /// Directory for the plant's own figures (dough after each pass).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Frames per second (default: the camera's).
    #[arg(long)]
    fps: Option<f64>,
    /// Seed of the image noise.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Stop after this many seconds (0 = until SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    duration: f64,
}

/// Builds a height field (metres over the plate, D) from SPH particles: the top of the highest
/// particle over each cell, so that the renderer's surface sits where the dough ends.
pub fn height_field(
    particles: &[nalgebra::Vector3<f64>],
    spacing: f64,
    plate_w: f64,
    plate_h: f64,
) -> ScalarGrid {
    let cell = 0.5 * spacing;
    let mut g = ScalarGrid::centered(plate_w, plate_h, cell);
    let reach = (0.55 * spacing / cell).ceil() as i64;
    for p in particles {
        let ci = ((p.x - g.x0) / cell).floor() as i64;
        let cj = ((p.y - g.y0) / cell).floor() as i64;
        let top = (p.z + 0.5 * spacing) as f32;
        for dj in -reach..=reach {
            for di in -reach..=reach {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i >= g.nx as i64 || j >= g.ny as i64 {
                    continue;
                }
                let c = g.cell_center(i as usize, j as usize);
                if (c[0] - p.x).hypot(c[1] - p.y) <= 0.55 * spacing
                    && g.get(i as usize, j as usize) < top
                {
                    g.set(i as usize, j as usize, top);
                }
            }
        }
    }
    close_gaps(&mut g, (1.5 * spacing / cell).ceil() as i64);
    g
}

/// Morphological closing of the dough's footprint with a disk of `radius` cells: gaps narrower
/// than about two radii between parts of the dough are filled, at the height of the highest
/// neighbour. At the plant's coarse resolution a rim pushed ahead of the pin separates from the
/// sheet by a particle or two (a continuum dough stays joined); without this the camera sees two
/// blobs and perception rightly refuses the frame. Only the rendering is closed; the plant's own
/// state comes from the particles.
fn close_gaps(g: &mut ScalarGrid, radius: i64) {
    let (nx, ny) = (g.nx as i64, g.ny as i64);
    let disk: Vec<(i64, i64)> = (-radius..=radius)
        .flat_map(|dj| (-radius..=radius).map(move |di| (di, dj)))
        .filter(|(di, dj)| di * di + dj * dj <= radius * radius)
        .collect();
    let at = |g: &ScalarGrid, i: i64, j: i64| -> f32 {
        if i < 0 || j < 0 || i >= nx || j >= ny {
            0.0
        } else {
            g.get(i as usize, j as usize)
        }
    };
    let mut dilated = g.clone();
    for j in 0..ny {
        for i in 0..nx {
            let m = disk
                .iter()
                .map(|(di, dj)| at(g, i + di, j + dj))
                .fold(0.0f32, f32::max);
            dilated.set(i as usize, j as usize, m);
        }
    }
    for j in 0..ny {
        for i in 0..nx {
            if g.get(i as usize, j as usize) > 0.0 {
                continue;
            }
            let inside = disk
                .iter()
                .all(|(di, dj)| at(&dilated, i + di, j + dj) > 0.0);
            if inside {
                let h = dilated.get(i as usize, j as usize);
                g.set(i as usize, j as usize, h);
            }
        }
    }
}

struct World {
    scenario: Scenario,
    /// Ground truth of the dough (D).
    shape: DoughShape,
    /// What the camera renders.
    dough: Dough,
    /// The dough's top height.
    top: f64,
    passes: usize,
}

impl World {
    fn initial(scenario: Scenario, n_radii: usize) -> World {
        let volume = scenario.dough.volume();
        let shape = DoughShape::ball(volume, n_radii);
        let r = shape.radii[0];
        World {
            scenario,
            top: 2.0 * r,
            dough: Dough::Ball {
                center: [0.0, 0.0],
                radius: r,
            },
            shape,
            passes: 0,
        }
    }

    fn apply(&mut self, pass: &Pass, out: Option<&PathBuf>) -> Result<()> {
        let start = if self.passes == 0 {
            // The first pass meets the ball itself, not a slab of its outline.
            InitialShape::Ball {
                volume: self.scenario.dough.volume(),
            }
        } else {
            InitialShape::State {
                state: self.shape.clone(),
            }
        };
        let action = Action {
            height: pass.height.max(1e-3),
            angle: pass.angle,
        };
        let t = Instant::now();
        // The ball starts at D's origin in both the simulator and the scene; later states carry
        // their own centre in D, so the result is in D too.
        let outcome = simulate_transition(&self.scenario, &start, action)
            .with_context(|| format!("SPH pass {} failed", self.passes + 1))?;
        self.passes += 1;
        eprintln!(
            "[plant] pass {}: height {:.1} mm, angle {:.0} deg -> {} particles, {:.1} s of dough in {:.1} s{}",
            self.passes,
            action.height * 1e3,
            action.angle.to_degrees(),
            outcome.particles,
            outcome.sim_time,
            t.elapsed().as_secs_f64(),
            outcome.rerun_note()
        );
        let spacing = self.scenario.solver.spacing();
        let hf = height_field(&outcome.after, spacing, 0.40, 0.30);
        self.top = hf.data.iter().cloned().fold(0.0f32, f32::max) as f64;
        self.shape = outcome.result.clone();
        self.dough = Dough::HeightField {
            heights: hf,
            min_height: 0.25 * spacing,
        };
        if let Some(dir) = out {
            std::fs::create_dir_all(dir)?;
            let f = dir.join(format!("pass_{:02}.png", self.passes));
            dough_sim::figure::write_transition_figure(&outcome, &f, 2000.0)
                .with_context(|| format!("cannot write {}", f.display()))?;
            std::fs::write(
                dir.join(format!("pass_{:02}.json", self.passes)),
                serde_json::to_string_pretty(&serde_json::json!({
                    "pass": {"start": pass.start, "end": pass.end, "height": pass.height, "angle_deg": pass.angle.to_degrees()},
                    "ground_truth": &self.shape,
                }))?,
            )?;
        }
        Ok(())
    }

    /// Whether `xy` (pin axis) is over the dough, the footprint grown by the pin radius.
    fn over(&self, xy: [f64; 2], pin_radius: f64) -> bool {
        let d = [xy[0] - self.shape.center[0], xy[1] - self.shape.center[1]];
        let r = d[0].hypot(d[1]);
        r <= self.shape.radius_at(d[1].atan2(d[0])) + pin_radius
    }
}

/// Entry point.
pub fn run(args: &[String]) -> Result<()> {
    let a: Args = crate::cli::parse("plant", args)?;
    if let Some(fps) = a.fps {
        // A NaN or negative rate used to become 0.1 fps without a word.
        anyhow::ensure!(
            fps.is_finite() && fps > 0.0,
            "--fps must be a positive number of frames per second, got {fps}"
        );
    }
    anyhow::ensure!(
        a.duration.is_finite() && a.duration >= 0.0,
        "--duration must be a number of seconds >= 0 (0: until SIGTERM), got {}",
        a.duration
    );
    // The plant stands in for the physical world, the drive emulator for hardware: on two cores
    // the SPH passes must not take CPU time from the drives' and the stack's processes (a
    // starved drive emulator answered late and rt_control stopped on a feedback timeout).
    // SAFETY: nice(2) changes only this process's own priority; it has no memory effects.
    if unsafe { libc::nice(10) } == -1 {
        eprintln!("[plant] warning: could not lower its own priority (nice 10)");
    }
    let map = HardwareMap::load_validated(a.map.as_deref())?;
    let (mut scenario, source) = match &a.scenario {
        Some(p) => (Scenario::from_file(p)?, p.display().to_string()),
        None => {
            let lut_path = match &a.lut {
                Some(l) => l.clone(),
                None => crate::demo::default_lut_path()?,
            };
            let lut = planner::lut::Lut::read(&lut_path)?;
            let mut scn =
                Scenario::from_toml_str(&lut.header.sim_params, "the LUT's simulator parameters")
                    .with_context(|| {
                    format!(
                        "{} carries no dough_sim scenario; pass --scenario",
                        lut_path.display()
                    )
                })?;
            for (name, v) in [
                ("--particle-scale", a.particle_scale),
                ("--viscosity-scale", a.viscosity_scale),
            ] {
                anyhow::ensure!(v.is_finite() && v > 0.0, "{name} must be positive, got {v}");
            }
            scn.solver.particle_radius *= a.particle_scale;
            scn.solver.viscosity *= a.viscosity_scale;
            (
                scn,
                format!(
                    "{} with x{} particle radius, x{} viscosity",
                    lut_path.display(),
                    a.particle_scale,
                    a.viscosity_scale
                ),
            )
        }
    };
    scenario.n_radii = map.dough.n_radii;
    scenario.validate()?;
    eprintln!(
        "[plant] SPH scenario from {source}: particle radius {:.2} mm, viscosity {} Pa s",
        scenario.solver.particle_radius * 1e3,
        scenario.solver.viscosity
    );
    let mut world = World::initial(scenario, map.dough.n_radii);
    let camera = Camera::from_config(&map.camera)?;
    let mut scene = Scene::new(map.plate.clone())?;
    scene.depth_noise = map.camera.depth_noise;
    let (w, h) = (camera.width, camera.height);
    anyhow::ensure!(
        w * h <= MAX_IMAGE_PIXELS,
        "camera {w}x{h} is larger than an RgbdFrame carries"
    );
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![0u16; w * h];
    let intrinsics = map.camera.intrinsics;
    let base_to_plate = map.plate_in_base.isometry().inverse();
    let pin_radius = map.rolling_pin.radius;

    let node = ports::open_node("rodyman_plant")?;
    let frames = ports::publisher::<RgbdFrame>(&node, service::RGBD_FRAME)?;
    let robot = ports::subscriber::<RobotState>(&node, service::ROBOT_STATE)?;
    crate::demo::supervisor::install_stop_handler();

    // The floor (also for a NaN rate in the map) keeps a frame at least every 10 s.
    let period = crate::cli::duration_arg(
        "the frame period (1 / fps)",
        1.0 / a.fps.unwrap_or(map.camera.fps).max(0.1),
    )?;
    let mut detector = PassDetector::new(0.002, 0.03);
    let mut seq = 0u64;
    let mut dirty = true;
    let t0 = Instant::now();
    let mut next_frame = Instant::now();
    while !crate::demo::supervisor::stop_requested() {
        if a.duration > 0.0 && t0.elapsed().as_secs_f64() > a.duration {
            break;
        }
        if let Some(s) = ports::receive_latest(&robot)? {
            let r = s.payload();
            let p = base_to_plate * Point3::from(r.pin_measured.position);
            let xy = [p.x, p.y];
            let bottom = p.z - pin_radius;
            if let Some(pass) = detector.update(xy, bottom, world.over(xy, pin_radius), world.top) {
                drop(s);
                world.apply(&pass, a.out.as_ref())?;
                dirty = true;
                // The frame after a pass is fresh: its timestamp is after the pass ended.
                next_frame = Instant::now();
            }
        }
        if Instant::now() >= next_frame {
            if dirty {
                let mut sc = scene.clone();
                sc.doughs = vec![world.dough.clone()];
                let opts = RenderOptions {
                    supersample: 1,
                    seed: a.seed.wrapping_add(seq),
                };
                sim_camera::render(&sc, &camera, &opts, &mut rgb, Some(&mut depth))?;
                dirty = false;
            }
            let image = ipc_schema::frame::FrameImage {
                width: w as u32,
                height: h as u32,
                intrinsics,
                rgb: &rgb,
                depth_mm: Some(&depth),
            };
            let sample =
                ipc_schema::frame::loan_frame(&frames, &image, seq, ipc_schema::monotonic_ns())?;
            sample.send().map_err(ports::IpcError::Send)?;
            seq += 1;
            next_frame += period;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    eprintln!(
        "[plant] stopped after {} passes, {seq} frames",
        world.passes
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rate_or_duration_that_is_not_a_positive_number_is_refused_by_flag() {
        for (flag, bad) in [
            ("--fps", "nan"),
            ("--fps", "-15"),
            ("--fps", "0"),
            ("--duration", "nan"),
        ] {
            let e = run(&[format!("{flag}={bad}")]).unwrap_err().to_string();
            assert!(e.starts_with(flag), "{flag} {bad}: {e}");
        }
    }

    #[test]
    fn a_gap_of_a_particle_between_two_parts_is_closed_and_the_outline_kept() {
        let s = 0.004;
        let slab = |x0: f64, nx: i32| -> Vec<nalgebra::Vector3<f64>> {
            (0..nx)
                .flat_map(|i| {
                    (0..10).map(move |j| {
                        nalgebra::Vector3::new(x0 + i as f64 * s, j as f64 * s, 0.5 * s)
                    })
                })
                .collect()
        };
        // Two slabs with one missing column of particles between them.
        let mut pts = slab(0.0, 10);
        pts.extend(slab(11.0 * s, 5));
        let g = height_field(&pts, s, 0.40, 0.30);
        let mid = [10.0 * s, 4.5 * s];
        let (i, j) = (
            ((mid[0] - g.x0) / g.cell) as usize,
            ((mid[1] - g.y0) / g.cell) as usize,
        );
        assert!(g.get(i, j) > 0.0, "the gap is bridged");
        // Far outside the dough stays empty, and a wide gap stays open.
        let far = (((0.1 - g.x0) / g.cell) as usize, j);
        assert_eq!(g.get(far.0, far.1), 0.0);
        let mut apart = slab(0.0, 10);
        apart.extend(slab(20.0 * s, 5));
        let g2 = height_field(&apart, s, 0.40, 0.30);
        let gap = (((15.0 * s - g2.x0) / g2.cell) as usize, j);
        assert_eq!(g2.get(gap.0, gap.1), 0.0, "a gap of ten spacings is real");
    }

    #[test]
    fn the_height_field_of_a_particle_slab_has_its_top_and_its_outline() {
        let s = 0.004;
        let mut pts = Vec::new();
        for k in 0..3 {
            for j in -10..10 {
                for i in -10..10 {
                    let (x, y) = ((i as f64 + 0.5) * s, (j as f64 + 0.5) * s);
                    if x.hypot(y) < 0.04 {
                        pts.push(nalgebra::Vector3::new(x, y, (k as f64 + 0.5) * s));
                    }
                }
            }
        }
        let g = height_field(&pts, s, 0.40, 0.30);
        let top = g.data.iter().cloned().fold(0.0f32, f32::max);
        assert!((top as f64 - 3.0 * s).abs() < 1e-6, "top {top}");
        // The footprint is the disk grown by about half a spacing.
        let covered = g.data.iter().filter(|&&v| v > 0.0).count() as f64 * g.cell * g.cell;
        let expect = std::f64::consts::PI * (0.04f64 + 0.5 * s).powi(2);
        assert!(
            (covered - expect).abs() / expect < 0.1,
            "{covered} vs {expect}"
        );
    }
}
