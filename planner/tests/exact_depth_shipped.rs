//! `search.exact_depth` on the shipped table: the one evaluation target where the beam plan from
//! the ball is longer than the shortest there is (circle:0.16, 3 actions where 2 reach it,
//! docs/DEVIATIONS.md item 15) gets the shortest plan with an exhaustive prefix of two actions,
//! and a target whose shortest plan is longer than the prefix keeps the beam's plan.

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use planner::lut::Lut;
use planner::state::Action;
use planner::{Planner, PlannerConfig};

fn planner(target: &str, exact_depth: usize) -> Planner {
    let lut = Lut::read(concat!(env!("CARGO_MANIFEST_DIR"), "/data/default.lut")).unwrap();
    let map = HardwareMap::default_map();
    let target = planner::target::parse_state(target, 36, map.dough.volume, 0.01).unwrap();
    let mut cfg = PlannerConfig::default();
    cfg.search.exact_depth = exact_depth;
    Planner::new(lut, &target, &map, cfg).unwrap()
}

fn ball() -> DoughShape {
    let map = HardwareMap::default_map();
    planner::target::parse_state("ball", 36, map.dough.volume, 0.01).unwrap()
}

#[test]
fn two_exhaustive_actions_find_the_two_action_plan_the_beam_misses_on_circle_016() {
    let beam = planner("circle:0.16", 0).plan(&ball(), true).unwrap();
    assert!(beam.reached, "{}", beam.stop_reason);
    assert_eq!(beam.steps.len(), 3, "the beam plan this test is about");
    let exact_planner = planner("circle:0.16", 2);
    let exact = exact_planner.plan(&ball(), true).unwrap();
    assert!(exact.reached, "{}", exact.stop_reason);
    assert_eq!(exact.search, "beam (exhaustive over the first actions)");
    assert_eq!(exact.steps.len(), 2);
    // The same as the yardstick search finds: the cheapest of the two-action sequences.
    let fewest = exact_planner
        .problem()
        .fewest_actions(&ball(), 2, u64::MAX)
        .unwrap();
    let (seq, cost) = fewest.reached.expect("two actions reach circle:0.16");
    let planned: Vec<Action> = exact.steps.iter().map(|s| s.action).collect();
    assert_eq!(planned, seq);
    assert!((exact.final_cost().raw - cost.raw).abs() < 1e-12);
}

#[test]
fn a_target_two_actions_cannot_reach_keeps_the_beam_plan() {
    // circle:0.19 takes three actions at the fewest.
    let fewest = planner("circle:0.19", 0)
        .problem()
        .fewest_actions(&ball(), 2, u64::MAX)
        .unwrap();
    assert!(fewest.reached.is_none() && fewest.searched_depth == 2);
    let beam = planner("circle:0.19", 0).plan(&ball(), true).unwrap();
    let exact = planner("circle:0.19", 2).plan(&ball(), true).unwrap();
    assert_eq!(exact, beam);
    assert!(
        beam.reached && beam.steps.len() == 3,
        "{}",
        beam.stop_reason
    );
}
