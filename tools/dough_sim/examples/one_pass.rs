//! Runs one rolling-pin pass on the default ball and prints what it did:
//! `one_pass [PARTICLE_RADIUS_M] [HEIGHT_M] [ANGLE_DEG]`.

use dough_sim::scenario::{InitialShape, Scenario};
use dough_sim::transition::{simulate_transition, Action};

fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect();
    let mut scn = Scenario::default();
    scn.solver.particle_radius = a.first().copied().unwrap_or(0.0025);
    if let Ok(t) = std::env::var("TAU") {
        scn.solver.yield_stress = t.parse().unwrap();
    }
    if let Ok(t) = std::env::var("SPEED") {
        scn.pin.speed = t.parse().unwrap();
    }
    if let Ok(t) = std::env::var("REST") {
        scn.pin.rest_time = t.parse().unwrap();
    }
    let action = Action {
        height: a.get(1).copied().unwrap_or(0.008),
        angle: a.get(2).copied().unwrap_or(0.0).to_radians(),
    };
    let out = simulate_transition(&scn, &InitialShape::Ball { volume: 300e-6 }, action)
        .unwrap_or_else(|e| {
            eprintln!("one_pass: {e}");
            std::process::exit(1)
        });
    if let Ok(f) = std::env::var("FIG") {
        dough_sim::figure::write_transition_figure(&out, std::path::Path::new(&f), 2000.0).unwrap();
    }
    println!(
        "{}",
        serde_json::json!({
            "particles": out.particles,
            "wall_seconds": out.wall_seconds,
            "sim_time": out.sim_time,
            "stats": out.stats,
            "volume_error": out.volume_error,
            "start": out.start,
            "result": out.result,
            "particle_steps_per_s": out.stats.particle_steps as f64 / out.wall_seconds,
        })
    );
}
