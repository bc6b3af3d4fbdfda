//! `rodyman up --hardware`: the stack on the robot (issue 8). The demo's processes without the
//! simulated plant and drive emulator: `perception` from a real camera (or a video/image file),
//! `rt_control` on the hardware map's SocketCAN interfaces, `planner` with the shipped or a chosen
//! LUT. The demo's [`Supervisor`] starts them (own process groups, one log each) and stops them in
//! reverse order on Ctrl-C or when one dies.
//!
//! Safety gating: the CAN checks of `rodyman check-system` that are fatal for hardware run first
//! and refuse with their fixes. `rt_control` is started with `--hold` (it enables the drives and
//! holds the current posture; ToolPath is ignored until an `RtCommand::Track`). The planner is only
//! started, and `Track` only sent, after the operator confirms on stdin (or with `--allow-motion`).
//! `--dry-run` prints the command lines (JSON) and the checks, and starts nothing.
//!
//! `rodyman up --send track|hold|enable-hold|disable|reset-fault` sends one operator command to
//! an rt_control that runs already (the systemd deployment, whose unit also starts it `--hold`).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;

use crate::cmd::check_system::{self, Check, Level};
use crate::demo::monitor::{Monitor, MonitorEvent};
use crate::demo::supervisor::{install_stop_handler, stop_requested, Supervisor};

#[derive(clap::Parser, Debug, Clone)]
#[command(
    about = "Run the stack on the robot: real camera, real CAN, no simulated plant or drives"
)]
pub struct Args {
    /// Run on the real hardware (required: the simulation is `rodyman demo`).
    #[arg(long)]
    pub hardware: bool,
    /// Camera: v4l2:N (/dev/videoN), v4l2:/dev/PATH, video:FILE or file:IMAGE.
    #[arg(long, default_value = "v4l2:0")]
    pub camera: String,
    /// Camera intrinsics fx,fy,cx,cy (passed to perception).
    #[arg(long)]
    pub intrinsics: Option<String>,
    /// Plate description (TOML, passed to perception; default: the shipped plate).
    #[arg(long)]
    pub plate: Option<PathBuf>,
    /// Target shape: STATE.json, circle:D (diameter, m) or ellipse:LxW@DEG.
    #[arg(long, default_value = crate::demo::DEFAULT_TARGET)]
    pub target: String,
    /// LUT (default: /usr/local/share/rodyman/default.lut when installed, else the shipped one).
    #[arg(long)]
    pub lut: Option<PathBuf>,
    /// Hardware map (default: /etc/rodyman/rodyman.toml when installed, else the shipped one).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Action budget.
    #[arg(long, default_value_t = 12)]
    pub max_actions: u32,
    /// Directory of the logs.
    #[arg(long, default_value = "out/up")]
    pub out: PathBuf,
    /// Print the command lines and the checks as JSON, start nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Allow motion without asking on stdin once rt_control holds (unattended runs).
    #[arg(long)]
    pub allow_motion: bool,
    /// Send one operator command to an already running rt_control (the systemd deployment) and
    /// exit: track, hold, enable-hold, disable or reset-fault.
    #[arg(long, value_name = "COMMAND")]
    pub send: Option<String>,
    /// Root of the file system the checks inspect (tests point this at a fake tree).
    #[arg(long, default_value = "/", hide = true)]
    pub root: PathBuf,
}

/// A camera given with `--camera`, as the perception source spec it becomes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Camera {
    /// A V4L2 device path.
    V4l2(String),
    /// A video file.
    Video(PathBuf),
    /// One image, republished.
    File(PathBuf),
}

impl Camera {
    /// Parses `v4l2:N`, `v4l2:/dev/...`, `video:FILE` or `file:IMAGE`.
    pub fn parse(spec: &str) -> Result<Camera> {
        let bad = || {
            anyhow::anyhow!(
                "bad --camera `{spec}`: expected v4l2:N, v4l2:/dev/videoN, video:FILE or file:IMAGE"
            )
        };
        let (kind, rest) = spec.split_once(':').ok_or_else(bad)?;
        anyhow::ensure!(!rest.is_empty(), bad());
        match kind {
            "v4l2" => {
                if rest.bytes().all(|b| b.is_ascii_digit()) {
                    let n: u32 = rest.parse().map_err(|_| {
                        anyhow::anyhow!("bad --camera `{spec}`: no V4L2 device has number {rest}")
                    })?;
                    Ok(Camera::V4l2(format!("/dev/video{n}")))
                } else if rest.starts_with("/dev/") {
                    Ok(Camera::V4l2(rest.to_string()))
                } else {
                    Err(bad())
                }
            }
            "video" | "file" => {
                let p = PathBuf::from(rest);
                anyhow::ensure!(
                    p.is_file(),
                    "--camera `{spec}`: no such file {}",
                    p.display()
                );
                Ok(if kind == "video" {
                    Camera::Video(p)
                } else {
                    Camera::File(p)
                })
            }
            _ => Err(bad()),
        }
    }

