//! The planner process when rt_control never takes its path (chunks refused: not Holding,
//! busy with another path): RobotState keeps coming with no path in it, and the planner must
//! not wait for ever. It ends the action after the grace period with the reason, publishes
//! `Failed`, and returns the typed error. Over the stack's real (global) iceoryx2 service names,
//! so this test is alone in its binary.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use ipc_schema::ports;
use ipc_schema::{
    service, DoughState, PlanPhase, PlanStatus, Pose, RobotState, RtMode, ToolPath, MAX_RADII,
};
use planner::pinpath::PinPathParams;
use planner::process::{run, ExecuteError, ProcessOptions, ACK_GRACE};

fn dough_state(y: &DoughShape, seq: u64) -> DoughState {
    let mut radii = [0.0; MAX_RADII];
    radii[..y.radii.len()].copy_from_slice(&y.radii);
    let now = ipc_schema::monotonic_ns();
    DoughState {
        version: ipc_schema::SCHEMA_VERSION,
        status: 0,
        seq,
        frame_timestamp_ns: now,
        timestamp_ns: now,
        n_radii: y.radii.len() as u32,
        markers_used: 4,
        radii,
        center: y.center,
        theta: y.theta,
        thickness: y.thickness,
        area: y.area(),
        reprojection_error_px: 0.0,
        mask_area_px: 0.0,
        convexity: 1.0,
        fragment_area: 0.0,
        fragments: 0,
    }
}

/// rt_control in Holding at the ready pose with no path: what it reports when it refused one.
fn no_path(pin: [f64; 3]) -> RobotState {
    let pose = Pose {
        position: pin,
        orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
    };
    RobotState {
        version: ipc_schema::SCHEMA_VERSION,
        mode: RtMode::Holding as u32,
        cycle: 0,
        timestamp_ns: ipc_schema::monotonic_ns(),
        q: [0.0; 18],
        dq: [0.0; 18],
        q_cmd: [0.0; 18],
        pin_measured: pose,
        pin_reference: pose,
        pin_position_error: 0.0,
        pin_orientation_error: 0.0,
        hands_relative_error: 0.0,
        path_id: 0,
        tool_path_index: 0,
        tool_path_buffered: 0,
        phase: 0,
        fault: 0,
        fault_index: u32::MAX,
        feedback_lag: 0,
    }
}

#[test]
fn a_path_rt_control_never_takes_ends_the_run_with_the_reason_and_a_failed_status() {
    let map = HardwareMap::default_map();
    let ready = {
        let p = map.plate_point_in_base(PinPathParams::from_map(&map).ready);
        [p.x, p.y, p.z]
    };
    let opts = ProcessOptions {
        lut: concat!(env!("CARGO_MANIFEST_DIR"), "/data/default.lut").into(),
        target: "circle:0.18".into(),
        map: None,
        config: None,
        max_actions: 12,
        beam: true,
        lookahead_ms: 500,
        // Far longer than the grace: the run must end on the refusal, not on a timeout.
        timeout_s: 60.0,
        node_name: "planner_refused_path_test_planner".into(),
        log_dir: None,
    };
    let finished = Arc::new(AtomicBool::new(false));
    let f2 = finished.clone();
    let planner = std::thread::spawn(move || {
        let r = run(&opts);
        f2.store(true, Ordering::SeqCst);
        r
    });
    let node = ports::open_node("planner_refused_path_test_world").unwrap();
    let dough_pub = ports::publisher::<DoughState>(&node, service::DOUGH_STATE).unwrap();
    let robot_pub = ports::publisher::<RobotState>(&node, service::ROBOT_STATE).unwrap();
    let path_sub = ports::subscriber::<ToolPath>(&node, service::TOOL_PATH).unwrap();
    let status_sub = ports::subscriber::<PlanStatus>(&node, service::PLAN_STATUS).unwrap();
    let ball = DoughShape::ball(map.dough.volume, map.dough.n_radii);
    let (mut seq, mut chunks, mut executing_since) = (0u64, 0usize, None);
    let mut last_status: Option<PlanStatus> = None;
    let deadline = Instant::now() + Duration::from_secs(60);
    while !finished.load(Ordering::SeqCst) {
        assert!(Instant::now() < deadline, "the planner is still waiting");
        while let Some(s) = status_sub.receive().unwrap() {
            if s.phase == PlanPhase::Executing.code() && executing_since.is_none() {
                executing_since = Some(Instant::now());
            }
            last_status = Some(*s.payload());
        }
        while let Some(c) = path_sub.receive().unwrap() {
            assert_eq!(c.path_id, 1);
            chunks += 1;
        }
        if executing_since.is_none() && seq % 20 == 0 {
            dough_pub
                .send_copy(dough_state(&ball, seq / 20 + 1))
                .unwrap();
        }
        seq += 1;
        robot_pub.send_copy(no_path(ready)).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    let ended = Instant::now();
    let outcome = planner.join().unwrap();
    while let Some(s) = status_sub.receive().unwrap() {
        last_status = Some(*s.payload());
    }
    let e = outcome.expect_err("rt_control never took the path");
    let text = format!("{e:#}");
    assert!(
        matches!(
            e.downcast_ref::<ExecuteError>(),
            Some(ExecuteError::NotAcknowledged {
                path_id: 1,
                reported: 0,
                ..
            })
        ),
        "{text}"
    );
    assert!(text.contains("executing action 1"), "{text}");
    assert!(text.contains("did not take path 1"), "{text}");
    assert_eq!(last_status.unwrap().phase, PlanPhase::Failed.code());
    assert!(chunks >= 1, "the planner sent its path");
    let waited = ended - executing_since.expect("the planner started an action");
    assert!(
        waited >= ACK_GRACE && waited < ACK_GRACE + Duration::from_secs(10),
        "ended {waited:?} after the action started"
    );
}
