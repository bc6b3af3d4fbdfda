//! `rodyman demo`: the whole multi-process stack in simulation (DESIGN.md section 1), supervised,
//! with a live progress line and a report.

pub mod figures;
pub mod kernel_work;
pub mod monitor;
pub mod pass_detector;
pub mod plots;
pub mod report;
pub mod steal;
pub mod supervisor;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use hw_config::dough::DoughShape;
use planner::process::{DECISION_LOG_PREFIX, FINAL_DECISION_STEM};

/// The default demo target: a 200 x 140 mm ellipse along the plate's x axis, which the default
/// 300 cm^3 ball covers at a sheet of ~14 mm. The closed loop reaches it (cost <= 0.1) in two
/// actions, in `stretch` (0.063) and in the demo (0.073-0.075, two runs of 2026-12-21 with the
/// planner's sheet floor). `circle:0.16`, the default before, is reached too since the floor
/// (0.095 in six actions in the demo), in 54 s against the ellipse's 22 s.
pub const DEFAULT_TARGET: &str = "ellipse:0.20x0.14@0";

/// How a demo run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The planner reached the target.
    Done,
    /// The planner stopped short of the target: action budget spent, no action predicted to
    /// improve, or no valid observation in time (its log says which).
    PlannerGaveUp,
    /// rt_control stopped on a fault.
    Fault(ipc_schema::FaultCode),
    /// Ctrl-C.
    Interrupted,
    /// The run's time limit.
    TimedOut,
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Outcome::Done => write!(f, "target reached"),
            Outcome::PlannerGaveUp => write!(
                f,
                "planner stopped short of the target (budget spent, no improving action or no \
                 valid observation: logs/planner.log says which)"
            ),
            Outcome::Fault(c) => write!(f, "rt_control fault {c:?}"),
            Outcome::Interrupted => write!(f, "interrupted"),
            Outcome::TimedOut => write!(f, "timed out"),
        }
    }
}

/// What the end of the planner process means, from the monitor's poll right after it (`event`)
/// and the fault rt_control reports in any mode (`rt_fault`): the planner's own Done or Failed;
/// or rt_control's fault, since the planner stops by design when rt_control reports one
/// (planner/src/process.rs), usually before rt_control's controlled stop has reached Fault mode
/// (a CI run's host stall ended as "planner exited unexpectedly" instead of the Overrun that the
/// short demo's single rerun is for). `None`: the planner crashed.
pub fn planner_exit_outcome(
    event: monitor::MonitorEvent,
    rt_fault: Option<ipc_schema::FaultCode>,
) -> Option<Outcome> {
    use monitor::MonitorEvent;
    match event {
        MonitorEvent::Done => Some(Outcome::Done),
        MonitorEvent::Failed => Some(Outcome::PlannerGaveUp),
        MonitorEvent::Fault(c) => Some(Outcome::Fault(c)),
        MonitorEvent::Running => rt_fault.map(Outcome::Fault),
    }
}

/// Whether this kernel can create vcan interfaces (module present or built in).
pub fn native_vcan_available() -> bool {
    if Path::new("/sys/module/vcan").exists() {
        return true;
    }
    let release = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    let release = release.trim();
    let modules = Path::new("/lib/modules")
        .join(release)
        .join("kernel/drivers/net/can");
    // Only the running kernel's own module counts: a Debian kernel package installed for the
    // HIL VM is not the kernel we run on.
    modules.join("vcan.ko").exists() || modules.join("vcan.ko.xz").exists()
}

/// Parses a target of DESIGN.md section 9 with the planner's parser (the same the planner
/// process uses), for the report's figures.
pub fn parse_target(spec: &str) -> Result<DoughShape> {
    let map = hw_config::map::HardwareMap::default_map();
    planner::target::parse_state(spec, map.dough.n_radii, map.dough.volume, 0.0)
        .with_context(|| format!("bad --target `{spec}`"))
}

/// The shipped LUT: next to the binary when installed, else in the workspace.
pub fn default_lut_path() -> Result<PathBuf> {
    let mut candidates = vec![PathBuf::from(crate::cli::INSTALLED_LUT)];
    candidates.insert(
        0,
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../planner/data/default.lut"),
    );
    candidates
        .into_iter()
        .find(|p| p.exists())
        .context("no LUT found (planner/data/default.lut); pass --lut FILE")
}

/// The planner's arguments shared by the demo and `rodyman up`: LUT, target, action budget and
/// the directory of its decision logs.
pub fn planner_args(lut: &Path, target: &str, max_actions: u32, log_dir: &Path) -> Vec<String> {
    vec![
        "--lut".into(),
        lut.display().to_string(),
        "--target".into(),
        target.into(),
        "--max-actions".into(),
        max_actions.to_string(),
        "--log-dir".into(),
        log_dir.display().to_string(),
    ]
}

