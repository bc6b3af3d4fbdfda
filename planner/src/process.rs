//! The `planner` process loop (DESIGN.md section 1; `src/bin/planner.rs` is its command line): DoughState and RobotState in, ToolPath and
//! PlanStatus out, over iceoryx2.
//!
//! Loop: wait for a valid DoughState whose camera frame is newer than the end of the last action
//! (a FRESH observation: never a frame taken while the pin was still on the dough); compare it
//! with the prediction of the action just executed (replanning monitor); plan or continue; turn
//! the next action into the chapter 9.6 pin routine and stream it to rt_control in chunks, at most
//! `--lookahead-ms` ahead of what rt_control reports as consumed; wait for the path to be consumed
//! and the pin back at the ready pose; repeat until the target is reached, the action budget is
//! spent, or the last pass did not lower the cost and missed its prediction by at least what the
//! next one promises ([`crate::monitor::overworked`]). Every decision is logged on stderr with
//! its reason.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::lut::Lut;
use crate::monitor::{ActionOutcome, Monitor, OverworkGuard, Verdict};
use crate::pinpath::{self, PinPathParams};
use crate::search::Plan;
use crate::target::parse_state;
use crate::{Planner, PlannerConfig};
use anyhow::{bail, Context};
use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use ipc_schema::ports::{self, IpcNode, Publisher, Subscriber};
use ipc_schema::{
    service, DoughState, PerceptionStatus, PlanPhase, PlanStatus, RobotState, ToolPath,
    TOOL_PATH_CHUNK,
};

/// What the process is told on its command line.
#[derive(Debug, Clone)]
pub struct ProcessOptions {
    /// LUT file.
    pub lut: PathBuf,
    /// Target: STATE.json, circle:D or ellipse:LxW@DEG.
    pub target: String,
    /// Hardware map (TOML); None: the embedded RoDyMan map.
    pub map: Option<PathBuf>,
    /// Planner settings (TOML).
    pub config: Option<PathBuf>,
    /// Most actions to execute.
    pub max_actions: usize,
    /// Beam search (else greedy).
    pub beam: bool,
    /// ToolPath look-ahead over rt_control's consumption, milliseconds.
    pub lookahead_ms: u64,
    /// Give up when no valid observation or robot state arrives for this long, seconds.
    pub timeout_s: f64,
    /// iceoryx2 node name.
    pub node_name: String,
    /// Where each executed decision's score table is written as `decision_NN.json` (Fig. 9.16;
    /// the demo report draws them), and a decision that found no action as
    /// `final_decision.json`. None: not written.
    pub log_dir: Option<PathBuf>,
}

/// One executed decision as written to the log directory.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DecisionLog {
    /// 1-based index of the action this decision chose.
    pub action_index: u32,
    /// Replans so far.
    pub replans: u32,
    /// Chosen pin height, metres.
    pub height_m: f64,
    /// Chosen direction of travel in D, degrees.
    pub angle_deg: f64,
    /// Grid cell (height, local angle) of the chosen action.
    pub cell: (usize, usize),
    /// Predicted raw cost after the action.
    pub predicted_cost: f64,
    /// The whole table of the decision.
    pub table: crate::search::ScoreTable,
}

/// The decision that found no action to take, as written to the log directory
/// (`final_decision.json`): the table that shows why the run ended where it did.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FinalDecisionLog {
    /// Actions executed before it.
    pub after_actions: u32,
    /// Replans so far.
    pub replans: u32,
    /// Why the plan was empty.
    pub reason: String,
    /// Its score table (`cost_before` is the observed cost).
    pub table: crate::search::ScoreTable,
}

/// The pin pose in D from the latest RobotState, if one is waiting.
fn measured_pin(ports: &Ports, map: &hw_config::map::HardwareMap) -> Option<pinpath::Waypoint> {
    let s = ports::receive_latest(&ports.robot).ok()??;
    let m = s.payload().pin_measured;
    let w = pinpath::waypoint_in_plate(&map.plate_in_base(), m.position, m.orientation_xyzw);
    (w.0.iter().all(|v| v.is_finite()) && w.1.is_finite()).then_some(w)
}

/// Start of the name of every executed decision's log in `--log-dir` ([`decision_log_stem`]).
pub const DECISION_LOG_PREFIX: &str = "decision_";
/// Name, without extension, of the log of the decision that found no action.
pub const FINAL_DECISION_STEM: &str = "final_decision";

/// Name, without extension, of the log of the decision that chose action `action_index`. The
/// planner writes `STEM.json`; the demo report draws `STEM.png` beside it and clears both at the
/// start of a run, so all three go by these names.
pub fn decision_log_stem(action_index: u32) -> String {
    format!("{DECISION_LOG_PREFIX}{action_index:02}")
}

