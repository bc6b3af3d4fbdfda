//! The drive emulator: CiA 402 CSP drives that answer the master's frames as real ones would,
//! for in-process tests (with [`super::MemoryBus`]) and for `rodyman drives` (one emulator per
//! bus over SocketCAN or the shared-memory stand-in).
//!
//! Each [`EmulatedDrive`] has the CiA 402 state machine ([`super::cia402::drive_transition`]),
//! NMT (TPDOs only when Operational, heartbeat with its NMT state), and a position loop with
//! realistic lag: a second-order response to the CSP target (natural frequency
//! [`DriveDynamics::bandwidth_hz`], damping [`DriveDynamics::damping`]; default 40 Hz, 0.9), the
//! drive's own velocity limit and software position limits
//! (0x607D) with the "internal limit active" bit. Targets are applied at SYNC (CSP), controlwords
//! on receipt. One SYNC advances the model by one control period, so in-process runs are
//! deterministic whatever the wall clock.
//!
//! As CSP drives do, the emulated drive interpolates linearly from the previous target to the new
//! one over the period and feeds the velocity of that segment forward into its loop
//! ([`DriveDynamics::velocity_feedforward`], 1 by default): on a ramp it then follows the targets
//! with no steady lag, where the bare loop (`velocity_feedforward = 0`, targets applied as steps)
//! trails by 2 zeta / omega_n, 7.2 ms at 40 Hz (1.8 mm of pin at 0.25 m/s). A target written before
//! SYNC k is reached at SYNC k + 1, which is the position the TPDO after SYNC k reports.
//!
//! Fault injection ([`InjectedFault`]): stop answering, EMCY + fault, position jump, late TPDO.
//! No allocation after construction (fixed arrays and `heapless` queues).

use heapless::Deque;
use hw_config::map::{DriveConfig, HardwareMap};
use hw_config::model::JOINT_NAMES;

use super::cia402::{drive_transition, statusword, Cia402State};
use super::codec::{self, Emcy, Message, NmtCommand, NmtState, Tpdo1, VELOCITY_UNIT_RAD_S};
use super::frame::CanFrame;

/// Most SYNCs a [`InjectedFault::LateTpdo`] can delay answers by.
pub const MAX_TPDO_DELAY: u8 = 15;
/// SYNCs a drive spends in Not Ready to Switch On after boot before Switch On Disabled.
pub const BOOT_SYNCS: u32 = 2;

/// Position-loop model of a drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveDynamics {
    /// Natural frequency of the closed position loop, Hz.
    pub bandwidth_hz: f64,
    /// Damping ratio.
    pub damping: f64,
    /// Drive velocity limit as a multiple of the map's joint limit (the drive protects itself
    /// above what the stack commands).
    pub velocity_limit_factor: f64,
    /// Software position limits beyond the map's, rad.
    pub position_limit_margin: f64,
    /// Integration sub-steps per control period (semi-implicit Euler).
    pub substeps: u32,
    /// Gain of the velocity feedforward from the target increments, 0 to 1 (0: the bare position
    /// loop with the target applied as a step at SYNC; 1: interpolated target and full
    /// feedforward, no steady lag on a ramp).
    pub velocity_feedforward: f64,
}

impl Default for DriveDynamics {
    fn default() -> Self {
        DriveDynamics {
            bandwidth_hz: 40.0,
            damping: 0.9,
            velocity_limit_factor: 1.2,
            position_limit_margin: 0.02,
            substeps: 10,
            velocity_feedforward: 1.0,
        }
    }
}

/// A fault to inject into an emulated drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InjectedFault {
    /// Stop sending anything (TPDO, heartbeat, EMCY), as a drive whose CAN cable is cut.
    Silent,
    /// Send an EMCY with this error code and go through Fault Reaction Active to Fault.
    Emcy {
        /// CiA 402 error code, e.g. 0x2310 (continuous over-current), 0x8611 (following error).
        code: u16,
    },
    /// The position jumps by this many joint radians (an encoder glitch or a slipped belt).
    PositionJump {
        /// Jump, rad.
        rad: f64,
    },
    /// From now on every TPDO answers this many SYNCs late (at most [`MAX_TPDO_DELAY`]).
    LateTpdo {
        /// Delay in SYNCs.
        syncs: u8,
    },
    /// The drive's own quick-stop input goes active (a stop button wired to the drive, safe
    /// torque off): from Operation Enabled to Quick Stop Active without a fault, ramping down to
    /// a hold, and no controlword enables it while the input stays active. Once
    /// [`InjectedFault::Heal`] releases it, Enable Operation would (transition 16): the master
    /// must not send it on its own.
    QuickStop,
    /// Remove Silent, LateTpdo and the quick-stop input (EMCY faults are cleared by a fault
    /// reset, jumps stay).
    Heal,
}

