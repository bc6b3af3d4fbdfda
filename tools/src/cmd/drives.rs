//! `rodyman drives`: the CiA 402 drive emulator for every drive of the hardware map, on the map's
//! buses (SocketCAN interfaces such as vcan in the HIL VM, or the shared-memory stand-in), as a
//! separate process the real `rt_control` (or any CANopen master) talks to.
//!
//! One thread polls all buses: frames are answered as they come (`poll(2)` on the sockets, short
//! sleeps on the stand-in), heartbeats go out every 100 ms. The drive model is
//! `rt_control::can::emulator` (CiA 402 state machine, second-order position loop, limits).
//!
//! Fault SPEC (`--fault`, repeatable): `JOINT:KIND[=VALUE]@WHEN`
//!
//! * KIND: `silent` (stop answering), `emcy[=CODE]` (EMCY + Fault; CODE hex `0x2310` default or
//!   decimal), `jump[=RAD]` (position jump, default 0.05 rad), `late[=SYNCS]` (every TPDO answers
//!   SYNCS SYNCs late, default 3), `quickstop` (the drive's own quick stop, no fault), `heal`
//!   (end silent/late);
//! * WHEN: `T` seconds after the emulator started, or `op+T`: T seconds after that drive first
//!   reached Operation Enabled (start-up time independent, for scripted HIL checks).
//!
//! Example: `rodyman drives --transport socketcan --fault arm_left_3_joint:emcy=0x2310@op+1.5`.
//! On SIGINT/SIGTERM or after `--duration` it prints a JSON summary on stdout.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hw_config::map::HardwareMap;
use hw_config::model::JOINT_NAMES;
use rt_control::can::emulator::{initial_posture, BusEmulator, DriveDynamics, InjectedFault};
use rt_control::can::{AnyTransport, CanTransport, TransportKind};
use serde_json::json;

#[derive(clap::Parser, Debug)]
#[command(about = "CiA 402 drive emulator for every drive of the hardware map")]
struct Args {
    /// Hardware map (default: the shipped map).
    #[arg(long)]
    map: Option<std::path::PathBuf>,
    /// Medium: `socketcan` (the map's interfaces) or `shm` (shared-memory stand-in, not CAN).
    #[arg(long, default_value = "shm")]
    transport: String,
    /// Fault to inject, `JOINT:KIND[=VALUE]@WHEN` (see `rodyman drives` module docs); repeatable.
    #[arg(long = "fault", value_name = "SPEC")]
    faults: Vec<String>,
    /// Exit after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    duration: Option<f64>,
    /// Starting posture: `posture` (the map's natural posture) or `zero`.
    #[arg(long, default_value = "posture")]
    start: String,
    /// Position-loop bandwidth of the emulated drives, Hz.
    #[arg(long, default_value_t = 40.0)]
    bandwidth: f64,
    /// Velocity feedforward of the drives' position loop from the CSP target increments, 0 to 1
    /// (1: interpolated targets followed with no steady lag, as CSP drives do; 0: the bare loop,
    /// 7 ms behind a ramp at 40 Hz).
    #[arg(long, default_value_t = 1.0)]
    velocity_feedforward: f64,
    /// Write the DBC of this map to FILE and exit.
    #[arg(long, value_name = "FILE")]
    write_dbc: Option<std::path::PathBuf>,
}

/// When a scheduled fault fires.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultTime {
    /// Seconds after the emulator started.
    AfterStart(f64),
    /// Seconds after the drive first reached Operation Enabled.
    AfterEnabled(f64),
}

/// A parsed `--fault` SPEC.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    /// Joint index in JOINT_NAMES.
    pub joint: usize,
    /// What.
    pub fault: InjectedFault,
    /// When.
    pub when: FaultTime,
    /// The text given.
    pub text: String,
}

fn parse_seconds(s: &str, spec: &str) -> Result<f64> {
    let t: f64 = s
        .parse()
        .map_err(|_| anyhow::anyhow!("fault `{spec}`: `{s}` is not a time in seconds"))?;
    if !t.is_finite() || t < 0.0 {
        bail!("fault `{spec}`: time {s} must be a non-negative number of seconds");
    }
    Ok(t)
}

