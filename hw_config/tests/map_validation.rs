//! The hardware map: the default passes validation, every class of mistake is refused with an
//! error naming the entry and its line, and the bus-load figures follow the frame formulas.

use hw_config::map::HardwareMap;
use hw_config::model::{rodyman_urdf, JOINT_NAMES};

#[test]
fn the_default_map_validates_against_the_embedded_urdf() {
    let map = HardwareMap::default_map();
    let robot = rodyman_urdf();
    map.validate(&robot).unwrap();
    for j in JOINT_NAMES {
        assert!(map.drive_for_joint(j).is_some(), "{j}");
    }
    for l in map.bus_loads() {
        eprintln!(
            "{} {:.1}% ({:.1}% unstuffed) {:?}",
            l.name,
            100.0 * l.load,
            100.0 * l.load_unstuffed,
            l.drives
        );
    }
}

use hw_config::map::{
    classical_frame_bits, fd_frame_bits, BusConfig, DEFAULT_MAP_TOML, MAX_BUS_LOAD,
};
use hw_config::ConfigError;

/// Validates map text against the embedded URDF and returns the error message.
fn refuse(text: &str) -> (String, ConfigError) {
    let map = HardwareMap::from_toml_str(text).unwrap();
    let e = map.validate(&rodyman_urdf()).unwrap_err();
    (e.to_string(), e)
}

/// 1-based line of the first line containing `needle` after the `k`-th `[[drives]]`.
fn line_after_drive(text: &str, k: usize, needle: &str) -> usize {
    let mut seen = 0;
    let mut inside = false;
    for (i, l) in text.lines().enumerate() {
        if l.starts_with("[[drives]]") {
            inside = seen == k;
            seen += 1;
        }
        if inside && l.contains(needle) {
            return i + 1;
        }
    }
    panic!("{needle} not found");
}

#[test]
fn classical_frame_lengths_follow_the_iso_11898_bit_count() {
    // 8 data bytes: 47 + 64 = 111 bits, worst case 24 stuff bits over the 98 stuffed bits.
    assert_eq!(classical_frame_bits(8, false), 111);
    assert_eq!(classical_frame_bits(8, true), 135);
    assert_eq!(classical_frame_bits(0, false), 47);
    assert_eq!(classical_frame_bits(0, true), 55);
    // FD, 8 bytes: 30 nominal bits (+4 stuff), data phase ESI+DLC+64+SC+CRC17+6 fixed = 96 (+17).
    assert_eq!(fd_frame_bits(8, false), (30, 96));
    assert_eq!(fd_frame_bits(8, true), (34, 113));
    // 10 bytes are sent as 12.
    assert_eq!(fd_frame_bits(10, false).1, 1 + 4 + 96 + 4 + 17 + 6);
}

#[test]
fn a_classical_bus_carries_two_csp_axes_at_worst_case_and_three_without_stuffing() {
    // The DESIGN.md figure (about three axes under 70 %) holds without stuff bits; the worst case
    // allows two. Axis = RPDO 6 bytes + TPDO 8 bytes, plus one SYNC per cycle at 1 kHz.
    let b = BusConfig {
        name: "x".into(),
        interface: "vcan0".into(),
        bitrate: 1_000_000,
        fd: false,
        data_bitrate: None,
    };
    let axis = |worst| b.frame_time(6, worst) + b.frame_time(8, worst);
    let load = |n: f64, worst| (b.sync_time(worst) + n * axis(worst)) / 1e-3;
    assert!(
        (load(3.0, false) - 0.665).abs() < 1e-9,
        "{}",
        load(3.0, false)
    );
    assert!(load(2.0, true) < MAX_BUS_LOAD && load(3.0, true) > MAX_BUS_LOAD);
    let fd = BusConfig {
        fd: true,
        data_bitrate: Some(5_000_000),
        ..b
    };
    let axis = |worst| fd.frame_time(6, worst) + fd.frame_time(8, worst);
    let load = |n: f64, worst| (fd.sync_time(worst) + n * axis(worst)) / 1e-3;
    assert!(
        load(6.0, false) < MAX_BUS_LOAD
            && load(5.0, true) < MAX_BUS_LOAD
            && load(6.0, true) > MAX_BUS_LOAD
    );
}

