//! The CANopen master for all 18 drives: one [`CanTransport`] per bus of the hardware map,
//! joint-indexed feedback in [`hw_config::model::JOINT_NAMES`] order.
//!
//! Called by the 1 kHz loop once per cycle in this order:
//!
//! ```text
//! poll(cycle)          drain every bus: TPDO1 / EMCY / heartbeat -> feedback
//! enable_step(cycle)   (while enabling) choose each drive's controlword
//! check(cycle)         (safety) first drive fault, missing or late feedback, position jump
//! write(q_cmd, cycle)  RPDO1 (controlword + target) to every drive, then SYNC on every bus
//! ```
//!
//! Everything after [`DriveSet::new`] is real-time safe: no allocation, no lock, no blocking call
//! (transports are non-blocking), bounded work per call.

use hw_config::map::{DriveConfig, HardwareMap};
use hw_config::model::JOINT_NAMES;

use super::cia402::{controlword, enable_controlword, hold_controlword, statusword, Cia402State};
use super::codec::{self, Message, NmtCommand, NmtState, Rpdo1, VELOCITY_UNIT_RAD_S};
use super::frame::{CanTransport, TransportError};

/// Joints (and drives) the set manages.
pub const JOINTS: usize = JOINT_NAMES.len();
/// Frames drained from one bus per [`DriveSet::poll`] at most, so that a babbling node cannot
/// hold the loop; the rest stay queued for the next cycle.
pub const MAX_FRAMES_PER_POLL: usize = 256;
const NO_JOINT: u8 = u8::MAX;
/// Cycles between NMT start retries to a node that reports itself not operational.
pub const NMT_RETRY_CYCLES: u64 = 100;

/// What the master knows about one joint's drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointFeedback {
    /// Actual position, joint rad (from TPDO1 counts through gear, sign and offset).
    pub position: f64,
    /// Actual velocity, joint rad/s.
    pub velocity: f64,
    /// CiA 402 state from the last statusword.
    pub state: Cia402State,
    /// Last statusword as received.
    pub statusword: u16,
    /// The drive is in Fault / Fault Reaction Active, or an EMCY is active (not yet reset by
    /// an EMCY with error code 0 or a fault reset).
    pub fault: bool,
    /// Error code of the last EMCY with a non-zero code (kept after the fault is cleared, for
    /// reports).
    pub last_emcy: Option<u16>,
    /// Cycle of the last TPDO1 (0 and `received == false` before the first).
    pub last_rx_cycle: u64,
    /// At least one TPDO1 has been received.
    pub received: bool,
    /// SYNCs between the one this TPDO1 answered (its echo) and the last one sent: 0 is fresh.
    /// The echo has 3 bits, so this is the lag modulo 8: a TPDO1 8 or more SYNCs late reads as
    /// up to 7 SYNCs fresher than it is.
    pub sync_lag: u8,
    /// The earliest master cycle whose SYNC the last TPDO1 can have answered. A drive answers
    /// SYNCs in order, so the echo's step from its previous TPDO1 (1..=8) counts the SYNCs
    /// between the two, exactly unless 8 or more TPDO1s in a row were lost: chained from frame
    /// to frame this stays exact through a backlog that [`JointFeedback::answered_cycle`]
    /// misreads by 8 (a stalled drive answering a burst of SYNCs 8 or more late, seen in the
    /// emulated VM). Lost frames only leave it early (by 8 per 8 lost in a row), which widens
    /// the jump allowance and never faults, until [`DriveSet::clear_faults`] takes the echo's
    /// reading again.
    pub answered_earliest: u64,
    /// TPDO1s received late (lag > 0) since start.
    pub late_tpdos: u32,
    /// The position moved more between two TPDO1s than the joint's velocity limit allows
    /// (latched until [`DriveSet::clear_faults`]).
    pub position_jump: bool,
    /// NMT state of the last heartbeat.
    pub nmt: NmtState,
    /// Cycle of the last heartbeat (0 before the first).
    pub last_heartbeat_cycle: u64,
    /// Last actual position in encoder counts.
    pub position_counts: i32,
}

impl JointFeedback {
    /// Cycle whose SYNC the last TPDO1 answered: its arrival less its SYNC lag then. With the
    /// 3-bit echo this is the latest SYNC it can answer (the true one may be 8, 16... earlier).
    pub fn answered_cycle(&self) -> u64 {
        self.last_rx_cycle.saturating_sub(u64::from(self.sync_lag))
    }
}

