//! The planner process when the dough it observes after an action is as predicted in shape but
//! lies where the plan's next pass is beyond the arms (issue 5's replanning monitor and robot
//! reach, end to end): the monitor alone would continue the plan, and rt_control would refuse
//! the pass mid-action. The process must replan from the observation instead, say why in the
//! decision log, and send a pass that the arms reach there.
//!
//! The world is the stand-in world of plan_process.rs, with the plate set farther from the robot
//! than on the shipped map (there, no spot on the plate puts a planned pass beyond the arms).
//! After the first action it moves the dough to a spot, found here with the planner's own reach
//! map, where the pass the process planned next is out of the arms' reach in both senses of the
//! pin although the box check passes, and a pass in reach is left to replan with. The
//! monitor's centre bound is opened (0.5 m) so that the move alone is no divergence, and the
//! overwork guard is off, as the move raises the cost.

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use planner::process::{planner_for, ProcessOptions};
use planner::state::Action;
use planner::Planner;
use tests::planner_world::{decision_log, run_world, standin_action, standin_options};

/// The settings both the process and this test's planner run with.
const SETTINGS: &str = "[monitor]\nmax_center_drift = 0.5\nstop_when_overworked = false\n";

/// Where to move `y` so that `next` is out of the arms' reach but inside the box, and a plan
/// from there has a first pass: the first such centre on a 2 cm grid over the plate, nearest
/// first. None when the plate has no such spot.
fn spot_beyond_reach(planner: &Planner, y: &DoughShape, next: Action) -> Option<DoughShape> {
    let b = &planner.bounds;
    let mut spots: Vec<[f64; 2]> = Vec::new();
    let n = |half: f64| (half / 0.01).floor() as i32;
    for i in -n(b.plate_half[0])..=n(b.plate_half[0]) {
        for j in -n(b.plate_half[1])..=n(b.plate_half[1]) {
            spots.push([f64::from(i) * 0.01, f64::from(j) * 0.01]);
        }
    }
    spots.sort_by(|p, q| p[0].hypot(p[1]).total_cmp(&q[0].hypot(q[1])));
    spots.into_iter().find_map(|c| {
        let moved = DoughShape {
            center: c,
            ..y.clone()
        };
        let beyond = b.pass_reachable(&moved, next) && b.pass_yaw(&moved, next).is_none();
        let replannable = beyond
            && planner
                .plan(&moved, true)
                .is_ok_and(|p| !p.steps.is_empty());
        replannable.then_some(moved)
    })
}

#[test]
fn a_next_pass_beyond_the_arms_on_the_observed_dough_is_replanned_not_sent() {
    let dir = tempfile::tempdir().unwrap();
    let log_dir = tempfile::tempdir().unwrap();
    let settings = dir.path().join("settings.toml");
    std::fs::write(&settings, SETTINGS).unwrap();
    let ball = DoughShape::ball(300e-6, 36);
    let map_file = dir.path().join("far_plate.toml");
    let standin = ProcessOptions {
        node_name: "plan_process_beyond_reach_planner".into(),
        service_prefix: tests::planner_world::service_prefix("plan_process_beyond_reach"),
        map: Some(map_file.clone()),
        config: Some(settings),
        max_actions: 4,
        log_dir: Some(log_dir.path().to_path_buf()),
        ..standin_options(dir.path(), &ball, 400)
    };

    // The plate set farther from the robot than on the shipped map (base x, D's y), so that its
    // far side is beyond the arms for some passes (search.rs's test of such a plate): the first
    // distance out of a few at which the first plan (made here with the process's own planner,
    // `planner_for`, from the ball in the canonical layout, as the process receives it) has a
    // second pass that some spot on the plate puts beyond the arms, with a pass in reach to
    // replan there. The map file left behind is that distance's.
    let (planner, first, spot, farther) = [0.15, 0.12, 0.18, 0.10, 0.20]
        .into_iter()
        .find_map(|farther| {
            let mut map = HardwareMap::default_map();
            map.plate_in_base.xyz[0] += farther;
            std::fs::write(&map_file, map.to_toml_string()).unwrap();
            let (_, planner) = planner_for(&standin).unwrap();
            let first = planner
                .plan(&planner::state::canonicalize(ball.clone()), true)
                .unwrap();
            let next = first.steps.get(1)?.action;
            let spot = spot_beyond_reach(&planner, &first.steps[0].predicted, next)?;
            Some((planner, first, spot.center, farther))
        })
        .expect("a plate distance and a spot on it where the planned second pass is beyond reach");
    let opts = standin;
    let (planned_first, planned_next) = (first.steps[0].action, first.steps[1].action);

    let mut moved_to: Option<DoughShape> = None;
    let run = run_world(opts, ball.clone(), |y, st| {
        let after = standin_action(y, st);
        if moved_to.is_some() {
            return after;
        }
        // The process's first pass is the one planned here: its second is `planned_next`.
        assert!(
            (st.action_height - planned_first.height).abs() < 1e-12
                && (st.action_angle - planned_first.angle).abs() < 1e-12,
            "the process's first action ({} m, {} rad) is not this test's plan's ({planned_first:?})",
            st.action_height,
            st.action_angle
        );
        // The world's dough is the stand-in model's, which the prediction the spot was found
        // on follows; checked again on it.
        let moved = DoughShape {
            center: spot,
            ..after
        };
        assert!(
            planner.bounds.pass_yaw(&moved, planned_next).is_none(),
            "the planned second pass is in reach at {spot:?} on the world's dough"
        );
        moved_to = Some(moved.clone());
        moved
    });
    let moved = moved_to.expect("the world executed the first action");
    assert!(run.actions >= 2, "the process sent a second pass: {run:?}");
    eprintln!(
        "plate {farther} m farther out; moved the dough to ({:.2}, {:.2}) m; the run ended {:?}",
        moved.center[0],
        moved.center[1],
        run.outcome.as_ref().map_err(|e| format!("{e:#}"))
    );

    let second = decision_log(log_dir.path(), 2);
    // The monitor's verdict was Continue; the reach made it a replan, and the log says both.
    assert!(
        second
            .why
            .starts_with("Replan: observation matches the prediction"),
        "{}",
        second.why
    );
    assert!(
        second
            .why
            .contains("out of the arms' reach on the observed dough"),
        "{}",
        second.why
    );
    assert!(
        second.why.contains(&format!(
            "height {:.1} mm, angle {:.1} deg",
            planned_next.height * 1e3,
            planned_next.angle.to_degrees()
        )),
        "{}",
        second.why
    );
    assert_eq!(second.replans, 1);
    // What was sent instead is in reach on the dough where it runs, with the pin as logged.
    let sent = Action {
        height: second.height_m,
        angle: second.angle_deg.to_radians(),
    };
    let yaw = planner
        .bounds
        .pass_yaw(&moved, sent)
        .expect("the replanned pass is in the arms' reach on the moved dough");
    assert!(
        (yaw.to_degrees() - second.pin_yaw_deg).abs() < 1e-6,
        "pin yaw {} deg logged, {} deg in reach",
        second.pin_yaw_deg,
        yaw.to_degrees()
    );
}