    /// perception's `--source` value.
    pub fn source(&self) -> String {
        match self {
            Camera::V4l2(d) => format!("v4l2:{d}"),
            Camera::Video(p) => format!("video:{}", p.display()),
            Camera::File(p) => format!("file:{}", p.display()),
        }
    }
}

/// One process to start.
#[derive(Debug, Clone, Serialize)]
pub struct ChildLine {
    /// Supervisor name (log file `NAME.log`).
    pub name: String,
    /// Program path.
    pub program: PathBuf,
    /// Arguments.
    pub args: Vec<String>,
}

/// What `up` would do: the checks and the command lines, in start order.
#[derive(Debug, Clone, Serialize)]
pub struct UpPlan {
    /// The hardware map every child gets.
    pub map: String,
    /// The LUT the planner gets.
    pub lut: PathBuf,
    /// The checks that are fatal on hardware (CAN buses, /dev/shm, a V4L2 camera).
    pub checks: Vec<Check>,
    /// Whether those checks refuse the start.
    pub refused: bool,
    /// rt_control, perception, planner.
    pub children: Vec<ChildLine>,
}

fn program(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find the rodyman executable")?;
    Ok(exe
        .parent()
        .context("rodyman has no parent directory")?
        .join(name))
}

/// Builds the plan from the arguments (no process is started).
pub fn plan(a: &Args) -> Result<UpPlan> {
    anyhow::ensure!(
        a.hardware,
        "only `rodyman up --hardware` exists; the simulated stack is `rodyman demo`"
    );
    let camera = Camera::parse(&a.camera)?;
    // On the robot the calibration is the installed one (install.sh, ROBOT.md section 7), not the
    // map and table built into the binary: a calibrated sign or offset left out would show only
    // on the first motion.
    let map_path = crate::cli::robot_map("up", a.map.as_deref(), &a.root);
    let map =
        hw_config::map::HardwareMap::load_validated(map_path.as_deref()).context("hardware map")?;
    let lut = match &a.lut {
        Some(l) => l.clone(),
        None => match crate::cli::installed(&a.root, crate::cli::INSTALLED_LUT) {
            Some(l) => l,
            None => crate::demo::default_lut_path()?,
        },
    };
    // Everything the children would refuse, refused here, before rt_control enables the drives:
    // the table (and that it fits the map), the target on this plate, the intrinsics, the plate.
    let table =
        planner::lut::Lut::read(&lut).with_context(|| format!("--lut {}", lut.display()))?;
    let target = planner::target::parse_state(&a.target, map.dough.n_radii, map.dough.volume, 0.01)
        .with_context(|| format!("bad --target `{}`", a.target))?;
    planner::Planner::new(table, &target, &map, planner::PlannerConfig::default())
        .context("planner")?;
    if let Some(i) = &a.intrinsics {
        perception::source::parse_intrinsics(i)?;
    }
    if let Some(p) = &a.plate {
        hw_config::plate::PlateConfig::load(p)?;
    }
    let map_args: Vec<String> = map_path
        .as_ref()
        .map(|m| vec!["--map".into(), m.display().to_string()])
        .unwrap_or_default();

    // The checks of check-system that stop a hardware run: every failing one (CAN interfaces
    // missing, down or with a short queue; /dev/shm), plus a missing V4L2 camera, which
    // check-system only warns about because it may be plugged in later.
    let buses: Vec<(String, u32, bool, Option<u32>)> = map
        .buses
        .iter()
        .map(|b| (b.interface.clone(), b.bitrate, b.fd, b.data_bitrate))
        .collect();
    let cam_dev = match &camera {
        Camera::V4l2(d) => d.clone(),
        _ => String::new(),
    };
    let mut checks: Vec<Check> = check_system::check_all(&a.root, &buses, &cam_dev, 256)
        .into_iter()
        .filter(|c| c.name.starts_with("CAN ") || c.name == "/dev/shm size" || c.name == "camera")
        .filter(|c| c.name != "camera" || !cam_dev.is_empty())
        .collect();
    for c in &mut checks {
        if c.name == "camera" && c.level == Level::Warn {
            c.level = Level::Fail;
            c.fix = "plug in the head RGB-D camera or pass --camera v4l2:N".into();
        }
    }
    let refused = checks.iter().any(|c| c.level == Level::Fail);

    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<String>>();
    let mut rt = s(&["--transport", "socketcan", "--hold"]);
    rt.extend(map_args.iter().cloned());
    let mut perception = s(&[
        "--source",
        &camera.source(),
        "--bins",
        &map.dough.n_radii.to_string(),
    ]);
    if let Some(i) = &a.intrinsics {
        perception.extend(s(&["--intrinsics", i]));
    }
    if let Some(p) = &a.plate {
        perception.extend(s(&["--plate", &p.display().to_string()]));
    }
    // The map's plate and descriptor, as the planner has them.
    perception.extend(map_args.iter().cloned());
    let mut planner =
        crate::demo::planner_args(&lut, &a.target, a.max_actions, &a.out.join("planner"));
    planner.extend(map_args.iter().cloned());
    let children = vec![
        ChildLine {
            name: "rt_control".into(),
            program: program("rt_control")?,
            args: rt,
        },
        ChildLine {
            name: "perception".into(),
            program: program("perception")?,
            args: perception,
        },
        ChildLine {
            name: "planner".into(),
            program: program("planner")?,
            args: planner,
        },
    ];
    Ok(UpPlan {
        map: map_path
            .map(|m| m.display().to_string())
            .unwrap_or_else(|| format!("the shipped map (no {})", crate::cli::INSTALLED_MAP)),
        lut,
        checks,
        refused,
        children,
    })
}

