//! `rodyman bench loop`: the 1 kHz loop as it runs: a real-time thread (mlockall, SCHED_FIFO
//! where permitted, optional CPU pinning) waking with `clock_nanosleep(TIMER_ABSTIME)` on an
//! absolute schedule and running the controller on the in-process CANopen rig (real codec and
//! master, emulated CiA 402 drives over memory buses) while it tracks a rolling-pin path.
//! Baseline measured in the same run: the same thread and schedule doing no work, i.e. what the
//! kernel's wake-up alone costs on this machine.

use anyhow::{Context, Result};
use clap::Parser;
use hw_config::map::HardwareMap;
use ipc_schema::{PathPhase, PinSample, Pose, RtMode, ToolPath, SCHEMA_VERSION, TOOL_PATH_CHUNK};
use rt_control::controller::Controller;
use rt_control::rig::EmulatedRig;
use rt_control::rt::{prepare_thread, RtRequest, Ticker};

#[derive(Debug, Parser)]
struct Args {
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Seconds of each phase (baseline, then the controller).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// SCHED_FIFO priority (default: the map's); 0 for the default scheduler.
    #[arg(long)]
    priority: Option<i32>,
    /// CPU to pin the loop to (default: the map's rt.cpu).
    #[arg(long)]
    cpu: Option<usize>,
    /// Hardware map (TOML); the embedded default when omitted.
    #[arg(long)]
    map: Option<std::path::PathBuf>,
}

#[derive(Debug, Default)]
struct Phase {
    lateness_us: Vec<f64>,
    compute_us: Vec<f64>,
    overruns: u64,
    max_consecutive: u64,
    skipped: u64,
    faults: u64,
    tracking_cycles: u64,
}

/// A back-and-forth pass of the pin along x (4 cm at up to 4 cm/s), `n` samples.
fn pass_path(start: &Pose, n: usize) -> Vec<Box<ToolPath>> {
    let mut chunks = Vec::new();
    let mut first = 0;
    while first < n {
        let len = (n - first).min(TOOL_PATH_CHUNK);
        let mut c = Box::new(ToolPath {
            version: SCHEMA_VERSION,
            n_samples: len as u32,
            path_id: 1,
            first_index: first as u64,
            path_len: n as u64,
            action_index: 0,
            phase: [PathPhase::Primitive.code(); TOOL_PATH_CHUNK],
            samples: [PinSample::default(); TOOL_PATH_CHUNK],
            timestamp_ns: 0,
        });
        for k in 0..len {
            let t = (first + k) as f64 * 1e-3;
            let w = 1.0;
            let mut pose = *start;
            pose.position[0] += 0.02 * (1.0 - (w * t).cos());
            c.samples[k] = PinSample {
                pose,
                linear_velocity: [0.02 * w * (w * t).sin(), 0.0, 0.0],
                angular_velocity: [0.0; 3],
            };
        }
        chunks.push(c);
        first += len;
    }
    chunks
}

fn baseline(cycles: usize, period_ns: u64) -> Phase {
    let mut p = Phase {
        lateness_us: Vec::with_capacity(cycles),
        compute_us: Vec::with_capacity(cycles),
        ..Phase::default()
    };
    let mut ticker = Ticker::new(period_ns);
    for _ in 0..cycles {
        let w = ticker.wait();
        let end = ipc_schema::monotonic_ns();
        ticker.finish_cycle_at(end);
        p.lateness_us.push(w.lateness_ns as f64 * 1e-3);
        p.compute_us
            .push(end.saturating_sub(w.now_ns) as f64 * 1e-3);
    }
    p.overruns = ticker.overruns();
    p.max_consecutive = ticker.max_consecutive_overruns();
    p.skipped = ticker.skipped();
    p
}

