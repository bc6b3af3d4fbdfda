//! The planner process when perception keeps failing (issue 7's "kill perception -> planner
//! waits" and issue 6's typed failures): it waits, never plans from a failed frame, and when no
//! valid state comes within its timeout it publishes `Failed` and returns an error that names
//! what perception reported, so that a supervisor (the demo) can end the run with a report
//! instead of finding a crashed planner. Its own binary: the planner's services are the stack's
//! global names, shared with plan_process.rs's world.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use hw_config::dough::DoughShape;
use ipc_schema::{PerceptionStatus, PlanPhase, PlanStatus};
use planner::process::ProcessOptions;
use tests::planner_world::{dough_state, spawn_with_world, standin_options, WorldPorts};

#[test]
fn a_planner_that_sees_only_failed_frames_waits_then_fails_naming_perceptions_report() {
    let dir = tempfile::tempdir().unwrap();
    let ball = DoughShape::ball(300e-6, 36);
    let opts = ProcessOptions {
        beam: false,
        timeout_s: 2.0,
        node_name: "plan_process_blind_planner".into(),
        ..standin_options(dir.path(), &ball, 100)
    };
    let (finished, planner, world) = spawn_with_world(opts, "plan_process_blind_world");
    // The world without rt_control: its RobotState publisher stays silent.
    let WorldPorts {
        node,
        dough_pub,
        path_sub,
        status_sub,
        ..
    } = world;
    // Perception sees two blobs on every frame (a torn-off piece): a valid-looking shape with the
    // failure status, which must not be planned from.
    let mut frame = dough_state(&ball, 0, 0);
    frame.status = PerceptionStatus::SeveralBlobs as u32;
    let mut last_status: Option<PlanStatus> = None;
    let deadline = Instant::now() + Duration::from_secs(30);
    while !finished.load(Ordering::SeqCst) {
        assert!(Instant::now() < deadline, "the planner never gave up");
        frame.seq += 1;
        frame.frame_timestamp_ns = ipc_schema::monotonic_ns();
        frame.timestamp_ns = frame.frame_timestamp_ns;
        dough_pub.send_copy(frame).unwrap();
        while let Some(s) = status_sub.receive().unwrap() {
            last_status = Some(*s.payload());
        }
        assert!(
            path_sub.receive().unwrap().is_none(),
            "a path was planned from a failed frame"
        );
        std::thread::sleep(Duration::from_millis(30));
    }
    let err = planner.join().unwrap().unwrap_err();
    while let Some(s) = status_sub.receive().unwrap() {
        last_status = Some(*s.payload());
    }
    let msg = format!("{err:#}");
    assert!(
        msg.contains("no fresh valid DoughState") && msg.contains("SeveralBlobs"),
        "{msg}"
    );
    let st = last_status.expect("the planner published its status");
    assert_eq!(st.phase, PlanPhase::Failed.code(), "{st:?}");
    assert_eq!(st.actions_done, 0);
    drop((dough_pub, path_sub, status_sub));
    drop(node);
}
