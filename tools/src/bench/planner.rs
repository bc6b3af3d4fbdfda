//! `rodyman bench planner`: latency of the planner on the shipped LUT (planner/data/default.lut)
//! from the default dough ball to a target (default `circle:0.18`): one greedy decision (issue 5
//! goal: p99 <= 5 ms) and one beam (multi-step) plan (goal: <= 200 ms, taken at p99). Baseline
//! measured in the same run: one cost evaluation of eq. 9.6 on the plate grid (a decision makes
//! one per grid action).
//!
//! The same set-up as the criterion bench `tools/benches/planner.rs`, as a plain timing loop:
//! warm-up, N samples, [`summarize`].

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use hw_config::map::HardwareMap;
use planner::lut::Lut;
use planner::target::parse_state;
use planner::Planner;

use crate::bench::stats::{summarize, Summary};

/// Goal of issue 5 for one greedy decision, milliseconds (p99).
pub const GOAL_GREEDY_P99_MS: f64 = 5.0;
/// Goal of issue 5 for a multi-step plan, milliseconds (taken at p99).
pub const GOAL_BEAM_P99_MS: f64 = 200.0;
/// Timed first decisions, each on a fresh reach map.
const COLD_DECISIONS: usize = 10;

#[derive(Parser, Debug)]
#[command(about = "Planner latency on the shipped LUT: greedy decision and beam plan")]
struct Args {
    /// Print JSON (default: a table).
    #[arg(long)]
    json: bool,
    /// LUT file (default: the shipped planner/data/default.lut).
    #[arg(long)]
    lut: Option<PathBuf>,
    /// Target: `circle:D`, `ellipse:LxW@DEG` or STATE.json.
    #[arg(long, default_value = "circle:0.18")]
    target: String,
    /// Planner settings (TOML, as `rodyman plan --config`); default: built-in.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Timed greedy decisions.
    #[arg(long, default_value_t = 300)]
    decisions: usize,
    /// Timed beam plans.
    #[arg(long, default_value_t = 30)]
    plans: usize,
    /// Timed cost evaluations (baseline).
    #[arg(long, default_value_t = 2000)]
    costs: usize,
}

