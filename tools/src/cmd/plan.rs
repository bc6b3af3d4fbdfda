//! `rodyman plan` (DESIGN.md section 9): an action sequence from a LUT, a start and a target.
//!
//! Prints `{"actions": [{"height": m, "angle": deg, "predicted_cost": c, ...}, ...], ...}`.
//! `angle` is the direction of travel phi of the pin in the plate frame D, degrees;
//! `predicted_cost` is eq. 9.6 with the saturation (0 = reached), `predicted_cost_raw` before it;
//! `pin_yaw` is the yaw of the pin axis in D during the pass, degrees: perpendicular to `angle`,
//! in the sense the robot's arms reach (planner::search::Bounds::pass_yaw).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use hw_config::plate::PlateConfig;
use planner::lut::Lut;
use planner::target::{expect_radii, parse_state};
use planner::{Planner, PlannerConfig};

#[derive(Parser, Debug)]
#[command(about = "Plan rolling actions from a LUT to a target dough shape")]
struct Args {
    /// LUT file (planner/data/default.lut).
    #[arg(long)]
    lut: PathBuf,
    /// Start: `ball` (the default dough) or a STATE.json.
    #[arg(long, default_value = "ball")]
    start: String,
    /// Target: STATE.json, `circle:D` or `ellipse:LxW@DEG` (metres, degrees), centred on the plate.
    #[arg(long)]
    target: String,
    /// Search: `greedy` (the chapter's) or `beam` (multi-step).
    #[arg(long, default_value = "beam")]
    search: String,
    /// Hardware map (TOML); default: the embedded RoDyMan map.
    #[arg(long)]
    map: Option<PathBuf>,
    /// Planner settings (TOML, see planner::PlannerConfig); default: built-in.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Most actions.
    #[arg(long)]
    max_actions: Option<usize>,
    /// Also print the predicted state and the score table of every decision, and
    /// `final_score_table`, the decision that ended a plan short of the target.
    #[arg(long)]
    verbose: bool,
}

/// Loads the map and the planner settings shared by `plan` and `stretch`.
pub(crate) fn load_setup(
    map: Option<&PathBuf>,
    config: Option<&PathBuf>,
) -> anyhow::Result<(HardwareMap, PlannerConfig)> {
    let map = HardwareMap::load_validated(map.map(PathBuf::as_path)).context("hardware map")?;
    let cfg = match config {
        Some(p) => PlannerConfig::load(p)?,
        None => PlannerConfig::default(),
    };
    Ok((map, cfg))
}

/// Refuses a start state that is not wholly on the map's plate (every ray tip inside it). The
/// planner checks only the target against the plate (planner::search::Bounds::check_target): from
/// a start off the plate no action is reachable, and the plan came out empty with exit 0.
pub(crate) fn check_start_on_plate(start: &DoughShape, plate: &PlateConfig) -> anyhow::Result<()> {
    let (hx, hy) = (0.5 * plate.width, 0.5 * plate.height);
    // `!(a <= b)` so that a NaN (refused earlier by DoughShape::validate) is off the plate too.
    if let Some(p) = start
        .boundary()
        .into_iter()
        .find(|p| !(p[0].abs() <= hx && p[1].abs() <= hy))
    {
        // Metres to the millimetre, and a far-off value (1e300) short rather than in 301 digits.
        let m = |v: f64| {
            if v.abs() < 1e6 {
                format!("{v:.3}")
            } else {
                format!("{v:e}")
            }
        };
        anyhow::bail!(
            "--start: the dough centred at [{}, {}] is not on the {} x {} m plate (its edge \
             reaches [{}, {}] m; the plate spans +-{hx} x +-{hy} m about its centre)",
            m(start.center[0]),
            m(start.center[1]),
            plate.width,
            plate.height,
            m(p[0]),
            m(p[1])
        );
    }
    Ok(())
}

/// Entry point: prints [`plan_json`].
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let out = plan_json(args)?;
    crate::outln!("{}", serde_json::to_string_pretty(&out)?)?;
    Ok(())
}

