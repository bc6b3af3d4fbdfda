//! Payloads and service names of every iceoryx2 service between the RoDyMan processes.
//!
//! This crate is the only place where the wire types live (DESIGN.md section 1):
//!
//! ```text
//! camera --RgbdFrame--> perception --DoughState--> planner --ToolPath--> rt_control --RobotState-->
//! ```
//!
//! Every payload is `#[repr(C)]`, [`ZeroCopySend`], of fixed size (no heap, no pointers), carries
//! [`SCHEMA_VERSION`] in its `version` field and has a stable iceoryx2 type name, so that a process
//! built from another commit either matches exactly or is refused at service open time. Sizes are
//! checked at compile time at the bottom of this file; the table is in `ipc_schema/README.md`.
//!
//! Processes open nodes, services and ports only through [`ports`], which fixes each service's
//! settings per payload type and cleans up after crashed processes.
//!
//! Times are `CLOCK_MONOTONIC` nanoseconds (the same clock `rt_control` schedules on), so that
//! latencies can be computed across processes on one machine.

use iceoryx2::prelude::*;

pub mod frame;
pub mod ports;

/// Bumped whenever any payload's layout or meaning changes.
pub const SCHEMA_VERSION: u32 = 3;

/// Service names. One constant per arrow of DESIGN.md section 1.
pub mod service {
    /// Simulated or real RGB-D frames: camera (or dough plant) -> perception.
    pub const RGBD_FRAME: &str = "rodyman/camera/rgbd_frame";
    /// Dough state C_Y with quality and status: perception -> planner.
    pub const DOUGH_STATE: &str = "rodyman/perception/dough_state";
    /// Rolling-pin reference samples: planner -> rt_control.
    pub const TOOL_PATH: &str = "rodyman/planner/tool_path";
    /// Plan progress (action i of n, cost, IoU, replans): planner -> demo supervisor, report.
    pub const PLAN_STATUS: &str = "rodyman/planner/plan_status";
    /// Joint and pin state every cycle: rt_control -> planner, plant, logs.
    pub const ROBOT_STATE: &str = "rodyman/rt/robot_state";
    /// Loop statistics at 10 Hz: rt_control -> logs, report.
    pub const RT_STATS: &str = "rodyman/rt/rt_stats";
    /// Fault reports: rt_control -> everyone.
    pub const FAULT: &str = "rodyman/rt/fault";
    /// E-stop requests: anyone -> rt_control (answered within one cycle).
    pub const ESTOP: &str = "rodyman/safety/estop";
    /// Operator commands to rt_control (enable, hold, disable).
    pub const RT_COMMAND: &str = "rodyman/rt/command";
    /// Prefix of the shared-memory CAN stand-in bus: `rodyman/canbus/<bus name>`.
    pub const CAN_BUS_PREFIX: &str = "rodyman/canbus/";
}

/// Largest camera image carried by [`RgbdFrame`] (the head camera at 1280 x 960).
pub const MAX_IMAGE_WIDTH: usize = 1280;
/// See [`MAX_IMAGE_WIDTH`].
pub const MAX_IMAGE_HEIGHT: usize = 960;
/// Pixels of the largest image.
pub const MAX_IMAGE_PIXELS: usize = MAX_IMAGE_WIDTH * MAX_IMAGE_HEIGHT;
/// Most radii a [`DoughState`] carries (DESIGN.md default is 36).
pub const MAX_RADII: usize = 72;
/// Joints of the bimanual CLIK (torso 2 + left arm 7 + right arm 7).
pub const CLIK_JOINTS: usize = 16;
/// Joints reported in [`RobotState`]: the CLIK joints then the 2 neck joints.
pub const ROBOT_JOINTS: usize = 18;
/// Rolling-pin samples in one [`ToolPath`] chunk (at 1 kHz, 0.25 s).
pub const TOOL_PATH_CHUNK: usize = 250;

/// Position + unit quaternion (x, y, z, w) of a frame, metres, in the robot base frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::Pose")]
#[repr(C)]
pub struct Pose {
    /// Position in metres.
    pub position: [f64; 3],
    /// Unit quaternion, scalar last.
    pub orientation_xyzw: [f64; 4],
}

impl Pose {
    /// The identity pose.
    pub const IDENTITY: Pose = Pose {
        position: [0.0; 3],
        orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
    };
}