impl Default for JointFeedback {
    fn default() -> Self {
        JointFeedback {
            position: 0.0,
            velocity: 0.0,
            state: Cia402State::NotReadyToSwitchOn,
            statusword: 0,
            fault: false,
            last_emcy: None,
            last_rx_cycle: 0,
            received: false,
            sync_lag: 0,
            answered_earliest: 0,
            late_tpdos: 0,
            position_jump: false,
            nmt: NmtState::PreOperational,
            last_heartbeat_cycle: 0,
            position_counts: 0,
        }
    }
}

/// Result of one [`DriveSet::enable_step`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnableProgress {
    /// Some drives are still walking the state machine.
    InProgress,
    /// Every drive reports Operation Enabled in a fresh TPDO1.
    AllEnabled,
    /// This joint's drive did not reach Operation Enabled in time, or kept faulting after the
    /// allowed fault resets, or never answered.
    Failed {
        /// Joint index in [`JOINT_NAMES`] order.
        joint: usize,
    },
}

/// What [`DriveSet::check`] found wrong with one drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveFaultKind {
    /// Statusword Fault / Fault Reaction Active or an active EMCY (with its code when known).
    Fault {
        /// Last EMCY error code.
        emcy: Option<u16>,
    },
    /// No TPDO1 for more than the configured number of cycles.
    FeedbackTimeout {
        /// Cycles since the last TPDO1 (or since the first SYNC when none came).
        cycles: u64,
    },
    /// TPDO1 answered an older SYNC than allowed.
    LateFeedback {
        /// SYNCs of lag.
        lag: u8,
    },
    /// Position jumped faster than the joint can move.
    PositionJump,
    /// The bus reported bus-off or the interface went down.
    BusOff {
        /// Bus index in map order.
        bus: usize,
    },
}

/// A drive fault found by [`DriveSet::check`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveFault {
    /// Joint index in [`JOINT_NAMES`] order.
    pub joint: usize,
    /// What.
    pub kind: DriveFaultKind,
}

impl DriveFault {
    /// The wire code for RobotState / FaultReport.
    pub fn code(&self) -> ipc_schema::FaultCode {
        match self.kind {
            DriveFaultKind::Fault { .. } | DriveFaultKind::BusOff { .. } => {
                ipc_schema::FaultCode::DriveFault
            }
            DriveFaultKind::FeedbackTimeout { .. } | DriveFaultKind::LateFeedback { .. } => {
                ipc_schema::FaultCode::FeedbackTimeout
            }
            DriveFaultKind::PositionJump => ipc_schema::FaultCode::PositionJump,
        }
    }

    /// Detail word for FaultReport (EMCY code, cycles, lag, bus).
    pub fn detail(&self) -> u32 {
        match self.kind {
            DriveFaultKind::Fault { emcy } => emcy.map(u32::from).unwrap_or(0),
            DriveFaultKind::FeedbackTimeout { cycles } => cycles.min(u32::MAX as u64) as u32,
            DriveFaultKind::LateFeedback { lag } => u32::from(lag),
            DriveFaultKind::PositionJump => 0,
            DriveFaultKind::BusOff { bus } => bus as u32,
        }
    }
}

/// Errors of the drive set. Construction errors carry names; run-time ones only `Copy` data.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveError {
    /// A joint of [`JOINT_NAMES`] has no drive in the map.
    #[error("joint `{0}` has no drive in the hardware map")]
    MissingDrive(&'static str),
    /// A drive names a bus the map does not have.
    #[error("drive of `{joint}` is on bus `{bus}`, which the map does not define")]
    UnknownBus {
        /// Joint.
        joint: String,
        /// Bus name.
        bus: String,
    },
    /// Two drives share a node id on one bus.
    #[error("bus `{bus}`: node id {node} is used by `{first}` and `{second}`")]
    DuplicateNode {
        /// Bus.
        bus: String,
        /// Node id.
        node: u8,
        /// First joint.
        first: String,
        /// Second joint.
        second: String,
    },
    /// A node id outside 1..=127.
    #[error("drive of `{joint}` has node id {node}, outside 1..=127")]
    BadNode {
        /// Joint.
        joint: String,
        /// Node id.
        node: u8,
    },
    /// Counts per joint radian zero or not finite.
    #[error("drive of `{0}` has a zero or non-finite counts-per-radian scale")]
    BadScale(String),
    /// Not one transport per bus.
    #[error("{got} transports for {expected} buses")]
    TransportCount {
        /// Buses in the map.
        expected: usize,
        /// Transports given.
        got: usize,
    },
    /// A transport failed while sending (the other buses were still served).
    #[error("bus {bus}: {error}")]
    Transport {
        /// Bus index in map order.
        bus: usize,
        /// What the transport said.
        error: TransportError,
    },
    /// A commanded joint position is NaN or infinite: nothing was sent.
    #[error("joint {joint}: non-finite position command")]
    NonFinite {
        /// Joint index.
        joint: usize,
    },
}

