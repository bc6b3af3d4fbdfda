//! Zero allocations in steady state (DESIGN.md section 3): a counting global allocator around
//! 10,000 cycles of the real controller on the in-process CANopen rig (codec, master state
//! machine, emulated CiA 402 drives over memory buses), with ToolPath chunks fed as the planner
//! streams them, input ports polled and RobotState published over iceoryx2 in-process; then
//! the safety path once (e-stop while tracking, controlled stop, fault, reset, enable walk,
//! holding).
//!
//! Finding: iceoryx2 0.10's `Publisher::loan_uninit` heap-allocates one small shared-state
//! object per loaned sample (`ChunkMutSharedState`), i.e. one allocation per published message.
//! The test therefore attributes every allocation: it requires zero in the controller cycle and
//! the input path, and reports the publishing figure separately (docs/DEVIATIONS.md item 16).

mod common;

use common::*;
use hw_config::map::HardwareMap;
use ipc_schema::{FaultCode, RtMode};
use nalgebra::Vector3;
use rt_control::controller::Controller;
use rt_control::node::Ports;
use rt_control::rig::EmulatedRig;
use std::cell::Cell;

// Counts this thread's allocations only (the alloc_count crate): the controller runs on this
// thread, as on the 1 kHz thread in the process, and the test harness's own threads stay out of
// the figure.
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

#[test]
fn ten_thousand_steady_state_cycles_of_the_controller_and_its_inputs_allocate_nothing() {
    let map = HardwareMap::default_map();
    let robot = hw_config::model::rodyman_urdf();
    let rig = EmulatedRig::at(&map, &grasp_posture()).unwrap();
    let mut c = Controller::from_map(&map, &robot, rig).unwrap();
    let (producer, mut consumer) = rt_control::log::log_ring(1 << 16);
    c.set_log(producer);
    let prefix = format!("rodyman_test_noalloc_{}/", std::process::id());
    let (_node, ports) = Ports::open_with_node(&format!("noalloc{}", std::process::id()), &prefix)
        .expect("iceoryx2 ports");
    // A consumer of RobotState, so that publishing really delivers.
    let node2 = ipc_schema::ports::open_node("noalloc_reader").unwrap();
    let reader = ipc_schema::ports::subscriber::<ipc_schema::RobotState>(
        &node2,
        &format!("{prefix}{}", ipc_schema::service::ROBOT_STATE),
    )
    .unwrap();

    c.start();
    let period = 1_000_000;
    // Allocations are attributed to the controller (update: drives, CLIK, safety) or to IPC.
    let (in_update, in_publish) = (Cell::new(0u64), Cell::new(0u64));
    let cycle = |c: &mut Controller<EmulatedRig>| {
        ports.poll_inputs(c);
        let (_, n) = alloc_count::allocations_in(|| c.update(c.cycle() * period, period));
        in_update.set(in_update.get() + n);
        let ((), n) = alloc_count::allocations_in(|| ports.publish(c).expect("publish"));
        in_publish.set(in_publish.get() + n);
        let _ = ipc_schema::ports::receive_latest(&reader);
    };
    while c.mode() != RtMode::Holding {
        cycle(&mut c);
        assert!(c.cycle() < 5000, "drives did not come up");
    }
    // A long path (a back-and-forth pass, 12 s), built before counting.
    let start = {
        let p = c.robot_state().pin_measured;
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::from(Vector3::from(p.position)),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                p.orientation_xyzw[3],
                p.orientation_xyzw[0],
                p.orientation_xyzw[1],
                p.orientation_xyzw[2],
            )),
        )
    };
    let chunks = line_path(1, &start, Vector3::new(0.004, 0.002, 0.0), 11_500, 500);
    let mut next = 0;
    let mut feed = |c: &mut Controller<EmulatedRig>| {
        // One chunk per cycle at most: RobotState's count is refreshed by update().
        if next < chunks.len() && c.robot_state().tool_path_buffered < 500 {
            c.push_tool_path(&chunks[next]).expect("chunk accepted");
            next += 1;
        }
    };
    // Warm-up: the first cycles of tracking touch every code path once.
    for _ in 0..500 {
        feed(&mut c);
        cycle(&mut c);
    }
    assert_eq!(c.mode(), RtMode::Tracking);
    in_update.set(0);
    in_publish.set(0);
    let cycles = 10_000;
    let ((), allocations) = alloc_count::allocations_in(|| {
        for _ in 0..cycles {
            feed(&mut c);
            cycle(&mut c);
        }
    });
    assert_eq!(c.fault(), FaultCode::None);
    assert_eq!(
        c.mode(),
        RtMode::Tracking,
        "the steady state was tracking throughout"
    );
    while consumer.pop().is_some() {}
    let (n_update, n_publish) = (in_update.get(), in_publish.get());
    eprintln!(
        "{allocations} allocations in {cycles} cycles: {n_update} in update(), {n_publish} in \
         iceoryx2 publishing of RobotState"
    );
    assert_eq!(
        allocations - n_publish,
        0,
        "the controller cycle or the input path allocated ({n_update} in update())"
    );

    // The safety paths run on the same thread and must not allocate either: an e-stop in the
    // middle of tracking, the controlled stop, the fault, the operator's reset, the drives'
    // enable walk and the return to holding. Nothing of this ran before counting.
    in_update.set(0);
    in_publish.set(0);
    let ((), allocations) = alloc_count::allocations_in(|| {
        c.estop();
        for _ in 0..3000 {
            cycle(&mut c);
            if c.mode() == RtMode::Fault {
                break;
            }
        }
        assert_eq!((c.mode(), c.fault()), (RtMode::Fault, FaultCode::EStop));
        c.command(ipc_schema::RtCommandKind::ResetFault);
        for _ in 0..5000 {
            cycle(&mut c);
            if c.mode() == RtMode::Holding {
                break;
            }
        }
        assert_eq!(c.mode(), RtMode::Holding, "{:?}", c.fault());
        for _ in 0..500 {
            cycle(&mut c);
        }
    });
    while consumer.pop().is_some() {}
    let (in_update, in_publish) = (in_update.get(), in_publish.get());
    eprintln!(
        "stop, fault, reset, enable and hold: {allocations} allocations, {in_update} in update(), \
         {in_publish} in publishing"
    );
    assert_eq!(
        allocations - in_publish,
        0,
        "the stop/fault/reset path allocated ({in_update} in update())"
    );
}
