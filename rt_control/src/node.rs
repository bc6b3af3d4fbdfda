//! The `rt_control` loop: iceoryx2 ports, the absolute 1 kHz schedule, statistics, shutdown.
//!
//! Place in the data flow: between the planner (ToolPath in), any process (EStop, RtCommand in)
//! and everyone downstream (RobotState every cycle, RtStats at 10 Hz, FaultReport on faults
//! out), around one [`Controller`]. Every port is created before the loop; inside it the
//! loop thread only polls `receive()` on its [`InputPorts`] and hands what it publishes to a
//! non-real-time publisher thread ([`run_publisher`], owning the [`OutputPorts`]) through a
//! lock-free ring, because an iceoryx2 0.10 loan allocates. [`run_loop`] is what the binary
//! runs on the real-time thread.

use crate::controller::{Controller, PathRefusal};
use crate::hardware::Drives;
use crate::ring::{RingConsumer, RingProducer};
use crate::rt::Ticker;
use ipc_schema::ports::{self, IpcError, IpcNode, Publisher, Subscriber};
use ipc_schema::{
    service, EStop, FaultReport, Percentiles, RobotState, RtCommand, RtCommandKind, RtMode,
    RtStats, ToolPath, SCHEMA_VERSION,
};
use std::sync::atomic::{AtomicBool, Ordering};

/// Cycles per RtStats window (10 Hz at 1 kHz).
pub const STATS_WINDOW: usize = 100;

/// What the loop thread publishes, handed to the publisher thread through a lock-free ring:
/// iceoryx2 0.10 heap-allocates a small block on every loan, so no loan happens on the 1 kHz
/// thread (DESIGN.md section 3; the allocation is pinned by `ipc_schema/tests/hot_path.rs`).
// Plain data in fixed ring slots: boxing the large variant would allocate on the loop thread.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub enum Outgoing {
    /// This cycle's RobotState.
    State(RobotState),
    /// A fault raised in this cycle.
    Fault(FaultReport),
    /// The statistics of a window.
    Stats(RtStats),
}

/// Messages the hand-off ring holds: a quarter of a second of the loop's output at 1 kHz, for a
/// publisher thread that the kernel keeps from running that long.
pub const OUTGOING_RING: usize = 256;

/// The ring between the loop thread and the publisher thread, allocated before the loop.
pub fn outgoing_ring() -> (RingProducer<Outgoing>, RingConsumer<Outgoing>) {
    crate::ring::ring(OUTGOING_RING)
}

/// The subscribers of the loop thread (receiving allocates nothing).
#[derive(Debug)]
pub struct InputPorts {
    tool_path: Subscriber<ToolPath>,
    estop: Subscriber<EStop>,
    command: Subscriber<RtCommand>,
}

/// The publishers, on the publisher thread ([`run_publisher`]).
#[derive(Debug)]
pub struct OutputPorts {
    robot_state: Publisher<RobotState>,
    rt_stats: Publisher<RtStats>,
    fault: Publisher<FaultReport>,
}

impl InputPorts {
    /// Opens rt_control's input services on `node`; `prefix` is prepended to the service names
    /// (tests run side by side with unique prefixes; the stack uses none).
    pub fn open(node: &IpcNode, prefix: &str) -> Result<Self, IpcError> {
        let name = |s: &str| format!("{prefix}{s}");
        Ok(InputPorts {
            tool_path: ports::subscriber(node, &name(service::TOOL_PATH))?,
            estop: ports::subscriber(node, &name(service::ESTOP))?,
            command: ports::subscriber(node, &name(service::RT_COMMAND))?,
        })
    }

    /// Opens a node named `name` and the input ports on it.
    pub fn open_with_node(name: &str, prefix: &str) -> Result<(IpcNode, InputPorts), IpcError> {
        let node = ports::open_node(name)?;
        let p = InputPorts::open(&node, prefix)?;
        Ok((node, p))
    }