/// Tolerances of [`DriveSet::check`] and [`DriveSet::enable_step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSetLimits {
    /// Cycles without TPDO1 before [`DriveFaultKind::FeedbackTimeout`] (map `rt.feedback_timeout_cycles`).
    pub feedback_timeout_cycles: u64,
    /// Largest accepted SYNC lag of a TPDO1 (0: every answer must come within its cycle).
    pub max_sync_lag: u8,
    /// Cycles [`DriveSet::enable_step`] waits for all drives before failing.
    pub enable_timeout_cycles: u64,
    /// Fault resets per drive per enabling before giving up.
    pub max_fault_resets: u32,
    /// Allowed motion between two TPDO1s on top of `max_velocity * dt * 1.5`, rad.
    pub jump_tolerance: f64,
}

impl Default for DriveSetLimits {
    fn default() -> Self {
        DriveSetLimits {
            feedback_timeout_cycles: 10,
            max_sync_lag: 1,
            enable_timeout_cycles: 5000,
            max_fault_resets: 3,
            jump_tolerance: 0.005,
        }
    }
}

/// Per-bus counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusStats {
    /// Frames received.
    pub rx_frames: u64,
    /// Frames that did not decode (unknown id, wrong length, bad code).
    pub rx_malformed: u64,
    /// Frames from nodes not in the map.
    pub rx_unknown_node: u64,
    /// Statuswords with no valid state pattern.
    pub rx_bad_statusword: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Sends that failed.
    pub tx_errors: u64,
    /// The bus reported bus-off since start (latched until [`DriveSet::clear_faults`]).
    pub bus_off: bool,
}

#[derive(Debug, Clone, Copy)]
struct Drive {
    bus: usize,
    node: u8,
    counts_per_joint_rad: f64,
    offset: f64,
    max_velocity: f64,
    controlword: u16,
    last_sent_cw: u16,
    fault_resets: u32,
    /// An EMCY with a non-zero code came and was not yet reset.
    emcy_active: bool,
    /// Cycle of the last NMT start addressed to this node.
    last_nmt_start: u64,
}

impl Drive {
    fn to_counts(self, q: f64) -> i32 {
        // `as` saturates at the i32 range; non-finite values are refused before.
        ((q - self.offset) * self.counts_per_joint_rad).round() as i32
    }
    fn to_joint(self, c: i32) -> f64 {
        self.offset + f64::from(c) / self.counts_per_joint_rad
    }
}

/// All drives of the map; see the module docs for the call order.
#[derive(Debug)]
pub struct DriveSet<T: CanTransport> {
    transports: Vec<T>,
    fd: Vec<bool>,
    /// `nodes[bus][node]` = joint index or [`NO_JOINT`].
    nodes: Vec<[u8; 128]>,
    drives: [Drive; JOINTS],
    feedback: [JointFeedback; JOINTS],
    stats: Vec<BusStats>,
    limits: DriveSetLimits,
    period_s: f64,
    sync_counter: u8,
    /// Cycle of the first SYNC, `None` before.
    first_sync_cycle: Option<u64>,
    enable_start_cycle: Option<u64>,
}

fn drive_of(cfg: &DriveConfig, bus: usize) -> Result<Drive, DriveError> {
    if !(1..=127).contains(&cfg.node_id) {
        return Err(DriveError::BadNode {
            joint: cfg.joint.clone(),
            node: cfg.node_id,
        });
    }
    let k = cfg.counts_per_joint_rad();
    if !k.is_finite() || k == 0.0 || !cfg.offset.is_finite() {
        return Err(DriveError::BadScale(cfg.joint.clone()));
    }
    Ok(Drive {
        bus,
        node: cfg.node_id,
        counts_per_joint_rad: k,
        offset: cfg.offset,
        max_velocity: cfg.max_velocity.abs(),
        controlword: controlword::DISABLE_VOLTAGE,
        last_sent_cw: controlword::DISABLE_VOLTAGE,
        fault_resets: 0,
        emcy_active: false,
        last_nmt_start: 0,
    })
}

