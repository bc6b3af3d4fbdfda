//! `rodyman demo`: the whole stack of DESIGN.md section 1 in simulation, every process its own:
//! the dough plant with its simulated RGB-D camera, `perception`, `planner`, `rt_control` and the
//! drive emulator (`rodyman drives`), talking over iceoryx2, with CAN over vcan where the kernel
//! has it and over the shared-memory stand-in bus where it has none. The supervisor prints a live
//! progress line, stops everything cleanly on Ctrl-C, and writes the report.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use crate::demo::monitor::{Monitor, MonitorEvent};
use crate::demo::supervisor::{install_stop_handler, stop_requested, Supervisor};

#[derive(clap::Parser, Debug, Clone)]
#[command(about = "Run the whole stack in simulation and write a report")]
pub struct Args {
    /// Target shape: STATE.json, circle:D (diameter, m) or ellipse:LxW@DEG.
    #[arg(long, default_value = crate::demo::DEFAULT_TARGET)]
    pub target: String,
    /// CAN carrier: `vcan0`-style interfaces when the kernel has vcan, `sim` for the
    /// shared-memory stand-in bus, `auto` to pick.
    #[arg(long, default_value = "auto")]
    pub can: String,
    /// Output directory of the report.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Action budget.
    #[arg(long, default_value_t = 12)]
    pub max_actions: u32,
    /// LUT (default: the shipped one).
    #[arg(long)]
    pub lut: Option<PathBuf>,
    /// Hardware map (default: the shipped one).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Plant scenario (SPH parameters; default: the demo scenario, which differs from the LUT's).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Planner settings (TOML, planner::PlannerConfig; default: built-in), passed to the planner.
    #[arg(long)]
    pub planner_config: Option<PathBuf>,
    /// CPU reserved for the rt_control loop: `auto` (the last one, where there are two or more),
    /// `none`, or a CPU number. Every other process of the demo runs on the remaining CPUs, so
    /// that the SPH plant and perception never share a core with the 1 kHz loop.
    #[arg(long, default_value = "auto")]
    pub rt_cpu: String,
    /// Consecutive deadline overruns that make rt_control raise its Overrun fault: `auto` (the
    /// map's on bare metal; 50 on a virtual machine, whose host stalls the guest for several
    /// milliseconds now and then: the drives here are emulated, and there `auto` also allows 50
    /// cycles without drive feedback instead of the map's 10), or a number.
    #[arg(long, default_value = "auto")]
    pub overrun_fault_after: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 600.0)]
    pub timeout: f64,
    /// Exit non-zero unless the run ended cleanly with zero missed deadlines (CI's short run;
    /// with the full budget it also requires cost <= 0.1).
    #[arg(long)]
    pub check: bool,
    /// Fault drill: kill the planner with SIGKILL in the middle of this action (1-based), restart
    /// it a few seconds later, and check that rt_control stopped the pin and the run resumed.
    #[arg(long)]
    pub kill_planner_at: Option<u32>,
    /// Fault drill: kill perception after this action and check that nothing moves while it is
    /// gone, then restart it.
    #[arg(long)]
    pub kill_perception_at: Option<u32>,
}

/// Entry point.
pub fn run(args: &[String]) -> Result<()> {
    let a: Args = crate::cli::parse("demo", args)?;
    run_demo(&a)
}

fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find the rodyman executable")?;
    let dir = exe.parent().context("rodyman has no parent directory")?;
    let p = dir.join(name);
    anyhow::ensure!(
        p.exists(),
        "{} not found next to rodyman: build the workspace (`cargo build --release --workspace --bins`)",
        p.display()
    );
    Ok(p)
}