/// Writes one decision log, `dir/STEM.json`.
fn write_log(dir: &std::path::Path, stem: &str, log: &impl serde::Serialize) -> anyhow::Result<()> {
    let path = dir.join(format!("{stem}.json"));
    let json = serde_json::to_string_pretty(log)?;
    std::fs::write(&path, json).with_context(|| format!("writing {}", path.display()))
}

/// How a run ended (the target reached; other endings are errors).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Actions executed.
    pub actions: u32,
    /// Replans.
    pub replans: u32,
    /// Cost of the last observation.
    pub cost: f64,
    /// IoU of the last observation.
    pub iou: f64,
}

struct Ports {
    _node: IpcNode,
    dough: Subscriber<DoughState>,
    robot: Subscriber<RobotState>,
    path: Publisher<ToolPath>,
    status: Publisher<PlanStatus>,
}

fn shape_of(m: &DoughState) -> anyhow::Result<DoughShape> {
    let n = m.n_radii as usize;
    if n > m.radii.len() {
        bail!("DoughState with n_radii {n}");
    }
    let s = DoughShape {
        center: m.center,
        theta: m.theta,
        radii: m.radii[..n].to_vec(),
        thickness: m.thickness,
    };
    s.validate().context("DoughState")?;
    Ok(s)
}

#[derive(Default)]
struct Status {
    phase: u32,
    done: u32,
    planned: u32,
    replans: u32,
    cost: f64,
    iou: f64,
    height: f64,
    angle: f64,
    predicted: f64,
}

fn publish(p: &Publisher<PlanStatus>, s: &Status) -> anyhow::Result<()> {
    let msg = PlanStatus {
        version: ipc_schema::SCHEMA_VERSION,
        phase: s.phase,
        actions_done: s.done,
        actions_planned: s.planned,
        replans: s.replans,
        reserved: 0,
        cost: s.cost,
        iou: s.iou,
        action_height: s.height,
        action_angle: s.angle,
        predicted_cost: s.predicted,
        timestamp_ns: ipc_schema::monotonic_ns(),
    };
    p.send_copy(msg)
        .map_err(|e| anyhow::anyhow!("PlanStatus send: {e:?}"))?;
    Ok(())
}