impl<T: CanTransport> DriveSet<T> {
    /// Builds the set: `transports[i]` carries `map.buses[i]`. Every joint of [`JOINT_NAMES`]
    /// needs a drive; node ids must be unique per bus. Limits start from the map's
    /// `rt.feedback_timeout_cycles` and [`DriveSetLimits::default`].
    pub fn new(map: &HardwareMap, transports: Vec<T>) -> Result<Self, DriveError> {
        if transports.len() != map.buses.len() {
            return Err(DriveError::TransportCount {
                expected: map.buses.len(),
                got: transports.len(),
            });
        }
        let mut nodes = vec![[NO_JOINT; 128]; map.buses.len()];
        let mut drives = Vec::with_capacity(JOINTS);
        for (j, name) in JOINT_NAMES.iter().enumerate() {
            let cfg = map
                .drive_for_joint(name)
                .ok_or(DriveError::MissingDrive(name))?;
            let bus = map
                .buses
                .iter()
                .position(|b| b.name == cfg.bus)
                .ok_or_else(|| DriveError::UnknownBus {
                    joint: cfg.joint.clone(),
                    bus: cfg.bus.clone(),
                })?;
            let d = drive_of(cfg, bus)?;
            let slot = &mut nodes[bus][d.node as usize];
            if *slot != NO_JOINT {
                return Err(DriveError::DuplicateNode {
                    bus: cfg.bus.clone(),
                    node: d.node,
                    first: JOINT_NAMES[*slot as usize].to_owned(),
                    second: cfg.joint.clone(),
                });
            }
            *slot = j as u8;
            drives.push(d);
        }
        let drives: [Drive; JOINTS] = match drives.try_into() {
            Ok(d) => d,
            Err(_) => return Err(DriveError::MissingDrive(JOINT_NAMES[0])),
        };
        let limits = DriveSetLimits {
            feedback_timeout_cycles: u64::from(map.rt.feedback_timeout_cycles.max(1)),
            ..DriveSetLimits::default()
        };
        Ok(DriveSet {
            fd: map.buses.iter().map(|b| b.fd).collect(),
            stats: vec![BusStats::default(); map.buses.len()],
            transports,
            nodes,
            drives,
            feedback: [JointFeedback::default(); JOINTS],
            limits,
            period_s: map.period().max(1e-6),
            sync_counter: 0,
            first_sync_cycle: None,
            enable_start_cycle: None,
        })
    }

    /// Replaces the tolerances.
    pub fn set_limits(&mut self, limits: DriveSetLimits) {
        self.limits = limits;
    }

    /// The tolerances in use.
    pub fn limits(&self) -> &DriveSetLimits {
        &self.limits
    }

    /// Feedback per joint, [`JOINT_NAMES`] order.
    pub fn feedback(&self) -> &[JointFeedback; JOINTS] {
        &self.feedback
    }

    /// Counters per bus, map order.
    pub fn bus_stats(&self) -> &[BusStats] {
        &self.stats
    }

    /// The transports, map order (for names and reports).
    pub fn transports(&self) -> &[T] {
        &self.transports
    }

    /// Bus index and node id of `joint`.
    pub fn address(&self, joint: usize) -> (usize, u8) {
        (self.drives[joint].bus, self.drives[joint].node)
    }

    /// Joint position `q` in `joint`'s encoder counts.
    pub fn joint_to_counts(&self, joint: usize, q: f64) -> i32 {
        self.drives[joint].to_counts(q)
    }

    /// Encoder counts of `joint` as a joint position.
    pub fn counts_to_joint(&self, joint: usize, c: i32) -> f64 {
        self.drives[joint].to_joint(c)
    }

    /// The counter the next SYNC will carry minus one (1..=240; 0 before the first SYNC).
    pub fn last_sync_counter(&self) -> u8 {
        self.sync_counter
    }

