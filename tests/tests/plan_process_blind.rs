//! The planner process when perception keeps failing (issue 7's "kill perception -> planner
//! waits" and issue 6's typed failures): it waits, never plans from a failed frame, and when no
//! valid state comes within its timeout it publishes `Failed` and returns an error that names
//! what perception reported, so that a supervisor (the demo) can end the run with a report
//! instead of finding a crashed planner. Its own binary: the planner's services are the stack's
//! global names, shared with plan_process.rs's world.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hw_config::dough::DoughShape;
use ipc_schema::ports;
use ipc_schema::{
    service, DoughState, PerceptionStatus, PlanPhase, PlanStatus, ToolPath, MAX_RADII,
};
use planner::lut::ActionGrid;
use planner::process::{run, ProcessOptions};

#[test]
fn a_planner_that_sees_only_failed_frames_waits_then_fails_naming_perceptions_report() {
    let dir = tempfile::tempdir().unwrap();
    let ball = DoughShape::ball(300e-6, 36);
    let lut_path = dir.path().join("standin.lut");
    planner::standin::lut(&ball, 100, &ActionGrid::default())
        .write(&lut_path)
        .unwrap();
    let opts = ProcessOptions {
        lut: lut_path,
        target: "circle:0.18".into(),
        map: None,
        config: None,
        max_actions: 12,
        beam: false,
        lookahead_ms: 500,
        timeout_s: 2.0,
        node_name: "plan_process_blind_planner".into(),
        log_dir: None,
    };
    let finished = Arc::new(AtomicBool::new(false));
    let f2 = finished.clone();
    let planner = std::thread::spawn(move || {
        let r = run(&opts);
        f2.store(true, Ordering::SeqCst);
        r
    });

    let node = ports::open_node("plan_process_blind_world").unwrap();
    let dough_pub = ports::publisher::<DoughState>(&node, service::DOUGH_STATE).unwrap();
    let path_sub = ports::subscriber::<ToolPath>(&node, service::TOOL_PATH).unwrap();
    let status_sub = ports::subscriber::<PlanStatus>(&node, service::PLAN_STATUS).unwrap();
    // Perception sees two blobs on every frame (a torn-off piece): a valid-looking shape with the
    // failure status, which must not be planned from.
    let mut radii = [0.0; MAX_RADII];
    radii[..36].copy_from_slice(&ball.radii);
    let mut frame = DoughState {
        version: ipc_schema::SCHEMA_VERSION,
        status: PerceptionStatus::SeveralBlobs as u32,
        seq: 0,
        frame_timestamp_ns: 0,
        timestamp_ns: 0,
        n_radii: 36,
        markers_used: 4,
        radii,
        center: ball.center,
        theta: ball.theta,
        thickness: ball.thickness,
        area: ball.area(),
        reprojection_error_px: 0.0,
        mask_area_px: 0.0,
        convexity: 1.0,
    };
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