/// The one-line refusal naming every failed check and its fix.
pub fn refusal(checks: &[Check]) -> String {
    let failed: Vec<&Check> = checks.iter().filter(|c| c.level == Level::Fail).collect();
    let what: Vec<String> = failed
        .iter()
        .map(|c| format!("{} {}", c.name, c.found))
        .collect();
    // One fix per kind of problem: five missing buses share `rodyman can-up`.
    let mut fixes: Vec<&str> = Vec::new();
    for c in &failed {
        if !fixes.contains(&c.fix.as_str()) {
            fixes.push(&c.fix);
        }
    }
    format!(
        "refusing to start on hardware: {}; fix: {} (`rodyman check-system` for the full report)",
        what.join(", "),
        fixes.join("; ")
    )
}

/// Entry point.
pub fn run(args: &[String]) -> Result<()> {
    let a: Args = crate::cli::parse("up", args)?;
    if let Some(c) = &a.send {
        let kind = command_kind(c)?;
        anyhow::ensure!(
            ipc_schema::ports::service_exists(ipc_schema::service::RT_COMMAND)?,
            "no rt_control is running (service {} does not exist)",
            ipc_schema::service::RT_COMMAND
        );
        send_command(kind)?;
        eprintln!("[up] sent {kind:?} to rt_control");
        return Ok(());
    }
    let p = plan(&a)?;
    if a.dry_run {
        crate::outln!("{}", serde_json::to_string_pretty(&p)?)?;
        return Ok(());
    }
    anyhow::ensure!(!p.refused, "{}", refusal(&p.checks));
    for c in &p.children {
        anyhow::ensure!(
            c.program.exists(),
            "{} not found next to rodyman: build or install the binaries",
            c.program.display()
        );
    }
    run_up(&a, &p)
}

/// Parses an operator command name of `--send`.
pub fn command_kind(name: &str) -> Result<ipc_schema::RtCommandKind> {
    use ipc_schema::RtCommandKind as K;
    Ok(match name {
        "track" => K::Track,
        "hold" => K::Hold,
        "enable-hold" => K::EnableHold,
        "disable" => K::Disable,
        "reset-fault" => K::ResetFault,
        other => anyhow::bail!(
            "--send takes track, hold, enable-hold, disable or reset-fault, not `{other}`"
        ),
    })
}

