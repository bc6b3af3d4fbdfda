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
    // allows two. Axis = RPDO 6 bytes + TPDO 8 bytes, plus one SYNC (1-byte counter) per cycle at
    // 1 kHz.
    let b = BusConfig {
        name: "x".into(),
        interface: "vcan0".into(),
        bitrate: 1_000_000,
        fd: false,
        data_bitrate: None,
    };
    let axis = |worst| b.frame_time(6, worst) + b.frame_time(8, worst);
    let load = |n: f64, worst| (b.sync_time(worst) + n * axis(worst)) / 1e-3;
    // (55 + 3 * (95 + 111)) bits in 1000 us.
    assert!(
        (load(3.0, false) - 0.673).abs() < 1e-9,
        "{}",
        load(3.0, false)
    );
    assert!(
        (b.sync_time(false) - 55e-6).abs() < 1e-15,
        "{}",
        b.sync_time(false)
    );
    assert!(load(2.0, true) < MAX_BUS_LOAD && load(3.0, true) > MAX_BUS_LOAD);
    let fd = BusConfig {
        fd: true,
        data_bitrate: Some(5_000_000),
        ..b
    };
    let axis = |worst| fd.frame_time(6, worst) + fd.frame_time(8, worst);
    let load = |n: f64, worst| (fd.sync_time(worst) + n * axis(worst)) / 1e-3;
    // The SYNC goes out as a 1-byte FD frame there, like every frame of the codec.
    assert_eq!(fd.sync_time(true), fd.frame_time(1, true));
    assert!(
        load(6.0, false) < MAX_BUS_LOAD
            && load(6.0, true) < MAX_BUS_LOAD
            && load(7.0, true) > MAX_BUS_LOAD,
        "{} {}",
        load(6.0, true),
        load(7.0, true)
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
    // Seven drives on a 5 Mbit/s FD bus are over the worst case too.
    let mut map = HardwareMap::default_map();
    map.drives
        .iter_mut()
        .filter(|d| {
            d.joint.starts_with("arm_left_5")
                || d.joint.starts_with("arm_left_6")
                || d.joint.starts_with("arm_left_7")
        })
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

/// 1-based line of the first line of `text` that starts with `prefix`.
fn line_of(text: &str, prefix: &str) -> usize {
    text.lines()
        .position(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("{prefix} not found"))
        + 1
}

#[test]
fn a_pdo_table_other_than_the_codecs_frames_is_refused_and_not_used_for_the_load() {
    // Empty PDOs and no SYNC would have made 18 drives on one bus a 0 % load.
    let mut text = DEFAULT_MAP_TOML
        .replacen("rpdo_bytes = [6]", "rpdo_bytes = []", 1)
        .replacen("tpdo_bytes = [8]", "tpdo_bytes = []", 1)
        .replacen("sync = true", "sync = false", 1);
    for bus in [
        "left_shoulder",
        "left_wrist",
        "right_shoulder",
        "right_wrist",
    ] {
        text = text.replace(&format!("bus = \"{bus}\""), "bus = \"body\"");
    }
    let mut node = 0;
    text = text
        .lines()
        .map(|l| {
            if l.starts_with("node_id") {
                node += 1;
                format!("node_id = {node}")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let map = HardwareMap::from_toml_str(&text).unwrap();
    let problems = map.problems(&rodyman_urdf());
    let pdo = problems
        .iter()
        .find(|p| p.entry == "pdo")
        .unwrap_or_else(|| panic!("{problems:?}"));
    assert_eq!(pdo.line, Some(line_of(&text, "[pdo]")));
    assert!(
        pdo.message.contains("not what rt_control sends") && pdo.message.contains("[6]"),
        "{}",
        pdo.message
    );
    // The load is the codec's frames': 18 axes are far over the budget whatever the table says.
    let load = map.bus_loads()[0].load;
    assert!(load > 1.5, "{load}");
    assert_eq!(map.bus_loads()[0].frames_per_cycle, 1 + 18 * 2);
    assert!(
        problems.iter().any(|p| p.message.contains("exceeds 70 %")),
        "{problems:?}"
    );
    // A single wrong size alone is refused too; the table can be left out.
    let (s, _) = refuse(&DEFAULT_MAP_TOML.replacen("tpdo_bytes = [8]", "tpdo_bytes = [4]", 1));
    assert!(s.contains(": pdo: ") && s.contains("[4]"), "{s}");
    let text = DEFAULT_MAP_TOML
        .replacen("[pdo]\n", "", 1)
        .replacen("rpdo_bytes = [6]\n", "", 1)
        .replacen("tpdo_bytes = [8]\n", "", 1)
        .replacen("sync = true\n", "", 1);
    assert!(!text.contains("[pdo]"));
    let map = HardwareMap::from_toml_str(&text).unwrap();
    map.validate(&rodyman_urdf()).unwrap();
}

#[test]
fn out_of_range_numbers_are_refused_naming_the_key_and_its_line() {
    let cases = [
        // A negative deceleration makes the controlled stop accelerate.
        (
            "stop_deceleration = 4.0",
            "stop_deceleration = -4.0",
            "rt.stop_deceleration",
        ),
        (
            "stop_deceleration = 4.0",
            "stop_deceleration = nan",
            "rt.stop_deceleration",
        ),
        (
            "max_consecutive_overruns = 5",
            "max_consecutive_overruns = 0",
            "rt.max_consecutive_overruns",
        ),
        (
            "feedback_timeout_cycles = 10",
            "feedback_timeout_cycles = 0",
            "rt.feedback_timeout_cycles",
        ),
        ("priority = 80", "priority = 120", "rt.priority"),
        (
            "neck_target_in_plate = [0.0, 0.0, 0.0]",
            "neck_target_in_plate = [0.0, inf, 0.0]",
            "rt.neck_target_in_plate",
        ),
        (
            "clik_position_gain = 50.0",
            "clik_position_gain = -50.0",
            "gains.clik_position_gain",
        ),
        (
            "clik_orientation_gain = 30.0",
            "clik_orientation_gain = inf",
            "gains.clik_orientation_gain",
        ),
        // 2000 1/s at 1 kHz: the discrete loop overshoots.
        (
            "relative_gain = 50.0",
            "relative_gain = 2000.0",
            "gains.relative_gain",
        ),
        (
            "damping_max = 0.08",
            "damping_max = inf",
            "gains.damping_max",
        ),
        (
            "joint_limit_gain = 2.0",
            "joint_limit_gain = -2.0",
            "gains.joint_limit_gain",
        ),
        (
            "posture_gain = 1.0",
            "posture_gain = nan",
            "gains.posture_gain",
        ),
        (
            "singular_threshold = 0.05",
            "singular_threshold = 0.0",
            "gains.singular_threshold",
        ),
        (
            "ready_position_in_plate = [0.0, -0.20, 0.10]",
            "ready_position_in_plate = [0.0, nan, 0.10]",
            "pin_path.ready_position_in_plate",
        ),
        (
            "clearance = 0.03",
            "clearance = -0.03",
            "pin_path.clearance",
        ),
        (
            "primitive_speed = 0.05",
            "primitive_speed = 0.0",
            "pin_path.primitive_speed",
        ),
        (
            "max_velocity = [0.25, 1.0]",
            "max_velocity = [0.25, -1.0]",
            "pin_path.max_velocity",
        ),
        (
            "max_jerk = [10.0, 30.0]",
            "max_jerk = [inf, 30.0]",
            "pin_path.max_jerk",
        ),
        (
            "pass_margin = 0.03",
            "pass_margin = nan",
            "pin_path.pass_margin",
        ),
        (
            "xyz = [0.55, 0.0, 0.80]",
            "xyz = [0.55, 0.0, nan]",
            "plate_in_base.xyz",
        ),
        (
            "rpy = [0.0, 0.0, -1.5707963267948966]",
            "rpy = [0.0, inf, 0.0]",
            "plate_in_base.rpy",
        ),
        ("length = 0.40", "length = inf", "rolling_pin"),
    ];
    for (from, to, entry) in cases {
        let text = DEFAULT_MAP_TOML.replacen(&format!("{from}\n"), &format!("{to}\n"), 1);
        assert_ne!(text, DEFAULT_MAP_TOML, "{from} not in the default map");
        let map = HardwareMap::from_toml_str(&text).unwrap();
        let problems = map.problems(&rodyman_urdf());
        assert_eq!(problems.len(), 1, "{to}: {problems:?}");
        let p = &problems[0];
        assert_eq!(p.entry, entry, "{to}: {p:?}");
        let key = to.split(" =").next().unwrap();
        let line = if entry.contains('.') {
            line_of(&text, &format!("{key} ="))
        } else {
            line_of(&text, &format!("[{entry}]"))
        };
        assert_eq!(p.line, Some(line), "{to}: {p:?}");
        let e = map.validate(&rodyman_urdf()).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("<string>:{line}: {entry}")),
            "{to}: {e}"
        );
    }
}

#[test]
fn out_of_range_plate_camera_and_dough_numbers_are_refused_by_key() {
    type Edit = fn(&mut HardwareMap);
    let cases: [(Edit, &str, &str); 14] = [
        (|m| m.plate.width = 0.0, "plate.width", "positive"),
        (|m| m.plate.height = f64::NAN, "plate.height", "positive"),
        (
            |m| m.plate.marker_size = -0.04,
            "plate.marker_size",
            "positive",
        ),
        (
            |m| m.plate.top_view_resolution = f64::INFINITY,
            "plate.top_view_resolution",
            "positive",
        ),
        (
            |m| m.plate.edge_margin = -0.001,
            "plate.edge_margin",
            ">= 0",
        ),
        (
            |m| m.plate.markers[1].center = [0.19, 0.12],
            "plate.markers",
            "marker 1",
        ),
        (
            |m| m.plate.dough_hsv.low[0] = 140,
            "plate.dough_hsv.low",
            "low <= high",
        ),
        (|m| m.camera.width = 0, "camera.width", "at least 1"),
        (
            |m| m.camera.intrinsics[0] = 0.0,
            "camera.intrinsics",
            "fx, fy positive",
        ),
        (
            |m| m.camera.look_at_in_plate = m.camera.position_in_plate,
            "camera.look_at_in_plate",
            "apart",
        ),
        (|m| m.camera.fps = f64::NAN, "camera.fps", "positive"),
        (
            |m| m.camera.depth_noise = -1.0,
            "camera.depth_noise",
            ">= 0",
        ),
        (|m| m.dough.volume = -300e-6, "dough.volume", "positive"),
        (|m| m.dough.n_radii = 2, "dough.n_radii", "3..="),
    ];
    for (edit, entry, needle) in cases {
        let mut map = HardwareMap::default_map();
        edit(&mut map);
        let problems = map.problems(&rodyman_urdf());
        assert_eq!(problems.len(), 1, "{entry}: {problems:?}");
        assert_eq!(problems[0].entry, entry, "{problems:?}");
        assert!(problems[0].message.contains(needle), "{problems:?}");
    }
    // A table given in the file names the key's line.
    let text = format!(
        "{DEFAULT_MAP_TOML}\n[dough]\nvolume = 300e-6\ndensity = -1276.0\nn_radii = 36\n\
         min_pin_height = 0.008\n"
    );
    let (s, e) = refuse(&text);
    let line = line_of(&text, "density = -1276.0");
    assert!(
        matches!(&e, ConfigError::Invalid { line: Some(l), entry, .. } if *l == line && entry == "dough.density"),
        "{s}"
    );
}

#[test]
fn a_drive_on_a_urdf_joint_outside_the_stacks_joint_names_is_refused() {
    // A calibrated URDF that renamed a joint: the map follows it, but no process has a slot for it.
    let urdf = hw_config::model::RODYMAN_URDF.replace("\"neck_2_joint\"", "\"neck_tilt_joint\"");
    let robot = hw_config::model::parse_urdf(&urdf, "calibrated.urdf").unwrap();
    let text = DEFAULT_MAP_TOML.replacen("\"neck_2_joint\"", "\"neck_tilt_joint\"", 1);
    let map = HardwareMap::from_toml_str(&text).unwrap();
    let e = map.validate(&robot).unwrap_err().to_string();
    assert!(
        e.contains("(neck_tilt_joint)") && e.contains("not one of the stack's joints"),
        "{e}"
    );
}

#[test]
fn load_validated_refuses_a_map_that_parses_but_is_invalid_and_takes_the_default_as_is() {
    use hw_config::map::HardwareMap;
    assert!(HardwareMap::load_validated(None).is_ok());
    let dir = std::env::temp_dir().join(format!("rodyman_load_validated_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("map.toml");
    let mut text = HardwareMap::default_map().to_toml_string();
    // Parses (a number where a number goes) but brakes backwards: refused by key, not loaded.
    let key = "stop_deceleration = ";
    let at = text.find(key).expect("the map has rt.stop_deceleration");
    let end = at + text[at..].find('\n').unwrap();
    text.replace_range(at..end, "stop_deceleration = -5.0");
    std::fs::write(&path, &text).unwrap();
    assert!(HardwareMap::load(&path).is_ok(), "it parses");
    let e = HardwareMap::load_validated(Some(&path))
        .unwrap_err()
        .to_string();
    std::fs::remove_dir_all(&dir).ok();
    assert!(e.contains("stop_deceleration"), "{e}");
    assert!(e.contains("map.toml"), "the file is named: {e}");
}

#[test]
fn a_zero_period_is_the_problem_reported_not_the_bus_loads_it_makes_infinite() {
    let text = DEFAULT_MAP_TOML.replacen("period_us = 1000", "period_us = 0", 1);
    assert_ne!(text, DEFAULT_MAP_TOML);
    let (msg, e) = refuse(&text);
    assert!(
        msg.contains("rt.period_us: period must be positive"),
        "{msg}"
    );
    assert!(!msg.contains("worst-case load"), "{msg}");
    assert!(matches!(e, ConfigError::Invalid { others: 0, .. }), "{e:?}");
}
