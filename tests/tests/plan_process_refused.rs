//! The planner process when rt_control never takes its path (chunks refused: not Holding,
//! busy with another path): RobotState keeps coming with no path in it, and the planner must
//! not wait for ever. It ends the action after the grace period with the reason, publishes
//! `Failed`, and returns the typed error. Over the stack's real (global) iceoryx2 service names,
//! so this test is alone in its binary.

use std::time::{Duration, Instant};

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use ipc_schema::{PlanPhase, PlanStatus};
use planner::pinpath::PinPathParams;
use planner::process::{ExecuteError, ProcessOptions, ACK_GRACE};
use tests::planner_world::{dough_state, robot_state, spawn_with_world, WorldPorts};

#[test]
fn a_path_rt_control_never_takes_ends_the_run_with_the_reason_and_a_failed_status() {
    let map = HardwareMap::default_map();
    let ready = {
        let p = map.plate_point_in_base(PinPathParams::from_map(&map).ready);
        [p.x, p.y, p.z]
    };
    let opts = ProcessOptions {
        lut: tests::root().join("planner/data/default.lut"),
        target: "circle:0.18".into(),
        map: None,
        config: None,
        max_actions: 12,
        beam: true,
        lookahead_ms: 500,
        // Far longer than the grace: the run must end on the refusal, not on a timeout.
        timeout_s: 60.0,
        node_name: "planner_refused_path_test_planner".into(),
        service_prefix: tests::planner_world::service_prefix("plan_process_refused"),
        log_dir: None,
    };
    let (finished, planner, world) = spawn_with_world(opts, "planner_refused_path_test_world");
    let WorldPorts {
        node: _node,
        dough_pub,
        robot_pub,
        path_sub,
        status_sub,
    } = world;
    let ball = DoughShape::ball(map.dough.volume, map.dough.n_radii);
    let (mut seq, mut chunks, mut executing_since) = (0u64, 0usize, None);
    let mut sent_path = None;
    let mut last_status: Option<PlanStatus> = None;
    let deadline = Instant::now() + Duration::from_secs(60);
    while !finished.load(std::sync::atomic::Ordering::SeqCst) {
        assert!(Instant::now() < deadline, "the planner is still waiting");
        while let Some(s) = status_sub.receive().unwrap() {
            if s.phase == PlanPhase::Executing.code() && executing_since.is_none() {
                executing_since = Some(Instant::now());
            }
            last_status = Some(*s.payload());
        }
        while let Some(c) = path_sub.receive().unwrap() {
            // One path, resent as nothing comes of it or not: its id never changes.
            assert_ne!(c.path_id, 0, "0 is rt_control's \"no path\"");
            assert_eq!(*sent_path.get_or_insert(c.path_id), c.path_id);
            chunks += 1;
        }
        if executing_since.is_none() && seq % 20 == 0 {
            let now = ipc_schema::monotonic_ns();
            dough_pub
                .send_copy(dough_state(&ball, now, seq / 20 + 1))
                .unwrap();
        }
        seq += 1;
        // rt_control busy with nothing it reports: every chunk refused.
        robot_pub.send_copy(robot_state(0, 0, ready)).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    let ended = Instant::now();
    let outcome = planner.join().unwrap();
    while let Some(s) = status_sub.receive().unwrap() {
        last_status = Some(*s.payload());
    }
    let e = outcome.expect_err("rt_control never took the path");
    let text = format!("{e:#}");
    let path_id = sent_path.expect("the planner sent its path");
    assert!(
        matches!(
            e.downcast_ref::<ExecuteError>(),
            Some(ExecuteError::NotAcknowledged { path_id: p, reported: 0, .. }) if *p == path_id
        ),
        "{text}"
    );
    assert!(text.contains("executing action 1"), "{text}");
    assert!(
        text.contains(&format!("did not take path {path_id}")),
        "{text}"
    );
    assert_eq!(last_status.unwrap().phase, PlanPhase::Failed.code());
    assert!(chunks >= 1);
    let waited = ended - executing_since.expect("the planner started an action");
    assert!(
        waited >= ACK_GRACE && waited < ACK_GRACE + Duration::from_secs(10),
        "ended {waited:?} after the action started"
    );
}
