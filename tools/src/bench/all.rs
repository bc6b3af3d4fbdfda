//! `rodyman bench all`: every benchmark kind of the project in one run, each as a subprocess of
//! the same executable with `--json` (so that one kind's crash, allocator or real-time settings do
//! not touch the others), then ONE markdown table and ONE JSON: the machine (CPU, cores, kernel,
//! PREEMPT_RT), every kind's figures with its goal and whether it was met, emulated figures marked
//! as such, and a failed kind reported with the last line of its stderr while the others still run.
//!
//! `--quick` uses short settings (loop 3 s per phase, SPH at the shipped LUT's resolution only,
//! fewer samples elsewhere). `--out DIR` also writes `DIR/bench.md` and `DIR/bench.json`.
//!
//! After the loop kind, the same loop over vcan inside the emulated VM
//! ([`crate::bench::rt_loop::vm_run`], minutes for the boot) goes into the loop's JSON as
//! `"vcan_vm"` and into the table as rows marked emulated. `--skip-vm` leaves it out, and so does
//! a machine where `rodyman hil` cannot run; either way a row says so and why.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use serde::Serialize;
use serde_json::Value;

/// Every kind, in the order they run.
pub const KINDS: [&str; 6] = ["clik", "loop", "ipc", "sph", "perception", "planner"];

#[derive(Parser, Debug)]
#[command(about = "Every benchmark kind in one run: one markdown table and one JSON")]
struct Args {
    /// Print the JSON on stdout (default: the markdown table).
    #[arg(long)]
    json: bool,
    /// Also write DIR/bench.md and DIR/bench.json.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Short settings (a few seconds of loop, SPH at the default resolution only, fewer samples).
    #[arg(long)]
    quick: bool,
    /// Run only these kinds (comma-separated, from clik,loop,ipc,sph,perception,planner).
    #[arg(long)]
    only: Option<String>,
    /// Seconds after which a kind is stopped and reported as failed (default: 600 with --quick,
    /// 3600 without).
    #[arg(long)]
    timeout: Option<f64>,
    /// Leave out the loop over vcan inside the emulated VM (which boots a VM: minutes).
    #[arg(long)]
    skip_vm: bool,
}

/// Arguments after `--json` for one kind.
pub fn kind_args(kind: &str, quick: bool) -> Vec<&'static str> {
    if !quick {
        return Vec::new();
    }
    match kind {
        "clik" => vec!["--samples", "5000"],
        "loop" => vec!["--seconds", "3"],
        "ipc" => vec!["--samples", "5000", "--frame-samples", "200"],
        "sph" => vec!["--skip-chapter", "--steps", "10"],
        "perception" => vec!["--frames", "100"],
        "planner" => vec!["--decisions", "100", "--plans", "10", "--costs", "500"],
        _ => Vec::new(),
    }
}

/// What one kind gave.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Its JSON.
    Ok(Value),
    /// Why it failed: the last line of its stderr, or what went wrong around it.
    Failed(String),
}

/// One kind's run.
#[derive(Debug, Clone)]
pub struct KindRun {
    /// Kind name.
    pub kind: String,
    /// The command line, for the record.
    pub command: String,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Its result.
    pub outcome: Outcome,
}

/// Last non-empty line of `text`, trimmed ("" when none).
pub fn last_line(text: &str) -> String {
    text.lines()
        .rev()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("")
        .to_string()
}

/// The JSON a kind printed: the whole of stdout, or else its last line that parses (in case a
/// kind printed something before its JSON).
fn parse_stdout(stdout: &str) -> Option<Value> {
    serde_json::from_str::<Value>(stdout.trim())
        .ok()
        .or_else(|| {
            stdout
                .lines()
                .rev()
                .find_map(|l| serde_json::from_str::<Value>(l.trim()).ok())
        })
        .filter(Value::is_object)
}

/// Kills the process group of a child that outlived its time (its own children too, such as the
/// ipc benchmark's consumer).
fn kill_group(child: &mut std::process::Child) {
    let pid = child.id() as i32;
    // SAFETY: kill(2) with a negative pid signals the process group the child leads (it was
    // spawned with `process_group(0)`); no memory is involved.
    unsafe {
        libc::kill(-pid, libc::SIGKILL);
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// Runs `program args`, stdout and stderr to files (no pipe to drain while waiting), at most
/// `timeout`; the kind's outcome from its exit status, stdout and stderr.
pub fn run_child(kind: &str, program: &Path, args: &[String], timeout: Duration) -> KindRun {
    use std::os::unix::process::CommandExt;
    let command = std::iter::once(program.display().to_string())
        .chain(args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    let t0 = Instant::now();
    let done = |outcome| KindRun {
        kind: kind.to_string(),
        command: command.clone(),
        seconds: t0.elapsed().as_secs_f64(),
        outcome,
    };
    let files = (|| -> std::io::Result<_> { Ok((tempfile::tempfile()?, tempfile::tempfile()?)) })();
    let (mut out, mut err) = match files {
        Ok(f) => f,
        Err(e) => return done(Outcome::Failed(format!("temporary files: {e}"))),
    };
    let (out2, err2) = match (out.try_clone(), err.try_clone()) {
        (Ok(o), Ok(e)) => (o, e),
        _ => return done(Outcome::Failed("temporary files: cannot clone".into())),
    };
    let mut child = match Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .stdout(out2)
        .stderr(err2)
        .process_group(0)
        .spawn()
    {
        Ok(c) => c,
        Err(e) => {
            return done(Outcome::Failed(format!(
                "cannot start {}: {e}",
                program.display()
            )))
        }
    };
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break Ok(s),
            Ok(None) if t0.elapsed() > timeout => {
                kill_group(&mut child);
                break Err(format!("timed out after {:.0} s", timeout.as_secs_f64()));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(50)),
            Err(e) => {
                kill_group(&mut child);
                break Err(format!("waiting for it: {e}"));
            }
        }
    };
    let read = |f: &mut std::fs::File| {
        use std::io::Seek;
        let mut s = String::new();
        let _ = f.seek(std::io::SeekFrom::Start(0));
        let _ = f.read_to_string(&mut s);
        s
    };
    let (stdout, stderr) = (read(&mut out), read(&mut err));
    let outcome = match status {
        Err(why) => {
            let last = last_line(&stderr);
            Outcome::Failed(if last.is_empty() {
                why
            } else {
                format!("{why}; last stderr line: {last}")
            })
        }
        Ok(s) if !s.success() => {
            let last = last_line(&stderr);
            Outcome::Failed(if last.is_empty() {
                format!("exited with {s} and printed nothing on stderr")
            } else {
                last
            })
        }
        Ok(_) => match parse_stdout(&stdout) {
            Some(v) => Outcome::Ok(v),
            None => Outcome::Failed(format!(
                "exited 0 but printed no JSON object on stdout (last stderr line: {})",
                last_line(&stderr)
            )),
        },
    };
    done(outcome)
}

/// The machine the figures were measured on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Machine {
    /// CPU model (/proc/cpuinfo).
    pub cpu: String,
    /// CPUs this process may use.
    pub cores: usize,
    /// `uname -r`.
    pub kernel: String,
    /// `uname -v`.
    pub kernel_version: String,
    /// Whether the kernel is PREEMPT_RT (/sys/kernel/realtime, or the version string).
    pub preempt_rt: bool,
    /// Whether the CPU reports running under a hypervisor (a VM).
    pub hypervisor: bool,
    /// 1-minute load average when the run started (other work on the machine skews figures).
    pub load_1m_at_start: Option<f64>,
    /// 1-minute load average when it ended.
    pub load_1m_at_end: Option<f64>,
}