    fn send(&mut self, bus: usize, msg: &Message) -> Result<(), DriveError> {
        let frame = match codec::encode(msg, self.fd[bus]) {
            Ok(f) => f,
            Err(_) => {
                self.stats[bus].tx_errors += 1;
                return Err(DriveError::Transport {
                    bus,
                    error: TransportError::Malformed,
                });
            }
        };
        match self.transports[bus].send(&frame) {
            Ok(()) => {
                self.stats[bus].tx_frames += 1;
                Ok(())
            }
            Err(error) => {
                self.stats[bus].tx_errors += 1;
                if error == TransportError::BusOff {
                    self.stats[bus].bus_off = true;
                }
                Err(DriveError::Transport { bus, error })
            }
        }
    }

    /// NMT "start remote node" to every node of every bus (broadcast), so that PDOs flow.
    /// Every bus is tried; the first failure is returned.
    pub fn start(&mut self, _cycle: u64) -> Result<(), DriveError> {
        let mut first = Ok(());
        for bus in 0..self.transports.len() {
            let r = self.send(
                bus,
                &Message::Nmt {
                    command: NmtCommand::Start,
                    node: 0,
                },
            );
            if first.is_ok() {
                first = r;
            }
        }
        first
    }

    /// Drains every bus (at most [`MAX_FRAMES_PER_POLL`] frames each) and updates the feedback.
    /// Malformed and foreign frames are counted in [`BusStats`], never acted on.
    pub fn poll(&mut self, cycle: u64) {
        for bus in 0..self.transports.len() {
            for _ in 0..MAX_FRAMES_PER_POLL {
                let frame = match self.transports[bus].recv() {
                    Ok(Some(f)) => f,
                    Ok(None) => break,
                    Err(TransportError::BusOff) => {
                        self.stats[bus].bus_off = true;
                        break;
                    }
                    Err(_) => {
                        self.stats[bus].rx_malformed += 1;
                        break;
                    }
                };
                self.stats[bus].rx_frames += 1;
                match codec::decode(&frame) {
                    Ok(msg) => self.on_message(bus, &msg, cycle),
                    Err(_) => self.stats[bus].rx_malformed += 1,
                }
            }
        }
    }

    fn joint_of(&self, bus: usize, node: u8) -> Option<usize> {
        let j = self.nodes[bus][(node & 0x7F) as usize];
        (j != NO_JOINT).then_some(j as usize)
    }

    fn on_message(&mut self, bus: usize, msg: &Message, cycle: u64) {
        match *msg {
            Message::Tpdo1 { node, pdo } => {
                let Some(j) = self.joint_of(bus, node) else {
                    self.stats[bus].rx_unknown_node += 1;
                    return;
                };
                let Ok(state) = Cia402State::from_statusword(pdo.statusword) else {
                    self.stats[bus].rx_bad_statusword += 1;
                    return;
                };
                let d = self.drives[j];
                let fb = &mut self.feedback[j];
                let prev_state = fb.state;
                let position = d.to_joint(pdo.position);
                let echo = statusword::sync_echo(pdo.statusword);
                let sync_lag = if self.first_sync_cycle.is_some() {
                    (self.sync_counter.wrapping_sub(echo)) & 7
                } else {
                    0
                };
                // The cycle whose SYNC this TPDO answers: the drive moved between the SYNCs two
                // TPDOs answer, not between their arrivals (a late TPDO followed by a fresh one
                // arrives one cycle apart with several cycles of motion between them).
                let answered = cycle.saturating_sub(u64::from(sync_lag));
                let earliest = if fb.received {
                    let step = match echo.wrapping_sub(statusword::sync_echo(fb.statusword)) & 7 {
                        0 => 8,
                        s => s,
                    };
                    (fb.answered_earliest + u64::from(step)).min(answered)
                } else {
                    // The first frame answers no SYNC before the first one sent (which `answered`
                    // would count as the cycle after it): the earliest reading of the echo from
                    // there, exact when the drive answers from the first SYNC on, even in the
                    // backlog a drive slow to start answers with (24 SYNCs late in the VM).
                    let first = self.first_sync_cycle.map_or(answered, |c| c + 1);
                    answered - (answered.saturating_sub(first) / 8) * 8
                };
                if fb.received {
                    // Largest plausible motion since the last TPDO: the velocity limit with margin
                    // over the most SYNCs that can separate the two frames' answers (the latest
                    // this one can answer, the earliest the last one can), plus a tolerance for
                    // encoder noise and lag.
                    let syncs = answered.saturating_sub(fb.answered_earliest).max(1);
                    let allowed = d.max_velocity * 1.5 * syncs as f64 * self.period_s
                        + self.limits.jump_tolerance;
                    if (position - fb.position).abs() > allowed {
                        fb.position_jump = true;
                    }
                }
                fb.sync_lag = sync_lag;
                fb.answered_earliest = earliest;
                if fb.sync_lag > 0 {
                    fb.late_tpdos = fb.late_tpdos.saturating_add(1);
                }
                fb.position = position;
                fb.position_counts = pdo.position;
                fb.velocity = f64::from(pdo.velocity) * VELOCITY_UNIT_RAD_S;
                fb.statusword = pdo.statusword;
                fb.state = state;
                fb.last_rx_cycle = cycle;
                fb.received = true;
                if prev_state.is_fault() && !state.is_fault() {
                    // Left Fault through a reset: the EMCY that caused it is history.
                    self.drives[j].emcy_active = false;
                }
                self.feedback[j].fault = state.is_fault() || self.drives[j].emcy_active;
            }
            Message::Emcy { node, emcy } => {
                let Some(j) = self.joint_of(bus, node) else {
                    self.stats[bus].rx_unknown_node += 1;
                    return;
                };
                if emcy.error_code == 0 {
                    self.drives[j].emcy_active = false;
                } else {
                    self.drives[j].emcy_active = true;
                    self.feedback[j].last_emcy = Some(emcy.error_code);
                }
                self.feedback[j].fault =
                    self.feedback[j].state.is_fault() || self.drives[j].emcy_active;
            }
            Message::Heartbeat { node, state } => {
                let Some(j) = self.joint_of(bus, node) else {
                    self.stats[bus].rx_unknown_node += 1;
                    return;
                };
                self.feedback[j].nmt = state;
                self.feedback[j].last_heartbeat_cycle = cycle;
            }
            // Master traffic from another master (or our own echo on a shared medium): ignore.
            Message::Nmt { .. } | Message::Sync { .. } | Message::Rpdo1 { .. } => {}
        }
    }

