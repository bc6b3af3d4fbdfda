//! The controller's view of the drives: one trait with the lifecycle of ros2_control's hardware
//! interface (enable, read, write, stop, disable), so that the 1 kHz controller runs the same
//! against the CANopen [`crate::can::DriveSet`] (SocketCAN, shared-memory or in-memory buses) and
//! against [`SimulatedDrives`], an ideal-drive test double for the controller's own unit tests.
//!
//! Every method is real-time safe in every implementation: no allocation, no blocking.

/// Drives of the robot: the 16 CLIK joints then the 2 neck joints (`hw_config::model::JOINT_NAMES`).
pub const DRIVES: usize = 18;

/// What the controller needs to know of one drive after a poll.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveFeedback {
    /// Joint position, rad (or m).
    pub position: f64,
    /// Joint velocity, rad/s.
    pub velocity: f64,
    /// Cycle of the last feedback frame, `None` before the first one.
    pub last_rx_cycle: Option<u64>,
    /// The drive reports a fault (statusword Fault / Fault reaction active).
    pub fault: bool,
    /// Error code of the last EMCY received while the drive is in fault (`fault` true), `None`
    /// otherwise.
    pub emcy: Option<u16>,
    /// The drive is in Operation Enabled.
    pub enabled: bool,
    /// SYNCs between the one this feedback answered and the last one sent, when it was received
    /// (0: fresh then; it ages by the cycles since `last_rx_cycle`).
    pub sync_lag: u8,
    /// The earliest master cycle whose SYNC this frame can have answered, `None` before the
    /// first: on CAN the 3-bit SYNC echo reads a frame 8 or more SYNCs late as fresher than it
    /// is, and the drive set tracks this bound from frame to frame
    /// ([`crate::can::JointFeedback::answered_earliest`]); elsewhere it is `answered_cycle`.
    pub answered_earliest: Option<u64>,
}

impl DriveFeedback {
    /// The master cycle whose SYNC this frame answered: its arrival less its SYNC lag then (on
    /// CAN the latest it can have answered). The motion between two frames happened between the
    /// SYNCs they answer, whenever they arrive.
    pub fn answered_cycle(&self) -> Option<u64> {
        self.last_rx_cycle
            .map(|rx| rx.saturating_sub(u64::from(self.sync_lag)))
    }
}

/// Progress of bringing the drives up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnableStatus {
    /// Still walking the CiA 402 state machines.
    InProgress,
    /// Every drive is in Operation Enabled.
    AllEnabled,
    /// A drive could not be enabled.
    Failed {
        /// Joint index.
        joint: usize,
    },
}

/// A setpoint write that did not go out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("setpoint write to the drives failed (bus {bus})")]
pub struct WriteError {
    /// Index of the bus in the hardware map.
    pub bus: usize,
}

/// The drives as the controller drives them.
pub trait Drives {
    /// Starts the drives' communication (e.g. NMT start); called once before the first cycle.
    fn start(&mut self, cycle: u64);
    /// Reads every pending feedback frame without blocking.
    fn poll(&mut self, cycle: u64);
    /// Walks every drive one step toward Operation Enabled.
    fn enable_step(&mut self, cycle: u64) -> EnableStatus;
    /// Sends the position setpoints of this cycle (and the cycle's SYNC).
    fn write(&mut self, q_cmd: &[f64; DRIVES], cycle: u64) -> Result<(), WriteError>;
    /// Feedback of joint `joint` (< [`DRIVES`]).
    fn feedback(&self, joint: usize) -> DriveFeedback;
    /// Asks every drive for its quick stop.
    fn quick_stop(&mut self, cycle: u64);
    /// Disables every drive (Switch On Disabled).
    fn disable(&mut self, cycle: u64);
}

/// Ideal drives for the controller's unit tests: each follows its setpoint with a first-order
/// lag of `lag_cycles`, answers every cycle, and can be told to fail in the ways real drives do.
/// Not a CAN emulator (that is `crate::can::emulator`): no protocol, no bus.
#[derive(Debug, Clone)]
pub struct SimulatedDrives {
    position: [f64; DRIVES],
    velocity: [f64; DRIVES],
    target: [f64; DRIVES],
    enabled: bool,
    enable_after: u64,
    started_at: Option<u64>,
    last_rx: [Option<u64>; DRIVES],
    silent: [bool; DRIVES],
    fault: [bool; DRIVES],
    emcy: [Option<u16>; DRIVES],
    lag_cycles: f64,
    dt: f64,
    /// Cycles in which `write` was called.
    pub writes: u64,
    /// Whether `quick_stop` was called.
    pub quick_stopped: bool,
}

impl SimulatedDrives {
    /// Drives at `q0` that enable after `enable_cycles` calls of `enable_step`.
    pub fn new(q0: [f64; DRIVES], enable_cycles: u64, lag_cycles: f64, dt: f64) -> Self {
        SimulatedDrives {
            position: q0,
            velocity: [0.0; DRIVES],
            target: q0,
            enabled: false,
            enable_after: enable_cycles,
            started_at: None,
            last_rx: [None; DRIVES],
            silent: [false; DRIVES],
            fault: [false; DRIVES],
            emcy: [None; DRIVES],
            lag_cycles: lag_cycles.max(1.0),
            dt,
            writes: 0,
            quick_stopped: false,
        }
    }

