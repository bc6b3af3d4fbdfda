//! The shared-memory CAN stand-in across processes: `rodyman drives --transport shm` in one
//! process, `rt_control::can::DriveSet<ShmBus>` in this one; the drives are enabled through the
//! CiA 402 state machine and hold their posture. Bus names are made unique per test run so that
//! other stacks on the machine (a demo, another test) never share the services.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hw_config::map::HardwareMap;
use rt_control::can::emulator::initial_posture;
use rt_control::can::{Cia402State, DriveSet, EnableProgress, ShmBus, JOINTS};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn rodyman() -> PathBuf {
    let p = root().join("target/release/rodyman");
    assert!(
        p.is_file(),
        "{} missing: run `cargo build --release -p tools --bins` first",
        p.display()
    );
    p
}

fn unique_map(dir: &Path) -> (HardwareMap, PathBuf) {
    let mut map = HardwareMap::default_map();
    let tag = format!("t{}", std::process::id());
    for b in map.buses.iter_mut() {
        let old = b.name.clone();
        b.name = format!("{tag}_{old}");
        for d in map.drives.iter_mut().filter(|d| d.bus == old) {
            d.bus = b.name.clone();
        }
    }
    let path = dir.join("map.toml");
    std::fs::write(&path, map.to_toml_string()).unwrap();
    (HardwareMap::load(&path).unwrap(), path)
}

struct Child(std::process::Child);
impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn drives_in_another_process_are_enabled_and_hold_over_the_shared_memory_stand_in() {
    let dir = tempfile::tempdir().unwrap();
    let (map, map_path) = unique_map(dir.path());
    // The master's ports first, so the emulator's first heartbeats already reach it.
    let transports: Vec<ShmBus> = map
        .buses
        .iter()
        .map(|b| ShmBus::open(&b.name, "test_master").unwrap())
        .collect();
    let mut ds = DriveSet::new(&map, transports).unwrap();
    let _drives = Child(
        tests::dies_with_test(&mut Command::new(rodyman()))
            .args(["drives", "--transport", "shm", "--duration", "30", "--map"])
            .arg(&map_path)
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    ds.start(0).unwrap();
    let t0 = Instant::now();
    let mut cycle = 0u64;
    let mut enabled = None;
    let mut hold = [0.0; JOINTS];
    // Not a real-time loop: 1 ms sleeps, the emulator is driven by our SYNCs whatever the pace.
    while t0.elapsed() < Duration::from_secs(20) {
        cycle += 1;
        ds.poll(cycle);
        match enabled {
            None => match ds.enable_step(cycle) {
                EnableProgress::AllEnabled => {
                    enabled = Some(cycle);
                    hold = ds.positions();
                }
                EnableProgress::Failed { joint } => panic!("enabling failed at joint {joint}"),
                EnableProgress::InProgress => hold = ds.positions(),
            },
            Some(at) if cycle - at > 500 => break,
            Some(_) => {}
        }
        ds.write(&hold, cycle).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(enabled.is_some(), "drives never enabled over the stand-in");
    let q0 = initial_posture(&map);
    for (j, fb) in ds.feedback().iter().enumerate() {
        assert_eq!(fb.state, Cia402State::OperationEnabled, "joint {j}");
        let d = map
            .drive_for_joint(hw_config::model::JOINT_NAMES[j])
            .unwrap();
        let expected = q0[j].clamp(d.lower, d.upper);
        assert!(
            (fb.position - expected).abs() < 1e-5,
            "joint {j}: {} vs {expected}",
            fb.position
        );
    }
    for s in ds.bus_stats() {
        assert_eq!(
            s.rx_malformed + s.rx_unknown_node + s.rx_bad_statusword,
            0,
            "{s:?}"
        );
        assert!(s.rx_frames > 500, "{s:?}");
    }
}

#[test]
fn rodyman_drives_refuses_bad_arguments_with_one_line() {
    for args in [
        vec!["drives", "--fault", "nose_joint:silent@1"],
        vec!["drives", "--transport", "carrier-pigeon"],
        vec!["drives", "--duration", "-3"],
        vec!["drives", "--velocity-feedforward", "1.5"],
        vec!["drives", "--map", "/nonexistent/map.toml"],
    ] {
        let out = Command::new(rodyman()).args(&args).output().unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("rodyman drives: "), "{err}");
    }
}