    /// One step of every drive's CiA 402 walk toward Operation Enabled (fault reset in Fault).
    /// Sets the controlwords that the next [`DriveSet::write`] sends. The only frame it sends
    /// itself is an NMT start to a node whose heartbeat says it is not operational (a drive that
    /// booted after [`DriveSet::start`]), at most every [`NMT_RETRY_CYCLES`] per node.
    pub fn enable_step(&mut self, cycle: u64) -> EnableProgress {
        let start = *self.enable_start_cycle.get_or_insert(cycle);
        for j in 0..JOINTS {
            let fb = self.feedback[j];
            let d = self.drives[j];
            let retry_due = cycle.saturating_sub(d.last_nmt_start) >= NMT_RETRY_CYCLES;
            if fb.last_heartbeat_cycle > 0 && fb.nmt != NmtState::Operational && retry_due {
                self.drives[j].last_nmt_start = cycle;
                // A failed send is counted in BusStats and retried after NMT_RETRY_CYCLES.
                let _ = self.send(
                    d.bus,
                    &Message::Nmt {
                        command: NmtCommand::Start,
                        node: d.node,
                    },
                );
            }
        }
        let mut all = true;
        for j in 0..JOINTS {
            let fb = self.feedback[j];
            let d = &mut self.drives[j];
            let fresh = fb.received
                && cycle.saturating_sub(fb.last_rx_cycle) <= self.limits.feedback_timeout_cycles;
            if !fresh {
                all = false;
                // Not heard from yet: nothing is powered, keep it off. Heard from before, but
                // its feedback is late: hold the last controlword rather than walk it anywhere.
                // The silence may be ours (a stalled master reads the bus late: seen in the
                // emulated HIL VM, 47 ms wake-ups), and disabling voltage on a drive that
                // already holds an arm in Operation Enabled would drop it onto its brake; a
                // drive that stays silent fails the enable by its timeout instead.
                if !fb.received {
                    d.controlword = controlword::DISABLE_VOLTAGE;
                }
                continue;
            }
            if fb.state != Cia402State::OperationEnabled {
                all = false;
            }
            let cw = enable_controlword(fb.state, d.last_sent_cw);
            if fb.state == Cia402State::Fault && cw == controlword::FAULT_RESET {
                if d.fault_resets >= self.limits.max_fault_resets {
                    return self.enable_failed(j);
                }
                d.fault_resets += 1;
            }
            d.controlword = cw;
        }
        if all {
            self.enable_start_cycle = None;
            for d in self.drives.iter_mut() {
                d.fault_resets = 0;
            }
            return EnableProgress::AllEnabled;
        }
        if cycle.saturating_sub(start) > self.limits.enable_timeout_cycles {
            let joint = (0..JOINTS)
                .find(|&j| {
                    self.feedback[j].state != Cia402State::OperationEnabled
                        || !self.feedback[j].received
                })
                .unwrap_or(0);
            return self.enable_failed(joint);
        }
        EnableProgress::InProgress
    }

