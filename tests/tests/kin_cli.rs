//! `rodyman kin` and `rodyman hwmap` as a user runs them (DESIGN.md section 9): the exact JSON
//! shape, agreement with the library on third-party URDFs, and one clear line plus a non-zero exit
//! for every bad input. Needs the release binaries (`cargo build --release --bins`, as `cargo xtask
//! test` does first).

use std::path::PathBuf;
use std::process::{Command, Output};

use hw_config::kinematics::DynChain;

fn bin(name: &str) -> PathBuf {
    // target/release/deps/<test> -> target/release/<name>
    let exe = std::env::current_exe().unwrap();
    let p = exe.parent().unwrap().parent().unwrap().join(name);
    assert!(
        p.exists(),
        "{} missing: run `cargo build --release --bins` first",
        p.display()
    );
    p
}

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../hw_config/tests/data")
        .join(name)
}

fn rodyman(args: &[&str]) -> Output {
    Command::new(bin("rodyman")).args(args).output().unwrap()
}

fn fails_with(args: &[&str], needle: &str) {
    let out = rodyman(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} succeeded");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(
        out.stdout.is_empty(),
        "stdout on failure: {}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn kin_prints_exactly_the_documented_json_and_matches_the_library_on_the_pr2() {
    let urdf = data("pr2.urdf");
    let q = [0.1, 0.3, -0.2, 0.5, -1.0, 2.0, -0.7, 1.0, 0.2];
    let qs: Vec<String> = q.iter().map(|v| v.to_string()).collect();
    let out = rodyman(&[
        "kin",
        "--urdf",
        urdf.to_str().unwrap(),
        "--base",
        "base_link",
        "--tip",
        "r_gripper_r_finger_tip_link",
        "--q",
        &qs.join(","),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    // Key order of the contract.
    let keys: Vec<usize> = ["\"joints\"", "\"position\"", "\"rotation\"", "\"jacobian\""]
        .iter()
        .map(|k| {
            text.find(k)
                .unwrap_or_else(|| panic!("{k} missing: {text}"))
        })
        .collect();
    assert!(keys.windows(2).all(|w| w[0] < w[1]), "{text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v.as_object().unwrap().len(), 4);
    let robot = hw_config::model::load_urdf(&urdf).unwrap();
    let chain = DynChain::from_urdf(&robot, "base_link", "r_gripper_r_finger_tip_link").unwrap();
    let (pose, jac) = chain.fk_jacobian(&q).unwrap();
    let joints: Vec<&str> = v["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_str().unwrap())
        .collect();
    assert_eq!(
        joints,
        chain
            .joint_names()
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>()
    );
    for i in 0..3 {
        assert!((v["position"][i].as_f64().unwrap() - pose.translation.vector[i]).abs() < 1e-12);
        let r = pose.rotation.to_rotation_matrix();
        for j in 0..3 {
            assert!((v["rotation"][i][j].as_f64().unwrap() - r[(i, j)]).abs() < 1e-12);
        }
    }
    let rows = v["jacobian"].as_array().unwrap();
    assert_eq!(rows.len(), 6);
    for (r, row) in rows.iter().enumerate() {
        let row = row.as_array().unwrap();
        assert_eq!(row.len(), 9);
        for (c, x) in row.iter().enumerate() {
            assert!((x.as_f64().unwrap() - jac[(r, c)]).abs() < 1e-12);
        }
    }
}

#[test]
fn kin_defaults_to_the_rodyman_model_and_takes_negative_values() {
    let out = rodyman(&[
        "kin",
        "--base",
        "base_link",
        "--tip",
        "head_camera_optical_frame",
        "--q",
        "-0.2,0.1,-0.3,0.6",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["joints"].as_array().unwrap().len(), 4);
    assert_eq!(v["jacobian"][0].as_array().unwrap().len(), 4);
}

#[test]
fn kin_refuses_a_wrong_q_count_an_unknown_link_and_a_malformed_urdf_in_one_line() {
    let panda = data("panda.urdf");
    let p = panda.to_str().unwrap();
    fails_with(
        &[
            "kin",
            "--urdf",
            p,
            "--base",
            "panda_link0",
            "--tip",
            "panda_hand",
            "--q",
            "0,0,0",
        ],
        "expected 7 joint values",
    );
    fails_with(
        &[
            "kin",
            "--urdf",
            p,
            "--base",
            "panda_link0",
            "--tip",
            "panda_hnd",
            "--q",
            "0",
        ],
        "link `panda_hnd` is not in URDF `panda`",
    );
    fails_with(
        &[
            "kin",
            "--urdf",
            p,
            "--base",
            "panda_link0",
            "--tip",
            "panda_hand",
            "--q",
            "0,0,x,0,0,0,0",
        ],
        "`x` is not a number",
    );
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.urdf");
    std::fs::write(&bad, "<robot name=\"r\"><link name=\"a\"><joint></robot>").unwrap();
    fails_with(
        &[
            "kin",
            "--urdf",
            bad.to_str().unwrap(),
            "--base",
            "a",
            "--tip",
            "a",
        ],
        "malformed URDF",
    );
    fails_with(
        &[
            "kin",
            "--urdf",
            "/nonexistent/robot.urdf",
            "--base",
            "a",
            "--tip",
            "b",
        ],
        "cannot read /nonexistent/robot.urdf",
    );
    fails_with(&["kin", "--base", "base_link"], "--tip");
}

#[test]
fn hwmap_validates_the_default_map_and_prints_every_bus_load() {
    let out = rodyman(&["hwmap", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["valid"], true);
    let buses = v["buses"].as_array().unwrap();
    let drives: usize = buses
        .iter()
        .map(|b| b["drives"].as_array().unwrap().len())
        .sum();
    assert_eq!(drives, 18);
    assert!(buses.iter().all(|b| b["load"].as_f64().unwrap() <= 0.70));
    let table = rodyman(&["hwmap"]);
    let text = String::from_utf8(table.stdout).unwrap();
    assert!(
        table.status.success()
            && text.contains("left_shoulder")
            && text.contains("valid: 18 drives"),
        "{text}"
    );
}

#[test]
fn hwmap_refuses_an_overloaded_map_naming_the_bus_and_its_line() {
    // The left wrist's three drives moved onto the left shoulder's bus (with free node ids):
    // seven CSP axes on one CAN FD bus.
    let mut m = hw_config::map::HardwareMap::default_map();
    for d in m.drives.iter_mut().filter(|d| d.bus == "left_wrist") {
        d.bus = "left_shoulder".into();
        d.node_id += 20;
    }
    let out_lines: Vec<String> = m.to_toml_string().lines().map(str::to_string).collect();
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("overloaded.toml");
    std::fs::write(&map, out_lines.join("\n")).unwrap();
    let out = rodyman(&["hwmap", "--map", map.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    // The error names the line of the overloaded bus's table: the second `[[buses]]` header.
    let line = out_lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.starts_with("[[buses]]"))
        .nth(1)
        .map(|(i, _)| i + 1)
        .expect("a second bus");
    assert!(
        out_lines[line..]
            .iter()
            .take_while(|l| !l.starts_with('['))
            .any(|l| l.contains("\"left_shoulder\"")),
        "line {line} is not the left_shoulder bus"
    );
    assert!(
        err.contains(&format!("overloaded.toml:{line}: "))
            && err.contains("buses[1] (left_shoulder)")
            && err.contains("exceeds 70 %"),
        "{err}"
    );
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}