/// One RGB-D frame from the head camera (or the simulated camera of the dough plant).
///
/// About 6.1 MB: always loaned in shared memory (`loan_uninit`) and written in place, never built
/// on a stack.
#[derive(Debug, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::RgbdFrame")]
#[repr(C)]
pub struct RgbdFrame {
    /// [`SCHEMA_VERSION`].
    pub version: u32,
    /// Image width in pixels (<= [`MAX_IMAGE_WIDTH`]).
    pub width: u32,
    /// Image height in pixels (<= [`MAX_IMAGE_HEIGHT`]).
    pub height: u32,
    /// 1 when `depth_mm` is valid.
    pub has_depth: u32,
    /// Frame counter of the camera.
    pub seq: u64,
    /// Exposure time, CLOCK_MONOTONIC ns.
    pub timestamp_ns: u64,
    /// Pinhole intrinsics fx, fy, cx, cy in pixels.
    pub intrinsics: [f64; 4],
    /// Row-major 8-bit RGB, `width * height * 3` bytes used.
    pub rgb: [u8; MAX_IMAGE_PIXELS * 3],
    /// Depth along the optical axis in millimetres, 0 = no reading; `width * height` used.
    pub depth_mm: [u16; MAX_IMAGE_PIXELS],
}

/// Why perception did or did not produce a state. Published with every [`DoughState`], so that the
/// planner waits instead of acting on a guess.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum PerceptionStatus {
    /// A valid state.
    Ok = 0,
    /// No plate marker found.
    NoPlate = 1,
    /// Fewer than three markers found.
    TooFewMarkers = 2,
    /// No dough-coloured blob on the plate.
    NoDough = 3,
    /// More than one plausible dough blob.
    SeveralBlobs = 4,
    /// The dough touches the plate edge: its shape is not fully seen.
    TouchesEdge = 5,
    /// Too many saturated pixels to trust the colours.
    Overexposed = 6,
    /// The frame could not be read or had an unusable format.
    BadFrame = 7,
}

/// The dough state C_Y of eq. 9.2 in the plate frame D, with perception quality.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::DoughState")]
#[repr(C)]
pub struct DoughState {
    /// [`SCHEMA_VERSION`].
    pub version: u32,
    /// [`PerceptionStatus`] code; the state is valid only when `Ok`.
    pub status: u32,
    /// Counter of published states.
    pub seq: u64,
    /// Timestamp of the camera frame this state was computed from (CLOCK_MONOTONIC ns).
    pub frame_timestamp_ns: u64,
    /// When perception finished (CLOCK_MONOTONIC ns).
    pub timestamp_ns: u64,
    /// Number of radii used in `radii` (DESIGN.md default 36).
    pub n_radii: u32,
    /// Plate markers used for the homography.
    pub markers_used: u32,
    /// Radii in metres at angles theta - k 2 pi / N, longest first (eq. 9.1).
    pub radii: [f64; MAX_RADII],
    /// Area centroid (cx, cy) in D, metres.
    pub center: [f64; 2],
    /// Angle of the longest ray from +x of D, radians in (-pi, pi].
    pub theta: f64,
    /// Thickness h in metres.
    pub thickness: f64,
    /// Dough area in m^2.
    pub area: f64,
    /// Marker corner reprojection error, pixels RMS.
    pub reprojection_error_px: f64,
    /// Dough mask area in top-view pixels.
    pub mask_area_px: f64,
    /// Area of the blob over the area of its convex hull.
    pub convexity: f64,
    /// Area of the other, smaller blobs on the plate (fragments of the dough: a torn strip, a
    /// dropped piece), m^2; not part of `area` or the radii.
    pub fragment_area: f64,
    /// How many such fragments.
    pub fragments: u64,
}

/// The shape of a [`DoughState`]: what a dough looks like in D, whoever describes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeenShape<'a> {
    /// Centroid in D, metres.
    pub center: [f64; 2],
    /// Angle of the longest ray, rad.
    pub theta: f64,
    /// The radii, longest first (at most [`MAX_RADII`]).
    pub radii: &'a [f64],
    /// Thickness, metres.
    pub thickness: f64,
    /// Area, m^2.
    pub area: f64,
}

