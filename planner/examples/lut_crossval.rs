//! Leave-one-state-out check of the transition model on a LUT: every table state but the ball is
//! taken out in turn, its simulated transitions are predicted from the rest of the table, and the
//! prediction is compared with the simulation (1 - IoU of the two footprints, in the start's local
//! frame). `lut_crossval [LUT] [--json]`, variants of the interpolation in rows.

use hw_config::dough::DoughShape;
use hw_config::plate::PlateConfig;
use planner::cost::{CostConfig, CostModel};
use planner::interp::{InterpConfig, Predictor};
use planner::lut::{Lut, Transition};

fn without_state(lut: &Lut, out: usize) -> Lut {
    let mut l = lut.clone();
    l.states.remove(out);
    l.transitions = lut
        .transitions
        .iter()
        .filter(|t| t.state != out)
        .map(|t| Transition {
            state: if t.state > out { t.state - 1 } else { t.state },
            ..t.clone()
        })
        .collect();
    l
}

/// 1 - IoU of a prediction against the simulated result, on the planner's own occupancy grid
/// ([`CostModel`], 1.5 mm cells) over a 0.6 m square: local-frame results are centred near the
/// origin and some reach past the real plate's 0.15 m half-height.
fn mismatch(predicted: &DoughShape, simulated: &DoughShape) -> f64 {
    let area = PlateConfig {
        width: 0.6,
        height: 0.6,
        ..PlateConfig::default()
    };
    let cfg = CostConfig {
        cell: 0.0015,
        ..CostConfig::default()
    };
    match CostModel::new(&area, simulated, cfg) {
        Ok(m) => 1.0 - m.cost(predicted).iou,
        // A simulated result too small for one cell: nothing in common.
        Err(_) => 1.0,
    }
}

/// The `f` quantile of sorted `v` (NaN when empty: a table with only the ball has no case).
fn quantile(v: &[f64], f: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * f) as usize]
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .cloned()
        .unwrap_or_else(|| "planner/data/default.lut".into());
    let lut = Lut::read(std::path::Path::new(&path)).unwrap_or_else(|e| {
        eprintln!("lut_crossval: {path}: {e}");
        std::process::exit(1)
    });
    println!("| beta | change | predicted | out of support | no transition | mean 1-IoU | median | p90 | no-change mean, same cases |");
    println!("| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    // Baseline: a model that predicts no change at all (the start state itself), once per
    // transition; each variant's row compares with it on the cases it could predict.
    let still_of: Vec<f64> = lut
        .transitions
        .iter()
        .map(|t| mismatch(&lut.states[t.state], &t.result))
        .collect();
    let mut still: Vec<f64> = lut
        .transitions
        .iter()
        .zip(&still_of)
        .filter(|(t, _)| t.state != 0)
        .map(|(_, m)| *m)
        .collect();
    still.sort_by(f64::total_cmp);
    println!(
        "| - | no change, every transition | {} | - | - | {:.3} | {:.3} | {:.3} | - |",
        still.len(),
        mean(&still),
        still.get(still.len() / 2).copied().unwrap_or(f64::NAN),
        quantile(&still, 0.9)
    );
    for beta in [10.0, 100.0, 1000.0] {
        for change in [false, true] {
            let cfg = InterpConfig {
                beta,
                change,
                ..InterpConfig::default()
            };
            let (mut errs, mut base, mut oos, mut nt) = (Vec::new(), Vec::new(), 0usize, 0usize);
            for out in 1..lut.states.len() {
                let p = Predictor::new(without_state(&lut, out), cfg.clone());
                let q = &lut.states[out];
                let nb = match p.neighbours(q) {
                    Ok(nb) => nb,
                    Err(_) => {
                        oos += lut.transitions.iter().filter(|t| t.state == out).count();
                        continue;
                    }
                };
                for (t, still) in lut.transitions.iter().zip(&still_of) {
                    if t.state != out {
                        continue;
                    }
                    let (h, deg) = lut.header.grid.action(t.action);
                    match p.predict_local(&nb, h, deg.to_radians()) {
                        Ok(pred) => {
                            errs.push(mismatch(&pred, &t.result));
                            base.push(*still);
                        }
                        Err(_) => nt += 1,
                    }
                }
            }
            errs.sort_by(f64::total_cmp);
            println!(
                "| {beta} | {change} | {} | {oos} | {nt} | {:.3} | {:.3} | {:.3} | {:.3} |",
                errs.len(),
                mean(&errs),
                quantile(&errs, 0.5),
                quantile(&errs, 0.9),
                mean(&base)
            );
        }
    }
}
