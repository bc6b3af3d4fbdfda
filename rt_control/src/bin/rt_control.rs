//! `rt_control`: the 1 kHz bimanual CLIK process (DESIGN.md sections 1, 3, 4).
//!
//! Comes up with the drives enabled through the CiA 402 state machine, then holds the current
//! posture; tracks ToolPath samples when they arrive; publishes RobotState every cycle and
//! RtStats at 10 Hz; SIGINT/SIGTERM (or the end of `--duration`) bring the robot to a controlled
//! stop, disable the drives and exit 0. Log records from the loop are printed to stderr by a
//! non-real-time thread.

use anyhow::{bail, Context, Result};
use clap::Parser;
use hw_config::map::HardwareMap;
use rt_control::can::transport::alternatives;
use rt_control::can::{AnyTransport, DriveSet, TransportKind};
use rt_control::controller::Controller;
use rt_control::hardware::Drives;
use rt_control::log::{log_ring, LogConsumer};
use rt_control::node::{
    outgoing_ring, run_loop, run_publisher, InputPorts, LoopOptions, LoopSummary, Outgoing,
    OutputPorts,
};
use rt_control::rig::EmulatedRig;
use rt_control::ring::RingProducer;
use rt_control::rt::{prepare_thread, RtRequest};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(
    name = "rt_control",
    about = "RoDyMan 1 kHz bimanual CLIK and safety loop"
)]
struct Args {
    /// Hardware map (TOML); the embedded default when omitted.
    #[arg(long)]
    map: Option<PathBuf>,
    /// Drive transport: shm (shared-memory CAN stand-in), socketcan (the map's interfaces) or
    /// memory (emulated drives in this process, for benchmarks and demos without a drive process).
    #[arg(long, default_value = "shm")]
    transport: String,
    /// Run this many seconds, then stop and exit (default: until SIGINT/SIGTERM).
    #[arg(long)]
    duration: Option<f64>,
    /// Hold the current posture (ToolPath ignored), for scripted checks.
    #[arg(long)]
    hold: bool,
    /// Leave the drives disabled until an EnableHold RtCommand arrives (how the systemd unit
    /// starts it: a restart never brings the robot into motion by itself).
    #[arg(long)]
    wait_enable: bool,
    /// SCHED_FIFO priority (default: the map's rt.priority); 0 keeps the default scheduler.
    #[arg(long)]
    priority: Option<i32>,
    /// CPU to pin the loop to (default: the map's rt.cpu).
    #[arg(long)]
    cpu: Option<usize>,
    /// Consecutive deadline overruns that are a fault (default: the map's
    /// rt.max_consecutive_overruns). The demo raises it on a virtual machine, whose host stalls
    /// the guest for several milliseconds now and then.
    #[arg(long)]
    max_consecutive_overruns: Option<u32>,
    /// Cycles without feedback from a drive that are a FeedbackTimeout (default: the map's
    /// rt.feedback_timeout_cycles). The demo raises it on a virtual machine, where the emulated
    /// drives share a CPU that the host stalls for several milliseconds.
    #[arg(long)]
    feedback_timeout_cycles: Option<u32>,
    /// Prefix of every service name (to run beside another stack, e.g. in tests).
    #[arg(long, default_value = "")]
    service_prefix: String,
    /// Print the loop summary as JSON to stdout at exit.
    #[arg(long)]
    json: bool,
}

/// Where the drives are: one of the library's CAN transports, or emulated in this process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Can(TransportKind),
    Memory,
}

impl Transport {
    /// Every `--transport` value: parsing and the error message both come from this list, so a
    /// transport cannot be accepted without being named.
    fn all() -> impl Iterator<Item = (&'static str, Transport)> {
        TransportKind::ALL
            .into_iter()
            .map(|k| (k.name(), Transport::Can(k)))
            .chain([("memory", Transport::Memory)])
    }

    fn parse(s: &str) -> Result<Self> {
        match Transport::all().find(|(name, _)| *name == s) {
            Some((_, t)) => Ok(t),
            None => bail!(
                "--transport: unknown transport `{s}` (expected {})",
                alternatives(Transport::all().map(|(name, _)| name))
            ),
        }
    }
}

static SHUTDOWN: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    SHUTDOWN.store(true, Ordering::Relaxed);
}

