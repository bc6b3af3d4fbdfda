//! How smooth a transition is in its action, at several particle radii: from the state a first
//! pass (8 mm along 0 degrees) leaves on the default ball, a second pass at 12 mm is rolled at
//! 90 degrees plus 0, 2, 4, 6 and 8 degrees, and the footprints of neighbouring results are
//! compared (1 - IoU on a 1 mm grid) against what the pass itself changed. A table interpolated
//! between neighbours (eq. 9.13) can only be as good as this is small. The last column rolls the
//! 90 degree pass again on the particle lattice turned by 15, 30, 45, 60 and 75 degrees (the
//! same dough and pass, other particles): how far those results lie from the unturned one is
//! the discretisation's share of the neighbour differences.
//!
//! `smoothness [SCENARIO.toml] [RADIUS_M ...]` (default: tools/scenarios/default_lut.toml at
//! 3 mm and 2 mm).

use dough_sim::scenario::{InitialShape, Scenario};
use dough_sim::transition::{footprint_iou, simulate_transition, Action};
use hw_config::dough::DoughShape;

/// 1 - IoU of two footprints on a 1 mm grid.
fn one_minus_iou(a: &DoughShape, b: &DoughShape) -> f64 {
    1.0 - footprint_iou(a, b, 1e-3)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (path, radii): (String, Vec<f64>) = match args.first() {
        Some(p) if p.ends_with(".toml") => (
            p.clone(),
            args[1..].iter().filter_map(|s| s.parse().ok()).collect(),
        ),
        _ => (
            concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/default_lut.toml").to_string(),
            args.iter().filter_map(|s| s.parse().ok()).collect(),
        ),
    };
    let radii = if radii.is_empty() {
        vec![0.003, 0.002]
    } else {
        radii
    };
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        eprintln!("smoothness: {path}: {e}");
        std::process::exit(2)
    });
    let base = Scenario::from_toml_str(&text, &path).unwrap_or_else(|e| {
        eprintln!("smoothness: {e}");
        std::process::exit(2)
    });
    println!("| particle radius | particles | first pass: 1-IoU start/result | second pass: 1-IoU start/result | neighbours 2 deg apart: 1-IoU (0-2, 2-4, 4-6, 6-8) | mean neighbour / effect | lattice turned 15-75 deg: 1-IoU to unturned | wall s |");
    println!("| ---: | ---: | ---: | ---: | --- | ---: | --- | ---: |");
    for r in radii {
        let mut scn = base.clone();
        scn.solver.particle_radius = r;
        let t0 = std::time::Instant::now();
        let run = |start: &InitialShape, height: f64, deg: f64| {
            simulate_transition(
                &scn,
                start,
                Action {
                    height,
                    angle: deg.to_radians(),
                },
            )
            .unwrap_or_else(|e| {
                eprintln!("smoothness: {e}");
                std::process::exit(1)
            })
        };
        let first = run(&InitialShape::Ball { volume: 300e-6 }, 0.008, 0.0);
        let start = InitialShape::State {
            state: first.result.clone(),
        };
        let results: Vec<_> = (0..5)
            .map(|k| run(&start, 0.012, 90.0 + 2.0 * k as f64))
            .collect();
        let effect = one_minus_iou(&first.result, &results[0].result);
        let nb: Vec<f64> = results
            .windows(2)
            .map(|w| one_minus_iou(&w[0].result, &w[1].result))
            .collect();
        let mean = nb.iter().sum::<f64>() / nb.len() as f64;
        let turned: Vec<f64> = [15.0, 30.0, 45.0, 60.0, 75.0]
            .iter()
            .map(|t| {
                let mut st = scn.clone();
                st.lattice_turn_deg = *t;
                let out = simulate_transition(
                    &st,
                    &start,
                    Action {
                        height: 0.012,
                        angle: 90f64.to_radians(),
                    },
                )
                .unwrap_or_else(|e| {
                    eprintln!("smoothness: {e}");
                    std::process::exit(1)
                });
                one_minus_iou(&results[0].result, &out.result)
            })
            .collect();
        println!(
            "| {:.2} mm | {} | {:.3} | {:.3} | {} | {:.2} | {} | {:.0} |",
            r * 1e3,
            first.particles,
            one_minus_iou(&first.start, &first.result),
            effect,
            nb.iter()
                .map(|v| format!("{v:.3}"))
                .collect::<Vec<_>>()
                .join(", "),
            mean / effect,
            turned
                .iter()
                .map(|v| format!("{v:.3}"))
                .collect::<Vec<_>>()
                .join(", "),
            t0.elapsed().as_secs_f64()
        );
    }
}
