//! The 1 kHz controller: one [`Controller::update`] per cycle turns drive feedback and the
//! buffered ToolPath into position setpoints, with the safety checks of DESIGN.md section 3.
//!
//! Place in the data flow: the loop thread (`crate::node`) polls iceoryx2, hands received
//! ToolPath chunks to [`Controller::push_tool_path`], e-stops to [`Controller::estop`] and
//! operator commands to [`Controller::command`], calls `update` once per period and publishes
//! [`Controller::robot_state`] and any [`Controller::take_fault`]. No method allocates or blocks
//! after [`Controller::new`]; none panics.
//!
//! Modes (ipc_schema::RtMode): Init (drives walked up to Operation Enabled, setpoints follow the
//! measured positions) -> Holding (setpoints still, neck on the plate) -> Tracking (one ToolPath
//! sample per cycle through the bimanual CLIK) -> Stopping (controlled stop: every joint
//! decelerates along its current velocity at `stop_deceleration`) -> Fault (holding still until
//! a ResetFault command) or Holding/Disabled when the stop was asked for.

use crate::clik::{BimanualClik, ClikError, ClikSettings, Grasp, JointVec, PinReference};
use crate::hardware::{DriveFeedback, Drives, EnableStatus, DRIVES};
use crate::limits::{braking_step, JointBounds};
use crate::log::{LogEvent, LogProducer, LogRecord};
use crate::neck::NeckPointer;
use hw_config::kinematics::Chain;
use hw_config::map::HardwareMap;
use hw_config::model::{
    BASE_LINK, CAMERA_OPTICAL_LINK, JOINT_NAMES, LEFT_ARM_JOINTS, LEFT_GRASP_LINK, NECK_JOINTS,
    RIGHT_ARM_JOINTS, RIGHT_GRASP_LINK, TORSO_JOINTS,
};
use ipc_schema::{
    FaultCode, FaultReport, PathPhase, PinSample, Pose, RobotState, RtCommandKind, RtMode,
    ToolPath, DRIVE_LEFT_OPERATION_ENABLED, SCHEMA_VERSION, TOOL_PATH_CHUNK,
};
use nalgebra::{Isometry3, SVector, Vector2};

/// Samples the ToolPath ring holds: 16 chunks of 250, 4 s at 1 kHz, more than the planner's
/// look-ahead.
pub const TOOL_PATH_RING: usize = 4096;

/// Building a controller failed (configuration, not run time).
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// A kinematic chain could not be built from the URDF.
    #[error("kinematic chain {base} -> {tip}: {source}")]
    Chain {
        /// Base link.
        base: &'static str,
        /// Tip link.
        tip: &'static str,
        /// Why (boxed: the chain error is large and this is a cold path).
        source: Box<hw_config::kinematics::ChainError>,
    },
    /// A chain's joints are not those its columns stand for in the CLIK and the neck pointer
    /// (torso then one arm, or torso then neck, in `JOINT_NAMES` order): the URDF is another
    /// tree or names or orders its joints otherwise, and its columns would drive the wrong
    /// joints.
    #[error(
        "kinematic chain {base} -> {tip}: variable {position} is joint `{found}`, expected \
         `{expected}` (hw_config::model::JOINT_NAMES order)"
    )]
    JointMismatch {
        /// Base link.
        base: &'static str,
        /// Tip link.
        tip: &'static str,
        /// 0-based index of the first mismatching variable of the chain.
        position: usize,
        /// The joint JOINT_NAMES puts there.
        expected: &'static str,
        /// The joint the URDF's chain has there.
        found: String,
    },
    /// The hardware map does not give a drive for a joint.
    #[error("the hardware map has no drive for joint {0}")]
    MissingDrive(&'static str),
    /// A setting is out of range.
    #[error("bad setting: {0}")]
    BadSetting(String),
}

/// Why a ToolPath chunk was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PathRefusal {
    /// `version` is not ipc_schema's SCHEMA_VERSION.
    #[error("ToolPath schema version {0} differs from ours")]
    Version(u32),
    /// `n_samples` is 0 or above the chunk capacity, or the chunk reaches beyond `path_len`.
    #[error("malformed ToolPath chunk")]
    Malformed,
    /// The chunk does not continue the buffered samples (samples missing in between).
    #[error("ToolPath chunk leaves a gap")]
    Gap,
    /// Another path is still being executed.
    #[error("another path is in progress")]
    Busy,
    /// The ring is full.
    #[error("ToolPath ring full")]
    Full,
    /// The controller is not in Holding or Tracking.
    #[error("not accepting ToolPath in the current mode")]
    NotReady,
    /// A sample is NaN/infinite or has a non-unit quaternion (raises NanReference).
    #[error("ToolPath sample is not a finite pose")]
    NanSample,
}

impl PathRefusal {
    fn code(self) -> f64 {
        match self {
            PathRefusal::Version(_) => 1.0,
            PathRefusal::Malformed => 2.0,
            PathRefusal::Gap => 3.0,
            PathRefusal::Busy => 4.0,
            PathRefusal::Full => 5.0,
            PathRefusal::NotReady => 6.0,
            PathRefusal::NanSample => 7.0,
        }
    }
}

/// Run-time settings of the controller (from `HardwareMap::rt` and the drives).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerSettings {
    /// Control period, seconds.
    pub dt: f64,
    /// Cycles without feedback from a drive before a FeedbackTimeout.
    pub feedback_timeout_cycles: u64,
    /// Cycles of a dry ToolPath (while the path is not finished) before the controlled stop.
    pub tool_path_stale_cycles: u64,
    /// Deceleration of the controlled stop, rad/s^2 (the fastest joint).
    pub stop_deceleration: f64,
    /// Cycles allowed for enabling the drives.
    pub enable_timeout_cycles: u64,
    /// Consecutive deadline overruns that are a fault.
    pub max_consecutive_overruns: u64,
    /// How far a measured position may be outside its limit (encoder noise, lag) before the
    /// JointPositionLimit fault.
    pub position_tolerance: f64,
    /// Largest |measured - commanded| position before a PositionJump fault, rad.
    pub following_error: f64,
    /// Measured speed over this multiple of the limit is a JointVelocityLimit fault.
    pub velocity_tolerance: f64,
}

