//! The controller end to end on the in-process CANopen rig (real codec, master state machine and
//! emulated CiA 402 drives over memory buses): bring-up, tracking, and every safety reaction of
//! DESIGN.md section 3 with the fault injected where it happens on the robot.

mod common;

use common::*;
use hw_config::map::HardwareMap;
use ipc_schema::{FaultCode, RobotState, RtMode, ToolPath, SCHEMA_VERSION};
use nalgebra::{Isometry3, Vector3};
use rt_control::can::emulator::InjectedFault;
use rt_control::controller::{Controller, PathRefusal};
use rt_control::hardware::{DriveFeedback, Drives, EnableStatus, WriteError, DRIVES};
use rt_control::rig::EmulatedRig;

const PERIOD_NS: u64 = 1_000_000;

fn controller() -> (HardwareMap, Controller<EmulatedRig>) {
    let map = HardwareMap::default_map();
    let robot = hw_config::model::rodyman_urdf();
    let rig = EmulatedRig::at(&map, &grasp_posture()).expect("rig");
    let mut c = Controller::from_map(&map, &robot, rig).expect("controller");
    c.start();
    (map, c)
}

fn run(c: &mut Controller<EmulatedRig>, cycles: usize) {
    for _ in 0..cycles {
        let now = c.cycle() * PERIOD_NS;
        c.update(now, PERIOD_NS);
    }
}

/// Runs until `mode` or `cycles` have passed; the mode reached.
fn run_until(c: &mut Controller<EmulatedRig>, mode: RtMode, cycles: usize) -> RtMode {
    for _ in 0..cycles {
        if c.mode() == mode {
            break;
        }
        run(c, 1);
    }
    c.mode()
}

fn holding() -> (HardwareMap, Controller<EmulatedRig>) {
    let (map, mut c) = controller();
    assert_eq!(
        run_until(&mut c, RtMode::Holding, 3000),
        RtMode::Holding,
        "drives did not come up: {:?}",
        c.fault()
    );
    // Let the neck settle on the plate.
    run(&mut c, 1500);
    (map, c)
}

/// Injects `fault` into the emulated drive of joint `j`.
fn inject(c: &mut Controller<EmulatedRig>, j: usize, fault: InjectedFault) {
    c.drives_mut()
        .emulated_drive_mut(j)
        .expect("an emulated drive per joint")
        .inject(fault);
}

fn pin_now(c: &Controller<EmulatedRig>) -> Isometry3<f64> {
    pose_iso(&c.robot_state().pin_measured)
}

/// Feeds chunks as the planner would, keeping about 500 samples ahead of consumption; the
/// RobotState of every cycle.
fn track(
    c: &mut Controller<EmulatedRig>,
    chunks: &[Box<ToolPath>],
    cycles: usize,
) -> Vec<RobotState> {
    let mut next = 0;
    let mut states = Vec::new();
    for _ in 0..cycles {
        // One chunk per cycle at most: RobotState's count is refreshed by update().
        if next < chunks.len() && (c.robot_state().tool_path_buffered as usize) < 500 {
            c.push_tool_path(&chunks[next]).expect("chunk accepted");
            next += 1;
        }
        run(c, 1);
        states.push(*c.robot_state());
    }
    states
}

#[test]
fn waiting_for_enable_the_drives_stay_disabled_until_the_enable_command() {
    let (_map, mut c) = controller();
    c.wait_for_enable();
    run(&mut c, 2000);
    assert_eq!(c.mode(), RtMode::Disabled, "enabled without being told");
    assert_eq!(c.fault(), FaultCode::None);
    c.command(ipc_schema::RtCommandKind::EnableHold);
    for _ in 0..3000 {
        run(&mut c, 1);
        if c.mode() == RtMode::Holding {
            break;
        }
    }
    assert_eq!(c.mode(), RtMode::Holding, "{:?}", c.fault());
}