/// One emulated CiA 402 drive.
#[derive(Debug, Clone)]
pub struct EmulatedDrive {
    joint: usize,
    node: u8,
    counts_per_joint_rad: f64,
    offset: f64,
    lower: f64,
    upper: f64,
    vmax: f64,
    dyn_: DriveDynamics,
    state: Cia402State,
    nmt: NmtState,
    prev_cw: u16,
    boot_syncs: u32,
    q: f64,
    dq: f64,
    target: f64,
    /// Target at the previous SYNC: the start of the interpolated segment.
    segment_start: f64,
    internal_limit: bool,
    silent: bool,
    delay: u8,
    /// The drive's own quick-stop input is active ([`InjectedFault::QuickStop`]): no controlword
    /// enables it until [`InjectedFault::Heal`] releases it.
    quick_stop_input: bool,
    pending_emcy: Option<u16>,
    pending_boot: bool,
    fault_code: u16,
    late: Deque<(u64, CanFrame), 16>,
    syncs: u64,
    /// Counters for reports.
    pub stats: EmulatedDriveStats,
}

/// What an emulated drive did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EmulatedDriveStats {
    /// SYNCs seen while Operational.
    pub syncs: u64,
    /// RPDOs received.
    pub rpdos: u64,
    /// TPDOs sent.
    pub tpdos: u64,
    /// EMCYs sent.
    pub emcys: u64,
    /// Faults injected.
    pub faults_injected: u32,
    /// Times the drive entered Operation Enabled.
    pub enables: u32,
}

impl EmulatedDrive {
    /// A drive for `cfg` (joint index `joint`) standing at joint position `q0`.
    pub fn new(joint: usize, cfg: &DriveConfig, q0: f64, dyn_: DriveDynamics) -> Self {
        let q0 = if q0.is_finite() {
            q0.clamp(cfg.lower, cfg.upper)
        } else {
            0.0
        };
        EmulatedDrive {
            joint,
            node: cfg.node_id,
            counts_per_joint_rad: cfg.counts_per_joint_rad(),
            offset: cfg.offset,
            lower: cfg.lower - dyn_.position_limit_margin,
            upper: cfg.upper + dyn_.position_limit_margin,
            vmax: cfg.max_velocity.abs() * dyn_.velocity_limit_factor,
            dyn_,
            state: Cia402State::NotReadyToSwitchOn,
            nmt: NmtState::PreOperational,
            prev_cw: 0,
            boot_syncs: 0,
            q: q0,
            dq: 0.0,
            target: q0,
            segment_start: q0,
            internal_limit: false,
            silent: false,
            delay: 0,
            quick_stop_input: false,
            pending_emcy: None,
            pending_boot: true,
            fault_code: 0,
            late: Deque::new(),
            syncs: 0,
            stats: EmulatedDriveStats::default(),
        }
    }

    /// Joint index in [`JOINT_NAMES`] order.
    pub fn joint(&self) -> usize {
        self.joint
    }
    /// Node id.
    pub fn node(&self) -> u8 {
        self.node
    }
    /// CiA 402 state.
    pub fn state(&self) -> Cia402State {
        self.state
    }
    /// NMT state.
    pub fn nmt(&self) -> NmtState {
        self.nmt
    }
    /// Joint position, rad (the model's truth).
    pub fn position(&self) -> f64 {
        self.q
    }
    /// Joint velocity, rad/s.
    pub fn velocity(&self) -> f64 {
        self.dq
    }
    /// Current CSP target, rad.
    pub fn target(&self) -> f64 {
        self.target
    }
    /// True while injected Silent.
    pub fn is_silent(&self) -> bool {
        self.silent
    }