/// Waits for a valid DoughState from a frame taken after `after_ns`.
fn fresh_observation(
    ports: &Ports,
    after_ns: u64,
    timeout: Duration,
) -> anyhow::Result<DoughShape> {
    let t0 = Instant::now();
    // The last failure perception reported, for the error when no valid state comes.
    let mut last_failure: Option<(PerceptionStatus, u64)> = None;
    loop {
        while let Some(s) = ports
            .dough
            .receive()
            .map_err(|e| anyhow::anyhow!("DoughState receive: {e:?}"))?
        {
            let m = *s.payload();
            if m.version != ipc_schema::SCHEMA_VERSION {
                eprintln!("planner: ignoring DoughState of schema {}", m.version);
                continue;
            }
            match PerceptionStatus::try_from(m.status) {
                Ok(PerceptionStatus::Ok) => {}
                Ok(other) => {
                    let n = match last_failure {
                        Some((s, n)) if s == other => n + 1,
                        _ => 1,
                    };
                    // A line when the failure starts and every 50 frames after, not per frame.
                    if n == 1 || n % 50 == 0 {
                        eprintln!("planner: perception reports {other:?} ({n} frames); waiting");
                    }
                    last_failure = Some((other, n));
                    continue;
                }
                Err(e) => {
                    eprintln!("planner: ignoring DoughState: {e}");
                    continue;
                }
            }
            if m.frame_timestamp_ns <= after_ns {
                continue;
            }
            match shape_of(&m) {
                Ok(y) => {
                    if m.fragments > 0 {
                        // Said, because the dough lost that area: the cost sees only the dough.
                        eprintln!(
                            "planner: perception sees {} fragment(s) of {:.1} cm^2 beside the \
                             dough; planning on the dough alone",
                            m.fragments,
                            m.fragment_area * 1e4
                        );
                    }
                    return Ok(y);
                }
                Err(e) => eprintln!("planner: ignoring DoughState: {e:#}"),
            }
        }
        if t0.elapsed() > timeout {
            match last_failure {
                Some((s, n)) => bail!(
                    "no fresh valid DoughState within {:.0} s: perception reported {s:?} on the \
                     last {n} frames",
                    timeout.as_secs_f64()
                ),
                None => bail!(
                    "no fresh valid DoughState within {:.0} s",
                    timeout.as_secs_f64()
                ),
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Streams `path` as chunks ahead of rt_control's consumption and waits until it is consumed and
/// the pin is back at the ready pose; returns the time the action ended.
fn execute(
    ports: &Ports,
    path: &pinpath::PinPath,
    path_id: u64,
    action_index: u32,
    lookahead: u64,
    ready_in_base: [f64; 3],
    timeout: Duration,
) -> anyhow::Result<u64> {
    let len = path.points.len() as u64;
    let mut sent = 0usize;
    let mut consumed = 0u64;
    let mut last_robot = Instant::now();
    loop {
        if let Some(s) = ports::receive_latest(&ports.robot)? {
            let r = s.payload();
            last_robot = Instant::now();
            if r.fault != 0 {
                bail!(
                    "rt_control reports fault code {} (index {})",
                    r.fault,
                    r.fault_index
                );
            }
            if r.path_id == path_id {
                consumed = r.tool_path_index;
            }
            let p = r.pin_measured.position;
            let d = ((p[0] - ready_in_base[0]).powi(2)
                + (p[1] - ready_in_base[1]).powi(2)
                + (p[2] - ready_in_base[2]).powi(2))
            .sqrt();
            if consumed >= len && d < 0.01 {
                return Ok(ipc_schema::monotonic_ns());
            }
        }
        while sent < path.n_chunks() && (sent * TOOL_PATH_CHUNK) as u64 <= consumed + lookahead {
            let mut sample = ports::loan_default(&ports.path)?;
            path.fill_chunk(sent, path_id, action_index, sample.payload_mut());
            sample.send().map_err(ports::IpcError::Send)?;
            sent += 1;
        }
        if last_robot.elapsed() > timeout {
            bail!("no RobotState for {:.0} s", timeout.as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Runs the planner until the target is reached (Ok) or it gives up (Err, with the reason).
pub fn run(a: &ProcessOptions) -> anyhow::Result<Outcome> {
    let beam = a.beam;
    let map = match &a.map {
        Some(p) => HardwareMap::load(p).with_context(|| format!("hardware map {}", p.display()))?,
        None => HardwareMap::default_map(),
    };
    let mut cfg = match &a.config {
        Some(p) => PlannerConfig::load(p)?,
        None => PlannerConfig::default(),
    };
    cfg.search.max_actions = a.max_actions;
    let target =
        parse_state(&a.target, map.dough.n_radii, map.dough.volume, 0.01).context("--target")?;
    let lut = Lut::read(&a.lut)?;
    let planner = Planner::new(lut, &target, &map, cfg.clone())?;
    let params = PinPathParams::from_map(&map);
    let ready_in_base = {
        let p = map.plate_point_in_base(params.ready);
        [p.x, p.y, p.z]
    };
    let lookahead = a.lookahead_ms * 1_000_000 / (params.dt * 1e9).max(1.0) as u64;
    let timeout = Duration::from_secs_f64(a.timeout_s);
    if let Some(dir) = &a.log_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }

    let node = ports::open_node(&a.node_name)?;
    let ports = Ports {
        dough: ports::subscriber(&node, service::DOUGH_STATE)?,
        robot: ports::subscriber(&node, service::ROBOT_STATE)?,
        path: ports::publisher(&node, service::TOOL_PATH)?,
        status: ports::publisher(&node, service::PLAN_STATUS)?,
        _node: node,
    };
    let mut st = Status {
        phase: PlanPhase::WaitingObservation.code(),
        ..Default::default()
    };
    publish(&ports.status, &st)?;
    let mut monitor = Monitor::new(cfg.monitor.clone());
    let mut plan: Option<Plan> = None;
    let mut next = 0usize; // index of the next step of `plan`
    let mut after_ns = 0u64;
    let mut path_id = 0u64;
    let mut guard = OverworkGuard::new(&cfg.monitor);
    loop {
        let y = match fresh_observation(&ports, after_ns, timeout) {
            Ok(y) => y,
            Err(e) => {
                // Said, then published: a supervisor that sees `Failed` finds the reason logged.
                eprintln!("planner: {e:#}");
                st.phase = PlanPhase::Failed.code();
                publish(&ports.status, &st)?;
                return Err(e);
            }
        };
        let c = planner.cost.cost(&y);
        if st.done > 0 {
            // st still holds the cost before the action and its prediction.
            guard.executed(ActionOutcome {
                before: st.cost,
                predicted: st.predicted,
                observed: c.raw,
            });
        }
        st.cost = c.raw;
        st.iou = c.iou;
        eprintln!(
            "planner: observation after {} actions: cost {:.3}, IoU {:.3}",
            st.done, c.raw, c.iou
        );
        if c.value == 0.0 {
            st.phase = PlanPhase::Done.code();
            publish(&ports.status, &st)?;
            eprintln!(
                "planner: target reached after {} actions ({} replans)",
                st.done, st.replans
            );
            return Ok(Outcome {
                actions: st.done,
                replans: st.replans,
                cost: c.raw,
                iou: c.iou,
            });
        }
        if st.done as usize >= a.max_actions {
            // The reason is logged before the status: a supervisor may stop us on `Failed`.
            let why = format!(
                "action budget of {} spent at cost {:.3}",
                a.max_actions, c.raw
            );
            eprintln!("planner: {why}");
            st.phase = PlanPhase::Failed.code();
            publish(&ports.status, &st)?;
            bail!("{why}");
        }
        // Monitor: the observation against the prediction of the action just executed.
        let mut replan = true;
        if let Some(p) = &plan {
            if next > 0 && next < p.steps.len() {
                let d = monitor.check(st.done as usize, &p.steps[next - 1].predicted, &y);
                eprintln!(
                    "planner: decision after action {}: {:?}: {}",
                    d.after_action, d.verdict, d.reason
                );
                replan = d.verdict == Verdict::Replan;
            } else if next > 0 {
                eprintln!(
                    "planner: decision after action {}: Replan: the plan is used up",
                    st.done
                );
            }
        }
        if replan {
            st.phase = PlanPhase::Planning.code();
            publish(&ports.status, &st)?;
            if plan.is_some() {
                st.replans += 1;
            }
            let p = match planner.plan(&y, beam) {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("planner: planning from the observation: {e}");
                    st.phase = PlanPhase::Failed.code();
                    publish(&ports.status, &st)?;
                    return Err(e).context("planning from the observation");
                }
            };
            eprintln!(
                "planner: {} plan: {} actions, predicted cost {:.3} ({})",
                p.search,
                p.steps.len(),
                p.final_cost().raw,
                p.stop_reason
            );
            if p.steps.is_empty() {
                let why = format!(
                    "no action to take from cost {:.3}: {}",
                    c.raw, p.stop_reason
                );
                eprintln!("planner: {why}");
                if let (Some(dir), Some(table)) = (&a.log_dir, &p.final_table) {
                    let log = FinalDecisionLog {
                        after_actions: st.done,
                        replans: st.replans,
                        reason: p.stop_reason.clone(),
                        table: table.clone(),
                    };
                    // The run is ending with an error either way; a log that cannot be written
                    // is said, not allowed to replace the reason the run ended.
                    if let Err(e) = write_log(dir, FINAL_DECISION_STEM, &log) {
                        eprintln!("planner: {e:#}");
                    }
                }
                st.phase = PlanPhase::Failed.code();
                publish(&ports.status, &st)?;
                bail!("{why}");
            }
            plan = Some(p);
            next = 0;
        }
        let Some(p) = &plan else { bail!("no plan") };
        let step = &p.steps[next];
        if let Some(why) = guard.stop_before(step.cost.raw) {
            // The reason is logged before the status: a supervisor may stop us on `Failed`.
            eprintln!("planner: {why}");
            st.phase = PlanPhase::Failed.code();
            publish(&ports.status, &st)?;
            bail!("{why}");
        }
        next += 1;
        st.planned = st.done + (p.steps.len() - next + 1) as u32;
        st.height = step.action.height;
        st.angle = step.action.angle;
        st.predicted = step.cost.raw;
        st.phase = PlanPhase::Executing.code();
        publish(&ports.status, &st)?;
        if let Some(dir) = &a.log_dir {
            write_log(
                dir,
                &decision_log_stem(st.done + 1),
                &DecisionLog {
                    action_index: st.done + 1,
                    replans: st.replans,
                    height_m: step.action.height,
                    angle_deg: step.action.angle.to_degrees(),
                    cell: step.cell,
                    predicted_cost: step.cost.raw,
                    table: step.table.clone(),
                },
            )?;
        }
        path_id += 1;
        // From where the pin is: after a restart it may have stopped mid-action, far from the
        // ready pose, and a path starting at the ready pose would open with a jump.
        let from = measured_pin(&ports, &map);
        let path = pinpath::plan(&params, &y, step.action, from)?;
        eprintln!(
            "planner: action {}: height {:.1} mm, angle {:.1} deg, {:.2} s path",
            st.done + 1,
            step.action.height * 1e3,
            step.action.angle.to_degrees(),
            path.duration()
        );
        after_ns = execute(
            &ports,
            &path,
            path_id,
            st.done,
            lookahead,
            ready_in_base,
            timeout,
        )?;
        st.done += 1;
        st.phase = PlanPhase::WaitingObservation.code();
        publish(&ports.status, &st)?;
    }
}
