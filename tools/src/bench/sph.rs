//! `rodyman bench sph`: cost of the SPH dough simulator. For the shipped LUT's scenario (with
//! the coupled solver it is made with, and with the split one as the baseline) and the
//! chapter's 1.25 mm particles: wall time of one transition (the default ball, pin at 8 mm, one
//! pass and the rest time), particle-steps per second, and the latency of single solver steps on
//! all threads with the same steps on one thread as the baseline measured in the same run.

use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use dough_sim::scenario::{InitialShape, Scenario};
use dough_sim::sph::{Sim, Wall};
use dough_sim::transition::{particles_for, simulate_transition, Action};
use nalgebra::Vector3;

use crate::bench::stats::summarize;

/// The shipped LUT's scenario (planner/data/default.lut).
const DEFAULT_LUT_SCENARIO: &str = include_str!("../../scenarios/default_lut.toml");

#[derive(Parser, Debug)]
#[command(about = "SPH simulator cost: seconds per transition, particle-steps per second")]
struct Args {
    /// JSON output (the only format).
    #[arg(long)]
    json: bool,
    /// Skip the 1.25 mm transition (about 3 minutes on 2 cores with the coupled solve).
    #[arg(long)]
    skip_chapter: bool,
    /// Skip the split solver's run of the shipped LUT's scenario (the baseline of the coupled
    /// solve the table is made with: viscosity then IISPH, SolverParams::default's pressure
    /// settings).
    #[arg(long)]
    skip_split: bool,
    /// Solver steps timed per resolution and thread count.
    #[arg(long, default_value_t = 30)]
    steps: usize,
}

fn step_latencies(scn: &Scenario, steps: usize, threads: usize) -> anyhow::Result<Vec<f64>> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("thread pool")?;
    pool.install(|| {
        let (pts, vol) = particles_for(&scn.dough, scn.solver.spacing());
        let plate = Wall::Plane {
            point: Vector3::zeros(),
            normal: Vector3::z(),
            velocity: Vector3::zeros(),
        };
        let mut sim = Sim::new(
            scn.solver.clone(),
            pts,
            vol * scn.solver.density,
            vec![plate],
        )?;
        let mut lat = Vec::with_capacity(steps);
        for _ in 0..steps {
            let t = Instant::now();
            sim.step()?;
            lat.push(t.elapsed().as_secs_f64() * 1e6);
        }
        Ok(lat)
    })
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a: Args = crate::cli::parse("bench sph", args)?;
    let _ = a.json;
    let lut = Scenario::from_toml_str(DEFAULT_LUT_SCENARIO, "default_lut.toml")?;
    let mut chapter = lut.clone();
    chapter.solver.particle_radius = 0.00125;
    chapter.solver.dt_max = 0.004;
    let mut split = lut.clone();
    split.solver = split.solver.without_coupling();
    let mut runs = vec![("default_lut", lut)];
    if !a.skip_split {
        runs.push(("default_lut_split", split));
    }
    if !a.skip_chapter {
        runs.push(("chapter_1.25mm", chapter));
    }
    let threads = rayon::current_num_threads();
    let mut out = Vec::new();
    for (name, scn) in runs {
        eprintln!("bench sph: {name}: steps ...");
        let multi = step_latencies(&scn, a.steps, threads)?;
        let single = step_latencies(&scn, a.steps, 1)?;
        eprintln!("bench sph: {name}: one transition ...");
        let o = simulate_transition(
            &scn,
            &InitialShape::Ball { volume: 300e-6 },
            Action {
                height: 0.008,
                angle: 0.0,
            },
        )?;
        out.push(serde_json::json!({
            "name": name,
            "particle_radius": scn.solver.particle_radius,
            "particles": o.particles,
            "transition_seconds": o.wall_seconds,
            "simulated_seconds": o.sim_time,
            "steps": o.stats.steps,
            "particle_steps_per_second": o.stats.particle_steps as f64 / o.wall_seconds,
            "pressure_iterations_per_step": o.stats.pressure_iterations as f64 / o.stats.steps as f64,
            "viscosity_iterations_per_step": o.stats.viscosity_iterations as f64 / o.stats.steps as f64,
            "stokes_iterations_per_step": o.stats.stokes_iterations as f64 / o.stats.steps as f64,
            "threads": threads,
            "step_us": summarize(&multi),
            "baseline_step_us_1_thread": summarize(&single),
        }));
    }
    crate::outln!("{}", serde_json::json!({ "sph": out }))?;
    Ok(())
}