    /// Hands everything received since the last cycle to the controller. Never blocks.
    /// Returns how many messages could not be read, had a wrong version or (RtCommand) an
    /// unknown kind; such a command is dropped, while an e-stop of any version still stops.
    pub fn poll_inputs<D: Drives>(&self, c: &mut Controller<D>) -> u32 {
        let mut bad = 0;
        // E-stop first: it wins over anything else that arrived in the same cycle.
        loop {
            match self.estop.receive() {
                Ok(Some(m)) => {
                    // Whoever sent it wants the robot stopped, whatever schema it was built
                    // from: stopping is the safe reading. A foreign one is still counted.
                    c.estop();
                    bad += u32::from(m.payload().version != SCHEMA_VERSION);
                }
                Ok(None) => break,
                Err(_) => {
                    // Unreadable e-stop channel: stop anyway, it is the safe reading.
                    c.estop();
                    bad += 1;
                    break;
                }
            }
        }
        loop {
            match self.command.receive() {
                Ok(Some(m)) => match RtCommandKind::try_from(m.payload().kind) {
                    Ok(k) if m.payload().version == SCHEMA_VERSION => c.command(k),
                    _ => bad += 1,
                },
                Ok(None) => break,
                Err(_) => {
                    bad += 1;
                    break;
                }
            }
        }
        loop {
            match self.tool_path.receive() {
                Ok(Some(chunk)) => {
                    // Refusals are logged and reflected in RobotState by the controller; a chunk
                    // of another schema version is also a foreign input, counted as the
                    // RtCommands above are.
                    if let Err(PathRefusal::Version(_)) = c.push_tool_path(chunk.payload()) {
                        bad += 1;
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    bad += 1;
                    break;
                }
            }
        }
        bad
    }
}

impl OutputPorts {
    /// Opens rt_control's output services on `node` (see [`InputPorts::open`] for `prefix`).
    pub fn open(node: &IpcNode, prefix: &str) -> Result<Self, IpcError> {
        let name = |s: &str| format!("{prefix}{s}");
        Ok(OutputPorts {
            robot_state: ports::publisher(node, &name(service::ROBOT_STATE))?,
            rt_stats: ports::publisher(node, &name(service::RT_STATS))?,
            fault: ports::publisher(node, &name(service::FAULT))?,
        })
    }

    /// Opens a node named `name` and the output ports on it.
    pub fn open_with_node(name: &str, prefix: &str) -> Result<(IpcNode, OutputPorts), IpcError> {
        let node = ports::open_node(name)?;
        let p = OutputPorts::open(&node, prefix)?;
        Ok((node, p))
    }

    /// Publishes one message of the loop.
    pub fn publish(&self, message: &Outgoing) -> Result<(), IpcError> {
        fn send<T: ipc_schema::ports::Message + Copy>(
            p: &Publisher<T>,
            value: T,
        ) -> Result<(), IpcError> {
            let sample = p.loan_uninit().map_err(IpcError::Loan)?;
            sample.write_payload(value).send().map_err(IpcError::Send)?;
            Ok(())
        }
        match *message {
            Outgoing::State(s) => send(&self.robot_state, s),
            Outgoing::Fault(f) => send(&self.fault, f),
            Outgoing::Stats(s) => send(&self.rt_stats, s),
        }
    }
}

/// Hands this cycle's RobotState and any pending FaultReport to the publisher thread; how many
/// did not fit in the ring (dropped and counted). Wait-free, no allocation.
pub fn hand_off<D: Drives>(c: &mut Controller<D>, outbox: &mut RingProducer<Outgoing>) -> u64 {
    let mut dropped = u64::from(!outbox.push(Outgoing::State(*c.robot_state())));
    if let Some(report) = c.take_fault() {
        dropped += u64::from(!outbox.push(Outgoing::Fault(report)));
    }
    dropped
}

/// What the publisher thread did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PublisherSummary {
    /// Messages published.
    pub published: u64,
    /// Messages iceoryx2 refused (loan or send failed).
    pub errors: u64,
}

/// The publisher thread: publishes, in order, everything the loop hands off, polling the ring
/// every half period; returns once `done` is set and the ring is drained (so the loop's last
/// RobotState, the one of the controlled stop, goes out).
pub fn run_publisher(
    ports: &OutputPorts,
    inbox: &mut RingConsumer<Outgoing>,
    period_ns: u64,
    done: &AtomicBool,
) -> PublisherSummary {
    let mut summary = PublisherSummary::default();
    let nap = std::time::Duration::from_nanos((period_ns / 2).max(10_000));
    loop {
        // Read before draining: a message handed off before `done` was set is published.
        let finished = done.load(Ordering::Acquire);
        while let Some(m) = inbox.pop() {
            match ports.publish(&m) {
                Ok(()) => summary.published += 1,
                Err(_) => summary.errors += 1,
            }
        }
        if finished {
            return summary;
        }
        std::thread::sleep(nap);
    }
}

/// Wake-up lateness and compute time over one RtStats window, in fixed arrays.
#[derive(Debug, Clone)]
pub struct StatsWindow {
    lateness_us: [f64; STATS_WINDOW],
    compute_us: [f64; STATS_WINDOW],
    n: usize,
}

