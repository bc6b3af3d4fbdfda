//! A STATE.json whose rays start elsewhere than at the longest (and whose theta is outside
//! (-pi, pi]) describes the same dough as its canonical form, and the planner must plan the same
//! for it: the search's local frame (eq. 9.10) and its comparison with the LUT's states assume the
//! canonical layout, so `parse_state` puts a loaded state in it.

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use planner::lut::Lut;
use planner::state::{elongation, Action};
use planner::target::parse_state;
use planner::{Planner, PlannerConfig};
use std::f64::consts::PI;

#[test]
fn a_rotated_state_file_plans_the_same_first_action_as_its_canonical_form() {
    let map = HardwareMap::default_map();
    let n = map.dough.n_radii;
    let lut = Lut::read(concat!(env!("CARGO_MANIFEST_DIR"), "/data/default.lut")).unwrap();
    let target = parse_state("circle:0.18", n, map.dough.volume, 0.01).unwrap();
    let planner = Planner::new(lut, &target, &map, PlannerConfig::default()).unwrap();
    // A start the table covers and whose axis means something: the ball after one pass.
    let ball = DoughShape::ball(map.dough.volume, n);
    let action = Action {
        height: 0.012,
        angle: 30f64.to_radians(),
    };
    let canonical = planner.predictor.predict(&ball, action).unwrap();
    assert!(elongation(&canonical) > 1.1, "{}", elongation(&canonical));
    // The same boundary from ray 7 on, theta a turn below (-pi, pi].
    let mut rotated = canonical.clone();
    rotated.radii.rotate_right(7);
    rotated.theta += 7.0 * 2.0 * PI / n as f64 - 2.0 * PI;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rotated_state.json");
    std::fs::write(&path, serde_json::to_string(&rotated).unwrap()).unwrap();
    let loaded = parse_state(path.to_str().unwrap(), n, map.dough.volume, 0.01).unwrap();

    let want = planner.plan(&canonical, true).unwrap();
    let got = planner.plan(&loaded, true).unwrap();
    assert!(!want.steps.is_empty(), "{}", want.stop_reason);
    assert_eq!(got.steps.len(), want.steps.len(), "{}", got.stop_reason);
    for (k, (g, w)) in got.steps.iter().zip(&want.steps).enumerate() {
        assert!(
            (g.action.height - w.action.height).abs() < 1e-12
                && (g.action.angle - w.action.angle).abs() < 1e-9,
            "step {k}: {:?} vs {:?}",
            g.action,
            w.action
        );
        assert!((g.cost.raw - w.cost.raw).abs() < 1e-9);
    }
    // Why it matters: the same numbers taken as they are in the file plan otherwise (or not at
    // all), so this test would see a loader that let them through.
    match planner.plan(&rotated, true) {
        Err(_) => {}
        Ok(p) => assert!(
            p.steps.first().map(|s| s.action) != want.steps.first().map(|s| s.action),
            "the rotated layout planned the same first action by itself"
        ),
    }
}