    /// Injects `fault`; frames it causes (EMCY) go out on the next [`BusEmulator`] call.
    pub fn inject(&mut self, fault: InjectedFault) {
        self.stats.faults_injected += 1;
        match fault {
            InjectedFault::Silent => self.silent = true,
            InjectedFault::Emcy { code } => {
                self.pending_emcy = Some(code);
                self.fault_code = code;
                self.state = Cia402State::FaultReactionActive;
            }
            InjectedFault::PositionJump { rad } => {
                if rad.is_finite() {
                    self.q += rad;
                }
            }
            InjectedFault::LateTpdo { syncs } => self.delay = syncs.min(MAX_TPDO_DELAY),
            InjectedFault::QuickStop => {
                self.quick_stop_input = true;
                if self.state == Cia402State::OperationEnabled {
                    self.state = Cia402State::QuickStopActive;
                    self.target = self.q; // ramp down on the loop to a hold, as transition 11
                    self.segment_start = self.q;
                }
            }
            InjectedFault::Heal => {
                self.silent = false;
                self.delay = 0;
                self.quick_stop_input = false;
            }
        }
    }

    fn to_counts(&self, q: f64) -> i32 {
        ((q - self.offset) * self.counts_per_joint_rad).round() as i32
    }

    fn to_joint(&self, c: i32) -> f64 {
        self.offset + f64::from(c) / self.counts_per_joint_rad
    }

    fn statusword(&self, sync_counter: u8) -> u16 {
        let mut sw = self.state.statusword_bits()
            | statusword::REMOTE
            | statusword::sync_echo_bits(sync_counter);
        if self.state == Cia402State::OperationEnabled {
            sw |= statusword::CSP_FOLLOWING;
            if (self.target - self.q).abs() * self.counts_per_joint_rad.abs() < 10.0 {
                sw |= statusword::TARGET_REACHED;
            }
        }
        if self.internal_limit {
            sw |= statusword::INTERNAL_LIMIT;
        }
        sw
    }

    fn on_controlword(&mut self, cw: u16, target_counts: i32) {
        let before = self.state;
        let mut after = drive_transition(before, self.prev_cw, cw);
        if self.quick_stop_input && after == Cia402State::OperationEnabled {
            after = before; // the active input wins over the controlword
        }
        self.prev_cw = cw;
        if after == Cia402State::OperationEnabled && before != Cia402State::OperationEnabled {
            // Enabling starts from where the joint is, whatever target came with the command.
            self.target = self.q;
            self.segment_start = self.q;
            self.stats.enables += 1;
        } else if after == Cia402State::OperationEnabled {
            let t = self.to_joint(target_counts);
            self.internal_limit = t < self.lower || t > self.upper;
            self.target = t.clamp(self.lower, self.upper);
        }
        if after == Cia402State::QuickStopActive && before != Cia402State::QuickStopActive {
            self.target = self.q; // ramp down on the loop to a hold
            self.segment_start = self.q;
        }
        if before == Cia402State::Fault && after != Cia402State::Fault {
            self.fault_code = 0;
            self.pending_emcy = Some(0); // EMCY "error reset"
        }
        self.state = after;
    }

    fn step(&mut self, dt: f64) {
        use Cia402State::*;
        match self.state {
            OperationEnabled | QuickStopActive => {
                let wn = 2.0 * core::f64::consts::PI * self.dyn_.bandwidth_hz;
                let n = self.dyn_.substeps.max(1);
                let h = dt / f64::from(n);
                let ff = self.dyn_.velocity_feedforward.clamp(0.0, 1.0);
                let (start, end) = (self.segment_start, self.target);
                // A target jump (a software limit, a fault reset) is not a velocity to follow.
                let v_segment = if ff > 0.0 && dt > 0.0 {
                    ((end - start) / dt).clamp(-self.vmax, self.vmax)
                } else {
                    0.0
                };
                for i in 1..=n {
                    let r = if ff > 0.0 {
                        start + (end - start) * f64::from(i) / f64::from(n)
                    } else {
                        end
                    };
                    let a = wn * wn * (r - self.q)
                        + 2.0 * self.dyn_.damping * wn * (ff * v_segment - self.dq);
                    self.dq = (self.dq + a * h).clamp(-self.vmax, self.vmax);
                    self.q += self.dq * h;
                }
                self.segment_start = end;
            }
            FaultReactionActive => {
                // Fault reaction: brake to standstill, then Fault (transition 14).
                self.dq = 0.0;
                self.state = Fault;
            }
            // Power stage off: brakes hold the joint.
            _ => self.dq = 0.0,
        }
        if self.state == NotReadyToSwitchOn {
            self.boot_syncs += 1;
            if self.boot_syncs >= BOOT_SYNCS {
                self.state = SwitchOnDisabled;
            }
        }
    }