impl DoughState {
    /// A valid state of `shape` from the frame taken at `frame_ns`, as perception publishes a
    /// dough seen cleanly (four markers, no reprojection error, convex, no fragment), stamped
    /// now: what stand-ins for perception (the planner's tests, the tests crate's worlds) send.
    /// Radii beyond [`MAX_RADII`] are cut.
    pub fn seen(shape: SeenShape<'_>, frame_ns: u64, seq: u64) -> DoughState {
        let n = shape.radii.len().min(MAX_RADII);
        let mut radii = [0.0; MAX_RADII];
        radii[..n].copy_from_slice(&shape.radii[..n]);
        DoughState {
            version: SCHEMA_VERSION,
            status: PerceptionStatus::Ok.code(),
            seq,
            frame_timestamp_ns: frame_ns,
            timestamp_ns: monotonic_ns(),
            n_radii: n as u32,
            markers_used: 4,
            radii,
            center: shape.center,
            theta: shape.theta,
            thickness: shape.thickness,
            area: shape.area,
            reprojection_error_px: 0.0,
            mask_area_px: 0.0,
            convexity: 1.0,
            fragment_area: 0.0,
            fragments: 0,
        }
    }
}

/// One 1 kHz reference sample of the rolling pin.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::PinSample")]
#[repr(C)]
pub struct PinSample {
    /// Absolute pose of the pin (midpoint of the two holding points) in the robot base frame.
    pub pose: Pose,
    /// Linear velocity of the midpoint, m/s, base axes.
    pub linear_velocity: [f64; 3],
    /// Angular velocity, rad/s, base axes.
    pub angular_velocity: [f64; 3],
}

/// What a ToolPath segment is doing, for logs, plots and the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum PathPhase {
    /// Connecting action (Fig. 9.9 red).
    Connecting = 0,
    /// Primitive action: the pin on the dough at constant height (Fig. 9.9 yellow).
    Primitive = 1,
    /// Holding still (at the ready pose).
    Hold = 2,
}

/// A chunk of consecutive rolling-pin samples at 1 kHz, streamed ahead by the planner.
///
/// `first_index` numbers samples since the start of the path `path_id`; rt_control appends chunks
/// into a fixed ring and reports in [`RobotState::tool_path_index`] how far it has consumed, so the
/// planner can keep a bounded look-ahead. A gap or a dry buffer is a stale ToolPath (DESIGN.md 3).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::ToolPath")]
#[repr(C)]
pub struct ToolPath {
    /// [`SCHEMA_VERSION`].
    pub version: u32,
    /// Samples used in `samples`.
    pub n_samples: u32,
    /// Identifies one planned path (one action with its connecting moves).
    pub path_id: u64,
    /// Index of `samples[0]` within the path.
    pub first_index: u64,
    /// Total samples of the path, so rt_control knows when it ends.
    pub path_len: u64,
    /// Index of the action in the plan.
    pub action_index: u32,
    /// Phase of each sample.
    pub phase: [u32; TOOL_PATH_CHUNK],
    /// The samples.
    pub samples: [PinSample; TOOL_PATH_CHUNK],
    /// When the planner published (CLOCK_MONOTONIC ns).
    pub timestamp_ns: u64,
}

/// Mode of the rt_control state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum RtMode {
    /// Bringing the drives up through the CiA 402 state machine.
    Init = 0,
    /// Drives enabled, holding the current posture.
    Holding = 1,
    /// Tracking ToolPath samples.
    Tracking = 2,
    /// Controlled stop in progress.
    Stopping = 3,
    /// Stopped after a fault; needs a reset command.
    Fault = 4,
    /// Drives disabled.
    Disabled = 5,
}

/// Fault codes shared by [`RobotState`] and [`FaultReport`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum FaultCode {
    /// No fault.
    None = 0,
    /// ToolPath ran dry or had a gap.
    StaleToolPath = 1,
    /// A drive's feedback missing for the configured number of cycles.
    FeedbackTimeout = 2,
    /// A drive reported a fault (statusword) or an EMCY.
    DriveFault = 3,
    /// A joint position limit would be exceeded.
    JointPositionLimit = 4,
    /// A joint velocity limit would be exceeded.
    JointVelocityLimit = 5,
    /// NaN or infinite reference.
    NanReference = 6,
    /// Reference outside the reachable workspace.
    UnreachableReference = 7,
    /// E-stop message received.
    EStop = 8,
    /// Too many consecutive deadline overruns.
    Overrun = 9,
    /// Drive position jumped beyond what its velocity allows.
    PositionJump = 10,
}