    /// Ends a failed enable so that the next one starts afresh: its own timeout and every
    /// drive's fault-reset allowance. Without this, a drive that used up its resets while the
    /// cause was still there (an open e-stop chain) could never be enabled after a fault reset.
    fn enable_failed(&mut self, joint: usize) -> EnableProgress {
        self.enable_start_cycle = None;
        for d in self.drives.iter_mut() {
            d.fault_resets = 0;
        }
        EnableProgress::Failed { joint }
    }

    /// Sends RPDO1 (controlword + target position) to every drive, then one SYNC per bus.
    ///
    /// Drives not in Operation Enabled get their actual position as target, so that enabling
    /// never jumps to a stale command. `q_cmd` in [`JOINT_NAMES`] order, joint rad; a non-finite
    /// entry sends nothing and returns [`DriveError::NonFinite`]. A transport error on one bus
    /// does not stop the others; the first is returned.
    // One index walks drives, feedback and q_cmd together.
    #[allow(clippy::needless_range_loop)]
    pub fn write(&mut self, q_cmd: &[f64; JOINTS], cycle: u64) -> Result<(), DriveError> {
        if let Some(joint) = q_cmd.iter().position(|q| !q.is_finite()) {
            return Err(DriveError::NonFinite { joint });
        }
        let mut first = Ok(());
        let enabling = self.enable_start_cycle.is_some();
        for j in 0..JOINTS {
            let fb = &self.feedback[j];
            // A drive enabled by us that left Operation Enabled on its own (its quick-stop
            // input, safe torque off) is held where it is: Enable Operation would undo its stop
            // (transitions 4 and 16) and jump it to a setpoint it stopped following. The
            // controller sees it leave (`enabled` false) and stops with a drive fault.
            if !enabling
                && fb.received
                && fb.state != Cia402State::OperationEnabled
                && self.drives[j].controlword == controlword::ENABLE_OPERATION
            {
                self.drives[j].controlword = hold_controlword(fb.state);
            }
            let d = self.drives[j];
            let target = if fb.state == Cia402State::OperationEnabled
                && d.controlword == controlword::ENABLE_OPERATION
            {
                d.to_counts(q_cmd[j])
            } else {
                fb.position_counts
            };
            let r = self.send(
                d.bus,
                &Message::Rpdo1 {
                    node: d.node,
                    pdo: Rpdo1 {
                        controlword: d.controlword,
                        target_position: target,
                    },
                },
            );
            self.drives[j].last_sent_cw = d.controlword;
            if first.is_ok() {
                first = r;
            }
        }
        let r = self.sync(cycle);
        if first.is_ok() {
            first = r;
        }
        first
    }

    /// One SYNC on every bus (counter 1..=240). Normally sent by [`DriveSet::write`].
    pub fn sync(&mut self, cycle: u64) -> Result<(), DriveError> {
        self.sync_counter = codec::next_sync_counter(self.sync_counter);
        self.first_sync_cycle.get_or_insert(cycle);
        let counter = Some(self.sync_counter);
        let mut first = Ok(());
        for bus in 0..self.transports.len() {
            let r = self.send(bus, &Message::Sync { counter });
            if first.is_ok() {
                first = r;
            }
        }
        first
    }

    fn command_all(&mut self, cw: u16) {
        for j in 0..JOINTS {
            self.drives[j].controlword = cw;
            let d = self.drives[j];
            let target = self.feedback[j].position_counts;
            // Sent at once (not waiting for the next write) so the drives react within this
            // cycle; a failed send is counted in BusStats and retried by the next write.
            let _ = self.send(
                d.bus,
                &Message::Rpdo1 {
                    node: d.node,
                    pdo: Rpdo1 {
                        controlword: cw,
                        target_position: target,
                    },
                },
            );
            self.drives[j].last_sent_cw = cw;
        }
        self.enable_start_cycle = None;
    }