#[test]
fn drives_come_up_through_the_cia402_state_machine_and_the_robot_holds_still() {
    let (_map, mut c) = holding();
    let q0 = *c.q_cmd();
    let measured0 = c.robot_state().q;
    run(&mut c, 1000);
    assert_eq!(c.mode(), RtMode::Holding);
    assert_eq!(c.fault(), FaultCode::None);
    for j in 0..16 {
        assert_eq!(c.q_cmd()[j], q0[j], "joint {j} moved while holding");
        assert!((c.robot_state().q[j] - measured0[j]).abs() < 1e-4);
    }
    // The neck points the camera at the plate target.
    let torso = nalgebra::Vector2::new(c.q_cmd()[0], c.q_cmd()[1]);
    let neck = nalgebra::Vector2::new(c.q_cmd()[16], c.q_cmd()[17]);
    let err = c.neck().pointing_error(&torso, &neck);
    assert!(err < 0.01, "camera off the plate target by {err} rad");
}

#[test]
fn a_rolling_pin_path_is_tracked_within_a_millimetre_with_the_hands_on_the_grasp() {
    let (map, mut c) = holding();
    let start = pin_now(&c);
    // A primitive action: 8 cm along the plate at 5 cm/s, fixed height and angle, then still.
    let (velocity, moving) = (Vector3::new(0.05, 0.03, 0.0), 1600);
    let chunks = line_path(7, &start, velocity, moving, 400);
    let states = track(&mut c, &chunks, 2100);
    assert_eq!(c.fault(), FaultCode::None, "fault during tracking");
    // After the start-up transient (200 ms).
    let worst = states[200..]
        .iter()
        .map(|s| s.pin_position_error)
        .fold(0.0, f64::max);
    assert!(worst <= 1e-3, "pin tracking error {worst} m");
    // The same from outside the controller: the measured joints through hw_config's forward
    // kinematics against the path as planned, sample i at start + velocity * min(i, moving) ms.
    // `tool_path_index` is the next sample to consume, so this cycle's is the one before.
    let fk = HandFk::new();
    let axis = start.rotation * Vector3::x();
    let (mut worst_middle, mut worst_axis, mut worst_grip) = (0.0_f64, 0.0_f64, 0.0_f64);
    for s in &states[200..] {
        assert_eq!(s.path_id, 7);
        let i = s.tool_path_index.checked_sub(1).expect("tracking started") as usize;
        let planned = start.translation.vector + velocity * (i.min(moving) as f64 * 1e-3);
        let pin = fk.pin(&s.q);
        worst_middle = worst_middle.max((pin.middle - planned).norm());
        worst_axis = worst_axis.max(angle_between(&pin.axis, &axis));
        worst_grip = worst_grip.max((pin.separation - map.rolling_pin.grip_separation).abs());
    }
    // The bounds the controller's own figures are held to here and below.
    assert!(
        worst_middle <= 1e-3,
        "pin {worst_middle} m off the planned path"
    );
    assert!(
        worst_axis <= 0.5f64.to_radians(),
        "pin axis {worst_axis} rad off"
    );
    assert!(
        worst_grip <= 0.5e-3,
        "holding points {worst_grip} m off the grip"
    );
    let s = c.robot_state();
    assert!(s.pin_orientation_error <= 0.5f64.to_radians());
    assert!(
        s.hands_relative_error <= 0.5e-3,
        "hands {} m off the grasp",
        s.hands_relative_error
    );
    assert_eq!(s.tool_path_index, 2000);
    assert_eq!(
        c.mode(),
        RtMode::Holding,
        "the finished path ends in Holding"
    );
}

#[test]
fn a_stale_tool_path_holds_the_pin_then_stops_with_a_fault() {
    let (map, mut c) = holding();
    let start = pin_now(&c);
    let chunks = line_path(3, &start, Vector3::new(0.02, 0.0, 0.0), 900, 100);
    // Only the first chunk arrives: the ring runs dry after 250 samples.
    c.push_tool_path(&chunks[0]).unwrap();
    let stale = u64::from(map.rt.tool_path_stale_cycles);
    run(&mut c, 250);
    assert_eq!(c.mode(), RtMode::Tracking);
    run(&mut c, stale as usize);
    assert_eq!(
        c.mode(),
        RtMode::Tracking,
        "still holding within the stale budget"
    );
    assert_eq!(c.fault(), FaultCode::None);
    run(&mut c, 2);
    assert_eq!(c.fault(), FaultCode::StaleToolPath);
    run(&mut c, 2000);
    assert_eq!(c.mode(), RtMode::Fault);
    assert!(c.is_still());
    let report = c.take_fault().expect("a fault report");
    assert_eq!(report.code, FaultCode::StaleToolPath.code());
}

