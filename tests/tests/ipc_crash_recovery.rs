//! A publisher killed with SIGKILL mid-run does not poison the next run.
//!
//! `ipc_peer publish` streams RobotState at about 1 kHz and RgbdFrames, and holds one frame
//! loaned, like a camera killed while writing. After the SIGKILL its node, ports and loan are
//! stale in `/dev/shm` and `/tmp/iceoryx2`. The next run of the same publisher must come up on the
//! same service names: RobotState and RgbdFrame admit one publisher each, so creating them
//! succeeds only if the dead node's ports were removed (by `ports::open_node`, no files deleted by
//! hand). The subscriber of this process, alive throughout, must see the new run's samples, and at
//! the end nothing of the test is left in the system.

mod ipc_common;

use ipc_common::{prefix, wait_for, Peer};
use ipc_schema::ports;
use ipc_schema::{service, RgbdFrame, RobotState};

#[test]
fn a_publisher_killed_mid_run_is_cleaned_up_and_the_next_run_reopens_its_services() {
    let prefix = prefix("crash");
    let state_service = format!("{prefix}/{}", service::ROBOT_STATE);
    let frame_service = format!("{prefix}/{}", service::RGBD_FRAME);
    let node = ports::open_node("ipc_crash_recovery_test").unwrap();
    let states = ports::subscriber::<RobotState>(&node, &state_service).unwrap();
    let frames = ports::subscriber::<RgbdFrame>(&node, &frame_service).unwrap();

    // Run 1: streams until killed.
    let first = Peer::start(&["publish", &prefix, "1"]);
    let first_pid = first.pid();
    let mut seen = 0;
    wait_for("20 states of run 1", || {
        while let Some(s) = states.receive().unwrap() {
            assert_eq!(s.payload().path_id, 1);
            seen += 1;
        }
        (seen >= 20).then_some(())
    });
    wait_for("a frame of run 1", || {
        frames
            .receive()
            .unwrap()
            .map(|f| assert_eq!(f.payload().rgb[0], 1))
    });
    first.kill();

    // What the crash left: a node whose process is gone. (Another process calling open_node in
    // this instant could clean it first; nothing else in this test binary does.)
    let dead = ports::dead_node_pids().unwrap();
    assert!(
        dead.contains(&first_pid),
        "the killed peer {first_pid} is not listed as dead: {dead:?}"
    );
    assert!(
        ports::service_exists(&state_service).unwrap(),
        "the service survives its publisher"
    );

    // Run 2 on the same names: its publishers only fit if run 1's were removed.
    let second = Peer::start(&["publish", &prefix, "2"]);
    let dead = ports::dead_node_pids().unwrap();
    assert!(
        !dead.contains(&first_pid),
        "the killed peer's node is still there: {dead:?}"
    );
    wait_for("a state of run 2 on the old subscriber", || {
        // Drain whatever run 1 left in the buffer until run 2's samples arrive.
        let mut got_second = false;
        while let Some(s) = states.receive().unwrap() {
            got_second |= s.payload().path_id == 2;
        }
        got_second.then_some(())
    });
    wait_for("a frame of run 2", || {
        frames
            .receive()
            .unwrap()
            .and_then(|f| (f.payload().rgb[0] == 2).then_some(()))
    });
    // A subscriber created now works as well (late joiner after the crash, history of one).
    let late = ports::subscriber::<RobotState>(&node, &state_service).unwrap();
    wait_for("a state of run 2 on a new subscriber", || {
        late.receive()
            .unwrap()
            .map(|s| assert_eq!(s.payload().path_id, 2))
    });
    second.finish();

    drop((states, frames, late));
    for name in [&state_service, &frame_service] {
        assert!(
            !ports::service_exists(name).unwrap(),
            "service {name} left behind"
        );
    }
    drop(node);
}