/// Parses `JOINT:KIND[=VALUE]@WHEN`.
pub fn parse_fault(spec: &str) -> Result<FaultSpec> {
    let (joint, rest) = spec
        .split_once(':')
        .ok_or_else(|| anyhow::anyhow!("fault `{spec}`: expected JOINT:KIND[=VALUE]@WHEN"))?;
    let joint_index = JOINT_NAMES
        .iter()
        .position(|n| *n == joint)
        .ok_or_else(|| anyhow::anyhow!("fault `{spec}`: unknown joint `{joint}`"))?;
    let (what, when) = rest
        .split_once('@')
        .ok_or_else(|| anyhow::anyhow!("fault `{spec}`: missing @WHEN (seconds, or op+SECONDS)"))?;
    let (kind, value) = match what.split_once('=') {
        Some((k, v)) => (k, Some(v)),
        None => (what, None),
    };
    let fault = match (kind, value) {
        ("silent", None) => InjectedFault::Silent,
        ("heal", None) => InjectedFault::Heal,
        ("quickstop", None) => InjectedFault::QuickStop,
        ("emcy", v) => {
            let code = match v {
                None => 0x2310,
                Some(v) => {
                    let parsed = match v.strip_prefix("0x").or_else(|| v.strip_prefix("0X")) {
                        Some(hex) => u16::from_str_radix(hex, 16),
                        None => v.parse::<u16>(),
                    };
                    parsed.map_err(|_| {
                        anyhow::anyhow!("fault `{spec}`: EMCY code `{v}` is not a 16-bit number")
                    })?
                }
            };
            if code == 0 {
                bail!("fault `{spec}`: EMCY code 0 means \"no error\"");
            }
            InjectedFault::Emcy { code }
        }
        ("jump", v) => {
            let rad = match v {
                None => 0.05,
                Some(v) => v
                    .parse::<f64>()
                    .ok()
                    .filter(|r| r.is_finite())
                    .ok_or_else(|| {
                        anyhow::anyhow!("fault `{spec}`: jump `{v}` is not a number of radians")
                    })?,
            };
            InjectedFault::PositionJump { rad }
        }
        ("late", v) => {
            let syncs = match v {
                None => 3,
                Some(v) => v
                    .parse::<u8>()
                    .ok()
                    .filter(|&s| (1..=rt_control::can::emulator::MAX_TPDO_DELAY).contains(&s))
                    .ok_or_else(|| {
                        anyhow::anyhow!(
                            "fault `{spec}`: late `{v}` must be 1..={} SYNCs",
                            rt_control::can::emulator::MAX_TPDO_DELAY
                        )
                    })?,
            };
            InjectedFault::LateTpdo { syncs }
        }
        ("silent" | "heal" | "quickstop", Some(_)) => {
            bail!("fault `{spec}`: `{kind}` takes no value")
        }
        (other, _) => {
            bail!("fault `{spec}`: unknown kind `{other}` (silent, emcy, jump, late, quickstop, heal)")
        }
    };
    let when = match when.strip_prefix("op+") {
        Some(t) => FaultTime::AfterEnabled(parse_seconds(t, spec)?),
        None => FaultTime::AfterStart(parse_seconds(when, spec)?),
    };
    Ok(FaultSpec {
        joint: joint_index,
        fault,
        when,
        text: spec.to_owned(),
    })
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

fn install_signal_handlers() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: `on_signal` is an `extern "C"` function that only stores to an atomic, which is
        // async-signal-safe; `signal` has no other preconditions.
        unsafe { libc::signal(sig, on_signal as *const () as libc::sighandler_t) };
    }
}

/// Entry point.
/// SCHED_FIFO priority the emulated drives run at where permitted, by the demo and `bench loop`
/// (and tools/scripts/hil/*.sh): just below rt_control's (the map's 80), because the emulator
/// stands for hardware that is never descheduled. Under normal scheduling a compiler beside the
/// demo starved it into a feedback timeout.
pub const EMULATOR_PRIORITY: &str = "70";

