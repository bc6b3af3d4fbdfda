//! HIL path tracking on vcan (issue 3): the emulated drives (`rodyman drives --transport
//! socketcan`), the real `rt_control --transport socketcan` and `path_feeder` (the planner's
//! stand-in: the ToolPath of one primitive action from `planner::pinpath`, RobotState recorded
//! every cycle) on the hardware map's buses as vcan interfaces, created by `rodyman hil` natively
//! or inside the virtme-ng VM; candump logs the bus and cantools decodes it with our DBC.
//!
//! Needs the release binaries (`cargo build --release --bins`: rodyman, rt_control,
//! path_feeder), can-utils, python3 with cantools, and either a kernel with vcan or vng + qemu +
//! a Debian kernel (`cargo xtask setup`). Skipped, with the reason printed, only where neither
//! vcan nor the VM exists. One VM boot, about 60 to 70 s on this machine.
//!
//! What is asserted: the whole path consumed without a fault, Holding at the end; issue 3's
//! limits (pin 1 mm and 0.5 deg, hands 0.5 mm from the grasp) on the rolling primitive after the
//! transient; loose bounds on the connecting moves, which do not keep them (see below); every
//! frame decodes with the DBC and the enabled RPDO1 setpoints of the 16 CLIK drives span on the
//! bus what rt_control reports it commanded. Measured in the VM at 5 ms (4 runs): primitive pin
//! 0.47 to 0.72 mm max, 0.036 to 0.055 deg, hands 0.39 to 0.42 mm max (p99 0.04 to 0.36 mm);
//! connecting moves pin 2.1 to 3.6 mm max, 0.59 to 1.06 deg, hands 2.9 to 5.2 mm.

use std::process::Command;

use serde_json::Value;
use tests::{hil_mode, root, snapshot_bin, spawn_when_not_busy};

/// Per (interface, node) of the candump log, decoded with cantools and the DBC: the RPDO1
/// target positions (the setpoints rt_control sent with Enable Operation set) and TPDO1 actual
/// positions (the drives' answers), in counts.
const DECODE_SETPOINTS: &str = r###"
import json, re, sys
import cantools
db = cantools.database.load_file(sys.argv[1])
line = re.compile(r"^\((?P<ts>[0-9.]+)\)\s+(?P<iface>\S+)\s+(?P<id>[0-9A-Fa-f]+)(?P<sep>##?)(?P<rest>\S*)")
nodes, errors = {}, 0
for raw in open(sys.argv[2]):
    m = line.match(raw.strip())
    if not m:
        continue
    rest = m["rest"][1:] if m["sep"] == "##" else m["rest"]
    try:
        msg = db.get_message_by_frame_id(int(m["id"], 16))
    except KeyError:
        continue
    kind = "rpdo" if msg.name.startswith("RPDO1") else "tpdo" if msg.name.startswith("TPDO1") else None
    if kind is None:
        continue
    try:
        sig = msg.decode(bytes.fromhex(rest), decode_choices=False)
    except Exception:
        errors += 1
        continue
    if kind == "rpdo" and not (sig["CW_EnableOperation"] and sig["CW_SwitchOn"]):
        continue  # setpoints before enabling (and after disabling) are not motion
    v = sig["TargetPosition" if kind == "rpdo" else "ActualPosition"]
    n = nodes.setdefault(m["iface"] + "/" + str(int(m["id"], 16) & 0x7F), {})
    k = n.setdefault(kind, {"n": 0, "min": v, "max": v, "first": v, "last": v, "changes": 0})
    k["n"] += 1
    k["min"] = min(k["min"], v)
    k["max"] = max(k["max"], v)
    k["changes"] += v != k["last"]
    k["last"] = v
json.dump({"decode_errors": errors, "nodes": nodes}, sys.stdout)
"###;

struct Run {
    mode: String,
    map: hw_config::map::HardwareMap,
    feeder: Value,
    feeder_rc: i32,
    rt: Value,
    rt_rc: i32,
    bus: Value,
    setpoints: Value,
}