impl ControllerSettings {
    /// Settings from the hardware map.
    pub fn from_map(map: &HardwareMap) -> Self {
        let dt = map.period();
        ControllerSettings {
            dt,
            feedback_timeout_cycles: u64::from(map.rt.feedback_timeout_cycles),
            tool_path_stale_cycles: u64::from(map.rt.tool_path_stale_cycles),
            stop_deceleration: map.rt.stop_deceleration,
            enable_timeout_cycles: (5.0 / dt) as u64,
            max_consecutive_overruns: u64::from(map.rt.max_consecutive_overruns),
            position_tolerance: 0.02,
            following_error: 0.2,
            velocity_tolerance: 1.5,
        }
    }
}

/// What one cycle did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleStatus {
    /// Mode after the cycle.
    pub mode: RtMode,
    /// Active fault ([`FaultCode::None`] when healthy).
    pub fault: FaultCode,
    /// Whether the fault was raised in this cycle.
    pub new_fault: bool,
    /// Setpoints went out to the drives.
    pub written: bool,
    /// Factor of the joint step (1 when not limited).
    pub step_scale: f64,
}

/// Fixed ring of ToolPath samples of the path being executed.
#[derive(Debug)]
struct PathRing {
    samples: Box<[PinSample]>,
    phases: Box<[u32]>,
    /// Index in the ring of the next sample to consume.
    head: usize,
    /// Samples buffered.
    len: usize,
    path_id: u64,
    path_len: u64,
    action_index: u32,
    /// Path index of the next sample expected from the planner.
    next_in: u64,
    /// Path index of the next sample to consume.
    next_out: u64,
    active: bool,
}

impl PathRing {
    fn new() -> Self {
        PathRing {
            samples: vec![PinSample::default(); TOOL_PATH_RING].into_boxed_slice(),
            phases: vec![0u32; TOOL_PATH_RING].into_boxed_slice(),
            head: 0,
            len: 0,
            path_id: 0,
            path_len: 0,
            action_index: 0,
            next_in: 0,
            next_out: 0,
            active: false,
        }
    }

    fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
        self.active = false;
        self.next_in = 0;
        self.next_out = 0;
        self.path_len = 0;
    }

    fn finished(&self) -> bool {
        self.active && self.next_out >= self.path_len
    }

    fn push(&mut self, chunk: &ToolPath) -> Result<(), PathRefusal> {
        if chunk.version != SCHEMA_VERSION {
            return Err(PathRefusal::Version(chunk.version));
        }
        let n = chunk.n_samples as usize;
        if n == 0 || n > TOOL_PATH_CHUNK || chunk.path_len == 0 {
            return Err(PathRefusal::Malformed);
        }
        let end = chunk
            .first_index
            .checked_add(n as u64)
            .ok_or(PathRefusal::Malformed)?;
        if end > chunk.path_len {
            return Err(PathRefusal::Malformed);
        }
        for s in &chunk.samples[..n] {
            if PinReference::from_sample(s).is_err() {
                return Err(PathRefusal::NanSample);
            }
        }
        let new_path = !self.active || chunk.path_id != self.path_id;
        if new_path {
            if self.active && !self.finished() {
                return Err(PathRefusal::Busy);
            }
            if chunk.first_index != 0 {
                return Err(PathRefusal::Gap);
            }
            self.clear();
            self.active = true;
            self.path_id = chunk.path_id;
            self.path_len = chunk.path_len;
            self.action_index = chunk.action_index;
        } else if chunk.path_len != self.path_len {
            return Err(PathRefusal::Malformed);
        }
        if chunk.first_index > self.next_in {
            return Err(PathRefusal::Gap);
        }
        // Samples already buffered (a re-sent chunk) are skipped.
        let skip = (self.next_in - chunk.first_index) as usize;
        if skip >= n {
            return Ok(());
        }
        let fresh = n - skip;
        if self.len + fresh > TOOL_PATH_RING {
            return Err(PathRefusal::Full);
        }
        for k in skip..n {
            let slot = (self.head + self.len) % TOOL_PATH_RING;
            self.samples[slot] = chunk.samples[k];
            self.phases[slot] = chunk.phase[k];
            self.len += 1;
        }
        self.next_in = end;
        Ok(())
    }

    fn pop(&mut self) -> Option<(PinSample, u32)> {
        if self.len == 0 {
            return None;
        }
        let s = (self.samples[self.head], self.phases[self.head]);
        self.head = (self.head + 1) % TOOL_PATH_RING;
        self.len -= 1;
        self.next_out += 1;
        Some(s)
    }
}

/// Where a controlled stop ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopTarget {
    Fault,
    Holding,
    Disabled,
}

/// The CLIK solver, the neck pointer and the joint speed limits built from a hardware map and
/// a URDF (limits: the tighter of the URDF's and the drive's; commanded 1 % inside the range).
#[derive(Debug, Clone)]
pub struct Kinematics {
    /// Bimanual CLIK.
    pub clik: BimanualClik,
    /// Neck pointing.
    pub neck: NeckPointer,
    /// Speed limit of each of the 18 joints.
    pub velocity_limits: [f64; DRIVES],
}

