//! `rodyman stretch` (DESIGN.md section 9): the planner and the SPH dough plant in a closed loop
//! without the robot.
//!
//! Each round: observe the plant's dough state, compare it with the prediction of the action just
//! executed (replanning monitor), plan again when they diverge, apply the next action to the
//! plant with the SPH simulator (`dough_sim::transition::simulate_transition`, the LUT's scenario
//! at another particle radius so that the LUT's predictions are not exact), until the target is
//! reached, the budget spent, or the last pass did not lower the cost and missed its prediction
//! by at least what the next one promises ([`planner::monitor::overworked`]). Between passes the
//! plant re-extrudes the dough from its state (a slab of the state's outline and thickness): the
//! state is what a pass depends on in the LUT model too. Writes DIR/summary.json and the figures:
//! shape over target after each action (Fig. 9.17), the score table of each decision
//! (Fig. 9.16; also of the one that ended the run finding no action, `final_score_table` in the
//! summary), cost/IoU per action, and the holding points' paths of each action's pin routine
//! (Fig. 9.9). When the plant fails on a pass (a simulation the solver refuses as diverged), the
//! run stops there: the summary and figures of the actions before it are written, its
//! `stop_reason` names the failure, and the command then fails with the same error.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Parser;
use dough_sim::scenario::{InitialShape, Scenario};
use dough_sim::transition::{simulate_transition, Action as SimAction};
use planner::lut::Lut;
use planner::monitor::{on_observation, ActionOutcome, Monitor, OverworkGuard};
use planner::search::Plan;
use planner::target::{expect_radii, parse_state};
use planner::Planner;

use crate::figures;

/// The plant's default particle radius over the LUT scenario's. It was 1.25 (3.75 mm particles,
/// 7.5 mm across, against an 8 mm pin gap): on that plant no disk target was reached, and on
/// the 8-10 mm sheets the disks need its passes changed the dough far less than the table
/// predicted (circle:0.20: ten passes predicted to 0.03-0.08, observed 0.17 to 0.11). At 2.5 mm
/// the same planner and table reached circle:0.14 and circle:0.20 as well (2026-12-21).
const PLANT_RESOLUTION: f64 = 5.0 / 6.0;

#[derive(Parser, Debug)]
#[command(about = "Closed loop of planner and SPH dough plant, with figures")]
struct Args {
    /// Target: STATE.json, circle:D or ellipse:LxW@DEG.
    #[arg(long)]
    target: String,
    /// The plant: `sph` (the only one).
    #[arg(long, default_value = "sph")]
    plant: String,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// LUT file (default: the shipped table, wherever the command runs from).
    #[arg(long)]
    lut: Option<PathBuf>,
    /// Start: `ball` or a STATE.json.
    #[arg(long, default_value = "ball")]
    start: String,
    /// greedy or beam.
    #[arg(long, default_value = "beam")]
    search: String,
    /// Most actions.
    #[arg(long, default_value_t = 12)]
    max_actions: usize,
    /// Plant particle radius, m; default: with the LUT's own scenario, 5/6 of its particle
    /// radius (2.5 mm for the shipped 3 mm table): another resolution than the LUT (DESIGN.md
    /// section 1), and a finer one, because the plant stands in for the real dough and must
    /// resolve the thinnest sheet the action grid makes (8 mm) at least as well as the table
    /// did. With --plant-scenario, that file's particle radius as it is.
    #[arg(long)]
    plant_particle_radius: Option<f64>,
    /// Plant scenario (TOML, used as it is, its particle radius included); default: the LUT's
    /// own simulator parameters at 5/6 of their particle radius.
    #[arg(long)]
    plant_scenario: Option<PathBuf>,
    /// Hardware map (TOML).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Planner settings (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    crate::outln!("{}", serde_json::to_string(&stretch(args)?)?)?;
    Ok(())
}