    fn tpdo(&self, sync_counter: u8, fd: bool) -> CanFrame {
        let v = (self.dq / VELOCITY_UNIT_RAD_S)
            .round()
            .clamp(i16::MIN as f64, i16::MAX as f64) as i16;
        let msg = Message::Tpdo1 {
            node: self.node,
            pdo: Tpdo1 {
                statusword: self.statusword(sync_counter),
                position: self.to_counts(self.q),
                velocity: v,
            },
        };
        codec::encode(&msg, fd).unwrap_or(CanFrame::EMPTY)
    }
}

/// Heartbeat producer time of the emulated drives (object 0x1017), ns.
pub const HEARTBEAT_PERIOD_NS: u64 = 100_000_000;

/// The emulated drives of one bus.
#[derive(Debug)]
pub struct BusEmulator {
    name: String,
    fd: bool,
    period_s: f64,
    drives: Vec<EmulatedDrive>,
    node_index: [u8; 128],
    last_heartbeat_ns: Option<u64>,
    /// Frames that did not decode or were addressed to unknown nodes.
    pub rx_ignored: u64,
}

/// Why an emulator could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EmulatorError {
    /// No bus of that index in the map.
    #[error("the hardware map has no bus number {0}")]
    NoSuchBus(usize),
    /// Two drives on the bus share a node id, or one is outside 1..=127.
    #[error("bus `{bus}`: bad or duplicate node id {node}")]
    BadNode {
        /// Bus.
        bus: String,
        /// Node.
        node: u8,
    },
}

impl BusEmulator {
    /// The drives of bus `bus` (map order) standing at `q0` (joint rad, [`JOINT_NAMES`] order).
    pub fn from_map(
        map: &HardwareMap,
        bus: usize,
        q0: &[f64; 18],
        dyn_: DriveDynamics,
    ) -> Result<Self, EmulatorError> {
        let b = map.buses.get(bus).ok_or(EmulatorError::NoSuchBus(bus))?;
        let mut node_index = [u8::MAX; 128];
        let mut drives = Vec::new();
        for cfg in map.drives.iter().filter(|d| d.bus == b.name) {
            let joint = JOINT_NAMES
                .iter()
                .position(|n| *n == cfg.joint)
                .unwrap_or(usize::MAX);
            let bad = EmulatorError::BadNode {
                bus: b.name.clone(),
                node: cfg.node_id,
            };
            if !(1..=127).contains(&cfg.node_id) || node_index[cfg.node_id as usize] != u8::MAX {
                return Err(bad);
            }
            node_index[cfg.node_id as usize] = drives.len() as u8;
            let q = q0.get(joint).copied().unwrap_or(0.0);
            drives.push(EmulatedDrive::new(joint, cfg, q, dyn_));
        }
        Ok(BusEmulator {
            name: b.name.clone(),
            fd: b.fd,
            period_s: map.period().max(1e-6),
            drives,
            node_index,
            last_heartbeat_ns: None,
            rx_ignored: 0,
        })
    }

    /// Bus name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The drives.
    pub fn drives(&self) -> &[EmulatedDrive] {
        &self.drives
    }

    /// The drive of joint index `joint`, if it is on this bus.
    pub fn drive_for_joint_mut(&mut self, joint: usize) -> Option<&mut EmulatedDrive> {
        self.drives.iter_mut().find(|d| d.joint == joint)
    }

    fn node_mut(&mut self, node: u8) -> Option<&mut EmulatedDrive> {
        let i = self.node_index[(node & 0x7F) as usize];
        self.drives.get_mut(i as usize)
    }

