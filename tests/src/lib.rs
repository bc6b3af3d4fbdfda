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

/// `cmd` as a child that gets SIGTERM when the thread that starts it ends. A test that is
/// killed (a CI timeout, a SIGKILL) runs no Drop guard; without this its long-running children
/// (perception, the plant) would live on holding their iceoryx2 publishers, and every later test
/// that publishes on the same services would fail to open them.
pub fn dies_with_test(cmd: &mut Command) -> &mut Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: prctl(PR_SET_PDEATHSIG) is async-signal-safe and touches only the child's own
    // process attributes, as pre_exec requires.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        })
    }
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

/// Copies the release binary `name` into `dir` and returns the copy: a snapshot, because the
/// target directory is shared with other builds. Start it with [`spawn_when_not_busy`].
pub fn snapshot_bin(name: &str, dir: &Path) -> PathBuf {
    let to = dir.join(name);
    std::fs::copy(bin(name), &to).unwrap_or_else(|e| panic!("copying {name}: {e}"));
    to
}

/// `cmd.spawn()`, tried again for up to 2 s while the kernel says the executable is busy
/// (ETXTBSY). A binary this process has just written can still be open for writing in a child
/// that another test thread forked meanwhile: the child holds the descriptor until its own exec
/// closes it, a window of microseconds to milliseconds.
pub fn spawn_when_not_busy(cmd: &mut Command) -> std::io::Result<std::process::Child> {
    spawn_counting_attempts(cmd, &mut 0)
}

