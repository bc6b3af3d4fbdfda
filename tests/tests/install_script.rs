//! `tools/deploy/install.sh` staged under a temporary root (DESTDIR): every binary, the map, the
//! URDF, the LUT, the DBC and the systemd units land where the units expect them; the installed
//! map validates; a map the operator edited survives a second install; the rt_control unit
//! starts it with the drives disabled and never restarts it. Needs the release binaries.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn install(dest: &Path) {
    let out = Command::new("bash")
        .arg(root().join("tools/deploy/install.sh"))
        .env("DESTDIR", dest)
        .env("PROFILE", "release")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "install.sh failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_install_script_stages_everything_keeps_an_edited_map_and_never_restarts_into_motion() {
    let bin = root().join("target/release/rodyman");
    assert!(
        bin.exists(),
        "build first: cargo build --release --workspace --bins"
    );
    let dest = tempfile::tempdir().unwrap();
    let d = dest.path();
    install(d);
    for f in [
        "usr/local/bin/rodyman",
        "usr/local/bin/rt_control",
        "usr/local/bin/planner",
        "usr/local/bin/perception",
        "usr/local/share/rodyman/default.lut",
        "usr/local/share/rodyman/rodyman.dbc",
        "etc/rodyman/rodyman.toml",
        "etc/rodyman/rodyman.urdf",
        "etc/systemd/system/rodyman-can.service",
        "etc/systemd/system/rodyman-rt-control.service",
        "etc/systemd/system/rodyman-perception.service",
        "etc/systemd/system/rodyman-planner.service",
    ] {
        assert!(d.join(f).is_file(), "{f} not installed");
    }
    // The installed binary validates the installed map.
    let map = d.join("etc/rodyman/rodyman.toml");
    let out = Command::new(d.join("usr/local/bin/rodyman"))
        .args(["hwmap", "--map"])
        .arg(&map)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // rt_control: drives disabled until told, held until told, never restarted by systemd.
    let unit =
        std::fs::read_to_string(d.join("etc/systemd/system/rodyman-rt-control.service")).unwrap();
    let exec = unit
        .lines()
        .find(|l| l.starts_with("ExecStart="))
        .expect("ExecStart");
    assert!(
        exec.contains("--wait-enable") && exec.contains("--hold"),
        "{exec}"
    );
    assert!(unit.lines().any(|l| l.trim() == "Restart=no"), "{unit}");
    for key in [
        "LimitRTPRIO=",
        "LimitMEMLOCK=infinity",
        "CPUAffinity=",
        "RemoveIPC=no",
    ] {
        assert!(unit.contains(key), "{key} missing from the rt_control unit");
    }
    // Every flag the units pass exists on the binary they start.
    for (unit_file, binary) in [
        ("rodyman-perception.service", "perception"),
        ("rodyman-planner.service", "planner"),
        ("rodyman-rt-control.service", "rt_control"),
    ] {
        let text = std::fs::read_to_string(d.join("etc/systemd/system").join(unit_file)).unwrap();
        let exec = text.lines().find(|l| l.starts_with("ExecStart=")).unwrap();
        let help = Command::new(d.join("usr/local/bin").join(binary))
            .arg("--help")
            .output()
            .unwrap();
        let help = String::from_utf8_lossy(&help.stdout);
        for flag in exec.split_whitespace().filter(|w| w.starts_with("--")) {
            assert!(help.contains(flag), "{unit_file}: {binary} has no {flag}");
        }
    }
    // A calibrated map put in place by the operator survives a reinstall.
    let edited = format!(
        "# calibrated 2026-12-15\n{}",
        std::fs::read_to_string(&map).unwrap()
    );
    std::fs::write(&map, &edited).unwrap();
    install(d);
    assert_eq!(std::fs::read_to_string(&map).unwrap(), edited);
}