/// The plan of `rodyman plan ARGS` as the JSON value the command prints.
pub fn plan_json(args: &[String]) -> anyhow::Result<serde_json::Value> {
    let a: Args = crate::cli::parse("plan", args)?;
    let beam = match a.search.as_str() {
        "greedy" => false,
        "beam" => true,
        other => anyhow::bail!("unknown search `{other}`: expected greedy or beam"),
    };
    let (map, mut cfg) = load_setup(a.map.as_ref(), a.config.as_ref())?;
    if let Some(m) = a.max_actions {
        cfg.search.max_actions = m;
    }
    let n = map.dough.n_radii;
    let start = parse_state(&a.start, n, map.dough.volume, 0.01).context("--start")?;
    expect_radii("--start", &start, n)?;
    check_start_on_plate(&start, &map.plate)?;
    let target = parse_state(&a.target, n, map.dough.volume, 0.01).context("--target")?;
    let lut = Lut::read(&a.lut)?;
    let planner = Planner::new(lut, &target, &map, cfg)?;
    let t0 = std::time::Instant::now();
    let plan = planner.plan(&start, beam)?;
    eprintln!(
        "plan: {} in {:.1} ms: {} actions, predicted cost {:.3} -> {:.3} ({})",
        plan.search,
        t0.elapsed().as_secs_f64() * 1e3,
        plan.steps.len(),
        plan.start_cost.raw,
        plan.final_cost().raw,
        plan.stop_reason
    );
    let actions: Vec<serde_json::Value> = plan
        .steps
        .iter()
        .map(|s| {
            let mut v = serde_json::json!({
                "height": s.action.height,
                "angle": s.action.angle.to_degrees(),
                "pin_yaw": s.pin_yaw.to_degrees(),
                "predicted_cost": s.cost.value,
                "predicted_cost_raw": s.cost.raw,
                "predicted_iou": s.cost.iou,
            });
            if a.verbose {
                v["predicted_state"] = serde_json::to_value(&s.predicted).unwrap_or_default();
                v["score_table"] = serde_json::to_value(&s.table).unwrap_or_default();
            }
            v
        })
        .collect();
    let mut out = serde_json::json!({
        "actions": actions,
        "search": plan.search,
        "reached": plan.reached,
        "start_cost": plan.start_cost.raw,
        "stop_reason": plan.stop_reason,
    });
    if a.verbose {
        // The decision that found nothing worth doing: without it a plan that stops early shows
        // the reason's counts but not the predicted costs behind them.
        if let Some(t) = &plan.final_table {
            out["final_score_table"] = serde_json::to_value(t).unwrap_or_default();
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `rodyman plan` from a STATE.json start at `center` with radius `r`, to the shipped target
    /// and LUT.
    fn plan_from(center: [f64; 2], r: f64) -> anyhow::Result<serde_json::Value> {
        let d = tempfile::tempdir().unwrap();
        let state = d.path().join("start.json");
        let n = HardwareMap::default_map().dough.n_radii;
        let s = DoughShape::disk(center, r, n, 0.02);
        std::fs::write(&state, serde_json::to_string(&s).unwrap()).unwrap();
        let lut = crate::demo::default_lut_path().unwrap();
        let args: Vec<String> = [
            "--lut",
            &lut.display().to_string(),
            "--start",
            &state.display().to_string(),
            "--target",
            "circle:0.2",
            "--max-actions",
            "1",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        plan_json(&args)
    }

    #[test]
    fn a_start_state_off_the_plate_is_refused_naming_the_plate() {
        for (center, r) in [
            ([1e300, 0.0], 0.05),
            ([0.0, 0.14], 0.05),
            ([-0.3, 0.0], 0.04),
        ] {
            let e = plan_from(center, r).unwrap_err().to_string();
            assert!(
                e.starts_with("--start:") && e.contains("not on the 0.4 x 0.3 m plate"),
                "{center:?}: {e}"
            );
        }
        // A start on the plate still plans.
        let out = plan_from([0.02, -0.01], 0.05).unwrap();
        assert!(out["actions"].is_array(), "{out}");
    }
}