/// The 1-minute load average (/proc/loadavg).
pub fn load_1m() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Reads the machine's description from /proc and /sys.
pub fn machine() -> Machine {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let cpuinfo = read("/proc/cpuinfo");
    let field = |name: &str| {
        cpuinfo
            .lines()
            .find(|l| l.split(':').next().map(str::trim) == Some(name))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let cpu = field("model name").unwrap_or_else(|| "unknown".into());
    let hypervisor = field("flags")
        .map(|f| f.split_whitespace().any(|x| x == "hypervisor"))
        .unwrap_or(false);
    let kernel_version = read("/proc/sys/kernel/version").trim().to_string();
    let preempt_rt = read("/sys/kernel/realtime").trim() == "1"
        || kernel_version.contains("PREEMPT_RT")
        || kernel_version.contains("PREEMPT RT");
    Machine {
        cpu,
        cores: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        kernel: read("/proc/sys/kernel/osrelease").trim().to_string(),
        kernel_version,
        preempt_rt,
        hypervisor,
        load_1m_at_start: load_1m(),
        load_1m_at_end: load_1m(),
    }
}

/// One figure of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// Kind it came from.
    pub kind: String,
    /// What was measured.
    pub figure: String,
    /// Unit of the numbers.
    pub unit: String,
    /// Median (latency figures).
    pub p50: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
    /// Worst case.
    pub max: Option<f64>,
    /// The number of a single-valued figure (a count, a rate, one wall time).
    pub value: Option<f64>,
    /// The baseline measured in the same run, as text.
    pub baseline: Option<String>,
    /// The goal, as text.
    pub goal: Option<String>,
    /// Whether the goal was met (None: no goal for this figure).
    pub met: Option<bool>,
    /// Measured on emulated hardware or in a VM (vcan), not natively.
    pub emulated: bool,
    /// Anything else worth knowing next to the figure.
    pub note: Option<String>,
}

impl Row {
    fn new(kind: &str, figure: impl Into<String>, unit: &str) -> Row {
        Row {
            kind: kind.into(),
            figure: figure.into(),
            unit: unit.into(),
            p50: None,
            p99: None,
            max: None,
            value: None,
            baseline: None,
            goal: None,
            met: None,
            emulated: false,
            note: None,
        }
    }
    fn latency(mut self, (p50, p99, max): (f64, f64, f64)) -> Row {
        (self.p50, self.p99, self.max) = (Some(p50), Some(p99), Some(max));
        self
    }
    fn value(mut self, v: f64) -> Row {
        self.value = Some(v);
        self
    }
    fn baseline(mut self, b: String) -> Row {
        self.baseline = Some(b);
        self
    }
    fn goal(mut self, goal: &str, met: bool) -> Row {
        self.goal = Some(goal.into());
        self.met = Some(met);
        self
    }
    fn note(mut self, n: String) -> Row {
        self.note = Some(n);
        self
    }
}

/// A number at a JSON pointer.
fn num(v: &Value, ptr: &str) -> anyhow::Result<f64> {
    v.pointer(ptr)
        .and_then(Value::as_f64)
        .with_context(|| format!("no number at {ptr}"))
}

/// p50, p99 and max of the summary at `ptr`, times `scale`.
fn lat(v: &Value, ptr: &str, scale: f64) -> anyhow::Result<(f64, f64, f64)> {
    Ok((
        num(v, &format!("{ptr}/p50"))? * scale,
        num(v, &format!("{ptr}/p99"))? * scale,
        num(v, &format!("{ptr}/max"))? * scale,
    ))
}

/// A measured number as the table shows it: about four significant digits, no exponent below 1e7.
pub fn fmt_sig(x: f64) -> String {
    let a = x.abs();
    if !x.is_finite() {
        format!("{x}")
    } else if a == 0.0 {
        "0".into()
    } else if a >= 1e7 {
        format!("{x:.3e}")
    } else if a >= 100.0 {
        format!("{x:.0}")
    } else if a >= 10.0 {
        format!("{x:.1}")
    } else if a >= 1.0 {
        format!("{x:.2}")
    } else {
        format!("{x:.3}")
    }
}

