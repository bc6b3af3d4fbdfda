//! HIL on vcan (issue 3): the emulated drives (`rodyman drives --transport socketcan`) and the
//! CANopen master (`rodyman-can-master`, i.e. `rt_control::can::DriveSet`) on the hardware map's
//! buses as vcan interfaces, created by `rodyman hil` natively or inside the virtme-ng VM, with
//! candump as an external bus peer whose log is decoded by cantools with our DBC.
//!
//! Needs the release binaries (`cargo build --release -p tools --bins`), can-utils, python3 with
//! cantools, and either a kernel with vcan or vng + qemu + a Debian kernel (`cargo xtask setup`
//! installs them). Skipped, with the reason printed, only where neither vcan nor the VM exists.
//! One VM boot per test, about 40 to 60 s on this machine.

use std::process::Command;

use serde_json::Value;
use tests::{bin, hil_mode, root};

struct Run {
    mode: String,
    master: Value,
    master_rc: i32,
    drives: Value,
    bus: Value,
}

/// One VM at a time: two emulated VMs on a 2-core machine would slow each other into timeouts.
static VM: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs tools/scripts/hil/run_drives.sh through `rodyman hil` and decodes the bus log.
///
/// Under the emulated VM (qemu without KVM, about 2.5x slower than real time here) the drive
/// emulator cannot answer 18 drives within 1 ms: SYNC answers lag 4 to 7 cycles. There the map is
/// run at a 5 ms cycle (the same protocol, the emulator integrates the same period) so that lag
/// and timeout checks keep their meaning; natively the map's own 1 ms cycle is used.
fn run_hil(drives_args: &[&str], master_args: impl Fn(&str) -> Vec<&'static str>) -> Option<Run> {
    let _one_at_a_time = VM.lock().unwrap_or_else(|e| e.into_inner());
    let mode = hil_mode()?;
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().to_str().unwrap().to_owned();
    let mut map = hw_config::map::HardwareMap::default_map();
    if mode == "vm" {
        map.rt.period_us = 5000;
    }
    let map_path = out.path().join("map.toml");
    std::fs::write(&map_path, map.to_toml_string()).unwrap();
    let map_arg = map_path.to_str().unwrap().to_owned();
    let drives_args: Vec<&str> = ["--map", map_arg.as_str()]
        .into_iter()
        .chain(drives_args.iter().copied())
        .collect();
    let master_args: Vec<&str> = ["--map", map_arg.as_str()]
        .into_iter()
        .chain(master_args(&mode))
        .collect();
    let mut cmd = Command::new(bin("rodyman"));
    cmd.current_dir(root())
        .args([
            "hil",
            "--rwdir",
            &dir,
            "--",
            "bash",
            "tools/scripts/hil/run_drives.sh",
            &dir,
        ])
        .args(&drives_args)
        .arg("--")
        .args(&master_args)
        .env("RODYMAN", bin("rodyman"));
    let t0 = std::time::Instant::now();
    let status = cmd.status().unwrap();
    eprintln!("hil run ({mode}) took {:.1} s", t0.elapsed().as_secs_f64());
    assert!(status.success(), "rodyman hil failed: {status}");
    let read = |name: &str| {
        std::fs::read_to_string(out.path().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    for f in ["master.err", "drives.err"] {
        eprintln!("--- {f}\n{}", read(f));
    }
    let master: Value = serde_json::from_str(&read("master.json")).expect("master.json");
    let drives: Value = serde_json::from_str(&read("drives.json")).expect("drives.json");
    let master_rc: i32 = read("master.rc").trim().parse().unwrap();
    let decoded = Command::new("python3")
        .arg(root().join("tools/scripts/hil/decode_candump.py"))
        .arg("--dbc")
        .arg(root().join("hw_config/can/rodyman.dbc"))
        .arg("--log")
        .arg(out.path().join("candump.log"))
        .output()
        .unwrap();
    assert!(
        decoded.status.success(),
        "decoding candump with cantools failed (is cantools installed?): {}",
        String::from_utf8_lossy(&decoded.stderr)
    );
    let bus: Value = serde_json::from_slice(&decoded.stdout).unwrap();
    Some(Run {
        mode,
        master,
        master_rc,
        drives,
        bus,
    })
}

fn node_on_bus<'a>(bus: &'a Value, drive: &Value) -> &'a Value {
    let key = format!("{}/{}", drive["interface"].as_str().unwrap(), drive["node"]);
    let n = &bus["nodes"][&key];
    assert!(
        !n.is_null(),
        "no frames of {key} ({}) in the candump log",
        drive["joint"]
    );
    n
}