/// [`spawn_when_not_busy`], counting the spawn attempts in `attempts`.
fn spawn_counting_attempts(
    cmd: &mut Command,
    attempts: &mut u32,
) -> std::io::Result<std::process::Child> {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
    loop {
        *attempts += 1;
        match cmd.spawn() {
            Err(e)
                if e.kind() == std::io::ErrorKind::ExecutableFileBusy
                    && std::time::Instant::now() < deadline =>
            {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            r => return r,
        }
    }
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

/// Set (to anything) where the HIL tests must run: `cargo xtask test` sets it, since
/// `cargo xtask setup` installs the VM, so that a machine where the VM broke fails the HIL
/// tests instead of passing them skipped.
pub const REQUIRE_HIL: &str = "RODYMAN_REQUIRE_HIL";

/// `Some(mode)` (`native` or `vm`) where `rodyman hil` can run, `None` (reason printed) where
/// it cannot; a panic where it cannot and [`REQUIRE_HIL`] is set.
pub fn hil_mode() -> Option<String> {
    let out = Command::new(bin("rodyman"))
        .args(["hil", "--probe"])
        .output()
        .expect("rodyman runs");
    if out.status.success() {
        return Some(String::from_utf8_lossy(&out.stdout).trim().to_owned());
    }
    let why = String::from_utf8_lossy(&out.stderr).trim().to_owned();
    assert!(
        std::env::var_os(REQUIRE_HIL).is_none(),
        "{REQUIRE_HIL} is set but neither native vcan nor the HIL VM is available: {why}"
    );
    eprintln!("SKIPPED: neither native vcan nor the HIL VM is available: {why}");
    None
}

/// The stand-in world of the planner-process tests (plan_process*.rs): a stand-in LUT, the
/// planner run on a thread, DoughState messages from shapes, and a world loop around it.
pub mod planner_world {
    use std::path::Path;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use std::thread::JoinHandle;
    use std::time::{Duration, Instant};

    use hw_config::dough::DoughShape;
    use ipc_schema::ports;
    use ipc_schema::{service, DoughState, PlanStatus, RobotState, ToolPath};
    use planner::lut::ActionGrid;
    use planner::process::{run, Outcome, ProcessOptions};
    use planner::state::{extend, local_angle};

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
            service_prefix: service_prefix("planner_world"),
            log_dir: None,
        }
    }

    /// A prefix of the services of one test process: its planner and its world never meet
    /// another test's, nor a stack running on the same machine (the services' DESIGN.md names
    /// have one publisher each).
    pub fn service_prefix(test: &str) -> String {
        format!("test/{test}/{}/", std::process::id())
    }

    /// The planner on a thread (as [`spawn`]) and the world's ports on its services, node
    /// `world_name`.
    pub fn spawn_with_world(
        opts: ProcessOptions,
        world_name: &str,
    ) -> (
        Arc<AtomicBool>,
        JoinHandle<anyhow::Result<Outcome>>,
        WorldPorts,
    ) {
        let prefix = opts.service_prefix.clone();
        let (finished, planner) = spawn(opts);
        (finished, planner, WorldPorts::open(world_name, &prefix))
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

    /// How a world run ended.
    #[derive(Debug)]
    pub struct WorldRun {
        /// What the planner returned.
        pub outcome: anyhow::Result<Outcome>,
        /// Actions the world executed (paths consumed to the end).
        pub actions: usize,
        /// The last PlanStatus the planner published.
        pub last_status: Option<PlanStatus>,
        /// The world's dough at the end.
        pub dough: DoughShape,
    }

    /// rt_control in Tracking with the pin at `pin`, reporting path `path_id` (0: none) at
    /// sample `index`, healthy, stamped now.
    pub fn robot_state(path_id: u64, index: u64, pin: [f64; 3]) -> RobotState {
        RobotState::still_at(ipc_schema::RtMode::Tracking, pin, path_id, index)
    }

    /// The world's side of the planner's services under `prefix`: perception's and
    /// rt_control's publishers, the subscribers of what the planner sends.
    #[allow(missing_debug_implementations)] // iceoryx2's ports have no Debug
    pub struct WorldPorts {
        /// The world's node (the ports live as long as it).
        pub node: ports::IpcNode,
        /// DoughState, as perception publishes it.
        pub dough_pub: ports::Publisher<DoughState>,
        /// RobotState, as rt_control publishes it.
        pub robot_pub: ports::Publisher<RobotState>,
        /// The planner's ToolPath chunks.
        pub path_sub: ports::Subscriber<ToolPath>,
        /// The planner's PlanStatus.
        pub status_sub: ports::Subscriber<PlanStatus>,
    }

    impl WorldPorts {
        /// Opens node `name` and its ports on the services under `prefix`.
        pub fn open(name: &str, prefix: &str) -> WorldPorts {
            let node = ports::open_node(name).unwrap();
            let service = |s: &str| format!("{prefix}{s}");
            WorldPorts {
                dough_pub: ports::publisher(&node, &service(service::DOUGH_STATE)).unwrap(),
                robot_pub: ports::publisher(&node, &service(service::ROBOT_STATE)).unwrap(),
                path_sub: ports::subscriber(&node, &service(service::TOOL_PATH)).unwrap(),
                status_sub: ports::subscriber(&node, &service(service::PLAN_STATUS)).unwrap(),
                node,
            }
        }
    }

    /// Runs the planner (`opts`) against a world that starts with `dough`: perception publishes
    /// the dough state, rt_control consumes the ToolPath chunks (50 samples per millisecond) and
    /// reports its progress in RobotState, and when a path is consumed `deform(dough, status)`
    /// gives the dough after the action of the last PlanStatus. After every action the world
    /// first publishes a STALE observation (a frame taken before the action ended, with a wrong
    /// shape) that the planner must ignore, then the fresh one. Asserts on the way what holds
    /// in every world: paths start at sample 0, chunks are contiguous, the look-ahead is bounded,
    /// and the planner finishes within two minutes.
    pub fn run_world(
        opts: ProcessOptions,
        mut dough: DoughShape,
        mut deform: impl FnMut(&DoughShape, &PlanStatus) -> DoughShape,
    ) -> WorldRun {
        let world_name = format!("{}_world", opts.node_name);
        let (finished, planner, world) = spawn_with_world(opts, &world_name);
        let WorldPorts {
            node: _node,
            dough_pub,
            robot_pub,
            path_sub,
            status_sub,
        } = world;

        let mut seq = 0u64;
        let (mut path_id, mut path_len, mut received, mut consumed) = (0u64, 0u64, 0u64, 0u64);
        let mut last_pin = [0.0; 3];
        let mut path_start_ns = 0u64;
        let mut last_status: Option<PlanStatus> = None;
        let mut actions = 0;
        let mut last_dough = Instant::now() - Duration::from_secs(1);
        let deadline = Instant::now() + Duration::from_secs(120);
        while !finished.load(Ordering::SeqCst) {
            assert!(
                Instant::now() < deadline,
                "the planner did not finish in time"
            );
            while let Some(s) = status_sub.receive().unwrap() {
                last_status = Some(*s.payload());
            }
            while let Some(s) = path_sub.receive().unwrap() {
                let c = s.payload();
                if c.path_id != path_id {
                    assert_eq!(c.first_index, 0, "a new path starts at sample 0");
                    path_id = c.path_id;
                    path_len = c.path_len;
                    received = 0;
                    consumed = 0;
                    path_start_ns = ipc_schema::monotonic_ns();
                }
                assert_eq!(c.first_index, received, "chunks are contiguous");
                received += c.n_samples as u64;
                last_pin = c.samples[c.n_samples as usize - 1].pose.position;
                assert!(received <= path_len);
            }
            let executing = path_id != 0 && consumed < path_len;
            if executing {
                consumed = (consumed + 50).min(received);
                assert!(
                    received <= consumed + 500 + 250,
                    "look-ahead bounded: {received} received, {consumed} consumed"
                );
                let pin = if consumed == path_len {
                    last_pin
                } else {
                    [9.0; 3]
                };
                robot_pub
                    .send_copy(robot_state(path_id, consumed, pin))
                    .unwrap();
                if consumed == path_len {
                    let st = last_status.expect("a status with the action");
                    dough = deform(&dough, &st);
                    actions += 1;
                    // A frame taken during the action, with a shape far from the truth.
                    seq += 1;
                    let bogus = DoughShape::disk([0.05, 0.0], 0.02, 36, 0.2);
                    dough_pub
                        .send_copy(dough_state(&bogus, path_start_ns, seq))
                        .unwrap();
                    std::thread::sleep(Duration::from_millis(5));
                    last_dough = Instant::now() - Duration::from_secs(1);
                }
            } else if last_dough.elapsed() > Duration::from_millis(20) {
                seq += 1;
                dough_pub
                    .send_copy(dough_state(&dough, ipc_schema::monotonic_ns(), seq))
                    .unwrap();
                robot_pub
                    .send_copy(robot_state(path_id, consumed, last_pin))
                    .unwrap();
                last_dough = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let outcome = planner.join().unwrap();
        while let Some(s) = status_sub.receive().unwrap() {
            last_status = Some(*s.payload());
        }
        WorldRun {
            outcome,
            actions,
            last_status,
            dough,
        }
    }

    /// The cost model (default plate and cost settings) of [`standin_options`]' target,
    /// circle:0.18: what the planner scores observations with.
    pub fn standin_target_cost() -> planner::cost::CostModel {
        let plate = hw_config::plate::PlateConfig::default();
        let target = DoughShape::disk([0.0, 0.0], 0.09, 36, 0.01);
        planner::cost::CostModel::new(&plate, &target, Default::default()).unwrap()
    }

    /// The stand-in model's result of the action of `st` on `y` (TEST FIXTURE, the model the
    /// stand-in LUT was built with): the world in which the planner's predictions hold.
    pub fn standin_action(y: &DoughShape, st: &PlanStatus) -> DoughShape {
        let local = planner::standin::apply(
            &y.local(),
            st.action_height,
            local_angle(st.action_angle, y.theta),
        );
        extend(y, &local)
    }

    /// The planner process's decision log of action `k` in `dir` (`decision_KK.json`).
    pub fn decision_log(dir: &Path, k: u32) -> planner::process::DecisionLog {
        let path = dir.join(format!("{}.json", planner::process::decision_log_stem(k)));
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    /// A valid DoughState of `y` from a frame taken at `frame_ns` (4 markers, convexity 1).
    pub fn dough_state(y: &DoughShape, frame_ns: u64, seq: u64) -> DoughState {
        DoughState::seen(
            ipc_schema::SeenShape {
                center: y.center,
                theta: y.theta,
                radii: &y.radii,
                thickness: y.thickness,
                area: y.area(),
            },
            frame_ns,
            seq,
        )
    }
}

#[cfg(test)]
mod spawn_tests {
    use super::spawn_when_not_busy;
    use std::process::Command;

    #[test]
    fn an_executable_still_open_for_writing_is_started_once_it_is_closed() {
        let dir = tempfile::tempdir().unwrap();
        let exe = dir.path().join("true");
        std::fs::copy("/bin/true", &exe).unwrap();
        // Open for writing, as a freshly forked child of another thread would hold it.
        let writer = std::fs::OpenOptions::new().write(true).open(&exe).unwrap();
        let e = Command::new(&exe).status().unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::ExecutableFileBusy, "{e}");
        let closer = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(100));
            drop(writer);
        });
        let status = spawn_when_not_busy(&mut Command::new(&exe))
            .unwrap()
            .wait()
            .unwrap();
        assert!(status.success());
        closer.join().unwrap();
    }

    #[test]
    fn other_spawn_errors_are_returned_at_once() {
        let mut attempts = 0;
        let e = crate::spawn_counting_attempts(
            &mut Command::new("/nonexistent/rodyman"),
            &mut attempts,
        )
        .unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::NotFound);
        assert_eq!(attempts, 1, "a missing executable was tried again");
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

#[cfg(test)]
mod child_tests {
    use super::*;

    #[test]
    fn a_child_started_with_dies_with_test_ends_when_its_starting_thread_ends() {
        // The thread starts `sleep 60` and ends at once; the child must then get SIGTERM.
        let mut child = std::thread::spawn(|| {
            dies_with_test(&mut Command::new("sleep"))
                .arg("60")
                .spawn()
                .unwrap()
        })
        .join()
        .unwrap();
        let status = child.wait().unwrap();
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(status.signal(), Some(libc::SIGTERM), "{status}");
    }
}
