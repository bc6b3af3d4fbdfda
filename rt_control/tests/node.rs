//! The loop's input side over iceoryx2 ([`InputPorts::poll_inputs`]): foreign or malformed
//! RtCommands (the message that enables the drives and resets faults), ToolPath chunks and
//! e-stops of another schema version are dropped or handled safely and counted as bad inputs,
//! and the valid messages after them still get through.
//!
//! Each test runs on services under a prefix of its own (process id and test), and checks at the
//! end that the services are gone once its ports are closed.

mod common;

use common::*;
use hw_config::map::HardwareMap;
use ipc_schema::ports::{self, IpcNode, Publisher};
use ipc_schema::{
    service, EStop, FaultCode, RtCommand, RtCommandKind, RtMode, ToolPath, SCHEMA_VERSION,
};
use nalgebra::Vector3;
use rt_control::controller::Controller;
use rt_control::log::{log_ring, LogConsumer, LogEvent};
use rt_control::node::InputPorts;
use rt_control::rig::EmulatedRig;

const PERIOD_NS: u64 = 1_000_000;

/// rt_control's input ports and a peer publishing to them, on services of one test.
struct Link {
    services: [String; 3],
    inputs: Option<(IpcNode, InputPorts)>,
    peer: Option<Peer>,
}

struct Peer {
    _node: IpcNode,
    command: Publisher<RtCommand>,
    tool_path: Publisher<ToolPath>,
    estop: Publisher<EStop>,
}

impl Link {
    fn open(test: &str) -> Link {
        let pid = std::process::id();
        let prefix = format!("rodyman_test_node_{pid}_{test}/");
        let inputs = InputPorts::open_with_node(&format!("node_test_{pid}_{test}"), &prefix)
            .expect("input ports");
        let node = ports::open_node(&format!("node_test_peer_{pid}_{test}")).expect("peer node");
        let name = |s: &str| format!("{prefix}{s}");
        let peer = Peer {
            command: ports::publisher(&node, &name(service::RT_COMMAND)).expect("command port"),
            tool_path: ports::publisher(&node, &name(service::TOOL_PATH)).expect("path port"),
            estop: ports::publisher(&node, &name(service::ESTOP)).expect("estop port"),
            _node: node,
        };
        Link {
            services: [
                name(service::RT_COMMAND),
                name(service::TOOL_PATH),
                name(service::ESTOP),
            ],
            inputs: Some(inputs),
            peer: Some(peer),
        }
    }

    fn ports(&self) -> &InputPorts {
        &self.inputs.as_ref().expect("open").1
    }

    fn peer(&self) -> &Peer {
        self.peer.as_ref().expect("open")
    }

    fn send_command(&self, version: u32, kind: u32) {
        let m = RtCommand {
            version,
            kind,
            timestamp_ns: ipc_schema::monotonic_ns(),
        };
        self.peer().command.send_copy(m).expect("command sent");
    }

    fn send_chunk(&self, chunk: &ToolPath) {
        let sample = self.peer().tool_path.loan_uninit().expect("loan");
        sample.write_payload(*chunk).send().expect("chunk sent");
    }

    fn send_estop(&self, version: u32) {
        let m = EStop {
            version,
            reason: 1,
            source_pid: std::process::id(),
            reserved: 0,
            timestamp_ns: ipc_schema::monotonic_ns(),
        };
        self.peer().estop.send_copy(m).expect("e-stop sent");
    }

    /// Closes every port and node, then checks that nothing of the test's services is left.
    fn close(mut self) {
        self.inputs = None;
        self.peer = None;
        for s in &self.services {
            assert!(
                !ports::service_exists(s).expect("service lookup"),
                "service {s} left behind"
            );
        }
    }
}

/// A controller on the emulated rig, not started, logging into a ring.
fn controller() -> (Controller<EmulatedRig>, LogConsumer) {
    let map = HardwareMap::default_map();
    let robot = hw_config::model::rodyman_urdf();
    let rig = EmulatedRig::new(&map).expect("rig");
    let mut c = Controller::from_map(&map, &robot, rig).expect("controller");
    let (producer, consumer) = log_ring(1 << 12);
    c.set_log(producer);
    (c, consumer)
}

/// Commands the controller applied since the last call, from its log.
fn commands_applied(log: &mut LogConsumer) -> Vec<f64> {
    std::iter::from_fn(|| log.pop())
        .filter(|r| r.event == LogEvent::Command)
        .map(|r| r.a)
        .collect()
}

/// A controller that has raised a fault before enabling (e-stop in Init): in Fault at once.
fn faulted() -> (Controller<EmulatedRig>, LogConsumer) {
    let (mut c, log) = controller();
    c.estop();
    c.update(PERIOD_NS, PERIOD_NS);
    assert_eq!((c.mode(), c.fault()), (RtMode::Fault, FaultCode::EStop));
    (c, log)
}