fn time_ms(warmup: usize, n: usize, mut f: impl FnMut()) -> Vec<f64> {
    for _ in 0..warmup {
        f();
    }
    (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

fn summary_json(s: &Summary) -> serde_json::Value {
    serde_json::json!({"p50": s.p50, "p90": s.p90, "p99": s.p99, "p999": s.p999, "max": s.max, "mean": s.mean, "n": s.n})
}

/// What one `rodyman bench planner` run measured, in both of its forms.
#[derive(Debug)]
pub struct Report {
    /// The figures as JSON (printed with `--json`).
    pub json: serde_json::Value,
    /// The same as a table with the goals' verdict (printed otherwise).
    pub table: String,
    /// `--json` was given.
    pub as_json: bool,
}

/// Entry point: prints [`report`]'s JSON or table.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let r = report(args)?;
    if r.as_json {
        crate::outln!("{}", serde_json::to_string_pretty(&r.json)?)?;
    } else {
        crate::out!("{}", r.table)?;
    }
    Ok(())
}

/// Measures what `rodyman bench planner ARGS` reports.
pub fn report(args: &[String]) -> anyhow::Result<Report> {
    let a: Args = crate::cli::parse("bench planner", args)?;
    if a.decisions == 0 || a.plans == 0 || a.costs == 0 {
        anyhow::bail!("--decisions, --plans and --costs must be at least 1");
    }
    let lut_path = match &a.lut {
        Some(p) => p.clone(),
        None => crate::demo::default_lut_path()?,
    };
    // The settings first: a bad file is refused before the table is read.
    let (_, cfg) = crate::cmd::plan::load_setup(None, a.config.as_ref())?;
    let map = HardwareMap::default_map();
    let n = map.dough.n_radii;
    let ball = parse_state("ball", n, map.dough.volume, 0.01).context("start")?;
    let target = parse_state(&a.target, n, map.dough.volume, 0.01).context("--target")?;
    let lut = Lut::read(&lut_path).with_context(|| format!("LUT {}", lut_path.display()))?;
    let (states, transitions) = (lut.states.len(), lut.transitions.len());
    let p = Planner::new(lut, &target, &map, cfg).context("planner")?;
    let pr = p.problem();

    // One of each untimed first: a failing decision or plan is an error, not a fast sample.
    // A decision that chooses no action (every action excluded or none improving) returns early:
    // its time is not that of a decision, and the figures say so.
    let (step, _) = pr.decide(&ball).context("greedy decision from the ball")?;
    let greedy_plan = p.plan(&ball, false).context("greedy plan from the ball")?;
    let plan = p.plan(&ball, true).context("beam plan from the ball")?;
    if step.is_none() {
        eprintln!(
            "bench planner: warning: the greedy decision from the ball chooses no action ({}); its time is that of an early exit",
            greedy_plan.stop_reason
        );
    }
    if plan.steps.is_empty() {
        eprintln!(
            "bench planner: warning: the beam plan from the ball has no action ({})",
            plan.stop_reason
        );
    }

    eprintln!(
        "bench planner: {} ({states} states, {transitions} transitions): {} costs, {} decisions, {} beam plans ...",
        lut_path.display(),
        a.costs,
        a.decisions,
        a.plans
    );
    let cost = summarize(&time_ms(a.costs / 20, a.costs, || {
        black_box(p.cost.cost(black_box(&ball)));
    }));
    let greedy = summarize(&time_ms(a.decisions / 20, a.decisions, || {
        black_box(pr.decide(black_box(&ball)).ok());
    }));
    // The first decision of a planner also solves the reach nodes its routines touch
    // (hw_config::reach); later decisions near the same dough find them solved. Timed on fresh
    // reach maps, one per sample.
    let mut fresh = Vec::with_capacity(COLD_DECISIONS);
    for _ in 0..COLD_DECISIONS {
        let mut q = p.clone();
        q.bounds.robot = Some(
            planner::search::RobotReach::new(&map, q.bounds.plate_half).context("reach model")?,
        );
        fresh.push(q);
    }
    let mut fresh_iter = fresh.iter();
    let cold = summarize(&time_ms(0, COLD_DECISIONS, || {
        let q = fresh_iter.next().expect("one fresh planner per sample");
        black_box(q.problem().decide(black_box(&ball)).ok());
    }));
    let reach_nodes = fresh[0].bounds.robot.as_ref().map_or(0, |r| r.map.solved());
    let beam = summarize(&time_ms(1, a.plans, || {
        black_box(p.plan(black_box(&ball), true).ok());
    }));
    let out = serde_json::json!({
        "lut": lut_path.display().to_string(),
        "lut_states": states,
        "lut_transitions": transitions,
        "start": "ball",
        "config": a.config.as_ref().map(|c| c.display().to_string()),
        "search": plan.search,
        "target": a.target,
        "baseline_one_cost_ms": summary_json(&cost),
        "baseline": "one cost evaluation of eq. 9.6 on the plate grid",
        "greedy_decision_ms": summary_json(&greedy),
        "greedy_decision": {
            "chose_action": step.is_some(),
            "action": step.as_ref().map(|s| serde_json::json!({"height": s.action.height, "angle_deg": s.action.angle.to_degrees()})),
            "stop_reason_if_none": greedy_plan.stop_reason,
        },
        "first_decision_cold_reach_ms": summary_json(&cold),
        "first_decision_reach_nodes_solved": reach_nodes,
        "beam_plan_ms": summary_json(&beam),
        "beam_plan": {
            "actions": plan.steps.len(),
            "reached": plan.reached,
            "start_cost": plan.start_cost.raw,
            "final_cost": plan.final_cost().raw,
            "stop_reason": plan.stop_reason,
        },
        // Null where the timed operation chose no action (the goal cannot be judged on it).
        "goals": {
            "greedy_p99_le_5ms": step.is_some().then_some(greedy.p99 <= GOAL_GREEDY_P99_MS),
            "beam_p99_le_200ms": (!plan.steps.is_empty()).then_some(beam.p99 <= GOAL_BEAM_P99_MS),
        },
    });
    use std::fmt::Write as _;
    let mut table = String::new();
    let mut line = |name: &str, s: &Summary| {
        let _ = writeln!(
            table,
            "{name:<26} p50 {:8.3} ms  p99 {:8.3} ms  max {:8.3} ms",
            s.p50, s.p99, s.max
        );
    };
    line("baseline one cost (9.6)", &cost);
    line("greedy decision", &greedy);
    line("first decision, cold reach", &cold);
    line("beam plan", &beam);
    let verdict = |valid: bool, ok: bool| match (valid, ok) {
        (false, _) => "not judged (no action chosen)",
        (true, true) => "met",
        (true, false) => "missed",
    };
    let _ = writeln!(
        table,
        "goals: greedy p99 <= {GOAL_GREEDY_P99_MS} ms {}, beam p99 <= {GOAL_BEAM_P99_MS} ms {}; beam plan ({}): {} actions, cost {:.3} -> {:.3} ({})",
        verdict(step.is_some(), greedy.p99 <= GOAL_GREEDY_P99_MS),
        verdict(!plan.steps.is_empty(), beam.p99 <= GOAL_BEAM_P99_MS),
        plan.search,
        plan.steps.len(),
        plan.start_cost.raw,
        plan.final_cost().raw,
        plan.stop_reason
    );
    let _ = writeln!(
        table,
        "robot reach: the first decision solves {reach_nodes} reach nodes (IK), later ones find them solved"
    );
    Ok(Report {
        json: out,
        table,
        as_json: a.json,
    })
}