/// Joint and pin state, published by rt_control every cycle.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::RobotState")]
#[repr(C)]
pub struct RobotState {
    /// [`SCHEMA_VERSION`].
    pub version: u32,
    /// Current mode.
    pub mode: u32,
    /// Cycle counter since start.
    pub cycle: u64,
    /// Start of the cycle (CLOCK_MONOTONIC ns).
    pub timestamp_ns: u64,
    /// Measured joint positions (rad or m): torso 2, left arm 7, right arm 7, neck 2.
    pub q: [f64; ROBOT_JOINTS],
    /// Measured joint velocities.
    pub dq: [f64; ROBOT_JOINTS],
    /// Commanded joint positions sent to the drives this cycle.
    pub q_cmd: [f64; ROBOT_JOINTS],
    /// Pin pose from the measured joints through forward kinematics.
    pub pin_measured: Pose,
    /// Pin pose reference of this cycle.
    pub pin_reference: Pose,
    /// Position error of the pin, metres.
    pub pin_position_error: f64,
    /// Orientation error of the pin, radians.
    pub pin_orientation_error: f64,
    /// Error of the relative hand pose against the grasp, metres.
    pub hands_relative_error: f64,
    /// Path being tracked (0 = none).
    pub path_id: u64,
    /// Next sample index of `path_id` rt_control will consume.
    pub tool_path_index: u64,
    /// Samples buffered ahead.
    pub tool_path_buffered: u32,
    /// Phase of the sample tracked this cycle.
    pub phase: u32,
    /// Active fault, [`FaultCode::None`] when healthy.
    pub fault: u32,
    /// Drive or joint index the fault refers to (u32::MAX when none).
    pub fault_index: u32,
    /// Age of the oldest drive feedback of this cycle, in SYNCs (0: every drive answered the
    /// last SYNC). `q`, `pin_measured` and the errors are from feedback this old: on a bus whose
    /// answers come late (a loaded VM) a large error can be the age of the measurement, not of
    /// the motion.
    pub feedback_lag: u32,
}