/// Sends an operator command to rt_control (also the demo's fault drills).
pub fn send_command(kind: ipc_schema::RtCommandKind) -> Result<()> {
    use ipc_schema::{ports, service, RtCommand, SCHEMA_VERSION};
    let node = ports::open_node("rodyman_up_operator")?;
    let publisher = ports::publisher::<RtCommand>(&node, service::RT_COMMAND)?;
    // Idempotent: sent a few times so that a freshly connected subscriber surely sees one.
    for _ in 0..3 {
        let mut s = ports::loan_default(&publisher)?;
        *s.payload_mut() = RtCommand {
            version: SCHEMA_VERSION,
            kind: kind.code(),
            timestamp_ns: ipc_schema::monotonic_ns(),
        };
        s.send().map_err(ports::IpcError::Send)?;
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}

/// Waits for Enter on stdin (false on Ctrl-C or end of input).
fn operator_confirms(sup: &mut Supervisor, monitor: &mut Monitor) -> Result<bool> {
    eprintln!(
        "[up] rt_control holds with the drives enabled; perception runs. Check the dough \
         observation and the workspace, then press Enter to allow motion (Ctrl-C to stop)."
    );
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let n = std::io::stdin().read_line(&mut line).unwrap_or(0);
        let _ = tx.send(n > 0);
    });
    loop {
        if stop_requested() {
            return Ok(false);
        }
        if let Ok(ok) = rx.try_recv() {
            return Ok(ok);
        }
        if let Some((name, st)) = sup.reap().into_iter().next() {
            anyhow::bail!("{name} exited while waiting for the operator ({st})");
        }
        if let MonitorEvent::Fault(code) = monitor.poll()? {
            anyhow::bail!("rt_control fault {code:?} while holding");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn run_up(a: &Args, p: &UpPlan) -> Result<()> {
    install_stop_handler();
    let t0 = Instant::now();
    let cleaned = ipc_schema::ports::cleanup_dead_nodes()?;
    if cleaned.removed > 0 {
        eprintln!(
            "[up] removed the iceoryx2 resources of {} dead process(es)",
            cleaned.removed
        );
    }
    eprintln!("[up] hardware map: {}; LUT: {}", p.map, p.lut.display());
    let target = crate::demo::parse_target(&a.target)?;
    let mut sup = Supervisor::new(&a.out.join("logs"))?;
    let mut monitor = Monitor::open(&target)?;
    let child = |n: &str| p.children.iter().find(|c| c.name == n).expect("planned");
    let rt = child("rt_control");
    sup.spawn(&rt.name, &rt.program, &rt.args)?;
    monitor.wait_for_holding(&mut sup, Duration::from_secs(30))?;
    let pe = child("perception");
    sup.spawn(&pe.name, &pe.program, &pe.args)?;
    if !a.allow_motion && !operator_confirms(&mut sup, &mut monitor)? {
        eprintln!("[up] no motion allowed; stopping the stack");
        sup.stop_all(Duration::from_secs(5));
        return Ok(());
    }
    send_command(ipc_schema::RtCommandKind::Track)?;
    let pl = child("planner");
    sup.spawn(&pl.name, &pl.program, &pl.args)?;
    let outcome = loop {
        if stop_requested() {
            break crate::demo::Outcome::Interrupted;
        }
        if let Some((name, st)) = sup.reap().into_iter().next() {
            monitor.finish();
            eprintln!("[up] {name} exited ({st}); stopping the stack");
            sup.stop_all(Duration::from_secs(5));
            anyhow::bail!(
                "{name} exited unexpectedly ({st}); its log: {}",
                a.out.join("logs").join(format!("{name}.log")).display()
            );
        }
        match monitor.poll()? {
            MonitorEvent::Done => break crate::demo::Outcome::Done,
            MonitorEvent::Failed => break crate::demo::Outcome::PlannerGaveUp,
            MonitorEvent::Fault(code) => break crate::demo::Outcome::Fault(code),
            MonitorEvent::Running => {}
        }
        monitor.print_progress(a.max_actions);
        std::thread::sleep(Duration::from_millis(5));
    };
    monitor.finish();
    eprintln!("[up] {outcome}; stopping the stack");
    sup.stop_all(Duration::from_secs(5));
    let summary = serde_json::json!({
        "outcome": outcome.to_string(),
        "actions": monitor.actions_done(),
        "seconds": t0.elapsed().as_secs_f64(),
        "missed_deadlines_last_window": monitor.missed_deadlines(),
        "logs": a.out.join("logs"),
    });
    crate::outln!("{}", serde_json::to_string_pretty(&summary)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(extra: &[&str]) -> Result<Args> {
        let v: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        crate::cli::parse("up", &v)
    }

    fn fake_root(can_ok: bool) -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        let w = |p: &str, s: &str| {
            let f = d.path().join(p);
            std::fs::create_dir_all(f.parent().unwrap()).unwrap();
            std::fs::write(f, s).unwrap();
        };
        w("proc/mounts", "tmpfs /dev/shm tmpfs rw,size=1g 0 0\n");
        w("dev/video0", "");
        if can_ok {
            for b in &hw_config::map::HardwareMap::default_map().buses {
                w(&format!("sys/class/net/{}/operstate", b.interface), "up\n");
                w(
                    &format!("sys/class/net/{}/tx_queue_len", b.interface),
                    "1000\n",
                );
                let mtu = if b.fd { "72\n" } else { "16\n" };
                w(&format!("sys/class/net/{}/mtu", b.interface), mtu);
            }
        }
        d
    }

    #[test]
    fn dry_run_lists_rt_control_on_socketcan_perception_on_the_camera_and_the_planner() {
        let root = fake_root(true);
        let a = args(&[
            "--hardware",
            "--dry-run",
            "--target",
            "circle:0.18",
            "--root",
            root.path().to_str().unwrap(),
        ])
        .unwrap();
        let p = plan(&a).unwrap();
        assert!(!p.refused, "{:?}", p.checks);
        let names: Vec<&str> = p.children.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["rt_control", "perception", "planner"]);
        let rt = &p.children[0].args;
        assert!(
            rt.windows(2).any(|w| w == ["--transport", "socketcan"]),
            "{rt:?}"
        );
        assert!(rt.contains(&"--hold".to_string()), "{rt:?}");
        assert_eq!(
            p.children[1].args,
            ["--source", "v4l2:/dev/video0", "--bins", "36"]
        );
        let pl = &p.children[2].args;
        assert!(
            pl.windows(2).any(|w| w == ["--target", "circle:0.18"]),
            "{pl:?}"
        );
        assert!(pl.iter().any(|x| x.ends_with("default.lut")), "{pl:?}");
        // Neither the plant nor the drive emulator.
        assert!(p
            .children
            .iter()
            .all(|c| !c.args.iter().any(|x| x == "plant" || x == "drives")));
        let json = serde_json::to_value(&p).unwrap();
        assert_eq!(json["children"][0]["name"], "rt_control");
        assert!(json["checks"].as_array().unwrap().len() >= 2);
    }

    #[test]
    fn the_installed_map_and_table_are_used_on_the_robot_unless_others_are_given() {
        let root = fake_root(true);
        let r = root.path();
        let shipped = crate::demo::default_lut_path().unwrap();
        std::fs::create_dir_all(r.join("etc/rodyman")).unwrap();
        std::fs::create_dir_all(r.join("usr/local/share/rodyman")).unwrap();
        let map = r.join("etc/rodyman/rodyman.toml");
        std::fs::write(&map, hw_config::map::DEFAULT_MAP_TOML).unwrap();
        let lut = r.join("usr/local/share/rodyman/default.lut");
        std::fs::copy(&shipped, &lut).unwrap();
        let root_arg = r.to_str().unwrap();
        let p = plan(&args(&["--hardware", "--root", root_arg]).unwrap()).unwrap();
        assert_eq!(p.map, map.display().to_string());
        assert_eq!(p.lut, lut);
        let map_arg = ["--map".to_string(), map.display().to_string()];
        for c in ["rt_control", "perception", "planner"] {
            let args = &p.children.iter().find(|x| x.name == c).unwrap().args;
            assert!(args.windows(2).any(|w| w == map_arg), "{c}: {args:?}");
        }
        let pl = &p.children[2].args;
        assert!(pl
            .windows(2)
            .any(|w| w == ["--lut".to_string(), lut.display().to_string()]));
        // Given ones win.
        let mine = r.join("mine.toml");
        std::fs::write(&mine, hw_config::map::DEFAULT_MAP_TOML).unwrap();
        let p = plan(
            &args(&[
                "--hardware",
                "--root",
                root_arg,
                "--map",
                mine.to_str().unwrap(),
                "--lut",
                shipped.to_str().unwrap(),
            ])
            .unwrap(),
        )
        .unwrap();
        assert_eq!(p.map, mine.display().to_string());
        assert_eq!(p.lut, shipped);
        // None installed: the shipped ones, said so.
        let bare = fake_root(true);
        let p =
            plan(&args(&["--hardware", "--root", bare.path().to_str().unwrap()]).unwrap()).unwrap();
        assert!(p.map.contains("shipped"), "{}", p.map);
        assert!(!p.children[0].args.contains(&"--map".to_string()));
    }

    #[test]
    fn what_a_child_would_refuse_is_refused_before_anything_starts() {
        let root = fake_root(true);
        let r = root.path();
        let corrupt = r.join("corrupt.lut");
        let mut bytes = std::fs::read(crate::demo::default_lut_path().unwrap()).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0xFF;
        std::fs::write(&corrupt, bytes).unwrap();
        let bad_plate = r.join("plate.toml");
        std::fs::write(
            &bad_plate,
            std::fs::read_to_string(
                std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("../hw_config/config/plate.toml"),
            )
            .unwrap()
            .replace("marker_size = 0.04", "marker_size = -0.04"),
        )
        .unwrap();
        let root_arg = r.to_str().unwrap().to_string();
        for (extra, says) in [
            (vec!["--lut", corrupt.to_str().unwrap()], "--lut"),
            (vec!["--lut", "/nonexistent.lut"], "/nonexistent.lut"),
            (vec!["--target", "circle:0.5"], "planner"),
            (vec!["--target", "square:0.2"], "bad --target"),
            (vec!["--intrinsics", "garbage"], "--intrinsics `garbage`"),
            (
                vec!["--plate", bad_plate.to_str().unwrap()],
                "plate.marker_size",
            ),
        ] {
            let mut v = vec!["--hardware", "--dry-run", "--root", root_arg.as_str()];
            v.extend(extra.iter().copied());
            let e = format!("{:#}", plan(&args(&v).unwrap()).unwrap_err());
            assert!(e.contains(says), "{extra:?}: {e}");
            assert!(!e.contains('\n'), "{extra:?}: {e}");
        }
    }

    #[test]
    fn missing_can_interfaces_refuse_the_start_with_the_fix() {
        let root = fake_root(false);
        let a = args(&["--hardware", "--root", root.path().to_str().unwrap()]).unwrap();
        let p = plan(&a).unwrap();
        assert!(p.refused);
        let msg = refusal(&p.checks);
        assert!(!msg.contains('\n'), "{msg}");
        assert!(
            msg.contains("CAN ") && msg.contains("rodyman can-up"),
            "{msg}"
        );
    }

    #[test]
    fn camera_specs_map_to_perception_sources_and_a_bad_one_is_one_clear_line() {
        assert_eq!(
            Camera::parse("v4l2:2").unwrap().source(),
            "v4l2:/dev/video2"
        );
        assert_eq!(
            Camera::parse("v4l2:/dev/v4l/by-id/head").unwrap().source(),
            "v4l2:/dev/v4l/by-id/head"
        );
        let f = tempfile::NamedTempFile::new().unwrap();
        let spec = format!("video:{}", f.path().display());
        assert_eq!(Camera::parse(&spec).unwrap().source(), spec);
        for bad in [
            "rtsp://cam",
            "v4l2:",
            "v4l2:abc",
            "usb0",
            "file:/nonexistent/x.png",
            "v4l2:99999999999",
        ] {
            let e = format!("{:#}", Camera::parse(bad).unwrap_err());
            assert!(e.contains("--camera") && e.contains(bad), "{bad}: {e}");
            assert!(!e.contains('\n'), "{e}");
        }
        let root = fake_root(true);
        let a = args(&[
            "--hardware",
            "--dry-run",
            "--camera",
            "rtsp://cam",
            "--root",
            root.path().to_str().unwrap(),
        ])
        .unwrap();
        let e = format!("{:#}", plan(&a).unwrap_err());
        assert!(e.starts_with("bad --camera `rtsp://cam`"), "{e}");
    }

    #[test]
    fn operator_commands_are_named_and_an_unknown_one_is_refused() {
        assert_eq!(
            command_kind("track").unwrap(),
            ipc_schema::RtCommandKind::Track
        );
        assert_eq!(
            command_kind("reset-fault").unwrap(),
            ipc_schema::RtCommandKind::ResetFault
        );
        let e = command_kind("go").unwrap_err().to_string();
        assert!(e.contains("`go`") && e.contains("track"), "{e}");
    }

    #[test]
    fn without_hardware_it_points_to_the_demo_and_a_missing_v4l2_camera_refuses() {
        let e = format!("{:#}", plan(&args(&["--dry-run"]).unwrap()).unwrap_err());
        assert!(e.contains("rodyman demo"), "{e}");
        let root = fake_root(true);
        let a = args(&[
            "--hardware",
            "--camera",
            "v4l2:7",
            "--root",
            root.path().to_str().unwrap(),
        ])
        .unwrap();
        let p = plan(&a).unwrap();
        assert!(p.refused);
        assert!(refusal(&p.checks).contains("/dev/video7"));
    }
}