impl Default for StatsWindow {
    fn default() -> Self {
        StatsWindow {
            lateness_us: [0.0; STATS_WINDOW],
            compute_us: [0.0; STATS_WINDOW],
            n: 0,
        }
    }
}

fn percentiles(v: &mut [f64]) -> Percentiles {
    if v.is_empty() {
        return Percentiles::default();
    }
    v.sort_unstable_by(|a, b| a.total_cmp(b));
    let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    Percentiles {
        p50_us: rank(0.5),
        p99_us: rank(0.99),
        max_us: v[v.len() - 1],
    }
}

impl StatsWindow {
    /// Adds one cycle; returns true when the window is full.
    pub fn add(&mut self, lateness_us: f64, compute_us: f64) -> bool {
        if self.n < STATS_WINDOW {
            self.lateness_us[self.n] = lateness_us;
            self.compute_us[self.n] = compute_us;
            self.n += 1;
        }
        self.n == STATS_WINDOW
    }

    /// Percentiles of the window, then empties it (sorts in place, no allocation).
    pub fn take(&mut self) -> (Percentiles, Percentiles) {
        let n = self.n;
        let j = percentiles(&mut self.lateness_us[..n]);
        let c = percentiles(&mut self.compute_us[..n]);
        self.n = 0;
        (j, c)
    }
}

/// Per-cycle timings for benchmarks, written into a buffer reserved before the loop.
#[derive(Debug, Default)]
pub struct Recorder {
    /// Wake-up lateness of each cycle, microseconds.
    pub lateness_us: Vec<f64>,
    /// Compute time of each cycle (wake-up to the end of publishing), microseconds.
    pub compute_us: Vec<f64>,
}

impl Recorder {
    /// Room for `cycles` cycles (allocates now, never in the loop).
    pub fn with_capacity(cycles: usize) -> Self {
        Recorder {
            lateness_us: Vec::with_capacity(cycles),
            compute_us: Vec::with_capacity(cycles),
        }
    }

    fn record(&mut self, lateness_us: f64, compute_us: f64) {
        if self.lateness_us.len() < self.lateness_us.capacity() {
            self.lateness_us.push(lateness_us);
            self.compute_us.push(compute_us);
        }
    }
}

/// How the loop runs and ends.
#[derive(Debug, Clone, Copy)]
pub struct LoopOptions {
    /// Period, ns.
    pub period_ns: u64,
    /// Stop after this many cycles (then a controlled stop, then exit); `None` runs until
    /// `shutdown`.
    pub cycles: Option<u64>,
    /// Longest time a controlled stop may take before the loop gives up waiting, cycles.
    pub stop_grace_cycles: u64,
    /// Whether the thread runs SCHED_FIFO (reported in RtStats).
    pub realtime: bool,
}

/// What a loop run did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopSummary {
    /// Cycles run.
    pub cycles: u64,
    /// Deadline overruns.
    pub overruns: u64,
    /// Longest run of consecutive overruns.
    pub max_consecutive_overruns: u64,
    /// Scheduled starts skipped.
    pub skipped: u64,
    /// Faults raised.
    pub faults: u64,
    /// Messages dropped because the publisher thread's ring was full.
    pub publish_errors: u64,
    /// Unreadable or foreign input messages.
    pub bad_inputs: u64,
    /// The longest cycle (wake-up to the end of publishing): where a deadline was lost to our
    /// own work rather than to a late wake-up.
    pub worst_compute: WorstCycle,
    /// The latest wake-up: where a deadline was lost to the kernel or the host.
    pub worst_lateness: WorstCycle,
    /// The longest input poll (iceoryx2 receive; a new peer's segment is mapped here).
    pub worst_inputs: WorstCycle,
    /// The longest controller update (drive I/O, CLIK, safety).
    pub worst_update: WorstCycle,
    /// The longest hand-off of the cycle's messages to the publisher thread.
    pub worst_publish: WorstCycle,
}

/// The largest value of a per-cycle time and the cycle it happened in.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WorstCycle {
    /// Microseconds.
    pub us: f64,
    /// 0-based cycle index.
    pub cycle: u64,
}

impl WorstCycle {
    fn offer(&mut self, us: f64, cycle: u64) {
        if us > self.us {
            *self = WorstCycle { us, cycle };
        }
    }
}