#[test]
fn a_silent_drive_stops_every_axis_with_a_feedback_timeout() {
    let (map, mut c) = holding();
    inject(&mut c, 5, InjectedFault::Silent);
    let timeout = u64::from(map.rt.feedback_timeout_cycles) as usize;
    run(&mut c, timeout + 3);
    assert_eq!(c.fault(), FaultCode::FeedbackTimeout);
    assert_eq!(c.robot_state().fault_index, 5);
    run(&mut c, 500);
    assert_eq!(c.mode(), RtMode::Fault);
}

#[test]
fn robot_state_reports_the_age_of_the_oldest_drive_feedback() {
    let (_, mut c) = holding();
    assert_eq!(
        c.robot_state().feedback_lag,
        0,
        "every drive answers each SYNC"
    );
    // Two SYNCs late: within the map's tolerance for late TPDOs or not, the age is reported.
    inject(&mut c, 7, InjectedFault::LateTpdo { syncs: 2 });
    run(&mut c, 10);
    assert_eq!(c.robot_state().feedback_lag, 2);
    inject(&mut c, 7, InjectedFault::Heal);
    run(&mut c, 3);
    assert_eq!(c.robot_state().feedback_lag, 0);
    // A silent drive: its last feedback ages by one every cycle until the timeout.
    inject(&mut c, 3, InjectedFault::Silent);
    run(&mut c, 4);
    assert_eq!(c.robot_state().feedback_lag, 4);
}

#[test]
fn an_emcy_from_a_drive_stops_every_axis_with_a_drive_fault_naming_the_code() {
    let (_map, mut c) = holding();
    inject(&mut c, 9, InjectedFault::Emcy { code: 0x2310 });
    run(&mut c, 10);
    assert_eq!(c.fault(), FaultCode::DriveFault);
    let r = c.take_fault().unwrap();
    assert_eq!((r.index, r.detail), (9, 0x2310));
    run(&mut c, 500);
    assert_eq!(c.mode(), RtMode::Fault);
}

#[test]
fn a_position_jump_of_a_drive_is_a_fault() {
    let (_map, mut c) = holding();
    inject(&mut c, 3, InjectedFault::PositionJump { rad: 0.3 });
    run(&mut c, 5);
    assert_eq!(c.fault(), FaultCode::PositionJump);
    assert_eq!(c.robot_state().fault_index, 3);
    // The report says how far the drive jumped between two frames, in micro-radians.
    let r = c.take_fault().unwrap();
    assert!(
        (r.detail as f64 - 0.3e6).abs() < 0.01e6,
        "detail {} urad",
        r.detail
    );
}

/// The emulated rig, except that joint `joint` reads as moving at `speed` rad/s from cycle
/// `from` on, with its frames answering the SYNC `lag` cycles before they arrive (plus `glitch`
/// rad on the encoder): what the controller sees of a fast joint when the drives' side of the bus
/// stalls and then catches up.
struct LateAndMoving {
    rig: EmulatedRig,
    joint: usize,
    speed: f64,
    from: u64,
    lag: u8,
    glitch: f64,
    cycle: u64,
}

impl Drives for LateAndMoving {
    fn start(&mut self, cycle: u64) {
        self.rig.start(cycle);
    }
    fn poll(&mut self, cycle: u64) {
        self.cycle = cycle;
        self.rig.poll(cycle);
    }
    fn enable_step(&mut self, cycle: u64) -> EnableStatus {
        self.rig.enable_step(cycle)
    }
    fn write(&mut self, q_cmd: &[f64; DRIVES], cycle: u64) -> Result<(), WriteError> {
        self.rig.write(q_cmd, cycle)
    }
    fn feedback(&self, joint: usize) -> DriveFeedback {
        let mut f = self.rig.feedback(joint);
        if joint == self.joint && self.cycle >= self.from {
            let answered = self.cycle.saturating_sub(u64::from(self.lag));
            let moved = answered.saturating_sub(self.from) as f64 * PERIOD_NS as f64 * 1e-9;
            f.position += self.speed * moved + self.glitch;
            f.velocity += self.speed;
            // What the drive set reports of such a frame: the 3-bit echo reads the lag modulo 8,
            // its frame-to-frame bound the SYNC answered (tested in the drive set's own tests).
            f.sync_lag = self.lag & 7;
            f.answered_earliest = Some(answered);
        }
        f
    }
    fn quick_stop(&mut self, cycle: u64) {
        self.rig.quick_stop(cycle);
    }
    fn disable(&mut self, cycle: u64) {
        self.rig.disable(cycle);
    }
}

