//! The `perception` binary's command line: a `--rate` without a usable frame period (zero,
//! negative, NaN, infinite, or so small that 1/rate overflows) is refused with one line naming
//! the option and a non-zero exit, before the source is opened (the image here does not exist).

use std::process::Command;

#[test]
fn a_rate_without_a_usable_period_is_refused_in_one_line() {
    for bad in ["0", "-5", "nan", "inf", "5e-324", "1e-300"] {
        let out = Command::new(env!("CARGO_BIN_EXE_perception"))
            .args([
                "--source",
                "file:/nonexistent/perception_cli_test.png",
                "--max-frames",
                "1",
                "--prefix",
                &format!("test/perception_cli/{}/", std::process::id()),
                &format!("--rate={bad}"),
            ])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "--rate={bad}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "--rate={bad}: {stderr}");
        assert!(
            stderr.starts_with("perception: --rate must be a finite frame rate"),
            "--rate={bad}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}