/// Reserves a CPU for the rt_control loop (`--rt-cpu`): this process, and so every child it
/// starts, is restricted to the other CPUs; rt_control pins its loop thread to the reserved one
/// (`--cpu`). Without it the loop thread shares both cores of this machine with the SPH plant's
/// rayon workers and perception, whose kernel time (page faults, munmap of frame buffers) delays
/// its wake-up even at SCHED_FIFO on a kernel without PREEMPT_RT.
///
/// This is the choice: the CPU `--rt-cpu` asks for and the CPUs left to the rest, checked against this process's
/// CPU set; None for `none`, or `auto` on one CPU. Nothing is changed yet ([`reserve_rt_cpu`]).
fn choose_rt_cpu(spec: &str) -> Result<Option<(usize, Vec<usize>)>> {
    let allowed = rt_control::rt::allowed_cpus().context("reading this process's CPU set")?;
    let cpu = match spec {
        "none" => return Ok(None),
        "auto" => match allowed.last() {
            Some(&c) if allowed.len() >= 2 => c,
            _ => {
                eprintln!(
                    "[demo] one CPU only: the rt_control loop shares it with the other processes"
                );
                return Ok(None);
            }
        },
        n => {
            let c: usize = n.parse().map_err(|_| {
                anyhow::anyhow!("--rt-cpu takes auto, none or a CPU number, not `{n}`")
            })?;
            anyhow::ensure!(
                allowed.contains(&c) && allowed.len() >= 2,
                "--rt-cpu {c}: this process may run on CPUs {allowed:?}; the reserved CPU must be one \
                 of them and another must remain for the rest"
            );
            c
        }
    };
    let rest: Vec<usize> = allowed.iter().copied().filter(|&c| c != cpu).collect();
    Ok(Some((cpu, rest)))
}

/// Reserves the chosen CPU: this process, and so every child it starts, is restricted to the
/// others.
fn reserve_rt_cpu(choice: Option<(usize, Vec<usize>)>) -> Result<Option<usize>> {
    let Some((cpu, rest)) = choice else {
        return Ok(None);
    };
    rt_control::rt::restrict_to(&rest).context("restricting the demo to the other CPUs")?;
    eprintln!("[demo] CPU {cpu} reserved for the rt_control loop; the other processes on {rest:?}");
    Ok(Some(cpu))
}

/// Narrows the unbound workqueues to the CPUs other than `rt_cpu`, saying what it did.
fn keep_kernel_work_off(rt_cpu: usize) -> Option<crate::demo::kernel_work::NarrowedMask> {
    use crate::demo::kernel_work::{NarrowedMask, UNBOUND_CPUMASK};
    // reserve_rt_cpu has already restricted this process to the other CPUs.
    let rest = rt_control::rt::allowed_cpus().ok()?;
    match NarrowedMask::narrow(std::path::Path::new(UNBOUND_CPUMASK), &rest) {
        Ok(Some(m)) => {
            eprintln!(
                "[demo] unbound kernel work (workqueues) kept on CPUs {rest:?} for the run \
                 (was `{}`, put back at the end)",
                m.previous()
            );
            Some(m)
        }
        Ok(None) => None,
        Err(e) => {
            eprintln!("[demo] unbound kernel work may run on CPU {rt_cpu}: {e}");
            None
        }
    }
}

/// Consecutive overruns tolerated on a virtual machine by `--overrun-fault-after auto`: runs of
/// 5 to 18 were seen in this VM's demos (2026-12-15), an empty loop stalls up to ~10 ms
/// (`rodyman bench loop`); one run in about fifteen still went past 50.
const VM_OVERRUN_FAULT_AFTER: u32 = 50;

/// Cycles without drive feedback tolerated on a virtual machine under `auto` (the map's is 10):
/// the emulated drives run on the CPU the plant and perception share, and a 2026-12-21 CI run
/// here stopped on a FeedbackTimeout with the loop's jitter at 4 ms p99 and 9 ms at worst.
const VM_FEEDBACK_TIMEOUT_CYCLES: u32 = 50;

/// What `--overrun-fault-after` gives rt_control: its `--max-consecutive-overruns` and
/// `--feedback-timeout-cycles`, if any, and a line saying why.
type Tolerance = (Option<u32>, Option<u32>, Option<String>);

/// The tolerances rt_control gets from the `--overrun-fault-after` spec and the text of
/// /proc/cpuinfo: on a virtual machine under `auto`, wider overrun and feedback limits.
fn overrun_fault_after(spec: &str, cpuinfo: &str) -> Result<Tolerance> {
    match spec {
        "auto" => {
            let vm = cpuinfo
                .lines()
                .filter(|l| l.starts_with("flags"))
                .any(|l| l.split_whitespace().any(|f| f == "hypervisor"));
            Ok(if vm {
                (
                    Some(VM_OVERRUN_FAULT_AFTER),
                    Some(VM_FEEDBACK_TIMEOUT_CYCLES),
                    Some(format!(
                        "virtual machine (cpuinfo flag `hypervisor`): rt_control faults after \
                         {VM_OVERRUN_FAULT_AFTER} consecutive overruns and \
                         {VM_FEEDBACK_TIMEOUT_CYCLES} cycles without drive feedback instead of \
                         the map's, as the host stalls this guest for milliseconds; missed \
                         deadlines are still counted (--overrun-fault-after N to choose)"
                    )),
                )
            } else {
                (None, None, None)
            })
        }
        n => {
            let v: u32 = n.parse().ok().filter(|v| *v >= 1).ok_or_else(|| {
                anyhow::anyhow!("--overrun-fault-after takes auto or a count >= 1, not `{n}`")
            })?;
            Ok((Some(v), None, None))
        }
    }
}