const NECK: usize = 16;

/// A holding robot whose neck reads as moving at its speed limit, its frames `lag` SYNCs late
/// for 20 cycles; then the backlog and a fresh frame arrive in one cycle (`glitch` on that frame).
fn late_then_caught_up(glitch: f64, lag: u8) -> Controller<LateAndMoving> {
    let map = HardwareMap::default_map();
    let robot = hw_config::model::rodyman_urdf();
    let speed = kinematics().1.velocity_limits[NECK];
    let drives = LateAndMoving {
        rig: EmulatedRig::at(&map, &grasp_posture()).expect("rig"),
        joint: NECK,
        speed,
        from: u64::MAX,
        lag: 0,
        glitch: 0.0,
        cycle: 0,
    };
    let mut c = Controller::from_map(&map, &robot, drives).expect("controller");
    c.start();
    let step = |c: &mut Controller<LateAndMoving>, n: usize| {
        for _ in 0..n {
            let now = c.cycle() * PERIOD_NS;
            c.update(now, PERIOD_NS);
        }
    };
    for _ in 0..3000 {
        step(&mut c, 1);
        if c.mode() == RtMode::Holding {
            break;
        }
    }
    assert_eq!(c.mode(), RtMode::Holding, "{:?}", c.fault());
    let now = c.cycle();
    let d = c.drives_mut();
    d.from = now;
    d.lag = lag;
    step(&mut c, 20);
    assert_eq!(
        c.fault(),
        FaultCode::None,
        "late frames alone are not a fault"
    );
    assert_eq!(c.robot_state().feedback_lag, u32::from(lag));
    let d = c.drives_mut();
    d.lag = 0;
    d.glitch = glitch;
    step(&mut c, 5);
    c
}

#[test]
fn late_feedback_that_catches_up_in_one_cycle_is_motion_not_a_position_jump() {
    // Both seen in the emulated VM. Lag 3: a slewing neck's frames arrived 3 SYNCs old, then
    // the backlog and a fresh frame in one cycle; the reading moved 4 SYNCs' worth between two
    // cycles, which the arrival cycles (one apart, one cycle of slack) called a jump at the
    // speed limit. Lag 10 (what stopped a CI run of hil_tracking): the 3-bit echo reads frames
    // 9-10 SYNCs late as 1-2, and the fresh frame after the backlog, 10 SYNCs of slewing later,
    // was judged against 2 cycles of motion (6 mrad at 0.1 rad/s).
    for lag in [3, 10] {
        let c = late_then_caught_up(0.0, lag);
        assert_eq!(c.fault(), FaultCode::None, "lag {lag}");
        assert_eq!(c.mode(), RtMode::Holding);
        assert_eq!(c.robot_state().feedback_lag, 0);
    }
}

#[test]
fn an_encoder_glitch_when_late_feedback_catches_up_is_still_a_position_jump() {
    for lag in [3, 10] {
        let c = late_then_caught_up(0.05, lag);
        assert_eq!(c.fault(), FaultCode::PositionJump, "lag {lag}");
        assert_eq!(c.robot_state().fault_index, NECK as u32);
    }
}

#[test]
fn a_nan_sample_in_a_tool_path_is_refused_and_stops_the_robot() {
    let (_map, mut c) = holding();
    let mut chunks = line_path(4, &pin_now(&c), Vector3::zeros(), 0, 300);
    chunks[0].samples[17].pose.position[2] = f64::NAN;
    assert_eq!(c.push_tool_path(&chunks[0]), Err(PathRefusal::NanSample));
    run(&mut c, 1);
    assert_eq!(c.fault(), FaultCode::NanReference);
    assert_ne!(c.mode(), RtMode::Tracking);
}