/// Runs the controller on the absolute schedule until `options.cycles` or `shutdown`, then
/// brings the robot to a controlled stop (drives disabled) and returns. Call on the prepared
/// real-time thread (`crate::rt::prepare_thread`). Allocation-free after the first cycle.
pub fn run_loop<D: Drives>(
    c: &mut Controller<D>,
    ports: Option<&InputPorts>,
    mut outbox: Option<&mut RingProducer<Outgoing>>,
    options: &LoopOptions,
    shutdown: &AtomicBool,
    mut recorder: Option<&mut Recorder>,
) -> LoopSummary {
    let mut ticker = Ticker::new(options.period_ns);
    let mut window = StatsWindow::default();
    let mut summary = LoopSummary::default();
    let mut stopping_since: Option<u64> = None;
    c.start();
    loop {
        let wake = ticker.wait();
        if let Some(p) = ports {
            summary.bad_inputs += u64::from(p.poll_inputs(c));
        }
        let polled = ipc_schema::monotonic_ns();
        let done = options.cycles.is_some_and(|n| summary.cycles >= n);
        if (done || shutdown.load(Ordering::Relaxed)) && stopping_since.is_none() {
            c.request_stop(true);
            stopping_since = Some(summary.cycles);
        }
        c.update(wake.now_ns, options.period_ns);
        let updated = ipc_schema::monotonic_ns();
        if let Some(out) = outbox.as_deref_mut() {
            summary.publish_errors += hand_off(c, out);
        }
        let end = ipc_schema::monotonic_ns();
        let consecutive = ticker.finish_cycle_at(end);
        c.report_overruns(consecutive);
        let us = |from: u64, to: u64| to.saturating_sub(from) as f64 * 1e-3;
        let lateness_us = wake.lateness_ns as f64 * 1e-3;
        let compute_us = us(wake.now_ns, end);
        if let Some(r) = recorder.as_deref_mut() {
            r.record(lateness_us, compute_us);
        }
        let k = summary.cycles;
        summary.worst_compute.offer(compute_us, k);
        summary.worst_lateness.offer(lateness_us, k);
        summary.worst_inputs.offer(us(wake.now_ns, polled), k);
        summary.worst_update.offer(us(polled, updated), k);
        summary.worst_publish.offer(us(updated, end), k);
        summary.cycles += 1;
        if window.add(lateness_us, compute_us) {
            let (jitter, compute) = window.take();
            let stats = RtStats {
                version: SCHEMA_VERSION,
                realtime: u32::from(options.realtime),
                timestamp_ns: end,
                cycles: summary.cycles,
                wakeup_jitter: jitter,
                compute,
                overruns: ticker.overruns(),
                max_consecutive_overruns: ticker.max_consecutive_overruns(),
                faults: c.faults_raised(),
                log_dropped: c.log_dropped(),
            };
            if let Some(out) = outbox.as_deref_mut() {
                summary.publish_errors += u64::from(!out.push(Outgoing::Stats(stats)));
            }
        }
        if let Some(since) = stopping_since {
            let stopped = matches!(c.mode(), RtMode::Disabled | RtMode::Fault) && c.is_still();
            if stopped || summary.cycles - since > options.stop_grace_cycles {
                break;
            }
        }
    }
    summary.overruns = ticker.overruns();
    summary.max_consecutive_overruns = ticker.max_consecutive_overruns();
    summary.skipped = ticker.skipped();
    summary.faults = c.faults_raised();
    summary
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::EmulatedRig;
    use hw_config::map::HardwareMap;

    #[test]
    fn the_worst_cycle_keeps_the_largest_value_and_its_cycle() {
        let mut w = WorstCycle::default();
        for (cycle, us) in [3.0, 9.0, 9.0, 2.0].into_iter().enumerate() {
            w.offer(us, cycle as u64);
        }
        // The first of two equal maxima: the cycle where it first happened.
        assert_eq!(w, WorstCycle { us: 9.0, cycle: 1 });
    }

    #[test]
    fn a_loop_run_names_its_longest_cycle_and_the_part_that_took_longest() {
        let map = HardwareMap::default_map();
        let robot = hw_config::model::rodyman_urdf();
        let rig = EmulatedRig::new(&map).unwrap();
        let mut c = Controller::from_map(&map, &robot, rig).unwrap();
        let options = LoopOptions {
            period_ns: 1_000_000,
            cycles: Some(50),
            stop_grace_cycles: 1000,
            realtime: false,
        };
        let s = run_loop(&mut c, None, None, &options, &AtomicBool::new(false), None);
        assert!(s.cycles >= 50, "{s:?}");
        for w in [s.worst_compute, s.worst_lateness, s.worst_update] {
            assert!(w.cycle < s.cycles && w.us > 0.0, "{s:?}");
        }
        // A cycle's compute time spans its poll, update and publish: no part exceeds the whole.
        for part in [s.worst_inputs, s.worst_update, s.worst_publish] {
            assert!(part.us <= s.worst_compute.us + 1e-9, "{s:?}");
        }
    }
}
