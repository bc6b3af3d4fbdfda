//! Helpers shared by the cross-process and HIL tests: where the release binaries are, and
//! whether `rodyman hil` can run here.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// A release binary of the workspace; panics with the command to build it when missing.
pub fn bin(name: &str) -> PathBuf {
    let p = root().join("target/release").join(name);
    assert!(
        p.is_file(),
        "{} missing: run `cargo build --release --workspace --bins` first",
        p.display()
    );
    p
}

/// Whether the `rodyman demo` whose report is in `out` ended because rt_control faulted on
/// consecutive overruns (its summary's `outcome`): a host stall on a shared VM, the one outcome
/// a demo-driven test runs again (docs/DEVIATIONS.md item 9).
pub fn demo_ended_in_overrun_fault(out: &Path) -> bool {
    std::fs::read(out.join("summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .is_some_and(|v| {
            v["outcome"] == tools::demo::Outcome::Fault(ipc_schema::FaultCode::Overrun).to_string()
        })
}

/// `Some(mode)` (`native` or `vm`) where `rodyman hil` can run, `None` (reason printed) where
/// it cannot.
pub fn hil_mode() -> Option<String> {
    let out = Command::new(bin("rodyman"))
        .args(["hil", "--probe"])
        .output()
        .expect("rodyman runs");
    if out.status.success() {
        Some(String::from_utf8_lossy(&out.stdout).trim().to_owned())
    } else {
        eprintln!(
            "SKIPPED: neither native vcan nor the HIL VM is available: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
        None
    }
}

/// The stand-in world of the planner-process tests (plan_process.rs, plan_process_blind.rs): a
/// stand-in LUT, the planner run on a thread, and DoughState messages from shapes.
pub mod planner_world {
    use std::path::Path;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use std::thread::JoinHandle;

    use hw_config::dough::DoughShape;
    use ipc_schema::{DoughState, MAX_RADII};
    use planner::lut::ActionGrid;
    use planner::process::{run, Outcome, ProcessOptions};

    /// Writes the analytic stand-in LUT (TEST FIXTURE) of `states` states around `ball` to
    /// `dir/standin.lut` and returns planner options on it: target circle:0.18, 12 actions,
    /// 500 ms look-ahead, no log directory; the caller sets search, timeout and node name.
    pub fn standin_options(dir: &Path, ball: &DoughShape, states: usize) -> ProcessOptions {
        let lut = dir.join("standin.lut");
        planner::standin::lut(ball, states, &ActionGrid::default())
            .write(&lut)
            .unwrap();
        ProcessOptions {
            lut,
            target: "circle:0.18".into(),
            map: None,
            config: None,
            max_actions: 12,
            beam: true,
            lookahead_ms: 500,
            timeout_s: 20.0,
            node_name: "planner_world_planner".into(),
            log_dir: None,
        }
    }

    /// Runs the planner process loop on a thread; the flag turns true when it returns.
    pub fn spawn(opts: ProcessOptions) -> (Arc<AtomicBool>, JoinHandle<anyhow::Result<Outcome>>) {
        let finished = Arc::new(AtomicBool::new(false));
        let f2 = finished.clone();
        let planner = std::thread::spawn(move || {
            let r = run(&opts);
            f2.store(true, Ordering::SeqCst);
            r
        });
        (finished, planner)
    }

    /// A valid DoughState of `y` from a frame taken at `frame_ns` (4 markers, convexity 1).
    pub fn dough_state(y: &DoughShape, frame_ns: u64, seq: u64) -> DoughState {
        let mut radii = [0.0; MAX_RADII];
        radii[..y.radii.len()].copy_from_slice(&y.radii);
        DoughState {
            version: ipc_schema::SCHEMA_VERSION,
            status: 0,
            seq,
            frame_timestamp_ns: frame_ns,
            timestamp_ns: ipc_schema::monotonic_ns(),
            n_radii: y.radii.len() as u32,
            markers_used: 4,
            radii,
            center: y.center,
            theta: y.theta,
            thickness: y.thickness,
            area: y.area(),
            reprojection_error_px: 0.0,
            mask_area_px: 0.0,
            convexity: 1.0,
            fragment_area: 0.0,
            fragments: 0,
        }
    }
}

#[cfg(test)]
mod outcome_tests {
    use super::demo_ended_in_overrun_fault;

    #[test]
    fn only_an_overrun_fault_in_the_summary_counts_as_a_host_stall() {
        let d = tempfile::tempdir().unwrap();
        assert!(!demo_ended_in_overrun_fault(d.path()), "no summary");
        for (text, stall) in [
            (
                r#"{"outcome": "rt_control fault Overrun", "actions": 0}"#,
                true,
            ),
            (r#"{"outcome": "rt_control fault FeedbackTimeout"}"#, false),
            (r#"{"outcome": "target reached"}"#, false),
            (r#"{"final_cost": 0.1}"#, false),
            (r#"{"outcome": "rt_control fault Overrun""#, false),
        ] {
            std::fs::write(d.path().join("summary.json"), text).unwrap();
            assert_eq!(demo_ended_in_overrun_fault(d.path()), stall, "{text}");
        }
    }
}