    fn flush_pending(&mut self, out: &mut impl FnMut(&CanFrame)) {
        let fd = self.fd;
        for d in self.drives.iter_mut() {
            if d.silent {
                continue;
            }
            if d.pending_boot {
                d.pending_boot = false;
                if let Ok(f) = codec::encode(
                    &Message::Heartbeat {
                        node: d.node,
                        state: NmtState::BootUp,
                    },
                    fd,
                ) {
                    out(&f);
                }
            }
            if let Some(code) = d.pending_emcy.take() {
                let emcy = Emcy {
                    error_code: code,
                    error_register: if code == 0 { 0 } else { 0x01 },
                    manufacturer: [0; 5],
                };
                if let Ok(f) = codec::encode(&Message::Emcy { node: d.node, emcy }, fd) {
                    d.stats.emcys += 1;
                    out(&f);
                }
            }
        }
    }

    /// Handles one frame from the bus; answers go to `out`.
    pub fn on_frame(&mut self, frame: &CanFrame, out: &mut impl FnMut(&CanFrame)) {
        self.flush_pending(out);
        let Ok(msg) = codec::decode(frame) else {
            self.rx_ignored += 1;
            return;
        };
        match msg {
            Message::Nmt { command, node } => {
                for d in self
                    .drives
                    .iter_mut()
                    .filter(|d| node == 0 || d.node == node)
                {
                    d.nmt = match command {
                        NmtCommand::Start => NmtState::Operational,
                        NmtCommand::Stop => NmtState::Stopped,
                        NmtCommand::EnterPreOperational => NmtState::PreOperational,
                        NmtCommand::ResetNode | NmtCommand::ResetCommunication => {
                            d.pending_boot = true;
                            NmtState::PreOperational
                        }
                    };
                }
            }
            Message::Rpdo1 { node, pdo } => match self.node_mut(node) {
                Some(d) if d.nmt == NmtState::Operational => {
                    d.stats.rpdos += 1;
                    d.on_controlword(pdo.controlword, pdo.target_position);
                }
                Some(_) => {}
                None => self.rx_ignored += 1,
            },
            Message::Sync { counter } => {
                let counter = counter.unwrap_or(0);
                let (fd, dt) = (self.fd, self.period_s);
                for d in self.drives.iter_mut() {
                    if d.nmt != NmtState::Operational {
                        continue;
                    }
                    d.syncs += 1;
                    d.stats.syncs += 1;
                    d.step(dt);
                    let f = d.tpdo(counter, fd);
                    if d.silent {
                        continue;
                    }
                    if d.delay == 0 {
                        while let Some((_, old)) = d.late.pop_front() {
                            d.stats.tpdos += 1;
                            out(&old);
                        }
                        d.stats.tpdos += 1;
                        out(&f);
                    } else {
                        if d.late.is_full() {
                            d.late.pop_front();
                        }
                        let _ = d.late.push_back((d.syncs + u64::from(d.delay), f));
                        while d.late.front().is_some_and(|(due, _)| *due <= d.syncs) {
                            if let Some((_, old)) = d.late.pop_front() {
                                d.stats.tpdos += 1;
                                out(&old);
                            }
                        }
                    }
                }
                self.flush_pending(out);
            }
            // Other drives' traffic (TPDO, EMCY, heartbeat of a second emulator): not for us.
            Message::Tpdo1 { .. } | Message::Emcy { .. } | Message::Heartbeat { .. } => {}
        }
    }

    /// Time-driven work: heartbeats every [`HEARTBEAT_PERIOD_NS`] and pending EMCYs.
    pub fn tick(&mut self, now_ns: u64, out: &mut impl FnMut(&CanFrame)) {
        self.flush_pending(out);
        let due = self
            .last_heartbeat_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= HEARTBEAT_PERIOD_NS);
        if !due {
            return;
        }
        self.last_heartbeat_ns = Some(now_ns);
        for d in self.drives.iter().filter(|d| !d.silent) {
            if let Ok(f) = codec::encode(
                &Message::Heartbeat {
                    node: d.node,
                    state: d.nmt,
                },
                self.fd,
            ) {
                out(&f);
            }
        }
    }
}

/// Joint positions to start emulated drives at: the map's natural posture for the 16 CLIK
/// joints, 0 for the neck (each clamped into its limits by [`EmulatedDrive::new`]).
pub fn initial_posture(map: &HardwareMap) -> [f64; 18] {
    let mut q = [0.0; 18];
    q[..16].copy_from_slice(&map.gains.posture);
    q
}
