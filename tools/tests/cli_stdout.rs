//! `rodyman` writing into a pipe whose reader has gone (`rodyman kin ... | head -c 300`): the
//! subcommand's work is done, so it exits as it would have, quietly, instead of `println!`'s
//! "failed printing to stdout: Broken pipe" panic (exit 101).

use std::process::{Command, Stdio};

/// Runs `rodyman ARGS` with stdout the write end of a pipe whose read end is already closed, so
/// the first write fails with EPIPE however fast the child is; returns (exit code, stderr).
fn run_into_closed_pipe(args: &[&str]) -> (Option<i32>, String) {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_rodyman"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::from(writer))
        .stderr(Stdio::piped())
        .output()
        .expect("rodyman runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn json_and_tables_into_a_closed_pipe_end_quietly_with_the_commands_exit_code() {
    let cases: [&[&str]; 5] = [
        &[
            "kin",
            "--base",
            "base_link",
            "--tip",
            "head_camera_optical_frame",
            "--q",
            "-0.2,0.1,-0.3,0.6",
        ],
        &["hwmap"],
        &["hwmap", "--json"],
        &["can-up", "--dry-run", "--vcan"],
        &["--help"],
    ];
    for args in cases {
        let (code, stderr) = run_into_closed_pipe(args);
        assert_eq!(code, Some(0), "{args:?}: {stderr}");
        assert!(
            !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
            "{args:?}: {stderr}"
        );
    }
}

#[test]
fn a_plan_into_a_closed_pipe_ends_quietly() {
    let lut = concat!(env!("CARGO_MANIFEST_DIR"), "/../planner/data/default.lut");
    let (code, stderr) = run_into_closed_pipe(&[
        "plan",
        "--lut",
        lut,
        "--target",
        "circle:0.2",
        "--max-actions",
        "1",
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