/// A count or other unitless number: whole numbers without decimals, else as [`fmt_sig`].
pub fn fmt_num(x: f64) -> String {
    if x.is_finite() && x.fract() == 0.0 && x.abs() < 1e7 {
        format!("{x:.0}")
    } else {
        fmt_sig(x)
    }
}

/// A figure with its unit (a unitless one as a count).
fn with_unit(x: f64, unit: &str) -> String {
    if unit.is_empty() {
        fmt_num(x)
    } else {
        format!("{} {unit}", fmt_sig(x))
    }
}

fn yes(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

fn loop_rows(v: &Value, emulated: bool, label: &str) -> anyhow::Result<Vec<Row>> {
    let k = "loop";
    let period = num(v, "/period_us").unwrap_or(1000.0);
    let fifo = v.pointer("/sched_fifo").and_then(Value::as_bool);
    let transport = v
        .pointer("/transport_detail")
        .or_else(|| v.pointer("/transport"))
        .and_then(Value::as_str)
        .unwrap_or("?");
    let note = format!(
        "{transport}; SCHED_FIFO {}",
        fifo.map(yes).unwrap_or("unknown")
    );
    let mut rows = vec![
        Row::new(
            k,
            format!("wake-up jitter, {period:.0} us loop with the controller{label}"),
            "us",
        )
        .latency(lat(v, "/controller/wakeup_jitter_us", 1.0)?)
        .baseline(format!(
            "empty loop: p99 {}",
            with_unit(num(v, "/baseline_empty_loop/wakeup_jitter_us/p99")?, "us")
        ))
        .note(note.clone()),
        Row::new(k, format!("compute per cycle{label}"), "us")
            .latency(lat(v, "/controller/compute_us", 1.0)?)
            .baseline(format!(
                "empty loop: p99 {}",
                with_unit(num(v, "/baseline_empty_loop/compute_us/p99")?, "us")
            )),
    ];
    let missed = num(v, "/controller/missed_deadlines")?;
    rows.push(
        Row::new(k, format!("missed deadlines{label}"), "")
            .value(missed)
            .baseline(format!(
                "empty loop: {}",
                fmt_num(num(v, "/baseline_empty_loop/missed_deadlines")?)
            ))
            .goal("0", missed == 0.0)
            .note(format!(
                "{} cycles{}",
                fmt_num(num(v, "/controller/cycles").unwrap_or(f64::NAN)),
                // What the hypervisor took from the loop's CPU meanwhile (bench loop pins it).
                v.pointer("/controller/host_steal_ms")
                    .and_then(Value::as_f64)
                    .map(|ms| format!("; host steal on the loop's CPU {ms:.0} ms"))
                    .unwrap_or_default()
            )),
    );
    for r in &mut rows {
        r.emulated = emulated;
    }
    Ok(rows)
}

/// The figures of one kind's JSON, with the goals of the issues.
pub fn rows_of(kind: &str, v: &Value) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    // A kind may say itself that its figures are emulated (not native timing).
    let emulated = v.pointer("/emulated").and_then(Value::as_bool) == Some(true)
        || v.pointer("/native").and_then(Value::as_bool) == Some(false);
    match kind {
        "clik" => {
            let step = lat(v, "/clik_step_us", 1.0)?;
            rows.push(
                Row::new(kind, "CLIK step (bimanual, 16 joints)", "us")
                    .latency(step)
                    .goal("p99 <= 10 us", step.1 <= 10.0)
                    .note(format!(
                        "SCHED_FIFO {}",
                        v.pointer("/sched_fifo")
                            .and_then(Value::as_bool)
                            .map(yes)
                            .unwrap_or("unknown")
                    )),
            );
            let alloc = num(v, "/allocations_per_cycle")?;
            rows.push(
                Row::new(kind, "heap allocations per CLIK step", "")
                    .value(alloc)
                    .goal("0", alloc == 0.0),
            );
            let ours = lat(v, "/fk_jac_us", 1.0)?;
            let theirs = lat(v, "/baseline_k_fk_jac_us", 1.0)?;
            let speedup = theirs.0 / ours.0;
            rows.push(
                Row::new(kind, "FK + Jacobian, torso + left arm (9 joints)", "us")
                    .latency(ours)
                    .baseline(format!(
                        "`k` crate: p50 {}, p99 {}",
                        with_unit(theirs.0, "us"),
                        with_unit(theirs.1, "us")
                    ))
                    .goal(">= 3x faster than `k` at p50", speedup >= 3.0)
                    .note(format!("{speedup:.1}x faster at p50")),
            );
        }
        "loop" => {
            rows.extend(loop_rows(v, emulated, "")?);
            // The same over vcan in a VM, where the kind reports it.
            for key in ["vm", "vcan_vm", "emulated_vcan"] {
                if let Some(vm) = v.get(key).filter(|x| x.is_object()) {
                    rows.extend(loop_rows(vm, true, " (vcan in VM)")?);
                }
            }
            // The VM run left out or failed: one row saying so, so the table is not silent.
            for (key, what) in [("vcan_vm_skipped", "not run"), ("vcan_vm_error", "FAILED")] {
                if let Some(why) = v.get(key).and_then(Value::as_str) {
                    let mut row = Row::new(kind, "the loop over vcan in VM", "")
                        .note(format!("{what}: {why}"));
                    row.emulated = true;
                    rows.push(row);
                }
            }
        }
        "ipc" => {
            for (ptr, name, ratio_goal) in [
                ("/robot_state", "RobotState", false),
                ("/rgbd_frame", "RgbdFrame", true),
            ] {
                let ice = lat(v, &format!("{ptr}/iceoryx2_us"), 1.0)?;
                let uds = lat(v, &format!("{ptr}/uds_us"), 1.0)?;
                let ratio = num(v, &format!("{ptr}/ratio_p50"))?;
                let bytes = num(v, &format!("{ptr}/payload_bytes"))?;
                let (goal, met) = if ratio_goal {
                    (
                        "p50 <= 1 us and >= 10x faster than the socket at p50",
                        ice.0 <= 1.0 && ratio >= 10.0,
                    )
                } else {
                    ("p50 <= 1 us", ice.0 <= 1.0)
                };
                rows.push(
                    Row::new(
                        kind,
                        format!("iceoryx2 publish -> receive, {name} ({} B)", fmt_num(bytes)),
                        "us",
                    )
                    .latency(ice)
                    .baseline(format!(
                        "Unix socket: p50 {}, p99 {} ({ratio:.1}x at p50)",
                        with_unit(uds.0, "us"),
                        with_unit(uds.1, "us")
                    ))
                    .goal(goal, met),
                );
            }
        }
        "sph" => {
            let runs = v
                .get("sph")
                .and_then(Value::as_array)
                .context("no array at /sph")?;
            if runs.is_empty() {
                anyhow::bail!("no resolution in /sph");
            }
            for r in runs {
                let name = r.get("name").and_then(Value::as_str).unwrap_or("?");
                let radius_mm = num(r, "/particle_radius")? * 1e3;
                let particles = num(r, "/particles")?;
                let secs = num(r, "/transition_seconds")?;
                let threads = num(r, "/threads").unwrap_or(f64::NAN);
                let mut row = Row::new(
                    kind,
                    format!(
                        "one transition, {name} ({radius_mm} mm, {} particles)",
                        fmt_num(particles)
                    ),
                    "s",
                )
                .value(secs);
                if name == "default_lut" {
                    row = row.goal("< 60 s", secs < 60.0);
                }
                rows.push(row);
                rows.push(
                    Row::new(kind, format!("particle-steps per second, {name}"), "/s")
                        .value(num(r, "/particle_steps_per_second")?),
                );
                let single = lat(r, "/baseline_step_us_1_thread", 1e-3)?;
                rows.push(
                    Row::new(
                        kind,
                        format!("solver step, {name}, {} threads", fmt_num(threads)),
                        "ms",
                    )
                    .latency(lat(r, "/step_us", 1e-3)?)
                    .baseline(format!("1 thread: p50 {}", with_unit(single.0, "ms"))),
                );
            }
        }
        "perception" => {
            let base = lat(v, "/baseline_rgb_to_gray_ms", 1.0)?;
            let goal = num(v, "/goal_p99_ms").unwrap_or(10.0);
            for (ptr, what) in [
                ("/frame_to_state_rgbd_ms", "RGB-D"),
                ("/frame_to_state_rgb_ms", "RGB"),
            ] {
                let s = lat(v, ptr, 1.0)?;
                rows.push(
                    Row::new(
                        kind,
                        format!("1280x960 tilted frame -> DoughState, {what}"),
                        "ms",
                    )
                    .latency(s)
                    .baseline(format!(
                        "RGB -> gray conversion: p50 {}",
                        with_unit(base.0, "ms")
                    ))
                    .goal(&format!("p99 <= {} ms", fmt_num(goal)), s.1 <= goal),
                );
            }
            if let (Ok(c), Ok(a)) = (
                num(v, "/state_check/center_error_mm"),
                num(v, "/state_check/area_error_pct"),
            ) {
                if let Some(r) = rows.first_mut() {
                    r.note = Some(format!("state: centre off {c:.2} mm, area {a:+.2} %"));
                }
            }
        }
        "planner" => {
            let target = v.get("target").and_then(Value::as_str).unwrap_or("target");
            let cost = lat(v, "/baseline_one_cost_ms", 1.0)?;
            let baseline = format!("one cost (eq. 9.6): p50 {}", with_unit(cost.0, "ms"));
            let greedy = lat(v, "/greedy_decision_ms", 1.0)?;
            let mut row = Row::new(kind, format!("greedy decision, ball -> {target}"), "ms")
                .latency(greedy)
                .baseline(baseline.clone())
                .goal("p99 <= 5 ms", greedy.1 <= 5.0);
            if v.pointer("/greedy_decision/chose_action")
                .and_then(Value::as_bool)
                == Some(false)
            {
                row.met = None;
                row.note = Some(format!(
                    "chose NO action, time of an early exit: {}",
                    v.pointer("/greedy_decision/stop_reason_if_none")
                        .and_then(Value::as_str)
                        .unwrap_or("?")
                ));
            }
            rows.push(row);
            let beam = lat(v, "/beam_plan_ms", 1.0)?;
            let mut row = Row::new(kind, format!("beam plan, ball -> {target}"), "ms")
                .latency(beam)
                .baseline(baseline)
                .goal("p99 <= 200 ms", beam.1 <= 200.0);
            if let (Ok(n), Some(reached)) = (
                num(v, "/beam_plan/actions"),
                v.pointer("/beam_plan/reached").and_then(Value::as_bool),
            ) {
                row.note = Some(format!(
                    "{} actions, target {}",
                    fmt_num(n),
                    if reached { "reached" } else { "not reached" }
                ));
                if n == 0.0 {
                    row.met = None;
                    row.note = Some(format!(
                        "NO action planned ({}): time of an early exit",
                        v.pointer("/beam_plan/stop_reason")
                            .and_then(Value::as_str)
                            .unwrap_or("?")
                    ));
                }
            }
            rows.push(row);
        }
        other => anyhow::bail!("unknown kind `{other}`"),
    }
    Ok(rows)
}

