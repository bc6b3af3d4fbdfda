//! The `planner` binary's command line: a `--timeout-s` that is not a positive, finite,
//! representable number of seconds, and a `--config` file that is not TOML planner settings, are
//! refused with one line naming the option or the file and line and a non-zero exit, before the
//! LUT is read or a port is opened (the LUT here does not exist).

use std::process::{Command, Output};

/// The planner binary with `--lut` a file that does not exist and `--target circle:0.18`,
/// then `extra`: what it refuses is refused before the LUT is read.
fn planner(extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planner"))
        .args([
            "--lut",
            "/nonexistent/planner_cli_test.lut",
            "--target",
            "circle:0.18",
        ])
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn a_timeout_that_is_not_a_positive_finite_duration_is_refused_in_one_line() {
    for bad in ["nan", "inf", "-1", "0", "1e300"] {
        let out = planner(&[&format!("--timeout-s={bad}")]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "--timeout-s={bad}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "--timeout-s={bad}: {stderr}");
        assert!(
            stderr.starts_with("planner: --timeout-s must be a finite number of seconds > 0"),
            "--timeout-s={bad}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(out.stdout.is_empty());
    }
}

#[test]
fn a_malformed_settings_file_is_refused_in_one_line_naming_the_file_and_line() {
    // Read before the LUT (which does not exist here) and before a port is opened.
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[search]\nbeam_width = 3\nmax_actions = \"twelve\"\n").unwrap();
    let out = planner(&["--config", cfg.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with(&format!("planner: {}:3: ", cfg.display())),
        "{stderr}"
    );
    assert!(stderr.contains("invalid type"), "{stderr}");
    assert!(out.stdout.is_empty());
}

#[test]
fn an_unknown_search_is_refused_in_one_line_with_exit_code_1() {
    let out = planner(&["--search", "astar"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(
        stderr.trim_end(),
        "planner: unknown search `astar`: expected greedy or beam"
    );
}

#[test]
fn a_malformed_command_line_is_one_line_with_exit_code_2() {
    // An option the planner does not have, then a required one left out.
    for (args, names) in [
        (
            vec![
                "--lut",
                "a.lut",
                "--target",
                "circle:0.18",
                "--beam-width",
                "3",
            ],
            "--beam-width",
        ),
        (vec!["--lut", "a.lut"], "--target <TARGET>"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_planner"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.starts_with("planner: "), "{stderr}");
        assert!(stderr.contains(names), "{stderr}");
        assert!(out.stdout.is_empty());
    }
}
