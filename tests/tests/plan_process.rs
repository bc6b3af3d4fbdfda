//! The planner process loop (`planner::process::run`) over real iceoryx2 services, against a
//! stand-in world in this test: perception publishes the dough state, rt_control consumes the
//! ToolPath chunks and reports its progress in RobotState. The world deforms the dough with the
//! analytic stand-in model (TEST FIXTURE, the same model the test LUT was built with), and after
//! every action it first publishes a STALE observation (a frame taken before the action ended,
//! with a wrong shape) that the planner must ignore, then the fresh one.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use hw_config::dough::DoughShape;
use ipc_schema::ports;
use ipc_schema::{service, DoughState, PlanPhase, PlanStatus, Pose, RobotState, ToolPath};
use planner::process::ProcessOptions;
use planner::state::{extend, local_angle};
use tests::planner_world::{dough_state, spawn, standin_options};

fn robot_state(path_id: u64, index: u64, pin: [f64; 3]) -> RobotState {
    let pose = Pose {
        position: pin,
        orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
    };
    RobotState {
        version: ipc_schema::SCHEMA_VERSION,
        mode: 2,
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
        path_id,
        tool_path_index: index,
        tool_path_buffered: 0,
        phase: 0,
        fault: 0,
        fault_index: u32::MAX,
        feedback_lag: 0,
    }
}

#[test]
fn the_planner_process_streams_contiguous_paths_ignores_stale_frames_and_reaches_the_target() {
    let dir = tempfile::tempdir().unwrap();
    let ball = DoughShape::ball(300e-6, 36);
    let log_dir = tempfile::tempdir().unwrap();
    let opts = ProcessOptions {
        node_name: "plan_process_test_planner".into(),
        log_dir: Some(log_dir.path().to_path_buf()),
        ..standin_options(dir.path(), &ball, 400)
    };
    let (finished, planner) = spawn(opts);

    let node = ports::open_node("plan_process_test_world").unwrap();
    let dough_pub = ports::publisher::<DoughState>(&node, service::DOUGH_STATE).unwrap();
    let robot_pub = ports::publisher::<RobotState>(&node, service::ROBOT_STATE).unwrap();
    let path_sub = ports::subscriber::<ToolPath>(&node, service::TOOL_PATH).unwrap();
    let status_sub = ports::subscriber::<PlanStatus>(&node, service::PLAN_STATUS).unwrap();

    let mut y = ball.clone();
    let mut seq = 0u64;
    let (mut path_id, mut path_len, mut received, mut consumed) = (0u64, 0u64, 0u64, 0u64);
    let mut last_pin = [0.0; 3];
    let mut path_start_ns = 0u64;
    let mut last_status: Option<PlanStatus> = None;
    let mut actions_seen = 0;
    let mut last_dough = Instant::now() - Duration::from_secs(1);
    let deadline = Instant::now() + Duration::from_secs(120);
    while !finished.load(Ordering::SeqCst) {
        assert!(
            Instant::now() < deadline,
            "the planner did not finish in time"
        );
        while let Some(s) = status_sub.receive().unwrap() {
            last_status = Some(*s.payload());
        }
        while let Some(s) = path_sub.receive().unwrap() {
            let c = s.payload();
            if c.path_id != path_id {
                assert_eq!(c.first_index, 0, "a new path starts at sample 0");
                path_id = c.path_id;
                path_len = c.path_len;
                received = 0;
                consumed = 0;
                path_start_ns = ipc_schema::monotonic_ns();
            }
            assert_eq!(c.first_index, received, "chunks are contiguous");
            received += c.n_samples as u64;
            last_pin = c.samples[c.n_samples as usize - 1].pose.position;
            assert!(received <= path_len);
        }
        let executing = path_id != 0 && consumed < path_len;
        if executing {
            // rt_control: consume what is buffered, 50 samples per millisecond.
            consumed = (consumed + 50).min(received);
            assert!(
                received <= consumed + 500 + 250,
                "look-ahead bounded: {received} received, {consumed} consumed"
            );
            let pin = if consumed == path_len {
                last_pin
            } else {
                [9.0; 3]
            };
            robot_pub
                .send_copy(robot_state(path_id, consumed, pin))
                .unwrap();
            if consumed == path_len {
                // The action is done: deform the world's dough with the action of PlanStatus.
                let st = last_status.expect("a status with the action");
                let local = planner::standin::apply(
                    &y.local(),
                    st.action_height,
                    local_angle(st.action_angle, y.theta),
                );
                y = extend(&y, &local);
                actions_seen += 1;
                // A frame taken during the action, with a shape far from the truth.
                seq += 1;
                let bogus = DoughShape::disk([0.05, 0.0], 0.02, 36, 0.2);
                dough_pub
                    .send_copy(dough_state(&bogus, path_start_ns, seq))
                    .unwrap();
                std::thread::sleep(Duration::from_millis(5));
                last_dough = Instant::now() - Duration::from_secs(1);
            }
        } else if last_dough.elapsed() > Duration::from_millis(20) {
            seq += 1;
            dough_pub
                .send_copy(dough_state(&y, ipc_schema::monotonic_ns(), seq))
                .unwrap();
            robot_pub
                .send_copy(robot_state(path_id, consumed, last_pin))
                .unwrap();
            last_dough = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let outcome = planner
        .join()
        .unwrap()
        .expect("the planner reaches the target");
    assert!(outcome.actions >= 1 && outcome.actions <= 12);
    assert_eq!(outcome.actions as usize, actions_seen);
    assert!(outcome.cost <= 0.1, "final observed cost {}", outcome.cost);
    // The planner's last observation is the world's dough, not the stale bogus frame.
    let plate = hw_config::plate::PlateConfig::default();
    let target = DoughShape::disk([0.0, 0.0], 0.09, 36, 0.01);
    let model = planner::cost::CostModel::new(&plate, &target, Default::default()).unwrap();
    assert!((model.cost(&y).raw - outcome.cost).abs() < 1e-9);
    while let Some(s) = status_sub.receive().unwrap() {
        last_status = Some(*s.payload());
    }
    assert_eq!(last_status.unwrap().phase, PlanPhase::Done.code());
    // One score table per executed action, each with the chosen cell filled in.
    for k in 1..=outcome.actions {
        let path = log_dir.path().join(format!("decision_{k:02}.json"));
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let d: planner::process::DecisionLog = serde_json::from_str(&text).unwrap();
        assert_eq!(d.action_index, k);
        let (i, j) = d.cell;
        assert_eq!(d.table.cost[i][j], Some(d.predicted_cost));
    }
    assert!(!log_dir
        .path()
        .join(format!("decision_{:02}.json", outcome.actions + 1))
        .exists());
    eprintln!(
        "planner process: {} actions, {} replans, final cost {:.3}",
        outcome.actions, outcome.replans, outcome.cost
    );
}
