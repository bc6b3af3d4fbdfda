//! The `rt_control` binary's error lines for a bad `--transport` and for a CAN interface that is
//! not there: what the operator reads when bring-up (docs/ROBOT.md section 4) goes wrong.

use hw_config::map::HardwareMap;
use ipc_schema::{ports, service};
use std::process::{Command, Output};

/// Runs the binary with `args` on services under a prefix of its own (so that nothing of a stack
/// running beside the test is touched) and the default scheduler.
fn rt_control(prefix: &str, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rt_control"))
        .args(args)
        .args(["--service-prefix", prefix, "--priority", "0"])
        .output()
        .expect("rt_control runs")
}

/// rt_control's services under `prefix` that still exist.
fn left_behind(prefix: &str) -> Vec<String> {
    [
        service::ROBOT_STATE,
        service::RT_STATS,
        service::FAULT,
        service::TOOL_PATH,
        service::ESTOP,
        service::RT_COMMAND,
    ]
    .iter()
    .map(|s| format!("{prefix}{s}"))
    .filter(|s| ports::service_exists(s).expect("service lookup"))
    .collect()
}

#[test]
fn an_unknown_transport_is_refused_naming_every_valid_transport_before_anything_opens() {
    let prefix = format!("rodyman_test_cli_transport_{}/", std::process::id());
    let out = rt_control(&prefix, &["--transport", "bogus"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {stderr}");
    assert!(out.stdout.is_empty(), "printed on stdout");
    let first = stderr.trim().lines().next().unwrap_or_default();
    // All three transports the binary accepts (the `--transport` help), memory included.
    assert_eq!(
        first,
        "rt_control: --transport: unknown transport `bogus` (expected socketcan, shm or memory)",
        "{stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(left_behind(&prefix).is_empty(), "ports were opened");
}

#[test]
fn a_missing_can_interface_is_one_line_naming_it_with_its_cause_printed_once() {
    let pid = std::process::id();
    let prefix = format!("rodyman_test_cli_nocan_{pid}/");
    // The default map on interfaces that exist nowhere: on a machine with real CAN (the robot's
    // PC) the default `can0` would bring the drives up.
    let mut map = HardwareMap::default_map();
    for (i, bus) in map.buses.iter_mut().enumerate() {
        bus.interface = format!("rdmnosuch{i}");
    }
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rt_control_cli_nocan_{pid}.toml"));
    std::fs::write(&path, map.to_toml_string()).expect("map written");
    let out = rt_control(
        &prefix,
        &[
            "--transport",
            "socketcan",
            "--map",
            path.to_str().expect("UTF-8 path"),
        ],
    );
    std::fs::remove_file(&path).expect("map removed");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "ran without CAN: {stderr}");
    let head = "rt_control: cannot open CAN interface `rdmnosuch0`: ";
    let line = stderr
        .lines()
        .find(|l| l.starts_with(head))
        .unwrap_or_else(|| panic!("no line naming the interface: {stderr}"));
    let cause = &line[head.len()..];
    assert!(!cause.is_empty(), "no cause: {line}");
    // The cause once: not `X: X` (the OpenError's message used to repeat its source, which the
    // binary prints after it).
    let parts: Vec<&str> = cause.split(": ").collect();
    assert!(
        parts.windows(2).all(|w| w[0] != w[1]),
        "the cause is repeated: {line}"
    );
    assert_eq!(
        parts.len(),
        1,
        "more than the OS error after the interface: {line}"
    );
    // The loop and publisher threads closed their ports on the way out.
    assert!(
        left_behind(&prefix).is_empty(),
        "services left behind: {:?}",
        left_behind(&prefix)
    );
}

#[test]
fn a_malformed_command_line_is_one_line_with_exit_code_2_before_anything_opens() {
    let prefix = format!("rodyman_test_cli_malformed_{}/", std::process::id());
    let out = rt_control(&prefix, &["--priority-class", "fifo"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("rt_control: ") && stderr.contains("--priority-class"),
        "{stderr}"
    );
    assert!(left_behind(&prefix).is_empty());
}