#[test]
fn bad_toml_is_refused_with_its_line() {
    let text = DEFAULT_MAP_TOML.replacen("node_id = 1\n", "node_id = one\n", 1);
    let line = text
        .lines()
        .position(|l| l.contains("node_id = one"))
        .unwrap()
        + 1;
    let e = HardwareMap::from_toml_str(&text).unwrap_err();
    assert!(
        matches!(e, ConfigError::Toml { line: l, .. } if l == line),
        "{e}"
    );
    assert!(
        e.to_string().starts_with(&format!("<string>:{line}:")),
        "{e}"
    );
    // A misspelt key is not silently a default.
    let e = HardwareMap::from_toml_str(&DEFAULT_MAP_TOML.replacen("gear_ratio", "gear_ration", 1))
        .unwrap_err()
        .to_string();
    assert!(e.contains("gear_ration"), "{e}");
}

#[test]
fn a_duplicate_node_id_on_a_bus_is_refused_naming_both_drives_and_the_line() {
    // Second drive of the body bus (torso_2_joint) gets node id 1 like torso_1_joint.
    let text = DEFAULT_MAP_TOML.replacen("node_id = 2\n", "node_id = 1\n", 1);
    let (s, e) = refuse(&text);
    let line = line_after_drive(&text, 1, "node_id");
    assert!(
        matches!(e, ConfigError::Invalid { line: Some(l), .. } if l == line),
        "{s}"
    );
    assert!(
        s.contains("drives[1] (torso_2_joint)")
            && s.contains("torso_1_joint")
            && s.contains("node_id 1"),
        "{s}"
    );
}

#[test]
fn an_overloaded_bus_is_refused_with_its_load() {
    // All 18 drives on one bus.
    let mut map = HardwareMap::default_map();
    for (i, d) in map.drives.iter_mut().enumerate() {
        d.bus = "body".into();
        d.node_id = i as u8 + 1;
    }
    let s = map.validate(&rodyman_urdf()).unwrap_err().to_string();
    assert!(
        s.contains("buses[0] (body)") && s.contains("exceeds 70 %"),
        "{s}"
    );
    let load = map.bus_loads()[0].load;
    assert!(load > 2.0, "{load}");
    // Six drives on a 5 Mbit/s FD bus are over the worst case too.
    let mut map = HardwareMap::default_map();
    map.drives
        .iter_mut()
        .filter(|d| d.joint.starts_with("arm_left_5") || d.joint.starts_with("arm_left_6"))
        .for_each(|d| {
            d.bus = "left_shoulder".into();
            d.node_id += 10;
        });
    let s = map.validate(&rodyman_urdf()).unwrap_err().to_string();
    assert!(
        s.contains("left_shoulder") && s.contains("worst-case load"),
        "{s}"
    );
}

#[test]
fn an_unmapped_joint_is_refused_naming_it() {
    let mut map = HardwareMap::default_map();
    map.drives.retain(|d| d.joint != "arm_right_4_joint");
    let s = map.validate(&rodyman_urdf()).unwrap_err().to_string();
    assert!(
        s.contains("arm_right_4_joint") && s.contains("has no drive"),
        "{s}"
    );
}

#[test]
fn a_joint_mapped_twice_or_unknown_or_passive_is_refused() {
    let mut map = HardwareMap::default_map();
    let mut dup = map.drives[0].clone();
    dup.node_id = 99;
    map.drives.push(dup);
    let s = map.validate(&rodyman_urdf()).unwrap_err().to_string();
    assert!(s.contains("already has a drive"), "{s}");
    let (s, _) = refuse(&DEFAULT_MAP_TOML.replacen("\"neck_2_joint\"", "\"neck_3_joint\"", 1));
    assert!(
        s.contains("neck_3_joint") && s.contains("not in URDF"),
        "{s}"
    );
    let (s, _) = refuse(&DEFAULT_MAP_TOML.replacen("\"neck_2_joint\"", "\"head_camera_joint\"", 1));
    assert!(
        s.contains("head_camera_joint") && s.contains("not an actuated joint"),
        "{s}"
    );
}

