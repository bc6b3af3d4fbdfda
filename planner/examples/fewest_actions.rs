//! How short can a plan be? For each target, the greedy and the beam plan from the default ball,
//! and the exhaustive search ([`planner::search::Problem::fewest_actions`]) for anything shorter:
//! every sequence of grid actions up to one action less than the beam plan (or up to `--depth`
//! when the beam does not reach the target). A markdown table and the counts the planner issue
//! asks about: where the beam is shorter than greedy, and where nothing is.
//!
//! `fewest_actions [LUT] [--depth N] [--config SETTINGS.toml] [--targets circle:0.16,...]`
//! (settings as `rodyman plan --config`, e.g. `[search] exact_depth = 2`); the
//! default targets are the 23 disks and ellipses of the planner's evaluation (the range the
//! default dough can cover on the plate). About 1 s per target for plans of 3 actions, a minute
//! per 4 actions searched to the end (56^4 predicted states).

use std::time::Instant;

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use planner::lut::Lut;
use planner::target::parse_state;
use planner::{Planner, PlannerConfig};

const USAGE: &str = "\
usage: fewest_actions [LUT] [--depth N] [--config SETTINGS.toml] [--targets T1,T2,...]
  LUT        the table (default planner/data/default.lut)
  --depth    most actions searched exhaustively when the beam does not reach a target (4)
  --config   planner settings, as `rodyman plan --config`
  --targets  comma-separated targets (default: the 23 evaluation targets)
Prints a markdown table: greedy, beam and the fewest actions possible per target.";

/// States predicted at most per target: depth 4 needs about 10 million.
const MAX_NODES: u64 = 40_000_000;

fn fail(what: &str) -> ! {
    eprintln!("fewest_actions: {what}");
    std::process::exit(1)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut lut_path = "planner/data/default.lut".to_string();
    let mut depth = 4usize;
    let mut targets = planner::target::evaluation_targets();
    let mut config = PlannerConfig::default();
    let mut settings = "the defaults".to_string();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--depth" => {
                depth = it
                    .next()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or_else(|| fail("--depth needs a whole number"))
            }
            "--targets" => {
                targets = it
                    .next()
                    .unwrap_or_else(|| fail("--targets needs a comma-separated list"))
                    .split(',')
                    .map(str::to_string)
                    .collect()
            }
            "--config" => {
                let path = it
                    .next()
                    .unwrap_or_else(|| fail("--config needs a settings file"));
                config = PlannerConfig::load(std::path::Path::new(path))
                    .unwrap_or_else(|e| fail(&e.to_string()));
                settings = format!("`{path}`");
            }
            "--help" | "-h" => {
                println!("{USAGE}");
                return;
            }
            s if s.starts_with("--") => fail(&format!("unknown option {s} (see --help)")),
            s => lut_path = s.to_string(),
        }
    }
    let lut = Lut::read(std::path::Path::new(&lut_path))
        .unwrap_or_else(|e| fail(&format!("{lut_path}: {e}")));
    let map = HardwareMap::default_map();
    let n = map.dough.n_radii;
    let ball =
        parse_state("ball", n, map.dough.volume, 0.01).unwrap_or_else(|e| fail(&e.to_string()));
    // Every target is parsed before the table starts: a typo in the last one is reported at
    // once, not after minutes of exhaustive search on the others.
    let targets: Vec<(String, DoughShape)> = targets
        .iter()
        .map(|t| {
            let shape = parse_state(t, n, map.dough.volume, 0.01)
                .unwrap_or_else(|e| fail(&format!("{t}: {e}")));
            (t.clone(), shape)
        })
        .collect();
    // Which table and settings made the numbers: runs with and without --config look alike.
    println!("LUT `{lut_path}`, planner settings: {settings}\n");
    println!("| target | greedy (actions, cost) | beam | fewest possible (exhaustive) | states predicted | s |");
    println!("| --- | --- | --- | --- | ---: | ---: |");
    let (mut beam_fewer, mut greedy_shortest, mut beam_shortest, mut reached_any) = (0, 0, 0, 0);
    // The robot's reach over the plans: steps whose pin is held in the other sense
    // (pinpath::other_sense), and grid actions left out as out of reach by their decisions.
    let (mut other_sense, mut out_of_reach, mut plan_steps) = (0, 0, 0);
    for (t, target) in &targets {
        let planner = Planner::new(lut.clone(), target, &map, config.clone())
            .unwrap_or_else(|e| fail(&format!("{t}: {e}")));
        let pr = planner.problem();
        let cfg = &planner.config.search;
        let g = pr
            .greedy(&ball, cfg)
            .unwrap_or_else(|e| fail(&format!("{t}: {e}")));
        let b = pr
            .beam(&ball, cfg)
            .unwrap_or_else(|e| fail(&format!("{t}: {e}")));
        let cell = |p: &planner::search::Plan| {
            format!(
                "{}, {:.3}{}",
                p.steps.len(),
                p.final_cost().raw,
                if p.reached { "" } else { " (not reached)" }
            )
        };
        // Shorter than the beam plan is the question; without one, anything up to --depth.
        let limit = if b.reached {
            b.steps.len().saturating_sub(1)
        } else {
            depth
        };
        let t0 = Instant::now();
        let f = pr
            .fewest_actions(&ball, limit, MAX_NODES)
            .unwrap_or_else(|e| fail(&format!("{t}: {e}")));
        let secs = t0.elapsed().as_secs_f64();
        // The fewest actions under the model: `Some(n)`, `None` when nothing within the depth
        // searched reaches the target; unsettled when the budget ran out first.
        let (fewest, text) = match (&f.reached, f.budget_spent, b.reached) {
            (Some((seq, c)), _, _) => (
                Some(Some(seq.len())),
                format!("{}, {:.3}", seq.len(), c.raw),
            ),
            (None, true, _) => (
                None,
                format!(
                    "not settled: budget spent after every sequence of {}",
                    f.searched_depth
                ),
            ),
            (None, false, true) => (
                Some(Some(b.steps.len())),
                format!("{} (none of {} or fewer)", b.steps.len(), f.searched_depth),
            ),
            (None, false, false) => (
                Some(None),
                format!(
                    "none in {} or fewer (best {:.3})",
                    f.searched_depth,
                    f.best_cost_by_depth
                        .iter()
                        .copied()
                        .fold(f64::INFINITY, f64::min)
                ),
            ),
        };
        if b.reached && (!g.reached || b.steps.len() < g.steps.len()) {
            beam_fewer += 1;
        }
        for st in g.steps.iter().chain(&b.steps) {
            plan_steps += 1;
            other_sense += usize::from(
                (st.pin_yaw - planner::pinpath::axis_yaw(st.action.angle)).abs() > 1e-9,
            );
            out_of_reach += st.table.excluded.unreachable;
        }
        if let Some(Some(m)) = fewest {
            reached_any += 1;
            greedy_shortest += usize::from(g.reached && g.steps.len() == m);
            beam_shortest += usize::from(b.reached && b.steps.len() == m);
        }
        println!(
            "| {t} | {} | {} | {text} | {} | {secs:.1} |",
            cell(&g),
            cell(&b),
            f.nodes
        );
    }
    println!();
    println!(
        "{} targets; reachable under the model: {reached_any}; beam fewer than greedy (or greedy not reaching): {beam_fewer}; \
         greedy already as short as possible: {greedy_shortest}; beam as short as possible: {beam_shortest}",
        targets.len()
    );
    println!(
        "robot reach over the greedy and beam plans' {plan_steps} steps: {other_sense} with the pin in \
         its other sense, {out_of_reach} grid actions out of the arms' reach in their decisions"
    );
}