/// The closed loop of `args` (the command's options), its one-line result as JSON (what `run`
/// prints) after DIR/summary.json and the figures are written.
pub fn stretch(args: &[String]) -> anyhow::Result<serde_json::Value> {
    let a: Args = crate::cli::parse("stretch", args)?;
    if a.plant != "sph" {
        bail!("unknown plant `{}`: the only plant is sph", a.plant);
    }
    let beam = match a.search.as_str() {
        "greedy" => false,
        "beam" => true,
        other => bail!("unknown search `{other}`: expected greedy or beam"),
    };
    let (map, mut cfg) = crate::cmd::plan::load_setup(a.map.as_ref(), a.config.as_ref())?;
    cfg.search.max_actions = a.max_actions;
    let n = map.dough.n_radii;
    let target = parse_state(&a.target, n, map.dough.volume, 0.01).context("--target")?;
    let start_spec = parse_state(&a.start, n, map.dough.volume, 0.01).context("--start")?;
    expect_radii("--start", &start_spec, n)?;
    crate::cmd::plan::check_start_on_plate(&start_spec, &map.plate)?;
    let lut_path = match &a.lut {
        Some(p) => p.clone(),
        None => crate::demo::default_lut_path()?,
    };
    let lut = Lut::read(&lut_path)?;
    let mut scn = match &a.plant_scenario {
        Some(p) => Scenario::from_file(p)?,
        None => {
            let mut s =
                Scenario::from_toml_str(&lut.header.sim_params, "the LUT's simulator parameters")
                    .context("the LUT does not carry a dough_sim scenario; pass --plant-scenario")?;
            s.solver.particle_radius *= PLANT_RESOLUTION;
            s
        }
    };
    if let Some(r) = a.plant_particle_radius {
        scn.solver.particle_radius = r;
    }
    scn.n_radii = n;
    scn.validate()?;
    let planner = Planner::new(lut, &target, &map, cfg.clone())?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("output directory {}", a.out.display()))?;
    let plate = [map.plate.width, map.plate.height];
    let pin_params = planner::pinpath::PinPathParams::from_map(&map);

    // The plant's dough: the ball as particles first, then slabs of the current state.
    let mut plant_shape = if a.start == "ball" {
        InitialShape::Ball {
            volume: map.dough.volume,
        }
    } else {
        InitialShape::State {
            state: start_spec.clone(),
        }
    };
    let mut y = start_spec.clone();
    let mut monitor = Monitor::new(cfg.monitor.clone());
    let mut plan: Option<Plan> = None;
    let mut next = 0usize;
    let mut replans = 0usize;
    let mut records = Vec::new();
    let c0 = planner.cost.cost(&y);
    let (mut costs, mut ious) = (vec![c0.raw], vec![c0.iou]);
    // The cost predicted for each action from the observation before it.
    let mut predicted: Vec<f64> = Vec::new();
    figures::shape_over_target(&a.out.join("shape_00.png"), &y, &target, plate, "start")?;
    let mut done = 0usize;
    let mut guard = OverworkGuard::new(&cfg.monitor);
    let mut reason = String::from("action budget spent");
    let mut plant_failure: Option<(String, dough_sim::transition::TransitionError)> = None;
    let mut final_table: Option<planner::search::ScoreTable> = None;
    loop {
        let c = planner.cost.cost(&y);
        if c.value == 0.0 {
            reason = "target reached".into();
            break;
        }
        if done >= a.max_actions {
            break;
        }
        let judged = monitor.log.len();
        let next_step =
            on_observation(&mut monitor, &planner.bounds, plan.as_ref(), next, done, &y);
        let why = next_step.why();
        if plan.is_some() {
            eprintln!("stretch: after action {done}: {why}");
        }
        let yaw_on_observation = next_step.continue_yaw();
        let replan = yaw_on_observation.is_none();
        // The monitor's record of this observation, when it judged one.
        let decision = (monitor.log.len() > judged).then(|| monitor.log[judged].clone());
        if replan {
            if plan.is_some() {
                replans += 1;
            }
            let p = match planner.plan(&y, beam) {
                Ok(p) => p,
                Err(e) if done > 0 => {
                    reason = format!("replanning failed: {e}");
                    eprintln!("stretch: {reason}");
                    break;
                }
                Err(e) => return Err(e).context("planning from the start"),
            };
            eprintln!(
                "stretch: {} plan from cost {:.3}: {} actions to predicted {:.3} ({})",
                p.search,
                c.raw,
                p.steps.len(),
                p.final_cost().raw,
                p.stop_reason
            );
            if p.steps.is_empty() {
                reason = format!("no action to take: {}", p.stop_reason);
                final_table = p.final_table.clone();
                if let Some(t) = &final_table {
                    // The decision that ended the run, drawn like the others: which cells were
                    // scored and how close they came is what a reader of a miss wants to see.
                    figures::score_table(
                        &a.out.join(format!("scores_{:02}.png", done + 1)),
                        t,
                        None,
                        &format!(
                            "decision {} (cost before {:.3}): no action improves",
                            done + 1,
                            t.cost_before
                        ),
                    )?;
                }
                break;
            }
            plan = Some(p);
            next = 0;
        }
        let Some(p) = &plan else { bail!("no plan") };
        let step = p.steps[next].clone();
        if let Some(why) = guard.stop_before(step.cost.raw) {
            reason = why;
            eprintln!("stretch: {reason}");
            break;
        }
        next += 1;
        // As the planner process does: a continued plan's pin sense is chosen on the observation.
        let yaw = yaw_on_observation.unwrap_or(step.pin_yaw);
        // The pin routine the robot would run for this action (Fig. 9.8/9.9), drawn for the record.
        let pin = planner::pinpath::plan(&pin_params, &y, step.action, yaw, None)
            .with_context(|| format!("pin path of action {}", done + 1))?;
        figures::holding_paths(
            &a.out.join(format!("pin_{:02}.png", done + 1)),
            &pin,
            &y,
            plate,
            &format!(
                "action {}: holding points ({:.1} s)",
                done + 1,
                pin.duration()
            ),
        )?;
        let t0 = std::time::Instant::now();
        let out = match simulate_transition(
            &scn,
            &plant_shape,
            SimAction {
                height: step.action.height,
                angle: step.action.angle,
            },
        ) {
            Ok(out) => out,
            Err(e) => {
                // The actions before it, their figures and the decisions are the run's result
                // so far: written below before the error is returned, not lost with it.
                reason = format!("the SPH plant failed on action {}: {e}", done + 1);
                eprintln!("stretch: {reason}");
                let pass = format!(
                    "action {} (height {:.1} mm, angle {:.1} deg)",
                    done + 1,
                    step.action.height * 1e3,
                    step.action.angle.to_degrees()
                );
                plant_failure = Some((pass, e));
                break;
            }
        };
        done += 1;
        y = out.result.clone();
        plant_shape = InitialShape::State { state: y.clone() };
        let ca = planner.cost.cost(&y);
        guard.executed(ActionOutcome {
            before: c.raw,
            predicted: step.cost.raw,
            observed: ca.raw,
        });
        eprintln!(
            "stretch: action {done}: height {:.1} mm, angle {:.1} deg: cost {:.3} (predicted {:.3}), IoU {:.3}, {:.1} s SPH{}",
            step.action.height * 1e3,
            step.action.angle.to_degrees(),
            ca.raw,
            step.cost.raw,
            ca.iou,
            t0.elapsed().as_secs_f64(),
            out.rerun_note()
        );
        costs.push(ca.raw);
        ious.push(ca.iou);
        predicted.push(step.cost.raw);
        figures::shape_over_target(
            &a.out.join(format!("shape_{done:02}.png")),
            &y,
            &target,
            plate,
            &format!("after action {done}: cost {:.3}, IoU {:.3}", ca.raw, ca.iou),
        )?;
        figures::score_table(
            &a.out.join(format!("scores_{done:02}.png")),
            &step.table,
            Some(step.cell),
            &format!(
                "decision {done} (cost before {:.3})",
                step.table.cost_before
            ),
        )?;
        records.push(serde_json::json!({
            "search": p.search,
            "height": step.action.height,
            "angle": step.action.angle.to_degrees(),
            "pin_yaw": yaw.to_degrees(),
            "predicted_cost": step.cost.raw,
            "cost": ca.raw,
            "iou": ca.iou,
            "predicted_state": step.predicted,
            "state": y,
            "why": why,
            "monitor": decision,
            "sph_seconds": out.wall_seconds,
            "sph_step_retries": out.step_retries,
            "volume_error": out.volume_error,
        }));
        figures::cost_iou(
            &a.out.join("cost_iou.png"),
            &costs,
            &ious,
            &predicted,
            cfg.cost.saturation,
        )?;
    }
    let fin = planner.cost.cost(&y);
    figures::cost_iou(
        &a.out.join("cost_iou.png"),
        &costs,
        &ious,
        &predicted,
        cfg.cost.saturation,
    )?;
    let summary = serde_json::json!({
        "final_cost": fin.raw,
        "final_cost_saturated": fin.value,
        "iou": fin.iou,
        "actions": records,
        "replans": replans,
        "reached": fin.value == 0.0,
        "stop_reason": reason,
        "decisions": monitor.log,
        "target": target,
        "plant_particle_radius": scn.solver.particle_radius,
        "final_score_table": final_table,
    });
    let p = a.out.join("summary.json");
    std::fs::write(&p, serde_json::to_string_pretty(&summary)?)
        .with_context(|| p.display().to_string())?;
    if let Some((pass, e)) = plant_failure {
        return Err(anyhow::Error::new(e).context(format!(
            "the SPH plant failed on {pass}; the run stopped there, and the {done} actions \
             before it are recorded in {}",
            p.display()
        )));
    }
    Ok(serde_json::json!({
        "final_cost": fin.raw, "iou": fin.iou, "actions": done, "replans": replans,
        "reached": fin.value == 0.0, "summary": p,
    }))
}