impl RobotState {
    /// A healthy rt_control in `mode` with the robot still and the pin at `pin`, reporting
    /// path `path_id` (0: none) at sample `index`, stamped now: what stand-ins for rt_control
    /// (the planner's tests, the tests crate's worlds) start from.
    pub fn still_at(mode: RtMode, pin: [f64; 3], path_id: u64, index: u64) -> RobotState {
        let pose = Pose {
            position: pin,
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        RobotState {
            version: SCHEMA_VERSION,
            mode: mode.code(),
            cycle: 0,
            timestamp_ns: monotonic_ns(),
            q: [0.0; ROBOT_JOINTS],
            dq: [0.0; ROBOT_JOINTS],
            q_cmd: [0.0; ROBOT_JOINTS],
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
}

/// Percentiles over a statistics window, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::Percentiles")]
#[repr(C)]
pub struct Percentiles {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Worst case.
    pub max_us: f64,
}

/// Loop statistics, published at 10 Hz by rt_control.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::RtStats")]
#[repr(C)]
pub struct RtStats {
    /// [`SCHEMA_VERSION`].
    pub version: u32,
    /// 1 when running SCHED_FIFO.
    pub realtime: u32,
    /// When the window closed (CLOCK_MONOTONIC ns).
    pub timestamp_ns: u64,
    /// Cycles since start.
    pub cycles: u64,
    /// Wake-up lateness against the absolute schedule over the window.
    pub wakeup_jitter: Percentiles,
    /// Compute time of one cycle over the window.
    pub compute: Percentiles,
    /// Overruns since start.
    pub overruns: u64,
    /// Largest run of consecutive overruns since start.
    pub max_consecutive_overruns: u64,
    /// Faults raised since start.
    pub faults: u64,
    /// Log records dropped because the ring was full.
    pub log_dropped: u64,
}

/// [`FaultReport::detail`] of a DriveFault whose drive left Operation Enabled without reporting a
/// fault (its own quick stop, safe torque off): above every 16-bit EMCY code.
pub const DRIVE_LEFT_OPERATION_ENABLED: u32 = 0x1_0000;

/// A fault raised by rt_control.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::FaultReport")]
#[repr(C)]
pub struct FaultReport {
    /// [`SCHEMA_VERSION`].
    pub version: u32,
    /// What happened.
    pub code: u32,
    /// Drive or joint index (u32::MAX when none).
    pub index: u32,
    /// Drive-specific detail: for DriveFault the EMCY error code (0 when the statusword said
    /// Fault without one) or [`DRIVE_LEFT_OPERATION_ENABLED`].
    pub detail: u32,
    /// When (CLOCK_MONOTONIC ns).
    pub timestamp_ns: u64,
    /// Cycle in which it was detected.
    pub cycle: u64,
}

/// An e-stop request. Any process may publish one; rt_control stops within one cycle.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::EStop")]
#[repr(C)]
pub struct EStop {
    /// [`SCHEMA_VERSION`].
    pub version: u32,
    /// Free code of the requester.
    pub reason: u32,
    /// Process id of the requester.
    pub source_pid: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// When (CLOCK_MONOTONIC ns).
    pub timestamp_ns: u64,
}

/// Operator command to rt_control.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum RtCommandKind {
    /// Enable the drives and hold the current posture.
    EnableHold = 0,
    /// Accept ToolPath samples.
    Track = 1,
    /// Hold where you are.
    Hold = 2,
    /// Controlled stop, then disable the drives.
    Disable = 3,
    /// Clear a fault (only accepted while stopped).
    ResetFault = 4,
}

/// Operator command message.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::RtCommand")]
#[repr(C)]
pub struct RtCommand {
    /// [`SCHEMA_VERSION`].
    pub version: u32,
    /// What to do.
    pub kind: u32,
    /// When (CLOCK_MONOTONIC ns).
    pub timestamp_ns: u64,
}

/// State of the planner's loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum PlanPhase {
    /// Waiting for a fresh DoughState.
    WaitingObservation = 0,
    /// Planning.
    Planning = 1,
    /// Streaming a ToolPath for an action.
    Executing = 2,
    /// Target reached.
    Done = 3,
    /// Gave up (infeasible target, action budget spent, fault).
    Failed = 4,
}

/// Planner progress.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::PlanStatus")]
#[repr(C)]
pub struct PlanStatus {
    /// [`SCHEMA_VERSION`].
    pub version: u32,
    /// Phase.
    pub phase: u32,
    /// Actions executed so far.
    pub actions_done: u32,
    /// Actions in the current plan (done + remaining).
    pub actions_planned: u32,
    /// Replans so far.
    pub replans: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Cost (eq. 9.6) of the last observation.
    pub cost: f64,
    /// IoU of the last observation with the target.
    pub iou: f64,
    /// Height delta of the current action, metres.
    pub action_height: f64,
    /// Angle phi of the current action, radians in D.
    pub action_angle: f64,
    /// Predicted cost after the current action.
    pub predicted_cost: f64,
    /// When (CLOCK_MONOTONIC ns).
    pub timestamp_ns: u64,
}

/// Largest CAN payload (CAN FD).
pub const CAN_MAX_DATA: usize = 64;

/// One CAN frame on the shared-memory stand-in bus (for kernels without CAN; DESIGN.md 5).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[type_name("rodyman::CanFrameMsg")]
#[repr(C)]
pub struct CanFrameMsg {
    /// Id of the sending endpoint, so an endpoint can skip its own frames.
    pub sender: u32,
    /// 11-bit (or 29-bit with `extended`) identifier.
    pub id: u32,
    /// 1 for a 29-bit identifier.
    pub extended: u8,
    /// 1 for a CAN FD frame.
    pub fd: u8,
    /// Bytes used in `data`.
    pub len: u8,
    /// Padding, zero.
    pub reserved: u8,
    /// Payload.
    pub data: [u8; CAN_MAX_DATA],
    /// When sent (CLOCK_MONOTONIC ns).
    pub timestamp_ns: u64,
}

/// A wire code that names no variant of the enum it should encode (a peer built from another
/// schema, or corrupted memory). Receivers treat the message as invalid instead of guessing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownCode {
    /// Enum the code was meant for.
    pub kind: &'static str,
    /// The code received.
    pub code: u32,
}

impl core::fmt::Display for UnknownCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "unknown {} code {}", self.kind, self.code)
    }
}

impl std::error::Error for UnknownCode {}

/// Enums travel as `u32` codes inside the payloads: a Rust enum read from shared memory with an
/// out-of-range discriminant would be undefined behaviour, a `u32` is always valid.
macro_rules! wire_enum {
    ($($t:ident { $($v:ident),+ $(,)? })+) => {$(
        impl $t {
            /// Every variant, in code order.
            pub const ALL: &'static [$t] = &[$($t::$v),+];
            /// The wire code.
            pub const fn code(self) -> u32 {
                self as u32
            }
        }
        impl TryFrom<u32> for $t {
            type Error = UnknownCode;
            fn try_from(code: u32) -> Result<Self, UnknownCode> {
                $(if code == $t::$v as u32 {
                    return Ok($t::$v);
                })+
                Err(UnknownCode { kind: stringify!($t), code })
            }
        }
    )+};
}

