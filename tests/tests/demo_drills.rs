//! The fault drills of the whole stack (issue 7), as `rodyman demo` runs them: every process on
//! its own, over iceoryx2. Killing the planner in the middle of action 1 must bring the pin to
//! rest under rt_control's control; after the operator's reset and a planner restart the run
//! resumes from a fresh observation. Killing perception after action 2 must leave the robot
//! still while the planner waits. Needs the release binaries.

use std::process::Command;

use tests::bin;

#[test]
fn killing_the_planner_stops_the_pin_and_the_run_resumes_killing_perception_moves_nothing() {
    // `bin` says how to build the binaries when they are missing.
    let rodyman = bin("rodyman");
    let drill = |out: &std::path::Path| {
        let run = Command::new(&rodyman)
            .args([
                "demo",
                // A target three actions do not reach (the default one takes two), so that the
                // run is still going when perception is killed after action 2.
                "--target",
                "circle:0.16",
                "--max-actions",
                "3",
                "--kill-planner-at",
                "1",
                "--kill-perception-at",
                "2",
                "--check",
                "--out",
            ])
            .arg(out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
        (run.status.success(), stderr)
    };
    let mut out = tempfile::tempdir().unwrap();
    let (mut ok, mut stderr) = drill(out.path());
    // A host stall of tens of milliseconds on this VM stops rt_control with an Overrun fault
    // now and then, as it must (docs/DEVIATIONS.md item 9): that one outcome, and only that,
    // gets one more run, said on the test's output; it is the machine, not the drills.
    if !ok && tests::demo_ended_in_overrun_fault(out.path()) {
        eprintln!("demo_drills: the first run stopped on an rt_control Overrun fault (a host stall):\n{stderr}\nrunning the drills once more");
        out = tempfile::tempdir().unwrap();
        (ok, stderr) = drill(out.path());
    }
    assert!(ok, "demo with drills failed:\n{stderr}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("summary.json")).unwrap()).unwrap();
    // The run went on after the planner was killed in action 1: all three actions were done.
    assert_eq!(summary["actions"], 3, "{summary}");
    // No jump when the restarted planner took over from where the pin had stopped.
    let err = summary["max_tracking_error_m"].as_f64().unwrap();
    assert!(err < 0.01, "tracking error {err} m");
    let report = std::fs::read_to_string(out.path().join("report.html")).unwrap();
    for verdict in [
        "planner killed mid-action: rt_control left Tracking",
        "rt_control holding again",
        "perception killed: the planner waited",
    ] {
        assert!(report.contains(verdict), "report lacks `{verdict}`");
    }
    assert!(stderr.contains("drill: killing the planner during action 1"));
    assert!(stderr.contains("drill: killing perception after action 2"));
}
