//! Zero allocations on the loop thread (DESIGN.md section 3): a counting global allocator around
//! what the 1 kHz thread of the `rt_control` binary does each cycle (poll the iceoryx2 inputs,
//! run the controller on the in-process CANopen rig of real codec, master state machine and
//! emulated CiA 402 drives over memory buses, hand the cycle's messages to the publisher thread)
//! for 10,000 cycles of tracking, with ToolPath chunks arriving over iceoryx2 as the planner
//! streams them; then once through the safety path (e-stop while tracking, controlled stop,
//! fault, reset, enable walk, holding).
//!
//! iceoryx2 0.10 heap-allocates a small block on every loan (`ipc_schema/tests/hot_path.rs`),
//! so the loop never loans: a non-real-time publisher thread does ([`run_publisher`]), and this
//! test checks that everything the loop handed off was published, in order.

mod common;

use common::*;
use hw_config::map::HardwareMap;
use ipc_schema::{FaultCode, RobotState, RtMode, ToolPath};
use nalgebra::Vector3;
use rt_control::controller::Controller;
use rt_control::node::{hand_off, outgoing_ring, run_publisher, InputPorts, OutputPorts};
use rt_control::rig::EmulatedRig;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

// Counts this thread's allocations only (the alloc_count crate): the controller runs on this
// thread, as on the 1 kHz thread in the process; the publisher thread and the test harness's
// own threads stay out of the figure.
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

#[test]
fn ten_thousand_cycles_of_the_loop_thread_and_its_safety_path_allocate_nothing() {
    let map = HardwareMap::default_map();
    let robot = hw_config::model::rodyman_urdf();
    let rig = EmulatedRig::at(&map, &grasp_posture()).unwrap();
    let mut c = Controller::from_map(&map, &robot, rig).unwrap();
    let (producer, mut consumer) = rt_control::log::log_ring(1 << 16);
    c.set_log(producer);
    let pid = std::process::id();
    let prefix = format!("rodyman_test_noalloc_{pid}/");
    let (_node, ports) =
        InputPorts::open_with_node(&format!("noalloc{pid}"), &prefix).expect("input ports");

    // The publisher thread, as in the binary.
    let (mut outbox, mut inbox) = outgoing_ring();
    let done = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let publisher = {
        let (done, prefix) = (done.clone(), prefix.clone());
        std::thread::spawn(move || {
            let (_node, out) =
                OutputPorts::open_with_node(&format!("noalloc_pub{pid}"), &prefix).unwrap();
            ready_tx.send(()).unwrap();
            run_publisher(&out, &mut inbox, 1_000_000, &done)
        })
    };
    ready_rx.recv().expect("output ports");

    // The planner's side: a ToolPath publisher and a RobotState reader.
    let node2 = ipc_schema::ports::open_node(&format!("noalloc_peer{pid}")).unwrap();
    let service = |s: &str| format!("{prefix}{s}");
    let reader = ipc_schema::ports::subscriber::<RobotState>(
        &node2,
        &service(ipc_schema::service::ROBOT_STATE),
    )
    .unwrap();
    let path_out =
        ipc_schema::ports::publisher::<ToolPath>(&node2, &service(ipc_schema::service::TOOL_PATH))
            .unwrap();
    let mut last_seen_cycle = 0u64;
    let mut states_seen = 0u64;
    let mut read_states = || {
        while let Some(s) = reader.receive().unwrap() {
            let cycle = s.payload().cycle;
            assert!(
                cycle > last_seen_cycle,
                "RobotState {cycle} after {last_seen_cycle}"
            );
            last_seen_cycle = cycle;
            states_seen += 1;
        }
    };

    let period = 1_000_000;
    let mut dropped = 0;
    // What the loop thread does in a cycle, counted; the peer's side runs between cycles,
    // uncounted (it is another process in the stack).
    let mut cycle = |c: &mut Controller<EmulatedRig>| -> u64 {
        let ((), n) = alloc_count::allocations_in(|| {
            ports.poll_inputs(c);
            c.update(c.cycle() * period, period);
            dropped += hand_off(c, &mut outbox);
        });
        // The test runs the cycles back to back, not one per millisecond: let the publisher
        // thread catch up (uncounted) so that the ring's room is what a paced loop would see.
        while outbox.queued() > 8 {
            std::thread::yield_now();
        }
        n
    };
    c.start();
    while c.mode() != RtMode::Holding {
        cycle(&mut c);
        assert!(c.cycle() < 5000, "drives did not come up");
    }
    // A long path (a back-and-forth pass, 12 s), built before counting.
    let start = pose_iso(&c.robot_state().pin_measured);
    let chunks = line_path(1, &start, Vector3::new(0.004, 0.002, 0.0), 11_500, 500);
    let mut next = 0;
    // The planner keeps about 500 samples ahead, one chunk per cycle at most.
    let mut feed = |c: &Controller<EmulatedRig>| {
        if next < chunks.len() && c.robot_state().tool_path_buffered < 500 {
            let sample = path_out.loan_uninit().unwrap();
            sample.write_payload(*chunks[next]).send().unwrap();
            next += 1;
        }
    };
    // Warm-up: the first cycles of tracking touch every code path once.
    for _ in 0..500 {
        feed(&c);
        cycle(&mut c);
        read_states();
    }
    assert_eq!(c.mode(), RtMode::Tracking);
    let cycles = 10_000;
    let mut allocations = 0;
    for _ in 0..cycles {
        feed(&c);
        allocations += cycle(&mut c);
        read_states();
    }
    assert_eq!(c.fault(), FaultCode::None);
    assert_eq!(
        c.mode(),
        RtMode::Tracking,
        "the steady state was tracking throughout"
    );
    while consumer.pop().is_some() {}
    eprintln!("{allocations} allocations in {cycles} cycles of tracking");
    assert_eq!(allocations, 0, "the loop thread allocated while tracking");

    // The safety paths run on the same thread and must not allocate either: an e-stop in the
    // middle of tracking, the controlled stop, the fault, the operator's reset, the drives'
    // enable walk and the return to holding. Nothing of this ran before counting.
    let mut allocations = 0;
    c.estop();
    for _ in 0..3000 {
        allocations += cycle(&mut c);
        read_states();
        if c.mode() == RtMode::Fault {
            break;
        }
    }
    assert_eq!((c.mode(), c.fault()), (RtMode::Fault, FaultCode::EStop));
    c.command(ipc_schema::RtCommandKind::ResetFault);
    for _ in 0..5000 {
        allocations += cycle(&mut c);
        read_states();
        if c.mode() == RtMode::Holding {
            break;
        }
    }
    assert_eq!(c.mode(), RtMode::Holding, "{:?}", c.fault());
    for _ in 0..500 {
        allocations += cycle(&mut c);
        read_states();
    }
    while consumer.pop().is_some() {}
    eprintln!("stop, fault, reset, enable and hold: {allocations} allocations");
    assert_eq!(allocations, 0, "the stop/fault/reset path allocated");

    // Everything handed off was published, in order: the last RobotState is this cycle's.
    done.store(true, Ordering::Release);
    let published = publisher.join().unwrap();
    read_states();
    assert_eq!(dropped, 0, "the hand-off ring overflowed");
    assert_eq!(published.errors, 0);
    assert_eq!(
        last_seen_cycle,
        c.cycle(),
        "the last RobotState did not arrive"
    );
    assert!(
        states_seen > 0 && published.published >= states_seen,
        "{published:?}, {states_seen} RobotStates read"
    );
}