fn install_signal_handlers() -> Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: `on_signal` is an extern "C" fn that only stores to an atomic, which is
        // async-signal-safe; installing it has no other precondition.
        let prev = unsafe { libc::signal(sig, on_signal as *const () as libc::sighandler_t) };
        if prev == libc::SIG_ERR {
            bail!("cannot install the handler for signal {sig}");
        }
    }
    Ok(())
}

fn drain(mut log: LogConsumer, done: Arc<AtomicBool>) {
    loop {
        let mut any = false;
        while let Some(r) = log.pop() {
            eprintln!("rt_control: {r}");
            any = true;
        }
        if done.load(Ordering::Acquire) && !any {
            if log.dropped() > 0 {
                eprintln!("rt_control: {} log records dropped", log.dropped());
            }
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

fn main() {
    if let Err(e) = run() {
        let mut line = format!("rt_control: {e}");
        for cause in e.chain().skip(1) {
            line.push_str(&format!(": {cause}"));
        }
        eprintln!("{line}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = hw_config::cli::parse_or_exit::<Args>("rt_control");
    // Before anything is opened, like every other bad option.
    let transport = Transport::parse(&args.transport)?;
    let mut map = match &args.map {
        Some(p) => HardwareMap::load(p).with_context(|| format!("hardware map {}", p.display()))?,
        None => HardwareMap::default_map(),
    };
    if let Some(n) = args.max_consecutive_overruns {
        if n == 0 {
            bail!("--max-consecutive-overruns must be at least 1, got 0");
        }
        map.rt.max_consecutive_overruns = n;
    }
    if let Some(n) = args.feedback_timeout_cycles {
        if n == 0 {
            bail!("--feedback-timeout-cycles must be at least 1, got 0");
        }
        map.rt.feedback_timeout_cycles = n;
    }
    let robot = map.robot().context("robot model")?;
    map.validate(&robot).context("hardware map")?;
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be a positive number of seconds, got {d}");
        }
    }
    let priority = args.priority.unwrap_or(map.rt.priority);
    if !(0..=99).contains(&priority) {
        bail!("--priority must be 0..=99, got {priority}");
    }
    let cpu = args.cpu.or(map.rt.cpu);
    let period_ns = u64::from(map.rt.period_us) * 1000;
    let options = LoopOptions {
        period_ns,
        cycles: args.duration.map(|d| (d * 1e9 / period_ns as f64) as u64),
        stop_grace_cycles: 10_000_000_000 / period_ns.max(1),
        realtime: false,
    };
    install_signal_handlers()?;
    let (producer, consumer) = log_ring(4096);
    let done = Arc::new(AtomicBool::new(false));
    let drainer = {
        let done = done.clone();
        std::thread::spawn(move || drain(consumer, done))
    };
    let startup = Startup {
        hold: args.hold,
        wait_enable: args.wait_enable,
    };
    let prefix = args.service_prefix.clone();
    // The publisher thread owns the output ports (an iceoryx2 loan allocates, so none happens
    // on the loop thread). Its ports exist before the loop starts, or rt_control does not.
    let (mut outbox, mut inbox) = outgoing_ring();
    let publisher_done = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<()>>();
    let publisher = {
        let done = publisher_done.clone();
        let prefix = prefix.clone();
        std::thread::Builder::new()
            .name("rt_control-publisher".into())
            .stack_size(8 << 20)
            .spawn(move || {
                let opened = OutputPorts::open_with_node("rt_control_publisher", &prefix)
                    .context("iceoryx2 output ports");
                let (_node, ports) = match opened {
                    Ok(p) => {
                        let _ = ready_tx.send(Ok(()));
                        p
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return None;
                    }
                };
                Some(run_publisher(&ports, &mut inbox, period_ns, &done))
            })
            .context("spawning the publisher thread")?
    };
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(e),
        Err(_) => bail!("the publisher thread ended before opening its ports"),
    }
    let request = RtRequest {
        priority: (priority > 0).then_some(priority),
        cpu,
        lock_memory: true,
    };
    // Everything real-time (drives, input ports, controller) is built on the loop thread
    // itself: iceoryx2 ports stay on the thread that created them, and all of it exists before
    // the first cycle.
    let rt = std::thread::Builder::new()
        .name("rt_control-loop".into())
        .stack_size(8 << 20)
        .spawn(move || -> Result<LoopSummary> {
            let report = prepare_thread(&request);
            for w in &report.warnings {
                eprintln!("rt_control: warning: {w}");
            }
            let options = LoopOptions {
                realtime: report.fifo,
                ..options
            };
            let (_node, ports) =
                InputPorts::open_with_node("rt_control", &prefix).context("iceoryx2 ports")?;
            let outbox = &mut outbox;
            match transport {
                Transport::Memory => {
                    eprintln!("rt_control: transport memory: emulated drives in this process");
                    let rig = EmulatedRig::new(&map).context("emulated drives")?;
                    go(
                        &map,
                        &robot,
                        rig,
                        (&ports, outbox),
                        &options,
                        startup,
                        producer,
                    )
                }
                Transport::Can(kind) => {
                    if kind == TransportKind::Shm {
                        eprintln!(
                            "rt_control: transport shm: shared-memory stand-in for CAN \
                             (no kernel CAN here)"
                        );
                    }
                    let transports = AnyTransport::open_map(kind, &map, "rt_control")?;
                    let drives = DriveSet::new(&map, transports).context("drives")?;
                    go(
                        &map,
                        &robot,
                        drives,
                        (&ports, outbox),
                        &options,
                        startup,
                        producer,
                    )
                }
            }
        })
        .context("spawning the loop thread")?;
    let result = rt
        .join()
        .map_err(|_| anyhow::anyhow!("the loop thread panicked"))?;
    publisher_done.store(true, Ordering::Release);
    let published = publisher.join().ok().flatten();
    done.store(true, Ordering::Release);
    let _ = drainer.join();
    if let Some(p) = published {
        if p.errors > 0 {
            eprintln!(
                "rt_control: warning: iceoryx2 refused {} of {} messages",
                p.errors,
                p.errors + p.published
            );
        }
    }
    let summary = result?;
    eprintln!(
        "rt_control: {} cycles, {} overruns (longest run {}), {} skipped, {} faults; \
         longest cycle {:.0} us (cycle {}), latest wake-up {:.0} us (cycle {}); longest \
         input poll {:.0} us (cycle {}), update {:.0} us (cycle {}), publish {:.0} us (cycle {})",
        summary.cycles,
        summary.overruns,
        summary.max_consecutive_overruns,
        summary.skipped,
        summary.faults,
        summary.worst_compute.us,
        summary.worst_compute.cycle,
        summary.worst_lateness.us,
        summary.worst_lateness.cycle,
        summary.worst_inputs.us,
        summary.worst_inputs.cycle,
        summary.worst_update.us,
        summary.worst_update.cycle,
        summary.worst_publish.us,
        summary.worst_publish.cycle
    );
    if args.json {
        println!(
            "{{\"cycles\": {}, \"overruns\": {}, \"max_consecutive_overruns\": {}, \"skipped\": {}, \"faults\": {}, \"publish_errors\": {}, \"bad_inputs\": {}, \"worst_compute_us\": {:.1}, \"worst_compute_cycle\": {}, \"worst_lateness_us\": {:.1}, \"worst_lateness_cycle\": {}}}",
            summary.cycles,
            summary.overruns,
            summary.max_consecutive_overruns,
            summary.skipped,
            summary.faults,
            summary.publish_errors,
            summary.bad_inputs,
            summary.worst_compute.us,
            summary.worst_compute.cycle,
            summary.worst_lateness.us,
            summary.worst_lateness.cycle
        );
    }
    Ok(())
}

/// How the controller starts (command-line flags).
#[derive(Debug, Clone, Copy)]
struct Startup {
    hold: bool,
    wait_enable: bool,
}

fn go<D: Drives>(
    map: &HardwareMap,
    robot: &urdf_rs::Robot,
    drives: D,
    (ports, outbox): (&InputPorts, &mut RingProducer<Outgoing>),
    options: &LoopOptions,
    startup: Startup,
    log: rt_control::log::LogProducer,
) -> Result<LoopSummary> {
    let mut c = Controller::from_map(map, robot, drives).context("controller")?;
    c.set_log(log);
    if startup.hold {
        c.command(ipc_schema::RtCommandKind::Hold);
    }
    if startup.wait_enable {
        c.wait_for_enable();
    }
    Ok(run_loop(
        &mut c,
        Some(ports),
        Some(outbox),
        options,
        &SHUTDOWN,
        None,
    ))
}
