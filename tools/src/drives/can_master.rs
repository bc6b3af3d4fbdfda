//! `rodyman-can-master`: a minimal CANopen master for HIL checks. It brings every drive of the
//! hardware map up through the CiA 402 state machine with `rt_control::can::DriveSet`, holds the
//! posture found at enabling for `--hold` seconds at the map's control rate (absolute-time
//! `clock_nanosleep`), checks the drives every cycle, and prints a JSON report on stdout.
//!
//! Without `--observe` the first drive fault stops the run (quick stop, exit code 3); with it the
//! master keeps holding and records the first detection of every (joint, kind), so one run can
//! check several injected faults. Used by `tests/tests/hil_*.rs` through `rodyman hil`; the full
//! loop with CLIK is `rt_control`.

use std::time::Instant;

use anyhow::{bail, Result};
use clap::Parser;
use hw_config::map::HardwareMap;
use hw_config::model::JOINT_NAMES;
use rt_control::can::{
    AnyTransport, DriveFaultKind, DriveSet, DriveSetLimits, EnableProgress, TransportKind, JOINTS,
};
use serde_json::json;

#[derive(Parser, Debug)]
#[command(
    name = "rodyman-can-master",
    about = "Enable all drives of the map and hold (HIL checks)"
)]
struct Args {
    /// Hardware map (default: the shipped map).
    #[arg(long)]
    map: Option<std::path::PathBuf>,
    /// `socketcan` or `shm`.
    #[arg(long, default_value = "socketcan")]
    transport: String,
    /// Seconds to hold after all drives are enabled.
    #[arg(long, default_value_t = 2.0)]
    hold: f64,
    /// Keep holding through faults and report every first detection.
    #[arg(long)]
    observe: bool,
    /// Seconds allowed for enabling.
    #[arg(long, default_value_t = 10.0)]
    enable_timeout: f64,
    /// Largest accepted SYNC lag of a TPDO (emulated VMs need 1 or 2).
    #[arg(long, default_value_t = 2)]
    max_sync_lag: u8,
    /// Cycles without a TPDO before a feedback timeout (default: the map's).
    #[arg(long)]
    feedback_timeout: Option<u64>,
}

fn kind_name(k: &DriveFaultKind) -> &'static str {
    match k {
        DriveFaultKind::Fault { .. } => "fault",
        DriveFaultKind::FeedbackTimeout { .. } => "feedback_timeout",
        DriveFaultKind::LateFeedback { .. } => "late_feedback",
        DriveFaultKind::PositionJump => "position_jump",
        DriveFaultKind::BusOff { .. } => "bus_off",
    }
}

fn now_ts() -> libc::timespec {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts
}

fn add_ns(ts: &mut libc::timespec, ns: i64) {
    let total = ts.tv_nsec + ns;
    ts.tv_sec += total.div_euclid(1_000_000_000);
    ts.tv_nsec = total.rem_euclid(1_000_000_000);
}

fn ts_ns(ts: &libc::timespec) -> i128 {
    i128::from(ts.tv_sec) * 1_000_000_000 + i128::from(ts.tv_nsec)
}