wire_enum! {
    PerceptionStatus { Ok, NoPlate, TooFewMarkers, NoDough, SeveralBlobs, TouchesEdge, Overexposed, BadFrame }
    PathPhase { Connecting, Primitive, Hold }
    RtMode { Init, Holding, Tracking, Stopping, Fault, Disabled }
    FaultCode { None, StaleToolPath, FeedbackTimeout, DriveFault, JointPositionLimit, JointVelocityLimit,
        NanReference, UnreachableReference, EStop, Overrun, PositionJump }
    RtCommandKind { EnableHold, Track, Hold, Disable, ResetFault }
    PlanPhase { WaitingObservation, Planning, Executing, Done, Failed }
}

/// Reads CLOCK_MONOTONIC in nanoseconds: the time base of every timestamp above.
pub fn monotonic_ns() -> u64 {
    // std's `Instant` reads the same clock but hides the value; timestamps must be comparable
    // across processes, so read the raw clock (ipc_schema stays free of a libc dependency).
    let mut ts = Timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC (1) always exists on Linux.
    unsafe { clock_gettime(1, &mut ts) };
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

#[repr(C)]
struct Timespec {
    tv_sec: i64,
    tv_nsec: i64,
}

extern "C" {
    fn clock_gettime(clock_id: i32, tp: *mut Timespec) -> i32;
}

// Compile-time size contract: a change here is a schema change (bump SCHEMA_VERSION and update
// ipc_schema/README.md).
const _: () = {
    assert!(core::mem::size_of::<Pose>() == 56);
    assert!(core::mem::size_of::<PinSample>() == 104);
    assert!(core::mem::size_of::<RgbdFrame>() == 64 + MAX_IMAGE_PIXELS * 5);
    assert!(core::mem::size_of::<DoughState>() == 40 + MAX_RADII * 8 + 80);
    assert!(core::mem::size_of::<CanFrameMsg>() == 88);
    assert!(core::mem::size_of::<Percentiles>() == 24);
    assert!(core::mem::size_of::<ToolPath>() == 27_048);
    assert!(core::mem::size_of::<PlanStatus>() == 72);
    assert!(core::mem::size_of::<RobotState>() == 632);
    assert!(core::mem::size_of::<RtStats>() == 104);
    assert!(core::mem::size_of::<FaultReport>() == 32);
    assert!(core::mem::size_of::<EStop>() == 24);
    assert!(core::mem::size_of::<RtCommand>() == 16);
};

#[cfg(test)]
mod wire_code_tests {
    use super::*;

    /// Codes `0..n` name the variants in order; `n`, `n + 1` and `u32::MAX` are refused with the
    /// enum's name and the code, for every wire enum.
    fn codes_beyond_the_last_variant_are_refused<T>(kind: &'static str, all: &[T])
    where
        T: TryFrom<u32, Error = UnknownCode> + PartialEq + core::fmt::Debug + Copy,
    {
        for (i, v) in all.iter().enumerate() {
            assert_eq!(T::try_from(i as u32), Ok(*v), "{kind} code {i}");
        }
        let n = all.len() as u32;
        for code in [n, n + 1, u32::MAX] {
            let e = T::try_from(code).unwrap_err();
            assert_eq!(e, UnknownCode { kind, code });
            let text = e.to_string();
            assert!(
                text.contains(kind) && text.contains(&code.to_string()),
                "{text}"
            );
        }
    }

    #[test]
    fn an_unknown_wire_code_is_refused_naming_its_enum_and_code() {
        codes_beyond_the_last_variant_are_refused("PerceptionStatus", PerceptionStatus::ALL);
        codes_beyond_the_last_variant_are_refused("PathPhase", PathPhase::ALL);
        codes_beyond_the_last_variant_are_refused("RtMode", RtMode::ALL);
        codes_beyond_the_last_variant_are_refused("FaultCode", FaultCode::ALL);
        codes_beyond_the_last_variant_are_refused("RtCommandKind", RtCommandKind::ALL);
        codes_beyond_the_last_variant_are_refused("PlanPhase", PlanPhase::ALL);
    }
}