fn python(args: &[&std::ffi::OsStr]) -> Value {
    let out = Command::new("python3").args(args).output().unwrap();
    assert!(
        out.status.success(),
        "decoding candump with cantools failed (is cantools installed?): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Runs tools/scripts/hil/run_tracking.sh through `rodyman hil` and decodes the bus log.
///
/// In the emulated VM (qemu without KVM, about 2.5x slower than real time, vCPUs descheduled
/// for up to ~100 ms by a loaded host) the map runs at a 5 ms cycle, as in hil_can.rs, with the
/// tolerances widened for the VM's scheduling hiccups (`tools::bench::rt_loop::vm_map`, shared
/// with `rodyman bench loop --vm`). The path is planned at the map's
/// period, so it is the same path sampled every 5 ms. Natively the map is used as shipped.
fn run_tracking(feeder_args: &[&str]) -> Option<Run> {
    let mode = hil_mode()?;
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().to_str().unwrap().to_owned();
    let shipped = hw_config::map::HardwareMap::default_map();
    let map = if mode == "vm" {
        tools::bench::rt_loop::vm_map(&shipped)
    } else {
        shipped
    };
    let map_path = out.path().join("map.toml");
    std::fs::write(&map_path, map.to_toml_string()).unwrap();
    let prefix = format!("hil_tracking_{}/", std::process::id());
    let feeder_wait = if mode == "vm" { "300" } else { "60" };
    // A snapshot of the binaries: the target directory is shared with other builds, and a
    // binary relinked while the VM pages it in crashed `rodyman drives` there (SIGSEGV).
    let bins = out.path().join("bin");
    std::fs::create_dir(&bins).unwrap();
    for name in ["rodyman", "rt_control", "path_feeder"] {
        snapshot_bin(name, &bins);
    }
    let mut cmd = Command::new(bins.join("rodyman"));
    cmd.current_dir(root())
        .args(["hil", "--rwdir", &dir, "--", "bash"])
        .arg("tools/scripts/hil/run_tracking.sh")
        .arg(&dir)
        .arg(&map_path)
        .arg(&prefix)
        .args(["--wait-s", feeder_wait])
        .args(feeder_args)
        .env("RODYMAN", bins.join("rodyman"))
        .env("PATH_FEEDER", bins.join("path_feeder"));
    let t0 = std::time::Instant::now();
    let status = spawn_when_not_busy(&mut cmd)
        .and_then(|mut c| c.wait())
        .unwrap();
    eprintln!("hil run ({mode}) took {:.1} s", t0.elapsed().as_secs_f64());
    assert!(status.success(), "rodyman hil failed: {status}");
    let read = |name: &str| {
        std::fs::read_to_string(out.path().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    for f in ["feeder.err", "rt_control.err", "drives.err"] {
        let text = read(f);
        // rt_control logs every mode change and scaled step: the tail is what matters.
        let lines: Vec<&str> = text.lines().collect();
        let tail = lines[lines.len().saturating_sub(40)..].join("\n");
        eprintln!("--- {f} ({} lines, last 40)\n{tail}", lines.len());
    }
    let feeder_rc: i32 = read("feeder.rc").trim().parse().unwrap();
    let rt_rc: i32 = read("rt_control.rc").trim().parse().unwrap();
    let feeder: Value = serde_json::from_str(&read("feeder.json")).unwrap_or(Value::Null);
    let rt: Value = serde_json::from_str(&read("rt_control.json")).unwrap_or(Value::Null);
    let log = out.path().join("candump.log");
    let dbc = root().join("hw_config/can/rodyman.dbc");
    let bus = python(&[
        root()
            .join("tools/scripts/hil/decode_candump.py")
            .as_os_str(),
        "--dbc".as_ref(),
        dbc.as_os_str(),
        "--log".as_ref(),
        log.as_os_str(),
    ]);
    let setpoints = python(&[
        "-c".as_ref(),
        DECODE_SETPOINTS.as_ref(),
        dbc.as_os_str(),
        log.as_os_str(),
    ]);
    std::fs::remove_dir_all(&bins).unwrap();
    if std::env::var_os("HIL_TRACKING_KEEP").is_some() {
        let kept = out.keep();
        eprintln!("results kept in {}", kept.display());
    }
    Some(Run {
        mode,
        map,
        feeder,
        feeder_rc,
        rt,
        rt_rc,
        bus,
        setpoints,
    })
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn on_vcan_rt_control_tracks_a_rolling_pin_path_from_the_planner_with_the_hands_on_the_grasp() {
    // One primitive action on the default ball: 12 mm above the plate, rolling along +x of D.
    let args = ["--height-mm", "12", "--angle-deg", "0"];
    let Some(mut run) = run_tracking(&args) else {
        return;
    };
    // A host stall of half a second or more (100 consecutive 5 ms cycles overrun) in the
    // emulated VM stops rt_control with an Overrun fault, as it must (docs/DEVIATIONS.md item
    // 9): that outcome gets one more run, said on the test's output, as the demo drills do. A
    // local CI run of 2026-12-21 lost this test to one (1095 of 1223 cycles overrun, the VM run
    // 282 s instead of 60-120 s). So does a run in which the VM overran a third of its cycles
    // or more without stopping: its emulated drives, starved as well, answered late in 36-47 %
    // of the cycles (a local run, 1074 of 2059 overrun), and the bounds below on every cycle,
    // late ones included, measure that starvation, not the tracking (the runs that passed
    // overran 1.4-32 % of their cycles, 10 local runs of 2026-12-21, two under a CPU hog).
    let overrun_share = f(&run.rt["overruns"]) / f(&run.rt["cycles"]);
    if run.mode == "vm" && (overrun_fault(&run.feeder) || overrun_share >= 1.0 / 3.0) {
        eprintln!(
            "hil_tracking: a host stall in the VM (faults {}, {:.0} % of the cycles overran)\n\
             running it once more",
            run.feeder["faults"],
            overrun_share * 100.0
        );
        let Some(again) = run_tracking(&args) else {
            return;
        };
        run = again;
    }
    let s = &run.feeder;
    assert_eq!(
        run.feeder_rc, 0,
        "path_feeder failed (see feeder.err above)"
    );
    eprintln!(
        "HIL tracking ({}, period {} s): path {} samples ({:.2} s), ended `{}`, final mode {}, \
         faults {}; RobotState received {} of {} tracking cycles",
        run.mode,
        s["period_s"],
        s["path"]["samples"],
        f(&s["path"]["duration_s"]),
        s["ended"],
        s["final_mode"],
        s["faults"],
        s["tracking_states"],
        s["tracking_cycles_span"],
    );
    for part in ["transient", "after_transient", "primitive", "connecting"] {
        for (label, v) in [("all", &s[part]), ("fresh", &s[part]["fresh"])] {
            let g = |what: &str| (f(&v[what]["max"]), f(&v[what]["p99"]));
            let (pm, p99) = g("pin_position_error_m");
            let (om, o99) = g("pin_orientation_error_rad");
            let (hm, h99) = g("hands_relative_error_m");
            eprintln!(
                "  {part:>15} {label:>5}: pin {:.3} mm max / {:.3} p99, orientation {:.3} deg \
                 max / {:.3} p99, hands {:.3} mm max / {:.3} p99 ({} cycles)",
                pm * 1e3,
                p99 * 1e3,
                om.to_degrees(),
                o99.to_degrees(),
                hm * 1e3,
                h99 * 1e3,
                v["pin_position_error_m"]["n"]
            );
        }
        eprintln!(
            "  {part:>15}: fresh feedback in {:.1} % of the cycles, oldest {} SYNCs",
            f(&s[part]["fresh_share"]) * 100.0,
            s[part]["feedback_lag_max"]
        );
    }
    eprintln!("rt_control: {}", run.rt);

    // The whole path was tracked, without a fault, and rt_control is back to Holding.
    assert_eq!(s["faults"].as_array().unwrap().len(), 0, "faults: {}", s);
    assert_eq!(s["completed"], true, "path not consumed: {s}");
    assert_eq!(s["ended"], "path done");
    assert_eq!(s["final_mode"], "Holding");
    assert_eq!(run.rt_rc, 0, "rt_control exit code");
    assert_eq!(run.rt["faults"], 0, "{}", run.rt);
    // The reader saw nearly every cycle (RobotState is latest-wins with a buffer of 2); in the
    // VM, on a loaded host, the feeder is descheduled past two cycles often enough to miss
    // 10-25 % of them (76-86 % seen over 4 runs), which thins the statistics but biases none.
    let seen = f(&s["tracking_states"]) / f(&s["tracking_cycles_span"]);
    let seen_min = if run.mode == "vm" { 0.6 } else { 0.9 };
    assert!(
        seen > seen_min,
        "RobotState seen in {:.1} % of the cycles",
        seen * 100.0
    );

    // Issue 3's limits over the whole path after the transient, the rolling primitive (the pin
    // on the dough at fixed height and angle) and the connecting moves (up to 0.25 m/s and
    // 1 m/s^2): pin within 1 mm and 0.5 deg, hands within 0.5 mm of the grasp. These are errors
    // of the pin from the MEASURED joints (drive feedback) against the reference of the cycle,
    // so they include the drives' following error; they are judged on the cycles whose
    // feedback answered the last SYNC (RobotState.feedback_lag 0). In the VM a descheduled
    // emulator answers a SYNC or more late, and such a cycle measures where the joints were a
    // period (5 ms, 1.25 mm at 0.25 m/s) earlier: those cycles are counted and bounded loosely
    // below, not judged against the limits. Natively every cycle is fresh.
    for part in ["primitive", "connecting"] {
        let fresh = &s[part]["fresh"];
        let n = fresh["pin_position_error_m"]["n"].as_u64().unwrap_or(0);
        let all = s[part]["pin_position_error_m"]["n"].as_u64().unwrap_or(0);
        assert!(all > 100, "too few {part} samples: {s}");
        // Most cycles are fresh even in a loaded VM (70-95 % seen); fewer means the emulator
        // is starved, and the limits below would be judged on a biased few.
        assert!(
            n as f64 >= 0.5 * all as f64,
            "{part}: only {n} of {all} cycles with fresh feedback"
        );
        let pm = f(&fresh["pin_position_error_m"]["max"]);
        let om = f(&fresh["pin_orientation_error_rad"]["max"]);
        let hm = f(&fresh["hands_relative_error_m"]["max"]);
        assert!(pm <= 1e-3, "{part}: pin {pm} m off its reference");
        assert!(
            om <= 0.5f64.to_radians(),
            "{part}: pin orientation {om} rad off"
        );
        assert!(hm <= 0.5e-3, "{part}: hands {hm} m off the grasp");
        // Every cycle, late feedback included: a regression bound on the p99 (the VM's stalls
        // move it less than the maximum), met by 14 local runs with 73-100 % of their cycles
        // fresh. With fewer fresh, the p99 is a statistic of the late cycles alone, whose error
        // is the age of their feedback (a starved emulator, 55-66 % fresh in runs that overran
        // half their cycles, put the hands' p99 at 5.4 mm): it is then reported, not judged.
        let p99 = f(&s[part]["pin_position_error_m"]["p99"]);
        let h99 = f(&s[part]["hands_relative_error_m"]["p99"]);
        let fresh_share = n as f64 / all as f64;
        if fresh_share >= 0.7 {
            assert!(p99 <= 3e-3, "{part}: pin p99 {p99} m over all cycles");
            assert!(h99 <= 5e-3, "{part}: hands p99 {h99} m over all cycles");
        } else {
            eprintln!(
                "{part}: only {:.0} % of the cycles fresh: the p99 over all cycles (pin {:.2} mm, \
                 hands {:.2} mm) measures the feedback's age, not judged",
                fresh_share * 100.0,
                p99 * 1e3,
                h99 * 1e3
            );
        }
        if run.mode != "vm" {
            assert_eq!(n, all, "{part}: late feedback on a native bus");
        }
    }
    // At the end, holding still: the pin on its reference and the hands on the grasp.
    assert!(f(&s["final_pin_position_error_m"]) <= 1e-3, "{s}");
    assert!(f(&s["final_hands_relative_error_m"]) <= 0.5e-3, "{s}");

    // The external peer: every frame decodes with the DBC, and the RPDO1 setpoints of the
    // torso and arm drives moved on the bus as far as rt_control says it commanded.
    let totals = &run.bus["totals"];
    assert_eq!(totals["decode_errors"], 0, "{}", run.bus["errors"]);
    assert_eq!(totals["unknown_ids"], 0);
    assert_eq!(run.setpoints["decode_errors"], 0);
    let q_range = s["q_cmd_range_rad"].as_array().unwrap();
    let mut moved = 0;
    for (j, joint) in hw_config::model::JOINT_NAMES.iter().enumerate().take(16) {
        let d = run.map.drive_for_joint(joint).unwrap();
        let bus = run.map.buses.iter().find(|b| b.name == d.bus).unwrap();
        let key = format!("{}/{}", bus.interface, d.node_id);
        let rpdo = &run.setpoints["nodes"][&key]["rpdo"];
        assert!(!rpdo.is_null(), "no RPDO1 of {joint} ({key}) on the bus");
        let bus_span = f(&rpdo["max"]) - f(&rpdo["min"]);
        let cmd_span = (f(&q_range[j][1]) - f(&q_range[j][0])) * d.counts_per_joint_rad().abs();
        eprintln!(
            "  {joint:>18} {key:>7}: RPDO TargetPosition span {bus_span:.0} counts, {} changes; \
             commanded while tracking {cmd_span:.0} counts",
            rpdo["changes"]
        );
        // The torso and arms move only along the path: the enabled setpoints on the bus span
        // what rt_control reports it commanded while tracking (to 2 % + 50 counts, 15 urad:
        // the reader may miss a cycle at a turning point).
        assert!(
            (bus_span - cmd_span).abs() <= 0.02 * cmd_span + 50.0,
            "{joint}: bus span {bus_span} counts, commanded {cmd_span}"
        );
        if cmd_span > 1000.0 && rpdo["changes"].as_u64().unwrap() > 100 {
            moved += 1;
        }
    }
    assert!(
        moved >= 8,
        "only {moved} of the 16 CLIK drives' setpoints moved on the bus during the path"
    );
}

/// Whether the feeder saw rt_control's Overrun fault (code 9) and no other.
fn overrun_fault(feeder: &Value) -> bool {
    let overrun = ipc_schema::FaultCode::Overrun as u32 as u64;
    feeder["faults"]
        .as_array()
        .is_some_and(|f| !f.is_empty() && f.iter().all(|x| x["code"].as_u64() == Some(overrun)))
}