#[test]
fn on_vcan_every_drive_is_enabled_through_the_state_machine_and_holds_as_candump_and_cantools_see_it(
) {
    // Holding 3 s. Natively feedback may be one cycle late and missing for 10 cycles (the map's
    // timeout); in the VM (TCG emulation, no KVM), whose vCPUs a loaded host deschedules for up to
    // ~100 ms (seen: 97.7 ms with an SPH run beside it), 25 cycles of 5 ms and 60.
    let Some(run) = run_hil(&[], |mode| {
        let (lag, timeout) = if mode == "vm" {
            ("25", "60")
        } else {
            ("1", "10")
        };
        vec![
            "--hold",
            "3",
            "--max-sync-lag",
            lag,
            "--feedback-timeout",
            timeout,
            "--enable-timeout",
            "30",
        ]
    }) else {
        return;
    };
    let m = &run.master;
    eprintln!(
        "HIL ({}) enable at cycle {}, {} cycles, overruns {}, worst wake-up {} us",
        run.mode, m["enable_cycle"], m["cycles"], m["overruns"], m["max_wakeup_late_us"]
    );
    assert_eq!(run.master_rc, 0, "master: {m}");
    assert_eq!(m["enabled"], true);
    assert_eq!(
        m["faults"].as_array().unwrap().len(),
        0,
        "faults while holding: {}",
        m["faults"]
    );
    let totals = &run.bus["totals"];
    assert_eq!(totals["decode_errors"], 0, "{}", run.bus["errors"]);
    assert_eq!(totals["unknown_ids"], 0);
    // One SYNC per cycle on each of the 5 buses, over the 3 s hold at the run's period (1 ms
    // natively, 5 ms in the VM: see run_hil).
    let period_ms = if run.mode == "vm" { 5.0 } else { 1.0 };
    let cycles = m["cycles"].as_u64().unwrap();
    assert!(
        cycles as f64 >= 0.9 * 3000.0 / period_ms,
        "{cycles} cycles of {period_ms} ms in a 3 s hold"
    );
    assert!(
        totals["sync"].as_u64().unwrap() * 100 >= 5 * cycles * 95,
        "SYNCs on 5 buses for {cycles} cycles: {totals}"
    );
    let drives = m["drives"].as_array().unwrap();
    assert_eq!(drives.len(), 18);
    for d in drives {
        assert_eq!(d["state"], "operation_enabled", "{d}");
        let n = node_on_bus(&run.bus, d);
        // The bus shows the CiA 402 walk: the drive reported Operation Enabled, and the master
        // sent shutdown (0x06), switch on (0x07), enable operation (0x0F) in this order.
        assert_eq!(n["operation_enabled"], true, "{n}");
        let cws: Vec<u64> = n["controlwords"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .collect();
        let walk: Vec<u64> = cws
            .iter()
            .copied()
            .filter(|c| [6, 7, 15].contains(c))
            .collect();
        assert_eq!(
            &walk[walk.len() - 3..],
            &[6, 7, 15],
            "{}: controlwords {cws:?}",
            d["joint"]
        );
        let states: Vec<&str> = n["states"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap())
            .collect();
        assert_eq!(states.last(), Some(&"operation_enabled"), "{states:?}");
        // Holding still: the last TPDO on the bus and the master's feedback agree to the count.
        let bus_pos = n["last_position"].as_i64().unwrap();
        let master_pos = d["counts"].as_i64().unwrap();
        assert!(
            (bus_pos - master_pos).abs() <= 2,
            "{}: bus {bus_pos} master {master_pos}",
            d["joint"]
        );
        let hold = d["hold"].as_f64().unwrap();
        let pos = d["position"].as_f64().unwrap();
        assert!(
            (hold - pos).abs() < 1e-4,
            "{}: held {hold} but at {pos}",
            d["joint"]
        );
    }
    for d in run.drives["drives"].as_array().unwrap() {
        assert_eq!(d["state"], "operation_enabled", "emulator: {d}");
    }
}

#[test]
fn on_vcan_every_injected_drive_fault_is_detected_by_the_master() {
    let injected = [
        ("arm_left_3_joint", "emcy=0x2310@op+0.5", "fault"),
        ("arm_right_7_joint", "silent@op+1.0", "feedback_timeout"),
        ("torso_2_joint", "jump=0.05@op+1.5", "position_jump"),
        ("neck_1_joint", "late=6@op+2.0", "late_feedback"),
    ];
    let specs: Vec<String> = injected
        .iter()
        .map(|(j, s, _)| format!("{j}:{s}"))
        .collect();
    let mut drives_args = Vec::new();
    for s in &specs {
        drives_args.push("--fault");
        drives_args.push(s.as_str());
    }
    // Feedback timeout 100 cycles and SYNC lag 3: above the VM's own scheduling hiccups, below
    // the injected silence (seconds) and delay (6 SYNCs).
    let Some(run) = run_hil(&drives_args, |_| {
        vec![
            "--hold",
            "3.5",
            "--observe",
            "--feedback-timeout",
            "100",
            "--max-sync-lag",
            "3",
        ]
    }) else {
        return;
    };
    let m = &run.master;
    assert_eq!(m["enabled"], true, "{m}");
    let faults = m["faults"].as_array().unwrap();
    for (joint, spec, kind) in injected {
        let hit = faults
            .iter()
            .find(|f| f["joint"] == joint && f["kind"] == kind);
        assert!(
            hit.is_some(),
            "`{joint}:{spec}` not detected as {kind}; master saw {faults:?}"
        );
    }
    let emcy = faults.iter().find(|f| f["kind"] == "fault").unwrap();
    assert_eq!(emcy["detail"], 0x2310);
    // Drive faults and jumps cannot come from timing: none on joints without an injection.
    for f in faults {
        let expected = injected.iter().any(|(j, _, _)| f["joint"] == *j);
        let timing = f["kind"] == "feedback_timeout" || f["kind"] == "late_feedback";
        assert!(
            expected || (timing && run.mode == "vm"),
            "unexpected fault {f} ({} mode)",
            run.mode
        );
    }
    // The external peer saw the EMCY with its code on the bus.
    let d = m["drives"]
        .as_array()
        .unwrap()
        .iter()
        .find(|d| d["joint"] == "arm_left_3_joint")
        .unwrap();
    let n = node_on_bus(&run.bus, d);
    assert!(
        n["emcy"].as_array().unwrap().iter().any(|c| c == 0x2310),
        "{n}"
    );
    assert!(
        n["states"].as_array().unwrap().iter().any(|s| s == "fault"),
        "{n}"
    );
}

#[test]
fn on_vcan_each_bus_gets_the_mtu_of_its_frame_format_and_check_system_reads_it_as_virtual() {
    let _one_at_a_time = VM.lock().unwrap_or_else(|e| e.into_inner());
    let Some(mode) = hil_mode() else {
        return;
    };
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().to_str().unwrap().to_owned();
    // The shipped map's FD buses and one classical bus without drives (a spare line, say).
    let mut map = hw_config::map::HardwareMap::default_map();
    map.buses.push(hw_config::map::BusConfig {
        name: "spare".into(),
        interface: "can9".into(),
        bitrate: 1_000_000,
        fd: false,
        data_bitrate: None,
    });
    map.validate(&map.robot().unwrap())
        .expect("the map with a spare classical bus is valid");
    let map_path = out.path().join("map.toml");
    std::fs::write(&map_path, map.to_toml_string()).unwrap();
    let report = out.path().join("check.json");
    let script = format!(
        "'{rodyman}' check-system --map '{map}' --json > '{report}'; true",
        rodyman = bin("rodyman").display(),
        map = map_path.display(),
        report = report.display()
    );
    let status = Command::new(bin("rodyman"))
        .current_dir(root())
        .args(["hil", "--map", map_path.to_str().unwrap(), "--rwdir", &dir])
        .args(["--", "bash", "-c", &script])
        .status()
        .unwrap();
    assert!(status.success(), "rodyman hil ({mode}) failed: {status}");
    let checks: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap())
        .expect("check-system --json");
    for b in &map.buses {
        let c = checks
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == format!("CAN {}", b.interface))
            .unwrap_or_else(|| panic!("no check of {}: {checks}", b.interface));
        let mtu = if b.fd { "MTU 72" } else { "MTU 16" };
        assert_eq!(c["level"], "ok", "{} ({mode}): {c}", b.interface);
        let found = c["found"].as_str().unwrap();
        assert!(found.contains(mtu), "{}: {found}", b.interface);
        assert!(
            found.contains("virtual CAN (no bitrate)"),
            "{}: {found}",
            b.interface
        );
    }
}
