//! `rodyman bench loop`: the 1 kHz loop as it runs: a real-time thread (mlockall, SCHED_FIFO
//! where permitted, optional CPU pinning) waking with `clock_nanosleep(TIMER_ABSTIME)` on an
//! absolute schedule and running the controller while it tracks a rolling-pin path, against the
//! CiA 402 drives over one of three media (`--transport`):
//!
//! * `memory` (default): the in-process CANopen rig (real codec and master, emulated drives on
//!   memory buses);
//! * `socketcan`: the map's interfaces (vcan under `rodyman hil`), the emulator `rodyman drives`
//!   in a child process, as rt_control runs against it;
//! * `shm`: the same over the shared-memory CAN stand-in (bus names made unique per process, so
//!   that a demo or test on the machine never shares them).
//!
//! Baseline measured in the same run: the same thread and schedule doing no work, i.e. what the
//! kernel's wake-up alone costs on this machine (before the drives process starts).
//!
//! `--vm` then runs the same over vcan inside the emulated VM (`rodyman hil --force-vm`) and puts
//! its figures under `"vcan_vm"`, marked emulated; see [`vm_run`].

use std::collections::VecDeque;
use std::io::{BufRead, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Parser;
use hw_config::map::HardwareMap;
use ipc_schema::{PathPhase, PinSample, Pose, RtMode, ToolPath, SCHEMA_VERSION, TOOL_PATH_CHUNK};
use rt_control::can::{AnyTransport, DriveSet, TransportKind};
use rt_control::controller::Controller;
use rt_control::hardware::Drives;
use rt_control::rig::EmulatedRig;
use rt_control::rt::{prepare_thread, RtRequest, Ticker};
use serde_json::{json, Value};

#[derive(Debug, Parser)]
#[command(
    about = "The control loop's wake-up jitter, compute time and missed deadlines against an empty loop"
)]
struct Args {
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Seconds of each phase (baseline, then the controller).
    // Negative numbers parsed as values, so that `--seconds -3` is refused for its range.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    seconds: f64,
    /// SCHED_FIFO priority (default: the map's); 0 for the default scheduler.
    #[arg(long)]
    priority: Option<i32>,
    /// CPU to pin the loop to (default: the map's rt.cpu).
    #[arg(long)]
    cpu: Option<usize>,
    /// Hardware map (TOML); the embedded default when omitted.
    #[arg(long)]
    map: Option<PathBuf>,
    /// Drives: `memory` (emulated CiA 402 drives in this process on memory buses), `socketcan`
    /// (the map's interfaces, e.g. vcan under `rodyman hil`) or `shm` (the shared-memory CAN
    /// stand-in). With socketcan and shm the emulator `rodyman drives` runs as a child process.
    #[arg(long, default_value = "memory")]
    transport: String,
    /// After the run here, run the loop again over vcan inside the emulated VM (`rodyman hil
    /// --force-vm`: virtme-ng, qemu TCG without KVM) with `--transport socketcan`, the map at a
    /// 5 ms cycle with widened tolerances (emulation cannot hold 1 ms). Its figures go under
    /// "vcan_vm", marked emulated; the figures of this machine stay at the top level. Boots a VM:
    /// minutes.
    #[arg(long)]
    vm: bool,
    /// Also write the JSON to FILE (how `--vm` gets the figures out of the VM, whose console
    /// shares stdout).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

#[derive(Debug, Default, Clone)]
struct Phase {
    lateness_us: Vec<f64>,
    compute_us: Vec<f64>,
    overruns: u64,
    max_consecutive: u64,
    skipped: u64,
    faults: u64,
    tracking_cycles: u64,
}

/// Where the drives are.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Transport {
    Memory,
    Can(TransportKind),
}

impl Transport {
    fn parse(s: &str) -> Result<Transport> {
        Ok(match s {
            "memory" => Transport::Memory,
            "socketcan" => Transport::Can(TransportKind::SocketCan),
            "shm" => Transport::Can(TransportKind::Shm),
            other => {
                bail!(
                    "--transport: unknown transport `{other}` (expected memory, socketcan or shm)"
                )
            }
        })
    }

    fn name(self) -> &'static str {
        match self {
            Transport::Memory => "memory",
            Transport::Can(TransportKind::SocketCan) => "socketcan",
            Transport::Can(TransportKind::Shm) => "shm",
        }
    }
}

