//! rt_control's command line: a bad option is one clear line on stderr and a non-zero exit,
//! before anything is opened (no iceoryx2 service, no drive is touched).

use std::process::Command;
use tests::bin;

#[test]
fn bad_options_give_one_line_and_a_non_zero_exit() {
    for (args, needle) in [
        (
            &["--max-consecutive-overruns", "0"][..],
            "--max-consecutive-overruns must be at least 1",
        ),
        (&["--max-consecutive-overruns", "many"][..], "'many'"),
        (
            &["--feedback-timeout-cycles", "0"][..],
            "--feedback-timeout-cycles must be at least 1",
        ),
        (&["--feedback-timeout-cycles", "soon"][..], "'soon'"),
        (&["--duration=-1"][..], "--duration must be a positive"),
        (&["--priority", "120"][..], "--priority must be 0..=99"),
        (&["--bogus"][..], "--bogus"),
    ] {
        let out = Command::new(bin("rt_control"))
            .args(args)
            .args(["--service-prefix", "cli-test-never-opened/"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted");
        let first = stderr.trim().lines().next().unwrap_or_default();
        assert!(first.contains(needle), "{args:?}: {stderr}");
        assert!(out.stdout.is_empty(), "{args:?} printed on stdout");
    }
}