/// One target's closed loop in [`run_batch`]: what its summary.json says, or why it has none.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BatchRow {
    /// Target spec.
    pub target: String,
    /// Raw cost at the end; `None` when the run wrote no summary.
    pub final_cost: Option<f64>,
    /// IoU with the target at the end.
    pub iou: Option<f64>,
    /// Actions executed.
    pub actions: usize,
    /// Whether the target was reached (cost <= the saturation, 0.1).
    pub reached: bool,
    /// Why the run stopped (the summary's `stop_reason`).
    pub stop_reason: String,
    /// The command's error, when it failed (a plant failure keeps its summary).
    pub error: Option<String>,
    /// The dough at the end (the last action's observed state; `None` when no action ran).
    pub final_state: Option<hw_config::dough::DoughShape>,
    /// The target as the run parsed it.
    pub target_state: Option<hw_config::dough::DoughShape>,
    /// Output directory of this run.
    pub out: PathBuf,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// The directory name of a target's run: its spec with `:` and `@` made file-name safe.
fn batch_dir_name(target: &str) -> String {
    target
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// `rodyman stretch --target T --out OUT/<T> COMMON...` for each target, `jobs` at a time (each
/// run's own SPH shares the rayon pool), in the targets' order; `done(row, finished, total)` as
/// each ends. A failed run is a row with its error (and whatever summary it wrote), not the end
/// of the batch.
pub fn run_batch(
    targets: &[String],
    common: &[String],
    out: &std::path::Path,
    jobs: usize,
    done: &(dyn Fn(&BatchRow, usize, usize) + Sync),
) -> Vec<BatchRow> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let rows = std::sync::Mutex::new(vec![None; targets.len()]);
    let one = |t: &String| {
        let dir = out.join(batch_dir_name(t));
        let mut a = vec![
            "--target".to_string(),
            t.clone(),
            "--out".to_string(),
            dir.display().to_string(),
        ];
        a.extend_from_slice(common);
        let t0 = std::time::Instant::now();
        // A summary left by an earlier run must not pass for this one's.
        let summary_path = dir.join("summary.json");
        let _ = std::fs::remove_file(&summary_path);
        let error = stretch(&a)
            .err()
            .map(|e| crate::cli::error_line("stretch", &e));
        let summary: Option<serde_json::Value> = std::fs::read_to_string(&summary_path)
            .ok()
            .and_then(|s| serde_json::from_str(&s).ok());
        let s = summary.as_ref();
        BatchRow {
            target: t.clone(),
            final_cost: s.and_then(|s| s["final_cost"].as_f64()),
            iou: s.and_then(|s| s["iou"].as_f64()),
            actions: s
                .and_then(|s| s["actions"].as_array().map(Vec::len))
                .unwrap_or(0),
            reached: s.and_then(|s| s["reached"].as_bool()).unwrap_or(false),
            stop_reason: s
                .and_then(|s| s["stop_reason"].as_str())
                .unwrap_or("no summary written")
                .to_string(),
            error,
            final_state: s
                .and_then(|s| s["actions"].as_array()?.last().cloned())
                .and_then(|a| serde_json::from_value(a["state"].clone()).ok()),
            target_state: s.and_then(|s| serde_json::from_value(s["target"].clone()).ok()),
            out: dir,
            seconds: t0.elapsed().as_secs_f64(),
        }
    };
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, targets.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(t) = targets.get(i) else { break };
                let row = one(t);
                let k = finished.fetch_add(1, Ordering::SeqCst) + 1;
                done(&row, k, targets.len());
                if let Ok(mut r) = rows.lock() {
                    r[i] = Some(row);
                }
            });
        }
    });
    rows.into_inner()
        .unwrap_or_default()
        .into_iter()
        .flatten()
        .collect()
}