#[test]
fn an_unreachable_reference_is_refused_with_a_controlled_stop() {
    let (_map, mut c) = holding();
    let far = Isometry3::from_parts(
        nalgebra::Translation3::new(3.0, 0.0, 1.0),
        pin_now(&c).rotation,
    );
    let chunks = line_path(5, &far, Vector3::zeros(), 0, 250);
    c.push_tool_path(&chunks[0]).unwrap();
    let before = *c.q_cmd();
    run(&mut c, 2);
    assert_eq!(c.fault(), FaultCode::UnreachableReference);
    run(&mut c, 100);
    assert_eq!(c.mode(), RtMode::Fault);
    for (j, b) in before.iter().enumerate().take(16) {
        assert!(
            (c.q_cmd()[j] - b).abs() < 1e-6,
            "joint {j} chased the reference"
        );
    }
}

#[test]
fn an_estop_starts_the_controlled_stop_in_the_next_cycle() {
    let (map, mut c) = holding();
    let start = pin_now(&c);
    let chunks = line_path(6, &start, Vector3::new(0.06, 0.0, 0.0), 1500, 100);
    track(&mut c, &chunks, 600);
    let fastest_before = c.dq_cmd().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(fastest_before > 0.01, "the robot should be moving");
    c.estop();
    run(&mut c, 1);
    assert_eq!(c.fault(), FaultCode::EStop);
    assert_eq!(c.mode(), RtMode::Stopping);
    let fastest_after = c.dq_cmd().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let decel = map.rt.stop_deceleration * 1e-3;
    assert!(
        (fastest_after - (fastest_before - decel)).abs() < 1e-9,
        "{fastest_before} -> {fastest_after}"
    );
    run(&mut c, 3000);
    assert_eq!(c.mode(), RtMode::Fault);
    assert!(c.is_still());
}

#[test]
fn consecutive_overruns_beyond_the_configured_number_are_a_fault() {
    let (map, mut c) = holding();
    let max = u64::from(map.rt.max_consecutive_overruns);
    c.report_overruns(max - 1);
    run(&mut c, 1);
    assert_eq!(c.fault(), FaultCode::None);
    c.report_overruns(max);
    run(&mut c, 1);
    assert_eq!(c.fault(), FaultCode::Overrun);
}

#[test]
fn malformed_gapped_and_foreign_tool_path_chunks_are_refused_with_the_reason() {
    let (_map, mut c) = holding();
    let chunks = line_path(8, &pin_now(&c), Vector3::zeros(), 0, 1000);
    let mut bad = chunks[0].clone();
    bad.version = SCHEMA_VERSION + 1;
    assert_eq!(
        c.push_tool_path(&bad),
        Err(PathRefusal::Version(SCHEMA_VERSION + 1))
    );
    let mut bad = chunks[0].clone();
    bad.n_samples = 0;
    assert_eq!(c.push_tool_path(&bad), Err(PathRefusal::Malformed));
    let mut bad = chunks[0].clone();
    bad.n_samples = 251;
    assert_eq!(c.push_tool_path(&bad), Err(PathRefusal::Malformed));
    // A path must start at sample 0.
    assert_eq!(c.push_tool_path(&chunks[1]), Err(PathRefusal::Gap));
    c.push_tool_path(&chunks[0]).unwrap();
    // Re-sent chunk: accepted, nothing buffered twice.
    c.push_tool_path(&chunks[0]).unwrap();
    assert_eq!(c.push_tool_path(&chunks[2]), Err(PathRefusal::Gap));
    let other = line_path(9, &pin_now(&c), Vector3::zeros(), 0, 250);
    assert_eq!(c.push_tool_path(&other[0]), Err(PathRefusal::Busy));
    run(&mut c, 1);
    assert_eq!(c.robot_state().tool_path_buffered, 249);
    assert_eq!(c.fault(), FaultCode::None);
}