/// Escapes a table cell.
fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace(['\n', '\r'], " ")
}

/// The one markdown table and the one JSON of a run.
pub fn assemble(machine: &Machine, runs: &[KindRun], quick: bool) -> (String, Value) {
    let mut kinds = Vec::new();
    let mut rows_md = Vec::new();
    let (mut met, mut missed) = (0usize, 0usize);
    let mut failed = Vec::new();
    let mut any_emulated = false;
    for r in runs {
        let parsed = match &r.outcome {
            Outcome::Ok(v) => rows_of(&r.kind, v)
                .map(|rows| (rows, v.clone()))
                .map_err(|e| format!("unexpected JSON: {e:#}")),
            Outcome::Failed(why) => Err(why.clone()),
        };
        match parsed {
            Ok((rows, raw)) => {
                // A VM run that was asked for and failed counts as a failed kind of its own.
                if raw.get("vcan_vm_error").is_some() {
                    failed.push(format!("{} (vcan in VM)", r.kind));
                }
                for row in &rows {
                    match row.met {
                        Some(true) => met += 1,
                        Some(false) => missed += 1,
                        None => {}
                    }
                    any_emulated |= row.emulated;
                    let fig = if row.emulated {
                        format!("{} **[emulated]**", row.figure)
                    } else {
                        row.figure.clone()
                    };
                    let opt = |x: Option<f64>| x.map(|x| with_unit(x, &row.unit));
                    let first = opt(row.p50).or(opt(row.value)).unwrap_or_default();
                    let result = match (row.met, &row.goal) {
                        (Some(true), _) => "met",
                        (Some(false), _) => "**missed**",
                        (None, Some(_)) => "not judged",
                        (None, None) => "",
                    };
                    let mut base = row.baseline.clone().unwrap_or_default();
                    if let Some(n) = &row.note {
                        if !base.is_empty() {
                            base.push_str("; ");
                        }
                        base.push_str(n);
                    }
                    rows_md.push(format!(
                        "| {} | {} | {} | {} | {} | {} | {} | {} |",
                        row.kind,
                        cell(&fig),
                        first,
                        opt(row.p99).unwrap_or_default(),
                        opt(row.max).unwrap_or_default(),
                        cell(&base),
                        cell(row.goal.as_deref().unwrap_or("")),
                        result
                    ));
                }
                kinds.push(serde_json::json!({
                    "kind": r.kind,
                    "status": "ok",
                    "seconds": r.seconds,
                    "command": r.command,
                    "figures": rows,
                    "raw": raw,
                }));
            }
            Err(why) => {
                failed.push(r.kind.clone());
                rows_md.push(format!(
                    "| {} | (no figures) |  |  |  |  |  | **FAILED**: {} |",
                    r.kind,
                    cell(&why)
                ));
                kinds.push(serde_json::json!({
                    "kind": r.kind,
                    "status": "failed",
                    "seconds": r.seconds,
                    "command": r.command,
                    "error": why,
                }));
            }
        }
    }
    let mut md = String::new();
    md.push_str("# rodyman bench all\n\n");
    md.push_str(&format!(
        "Machine: {} ({} cores{}), kernel `{}` ({}PREEMPT_RT). Settings: {}.\n\n",
        machine.cpu,
        machine.cores,
        if machine.hypervisor {
            ", under a hypervisor"
        } else {
            ""
        },
        machine.kernel,
        if machine.preempt_rt { "" } else { "not " },
        if quick {
            "--quick (short runs)"
        } else {
            "full"
        }
    ));
    let load = |x: Option<f64>| x.map(|x| format!("{x:.2}")).unwrap_or_else(|| "?".into());
    md.push_str(&format!(
        "Load average (1 min): {} at the start, {} at the end.\n\n",
        load(machine.load_1m_at_start),
        load(machine.load_1m_at_end)
    ));
    md.push_str(
        "| kind | figure | p50 or value | p99 | max | baseline (same run); notes | goal | result |\n",
    );
    md.push_str("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for l in &rows_md {
        md.push_str(l);
        md.push('\n');
    }
    md.push_str(&format!(
        "\nGoals: {met} met, {missed} missed; kinds failed: {}.",
        if failed.is_empty() {
            "none".to_string()
        } else {
            failed.join(", ")
        }
    ));
    if any_emulated {
        md.push_str(
            " Figures marked [emulated] come from emulated hardware or a VM, not native timing.",
        );
    }
    md.push('\n');
    let json = serde_json::json!({
        "machine": machine,
        "quick": quick,
        "kinds": kinds,
        "summary": {
            "goals_met": met,
            "goals_missed": missed,
            "failed_kinds": failed,
        },
    });
    (md, json)
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a: Args = crate::cli::parse("bench all", args)?;
    let kinds: Vec<&str> = match &a.only {
        None => KINDS.to_vec(),
        Some(list) => {
            let mut v = Vec::new();
            for k in list.split(',').map(str::trim).filter(|k| !k.is_empty()) {
                let Some(known) = KINDS.iter().find(|x| **x == k) else {
                    anyhow::bail!(
                        "unknown kind `{k}` in --only; expected some of {}",
                        KINDS.join(",")
                    );
                };
                v.push(*known);
            }
            if v.is_empty() {
                anyhow::bail!("--only names no kind");
            }
            v
        }
    };
    let timeout = crate::cli::duration_arg(
        "--timeout",
        a.timeout.unwrap_or(if a.quick { 600.0 } else { 3600.0 }),
    )?;
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let load_at_start = load_1m();
    let exe = std::env::current_exe().context("the path of this executable")?;
    let mut runs = Vec::new();
    for (i, kind) in kinds.iter().enumerate() {
        let mut args: Vec<String> = vec!["bench".into(), (*kind).into(), "--json".into()];
        args.extend(kind_args(kind, a.quick).iter().map(|s| s.to_string()));
        eprintln!(
            "bench all: [{}/{}] {kind} {} ...",
            i + 1,
            kinds.len(),
            args[3..].join(" ")
        );
        let r = run_child(kind, &exe, &args, timeout);
        match &r.outcome {
            Outcome::Ok(_) => eprintln!(
                "bench all: [{}/{}] {kind}: done in {:.1} s",
                i + 1,
                kinds.len(),
                r.seconds
            ),
            Outcome::Failed(why) => eprintln!(
                "bench all: [{}/{}] {kind}: FAILED after {:.1} s: {why}",
                i + 1,
                kinds.len(),
                r.seconds
            ),
        }
        let r = if *kind == "loop" {
            with_vm_loop(r, &a)
        } else {
            r
        };
        runs.push(r);
    }
    let m = Machine {
        load_1m_at_start: load_at_start,
        ..machine()
    };
    let (md, json) = assemble(&m, &runs, a.quick);
    let text = serde_json::to_string_pretty(&json)?;
    if let Some(dir) = &a.out {
        std::fs::write(dir.join("bench.md"), &md)
            .with_context(|| format!("writing {}", dir.join("bench.md").display()))?;
        std::fs::write(dir.join("bench.json"), &text)
            .with_context(|| format!("writing {}", dir.join("bench.json").display()))?;
        eprintln!(
            "bench all: wrote {} and {}",
            dir.join("bench.md").display(),
            dir.join("bench.json").display()
        );
    }
    if a.json {
        crate::outln!("{text}")?;
    } else {
        crate::out!("{md}")?;
    }
    let failed: Vec<&str> = json["summary"]["failed_kinds"]
        .as_array()
        .map(|f| f.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    if !failed.is_empty() {
        anyhow::bail!(
            "{} of {} kinds failed ({}); the others are in the table",
            failed.len(),
            runs.len(),
            failed.join(", ")
        );
    }
    Ok(())
}

/// The loop kind's run with the loop over vcan in the emulated VM added to its JSON: its
/// figures as "vcan_vm", or why not as "vcan_vm_skipped" / "vcan_vm_error".
fn with_vm_loop(mut r: KindRun, a: &Args) -> KindRun {
    let Outcome::Ok(v) = &mut r.outcome else {
        eprintln!("bench all: the loop over vcan in the VM is not run: the loop itself failed");
        return r;
    };
    if a.skip_vm {
        v["vcan_vm_skipped"] = Value::from("--skip-vm given");
        return r;
    }
    if let Err(why) = crate::cmd::hil::availability() {
        eprintln!("bench all: the loop over vcan in the VM is skipped: `rodyman hil` cannot run here: {why}");
        v["vcan_vm_skipped"] = Value::from(format!("`rodyman hil` cannot run here: {why}"));
        return r;
    }
    // The same seconds per phase as the loop kind (the boot comes on top).
    let seconds = if a.quick { 3.0 } else { 10.0 };
    eprintln!("bench all: loop over vcan in the emulated VM, {seconds} s per phase (the boot takes minutes) ...");
    let t0 = Instant::now();
    match crate::bench::rt_loop::vm_run(&hw_config::map::HardwareMap::default_map(), seconds, None)
    {
        Ok(vm) => {
            eprintln!(
                "bench all: loop over vcan in the VM: done in {:.1} s",
                t0.elapsed().as_secs_f64()
            );
            v["vcan_vm"] = vm;
        }
        Err(e) => {
            eprintln!("bench all: loop over vcan in the VM: FAILED: {e:#}");
            v["vcan_vm_error"] = Value::from(format!("{e:#}"));
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn lat(p50: f64, p99: f64, max: f64) -> Value {
        json!({"p50": p50, "p90": p99, "p99": p99, "p999": max, "max": max, "mean": p50, "n": 100})
    }

    fn machine() -> Machine {
        Machine {
            cpu: "Test CPU @ 3 GHz".into(),
            cores: 2,
            kernel: "6.1.0-test".into(),
            kernel_version: "#1 SMP".into(),
            preempt_rt: false,
            hypervisor: true,
            load_1m_at_start: Some(0.5),
            load_1m_at_end: None,
        }
    }

    fn ok(kind: &str, v: Value) -> KindRun {
        KindRun {
            kind: kind.into(),
            command: format!("rodyman bench {kind} --json"),
            seconds: 1.0,
            outcome: Outcome::Ok(v),
        }
    }

    fn canned() -> Vec<KindRun> {
        vec![
            ok(
                "clik",
                json!({"clik_step_us": lat(3.1, 6.2, 40.5), "fk_jac_us": lat(0.2, 0.3, 5.0),
                       "baseline_k_fk_jac_us": lat(1.0, 1.5, 9.0), "speedup_p50_vs_k": 5.0,
                       "allocations_per_cycle": 0.0, "samples": 100, "sched_fifo": false}),
            ),
            ok(
                "loop",
                json!({"transport": "memory", "emulated_hardware": true, "native": true,
                       "period_us": 1000, "sched_fifo": false,
                       "controller": {"cycles": 3000, "wakeup_jitter_us": lat(50.0, 120.0, 900.0),
                                      "compute_us": lat(20.0, 40.0, 300.0), "missed_deadlines": 2,
                                      "host_steal_ms": 35.0},
                       "baseline_empty_loop": {"cycles": 3000, "wakeup_jitter_us": lat(45.0, 100.0, 800.0),
                                               "compute_us": lat(0.1, 0.2, 3.0), "missed_deadlines": 0},
                       "vm": {"transport": "vcan", "period_us": 5000,
                              "controller": {"cycles": 600, "wakeup_jitter_us": lat(80.0, 400.0, 2000.0),
                                             "compute_us": lat(30.0, 60.0, 500.0), "missed_deadlines": 0},
                              "baseline_empty_loop": {"wakeup_jitter_us": lat(70.0, 300.0, 1500.0),
                                                      "compute_us": lat(0.1, 0.2, 3.0), "missed_deadlines": 0}}}),
            ),
            KindRun {
                kind: "ipc".into(),
                command: "rodyman bench ipc --json".into(),
                seconds: 0.5,
                outcome: Outcome::Failed("rodyman bench ipc: iceoryx2: service | busy".into()),
            },
            ok(
                "sph",
                json!({"sph": [{"name": "default_lut", "particle_radius": 0.003, "particles": 2800,
                                "transition_seconds": 12.5, "particle_steps_per_second": 1.5e6,
                                "threads": 2, "step_us": lat(4100.0, 5200.0, 6300.0),
                                "baseline_step_us_1_thread": lat(7000.0, 8000.0, 9000.0)}]}),
            ),
            ok(
                "perception",
                json!({"frame_to_state_rgbd_ms": lat(8.0, 12.0, 15.0),
                       "frame_to_state_rgb_ms": lat(6.0, 9.0, 11.0),
                       "baseline_rgb_to_gray_ms": lat(0.4, 0.6, 1.0), "goal_p99_ms": 10.0,
                       "state_check": {"center_error_mm": 0.3, "area_error_pct": -0.5}}),
            ),
            ok(
                "planner",
                json!({"target": "circle:0.18", "baseline_one_cost_ms": lat(0.01, 0.02, 0.05),
                       "greedy_decision_ms": lat(1.0, 2.0, 3.0), "beam_plan_ms": lat(50.0, 90.0, 100.0),
                       "beam_plan": {"actions": 4, "reached": true}}),
            ),
        ]
    }

    #[test]
    fn table_and_json_from_canned_kinds_with_a_failed_one() {
        let (md, j) = assemble(&machine(), &canned(), true);
        // Machine line.
        assert!(
            md.contains("Test CPU @ 3 GHz (2 cores, under a hypervisor)"),
            "{md}"
        );
        assert!(md.contains("kernel `6.1.0-test` (not PREEMPT_RT)"), "{md}");
        // One table: header once, one row per figure.
        assert_eq!(md.matches("| kind | figure |").count(), 1);
        let row = |needle: &str| {
            md.lines()
                .find(|l| l.starts_with('|') && l.contains(needle))
                .unwrap_or_else(|| panic!("no row with {needle}:\n{md}"))
                .to_string()
        };
        let clik = row("CLIK step");
        assert!(clik.contains("| 3.10 us | 6.20 us | 40.5 us |"), "{clik}");
        assert!(clik.contains("p99 <= 10 us | met |"), "{clik}");
        assert!(row("FK + Jacobian").contains("5.0x faster"));
        // Loop: 2 missed deadlines -> goal missed; the VM rows marked emulated.
        let missed = row("| missed deadlines |");
        assert!(missed.contains("**missed**"), "{missed}");
        assert!(!missed.contains("[emulated]"), "{missed}");
        assert!(
            missed.contains("3000 cycles; host steal on the loop's CPU 35 ms"),
            "{missed}"
        );
        let vm = row("missed deadlines (vcan in VM)");
        assert!(vm.contains("[emulated]") && vm.contains("| met |"), "{vm}");
        // The VM's JSON has no steal figure, and its row says nothing of one.
        assert!(!vm.contains("host steal"), "{vm}");
        // The failed kind: one row, its error, the pipe escaped; the others still there.
        let ipc = row("| ipc |");
        assert!(
            ipc.contains("**FAILED**: rodyman bench ipc: iceoryx2: service \\| busy"),
            "{ipc}"
        );
        assert!(row("one transition, default_lut").contains("| 12.5 s |"));
        assert!(row("solver step").contains("| 4.10 ms | 5.20 ms | 6.30 ms |"));
        assert!(row("DoughState, RGB-D").contains("**missed**"));
        assert!(row("DoughState, RGB |").contains("| met |"));
        assert!(row("beam plan").contains("4 actions, target reached"));
        assert!(md.contains("kinds failed: ipc."), "{md}");
        assert!(md.contains("[emulated] come from"), "{md}");

        // JSON: same content.
        assert_eq!(j["machine"]["cores"], 2);
        assert_eq!(j["quick"], true);
        let kinds = j["kinds"].as_array().unwrap();
        assert_eq!(kinds.len(), 6);
        assert_eq!(kinds[2]["status"], "failed");
        assert_eq!(
            kinds[2]["error"],
            "rodyman bench ipc: iceoryx2: service | busy"
        );
        assert!(kinds.iter().filter(|k| k["status"] == "ok").count() == 5);
        assert_eq!(j["summary"]["failed_kinds"], json!(["ipc"]));
        // Goals: clik 3 met; loop 1 missed + 1 met (VM); sph 1 met; perception 1 missed 1 met;
        // planner 2 met.
        assert_eq!(j["summary"]["goals_met"], 8);
        assert_eq!(j["summary"]["goals_missed"], 2);
        let loop_figs = kinds[1]["figures"].as_array().unwrap();
        assert_eq!(loop_figs.len(), 6);
        assert!(loop_figs[..3].iter().all(|f| f["emulated"] == false));
        assert!(loop_figs[3..].iter().all(|f| f["emulated"] == true));
        assert_eq!(kinds[0]["figures"][0]["p99"], 6.2);
        assert_eq!(kinds[0]["raw"]["speedup_p50_vs_k"], 5.0);
    }

    #[test]
    fn a_kind_with_unexpected_json_is_failed_not_fatal() {
        let runs = vec![ok("clik", json!({"clik_step_us": {"p50": 1.0}}))];
        let (md, j) = assemble(&machine(), &runs, false);
        assert!(
            md.contains("**FAILED**: unexpected JSON: no number at /clik_step_us/p99"),
            "{md}"
        );
        assert_eq!(j["kinds"][0]["status"], "failed");
        assert!(md.contains("Settings: full."));
    }

    #[test]
    fn a_planner_that_chose_no_action_is_not_judged() {
        let v = json!({"target": "circle:0.18", "baseline_one_cost_ms": lat(0.01, 0.02, 0.05),
                       "greedy_decision_ms": lat(0.05, 0.1, 0.2), "beam_plan_ms": lat(0.1, 0.2, 0.3),
                       "greedy_decision": {"chose_action": false, "stop_reason_if_none": "all off the plate"},
                       "beam_plan": {"actions": 0, "reached": false, "stop_reason": "all off the plate"}});
        let (md, j) = assemble(&machine(), &[ok("planner", v)], false);
        assert!(
            md.contains("chose NO action, time of an early exit: all off the plate"),
            "{md}"
        );
        assert_eq!(md.matches("| not judged |").count(), 2, "{md}");
        assert_eq!(j["summary"]["goals_met"], 0);
        assert_eq!(j["summary"]["goals_missed"], 0);
        assert!(md.contains("0.50 at the start, ? at the end"), "{md}");
    }

    #[test]
    fn a_kind_saying_it_is_not_native_is_marked_emulated() {
        let mut runs = canned();
        let Outcome::Ok(v) = &mut runs[1].outcome else {
            unreachable!()
        };
        v["native"] = json!(false);
        let rows = rows_of("loop", v).unwrap();
        assert!(rows.iter().all(|r| r.emulated));
    }

    #[test]
    fn a_vm_loop_left_out_or_failed_gets_a_row_and_a_failure_only_when_it_failed() {
        let mut runs = canned();
        let Outcome::Ok(v) = &mut runs[1].outcome else {
            unreachable!()
        };
        let mut loop_json = v.clone();
        loop_json.as_object_mut().unwrap().remove("vm");
        loop_json["vcan_vm_skipped"] = json!("`rodyman hil` cannot run here: no vng");
        let (md, j) = assemble(&machine(), &[ok("loop", loop_json.clone())], true);
        assert!(
            md.contains("not run: `rodyman hil` cannot run here: no vng"),
            "{md}"
        );
        assert_eq!(j["summary"]["failed_kinds"], json!([]));
        loop_json.as_object_mut().unwrap().remove("vcan_vm_skipped");
        loop_json["vcan_vm_error"] = json!("the VM run failed (exit status: 1)");
        let (md, j) = assemble(&machine(), &[ok("loop", loop_json)], true);
        let row = md
            .lines()
            .find(|l| l.contains("the loop over vcan in VM"))
            .unwrap_or_else(|| panic!("{md}"));
        assert!(
            row.contains("[emulated]") && row.contains("FAILED: the VM run failed"),
            "{row}"
        );
        assert_eq!(j["summary"]["failed_kinds"], json!(["loop (vcan in VM)"]));
        // The native loop's own figures are still there.
        assert!(md.contains("| missed deadlines |"), "{md}");
    }

    #[test]
    fn bad_options_are_refused_with_one_line() {
        for bad in [
            vec!["--bogus"],
            vec!["--only", "clik,warp"],
            vec!["--timeout", "-1"],
            vec!["--quick", "extra"],
        ] {
            let args: Vec<String> = bad.iter().map(|s| s.to_string()).collect();
            let e = run(&args).expect_err("refused");
            let msg = format!("{e:#}");
            assert_eq!(msg.lines().count(), 1, "{bad:?}: {msg}");
        }
        let e = run(&["--only".into(), "warp".into()]).unwrap_err();
        assert!(e.to_string().contains("unknown kind `warp`"), "{e}");
        let e = run(&["--bogus".into()]).unwrap_err();
        assert!(e.to_string().contains("--bogus"), "{e}");
    }

    #[test]
    fn a_timeout_no_duration_holds_is_refused_before_any_kind_runs() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("bench");
        let args: Vec<String> = ["--only", "clik", "--timeout", "1e300", "--out"]
            .iter()
            .map(|s| s.to_string())
            .chain([out.display().to_string()])
            .collect();
        let e = format!("{:#}", run(&args).unwrap_err());
        assert!(e.contains("--timeout 1e300") && !e.contains('\n'), "{e}");
        assert!(
            !out.exists(),
            "the output directory was made before the refusal"
        );
    }

    #[test]
    fn child_outcomes_from_exit_status_stdout_and_stderr() {
        let sh = Path::new("/bin/sh");
        let t = Duration::from_secs(20);
        let r = run_child(
            "x",
            sh,
            &["-c".into(), "echo progress >&2; echo '{\"a\": 1}'".into()],
            t,
        );
        assert_eq!(r.outcome, Outcome::Ok(json!({"a": 1})));
        let r = run_child(
            "x",
            sh,
            &[
                "-c".into(),
                "echo first >&2; echo 'rodyman bench x: boom' >&2; echo >&2; exit 1".into(),
            ],
            t,
        );
        assert_eq!(r.outcome, Outcome::Failed("rodyman bench x: boom".into()));
        let r = run_child("x", sh, &["-c".into(), "echo not json".into()], t);
        assert!(
            matches!(&r.outcome, Outcome::Failed(w) if w.contains("no JSON")),
            "{r:?}"
        );
        let r = run_child(
            "x",
            sh,
            &["-c".into(), "sleep 30".into()],
            Duration::from_millis(300),
        );
        assert!(
            matches!(&r.outcome, Outcome::Failed(w) if w.contains("timed out")),
            "{r:?}"
        );
        assert!(r.seconds < 10.0);
        let r = run_child("x", Path::new("/nonexistent/rodyman"), &[], t);
        assert!(
            matches!(&r.outcome, Outcome::Failed(w) if w.contains("cannot start")),
            "{r:?}"
        );
    }

    #[test]
    fn quick_settings_exist_for_every_kind() {
        for k in KINDS {
            assert!(!kind_args(k, true).is_empty(), "{k}");
            assert!(kind_args(k, false).is_empty(), "{k}");
        }
        assert_eq!(last_line("a\nb\n\n  \n"), "b");
        assert_eq!(fmt_num(2.0), "2");
        assert_eq!(fmt_num(0.0), "0");
        assert_eq!(fmt_num(0.0123), "0.012");
        assert_eq!(fmt_num(1.5e6), "1500000");
        assert_eq!(fmt_num(2.5e7), "2.500e7");
        assert_eq!(with_unit(3.0, "us"), "3.00 us");
    }
}