#[test]
fn an_rt_command_of_unknown_kind_is_counted_as_bad_changes_nothing_and_valid_ones_still_pass() {
    let link = Link::open("unknown_kind");
    let (mut c, mut log) = controller();
    c.wait_for_enable();
    assert_eq!(c.mode(), RtMode::Disabled);

    link.send_command(SCHEMA_VERSION, 999);
    assert_eq!(link.ports().poll_inputs(&mut c), 1, "not counted as bad");
    assert_eq!(
        c.mode(),
        RtMode::Disabled,
        "an unknown command changed the mode"
    );
    assert!(
        commands_applied(&mut log).is_empty(),
        "a command was applied"
    );

    // A bad command and a valid one in the same cycle: only the bad one is dropped.
    link.send_command(SCHEMA_VERSION, 999);
    link.send_command(SCHEMA_VERSION, RtCommandKind::EnableHold.code());
    assert_eq!(link.ports().poll_inputs(&mut c), 1);
    assert_eq!(c.mode(), RtMode::Init, "the valid EnableHold was lost");
    assert_eq!(
        commands_applied(&mut log),
        vec![f64::from(RtCommandKind::EnableHold.code())]
    );
    // Nothing left over for the next cycle.
    assert_eq!(link.ports().poll_inputs(&mut c), 0);
    link.close();
}

#[test]
fn an_rt_command_of_another_schema_version_is_counted_as_bad_and_neither_enables_nor_resets() {
    let link = Link::open("cmd_version");
    let (mut c, mut log) = controller();
    c.wait_for_enable();
    // A valid kind from a peer built from another schema: its layout may differ, so it is not
    // obeyed, EnableHold least of all.
    link.send_command(SCHEMA_VERSION + 1, RtCommandKind::EnableHold.code());
    assert_eq!(link.ports().poll_inputs(&mut c), 1, "not counted as bad");
    assert_eq!(c.mode(), RtMode::Disabled, "enabled by a foreign command");
    assert!(commands_applied(&mut log).is_empty());
    link.send_command(SCHEMA_VERSION, RtCommandKind::EnableHold.code());
    assert_eq!(link.ports().poll_inputs(&mut c), 0);
    assert_eq!(c.mode(), RtMode::Init, "the valid EnableHold was refused");
    link.close();

    // ResetFault: a foreign one leaves the fault latched, a valid one clears it.
    let link = Link::open("reset_version");
    let (mut c, mut log) = faulted();
    let _ = commands_applied(&mut log);
    link.send_command(SCHEMA_VERSION + 1, RtCommandKind::ResetFault.code());
    assert_eq!(link.ports().poll_inputs(&mut c), 1, "not counted as bad");
    assert_eq!((c.mode(), c.fault()), (RtMode::Fault, FaultCode::EStop));
    assert!(commands_applied(&mut log).is_empty());
    link.send_command(SCHEMA_VERSION, RtCommandKind::ResetFault.code());
    assert_eq!(link.ports().poll_inputs(&mut c), 0);
    assert_eq!((c.mode(), c.fault()), (RtMode::Init, FaultCode::None));
    link.close();
}

#[test]
fn a_tool_path_chunk_of_another_schema_version_is_counted_as_bad_and_not_buffered() {
    let link = Link::open("path_version");
    let (mut c, _log) = controller();
    c.start();
    for _ in 0..5000 {
        if c.mode() == RtMode::Holding {
            break;
        }
        c.update((c.cycle() + 1) * PERIOD_NS, PERIOD_NS);
    }
    assert_eq!(c.mode(), RtMode::Holding, "{:?}", c.fault());
    let start = pose_iso(&c.robot_state().pin_measured);
    let chunks = line_path(11, &start, Vector3::zeros(), 0, 250);
    let mut foreign = chunks[0].clone();
    foreign.version = SCHEMA_VERSION + 1;
    link.send_chunk(&foreign);
    assert_eq!(link.ports().poll_inputs(&mut c), 1, "not counted as bad");
    c.update((c.cycle() + 1) * PERIOD_NS, PERIOD_NS);
    let s = c.robot_state();
    assert_eq!(
        (s.path_id, s.tool_path_buffered),
        (0, 0),
        "foreign chunk taken"
    );
    assert_eq!(c.mode(), RtMode::Holding);
    // The same chunk of our version: taken, and tracking starts with its first sample.
    link.send_chunk(&chunks[0]);
    assert_eq!(link.ports().poll_inputs(&mut c), 0);
    c.update((c.cycle() + 1) * PERIOD_NS, PERIOD_NS);
    let s = c.robot_state();
    assert_eq!((s.path_id, s.tool_path_index), (11, 1));
    assert_eq!(s.tool_path_buffered, 249);
    assert_eq!(c.mode(), RtMode::Tracking);
    assert_eq!(c.fault(), FaultCode::None);
    link.close();
}

#[test]
fn an_estop_of_another_schema_version_still_stops_and_is_counted_as_bad() {
    let link = Link::open("estop_version");
    let (mut c, _log) = controller();
    link.send_estop(SCHEMA_VERSION + 1);
    assert_eq!(link.ports().poll_inputs(&mut c), 1, "not counted as bad");
    c.update(PERIOD_NS, PERIOD_NS);
    assert_eq!((c.mode(), c.fault()), (RtMode::Fault, FaultCode::EStop));
    // One of our version: a stop, not a bad input.
    let (mut c, _log) = controller();
    link.send_estop(SCHEMA_VERSION);
    assert_eq!(link.ports().poll_inputs(&mut c), 0);
    c.update(PERIOD_NS, PERIOD_NS);
    assert_eq!(c.fault(), FaultCode::EStop);
    link.close();
}