    /// Joint `j` stops answering.
    pub fn go_silent(&mut self, j: usize) {
        self.silent[j] = true;
    }

    /// Joint `j` sends an EMCY with `code` and enters Fault.
    pub fn raise_emcy(&mut self, j: usize, code: u16) {
        self.emcy[j] = Some(code);
        self.fault[j] = true;
    }

    /// Joint `j`'s position reading jumps by `delta`.
    pub fn jump(&mut self, j: usize, delta: f64) {
        self.position[j] += delta;
    }

    /// Current true positions.
    pub fn positions(&self) -> [f64; DRIVES] {
        self.position
    }

    /// Last setpoints received.
    pub fn targets(&self) -> [f64; DRIVES] {
        self.target
    }
}

impl Drives for SimulatedDrives {
    fn start(&mut self, cycle: u64) {
        self.started_at = Some(cycle);
    }

    fn poll(&mut self, cycle: u64) {
        for j in 0..DRIVES {
            if self.enabled && !self.fault[j] {
                let next = self.position[j] + (self.target[j] - self.position[j]) / self.lag_cycles;
                self.velocity[j] = (next - self.position[j]) / self.dt;
                self.position[j] = next;
            } else {
                self.velocity[j] = 0.0;
            }
            if !self.silent[j] && self.started_at.is_some() {
                self.last_rx[j] = Some(cycle);
            }
        }
    }

    fn enable_step(&mut self, cycle: u64) -> EnableStatus {
        if let Some(j) = self.fault.iter().position(|f| *f) {
            return EnableStatus::Failed { joint: j };
        }
        match self.started_at {
            Some(s) if cycle >= s + self.enable_after => {
                self.enabled = true;
                EnableStatus::AllEnabled
            }
            _ => EnableStatus::InProgress,
        }
    }

    fn write(&mut self, q_cmd: &[f64; DRIVES], _cycle: u64) -> Result<(), WriteError> {
        if self.enabled {
            self.target = *q_cmd;
        }
        self.writes += 1;
        Ok(())
    }

    fn feedback(&self, joint: usize) -> DriveFeedback {
        let j = joint.min(DRIVES - 1);
        DriveFeedback {
            position: self.position[j],
            velocity: self.velocity[j],
            last_rx_cycle: self.last_rx[j],
            fault: self.fault[j],
            emcy: self.emcy[j],
            enabled: self.enabled && !self.fault[j],
            sync_lag: 0,
            answered_earliest: self.last_rx[j],
        }
    }

    fn quick_stop(&mut self, _cycle: u64) {
        self.quick_stopped = true;
    }

    fn disable(&mut self, _cycle: u64) {
        self.enabled = false;
    }
}

impl<T: crate::can::CanTransport> Drives for crate::can::DriveSet<T> {
    fn start(&mut self, cycle: u64) {
        // A failed NMT start shows up as missing feedback, which the controller handles.
        let _ = crate::can::DriveSet::start(self, cycle);
    }

    fn poll(&mut self, cycle: u64) {
        crate::can::DriveSet::poll(self, cycle);
    }

    fn enable_step(&mut self, cycle: u64) -> EnableStatus {
        match crate::can::DriveSet::enable_step(self, cycle) {
            crate::can::EnableProgress::InProgress => EnableStatus::InProgress,
            crate::can::EnableProgress::AllEnabled => EnableStatus::AllEnabled,
            crate::can::EnableProgress::Failed { joint } => EnableStatus::Failed { joint },
        }
    }

    fn write(&mut self, q_cmd: &[f64; DRIVES], cycle: u64) -> Result<(), WriteError> {
        crate::can::DriveSet::write(self, q_cmd, cycle).map_err(|e| match e {
            crate::can::DriveError::Transport { bus, .. } => WriteError { bus },
            _ => WriteError { bus: usize::MAX },
        })
    }

    fn feedback(&self, joint: usize) -> DriveFeedback {
        let f = &crate::can::DriveSet::feedback(self)[joint.min(DRIVES - 1)];
        DriveFeedback {
            position: f.position,
            velocity: f.velocity,
            last_rx_cycle: f.received.then_some(f.last_rx_cycle),
            fault: f.fault,
            // The EMCY names the fault while there is one; after a fault reset it is history
            // (the drive set keeps it for reports) and must not fault the drive again.
            emcy: if f.fault { f.last_emcy } else { None },
            enabled: f.state == crate::can::Cia402State::OperationEnabled,
            sync_lag: f.sync_lag,
            answered_earliest: f.received.then_some(f.answered_earliest),
        }
    }

    fn quick_stop(&mut self, cycle: u64) {
        crate::can::DriveSet::quick_stop(self, cycle);
    }

    fn disable(&mut self, cycle: u64) {
        crate::can::DriveSet::disable(self, cycle);
    }
}