fn run() -> Result<i32> {
    let a = Args::parse();
    let map = HardwareMap::load_validated(a.map.as_deref())?;
    let kind: TransportKind = a
        .transport
        .parse()
        .map_err(|e: String| anyhow::anyhow!(e))?;
    let hold_ok = a.hold.is_finite() && a.hold >= 0.0;
    let timeout_ok = a.enable_timeout.is_finite() && a.enable_timeout > 0.0;
    if !(hold_ok && timeout_ok) {
        bail!("--hold and --enable-timeout must be non-negative seconds");
    }
    let transports = map
        .buses
        .iter()
        .map(|b| AnyTransport::open(kind, &b.name, &b.interface, b.fd, "can_master"))
        .collect::<Result<Vec<_>, _>>()?;
    let mut ds = DriveSet::new(&map, transports)?;
    let period_ns = i64::from(map.rt.period_us) * 1000;
    let period_s = map.period();
    ds.set_limits(DriveSetLimits {
        max_sync_lag: a.max_sync_lag,
        enable_timeout_cycles: (a.enable_timeout / period_s) as u64,
        feedback_timeout_cycles: a
            .feedback_timeout
            .unwrap_or(ds.limits().feedback_timeout_cycles),
        ..*ds.limits()
    });
    let mode = std::env::var("RODYMAN_HIL_MODE").unwrap_or_else(|_| "none".into());
    eprintln!(
        "can_master: {} drives on {} buses ({}, HIL mode {mode})",
        JOINTS,
        map.buses.len(),
        a.transport
    );

    let t0 = Instant::now();
    let mut next = now_ts();
    let mut cycle: u64 = 0;
    ds.start(cycle)?;
    let mut enabled_cycle: Option<u64> = None;
    let mut hold_q = [0.0; JOINTS];
    let mut faults: Vec<serde_json::Value> = Vec::new();
    let mut seen: Vec<(usize, &'static str)> = Vec::new();
    let mut overruns = 0u64;
    let mut max_late_ns = 0i128;
    let mut failed: Option<usize> = None;
    let mut stopped_on_fault = false;
    let hold_cycles = (a.hold / period_s).round() as u64;
    let mut write_errors = 0u64;

    loop {
        cycle += 1;
        add_ns(&mut next, period_ns);
        // SAFETY: `next` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &next,
                std::ptr::null_mut(),
            )
        };
        let late = ts_ns(&now_ts()) - ts_ns(&next);
        max_late_ns = max_late_ns.max(late);
        if late > i128::from(period_ns) {
            // Missed periods are skipped, not replayed: a burst of SYNCs would only make every
            // drive's answer look late.
            let missed = (late / i128::from(period_ns)) as i64;
            overruns += missed as u64;
            add_ns(&mut next, missed * period_ns);
        }
        ds.poll(cycle);
        match enabled_cycle {
            None => match ds.enable_step(cycle) {
                EnableProgress::AllEnabled => {
                    enabled_cycle = Some(cycle);
                    hold_q = ds.positions();
                    eprintln!(
                        "can_master: all drives operation enabled at cycle {cycle} ({:.3} s)",
                        t0.elapsed().as_secs_f64()
                    );
                }
                EnableProgress::Failed { joint } => {
                    failed = Some(joint);
                    eprintln!("can_master: enabling failed at {}", JOINT_NAMES[joint]);
                    break;
                }
                EnableProgress::InProgress => hold_q = ds.positions(),
            },
            Some(at) => {
                let mut stop = false;
                // Every active kind of every joint, not only the first: a joint whose TPDOs
                // stay late in the VM would mask an injected jump for the rest of the run.
                let active = (0..JOINTS).flat_map(|joint| {
                    ds.faults_of(joint, cycle)
                        .into_iter()
                        .flatten()
                        .map(move |kind| (joint, kind))
                });
                for (joint, kind) in active {
                    let joint_name = JOINT_NAMES[joint];
                    let name = kind_name(&kind);
                    if !seen.contains(&(joint, name)) {
                        seen.push((joint, name));
                        let f = rt_control::can::DriveFault { joint, kind };
                        eprintln!("can_master: {joint_name} {name} ({kind:?}) at cycle {cycle}");
                        faults.push(json!({
                            "joint": joint_name, "kind": name, "detail": f.detail(),
                            "cycle": cycle, "t_s": t0.elapsed().as_secs_f64(),
                        }));
                    }
                    stop = true;
                }
                if stop && !a.observe {
                    ds.quick_stop(cycle);
                    stopped_on_fault = true;
                    break;
                }
                if cycle - at >= hold_cycles {
                    break;
                }
            }
        }
        if ds.write(&hold_q, cycle).is_err() {
            write_errors += 1;
        }
    }

    let fb = ds.feedback();
    let drives: Vec<_> = (0..JOINTS)
        .map(|j| {
            let (bus, node) = ds.address(j);
            json!({
                "joint": JOINT_NAMES[j], "bus": map.buses[bus].name, "interface": map.buses[bus].interface,
                "node": node, "state": fb[j].state.name(), "statusword": fb[j].statusword,
                "position": fb[j].position, "counts": fb[j].position_counts, "hold": hold_q[j],
                "last_emcy": fb[j].last_emcy, "late_tpdos": fb[j].late_tpdos, "last_rx_cycle": fb[j].last_rx_cycle,
            })
        })
        .collect();
    let buses: Vec<_> = ds
        .bus_stats()
        .iter()
        .zip(&map.buses)
        .map(|(s, b)| json!({"name": b.name, "rx_frames": s.rx_frames, "rx_malformed": s.rx_malformed,
            "rx_unknown_node": s.rx_unknown_node, "tx_frames": s.tx_frames, "tx_errors": s.tx_errors, "bus_off": s.bus_off}))
        .collect();
    let report = json!({
        "hil_mode": mode,
        "transport": a.transport,
        "enabled": enabled_cycle.is_some(),
        "enable_cycle": enabled_cycle,
        "enable_failed_joint": failed.map(|j| JOINT_NAMES[j]),
        "cycles": cycle,
        "wall_s": t0.elapsed().as_secs_f64(),
        "overruns": overruns,
        "max_wakeup_late_us": (max_late_ns as f64) / 1e3,
        "write_errors": write_errors,
        "stopped_on_fault": stopped_on_fault,
        "faults": faults,
        "drives": drives,
        "buses": buses,
    });
    tools::outln!("{}", serde_json::to_string_pretty(&report)?)?;
    Ok(if failed.is_some() {
        2
    } else if stopped_on_fault {
        3
    } else {
        0
    })
}

fn main() {
    match run() {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            let mut line = format!("rodyman-can-master: {e}");
            for c in e.chain().skip(1) {
                line.push_str(&format!(": {c}"));
            }
            eprintln!("{line}");
            std::process::exit(1);
        }
    }
}