#[test]
fn a_latched_fault_is_cleared_only_by_a_reset_and_disabling_does_not_disarm_the_safety() {
    use ipc_schema::RtCommandKind::{Disable, EnableHold, ResetFault};
    let (_map, mut c) = holding();
    c.estop();
    assert_eq!(run_until(&mut c, RtMode::Fault, 3000), RtMode::Fault);
    // Disabling a faulted robot keeps the fault: enabling past it would leave every safety
    // reaction off, as the first fault wins until it is reset.
    c.command(Disable);
    run(&mut c, 10);
    assert_eq!((c.mode(), c.fault()), (RtMode::Disabled, FaultCode::EStop));
    c.command(EnableHold);
    run(&mut c, 100);
    assert_eq!(
        c.mode(),
        RtMode::Disabled,
        "enabled with the e-stop latched"
    );
    // The reset clears it and leaves the drives disabled, as the operator asked.
    c.command(ResetFault);
    run(&mut c, 10);
    assert_eq!((c.mode(), c.fault()), (RtMode::Disabled, FaultCode::None));
    c.command(EnableHold);
    assert_eq!(run_until(&mut c, RtMode::Holding, 3000), RtMode::Holding);
    // And the safety reactions are armed again.
    // (Standing still, the controlled stop ends in the cycle it starts.)
    c.estop();
    run(&mut c, 1);
    assert_eq!((c.mode(), c.fault()), (RtMode::Fault, FaultCode::EStop));
}

#[test]
fn disabling_during_a_fault_stop_ends_disabled_with_the_fault_still_latched() {
    use ipc_schema::RtCommandKind::{Disable, EnableHold};
    let (_map, mut c) = holding();
    let start = pin_now(&c);
    let chunks = line_path(8, &start, Vector3::new(0.06, 0.0, 0.0), 1500, 100);
    track(&mut c, &chunks, 600);
    c.estop();
    run(&mut c, 1);
    assert_eq!(c.mode(), RtMode::Stopping);
    c.command(Disable);
    assert_eq!(run_until(&mut c, RtMode::Disabled, 3000), RtMode::Disabled);
    assert_eq!(c.fault(), FaultCode::EStop);
    c.command(EnableHold);
    run(&mut c, 100);
    assert_eq!(
        c.mode(),
        RtMode::Disabled,
        "enabled with the e-stop latched"
    );
}

#[test]
fn after_an_emcy_a_fault_reset_brings_the_robot_back_to_holding() {
    let (_map, mut c) = holding();
    inject(&mut c, 9, InjectedFault::Emcy { code: 0x2310 });
    assert_eq!(run_until(&mut c, RtMode::Fault, 3000), RtMode::Fault);
    assert_eq!(c.fault(), FaultCode::DriveFault);
    c.command(ipc_schema::RtCommandKind::ResetFault);
    // The drive's fault is reset on the way up; its old EMCY must not fault it again.
    assert_eq!(
        run_until(&mut c, RtMode::Holding, 3000),
        RtMode::Holding,
        "{:?}",
        c.fault()
    );
    run(&mut c, 500);
    assert_eq!((c.mode(), c.fault()), (RtMode::Holding, FaultCode::None));
}

#[test]
fn a_drive_that_stops_on_its_own_stops_every_axis_with_a_drive_fault() {
    let (_map, mut c) = holding();
    let j = 6;
    inject(&mut c, j, InjectedFault::QuickStop);
    run(&mut c, 10);
    assert_eq!(c.fault(), FaultCode::DriveFault);
    let r = c.take_fault().expect("a fault report");
    assert_eq!(
        (r.index, r.detail),
        (j as u32, ipc_schema::DRIVE_LEFT_OPERATION_ENABLED)
    );
    // The input is released; enabling the drive again is still the operator's reset.
    inject(&mut c, j, InjectedFault::Heal);
    assert_eq!(run_until(&mut c, RtMode::Fault, 3000), RtMode::Fault);
    run(&mut c, 500);
    // Neither the stop nor the fault's hold enabled the drive again behind the operator.
    let state = c.drives_mut().emulated_drive_mut(j).unwrap().state();
    assert_eq!(state, rt_control::can::Cia402State::QuickStopActive);
    c.command(ipc_schema::RtCommandKind::ResetFault);
    assert_eq!(run_until(&mut c, RtMode::Holding, 3000), RtMode::Holding);
    assert_eq!(c.fault(), FaultCode::None);
}

/// The embedded URDF with joint names replaced as `renames` says (each `from` -> `to` at once,
/// so two names can be swapped).
fn urdf_with_joints_renamed(renames: &[(&str, &str)]) -> String {
    let mut text = hw_config::model::RODYMAN_URDF.to_owned();
    for (k, (from, _)) in renames.iter().enumerate() {
        let quoted = format!("\"{from}\"");
        assert_eq!(text.matches(&quoted).count(), 1, "{from} named once");
        text = text.replace(&quoted, &format!("\"@{k}@\""));
    }
    for (k, (_, to)) in renames.iter().enumerate() {
        text = text.replace(&format!("\"@{k}@\""), &format!("\"{to}\""));
    }
    text
}