/// The batch's end shapes over their targets, one panel per run (`figures::shapes_grid`), on
/// the default plate.
pub fn batch_figure(path: &std::path::Path, rows: &[BatchRow]) -> anyhow::Result<()> {
    let plate = hw_config::map::HardwareMap::default_map().plate;
    let cells: Vec<figures::GridCell> = rows
        .iter()
        .map(|r| figures::GridCell {
            shape: r.final_state.as_ref(),
            target: r.target_state.as_ref(),
            title: match r.final_cost {
                Some(c) => format!("{} {c:.3} ({})", r.target, r.actions),
                None => format!("{} failed", r.target),
            },
            reached: r.reached,
        })
        .collect();
    figures::shapes_grid(path, &cells, [plate.width, plate.height], 6)
}

/// A markdown table of a batch, and the count reached.
pub fn batch_markdown(rows: &[BatchRow]) -> String {
    let mut s = String::from("| target | cost | IoU | actions | reached | stopped because |\n");
    s += "| --- | ---: | ---: | ---: | --- | --- |\n";
    for r in rows {
        let num = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        let why = r.error.as_deref().unwrap_or(&r.stop_reason);
        s += &format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.target,
            num(r.final_cost),
            num(r.iou),
            r.actions,
            if r.reached { "yes" } else { "**no**" },
            why.replace('|', "/")
        );
    }
    let reached = rows.iter().filter(|r| r.reached).count();
    let failed = rows.iter().filter(|r| r.error.is_some()).count();
    s += &format!(
        "\nreached {reached} of {} ({failed} runs failed)\n",
        rows.len()
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `stretch` with no action: only the set-up and DIR/summary.json.
    fn set_up_only(extra: &[&str]) -> serde_json::Value {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let mut a: Vec<String> = ["--target", "circle:0.16", "--max-actions", "0", "--out"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        a.push(out.display().to_string());
        a.extend(extra.iter().map(|s| s.to_string()));
        stretch(&a).unwrap();
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
    }

    #[test]
    fn a_given_plant_scenario_keeps_its_particle_radius_and_the_lut_defaults_to_the_shipped_one() {
        // No --lut: the shipped table, found from anywhere (not relative to the working
        // directory). Its own scenario runs the plant at 5/6 of the table's resolution.
        let from_lut = set_up_only(&[]);
        let lut = Lut::read(crate::demo::default_lut_path().unwrap()).unwrap();
        let table = Scenario::from_toml_str(&lut.header.sim_params, "LUT").unwrap();
        let r = from_lut["plant_particle_radius"].as_f64().unwrap();
        assert!(
            (r - table.solver.particle_radius * PLANT_RESOLUTION).abs() < 1e-12,
            "{r}"
        );
        // A scenario file is the researcher's choice, its resolution included.
        let file =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/default_lut.toml");
        let given = Scenario::from_file(&file).unwrap();
        let s = set_up_only(&["--plant-scenario", file.to_str().unwrap()]);
        assert_eq!(
            s["plant_particle_radius"].as_f64().unwrap(),
            given.solver.particle_radius
        );
        // And --plant-particle-radius overrides either.
        let s = set_up_only(&[
            "--plant-scenario",
            file.to_str().unwrap(),
            "--plant-particle-radius",
            "0.004",
        ]);
        assert_eq!(s["plant_particle_radius"].as_f64().unwrap(), 0.004);
    }
}