/// Removes the planner's decision logs (`decision_NN.*`, `final_decision.*`) that an earlier
/// run left in `log_dir`, returning how many: the report draws every one it finds there, and an
/// old one would pass for this run's (a run that reached its target in two actions showing a
/// longer run's fifth decision, or its `final_decision`). Only at the start of a run: within one,
/// a restarted planner adds to the logs of the one before it.
pub fn clear_planner_logs(log_dir: &Path) -> Result<usize> {
    let rd = match std::fs::read_dir(log_dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e).with_context(|| format!("reading {}", log_dir.display())),
    };
    let mut removed = 0;
    for entry in rd {
        let path = entry
            .with_context(|| format!("reading {}", log_dir.display()))?
            .path();
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        if name.starts_with(DECISION_LOG_PREFIX)
            || name.starts_with(&format!("{FINAL_DECISION_STEM}."))
        {
            std::fs::remove_file(&path)
                .with_context(|| format!("removing the earlier run's {}", path.display()))?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Command lines of the demo's children.
#[derive(Debug, Clone)]
pub struct ChildPlan {
    /// `rodyman drives ...`
    pub drives: Vec<String>,
    /// `rt_control ...`
    pub rt_control: Vec<String>,
    /// `rodyman plant ...`
    pub plant: Vec<String>,
    /// `perception ...`
    pub perception: Vec<String>,
    /// `planner ...`
    pub planner: Vec<String>,
}

impl ChildPlan {
    /// Builds the command lines from the demo's arguments.
    pub fn new(
        a: &crate::cmd::demo::Args,
        map_args: &[String],
        transport: &str,
        lut: &Path,
        out: &Path,
    ) -> Result<Self> {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<String>>();
        let with_map = |mut v: Vec<String>| {
            v.extend(map_args.iter().cloned());
            v
        };
        let mut plant = with_map(s(&[
            "plant",
            "--out",
            &out.join("plant").display().to_string(),
            "--lut",
            &lut.display().to_string(),
        ]));
        if let Some(sc) = &a.scenario {
            plant.extend(s(&["--scenario", &sc.display().to_string()]));
        }
        // The camera is silent while the plant simulates a pass: 4-12 s here with the coupled
        // solver on the one CPU the stack shares, and 24 s on a host that stole a fifth of the
        // run (a local drill run, 2026-12-21). 60 s without a valid observation is a dough
        // perception cannot describe (two pieces of comparable size: SeveralBlobs) or a plant
        // that died, and ends the run.
        let mut planner = with_map(planner_args(
            lut,
            &a.target,
            a.max_actions,
            &out.join("planner"),
        ));
        planner.extend(s(&["--timeout-s", "60"]));
        if let Some(c) = &a.planner_config {
            planner.extend(s(&["--config", &c.display().to_string()]));
        }
        Ok(ChildPlan {
            drives: with_map(s(&["drives", "--transport", transport])),
            rt_control: with_map(s(&["--transport", transport])),
            plant,
            // Perception reads the plate from its own --plate file (default: the shipped plate).
            perception: s(&["--source", "iceoryx2"]),
            planner,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::monitor::MonitorEvent;
    use super::*;
    use ipc_schema::FaultCode;

    #[test]
    fn an_earlier_runs_decision_logs_are_removed_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let logs = dir.path().join("planner");
        assert_eq!(clear_planner_logs(&logs).unwrap(), 0, "no directory yet");
        std::fs::create_dir_all(&logs).unwrap();
        for f in [
            "decision_01.json",
            "decision_01.png",
            "final_decision.json",
            "final_decision.png",
            "notes.txt",
        ] {
            std::fs::write(logs.join(f), "x").unwrap();
        }
        assert_eq!(clear_planner_logs(&logs).unwrap(), 4);
        let left: Vec<_> = std::fs::read_dir(&logs)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, ["notes.txt"]);
    }

    #[test]
    fn a_planner_that_exits_on_an_rt_control_fault_ends_the_run_in_that_fault() {
        // rt_control still in its controlled stop: the poll says Running, the state has the code.
        assert_eq!(
            planner_exit_outcome(MonitorEvent::Running, Some(FaultCode::Overrun)),
            Some(Outcome::Fault(FaultCode::Overrun))
        );
        assert_eq!(
            planner_exit_outcome(MonitorEvent::Fault(FaultCode::StaleToolPath), None),
            Some(Outcome::Fault(FaultCode::StaleToolPath))
        );
        assert_eq!(
            planner_exit_outcome(MonitorEvent::Done, None),
            Some(Outcome::Done)
        );
        assert_eq!(
            planner_exit_outcome(MonitorEvent::Failed, Some(FaultCode::Overrun)),
            Some(Outcome::PlannerGaveUp)
        );
        // No outcome and no fault: the planner crashed.
        assert_eq!(planner_exit_outcome(MonitorEvent::Running, None), None);
    }
}