/// Whether `chrt -f EMULATOR_PRIORITY` is permitted here (root, or CAP_SYS_NICE).
pub fn emulator_fifo_permitted() -> bool {
    std::process::Command::new("chrt")
        .args(["-f", EMULATOR_PRIORITY, "true"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

pub fn run(args: &[String]) -> Result<()> {
    let a: Args = crate::cli::parse("drives", args)?;
    // As rt_control does: the emulator indexes the stack's joint arrays by each drive's joint,
    // which only a validated map guarantees to be one of JOINT_NAMES (and the DBC of an invalid
    // map would describe a bus that cannot run).
    let map = HardwareMap::load_validated(a.map.as_deref())?;
    if let Some(path) = &a.write_dbc {
        std::fs::write(path, rt_control::can::dbc::render(&map))
            .with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!(
            "drives: wrote the DBC of {} to {}",
            map.origin(),
            path.display()
        );
        return Ok(());
    }
    let kind: TransportKind = a
        .transport
        .parse()
        .map_err(|e: String| anyhow::anyhow!(e))?;
    let q0 = match a.start.as_str() {
        "posture" => initial_posture(&map),
        "zero" => [0.0; 18],
        other => bail!("--start `{other}`: expected posture or zero"),
    };
    if !(a.bandwidth.is_finite() && a.bandwidth > 0.0 && a.bandwidth < 500.0) {
        bail!("--bandwidth {} must be in (0, 500) Hz", a.bandwidth);
    }
    if !(0.0..=1.0).contains(&a.velocity_feedforward) {
        bail!(
            "--velocity-feedforward {} must be in [0, 1]",
            a.velocity_feedforward
        );
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration {d} must be a positive number of seconds");
        }
    }
    let mut pending: Vec<FaultSpec> = a
        .faults
        .iter()
        .map(|s| parse_fault(s))
        .collect::<Result<_>>()?;
    let dynamics = DriveDynamics {
        bandwidth_hz: a.bandwidth,
        velocity_feedforward: a.velocity_feedforward,
        ..DriveDynamics::default()
    };

    let mut buses = Vec::new();
    for (i, b) in map.buses.iter().enumerate() {
        let t = AnyTransport::open(kind, &b.name, &b.interface, b.fd, "drives")?;
        let e = BusEmulator::from_map(&map, i, &q0, dynamics)?;
        buses.push((t, e));
    }
    let medium = match kind {
        TransportKind::SocketCan => format!(
            "SocketCAN ({})",
            map.buses
                .iter()
                .map(|b| b.interface.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        TransportKind::Shm => "the shared-memory CAN stand-in (iceoryx2, not CAN)".to_owned(),
    };
    eprintln!(
        "drives: emulating {} drives on {} buses over {medium}; {} fault(s) scheduled",
        map.drives.len(),
        map.buses.len(),
        pending.len()
    );
    install_signal_handlers();

    let start = Instant::now();
    let mut enabled_at: [Option<f64>; 18] = [None; 18];
    let mut injected = Vec::new();
    let mut tx_errors = vec![0u64; buses.len()];
    let mut tx_frames = vec![0u64; buses.len()];
    let fds: Vec<libc::pollfd> = buses
        .iter()
        .filter_map(|(t, _)| t.raw_fd())
        .map(|fd| libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let all_sockets = fds.len() == buses.len();
    let mut fds = fds;
    // Answers are collected first, then sent (the transport is borrowed by recv meanwhile).
    let mut outbox: Vec<rt_control::can::CanFrame> = Vec::with_capacity(1024);

    while !STOP.load(Ordering::Relaxed) {
        let t = start.elapsed().as_secs_f64();
        if a.duration.is_some_and(|d| t >= d) {
            break;
        }
        let now_ns = ipc_schema::monotonic_ns();
        let mut any = false;
        for (i, (transport, emu)) in buses.iter_mut().enumerate() {
            outbox.clear();
            emu.tick(now_ns, &mut |f| outbox.push(*f));
            for _ in 0..512 {
                match transport.recv() {
                    Ok(Some(f)) => {
                        any = true;
                        emu.on_frame(&f, &mut |f| outbox.push(*f));
                    }
                    Ok(None) => break,
                    Err(e) => {
                        eprintln!("drives: bus {}: receive failed: {e}", emu.name());
                        break;
                    }
                }
                if outbox.len() > 200 {
                    break;
                }
            }
            for f in &outbox {
                match transport.send(f) {
                    Ok(()) => tx_frames[i] += 1,
                    Err(_) => tx_errors[i] += 1,
                }
            }
            for d in emu.drives() {
                if d.state() == rt_control::can::Cia402State::OperationEnabled
                    && enabled_at[d.joint()].is_none()
                {
                    enabled_at[d.joint()] = Some(t);
                    eprintln!(
                        "drives: {} operation enabled at {t:.3} s",
                        JOINT_NAMES[d.joint()]
                    );
                }
            }
        }
        let mut k = 0;
        while k < pending.len() {
            let f = &pending[k];
            let due = match f.when {
                FaultTime::AfterStart(s) => t >= s,
                FaultTime::AfterEnabled(s) => enabled_at[f.joint].is_some_and(|e| t >= e + s),
            };
            if due {
                let f = pending.swap_remove(k);
                for (_, emu) in buses.iter_mut() {
                    if let Some(d) = emu.drive_for_joint_mut(f.joint) {
                        d.inject(f.fault);
                    }
                }
                eprintln!("drives: injected `{}` at {t:.3} s", f.text);
                injected.push(json!({"spec": f.text, "joint": JOINT_NAMES[f.joint], "t_s": t}));
            } else {
                k += 1;
            }
        }
        if !any {
            if all_sockets && !fds.is_empty() {
                // SAFETY: `fds` is a valid array of `fds.len()` pollfd structs owned by us.
                unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, 1) };
            } else {
                std::thread::sleep(Duration::from_micros(100));
            }
        }
    }

    let drives: Vec<_> = buses
        .iter()
        .flat_map(|(_, emu)| {
            emu.drives().iter().map(move |d| {
                json!({
                    "joint": JOINT_NAMES.get(d.joint()).copied().unwrap_or("?"),
                    "bus": emu.name(),
                    "node": d.node(),
                    "state": d.state().name(),
                    "nmt": format!("{:?}", d.nmt()),
                    "position": d.position(),
                    "syncs": d.stats.syncs,
                    "rpdos": d.stats.rpdos,
                    "tpdos": d.stats.tpdos,
                    "emcys": d.stats.emcys,
                    "enables": d.stats.enables,
                    "faults_injected": d.stats.faults_injected,
                })
            })
        })
        .collect();
    let bus_json: Vec<_> = buses
        .iter()
        .enumerate()
        .map(|(i, (t, e))| json!({"name": e.name(), "medium": t.name(), "tx_frames": tx_frames[i], "tx_errors": tx_errors[i], "rx_ignored": e.rx_ignored}))
        .collect();
    let pending_json: Vec<_> = pending.iter().map(|f| f.text.clone()).collect();
    let summary = json!({
        "transport": a.transport,
        "duration_s": start.elapsed().as_secs_f64(),
        "buses": bus_json,
        "drives": drives,
        "faults_injected": injected,
        "faults_not_fired": pending_json,
    });
    crate::outln!("{}", serde_json::to_string_pretty(&summary)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_specs_parse_with_defaults_and_both_time_bases() {
        let f = parse_fault("arm_left_3_joint:emcy@5.0").unwrap();
        assert_eq!(f.joint, 4);
        assert_eq!(f.fault, InjectedFault::Emcy { code: 0x2310 });
        assert_eq!(f.when, FaultTime::AfterStart(5.0));
        let f = parse_fault("neck_2_joint:emcy=0x8611@op+1.5").unwrap();
        assert_eq!(f.fault, InjectedFault::Emcy { code: 0x8611 });
        assert_eq!(f.when, FaultTime::AfterEnabled(1.5));
        assert_eq!(
            parse_fault("torso_1_joint:jump=-0.1@2").unwrap().fault,
            InjectedFault::PositionJump { rad: -0.1 }
        );
        assert_eq!(
            parse_fault("torso_1_joint:late@2").unwrap().fault,
            InjectedFault::LateTpdo { syncs: 3 }
        );
        assert_eq!(
            parse_fault("torso_1_joint:silent@0").unwrap().fault,
            InjectedFault::Silent
        );
        assert_eq!(
            parse_fault("arm_right_3_joint:quickstop@op+1")
                .unwrap()
                .fault,
            InjectedFault::QuickStop
        );
    }

    #[test]
    fn a_map_with_a_drive_on_an_unknown_joint_is_refused_before_any_emulator_runs() {
        let d = tempfile::tempdir().unwrap();
        let map = d.path().join("bad.toml");
        let text = hw_config::map::DEFAULT_MAP_TOML.replacen(
            "joint = \"neck_2_joint\"",
            "joint = \"neck_3_joint\"",
            1,
        );
        assert_ne!(text, hw_config::map::DEFAULT_MAP_TOML);
        std::fs::write(&map, text).unwrap();
        let dbc = d.path().join("bad.dbc");
        let m = map.display().to_string();
        for extra in [
            vec!["--write-dbc".to_string(), dbc.display().to_string()],
            vec!["--duration".to_string(), "0.2".to_string()],
        ] {
            let mut args = vec!["--map".to_string(), m.clone()];
            args.extend(extra);
            let e = run(&args).expect_err("refused").to_string();
            assert!(
                e.contains("bad.toml") && e.contains("neck_3_joint") && !e.contains('\n'),
                "{args:?}: {e}"
            );
        }
        assert!(!dbc.exists());
    }

    #[test]
    fn bad_fault_specs_are_refused_with_a_message_naming_the_problem() {
        let cases = [
            ("nose_joint:silent@1", "unknown joint"),
            ("torso_1_joint:explode@1", "unknown kind"),
            ("torso_1_joint:silent", "missing @WHEN"),
            ("torso_1_joint:silent@soon", "not a time"),
            ("torso_1_joint:silent@-1", "non-negative"),
            ("torso_1_joint:emcy=0x1FFFF@1", "16-bit"),
            ("torso_1_joint:emcy=0@1", "no error"),
            ("torso_1_joint:late=99@1", "SYNCs"),
            ("torso_1_joint:jump=far@1", "radians"),
            ("torso_1_joint:silent=3@1", "takes no value"),
            ("torso_1_joint:quickstop=1@1", "takes no value"),
            ("torso_1_joint", "expected JOINT"),
        ];
        for (spec, needle) in cases {
            let e = parse_fault(spec).unwrap_err().to_string();
            assert!(e.contains(needle), "`{spec}`: {e}");
        }
    }
}