/// Chooses the CAN carrier and says why.
fn choose_can(requested: &str) -> Result<(String, String)> {
    match requested {
        "sim" => Ok((
            "shm".into(),
            "shared-memory stand-in bus (requested)".into(),
        )),
        "auto" => {
            if crate::demo::native_vcan_available() {
                Ok(("socketcan".into(), "vcan (native kernel support)".into()))
            } else {
                Ok((
                    "shm".into(),
                    "shared-memory stand-in bus: this kernel has no CAN (see `rodyman hil` for vcan in a VM)".into(),
                ))
            }
        }
        iface if iface.starts_with("vcan") => {
            anyhow::ensure!(
                crate::demo::native_vcan_available(),
                "--can {iface}: this kernel has no vcan; use --can sim, or run the HIL tests with `rodyman hil`"
            );
            Ok(("socketcan".into(), format!("vcan ({iface})")))
        }
        other => anyhow::bail!("--can takes auto, sim or a vcan interface, not `{other}`"),
    }
}

fn run_demo(a: &Args) -> Result<()> {
    // Every argument and file is checked before anything is created, cleaned, restricted or
    // started: the loop below is past the point of no return, and a refused run leaves nothing.
    let deadline = crate::cli::duration_arg("--timeout", a.timeout)?;
    let rt_cpu_choice = choose_rt_cpu(&a.rt_cpu)?;
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let (overruns, feedback_timeout, overrun_note) =
        overrun_fault_after(&a.overrun_fault_after, &cpuinfo)?;
    let (transport, can_note) = choose_can(&a.can)?;
    let target = crate::demo::parse_target(&a.target)?;
    let lut = match &a.lut {
        Some(l) => l.clone(),
        None => crate::demo::default_lut_path()?,
    };
    // What the planner and the plant would refuse once the stack runs: the map, the settings,
    // the table against both, and the target on the map's plate.
    let (map, cfg) = crate::cmd::plan::load_setup(a.map.as_ref(), a.planner_config.as_ref())?;
    let table =
        planner::lut::Lut::read(&lut).with_context(|| format!("--lut {}", lut.display()))?;
    let target_on_map =
        planner::target::parse_state(&a.target, map.dough.n_radii, map.dough.volume, 0.01)
            .with_context(|| format!("bad --target `{}`", a.target))?;
    planner::Planner::new(table, &target_on_map, &map, cfg).context("planner")?;
    install_stop_handler();
    let t0 = Instant::now();
    let out = a.out.clone();
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let stale = crate::demo::clear_planner_logs(&out.join("planner"))?;
    if stale > 0 {
        eprintln!(
            "[demo] removed {stale} decision log(s) of an earlier run from {}",
            out.join("planner").display()
        );
    }
    // Resources of a crashed earlier run are removed, not fatal.
    let cleaned = ipc_schema::ports::cleanup_dead_nodes()?;
    if cleaned.removed > 0 {
        eprintln!(
            "[demo] removed the iceoryx2 resources of {} dead process(es) of an earlier run",
            cleaned.removed
        );
    }
    let rt_cpu = reserve_rt_cpu(rt_cpu_choice)?;
    // Unbound kernel work off the reserved CPU for the run (demo::kernel_work); put back on drop.
    let _kernel_work = rt_cpu.and_then(keep_kernel_work_off);
    // Host steal on the loop's CPU, to tell the VM's stalls from the stack's (demo::steal).
    let steal = rt_cpu.and_then(|cpu| match crate::demo::steal::StealClock::start(cpu) {
        Ok(c) => Some(c),
        Err(e) => {
            eprintln!("[demo] host steal time not measured: {e}");
            None
        }
    });
    eprintln!("[demo] CAN: {can_note}");
    let map_args: Vec<String> = a
        .map
        .as_ref()
        .map(|m| vec!["--map".into(), m.display().to_string()])
        .unwrap_or_default();
    let rodyman = std::env::current_exe()?;
    let mut plan = crate::demo::ChildPlan::new(a, &map_args, &transport, &lut, &out)?;
    if let Some(cpu) = rt_cpu {
        plan.rt_control
            .extend(["--cpu".to_string(), cpu.to_string()]);
    }
    if let Some(n) = overruns {
        plan.rt_control
            .extend(["--max-consecutive-overruns".to_string(), n.to_string()]);
    }
    if let Some(n) = feedback_timeout {
        plan.rt_control
            .extend(["--feedback-timeout-cycles".to_string(), n.to_string()]);
    }
    if let Some(note) = &overrun_note {
        eprintln!("[demo] {note}");
    }

    let mut sup = Supervisor::new(&out.join("logs"))?;
    let mut monitor = Monitor::open(&target)?;
    // Order matters: drives answer before rt_control enables them; rt_control holds before the
    // planner streams; the plant's first frame exists before perception and the planner start.
    // The emulated drives run SCHED_FIFO where permitted (see drives::EMULATOR_PRIORITY).
    if crate::cmd::drives::emulator_fifo_permitted() {
        let mut args = vec![
            "-f".to_string(),
            crate::cmd::drives::EMULATOR_PRIORITY.into(),
            rodyman.display().to_string(),
        ];
        args.extend(plan.drives.iter().cloned());
        sup.spawn("drives", Path::new("chrt"), &args)?;
    } else {
        eprintln!(
            "[demo] SCHED_FIFO not permitted: the drive emulator runs under normal scheduling"
        );
        sup.spawn("drives", &rodyman, &plan.drives)?;
    }
    sup.spawn("rt_control", &sibling("rt_control")?, &plan.rt_control)?;
    monitor.wait_for_holding(&mut sup, Duration::from_secs(30))?;
    sup.spawn("plant", &rodyman, &plan.plant)?;
    sup.spawn("perception", &sibling("perception")?, &plan.perception)?;
    sup.spawn("planner", &sibling("planner")?, &plan.planner)?;

    // Each drill runs once; the killed child is restarted inside the drill, so any other exit
    // of a child is unexpected.
    let mut planner_drilled = false;
    let mut perception_drilled = false;
    let mut drill_notes: Vec<String> = overrun_note.into_iter().collect();
    let outcome = loop {
        if stop_requested() {
            break crate::demo::Outcome::Interrupted;
        }
        if t0.elapsed() > deadline {
            break crate::demo::Outcome::TimedOut;
        }
        if let Some((name, st)) = sup.reap().into_iter().next() {
            // The planner exits right after it publishes Done or Failed: an outcome, not a crash.
            // It also exits when rt_control reports a fault: then the fault is the outcome.
            if name == "planner" {
                let event = monitor.poll()?;
                if let Some(o) = crate::demo::planner_exit_outcome(event, monitor.rt_fault()) {
                    break o;
                }
            }
            monitor.finish();
            break_with_log(&out, &name);
            return Err(anyhow::anyhow!(
                "{name} exited unexpectedly ({st}); its log: {}",
                out.join("logs").join(format!("{name}.log")).display()
            ));
        }
        match monitor.poll()? {
            MonitorEvent::Done => break crate::demo::Outcome::Done,
            MonitorEvent::Failed => break crate::demo::Outcome::PlannerGaveUp,
            MonitorEvent::Fault(code) => break crate::demo::Outcome::Fault(code),
            MonitorEvent::Running => {}
        }
        // Fault drills (issue 7): kill a process and check what the rest does.
        if let Some(k) = a.kill_planner_at {
            if !planner_drilled && monitor.executing_action() == Some(k) && monitor.pin_moving() {
                eprintln!("\n[demo] drill: killing the planner during action {k}");
                sup.signal("planner", libc::SIGKILL)?;
                planner_drilled = true;
                let verdict = monitor.expect_controlled_stop(Duration::from_secs(5))?;
                drill_notes.push(verdict);
                sup.wait_for("planner", Duration::from_secs(2));
                let recovered = monitor.recover_after_planner_loss(Duration::from_secs(15))?;
                eprintln!("\n[demo] drill: {recovered}; restarting the planner");
                drill_notes.push(recovered);
                sup.restart("planner", &sibling("planner")?, &plan.planner)?;
            }
        }
        if let Some(k) = a.kill_perception_at {
            if !perception_drilled && monitor.actions_done() >= k && monitor.waiting_observation() {
                eprintln!("\n[demo] drill: killing perception after action {k}");
                sup.signal("perception", libc::SIGKILL)?;
                perception_drilled = true;
                let verdict = monitor.expect_no_motion(Duration::from_secs(4))?;
                drill_notes.push(verdict);
                sup.wait_for("perception", Duration::from_secs(2));
                sup.restart("perception", &sibling("perception")?, &plan.perception)?;
            }
        }
        monitor.print_progress(a.max_actions);
        std::thread::sleep(Duration::from_millis(2));
    };
    eprintln!();
    eprintln!("[demo] {outcome}; stopping the stack");
    sup.stop_all(Duration::from_secs(5));
    monitor.finish();
    let summary = monitor.write_report(
        &out,
        &crate::demo::monitor::RunEnd {
            target_spec: &a.target,
            can_note: &can_note,
            duration_s: t0.elapsed().as_secs_f64(),
            notes: &drill_notes,
            outcome: &outcome,
            rt_cpu_steal_ms: steal.as_ref().and_then(|c| c.elapsed_ms().ok()),
        },
        &sup,
    )?;
    crate::outln!("{}", serde_json::to_string_pretty(&summary)?)?;
    eprintln!("[demo] report: {}", out.join("report.html").display());
    if a.check {
        anyhow::ensure!(
            matches!(
                outcome,
                crate::demo::Outcome::Done | crate::demo::Outcome::PlannerGaveUp
            ),
            "check: the run ended with `{outcome}`"
        );
        anyhow::ensure!(summary.actions > 0, "check: no action was executed");
        // A shared 2-core VM (no PREEMPT_RT, the SPH plant beside the loop) misses 1 kHz
        // deadlines whatever the priority: `rodyman bench loop` measured an EMPTY loop missing
        // 0.3 % of them here, and the host takes the loop's CPU away for milliseconds at a time
        // (3.4 % of a run once). The check allows 1 % of the cycles plus one per millisecond
        // stolen from the loop's CPU (demo::steal) and the summary reports both; a run of
        // consecutive overruns is a controller fault, which fails the check.
        let cycles = summary.duration_s * 1000.0;
        let allowed = crate::demo::steal::allowed_missed_deadlines(cycles, summary.rt_cpu_steal_ms);
        anyhow::ensure!(
            (summary.missed_deadlines as f64) <= allowed,
            "check: {} missed deadlines in about {:.0} cycles, more than 1 % plus one per \
             millisecond the host took from the loop's CPU (host steal {})",
            summary.missed_deadlines,
            cycles,
            crate::demo::steal::fmt_ms(summary.rt_cpu_steal_ms)
        );
        if a.max_actions >= 12 {
            anyhow::ensure!(
                summary.final_cost <= 0.1,
                "check: final cost {:.3} > 0.1",
                summary.final_cost
            );
        }
    }
    Ok(())
}