impl Kinematics {
    /// The solvers and limits for `robot` with the gains and drives of `map`.
    pub fn from_map(map: &HardwareMap, robot: &urdf_rs::Robot) -> Result<Self, ControllerError> {
        let chain9 = |tip: &'static str| {
            Chain::<9>::from_urdf(robot, BASE_LINK, tip).map_err(|source| ControllerError::Chain {
                base: BASE_LINK,
                tip,
                source: Box::new(source),
            })
        };
        let left = chain9(LEFT_GRASP_LINK)?;
        let right = chain9(RIGHT_GRASP_LINK)?;
        let camera =
            Chain::<4>::from_urdf(robot, BASE_LINK, CAMERA_OPTICAL_LINK).map_err(|source| {
                ControllerError::Chain {
                    base: BASE_LINK,
                    tip: CAMERA_OPTICAL_LINK,
                    source: Box::new(source),
                }
            })?;
        // The CLIK spreads each arm chain's Jacobian over fixed columns (crate::clik:
        // torso 0-1, left arm 2-8, right arm 9-15) and the neck pointer reads torso and neck at
        // fixed indices; only a chain with exactly those joints, in that order, may be used.
        let torso = &JOINT_NAMES[TORSO_JOINTS];
        expect_joints(
            left.joint_names(),
            LEFT_GRASP_LINK,
            torso,
            &JOINT_NAMES[LEFT_ARM_JOINTS],
        )?;
        expect_joints(
            right.joint_names(),
            RIGHT_GRASP_LINK,
            torso,
            &JOINT_NAMES[RIGHT_ARM_JOINTS],
        )?;
        expect_joints(
            camera.joint_names(),
            CAMERA_OPTICAL_LINK,
            torso,
            &JOINT_NAMES[NECK_JOINTS],
        )?;
        let settings = ControllerSettings::from_map(map);
        let mut lower = [0.0; DRIVES];
        let mut upper = [0.0; DRIVES];
        let mut vel = [0.0; DRIVES];
        let mut acc = [0.0; DRIVES];
        let urdf_limits = |name: &str| -> Option<hw_config::kinematics::JointLimits> {
            let find = |c: &Chain<9>| {
                c.joint_names()
                    .iter()
                    .position(|n| n == name)
                    .map(|i| c.limits()[i])
            };
            find(&left).or_else(|| find(&right)).or_else(|| {
                camera
                    .joint_names()
                    .iter()
                    .position(|n| n == name)
                    .map(|i| camera.limits()[i])
            })
        };
        for (i, name) in JOINT_NAMES.iter().enumerate() {
            let d = map
                .drive_for_joint(name)
                .ok_or(ControllerError::MissingDrive(name))?;
            let (mut lo, mut hi, mut v) = (d.lower, d.upper, d.max_velocity);
            if let Some(l) = urdf_limits(name) {
                if l.lower.is_finite() {
                    lo = lo.max(l.lower);
                }
                if l.upper.is_finite() {
                    hi = hi.min(l.upper);
                }
                if l.velocity > 0.0 {
                    v = v.min(l.velocity);
                }
            }
            if !(lo < hi && v > 0.0 && d.max_acceleration > 0.0) {
                return Err(ControllerError::BadSetting(format!(
                    "joint {name}: limits [{lo}, {hi}], velocity {v}, acceleration {}",
                    d.max_acceleration
                )));
            }
            // Command a little inside the limits so that the drives' lag never crosses them.
            let margin = 0.01 * (hi - lo);
            lower[i] = lo + margin;
            upper[i] = hi - margin;
            vel[i] = v;
            acc[i] = d.max_acceleration;
        }
        let bounds16 = JointBounds {
            lower: SVector::from_fn(|i, _| lower[i]),
            upper: SVector::from_fn(|i, _| upper[i]),
            velocity: SVector::from_fn(|i, _| vel[i]),
            acceleration: SVector::from_fn(|i, _| acc[i]),
        };
        let bounds_neck = JointBounds {
            lower: Vector2::new(lower[16], lower[17]),
            upper: Vector2::new(upper[16], upper[17]),
            velocity: Vector2::new(vel[16], vel[17]),
            acceleration: Vector2::new(acc[16], acc[17]),
        };
        let g = &map.gains;
        let clik_settings = ClikSettings {
            dt: settings.dt,
            position_gain: g.clik_position_gain,
            orientation_gain: g.clik_orientation_gain,
            relative_gain: g.relative_gain,
            damping_max: g.damping_max,
            singular_threshold: g.singular_threshold,
            joint_limit_gain: g.joint_limit_gain,
            joint_limit_band: 0.1,
            posture_gain: g.posture_gain,
            posture: JointVec::from_fn(|i, _| g.posture[i]),
            bounds: bounds16,
            grip_separation: map.rolling_pin.grip_separation,
            unreachable_error: 0.05,
            unreachable_cycles: 500,
        };
        let target = map.plate_point_in_base(map.rt.neck_target_in_plate);
        let neck = NeckPointer::new(
            camera,
            target,
            g.clik_orientation_gain,
            bounds_neck,
            settings.dt,
        );
        Ok(Kinematics {
            clik: BimanualClik::new(left, right, clik_settings),
            neck,
            velocity_limits: vel,
        })
    }
}