fn controlled(map: &HardwareMap, cycles: usize, period_ns: u64) -> Result<Phase> {
    let robot = map.robot().context("robot model")?;
    let robot = &robot;
    let rig = EmulatedRig::new(map).context("emulated drives")?;
    let mut c = Controller::from_map(map, robot, rig).context("controller")?;
    let mut p = Phase {
        lateness_us: Vec::with_capacity(cycles),
        compute_us: Vec::with_capacity(cycles),
        ..Phase::default()
    };
    c.start();
    // Bring-up is not measured: walk the drives up to Holding first (same thread, same clock).
    let mut ticker = Ticker::new(period_ns);
    while c.mode() != RtMode::Holding {
        let w = ticker.wait();
        c.update(w.now_ns, period_ns);
        if c.cycle() > 10_000 {
            anyhow::bail!(
                "the emulated drives did not come up (fault {:?})",
                c.fault()
            );
        }
    }
    let chunks = pass_path(&c.robot_state().pin_measured, cycles + 1000);
    let mut next = 0;
    let mut ticker = Ticker::new(period_ns);
    for _ in 0..cycles {
        let w = ticker.wait();
        if next < chunks.len() && c.robot_state().tool_path_buffered < 500 {
            let _ = c.push_tool_path(&chunks[next]);
            next += 1;
        }
        let status = c.update(w.now_ns, period_ns);
        let end = ipc_schema::monotonic_ns();
        let consecutive = ticker.finish_cycle_at(end);
        // Overruns are counted, not turned into a fault: the benchmark measures, it does not stop.
        let _ = consecutive;
        if status.mode == RtMode::Tracking {
            p.tracking_cycles += 1;
        }
        p.lateness_us.push(w.lateness_ns as f64 * 1e-3);
        p.compute_us
            .push(end.saturating_sub(w.now_ns) as f64 * 1e-3);
    }
    p.overruns = ticker.overruns();
    p.max_consecutive = ticker.max_consecutive_overruns();
    p.skipped = ticker.skipped();
    p.faults = c.faults_raised();
    Ok(p)
}

fn phase_json(p: &Phase) -> serde_json::Value {
    let j = crate::bench::stats::summarize(&p.lateness_us);
    let c = crate::bench::stats::summarize(&p.compute_us);
    serde_json::json!({
        "cycles": p.lateness_us.len(),
        "wakeup_jitter_us": {"p50": j.p50, "p90": j.p90, "p99": j.p99, "p999": j.p999, "max": j.max, "mean": j.mean},
        "compute_us": {"p50": c.p50, "p90": c.p90, "p99": c.p99, "p999": c.p999, "max": c.max, "mean": c.mean},
        "missed_deadlines": p.overruns,
        "max_consecutive_missed": p.max_consecutive,
        "skipped_periods": p.skipped,
        "faults": p.faults,
        "tracking_cycles": p.tracking_cycles,
    })
}

/// Entry point.
pub fn run(args: &[String]) -> Result<()> {
    let a: Args = crate::cli::parse("bench loop", args)?;
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0) {
        anyhow::bail!("--seconds must be in (0, 3600], got {}", a.seconds);
    }
    let map = match &a.map {
        Some(p) => HardwareMap::load(p).with_context(|| format!("hardware map {}", p.display()))?,
        None => HardwareMap::default_map(),
    };
    let priority = a.priority.unwrap_or(map.rt.priority);
    if !(0..=99).contains(&priority) {
        anyhow::bail!("--priority must be 0..=99, got {priority}");
    }
    let request = RtRequest {
        priority: (priority > 0).then_some(priority),
        cpu: a.cpu.or(map.rt.cpu),
        lock_memory: true,
    };
    let period_ns = u64::from(map.rt.period_us) * 1000;
    let cycles = (a.seconds * 1e9 / period_ns as f64) as usize;
    let handle = std::thread::Builder::new()
        .name("bench-loop".into())
        .stack_size(8 << 20)
        .spawn(
            move || -> Result<(rt_control::rt::RtSetupReport, Phase, Phase)> {
                let report = prepare_thread(&request);
                let base = baseline(cycles, period_ns);
                let ctl = controlled(&map, cycles, period_ns)?;
                Ok((report, base, ctl))
            },
        )
        .context("spawning the loop thread")?;
    let (report, base, ctl) = handle
        .join()
        .map_err(|_| anyhow::anyhow!("the loop thread panicked"))??;
    for w in &report.warnings {
        eprintln!("bench loop: warning: {w}");
    }
    let out = serde_json::json!({
        "transport": "memory (in-process CANopen rig: DriveSet + emulated CiA 402 drives)",
        "emulated_hardware": true,
        "native": true,
        "period_us": period_ns / 1000,
        "sched_fifo": report.fifo,
        "memory_locked": report.memory_locked,
        "pinned": report.pinned,
        "controller": phase_json(&ctl),
        "baseline_empty_loop": phase_json(&base),
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        let show = |name: &str, p: &Phase| {
            let j = crate::bench::stats::summarize(&p.lateness_us);
            let c = crate::bench::stats::summarize(&p.compute_us);
            println!(
                "{name:<10} jitter p50 {:6.1} p99 {:7.1} max {:8.1} us | compute p50 {:5.1} p99 {:6.1} max {:7.1} us | missed {} (skipped {})",
                j.p50, j.p99, j.max, c.p50, c.p99, c.max, p.overruns, p.skipped
            );
        };
        println!(
            "SCHED_FIFO {}, memory locked {}, pinned {}",
            report.fifo, report.memory_locked, report.pinned
        );
        show("baseline", &base);
        show("controller", &ctl);
    }
    Ok(())
}