fn break_with_log(out: &Path, name: &str) {
    let log = out.join("logs").join(format!("{name}.log"));
    if let Ok(s) = std::fs::read_to_string(&log) {
        let tail: Vec<&str> = s.lines().rev().take(12).collect();
        eprintln!("[demo] last lines of {}:", log.display());
        for l in tail.into_iter().rev() {
            eprintln!("    {l}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{
        choose_rt_cpu, overrun_fault_after, reserve_rt_cpu, VM_FEEDBACK_TIMEOUT_CYCLES,
        VM_OVERRUN_FAULT_AFTER,
    };

    #[test]
    fn overrun_tolerance_is_the_maps_on_bare_metal_and_wider_on_a_virtual_machine() {
        let metal = "processor\t: 0\nflags\t\t: fpu vme sse2 avx2\n";
        let vm = "processor\t: 0\nflags\t\t: fpu vme sse2 hypervisor avx2\n";
        assert_eq!(
            overrun_fault_after("auto", metal).unwrap(),
            (None, None, None)
        );
        let (n, feedback, note) = overrun_fault_after("auto", vm).unwrap();
        assert_eq!(n, Some(VM_OVERRUN_FAULT_AFTER));
        assert_eq!(feedback, Some(VM_FEEDBACK_TIMEOUT_CYCLES));
        let note = note.unwrap();
        assert!(note.contains("hypervisor") && note.contains("without drive feedback"));
        // A flag is a whole word: `hypervisor_x` is not it.
        let other = "flags\t\t: fpu hypervisor_x\n";
        assert_eq!(
            overrun_fault_after("auto", other).unwrap(),
            (None, None, None)
        );
        assert_eq!(overrun_fault_after("7", vm).unwrap(), (Some(7), None, None));
        for bad in ["0", "-3", "many", ""] {
            let e = overrun_fault_after(bad, vm).unwrap_err().to_string();
            assert!(e.contains("--overrun-fault-after"), "{bad}: {e}");
        }
    }

    #[test]
    fn every_bad_argument_or_file_is_refused_before_the_report_directory_exists() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("demo");
        let corrupt = d.path().join("corrupt.lut");
        let mut bytes = std::fs::read(crate::demo::default_lut_path().unwrap()).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0xFF;
        std::fs::write(&corrupt, bytes).unwrap();
        let bad_map = d.path().join("map.toml");
        std::fs::write(
            &bad_map,
            hw_config::map::DEFAULT_MAP_TOML.replacen("period_us = 1000", "period_us = 0", 1),
        )
        .unwrap();
        let bad_config = d.path().join("planner.toml");
        std::fs::write(&bad_config, "[search]\nbeam = = 3\n").unwrap();
        for (args, says) in [
            (vec!["--rt-cpu", "fast"], "--rt-cpu"),
            (vec!["--rt-cpu", "4095"], "--rt-cpu 4095"),
            (vec!["--can", "bogus"], "--can"),
            (vec!["--target", "square:0.2"], "bad --target"),
            (vec!["--target", "circle:0.5"], "planner"),
            (vec!["--overrun-fault-after", "0"], "--overrun-fault-after"),
            (vec!["--lut", corrupt.to_str().unwrap()], "--lut"),
            (vec!["--lut", "/nonexistent.lut"], "/nonexistent.lut"),
            (vec!["--map", bad_map.to_str().unwrap()], "map.toml"),
            (
                vec!["--planner-config", bad_config.to_str().unwrap()],
                "planner.toml",
            ),
        ] {
            let mut v: Vec<String> = args.iter().map(|s| s.to_string()).collect();
            v.extend(["--out".to_string(), out.display().to_string()]);
            let e = format!("{:#}", super::run(&v).unwrap_err());
            assert!(e.contains(says), "{args:?}: {e}");
            assert!(
                !out.exists(),
                "{args:?}: the report directory was made first"
            );
        }
    }

    #[test]
    fn a_timeout_no_duration_holds_is_refused_before_anything_starts() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("demo");
        for bad in ["1e300", "nan", "-5"] {
            let args = vec![
                format!("--timeout={bad}"),
                "--out".to_string(),
                out.display().to_string(),
            ];
            let e = super::run(&args).unwrap_err().to_string();
            assert!(e.starts_with("--timeout"), "{bad}: {e}");
            assert!(!out.exists(), "{bad}: the report directory was made first");
        }
    }

    #[test]
    fn a_bad_rt_cpu_is_refused_naming_what_it_takes() {
        let e = choose_rt_cpu("fast").unwrap_err().to_string();
        assert!(e.contains("auto, none or a CPU number"), "{e}");
        let e = choose_rt_cpu("4095").unwrap_err().to_string();
        assert!(
            e.contains("--rt-cpu 4095") && e.contains("may run on CPUs"),
            "{e}"
        );
        assert_eq!(choose_rt_cpu("none").unwrap(), None);
    }

    #[test]
    fn reserving_a_cpu_restricts_this_thread_to_the_others() {
        // On this thread only (sched_setaffinity on pid 0 is per thread), so the other tests
        // keep their CPUs.
        let before = rt_control::rt::allowed_cpus().unwrap();
        std::thread::spawn(
            move || match reserve_rt_cpu(choose_rt_cpu("auto").unwrap()).unwrap() {
                Some(cpu) => {
                    let now = rt_control::rt::allowed_cpus().unwrap();
                    assert!(!now.contains(&cpu));
                    assert_eq!(now.len(), before.len() - 1);
                }
                None => assert_eq!(before.len(), 1),
            },
        )
        .join()
        .unwrap();
    }
}