#[test]
fn drive_limits_outside_the_urdf_are_refused_at_the_key_line() {
    // torso_1_joint: URDF [-1.6, 1.6], velocity 1.0.
    let text = DEFAULT_MAP_TOML.replacen("upper = 1.58\n", "upper = 1.7\n", 1);
    let (s, e) = refuse(&text);
    let line = line_after_drive(&text, 0, "upper = 1.7");
    assert!(
        matches!(e, ConfigError::Invalid { line: Some(l), .. } if l == line),
        "{s}"
    );
    assert!(s.contains("above the URDF's 1.6"), "{s}");
    let text = DEFAULT_MAP_TOML.replacen("max_velocity = 0.9\n", "max_velocity = 1.5\n", 1);
    let (s, _) = refuse(&text);
    assert!(s.contains("max_velocity 1.5 is above the URDF's 1"), "{s}");
}

#[test]
fn an_unknown_bus_a_bad_node_id_and_a_bad_sign_are_refused() {
    let (s, _) =
        refuse(&DEFAULT_MAP_TOML.replacen("bus = \"left_wrist\"", "bus = \"left_wirst\"", 1));
    assert!(s.contains("unknown bus `left_wirst`"), "{s}");
    let (s, _) = refuse(&DEFAULT_MAP_TOML.replacen("node_id = 3\n", "node_id = 0\n", 1));
    assert!(s.contains("outside 1..=127"), "{s}");
    let (s, _) = refuse(&DEFAULT_MAP_TOML.replacen("sign = 1\n", "sign = 2\n", 1));
    assert!(s.contains("sign must be +1 or -1"), "{s}");
    let (s, _) = refuse(&DEFAULT_MAP_TOML.replacen("data_bitrate = 5000000\n", "", 1));
    assert!(
        s.contains("buses[0] (body)") && s.contains("without data_bitrate"),
        "{s}"
    );
}

#[test]
fn several_problems_are_counted_in_the_one_line_error() {
    let mut map = HardwareMap::default_map();
    map.drives.truncate(10);
    let e = map.validate(&rodyman_urdf()).unwrap_err().to_string();
    assert!(e.contains("(and 7 more problem(s))"), "{e}");
    assert_eq!(map.problems(&rodyman_urdf()).len(), 8);
    assert!(!e.contains('\n'));
}

#[test]
fn a_map_file_round_trips_and_loads_its_urdf_relative_to_itself() {
    let dir = tempfile::tempdir().unwrap();
    let map = HardwareMap::default_map();
    let mut text = map.to_toml_string();
    text.insert_str(0, "urdf = \"robot.urdf\"\n");
    std::fs::write(dir.path().join("map.toml"), &text).unwrap();
    std::fs::write(
        dir.path().join("robot.urdf"),
        hw_config::model::RODYMAN_URDF,
    )
    .unwrap();
    let loaded = HardwareMap::load(&dir.path().join("map.toml")).unwrap();
    assert_eq!(loaded.drives, map.drives);
    assert_eq!(loaded.gains, map.gains);
    let robot = loaded.robot().unwrap();
    loaded.validate(&robot).unwrap();
    let e = HardwareMap::load(&dir.path().join("nope.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("cannot read") && e.contains("nope.toml"), "{e}");
}

#[test]
fn counts_and_joint_angles_convert_both_ways_with_gear_sign_and_offset() {
    let mut d = HardwareMap::default_map().drives[10].clone();
    d.sign = -1;
    d.offset = 0.25;
    for q in [-1.0, 0.0, 0.25, 1.3] {
        let c = d.joint_to_counts(q);
        assert!(
            (d.counts_to_joint(c) - q).abs() < 0.5 / (d.gear_ratio * d.counts_per_rad),
            "{q}"
        );
    }
    assert_eq!(d.joint_to_counts(0.25), 0);
    assert!(d.joint_to_counts(1.25) < 0);
    assert_eq!(
        d.joint_to_counts(1.25),
        -((d.gear_ratio * d.counts_per_rad).round() as i32)
    );
}

#[test]
fn the_plate_frame_sits_in_front_of_the_robot_at_table_height() {
    let map = HardwareMap::default_map();
    let c = map.plate_point_in_base([0.0, 0.0, 0.0]);
    assert!(c.x > 0.3 && c.z > 0.6 && c.y.abs() < 1e-12);
    // +y of D points away from the robot; +x of D to the robot's right.
    let far = map.plate_point_in_base([0.0, 0.15, 0.0]);
    let right = map.plate_point_in_base([0.2, 0.0, 0.0]);
    assert!(far.x > c.x && right.y < c.y);
}