    /// Quick stop on every drive now (RPDO1 with the quick-stop controlword and the actual
    /// position as target); later writes keep sending it until [`DriveSet::enable_step`] is used
    /// again. The drives ramp down and hold in Quick Stop Active.
    pub fn quick_stop(&mut self, _cycle: u64) {
        self.command_all(controlword::QUICK_STOP);
    }

    /// Disable voltage on every drive now (to Switch On Disabled, power stage off), followed by a
    /// SYNC: drives with synchronous RPDOs apply a controlword at the next SYNC, and once
    /// disabled the controller sends no more, so without it the command would never apply.
    pub fn disable(&mut self, cycle: u64) {
        self.command_all(controlword::DISABLE_VOLTAGE);
        // A failed send is counted in BusStats; the drives then stay as they were, which the
        // next enable walk starts from.
        let _ = self.sync(cycle);
    }

    /// The first fault in joint order, or `Ok` when every drive is healthy at `cycle`:
    /// drive fault / EMCY, bus-off, missing TPDO1 (more than `feedback_timeout_cycles` since the
    /// last, counted from the first SYNC), late TPDO1 (lag above `max_sync_lag`), position jump.
    pub fn check(&self, cycle: u64) -> Result<(), DriveFault> {
        for joint in 0..JOINTS {
            if let Some(kind) = self.check_joint(joint, cycle) {
                return Err(DriveFault { joint, kind });
            }
        }
        Ok(())
    }

    /// What is wrong with `joint`'s drive at `cycle`, if anything (the tests of
    /// [`DriveSet::check`], in the same order, for one joint: the first of
    /// [`DriveSet::faults_of`]).
    pub fn check_joint(&self, joint: usize, cycle: u64) -> Option<DriveFaultKind> {
        self.faults_of(joint, cycle).into_iter().flatten().next()
    }

    /// Every condition that is wrong with `joint`'s drive at `cycle`, in [`DriveSet::check`]'s
    /// order (bus-off, drive fault, feedback timeout, late feedback, position jump), `None`
    /// where that test passes. A monitor that records every kind needs all of them: a drive
    /// whose TPDOs stay late would otherwise hide a position jump for as long as they do.
    pub fn faults_of(&self, joint: usize, cycle: u64) -> [Option<DriveFaultKind>; 5] {
        let mut out = [None; 5];
        let Some(fb) = self.feedback.get(joint) else {
            return out;
        };
        let d = &self.drives[joint];
        if self.stats[d.bus].bus_off {
            out[0] = Some(DriveFaultKind::BusOff { bus: d.bus });
        }
        if fb.fault {
            out[1] = Some(DriveFaultKind::Fault { emcy: fb.last_emcy });
        }
        if let Some(first) = self.first_sync_cycle {
            let since = if fb.received {
                fb.last_rx_cycle.max(first)
            } else {
                first
            };
            let cycles = cycle.saturating_sub(since);
            if cycles > self.limits.feedback_timeout_cycles {
                out[2] = Some(DriveFaultKind::FeedbackTimeout { cycles });
            }
        }
        if fb.sync_lag > self.limits.max_sync_lag {
            out[3] = Some(DriveFaultKind::LateFeedback { lag: fb.sync_lag });
        }
        if fb.position_jump {
            out[4] = Some(DriveFaultKind::PositionJump);
        }
        out
    }

    /// Clears the latched master-side flags (position jump, bus-off, late count); drive faults
    /// are cleared by the drives themselves through [`DriveSet::enable_step`]'s fault reset.
    pub fn clear_faults(&mut self) {
        for fb in self.feedback.iter_mut() {
            fb.position_jump = false;
            fb.late_tpdos = 0;
            // A reset comes with the robot standing, so a bound left early by lost TPDO1s can
            // take the echo's reading again: no motion for a misread backlog to hide.
            fb.answered_earliest = fb.answered_cycle();
        }
        for s in self.stats.iter_mut() {
            s.bus_off = false;
        }
    }

    /// Measured positions of all joints, [`JOINT_NAMES`] order.
    pub fn positions(&self) -> [f64; JOINTS] {
        core::array::from_fn(|j| self.feedback[j].position)
    }
}