/// A back-and-forth pass of the pin along x (4 cm at up to 2 cm/s), `n` samples `period_s` apart.
fn pass_path(start: &Pose, n: usize, period_s: f64) -> Vec<Box<ToolPath>> {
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
            // One sample per cycle: sampled at the map's period, the pass keeps its speed in
            // real time at 5 ms (the VM) as at 1 ms.
            let t = (first + k) as f64 * period_s;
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

/// Seconds the drives may take to reach Holding (SDO set-up of 18 drives over a real transport,
/// slower still in the emulated VM).
const BRING_UP_S: f64 = 60.0;

fn controlled<D: Drives>(
    map: &HardwareMap,
    drives: D,
    cycles: usize,
    period_ns: u64,
) -> Result<Phase> {
    let robot = map.robot().context("robot model")?;
    let robot = &robot;
    let mut c = Controller::from_map(map, robot, drives).context("controller")?;
    let mut p = Phase {
        lateness_us: Vec::with_capacity(cycles),
        compute_us: Vec::with_capacity(cycles),
        ..Phase::default()
    };
    c.start();
    // Bring-up is not measured: walk the drives up to Holding first (same thread, same clock).
    let bring_up_cycles = (BRING_UP_S * 1e9 / period_ns as f64) as u64;
    let mut ticker = Ticker::new(period_ns);
    while c.mode() != RtMode::Holding {
        let w = ticker.wait();
        c.update(w.now_ns, period_ns);
        if c.mode() == RtMode::Fault {
            bail!("the drives did not come up: fault {:?}", c.fault());
        }
        if c.cycle() > bring_up_cycles {
            bail!(
                "the drives did not come up within {BRING_UP_S} s (mode {:?}, fault {:?})",
                c.mode(),
                c.fault()
            );
        }
    }
    let chunks = pass_path(
        &c.robot_state().pin_measured,
        cycles + 1000,
        period_ns as f64 * 1e-9,
    );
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
        // Overruns are counted, not turned into a fault: the benchmark measures, it does not stop.
        let _ = ticker.finish_cycle_at(end);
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

fn timed_json((p, steal): &Timed<Phase>) -> Value {
    let mut v = phase_json(p);
    v["host_steal_ms"] = json!(steal);
    v
}

fn phase_json(p: &Phase) -> Value {
    let j = crate::bench::stats::summarize(&p.lateness_us);
    let c = crate::bench::stats::summarize(&p.compute_us);
    json!({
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

/// The drive emulator `rodyman drives` as a child process. Dropping it kills and reaps it, so
/// that no error path leaves it running.
struct DrivesChild {
    child: Option<std::process::Child>,
    pid: u32,
    fifo: bool,
    ready: mpsc::Receiver<()>,
    stderr_tail: Arc<Mutex<VecDeque<String>>>,
    stdout: Option<std::thread::JoinHandle<String>>,
}

impl DrivesChild {
    fn spawn(exe: &Path, transport: &str, map: &Path) -> Result<DrivesChild> {
        let fifo = crate::cmd::drives::emulator_fifo_permitted();
        let mut cmd = if fifo {
            let mut c = Command::new("chrt");
            c.args(["-f", crate::cmd::drives::EMULATOR_PRIORITY])
                .arg(exe);
            c
        } else {
            Command::new(exe)
        };
        cmd.args(["drives", "--transport", transport, "--map"])
            .arg(map)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = cmd
            .spawn()
            .with_context(|| format!("cannot start {} drives", exe.display()))?;
        let pid = child.id();
        let (tx, ready) = mpsc::channel();
        let stderr_tail = Arc::new(Mutex::new(VecDeque::new()));
        if let Some(err) = child.stderr.take() {
            let tail = stderr_tail.clone();
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(err).lines() {
                    let Ok(line) = line else { break };
                    if line.starts_with("drives: emulating") {
                        let _ = tx.send(());
                    }
                    let mut t = tail.lock().unwrap_or_else(|e| e.into_inner());
                    if t.len() == 20 {
                        t.pop_front();
                    }
                    t.push_back(line);
                }
            });
        }
        let stdout = child.stdout.take().map(|mut o| {
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = o.read_to_string(&mut s);
                s
            })
        });
        Ok(DrivesChild {
            child: Some(child),
            pid,
            fifo,
            ready,
            stderr_tail,
            stdout,
        })
    }

    fn last_stderr_line(&self) -> String {
        let t = self.stderr_tail.lock().unwrap_or_else(|e| e.into_inner());
        t.back().cloned().unwrap_or_default()
    }

    /// Waits for the "drives: emulating" line: its buses are open from then on.
    fn wait_ready(&mut self, timeout: Duration) -> Result<()> {
        let t0 = Instant::now();
        loop {
            match self.ready.recv_timeout(Duration::from_millis(100)) {
                Ok(()) => return Ok(()),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                // Stderr closed: the child is exiting; its status says how.
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    std::thread::sleep(Duration::from_millis(100))
                }
            }
            if let Some(child) = self.child.as_mut() {
                if let Some(st) = child.try_wait().context("waiting for rodyman drives")? {
                    // Give the reader the last lines.
                    std::thread::sleep(Duration::from_millis(100));
                    bail!(
                        "rodyman drives exited before emulating ({st}): {}",
                        self.last_stderr_line()
                    );
                }
            }
            if t0.elapsed() > timeout {
                bail!(
                    "rodyman drives did not start emulating within {:.0} s (last line: {})",
                    timeout.as_secs_f64(),
                    self.last_stderr_line()
                );
            }
        }
    }

    /// Stops it with SIGINT (it prints its summary then), SIGKILL after 10 s; reaps it and
    /// returns what it reported.
    fn stop(mut self) -> Result<Value> {
        let Some(mut child) = self.child.take() else {
            bail!("rodyman drives already reaped");
        };
        // SAFETY: kill(2) of our own child, which is not reaped yet (its pid cannot be reused).
        unsafe { libc::kill(self.pid as libc::pid_t, libc::SIGINT) };
        let t0 = Instant::now();
        let status = loop {
            if let Some(st) = child.try_wait().context("waiting for rodyman drives")? {
                break Some(st);
            }
            if t0.elapsed() > Duration::from_secs(10) {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let stdout = self
            .stdout
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        let summary: Value = serde_json::from_str(stdout.trim()).unwrap_or(Value::Null);
        let buses: Vec<Value> = summary["buses"]
            .as_array()
            .map(|b| {
                b.iter()
                    .map(|b| {
                        json!({"name": b["name"], "medium": b["medium"], "tx_frames": b["tx_frames"],
                               "tx_errors": b["tx_errors"], "rx_ignored": b["rx_ignored"]})
                    })
                    .collect()
            })
            .unwrap_or_default();
        let enabled = summary["drives"].as_array().map(|d| {
            d.iter()
                .filter(|d| d["state"].as_str() == Some("operation_enabled"))
                .count()
        });
        Ok(json!({
            "pid": self.pid,
            "sched_fifo_priority": if self.fifo { Some(70) } else { None },
            "exit": match status {
                Some(st) => st.to_string(),
                None => "killed (SIGINT not answered in 10 s)".into(),
            },
            "drives": summary["drives"].as_array().map(Vec::len),
            "drives_operation_enabled_at_stop": enabled,
            "buses": buses,
        }))
    }
}

impl Drop for DrivesChild {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The map with its bus names made unique to this process, for the shared-memory stand-in
/// (services `rodyman/canbus/<bus name>`): another stack on the machine keeps its buses.
fn private_bus_names(map: &HardwareMap) -> HardwareMap {
    let mut map = map.clone();
    let tag = format!("bench{}", std::process::id());
    for b in map.buses.iter_mut() {
        let old = b.name.clone();
        b.name = format!("{tag}_{old}");
        for d in map.drives.iter_mut().filter(|d| d.bus == old) {
            d.bus = b.name.clone();
        }
    }
    map
}

fn transport_detail(t: Transport, map: &HardwareMap) -> String {
    match t {
        Transport::Memory => {
            "memory (in-process CANopen rig: DriveSet + emulated CiA 402 drives)".into()
        }
        Transport::Can(TransportKind::SocketCan) => format!(
            "socketcan ({}): DriveSet here, CiA 402 emulator `rodyman drives` in a child process",
            map.buses
                .iter()
                .map(|b| b.interface.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        Transport::Can(TransportKind::Shm) => {
            "shm (shared-memory CAN stand-in, not CAN): DriveSet \
             here, CiA 402 emulator `rodyman drives` in a child process"
                .into()
        }
    }
}

type LoopResult = Result<(rt_control::rt::RtSetupReport, Timed<Phase>, Timed<Phase>)>;

/// A phase's result and the milliseconds the host took from the loop's CPU meanwhile (where the
/// loop is pinned and `/proc/stat` tells): on a virtual machine most missed deadlines are that,
/// and a published figure should say how much of it there was (crate::demo::steal).
type Timed<T> = (T, Option<f64>);

fn with_steal<T>(cpu: Option<usize>, f: impl FnOnce() -> T) -> Timed<T> {
    let clock = cpu.and_then(|c| crate::demo::steal::StealClock::start(c).ok());
    let out = f();
    (out, clock.and_then(|c| c.elapsed_ms().ok()))
}

/// One measurement on this machine (baseline, then the controller), as the JSON object of
/// `bench loop --json` without "vcan_vm".
fn measure(
    map: &HardwareMap,
    transport: Transport,
    request: RtRequest,
    seconds: f64,
) -> Result<Value> {
    let period_ns = u64::from(map.rt.period_us) * 1000;
    let cycles = (seconds * 1e9 / period_ns as f64) as usize;
    if cycles == 0 {
        bail!(
            "--seconds {seconds} is shorter than one period ({} us)",
            map.rt.period_us
        );
    }
    let map = match transport {
        Transport::Can(TransportKind::Shm) => private_bus_names(map),
        _ => map.clone(),
    };
    // The drives process reads the same map (with the private bus names) from a file.
    let tmp = tempfile::Builder::new()
        .prefix("rodyman-bench-loop.")
        .tempdir()
        .context("temporary directory")?;
    let map_path = tmp.path().join("map.toml");
    std::fs::write(&map_path, map.to_toml_string())
        .with_context(|| format!("writing {}", map_path.display()))?;
    let detail = transport_detail(transport, &map);

    // The loop thread tells when its baseline is done (so that the drives process does not load
    // the machine during it), then waits for the drives to be up before opening its buses.
    let (baseline_done, baseline_rx) = mpsc::channel::<()>();
    let (go_tx, go) = mpsc::channel::<std::result::Result<(), String>>();
    let thread_map = map.clone();
    let handle = std::thread::Builder::new()
        .name("bench-loop".into())
        .stack_size(8 << 20)
        .spawn(move || -> LoopResult {
            let map = thread_map;
            let report = prepare_thread(&request);
            let steal_cpu = request.cpu.filter(|_| report.pinned);
            let base = with_steal(steal_cpu, || baseline(cycles, period_ns));
            let ctl = match transport {
                Transport::Memory => {
                    let rig = EmulatedRig::new(&map).context("emulated drives")?;
                    let (ctl, steal) =
                        with_steal(steal_cpu, || controlled(&map, rig, cycles, period_ns));
                    (ctl?, steal)
                }
                Transport::Can(kind) => {
                    let _ = baseline_done.send(());
                    match go.recv() {
                        Ok(Ok(())) => {}
                        Ok(Err(why)) => bail!("{why}"),
                        Err(_) => bail!("the drives process was not started"),
                    }
                    // Built on this thread: the stand-in's iceoryx2 ports stay on the thread
                    // that created them.
                    let transports = AnyTransport::open_map(kind, &map, "bench_loop")?;
                    let drives = DriveSet::new(&map, transports).context("drives")?;
                    let (ctl, steal) =
                        with_steal(steal_cpu, || controlled(&map, drives, cycles, period_ns));
                    (ctl?, steal)
                }
            };
            Ok((report, base, ctl))
        })
        .context("spawning the loop thread")?;

    let mut drives = None;
    if let Transport::Can(_) = transport {
        // A closed channel means the thread failed before its baseline ended: join says why.
        if baseline_rx.recv().is_ok() {
            let started = std::env::current_exe()
                .context("the path of this executable")
                .and_then(|exe| DrivesChild::spawn(&exe, transport.name(), &map_path))
                .and_then(|mut d| {
                    d.wait_ready(Duration::from_secs(60))?;
                    Ok(d)
                });
            match started {
                Ok(d) => {
                    drives = Some(d);
                    let _ = go_tx.send(Ok(()));
                }
                Err(e) => {
                    let _ = go_tx.send(Err(format!("{e:#}")));
                }
            }
        }
    }
    let joined = handle.join();
    // The drives process ends here whatever the loop gave (Drop kills it on the `?` paths).
    let drives_json = match drives {
        Some(d) => Some(d.stop()?),
        None => None,
    };
    let (report, base, ctl) = joined.map_err(|_| anyhow::anyhow!("the loop thread panicked"))??;
    for w in &report.warnings {
        eprintln!("bench loop: warning: {w}");
    }
    let hil_mode = std::env::var("RODYMAN_HIL_MODE").ok();
    let in_vm = hil_mode.as_deref() == Some("vm");
    Ok(json!({
        "transport": transport.name(),
        "transport_detail": detail,
        "emulated_hardware": true,
        // Inside `rodyman hil`'s VM the timings are an emulated machine's, not this hardware's.
        "native": !in_vm,
        "hil_mode": hil_mode,
        "kernel": std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default().trim(),
        "period_us": period_ns / 1000,
        "sched_fifo": report.fifo,
        "memory_locked": report.memory_locked,
        "pinned": report.pinned,
        "controller": timed_json(&ctl),
        "baseline_empty_loop": timed_json(&base),
        "drives_process": drives_json,
    }))
}

/// The map as run in the VM, by `bench loop --vm` and the HIL tracking test
/// (tests/tests/hil_tracking.rs): qemu TCG without KVM (about 2.5x slower than real time, vCPUs
/// descheduled for up to ~100 ms by a loaded host) cannot hold 1 ms, so the cycle is 5 ms, with
/// 100 consecutive overruns (seen: 28 in a row, 140 ms, faulted a run holding after the path)
/// and ToolPath stale after 100 cycles. The feedback timeout is 200 cycles (1 s): on a host
/// stealing CPU the VM ran 2.5x slower than usual (a 180 s run against 60-70 s), rt_control
/// overran 68-74 % of its cycles at the higher priority, and the emulated drives, starved, went
/// 60 cycles (300 ms) without an answer in both runs of a local CI (2026-12-21). Silent drives
/// are still caught, a second later; their detection is tested natively in rt_control's tests
/// at the shipped map's 10 cycles. The neck is slowed to 0.1 rad/s: it is the one joint that
/// moves at its limit (pointing at the plate while holding), and a position jump is judged
/// against that limit. In the VM its frames came in backlogs up to 24 SYNCs late, which the
/// 3-bit SYNC echo misread by 8 and the jump test called jumps at 1.35 and 0.3 rad/s; the
/// drive set now chains the echo from frame to frame (`JointFeedback::answered_earliest`), and
/// the slower neck keeps the margin wide. The torso and arms keep their limits and the path its
/// speeds.
pub fn vm_map(base: &HardwareMap) -> HardwareMap {
    let mut map = base.clone();
    map.rt.period_us = 5000;
    map.rt.feedback_timeout_cycles = 200;
    map.rt.max_consecutive_overruns = 100;
    map.rt.tool_path_stale_cycles = 100;
    for d in map.drives.iter_mut() {
        if d.joint.starts_with("neck") {
            d.max_velocity = d.max_velocity.min(0.1);
        }
    }
    map
}

/// Runs `bench loop --transport socketcan` for `seconds` per phase over vcan inside the emulated
/// VM (`rodyman hil --force-vm`) with [`vm_map`] of `base`, and returns its JSON with
/// `"emulated": true` and how the VM ran. The VM's output goes to stderr (progress: the boot
/// takes minutes).
pub fn vm_run(base: &HardwareMap, seconds: f64, priority: Option<i32>) -> Result<Value> {
    let exe = std::env::current_exe().context("the path of this executable")?;
    let dir = tempfile::Builder::new()
        .prefix("rodyman-bench-vm.")
        .tempdir()
        .context("temporary directory")?;
    // A snapshot of this binary, in the directory the VM shares: the target directory is shared
    // with other builds, and a binary relinked while the VM pages it in crashed there (SIGSEGV).
    let bin = dir.path().join("bin");
    std::fs::create_dir(&bin).context("temporary directory")?;
    let snap = bin.join("rodyman");
    std::fs::copy(&exe, &snap).with_context(|| format!("copying {}", exe.display()))?;
    let map = vm_map(base);
    let map_path = dir.path().join("map.toml");
    std::fs::write(&map_path, map.to_toml_string())
        .with_context(|| format!("writing {}", map_path.display()))?;
    let out_path = dir.path().join("loop.json");
    // Boot (2 to 4 min under TCG on a loaded host), both phases, the drives' bring-up.
    let vm_timeout = 360.0 + 3.0 * seconds;
    let mut cmd = Command::new(&snap);
    cmd.args(["hil", "--force-vm", "--rwdir"])
        .arg(dir.path())
        .arg("--map")
        .arg(&map_path)
        .arg("--vm-timeout")
        .arg(format!("{vm_timeout:.0}"))
        .arg("--")
        .arg(&snap)
        .args(["bench", "loop", "--transport", "socketcan", "--seconds"])
        .arg(seconds.to_string())
        .arg("--map")
        .arg(&map_path)
        .arg("--out")
        .arg(&out_path);
    if let Some(p) = priority {
        cmd.arg("--priority").arg(p.to_string());
    }
    // Our stdout carries only our JSON or table: the VM's console goes to stderr.
    let to_stderr = {
        use std::os::fd::AsFd;
        std::io::stderr()
            .as_fd()
            .try_clone_to_owned()
            .context("duplicating stderr")?
    };
    cmd.stdin(Stdio::null()).stdout(Stdio::from(to_stderr));
    let t0 = Instant::now();
    let status = cmd
        .status()
        .with_context(|| format!("cannot run {} hil", snap.display()))?;
    let wall = t0.elapsed().as_secs_f64();
    if !status.success() {
        bail!("the VM run failed ({status}, after {wall:.0} s; its output is above on stderr)");
    }
    let text = std::fs::read_to_string(&out_path)
        .with_context(|| format!("the VM run wrote no figures to {}", out_path.display()))?;
    let mut v: Value = serde_json::from_str(&text).context("the VM run's JSON")?;
    if v["hil_mode"].as_str() != Some("vm") {
        bail!(
            "the run did not happen in the VM (RODYMAN_HIL_MODE {})",
            v["hil_mode"]
        );
    }
    v["emulated"] = json!(true);
    v["vm"] = json!({
        "runner": "rodyman hil --force-vm: virtme-ng (vng --disable-kvm)",
        "accelerator": "qemu TCG, software emulation without KVM",
        "kvm": false,
        "kernel": v["kernel"].clone(),
        "vcpus": 2,
        "memory": "1G",
        "wall_seconds": wall,
        "why_period": "TCG emulation cannot hold a 1 ms cycle: the map runs at 5 ms with widened tolerances",
    });
    Ok(v)
}

fn show(name: &str, p: &Value) -> Result<()> {
    let f = |ptr: &str| p.pointer(ptr).and_then(Value::as_f64).unwrap_or(f64::NAN);
    crate::outln!(
        "{name:<10} jitter p50 {:6.1} p99 {:7.1} max {:8.1} us | compute p50 {:5.1} p99 {:6.1} max {:7.1} us | missed {} (skipped {}) of {} cycles | host steal {}",
        f("/wakeup_jitter_us/p50"),
        f("/wakeup_jitter_us/p99"),
        f("/wakeup_jitter_us/max"),
        f("/compute_us/p50"),
        f("/compute_us/p99"),
        f("/compute_us/max"),
        p["missed_deadlines"],
        p["skipped_periods"],
        p["cycles"],
        crate::demo::steal::fmt_ms(p["host_steal_ms"].as_f64()),
    )
}

fn print_text(out: &Value) -> Result<()> {
    crate::outln!(
        "{}, period {} us; SCHED_FIFO {}, memory locked {}, pinned {}",
        out["transport_detail"].as_str().unwrap_or("?"),
        out["period_us"],
        out["sched_fifo"],
        out["memory_locked"],
        out["pinned"]
    )?;
    show("baseline", &out["baseline_empty_loop"])?;
    show("controller", &out["controller"])?;
    if let Some(vm) = out.get("vcan_vm") {
        crate::outln!(
            "over vcan in the VM [emulated: qemu TCG without KVM, kernel {}], period {} us; SCHED_FIFO {}",
            vm["kernel"].as_str().unwrap_or("?"),
            vm["period_us"],
            vm["sched_fifo"]
        )?;
        show("baseline", &vm["baseline_empty_loop"])?;
        show("controller", &vm["controller"])?;
    }
    if let Some(e) = out.get("vcan_vm_error").and_then(Value::as_str) {
        crate::outln!("over vcan in the VM: FAILED: {e}")?;
    }
    Ok(())
}

/// Entry point.
pub fn run(args: &[String]) -> Result<()> {
    let a: Args = crate::cli::parse("bench loop", args)?;
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0) {
        bail!("--seconds must be in (0, 3600], got {}", a.seconds);
    }
    let transport = Transport::parse(&a.transport)?;
    let map = HardwareMap::load_validated(a.map.as_deref()).context("hardware map")?;
    let priority = a.priority.unwrap_or(map.rt.priority);
    if !(0..=99).contains(&priority) {
        bail!("--priority must be 0..=99, got {priority}");
    }
    let request = RtRequest {
        priority: (priority > 0).then_some(priority),
        cpu: a.cpu.or(map.rt.cpu),
        lock_memory: true,
    };
    let mut out = measure(&map, transport, request, a.seconds)?;
    let mut vm_error = None;
    if a.vm {
        eprintln!("bench loop: now the same over vcan in the emulated VM (the boot takes minutes)");
        match vm_run(&map, a.seconds, a.priority) {
            Ok(v) => out["vcan_vm"] = v,
            Err(e) => {
                // The figures of this machine are still printed; the exit code says the VM failed.
                out["vcan_vm_error"] = json!(format!("{e:#}"));
                vm_error = Some(e);
            }
        }
    }
    if let Some(p) = &a.out {
        std::fs::write(p, serde_json::to_string_pretty(&out)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if a.json {
        crate::outln!("{}", serde_json::to_string_pretty(&out)?)?;
    } else {
        print_text(&out)?;
    }
    match vm_error {
        Some(e) => Err(e.context("the run over vcan in the VM")),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transports_parse_and_unknown_ones_are_named() {
        assert_eq!(Transport::parse("memory").unwrap(), Transport::Memory);
        assert_eq!(Transport::parse("shm").unwrap().name(), "shm");
        assert_eq!(Transport::parse("socketcan").unwrap().name(), "socketcan");
        let e = Transport::parse("can").unwrap_err().to_string();
        assert!(e.contains("unknown transport `can`"), "{e}");
    }

    #[test]
    fn private_bus_names_follow_the_drives_and_vm_map_slows_only_the_neck() {
        let base = HardwareMap::default_map();
        let m = private_bus_names(&base);
        for d in &m.drives {
            assert!(m.buses.iter().any(|b| b.name == d.bus), "{}", d.bus);
            assert!(d.bus.starts_with("bench"), "{}", d.bus);
        }
        let v = vm_map(&base);
        assert_eq!(v.rt.period_us, 5000);
        for (a, b) in base.drives.iter().zip(&v.drives) {
            if a.joint.starts_with("neck") {
                assert!(b.max_velocity <= 0.1);
            } else {
                assert_eq!(a.max_velocity, b.max_velocity);
            }
        }
    }

    #[test]
    fn a_phase_reports_the_host_steal_beside_its_figures_or_null_when_unmeasured() {
        let p = Phase {
            lateness_us: vec![10.0, 20.0, 1500.0],
            compute_us: vec![5.0, 6.0, 7.0],
            overruns: 1,
            max_consecutive: 1,
            skipped: 0,
            faults: 0,
            tracking_cycles: 3,
        };
        let v = timed_json(&(p.clone(), Some(40.0)));
        assert_eq!(v["host_steal_ms"], 40.0);
        assert_eq!(v["missed_deadlines"], 1, "{v}");
        assert!(timed_json(&(p, None))["host_steal_ms"].is_null());
    }

    #[test]
    fn the_path_is_sampled_at_the_period() {
        let start = Pose::default();
        let at = |period: f64| {
            let c = pass_path(&start, 10, period);
            c[0].samples[9].pose.position[0]
        };
        // 9 samples of 5 ms = 45 ms of motion, five times the 1 ms path's.
        assert!((at(5e-3) / at(1e-3) - 25.0).abs() < 0.01);
    }
}
