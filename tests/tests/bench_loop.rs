//! `rodyman bench loop` with the drives in another process (issue 3): the shared-memory CAN
//! stand-in natively with `rodyman drives` spawned by the benchmark, its command-line refusals,
//! and `--vm`, the same over vcan inside the emulated VM (only where `rodyman hil` runs in the
//! VM; one boot, 2 to 4 min under TCG on this machine).
//!
//! Needs the release binaries (`cargo build --release -p tools --bins`). No timing is asserted:
//! the machine is shared, and the VM's figures are an emulator's.

use std::path::Path;
use std::process::{Command, Stdio};

use serde_json::Value;
use tests::{bin, hil_mode, snapshot_bin, spawn_when_not_busy};

fn bench_loop(rodyman: &Path, args: &[&str]) -> (std::process::Output, Option<Value>) {
    let out = spawn_when_not_busy(
        Command::new(rodyman)
            .args(["bench", "loop"])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    )
    .and_then(|c| c.wait_with_output())
    .expect("rodyman runs");
    let json = serde_json::from_slice(&out.stdout).ok();
    (out, json)
}

/// Whether `pid` is still a `rodyman drives` process (a reused pid running something else is
/// not).
fn drives_alive(pid: u64) -> bool {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|c| String::from_utf8_lossy(&c).contains("drives"))
        .unwrap_or(false)
}

fn n(v: &Value, ptr: &str) -> u64 {
    v.pointer(ptr)
        .and_then(Value::as_u64)
        .unwrap_or_else(|| panic!("no count at {ptr}: {v}"))
}

#[test]
fn over_the_shared_memory_stand_in_the_spawned_drives_are_tracked_and_gone_afterwards() {
    let (out, json) = bench_loop(
        &bin("rodyman"),
        &["--transport", "shm", "--seconds", "1", "--json"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "bench loop failed: {stderr}");
    let v = json.unwrap_or_else(|| {
        panic!(
            "no JSON on stdout: {}",
            String::from_utf8_lossy(&out.stdout)
        )
    });
    eprintln!(
        "shm: controller {} / baseline {}",
        v["controller"], v["baseline_empty_loop"]
    );
    assert_eq!(v["transport"], "shm");
    assert_eq!(v["native"], true);
    assert_eq!(v["period_us"], 1000);
    // 1 s at 1 ms per phase.
    assert_eq!(n(&v, "/controller/cycles"), 1000);
    assert_eq!(n(&v, "/baseline_empty_loop/cycles"), 1000);
    // The drives were brought up to Holding (or the benchmark fails) and the path tracked.
    assert!(n(&v, "/controller/tracking_cycles") > 0, "{v}");
    for ptr in [
        "/controller/missed_deadlines",
        "/controller/wakeup_jitter_us/p99",
        "/controller/compute_us/max",
    ] {
        assert!(v.pointer(ptr).is_some_and(Value::is_number), "{ptr}: {v}");
    }
    // The drives process: all 18 emulated, on the private buses, stopped by SIGINT, reaped.
    let d = &v["drives_process"];
    assert_eq!(d["drives"], 18, "{d}");
    assert_eq!(d["exit"], "exit status: 0", "{d}");
    let buses = d["buses"].as_array().expect("buses");
    assert!(!buses.is_empty());
    for b in buses {
        assert!(
            b["name"].as_str().unwrap().starts_with("bench"),
            "shared bus name: {b}"
        );
        assert!(n(b, "/tx_frames") > 0, "{b}");
    }
    let pid = n(d, "/pid");
    assert!(!drives_alive(pid), "rodyman drives (pid {pid}) still runs");
}

#[test]
fn bad_options_give_one_line_and_a_non_zero_exit() {
    for (args, needle) in [
        (
            &["--transport", "carrier-pigeon"][..],
            "unknown transport `carrier-pigeon`",
        ),
        (&["--seconds", "0"][..], "--seconds must be in (0, 3600]"),
        (&["--seconds", "-3"][..], "--seconds must be in (0, 3600]"),
        (&["--priority", "120"][..], "--priority must be 0..=99"),
        (&["--bogus"][..], "--bogus"),
    ] {
        let (out, _) = bench_loop(&bin("rodyman"), args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(out.stdout.is_empty(), "{args:?} printed on stdout");
    }
}

#[test]
fn in_the_vm_the_loop_over_vcan_is_reported_under_vcan_vm_marked_emulated() {
    let Some(mode) = hil_mode() else {
        return;
    };
    if mode != "vm" {
        // `--vm` forces the VM; where the kernel has vcan the probe does not say whether
        // virtme-ng and qemu exist too.
        eprintln!("SKIPPED: this kernel has vcan natively; `bench loop --vm` is tested where HIL runs in the VM");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let rodyman = snapshot_bin("rodyman", dir.path());
    let t0 = std::time::Instant::now();
    let (out, json) = bench_loop(&rodyman, &["--vm", "--seconds", "5", "--json"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = stderr.lines().collect();
    eprintln!(
        "bench loop --vm took {:.0} s; stderr (last 30 lines):\n{}",
        t0.elapsed().as_secs_f64(),
        lines[lines.len().saturating_sub(30)..].join("\n")
    );
    assert!(out.status.success(), "bench loop --vm failed");
    let v = json.expect("JSON on stdout");
    // The figures of this machine at the top level.
    assert_eq!(v["native"], true);
    assert_eq!(v["transport"], "memory");
    assert!(n(&v, "/controller/cycles") > 0);
    // The VM's under vcan_vm.
    let vm = &v["vcan_vm"];
    eprintln!("vcan_vm: {vm}");
    assert_eq!(vm["emulated"], true, "{vm}");
    assert_eq!(vm["native"], false);
    assert_eq!(vm["hil_mode"], "vm");
    assert_eq!(vm["transport"], "socketcan");
    assert_eq!(vm["period_us"], 5000);
    assert_eq!(vm["vm"]["kvm"], false);
    assert!(vm["vm"]["kernel"].as_str().is_some_and(|k| !k.is_empty()));
    assert!(n(vm, "/controller/cycles") > 0, "{vm}");
    assert!(n(vm, "/baseline_empty_loop/cycles") > 0, "{vm}");
    assert!(vm
        .pointer("/controller/missed_deadlines")
        .is_some_and(Value::is_u64));
    assert!(vm
        .pointer("/controller/wakeup_jitter_us/p99")
        .is_some_and(Value::is_number));
    assert_eq!(vm["drives_process"]["drives"], 18, "{vm}");
}