/// Checks that the chain `BASE_LINK -> tip` has the joints `first` then `then`, in order; the
/// error names the first that differs. The lengths agree by construction (`Chain<N>` holds
/// exactly N variables, and the const assertions below tie N to `JOINT_NAMES`' ranges).
fn expect_joints(
    chain: &[String],
    tip: &'static str,
    first: &[&'static str],
    then: &[&'static str],
) -> Result<(), ControllerError> {
    let expected = first.iter().chain(then).copied();
    match chain
        .iter()
        .zip(expected)
        .enumerate()
        .find(|(_, (f, e))| f != e)
    {
        Some((position, (found, expected))) => Err(ControllerError::JointMismatch {
            base: BASE_LINK,
            tip,
            position,
            expected,
            found: found.clone(),
        }),
        None => Ok(()),
    }
}

const _: () = {
    let torso = TORSO_JOINTS.end - TORSO_JOINTS.start;
    assert!(torso + LEFT_ARM_JOINTS.end - LEFT_ARM_JOINTS.start == crate::clik::ARM_CHAIN_JOINTS);
    assert!(torso + RIGHT_ARM_JOINTS.end - RIGHT_ARM_JOINTS.start == crate::clik::ARM_CHAIN_JOINTS);
    assert!(torso + NECK_JOINTS.end - NECK_JOINTS.start == 4);
};

/// The controller. Generic over the drives so that the same code runs on CAN and in tests.
#[derive(Debug)]
pub struct Controller<D: Drives> {
    drives: D,
    clik: BimanualClik,
    neck: NeckPointer,
    settings: ControllerSettings,
    /// Limits of all 18 joints (CLIK 16 then neck 2) for the measured-state checks.
    velocity_limits: [f64; DRIVES],
    mode: RtMode,
    cycle: u64,
    mode_since: u64,
    q_cmd: [f64; DRIVES],
    /// Commanded velocity of the last cycle (the CLIK's and the stop's state).
    dq_cmd: [f64; DRIVES],
    q_meas_prev: [f64; DRIVES],
    /// Earliest cycle whose SYNC the feedback `q_meas_prev` came from can answer, per drive.
    rx_prev: [Option<u64>; DRIVES],
    have_prev: bool,
    ring: PathRing,
    reference: PinReference,
    phase: u32,
    stale_cycles: u64,
    fault: FaultCode,
    fault_index: u32,
    fault_detail: u32,
    pending_fault: Option<FaultReport>,
    faults_raised: u64,
    estop_requested: bool,
    stop_target: StopTarget,
    tracking_allowed: bool,
    log: Option<LogProducer>,
    state: RobotState,
    step_scale: f64,
}

fn pose_of(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.coords;
    Pose {
        position: [iso.translation.x, iso.translation.y, iso.translation.z],
        orientation_xyzw: [q[0], q[1], q[2], q[3]],
    }
}

fn clik_vec(a: &[f64; DRIVES]) -> JointVec {
    JointVec::from_fn(|i, _| a[i])
}

impl<D: Drives> Controller<D> {
    /// A controller for `drives` with the kinematics of `robot` and the settings of `map`.
    /// Allocates (chains, the ToolPath ring); nothing after this does.
    pub fn from_map(
        map: &HardwareMap,
        robot: &urdf_rs::Robot,
        drives: D,
    ) -> Result<Self, ControllerError> {
        let k = Kinematics::from_map(map, robot)?;
        Ok(Controller::new(
            k.clik,
            k.neck,
            ControllerSettings::from_map(map),
            k.velocity_limits,
            drives,
        ))
    }

    /// A controller from its parts.
    pub fn new(
        clik: BimanualClik,
        neck: NeckPointer,
        settings: ControllerSettings,
        velocity_limits: [f64; DRIVES],
        drives: D,
    ) -> Self {
        Controller {
            drives,
            clik,
            neck,
            settings,
            velocity_limits,
            mode: RtMode::Init,
            cycle: 0,
            mode_since: 0,
            q_cmd: [0.0; DRIVES],
            dq_cmd: [0.0; DRIVES],
            q_meas_prev: [0.0; DRIVES],
            rx_prev: [None; DRIVES],
            have_prev: false,
            ring: PathRing::new(),
            reference: PinReference::hold(Isometry3::identity()),
            phase: PathPhase::Hold.code(),
            stale_cycles: 0,
            fault: FaultCode::None,
            fault_index: u32::MAX,
            fault_detail: 0,
            pending_fault: None,
            faults_raised: 0,
            estop_requested: false,
            stop_target: StopTarget::Holding,
            tracking_allowed: true,
            log: None,
            state: empty_state(),
            step_scale: 1.0,
        }
    }

    /// Sends log records to `log` from now on.
    pub fn set_log(&mut self, log: LogProducer) {
        self.log = Some(log);
    }

    /// Log records dropped because the ring was full.
    pub fn log_dropped(&self) -> u64 {
        self.log.as_ref().map_or(0, |l| l.dropped())
    }

    /// The drives (e.g. for fault injection in tests).
    pub fn drives_mut(&mut self) -> &mut D {
        &mut self.drives
    }

    /// The drives.
    pub fn drives(&self) -> &D {
        &self.drives
    }

    /// The CLIK solver.
    pub fn clik(&self) -> &BimanualClik {
        &self.clik
    }

    /// The neck pointer.
    pub fn neck(&self) -> &NeckPointer {
        &self.neck
    }

    /// The settings.
    pub fn settings(&self) -> &ControllerSettings {
        &self.settings
    }

    /// Current mode.
    pub fn mode(&self) -> RtMode {
        self.mode
    }

    /// Active fault.
    pub fn fault(&self) -> FaultCode {
        self.fault
    }

    /// Faults raised since start.
    pub fn faults_raised(&self) -> u64 {
        self.faults_raised
    }

    /// Cycles run.
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    /// Commanded joint velocities of the last cycle.
    pub fn dq_cmd(&self) -> &[f64; DRIVES] {
        &self.dq_cmd
    }

    /// Joint setpoints of the last cycle.
    pub fn q_cmd(&self) -> &[f64; DRIVES] {
        &self.q_cmd
    }

    /// The RobotState of the last cycle.
    pub fn robot_state(&self) -> &RobotState {
        &self.state
    }

    /// The fault raised since the last call, for publishing as a FaultReport.
    pub fn take_fault(&mut self) -> Option<FaultReport> {
        self.pending_fault.take()
    }

    /// Calls `start` on the drives (NMT start); once, before the first update.
    pub fn start(&mut self) {
        self.drives.start(self.cycle);
    }

    /// Leaves the drives disabled until an `EnableHold` command: a restarted service must never
    /// bring the robot back into motion on its own (DESIGN.md section 3, the systemd unit's
    /// `--wait-enable`). Only acts before the drives are enabled.
    pub fn wait_for_enable(&mut self) {
        if self.mode == RtMode::Init {
            self.set_mode(RtMode::Disabled);
        }
    }

    fn log(&mut self, event: LogEvent, index: u32, a: f64, b: f64) {
        if let Some(l) = self.log.as_mut() {
            l.push(LogRecord {
                cycle: self.cycle,
                time_ns: self.state.timestamp_ns,
                event,
                index,
                a,
                b,
            });
        }
    }

    fn set_mode(&mut self, mode: RtMode) {
        if mode != self.mode {
            self.log(
                LogEvent::Mode,
                u32::MAX,
                self.mode.code() as f64,
                mode.code() as f64,
            );
            self.mode = mode;
            self.mode_since = self.cycle;
        }
    }

    /// Raises `code` (the first fault wins until reset) and starts the controlled stop.
    fn raise(&mut self, code: FaultCode, index: u32, detail: u32) {
        if self.fault != FaultCode::None {
            return;
        }
        self.fault = code;
        self.fault_index = index;
        self.fault_detail = detail;
        self.faults_raised += 1;
        self.pending_fault = Some(FaultReport {
            version: SCHEMA_VERSION,
            code: code.code(),
            index,
            detail,
            timestamp_ns: self.state.timestamp_ns,
            cycle: self.cycle,
        });
        self.log(LogEvent::Fault, index, code.code() as f64, detail as f64);
        self.ring.clear();
        self.stop_target = StopTarget::Fault;
        match self.mode {
            RtMode::Init | RtMode::Disabled | RtMode::Fault => self.set_mode(RtMode::Fault),
            _ => self.set_mode(RtMode::Stopping),
        }
    }

    /// Takes a ToolPath chunk into the ring. A chunk with a non-finite sample raises
    /// NanReference (controlled stop); other refusals only drop the chunk (a resulting dry ring
    /// is then a stale ToolPath).
    pub fn push_tool_path(&mut self, chunk: &ToolPath) -> Result<(), PathRefusal> {
        let accepting = matches!(self.mode, RtMode::Holding | RtMode::Tracking);
        let result = if accepting {
            self.ring.push(chunk)
        } else {
            Err(PathRefusal::NotReady)
        };
        if let Err(e) = result {
            self.log(
                LogEvent::PathRefused,
                u32::MAX,
                e.code(),
                chunk.first_index as f64,
            );
            if e == PathRefusal::NanSample {
                self.raise(FaultCode::NanReference, u32::MAX, 0);
            }
        }
        result
    }

    /// An e-stop message: the controlled stop starts in the next `update`, i.e. within one cycle.
    pub fn estop(&mut self) {
        self.estop_requested = true;
    }

    /// Applies an operator command; unknown or inapplicable commands are ignored.
    pub fn command(&mut self, kind: RtCommandKind) {
        self.log(LogEvent::Command, u32::MAX, kind.code() as f64, 0.0);
        match kind {
            RtCommandKind::EnableHold => {
                // A latched fault is cleared only by ResetFault: enabling past it would run the
                // robot with `raise` disarmed (the first fault wins until reset), e-stop included.
                if self.mode == RtMode::Disabled && self.fault == FaultCode::None {
                    self.set_mode(RtMode::Init);
                }
            }
            RtCommandKind::Track => self.tracking_allowed = true,
            RtCommandKind::Hold => {
                self.tracking_allowed = false;
                if self.mode == RtMode::Tracking {
                    self.ring.clear();
                    self.stop_target = StopTarget::Holding;
                    self.set_mode(RtMode::Stopping);
                }
            }
            RtCommandKind::Disable => self.request_stop(true),
            RtCommandKind::ResetFault => {
                let latched = self.fault != FaultCode::None;
                if self.mode == RtMode::Fault || (self.mode == RtMode::Disabled && latched) {
                    self.fault = FaultCode::None;
                    self.fault_index = u32::MAX;
                    self.estop_requested = false;
                    self.have_prev = false;
                    // From Fault the drives are enabled again; a fault that ended disabled (the
                    // operator disabled during or after the stop) stays disabled until
                    // EnableHold, as disabled means the operator said so.
                    if self.mode == RtMode::Fault {
                        self.set_mode(RtMode::Init);
                    }
                }
            }
        }
    }

    /// Asks for a controlled stop ending in Holding, or Disabled with `disable` (SIGINT path).
    pub fn request_stop(&mut self, disable: bool) {
        self.ring.clear();
        self.stop_target = if disable {
            StopTarget::Disabled
        } else {
            StopTarget::Holding
        };
        match self.mode {
            RtMode::Holding | RtMode::Tracking | RtMode::Stopping => {
                if self.mode != RtMode::Stopping || disable {
                    self.set_mode(RtMode::Stopping);
                }
            }
            RtMode::Init | RtMode::Fault => {
                if disable {
                    self.drives.disable(self.cycle);
                    self.set_mode(RtMode::Disabled);
                }
            }
            RtMode::Disabled => {}
        }
    }

    /// Reports the loop's current run of consecutive deadline overruns.
    pub fn report_overruns(&mut self, consecutive: u64) {
        if consecutive >= self.settings.max_consecutive_overruns.max(1) {
            self.raise(
                FaultCode::Overrun,
                u32::MAX,
                consecutive.min(u32::MAX as u64) as u32,
            );
        }
    }

    /// Whether the robot stands still (every commanded velocity zero).
    pub fn is_still(&self) -> bool {
        self.dq_cmd.iter().all(|v| *v == 0.0)
    }

    fn measured(&self) -> [DriveFeedback; DRIVES] {
        core::array::from_fn(|j| self.drives.feedback(j))
    }

    /// Safety checks on the measured state; raises the first fault found.
    fn check_feedback(&mut self, fb: &[DriveFeedback; DRIVES]) {
        let s = self.settings;
        for (j, f) in fb.iter().enumerate() {
            let j32 = j as u32;
            let stale = match f.last_rx_cycle {
                None => true,
                Some(c) => self.cycle.saturating_sub(c) > s.feedback_timeout_cycles,
            };
            if stale {
                self.raise(FaultCode::FeedbackTimeout, j32, 0);
                return;
            }
            if f.fault {
                self.raise(FaultCode::DriveFault, j32, u32::from(f.emcy.unwrap_or(0)));
                return;
            }
            // Enabled by us and out of Operation Enabled without a fault: the drive stopped on
            // its own (its quick-stop input, safe torque off). The robot is no longer under
            // control on that axis, so every axis stops.
            if !f.enabled {
                self.raise(FaultCode::DriveFault, j32, DRIVE_LEFT_OPERATION_ENABLED);
                return;
            }
            if !(f.position.is_finite() && f.velocity.is_finite()) {
                self.raise(FaultCode::PositionJump, j32, 0);
                return;
            }
        }
        for (j, f) in fb.iter().enumerate() {
            let j32 = j as u32;
            let (lo, hi) = self.limits_of(j);
            if f.position < lo - s.position_tolerance || f.position > hi + s.position_tolerance {
                self.raise(FaultCode::JointPositionLimit, j32, 0);
                return;
            }
            if f.velocity.abs() > self.velocity_limits[j] * s.velocity_tolerance {
                self.raise(FaultCode::JointVelocityLimit, j32, 0);
                return;
            }
            // The jump is judged over the SYNCs between the two frames' answers (their SYNC
            // echoes), not the cycles between their arrivals, plus one cycle of slack. A TPDO
            // answers a SYNC some cycles before it arrives: after a stall of the drive's side,
            // a frame 3 SYNCs old followed by a fresh one carries four cycles of motion in one
            // arrival (the neck, pointing at 1.35 rad/s, faulted so in the emulated VM, with
            // arrival cycles alone). A real jump (an encoder glitch, 0.05 rad in the tests) is
            // still far above this. The earlier frame counts from the earliest SYNC it can
            // have answered: the 3-bit echo read a neck frame 9 SYNCs late as 1 late in the VM,
            // and the fresh frame after it, 10 SYNCs of slewing later, was called a jump.
            let frames_apart = match (f.answered_cycle(), self.rx_prev[j]) {
                (Some(now), Some(before)) => now.saturating_sub(before).max(1) + 1,
                _ => 2,
            };
            let step = (f.position - self.q_meas_prev[j]).abs();
            let jumped = self.have_prev
                && step
                    > self.velocity_limits[j] * s.velocity_tolerance * s.dt * frames_apart as f64
                        + 1e-3;
            let following = (f.position - self.q_cmd[j]).abs();
            // The detail says which test failed and by how much (micro-radians): the step
            // between frames for a jump, the following error plus 10^9 for that one.
            if jumped {
                self.raise(FaultCode::PositionJump, j32, micro_rad(step));
                return;
            }
            if following > s.following_error {
                self.raise(
                    FaultCode::PositionJump,
                    j32,
                    micro_rad(following).saturating_add(1_000_000_000),
                );
                return;
            }
        }
    }

    fn limits_of(&self, j: usize) -> (f64, f64) {
        let b = &self.clik.settings().bounds;
        if j < 16 {
            // The CLIK bounds are the commanded range (inside the limit by a margin); allow the
            // margin too.
            let m = 0.01 / 0.98 * (b.upper[j] - b.lower[j]);
            (b.lower[j] - m, b.upper[j] + m)
        } else {
            (f64::NEG_INFINITY, f64::INFINITY)
        }
    }

    /// One control cycle at `now_ns` (CLOCK_MONOTONIC), `period_ns` after the previous one.
    ///
    /// Real-time safe: no allocation, no lock, no blocking call, no panic; every failure becomes
    /// a fault with a controlled stop and is reported in the returned status.
    pub fn update(&mut self, now_ns: u64, period_ns: u64) -> CycleStatus {
        let _ = period_ns; // the CLIK integrates over the configured period, see DESIGN.md 3
        self.cycle += 1;
        self.state.timestamp_ns = now_ns;
        let faults_before = self.faults_raised;
        self.step_scale = 1.0;
        self.drives.poll(self.cycle);
        let fb = self.measured();

        if self.estop_requested {
            self.estop_requested = false;
            self.raise(FaultCode::EStop, u32::MAX, 0);
        }

        match self.mode {
            RtMode::Init => self.run_init(&fb),
            RtMode::Disabled => {}
            RtMode::Holding | RtMode::Tracking | RtMode::Stopping | RtMode::Fault => {
                if self.mode != RtMode::Fault {
                    self.check_feedback(&fb);
                }
                match self.mode {
                    RtMode::Holding => self.run_holding(),
                    RtMode::Tracking => self.run_tracking(),
                    RtMode::Stopping => self.run_stopping(),
                    _ => self.run_fault(),
                }
            }
        }

        let written = match self.mode {
            RtMode::Disabled => false,
            _ => self.drives.write(&self.q_cmd, self.cycle).is_ok(),
        };
        for (j, f) in fb.iter().enumerate() {
            self.q_meas_prev[j] = f.position;
            self.rx_prev[j] = f.answered_earliest;
        }
        self.have_prev = fb.iter().all(|f| f.last_rx_cycle.is_some());
        self.fill_state(&fb);
        CycleStatus {
            mode: self.mode,
            fault: self.fault,
            new_fault: self.faults_raised > faults_before,
            written,
            step_scale: self.step_scale,
        }
    }

    fn run_init(&mut self, fb: &[DriveFeedback; DRIVES]) {
        // Setpoints follow the measured positions, so that enabling causes no jump.
        for (j, f) in fb.iter().enumerate() {
            if f.last_rx_cycle.is_some() {
                self.q_cmd[j] = f.position;
            }
            self.dq_cmd[j] = 0.0;
        }
        match self.drives.enable_step(self.cycle) {
            EnableStatus::AllEnabled if fb.iter().all(|f| f.last_rx_cycle.is_some()) => {
                let q = clik_vec(&self.q_cmd);
                let hands = self.clik.hands(&q);
                let grasp = Grasp::capture(&hands, self.clik.settings().grip_separation);
                self.clik.set_grasp(grasp);
                self.reference = PinReference::hold(self.clik.pin_pose(&hands));
                self.have_prev = false;
                self.set_mode(RtMode::Holding);
            }
            EnableStatus::Failed { joint } => {
                let emcy = fb.get(joint).and_then(|f| f.emcy).unwrap_or(0);
                self.raise(FaultCode::DriveFault, joint as u32, u32::from(emcy));
            }
            _ => {
                if self.cycle - self.mode_since > self.settings.enable_timeout_cycles {
                    let missing = fb.iter().position(|f| f.last_rx_cycle.is_none());
                    match missing {
                        Some(j) => self.raise(FaultCode::FeedbackTimeout, j as u32, 0),
                        None => self.raise(FaultCode::DriveFault, u32::MAX, 0),
                    }
                }
            }
        }
    }

    fn run_holding(&mut self) {
        // A path starts from rest, and its first sample is tracked in this very cycle.
        let path_ready =
            self.tracking_allowed && self.ring.active && self.ring.len > 0 && !self.ring.finished();
        if path_ready && self.arms_still() {
            self.clik.reset();
            self.stale_cycles = 0;
            self.log(
                LogEvent::PathStarted,
                u32::MAX,
                self.ring.path_id as f64,
                self.ring.path_len as f64,
            );
            self.set_mode(RtMode::Tracking);
            self.run_tracking();
            return;
        }
        if !self.arms_still() {
            self.brake_arms(self.clik.settings().bounds.acceleration.min());
        }
        self.point_neck();
    }

    fn arms_still(&self) -> bool {
        self.dq_cmd[..16].iter().all(|v| *v == 0.0)
    }

    fn run_tracking(&mut self) {
        match self.ring.pop() {
            Some((sample, phase)) => {
                self.stale_cycles = 0;
                self.phase = phase;
                match PinReference::from_sample(&sample) {
                    Ok(r) => self.reference = r,
                    Err(_) => {
                        self.raise(FaultCode::NanReference, u32::MAX, 0);
                        self.run_stopping();
                        return;
                    }
                }
            }
            None => {
                if self.ring.finished() {
                    // The ring keeps the finished path's id and index for RobotState, so the
                    // planner sees it complete; the next path replaces it.
                    self.log(LogEvent::PathDone, u32::MAX, self.ring.path_id as f64, 0.0);
                    self.reference.linear_velocity = nalgebra::Vector3::zeros();
                    self.reference.angular_velocity = nalgebra::Vector3::zeros();
                    self.phase = PathPhase::Hold.code();
                    self.set_mode(RtMode::Holding);
                    self.run_holding();
                    return;
                }
                // Dry ring: hold the last reference, then stop.
                self.stale_cycles += 1;
                self.reference.linear_velocity = nalgebra::Vector3::zeros();
                self.reference.angular_velocity = nalgebra::Vector3::zeros();
                if self.stale_cycles > self.settings.tool_path_stale_cycles {
                    self.raise(FaultCode::StaleToolPath, u32::MAX, self.stale_cycles as u32);
                    self.run_stopping();
                    return;
                }
            }
        }
        let q = clik_vec(&self.q_cmd);
        let dq_prev = clik_vec(&self.dq_cmd);
        match self.clik.step(&q, &dq_prev, &self.reference) {
            Ok(step) => {
                for i in 0..16 {
                    self.dq_cmd[i] = step.dq[i];
                    self.q_cmd[i] += step.dq[i] * self.settings.dt;
                }
                self.step_scale = step.limiting.factor();
                if self.step_scale < 0.5 {
                    let l = step.limiting;
                    self.log(
                        LogEvent::Scaled,
                        u32::MAX,
                        l.velocity_scale,
                        l.acceleration_scale,
                    );
                }
                self.point_neck();
            }
            Err(e) => {
                let code = match e {
                    ClikError::NanReference | ClikError::NanState => FaultCode::NanReference,
                    ClikError::UnreachableReference => FaultCode::UnreachableReference,
                };
                self.raise(code, u32::MAX, 0);
                self.run_stopping();
            }
        }
    }

    fn point_neck(&mut self) {
        let torso = Vector2::new(self.q_cmd[0], self.q_cmd[1]);
        let torso_v = Vector2::new(self.dq_cmd[0], self.dq_cmd[1]);
        let neck = Vector2::new(self.q_cmd[16], self.q_cmd[17]);
        let neck_v = Vector2::new(self.dq_cmd[16], self.dq_cmd[17]);
        let step = self.neck.step(&torso, &torso_v, &neck, &neck_v);
        for k in 0..2 {
            self.dq_cmd[16 + k] = step.dq[k];
            self.q_cmd[16 + k] += step.dq[k] * self.settings.dt;
        }
    }

    /// One period of braking of the 16 arm and torso joints at `deceleration` (the fastest
    /// joint), along their current velocity. Returns the factor applied to the velocity.
    fn brake_arms(&mut self, deceleration: f64) -> f64 {
        let b = &self.clik.settings().bounds;
        let q = clik_vec(&self.q_cmd);
        let dq = clik_vec(&self.dq_cmd);
        let next = braking_step(b, &q, &dq, deceleration, self.settings.dt);
        let fastest = dq.amax();
        for i in 0..16 {
            self.dq_cmd[i] = next[i];
            self.q_cmd[i] += next[i] * self.settings.dt;
        }
        if fastest > 0.0 {
            next.amax() / fastest
        } else {
            0.0
        }
    }

    /// One period of braking of all 18 joints: the arms at `deceleration`, the neck by the same
    /// factor so that both stop at the same instant (or at `deceleration` once the arms stand).
    fn brake(&mut self, deceleration: f64) {
        let arms_moving = !self.arms_still();
        let ratio = self.brake_arms(deceleration);
        for k in 16..18 {
            let v = self.dq_cmd[k];
            let slowed = if arms_moving {
                v * ratio
            } else {
                let dv = deceleration * self.settings.dt;
                if v.abs() <= dv {
                    0.0
                } else {
                    v - dv * v.signum()
                }
            };
            self.dq_cmd[k] = slowed;
            self.q_cmd[k] += slowed * self.settings.dt;
        }
    }

    fn run_stopping(&mut self) {
        self.brake(self.settings.stop_deceleration);
        if self.is_still() {
            match self.stop_target {
                StopTarget::Fault => self.set_mode(RtMode::Fault),
                StopTarget::Holding => {
                    let hands = self.clik.hands(&clik_vec(&self.q_cmd));
                    self.reference = PinReference::hold(self.clik.pin_pose(&hands));
                    self.set_mode(RtMode::Holding)
                }
                StopTarget::Disabled => {
                    self.drives.disable(self.cycle);
                    self.set_mode(RtMode::Disabled);
                }
            }
        }
    }

    fn run_fault(&mut self) {
        // Stand still where the stop ended; the drives keep holding the setpoints.
        self.dq_cmd = [0.0; DRIVES];
    }

    fn fill_state(&mut self, fb: &[DriveFeedback; DRIVES]) {
        let q_meas: [f64; DRIVES] = core::array::from_fn(|j| fb[j].position);
        let hands = self.clik.hands(&clik_vec(&q_meas));
        let pin = self.clik.pin_pose(&hands);
        let r = &self.reference.pose;
        let grasp = self.clik.grasp();
        let axis = r.rotation * nalgebra::Vector3::x();
        let rel = hands.right.translation.vector - hands.left.translation.vector;
        let s = &mut self.state;
        s.version = SCHEMA_VERSION;
        s.mode = self.mode.code();
        s.cycle = self.cycle;
        s.q = q_meas;
        s.dq = core::array::from_fn(|j| fb[j].velocity);
        s.q_cmd = self.q_cmd;
        s.pin_measured = pose_of(&pin);
        s.pin_reference = pose_of(r);
        s.pin_position_error = (r.translation.vector - pin.translation.vector).norm();
        // The pin is symmetric: the error is to the nearer of the two equivalent references.
        let ang = r.rotation.angle_to(&pin.rotation);
        let flipped = r.rotation
            * nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Vector3::z_axis(),
                core::f64::consts::PI,
            );
        s.pin_orientation_error = ang.min(flipped.angle_to(&pin.rotation));
        let axis = if axis.dot(&rel) < 0.0 { -axis } else { axis };
        s.hands_relative_error = (rel - axis * grasp.separation).norm();
        s.path_id = if self.ring.active {
            self.ring.path_id
        } else {
            0
        };
        s.tool_path_index = self.ring.next_out;
        s.tool_path_buffered = self.ring.len as u32;
        s.phase = self.phase;
        s.fault = self.fault.code();
        s.fault_index = self.fault_index;
        // A drive whose TPDO did not come this cycle still holds the last one: its age is the
        // cycles since the SYNC it answered, so it grows by the cycles since it came on top of
        // how late it already was then. Counted from the earliest SYNC it can answer, which the
        // drive set keeps exact through a backlog the 3-bit echo alone reads 8 SYNCs too fresh.
        let cycle = self.cycle;
        s.feedback_lag = fb
            .iter()
            .map(|f| {
                let age = cycle.saturating_sub(f.answered_earliest.unwrap_or(0));
                u32::try_from(age).unwrap_or(u32::MAX)
            })
            .max()
            .unwrap_or(0);
    }
}

fn empty_state() -> RobotState {
    RobotState {
        version: SCHEMA_VERSION,
        mode: RtMode::Init.code(),
        cycle: 0,
        timestamp_ns: 0,
        q: [0.0; DRIVES],
        dq: [0.0; DRIVES],
        q_cmd: [0.0; DRIVES],
        pin_measured: Pose::IDENTITY,
        pin_reference: Pose::IDENTITY,
        pin_position_error: 0.0,
        pin_orientation_error: 0.0,
        hands_relative_error: 0.0,
        path_id: 0,
        tool_path_index: 0,
        tool_path_buffered: 0,
        phase: PathPhase::Hold.code(),
        fault: FaultCode::None.code(),
        fault_index: u32::MAX,
        feedback_lag: 0,
    }
}

/// A joint distance in micro-radians for a fault's detail, saturating (it only informs).
fn micro_rad(rad: f64) -> u32 {
    (rad * 1e6).clamp(0.0, 999_999_999.0) as u32
}