#[test]
fn a_urdf_whose_arm_or_neck_joints_come_in_another_order_is_refused_naming_the_first_mismatch() {
    use hw_config::model::{CAMERA_OPTICAL_LINK, LEFT_GRASP_LINK};
    use rt_control::controller::{ControllerError, Kinematics};
    let map = HardwareMap::default_map();
    // Two joints swapped: each chain keeps its number of revolute joints, but the left arm's
    // columns 4 and 5 (or the neck pointer's two neck joints) would move each other's joint.
    // Torso 2, then the joints before the swap agree; the first swapped one is reported.
    for (a, b, tip, position) in [
        ("arm_left_3_joint", "arm_left_4_joint", LEFT_GRASP_LINK, 4),
        ("neck_1_joint", "neck_2_joint", CAMERA_OPTICAL_LINK, 2),
    ] {
        let text = urdf_with_joints_renamed(&[(a, b), (b, a)]);
        let robot = hw_config::model::parse_urdf(&text, "<swapped>").expect("URDF parses");
        match Kinematics::from_map(&map, &robot) {
            Err(ControllerError::JointMismatch {
                tip: t,
                position: p,
                expected,
                found,
                ..
            }) => {
                assert_eq!((t, p), (tip, position), "{a} <-> {b}");
                assert_eq!((expected, found.as_str()), (a, b));
            }
            other => panic!("{a} <-> {b}: accepted or refused for another reason: {other:?}"),
        }
    }
}

#[test]
fn a_map_whose_urdf_renames_two_arm_joints_is_refused_naming_the_first_of_them() {
    use rt_control::controller::ControllerError;
    // Through the map's `urdf` key, as on the robot: a calibrated model from another tree.
    let text = urdf_with_joints_renamed(&[
        ("arm_right_2_joint", "arm_right_shoulder_joint"),
        ("arm_right_6_joint", "arm_right_wrist_joint"),
    ]);
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("controller_renamed_{}.urdf", std::process::id()));
    std::fs::write(&path, text).expect("URDF written");
    let mut map = HardwareMap::default_map();
    map.urdf = Some(path.clone());
    let robot = map.robot();
    std::fs::remove_file(&path).expect("URDF removed");
    let robot = robot.expect("the map's URDF loads");
    let rig = EmulatedRig::new(&map).expect("rig");
    let e = Controller::from_map(&map, &robot, rig).expect_err("a renamed tree was accepted");
    match &e {
        ControllerError::JointMismatch {
            tip,
            position,
            expected,
            found,
            ..
        } => {
            assert_eq!(*tip, hw_config::model::RIGHT_GRASP_LINK);
            assert_eq!(*position, 3);
            assert_eq!(*expected, "arm_right_2_joint");
            assert_eq!(found, "arm_right_shoulder_joint");
        }
        other => panic!("refused for another reason: {other}"),
    }
    // The message names both, for the operator.
    let text = e.to_string();
    assert!(
        text.contains("`arm_right_shoulder_joint`") && text.contains("`arm_right_2_joint`"),
        "{text}"
    );
}

#[test]
fn the_log_says_by_name_that_the_controller_reached_holding() {
    let map = HardwareMap::default_map();
    let robot = hw_config::model::rodyman_urdf();
    let rig = EmulatedRig::at(&map, &grasp_posture()).expect("rig");
    let mut c = Controller::from_map(&map, &robot, rig).expect("controller");
    let (producer, mut consumer) = rt_control::log::log_ring(1 << 10);
    c.set_log(producer);
    c.start();
    assert_eq!(run_until(&mut c, RtMode::Holding, 3000), RtMode::Holding);
    let lines: Vec<String> = std::iter::from_fn(|| consumer.pop())
        .map(|r| r.to_string())
        .collect();
    // What docs/ROBOT.md's bring-up tells the operator to look for.
    let reached = format!("cycle {} Mode Init -> Holding", c.cycle());
    assert!(lines.contains(&reached), "{lines:?}");
}
