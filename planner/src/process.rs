//! The `planner` process loop (DESIGN.md section 1; `src/bin/planner.rs` is its command line): DoughState and RobotState in, ToolPath and
//! PlanStatus out, over iceoryx2.
//!
//! Loop: wait for a valid DoughState whose camera frame is newer than the end of the last action
//! (a FRESH observation: never a frame taken while the pin was still on the dough); compare it
//! with the prediction of the action just executed (replanning monitor); plan or continue; turn
//! the next action into the chapter 9.6 pin routine and stream it to rt_control in chunks, at most
//! `--lookahead-ms` ahead of what rt_control reports as consumed; wait for the path to be consumed
//! and the pin back at the ready pose, within the deadlines of [`ExecuteError`] (rt_control must
//! take the path, keep it and keep consuming it); repeat until the target is reached, the action budget is
//! spent, or the last pass did not lower the cost and missed its prediction by at least what the
//! next one promises ([`crate::monitor::overworked`]). Every decision is logged on stderr with
//! its reason.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::lut::Lut;
use crate::monitor::{on_observation, ActionOutcome, Monitor, OverworkGuard};
use crate::pinpath::{self, PinPath, PinPathParams};
use crate::search::Plan;
use crate::state::canonicalize;
use crate::target::parse_state;
use crate::{Planner, PlannerConfig};
use anyhow::{bail, Context};
use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use ipc_schema::ports::{self, IpcNode, Publisher, Subscriber};
use ipc_schema::{
    service, DoughState, PerceptionStatus, PlanPhase, PlanStatus, RobotState, RtMode, ToolPath,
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
    /// Prefix of every service name (tests and side-by-side runs; empty in production, where
    /// the services are DESIGN.md's).
    pub service_prefix: String,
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
    /// Yaw of the pin axis in D during the pass, degrees (`search::Step::pin_yaw`, chosen again
    /// on the observed dough); absent in logs written before it was recorded.
    #[serde(default)]
    pub pin_yaw_deg: f64,
    /// Why this action: the first plan's, or the monitor's verdict on the observation before it
    /// (`Continue: ...` the plan went on, `Replan: ...` a new plan was made), with its reason;
    /// empty in logs written before it was recorded.
    #[serde(default)]
    pub why: String,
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

/// Why a received DoughState is not planned on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
enum Refused {
    /// Written by a perception built against another schema: its fields may mean other things.
    #[error(
        "DoughState of schema {got} (this planner reads schema {})",
        ipc_schema::SCHEMA_VERSION
    )]
    Schema {
        /// The message's version.
        got: u32,
    },
    /// A status code no PerceptionStatus has: not known to be Ok, so not a state.
    #[error("DoughState: {0}")]
    Status(ipc_schema::UnknownCode),
    /// More radii than the message carries.
    #[error("DoughState with n_radii {n} (at most {})", ipc_schema::MAX_RADII)]
    RadiusCount {
        /// The message's n_radii.
        n: usize,
    },
    /// Not a dough state (a non-finite or negative value, too few radii).
    #[error("DoughState: {0}")]
    Shape(hw_config::dough::DoughError),
}

fn shape_of(m: &DoughState) -> Result<DoughShape, Refused> {
    let n = m.n_radii as usize;
    if n > m.radii.len() {
        return Err(Refused::RadiusCount { n });
    }
    let s = DoughShape {
        center: m.center,
        theta: m.theta,
        radii: m.radii[..n].to_vec(),
        thickness: m.thickness,
    };
    // Non-finite values are refused; a finite state in another layout is put in the canonical
    // one (longest ray first, theta in (-pi, pi]) that the search's local frame assumes: a
    // perception build or a replay that starts the rays elsewhere describes the same dough.
    s.validate().map_err(Refused::Shape)?;
    Ok(canonicalize(s))
}

/// What one received DoughState is to the wait for a fresh observation.
#[derive(Debug, Clone, PartialEq)]
enum Received {
    /// A valid state of a frame taken after the last action ended.
    Fresh(DoughShape),
    /// Perception found no valid state in the frame, and says why.
    Failure(PerceptionStatus),
    /// A valid state, but of a frame taken before the last action ended (the pin may still
    /// have been on the dough).
    Stale,
    /// Not a state to plan on; said and skipped.
    Refused(Refused),
}

/// Sorts one DoughState for [`fresh_observation`]: the checks in the order they must be made
/// (the schema first, as no other field can be trusted under another one; the status before
/// the shape, which is only meaningful when perception says Ok).
fn receive(m: &DoughState, after_ns: u64) -> Received {
    if m.version != ipc_schema::SCHEMA_VERSION {
        return Received::Refused(Refused::Schema { got: m.version });
    }
    match PerceptionStatus::try_from(m.status) {
        Ok(PerceptionStatus::Ok) => {}
        Ok(other) => return Received::Failure(other),
        Err(e) => return Received::Refused(Refused::Status(e)),
    }
    if m.frame_timestamp_ns <= after_ns {
        return Received::Stale;
    }
    match shape_of(m) {
        Ok(y) => Received::Fresh(y),
        Err(e) => Received::Refused(e),
    }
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
            match receive(&m, after_ns) {
                Received::Fresh(y) => {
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
                Received::Failure(other) => {
                    let n = match last_failure {
                        Some((s, n)) if s == other => n + 1,
                        _ => 1,
                    };
                    // A line when the failure starts and every 50 frames after, not per frame.
                    if n == 1 || n % 50 == 0 {
                        eprintln!("planner: perception reports {other:?} ({n} frames); waiting");
                    }
                    last_failure = Some((other, n));
                }
                Received::Stale => {}
                Received::Refused(e) => eprintln!("planner: ignoring {e}"),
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

/// How long rt_control may take to report a newly sent path as its own (RobotState.path_id)
/// before the action ends as [`ExecuteError::NotAcknowledged`]. It takes a chunk in the cycle
/// after it is published (1 ms); a refused first chunk (not Holding or Tracking, busy with
/// another path, a gap) is dropped and never taken later, so waiting longer cannot help.
pub const ACK_GRACE: Duration = Duration::from_secs(2);

/// Why an action ended before its path was consumed and the pin was back at the ready pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExecuteError {
    /// rt_control reports a fault.
    #[error("rt_control reports fault code {code} (index {index})")]
    Fault {
        /// Fault code of the RobotState.
        code: u32,
        /// Drive or joint index of the fault.
        index: u32,
    },
    /// No RobotState came for the timeout.
    #[error("no RobotState for {timeout_s:.0} s")]
    NoRobotState {
        /// The timeout, seconds.
        timeout_s: f64,
    },
    /// rt_control kept reporting another path after the grace period: it refused the path's
    /// first chunk.
    #[error(
        "rt_control did not take path {path_id} within {grace_s:.1} s: RobotState reports path \
         {reported} in mode {mode} (its first chunk was refused: rt_control not Holding or \
         Tracking, busy with another path, or a gap)"
    )]
    NotAcknowledged {
        /// Our path.
        path_id: u64,
        /// The path RobotState reports (0: none).
        reported: u64,
        /// rt_control's mode, by name.
        mode: String,
        /// The grace period, seconds.
        grace_s: f64,
    },
    /// rt_control took the path, then reported another one before consuming it: its ring was
    /// cleared.
    #[error(
        "rt_control dropped path {path_id} at sample {index} of {len}: RobotState reports path \
         {reported} in mode {mode} (its ring was cleared: an operator hold, a stop or a disable)"
    )]
    Dropped {
        /// Our path.
        path_id: u64,
        /// The path RobotState reports now (0: none).
        reported: u64,
        /// Samples consumed before it was dropped.
        index: u64,
        /// Samples of the path.
        len: u64,
        /// rt_control's mode, by name.
        mode: String,
    },
    /// rt_control holds the path but stopped consuming it for longer than the rest of the path
    /// takes plus the timeout.
    #[error(
        "path {path_id} stalled at sample {index} of {len} in mode {mode}: no progress for \
         {stalled_s:.1} s, more than the {remaining_s:.1} s left of it plus the {timeout_s:.0} s \
         timeout"
    )]
    Stalled {
        /// Our path.
        path_id: u64,
        /// Samples consumed.
        index: u64,
        /// Samples of the path.
        len: u64,
        /// rt_control's mode, by name.
        mode: String,
        /// Time since the last progress, seconds.
        stalled_s: f64,
        /// Duration of the samples not yet consumed, seconds.
        remaining_s: f64,
        /// The timeout, seconds.
        timeout_s: f64,
    },
    /// The path was consumed but the pin did not come back to the ready pose within the timeout.
    #[error(
        "path {path_id} consumed, but the pin is still {distance_mm:.1} mm from the ready pose \
         after {waited_s:.1} s"
    )]
    NotBackAtReady {
        /// Our path.
        path_id: u64,
        /// Distance of the measured pin from the ready pose, millimetres.
        distance_mm: f64,
        /// Time since the path was consumed, seconds.
        waited_s: f64,
    },
}

/// The time limits of one action.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Deadlines {
    /// `--timeout-s`: no RobotState, and the slack of the progress deadline.
    timeout: Duration,
    /// [`ACK_GRACE`] in the process.
    ack_grace: Duration,
}

/// The id before this run's first path. rt_control keeps a finished path's id and takes a
/// chunk of that id as a re-sent one (skipped); a restarted planner counting from 1 again would
/// see its first path "consumed" without a pass. The monotonic clock never repeats on a boot,
/// and rt_control runs on the same one, so ids of one run never meet those of an earlier run.
fn first_path_id() -> u64 {
    ipc_schema::monotonic_ns()
}

/// The ids of one run's paths: one more than the last for each action, from [`first_path_id`].
/// Strictly increasing within a run, and past every id of an earlier run as long as that run
/// took fewer actions than it ran nanoseconds (an action takes seconds).
#[derive(Debug)]
struct PathIds {
    last: u64,
}

impl PathIds {
    fn new() -> Self {
        PathIds {
            last: first_path_id(),
        }
    }

    /// The id of the next action's path.
    fn next_id(&mut self) -> u64 {
        self.last += 1;
        self.last
    }
}

/// How often `execute` says that rt_control holds the path without tracking it.
const HELD_NOTE_EVERY: Duration = Duration::from_secs(5);

/// Distance under which the pin counts as back at the ready pose, metres.
const READY_TOLERANCE: f64 = 0.01;

fn mode_name(mode: u32) -> String {
    RtMode::try_from(mode)
        .map(|m| format!("{m:?}"))
        .unwrap_or_else(|_| format!("code {mode}"))
}

/// The progress deadlines of one action. RobotState keeps coming at 1 kHz whether or not
/// rt_control took the path (a refused chunk is only dropped, and an operator hold clears the
/// ring), so "no RobotState" alone would let the planner wait for ever: the path must be
/// acknowledged within the grace period, stay rt_control's until consumed, and advance at least
/// once per (time left of it + timeout).
#[derive(Debug, Clone)]
struct Progress {
    path_id: u64,
    len: u64,
    duration_s: f64,
    deadlines: Deadlines,
    sent_at: Instant,
    sent_ns: u64,
    acknowledged: bool,
    consumed: u64,
    last_advance: Instant,
    /// rt_control holds the path, not started, in Holding.
    held: bool,
}

impl Progress {
    /// The deadlines of path `path_id` (`len` samples over `duration_s`) whose first chunk goes
    /// out at `now` (`now_ns` on the monotonic clock RobotState is stamped with).
    fn new(
        path_id: u64,
        len: u64,
        duration_s: f64,
        deadlines: Deadlines,
        now: Instant,
        now_ns: u64,
    ) -> Self {
        Progress {
            path_id,
            len,
            duration_s,
            deadlines,
            sent_at: now,
            sent_ns: now_ns,
            acknowledged: false,
            consumed: 0,
            last_advance: now,
            held: false,
        }
    }

    /// Whether rt_control holds the path without starting it (waiting for `track`).
    fn held(&self) -> bool {
        self.held
    }

    /// Samples of the path rt_control reports consumed.
    fn consumed(&self) -> u64 {
        self.consumed
    }

    /// Takes a RobotState received at `now`, whose pin is `distance` metres from the ready pose;
    /// an error when a deadline has passed.
    fn observe(&mut self, now: Instant, r: &RobotState, distance: f64) -> Result<(), ExecuteError> {
        if r.path_id != self.path_id {
            if self.acknowledged {
                // Only the planner sends paths, and rt_control keeps a finished one's id: another
                // id after ours means rt_control cleared its ring.
                return Err(ExecuteError::Dropped {
                    path_id: self.path_id,
                    reported: r.path_id,
                    index: self.consumed,
                    len: self.len,
                    mode: mode_name(r.mode),
                });
            }
            let grace = self.deadlines.ack_grace;
            let waited = now.saturating_duration_since(self.sent_at);
            // Judged on rt_control's own clock: a RobotState stamped `grace` after the chunk went
            // out comes from a cycle that had that long to take it, so a planner that was itself
            // descheduled does not blame rt_control for a state read late. A RobotState on
            // another clock still gets the grace plus the timeout.
            let grace_ns = u64::try_from(grace.as_nanos()).unwrap_or(u64::MAX);
            let rt_late = r.timestamp_ns >= self.sent_ns.saturating_add(grace_ns);
            if (rt_late && waited > grace) || waited > grace.saturating_add(self.deadlines.timeout)
            {
                return Err(ExecuteError::NotAcknowledged {
                    path_id: self.path_id,
                    reported: r.path_id,
                    mode: mode_name(r.mode),
                    grace_s: grace.as_secs_f64(),
                });
            }
            return Ok(());
        }
        if !self.acknowledged {
            self.acknowledged = true;
            self.last_advance = now;
        }
        if self.consumed == 0 && r.tool_path_index == 0 && r.mode == RtMode::Holding.code() {
            // rt_control took the path and holds it until it may track: started with `--hold`
            // or told `hold`, it waits for `rodyman up --send track` (ROBOT.md: nothing moves
            // until an operator says so). That is the operator's wait, not a stall; `execute`
            // says what it waits for.
            self.last_advance = now;
            self.held = true;
            return Ok(());
        }
        self.held = false;
        if r.tool_path_index > self.consumed {
            self.consumed = r.tool_path_index;
            self.last_advance = now;
        }
        let stalled = now.saturating_duration_since(self.last_advance);
        let left = self.len.saturating_sub(self.consumed) as f64 / self.len.max(1) as f64;
        let remaining =
            Duration::try_from_secs_f64(self.duration_s * left).unwrap_or(Duration::MAX);
        if stalled <= remaining.saturating_add(self.deadlines.timeout) {
            return Ok(());
        }
        Err(if self.consumed >= self.len {
            ExecuteError::NotBackAtReady {
                path_id: self.path_id,
                distance_mm: distance * 1e3,
                waited_s: stalled.as_secs_f64(),
            }
        } else {
            ExecuteError::Stalled {
                path_id: self.path_id,
                index: self.consumed,
                len: self.len,
                mode: mode_name(r.mode),
                stalled_s: stalled.as_secs_f64(),
                remaining_s: remaining.as_secs_f64(),
                timeout_s: self.deadlines.timeout.as_secs_f64(),
            }
        })
    }
}

/// What [`execute`] needs of rt_control: its newest RobotState and a way to send it a chunk. The
/// process goes through the iceoryx2 ports; the tests through a fake rt_control that refuses,
/// drops or stalls paths.
trait RtLink {
    /// The newest RobotState, if one came since the last call.
    fn robot(&mut self) -> anyhow::Result<Option<RobotState>>;
    /// Sends chunk `chunk` of `path`.
    fn send_chunk(
        &mut self,
        path: &PinPath,
        chunk: usize,
        path_id: u64,
        action_index: u32,
    ) -> anyhow::Result<()>;
}

impl RtLink for Ports {
    fn robot(&mut self) -> anyhow::Result<Option<RobotState>> {
        Ok(ports::receive_latest(&self.robot)?.map(|s| *s.payload()))
    }

    fn send_chunk(
        &mut self,
        path: &PinPath,
        chunk: usize,
        path_id: u64,
        action_index: u32,
    ) -> anyhow::Result<()> {
        let mut sample = ports::loan_default(&self.path)?;
        path.fill_chunk(chunk, path_id, action_index, sample.payload_mut());
        sample.send().map_err(ports::IpcError::Send)?;
        Ok(())
    }
}

/// Streams `path` as chunks ahead of rt_control's consumption and waits until it is consumed and
/// the pin is back at the ready pose; returns the time the action ended. Errors other than the
/// link's are [`ExecuteError`]s.
fn execute(
    link: &mut impl RtLink,
    path: &PinPath,
    path_id: u64,
    action_index: u32,
    lookahead: u64,
    ready_in_base: [f64; 3],
    deadlines: Deadlines,
) -> anyhow::Result<u64> {
    let len = path.points.len() as u64;
    let mut sent = 0usize;
    let mut progress = Progress::new(
        path_id,
        len,
        path.duration(),
        deadlines,
        Instant::now(),
        ipc_schema::monotonic_ns(),
    );
    let mut last_robot = Instant::now();
    // The first note after a few seconds: a path normally starts within milliseconds.
    let mut last_held_note = Instant::now();
    loop {
        if let Some(r) = link.robot()? {
            last_robot = Instant::now();
            if r.fault != 0 {
                return Err(ExecuteError::Fault {
                    code: r.fault,
                    index: r.fault_index,
                }
                .into());
            }
            let p = r.pin_measured.position;
            let d = ((p[0] - ready_in_base[0]).powi(2)
                + (p[1] - ready_in_base[1]).powi(2)
                + (p[2] - ready_in_base[2]).powi(2))
            .sqrt();
            progress.observe(last_robot, &r, d)?;
            if progress.held() && last_held_note.elapsed() >= HELD_NOTE_EVERY {
                eprintln!(
                    "planner: rt_control holds path {path_id} without tracking it (started with \
                     --hold, or told to hold): `rodyman up --send track` starts it"
                );
                last_held_note = Instant::now();
            }
            if progress.consumed() >= len && d < READY_TOLERANCE {
                return Ok(ipc_schema::monotonic_ns());
            }
        }
        while sent < path.n_chunks()
            && (sent * TOOL_PATH_CHUNK) as u64 <= progress.consumed() + lookahead
        {
            link.send_chunk(path, sent, path_id, action_index)?;
            sent += 1;
        }
        if last_robot.elapsed() > deadlines.timeout {
            return Err(ExecuteError::NoRobotState {
                timeout_s: deadlines.timeout.as_secs_f64(),
            }
            .into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Why the process options were refused, before anything is opened.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptionsError {
    /// `--timeout-s` is not a usable duration.
    #[error("--timeout-s must be a finite number of seconds > 0 (and below 1.8e19), got {got}")]
    Timeout {
        /// The value given.
        got: f64,
    },
}

/// `--timeout-s` as a duration: finite, positive and representable (a zero timeout would give
/// up before the first message could come).
pub fn timeout_from_secs(timeout_s: f64) -> Result<Duration, OptionsError> {
    match Duration::try_from_secs_f64(timeout_s) {
        Ok(d) if timeout_s > 0.0 && !d.is_zero() => Ok(d),
        _ => Err(OptionsError::Timeout { got: timeout_s }),
    }
}

/// The hardware map and the planner that [`run`] plans with under `a` (its map, settings with
/// `a.max_actions`, target and LUT), without opening a port.
pub fn planner_for(a: &ProcessOptions) -> anyhow::Result<(HardwareMap, Planner)> {
    let map = HardwareMap::load_validated(a.map.as_deref()).context("hardware map")?;
    let mut cfg = match &a.config {
        Some(p) => PlannerConfig::load(p)?,
        None => PlannerConfig::default(),
    };
    cfg.search.max_actions = a.max_actions;
    let target =
        parse_state(&a.target, map.dough.n_radii, map.dough.volume, 0.01).context("--target")?;
    let lut = Lut::read(&a.lut)?;
    let planner = Planner::new(lut, &target, &map, cfg)?;
    Ok((map, planner))
}

/// Runs the planner until the target is reached (Ok) or it gives up (Err, with the reason).
pub fn run(a: &ProcessOptions) -> anyhow::Result<Outcome> {
    // Checked first: a bad value is refused before the LUT is read or a port opened.
    let timeout = timeout_from_secs(a.timeout_s)?;
    let beam = a.beam;
    let (map, planner) = planner_for(a)?;
    let cfg = planner.config.clone();
    let params = PinPathParams::from_map(&map);
    let ready_in_base = {
        let p = map.plate_point_in_base(params.ready);
        [p.x, p.y, p.z]
    };
    let lookahead = a.lookahead_ms * 1_000_000 / (params.dt * 1e9).max(1.0) as u64;
    let deadlines = Deadlines {
        timeout,
        ack_grace: ACK_GRACE,
    };
    if let Some(dir) = &a.log_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }

    let node = ports::open_node(&a.node_name)?;
    let name = |service: &str| format!("{}{service}", a.service_prefix);
    let mut ports = Ports {
        dough: ports::subscriber(&node, &name(service::DOUGH_STATE))?,
        robot: ports::subscriber(&node, &name(service::ROBOT_STATE))?,
        path: ports::publisher(&node, &name(service::TOOL_PATH))?,
        status: ports::publisher(&node, &name(service::PLAN_STATUS))?,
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
    let mut path_ids = PathIds::new();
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
        let next_step = on_observation(
            &mut monitor,
            &planner.bounds,
            plan.as_ref(),
            next,
            st.done as usize,
            &y,
        );
        let why = next_step.why();
        let yaw_on_observation = next_step.continue_yaw();
        let replan = yaw_on_observation.is_none();
        if plan.is_some() {
            eprintln!("planner: decision after action {}: {why}", st.done);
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
        // A continued plan's next step had the pin's sense chosen again on this observation
        // above; a fresh plan's first step chose it on this observation.
        let yaw = yaw_on_observation.unwrap_or(step.pin_yaw);
        if let Some(dir) = &a.log_dir {
            write_log(
                dir,
                &decision_log_stem(st.done + 1),
                &DecisionLog {
                    action_index: st.done + 1,
                    replans: st.replans,
                    height_m: step.action.height,
                    angle_deg: step.action.angle.to_degrees(),
                    pin_yaw_deg: yaw.to_degrees(),
                    why,
                    cell: step.cell,
                    predicted_cost: step.cost.raw,
                    table: step.table.clone(),
                },
            )?;
        }
        let path_id = path_ids.next_id();
        // From where the pin is: after a restart it may have stopped mid-action, far from the
        // ready pose, and a path starting at the ready pose would open with a jump.
        let from = measured_pin(&ports, &map);
        let path = match pinpath::plan(&params, &y, step.action, yaw, from) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("planner: action {}: {e}", st.done + 1);
                st.phase = PlanPhase::Failed.code();
                publish(&ports.status, &st)?;
                return Err(e).context(format!("the path of action {}", st.done + 1));
            }
        };
        eprintln!(
            "planner: action {}: height {:.1} mm, angle {:.1} deg, pin axis at {:.1} deg, {:.2} s path",
            st.done + 1,
            step.action.height * 1e3,
            step.action.angle.to_degrees(),
            yaw.to_degrees(),
            path.duration()
        );
        after_ns = match execute(
            &mut ports,
            &path,
            path_id,
            st.done,
            lookahead,
            ready_in_base,
            deadlines,
        ) {
            Ok(t) => t,
            Err(e) => {
                // Said, then published, as every other ending: a supervisor that sees `Failed`
                // finds the reason logged.
                eprintln!("planner: action {}: {e:#}", st.done + 1);
                st.phase = PlanPhase::Failed.code();
                publish(&ports.status, &st)?;
                return Err(e.context(format!("executing action {}", st.done + 1)));
            }
        };
        st.done += 1;
        st.phase = PlanPhase::WaitingObservation.code();
        publish(&ports.status, &st)?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::Action;
    use hw_config::dough::DoughShape;
    use std::sync::mpsc;

    fn robot_state(path_id: u64, index: u64, pin: [f64; 3]) -> RobotState {
        RobotState::still_at(RtMode::Holding, pin, path_id, index)
    }

    /// What the fake rt_control does with the paths it is sent.
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Behaviour {
        /// Takes every chunk and consumes 10 samples per RobotState; the pin ends at the ready
        /// pose.
        Consume,
        /// Refuses every chunk (NotReady, Busy): RobotState goes on reporting no path.
        Refuse,
        /// Consumes up to this sample, then an operator hold clears the ring.
        HoldAt(u64),
        /// Consumes up to this sample and no further (tracking not allowed).
        StallAt(u64),
        /// Consumes the path, but the pin stays away from the ready pose.
        StrayPin,
        /// Publishes no RobotState at all.
        Silent,
        /// Consumes up to this sample, then reports a drive fault (FaultCode::DriveFault on
        /// drive 2) in every RobotState.
        FaultAt(u64),
    }

    /// The fault [`Behaviour::FaultAt`] reports: drive 2's statusword.
    const FAULT: (u32, u32) = (ipc_schema::FaultCode::DriveFault as u32, 2);

    /// rt_control as the planner sees it: a ring that takes contiguous chunks and a RobotState
    /// per call.
    struct FakeRt {
        behaviour: Behaviour,
        ready: [f64; 3],
        path_id: u64,
        len: u64,
        received: u64,
        index: u64,
        cleared: bool,
        chunks_sent: usize,
        /// RobotStates published after the ring was cleared ([`Behaviour::HoldAt`]).
        states_after_clear: usize,
        /// RobotStates published with a fault ([`Behaviour::FaultAt`]).
        states_with_fault: usize,
        /// When the first chunk came, and the stamps of the RobotStates published after it.
        first_chunk_ns: Option<u64>,
        stamps_after_first_chunk: Vec<u64>,
    }

    impl FakeRt {
        fn new(behaviour: Behaviour, ready: [f64; 3]) -> Self {
            FakeRt {
                behaviour,
                ready,
                path_id: 0,
                len: 0,
                received: 0,
                index: 0,
                cleared: false,
                chunks_sent: 0,
                states_after_clear: 0,
                states_with_fault: 0,
                first_chunk_ns: None,
                stamps_after_first_chunk: Vec::new(),
            }
        }
    }

    impl RtLink for FakeRt {
        fn robot(&mut self) -> anyhow::Result<Option<RobotState>> {
            let limit = match self.behaviour {
                Behaviour::Silent => return Ok(None),
                Behaviour::HoldAt(k) | Behaviour::StallAt(k) | Behaviour::FaultAt(k) => k,
                _ => u64::MAX,
            };
            if let Behaviour::HoldAt(k) = self.behaviour {
                if self.path_id != 0 && self.index >= k {
                    // What rt_control's Hold does while tracking, after a state at sample k:
                    // clear the ring.
                    self.path_id = 0;
                    self.index = 0;
                    self.received = 0;
                    self.cleared = true;
                }
            }
            if self.path_id != 0 {
                self.index = (self.index + 10).min(self.received).min(limit);
            }
            let done = self.path_id != 0 && self.index == self.len;
            let pin = if done && self.behaviour != Behaviour::StrayPin {
                self.ready
            } else {
                [9.0; 3]
            };
            let mut r = robot_state(self.path_id, self.index, pin);
            if matches!(self.behaviour, Behaviour::FaultAt(k) if self.index >= k) {
                // What rt_control reports from a drive's fault: Fault mode, the code and the
                // drive, and the ring left where it stopped.
                r.mode = RtMode::Fault.code();
                (r.fault, r.fault_index) = FAULT;
                self.states_with_fault += 1;
            }
            if self.cleared {
                self.states_after_clear += 1;
            }
            if self.first_chunk_ns.is_some() {
                self.stamps_after_first_chunk.push(r.timestamp_ns);
            }
            Ok(Some(r))
        }

        fn send_chunk(
            &mut self,
            path: &PinPath,
            chunk: usize,
            path_id: u64,
            _action_index: u32,
        ) -> anyhow::Result<()> {
            self.chunks_sent += 1;
            self.first_chunk_ns
                .get_or_insert_with(ipc_schema::monotonic_ns);
            let first = (chunk * TOOL_PATH_CHUNK) as u64;
            let len = path.points.len() as u64;
            // Refused chunks are dropped without a word, as rt_control does: a refused
            // controller, or a chunk after a cleared ring (a gap: it does not start at 0).
            if self.behaviour == Behaviour::Refuse || self.cleared || first != self.received {
                return Ok(());
            }
            self.path_id = path_id;
            self.len = len;
            self.received = (first + TOOL_PATH_CHUNK as u64).min(len);
            Ok(())
        }
    }

    /// A short real path (0.6 s at 1 kHz: three chunks) and the ready pose in the base frame.
    fn short_path() -> (PinPath, [f64; 3]) {
        let map = HardwareMap::default_map();
        let params = PinPathParams::from_map(&map);
        let ball = DoughShape::ball(map.dough.volume, map.dough.n_radii);
        let action = Action {
            height: 0.012,
            angle: 0.0,
        };
        let mut path = pinpath::plan(
            &params,
            &ball,
            action,
            pinpath::axis_yaw(action.angle),
            None,
        )
        .unwrap();
        path.points.truncate(600);
        let p = map.plate_point_in_base(params.ready);
        (path, [p.x, p.y, p.z])
    }

    const TEST_DEADLINES: Deadlines = Deadlines {
        timeout: Duration::from_millis(200),
        ack_grace: Duration::from_millis(50),
    };

    /// Runs `execute` against a fake rt_control on a thread and returns what it returned and
    /// how long it took; a regression that waits for ever fails here instead of hanging.
    fn run_against(behaviour: Behaviour) -> (Result<u64, ExecuteError>, Duration, FakeRt) {
        let (path, ready) = short_path();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut rt = FakeRt::new(behaviour, ready);
            let t0 = Instant::now();
            let r = execute(&mut rt, &path, 7, 0, 250, ready, TEST_DEADLINES);
            let r = r.map_err(|e| {
                e.downcast::<ExecuteError>()
                    .expect("every failure of a fake link is an ExecuteError")
            });
            let _ = tx.send((r, t0.elapsed(), rt));
        });
        rx.recv_timeout(Duration::from_secs(20))
            .unwrap_or_else(|_| panic!("execute against {behaviour:?} did not return in 20 s"))
    }

    #[test]
    fn a_path_that_is_consumed_and_ends_at_the_ready_pose_ends_the_action() {
        let (r, _, rt) = run_against(Behaviour::Consume);
        assert!(r.is_ok(), "{r:?}");
        assert_eq!(rt.index, 600);
        assert_eq!(rt.chunks_sent, 3);
    }

    #[test]
    fn a_path_whose_first_chunk_is_refused_ends_the_action_after_the_grace_period() {
        let (r, took, rt) = run_against(Behaviour::Refuse);
        let e = r.unwrap_err();
        assert!(
            matches!(
                &e,
                ExecuteError::NotAcknowledged {
                    path_id: 7,
                    reported: 0,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("mode Holding"), "{e}");
        // After the grace, and on the first RobotState from a cycle that had the grace to take
        // the chunk (stamped that long after it went out): not after the grace plus the
        // timeout, the fallback for a RobotState on another clock, which would be about 200
        // more of them.
        assert!(took >= TEST_DEADLINES.ack_grace, "{took:?}");
        let grace_ns = TEST_DEADLINES.ack_grace.as_nanos() as u64;
        let first = rt.first_chunk_ns.unwrap();
        let late = rt
            .stamps_after_first_chunk
            .iter()
            .filter(|&&t| t >= first + grace_ns)
            .count();
        assert!(late <= 1, "{late} RobotStates after the grace");
        assert!(rt.chunks_sent >= 1);
    }

    #[test]
    fn a_path_cleared_by_an_operator_hold_ends_the_action_at_once() {
        let (r, _, rt) = run_against(Behaviour::HoldAt(300));
        let e = r.unwrap_err();
        assert!(
            matches!(
                &e,
                ExecuteError::Dropped {
                    path_id: 7,
                    reported: 0,
                    index: 300,
                    len: 600,
                    ..
                }
            ),
            "{e}"
        );
        // At once: on the first RobotState that no longer reports the path.
        assert!(rt.cleared);
        assert_eq!(rt.states_after_clear, 1);
    }

    #[test]
    fn a_path_that_stops_advancing_ends_the_action_after_its_remaining_time_and_the_timeout() {
        let (r, took, _) = run_against(Behaviour::StallAt(300));
        let e = r.unwrap_err();
        let ExecuteError::Stalled {
            index,
            len,
            remaining_s,
            stalled_s,
            ..
        } = e
        else {
            panic!("{e}");
        };
        assert_eq!((index, len), (300, 600));
        // Half of the 0.6 s path is left: 0.3 s, plus the 0.2 s timeout, and it waited that
        // long since the last progress, not only since the start.
        assert!((remaining_s - 0.3).abs() < 0.01, "{remaining_s}");
        assert!(
            stalled_s > remaining_s + TEST_DEADLINES.timeout.as_secs_f64(),
            "{stalled_s}"
        );
        assert!(took >= Duration::from_millis(500), "{took:?}");
    }

    #[test]
    fn a_fault_reported_during_the_action_ends_it_with_the_code_and_the_drive() {
        let (r, _, rt) = run_against(Behaviour::FaultAt(300));
        let e = r.unwrap_err();
        assert_eq!(
            e,
            ExecuteError::Fault {
                code: FAULT.0,
                index: FAULT.1
            }
        );
        assert_eq!(
            e.to_string(),
            format!("rt_control reports fault code {} (index 2)", FAULT.0)
        );
        // On the first faulted RobotState, halfway through the path: not after a deadline.
        assert_eq!(rt.states_with_fault, 1);
        assert_eq!(rt.index, 300);
    }

    #[test]
    fn a_consumed_path_with_the_pin_away_from_the_ready_pose_ends_the_action_after_the_timeout() {
        let (r, took, _) = run_against(Behaviour::StrayPin);
        let e = r.unwrap_err();
        assert!(
            matches!(&e, ExecuteError::NotBackAtReady { path_id: 7, .. }),
            "{e}"
        );
        assert!(took >= TEST_DEADLINES.timeout, "{took:?}");
    }

    #[test]
    fn no_robot_state_at_all_is_still_the_timeout() {
        let (r, took, _) = run_against(Behaviour::Silent);
        assert!(matches!(r, Err(ExecuteError::NoRobotState { .. })), "{r:?}");
        assert!(took >= TEST_DEADLINES.timeout, "{took:?}");
    }

    #[test]
    fn the_grace_period_is_judged_on_rt_controls_clock_with_a_fallback() {
        let deadlines = Deadlines {
            timeout: Duration::from_secs(10),
            ack_grace: Duration::from_secs(2),
        };
        let t0 = Instant::now();
        let sent_ns = 1_000_000_000;
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let stamped = |ns: u64| RobotState {
            timestamp_ns: ns,
            ..robot_state(0, 0, [0.0; 3])
        };
        let mut p = Progress::new(3, 1000, 1.0, deadlines, t0, sent_ns);
        // Read 3 s late (the planner descheduled), but from a cycle 1 ms after the chunk went
        // out: rt_control had no time to take it yet.
        assert!(p
            .observe(at(3.0), &stamped(sent_ns + 1_000_000), 1.0)
            .is_ok());
        // From a cycle 2.1 s after: it had.
        let e = p
            .observe(at(3.0), &stamped(sent_ns + 2_100_000_000), 1.0)
            .unwrap_err();
        assert!(
            matches!(e, ExecuteError::NotAcknowledged { path_id: 3, .. }),
            "{e}"
        );
        // Stamps on another clock (0 here) never look late: the grace plus the timeout then.
        let mut p = Progress::new(3, 1000, 1.0, deadlines, t0, sent_ns);
        assert!(p.observe(at(11.9), &stamped(0), 1.0).is_ok());
        assert!(p.observe(at(12.1), &stamped(0), 1.0).is_err());
    }

    #[test]
    fn progress_resets_the_stall_clock_and_an_acknowledged_path_may_wait_its_time() {
        let deadlines = Deadlines {
            timeout: Duration::from_secs(1),
            ack_grace: Duration::from_secs(2),
        };
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let mut p = Progress::new(3, 1000, 4.0, deadlines, t0, 0);
        let r = |index: u64| robot_state(3, index, [0.0; 3]);
        // Acknowledged at 0.5 s, no sample consumed (waiting for the arms to be still): the
        // whole 4 s path plus the 1 s timeout are allowed from there.
        assert!(p.observe(at(0.5), &r(0), 1.0).is_ok());
        assert!(p.observe(at(5.4), &r(0), 1.0).is_ok());
        // Progress at 5.4 s to sample 750: a quarter left, 1 s + 1 s from there.
        assert!(p.observe(at(5.4), &r(750), 1.0).is_ok());
        assert!(p.observe(at(7.3), &r(750), 1.0).is_ok());
        let e = p.observe(at(7.5), &r(750), 1.0).unwrap_err();
        assert!(matches!(e, ExecuteError::Stalled { index: 750, .. }), "{e}");
    }

    #[test]
    fn a_path_held_before_its_start_waits_for_the_operator_and_only_tracking_can_stall() {
        let deadlines = Deadlines {
            timeout: Duration::from_secs(1),
            ack_grace: Duration::from_secs(2),
        };
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let in_mode = |mode: RtMode, index: u64| RobotState {
            mode: mode.code(),
            ..robot_state(3, index, [0.0; 3])
        };
        // `--hold`: rt_control took the path and waits for `track`, for as long as it takes.
        let mut p = Progress::new(3, 1000, 4.0, deadlines, t0, 0);
        for s in [0.5, 60.0, 3600.0] {
            assert!(p.observe(at(s), &in_mode(RtMode::Holding, 0), 1.0).is_ok());
            assert!(p.held());
        }
        // Tracking starts: the stall clock runs from the last held state.
        assert!(p
            .observe(at(3604.9), &in_mode(RtMode::Tracking, 0), 1.0)
            .is_ok());
        assert!(!p.held());
        let e = p
            .observe(at(3605.1), &in_mode(RtMode::Tracking, 0), 1.0)
            .unwrap_err();
        assert!(matches!(e, ExecuteError::Stalled { index: 0, .. }), "{e}");
        // Tracking from the start and stuck at sample 0 stalls after the path plus the timeout.
        let mut p = Progress::new(3, 1000, 4.0, deadlines, t0, 0);
        assert!(p
            .observe(at(0.5), &in_mode(RtMode::Tracking, 0), 1.0)
            .is_ok());
        assert!(p
            .observe(at(5.6), &in_mode(RtMode::Tracking, 0), 1.0)
            .is_err());
    }

    #[test]
    fn path_ids_strictly_increase_over_the_actions_of_a_run_and_over_a_restart() {
        // The ids `run` gives three actions, then those of a restarted planner's two.
        let mut earlier = PathIds::new();
        let first: Vec<u64> = (0..3).map(|_| earlier.next_id()).collect();
        // A restart comes after the earlier run's last action, and actions take seconds; here
        // the three took nanoseconds, so the restart waits for the clock to pass their ids.
        let last = first[2];
        while ipc_schema::monotonic_ns() <= last {
            std::hint::spin_loop();
        }
        let mut later = PathIds::new();
        let second: Vec<u64> = (0..2).map(|_| later.next_id()).collect();
        let all: Vec<u64> = first.iter().chain(&second).copied().collect();
        assert!(all.windows(2).all(|w| w[0] < w[1]), "{all:?}");
        assert!(all[0] > 0, "0 is rt_control's \"no path\"");
    }

    #[test]
    fn a_timeout_that_is_not_a_positive_finite_duration_is_refused_by_name() {
        assert_eq!(timeout_from_secs(60.0), Ok(Duration::from_secs(60)));
        for bad in [f64::NAN, f64::INFINITY, -1.0, 0.0, 1e-12, 1e300] {
            let e = timeout_from_secs(bad).unwrap_err();
            let OptionsError::Timeout { got } = e.clone();
            assert_eq!(got.to_bits(), bad.to_bits());
            assert!(e.to_string().starts_with("--timeout-s must be"), "{e}");
        }
    }

    fn dough_state(y: &DoughShape) -> DoughState {
        DoughState::seen(
            ipc_schema::SeenShape {
                center: y.center,
                theta: y.theta,
                radii: &y.radii,
                thickness: y.thickness,
                area: y.area(),
            },
            1,
            1,
        )
    }

    #[test]
    fn a_dough_state_in_another_ray_layout_is_received_in_the_canonical_one() {
        use std::f64::consts::PI;
        // An ellipse made lopsided, so that only one ray is the longest.
        let mut canonical = DoughShape::ellipse([0.01, -0.02], 0.11, 0.07, 0.4, 36, 0.012);
        canonical.radii[0] *= 1.05;
        canonical.radii[7] *= 0.8;
        let step = 2.0 * PI / 36.0;
        // The same boundary from ray 5 on, with theta two turns out of (-pi, pi].
        let mut rotated = canonical.clone();
        rotated.radii.rotate_right(5);
        rotated.theta += 5.0 * step + 4.0 * PI;
        let got = shape_of(&dough_state(&rotated)).unwrap();
        assert_eq!(got.radii, canonical.radii);
        assert!(
            (got.theta - canonical.theta).abs() < 1e-9,
            "theta {} vs {}",
            got.theta,
            canonical.theta
        );
        assert_eq!(got.center, canonical.center);
        // Non-finite values are refused, not canonicalised.
        let mut bad = dough_state(&canonical);
        bad.radii[3] = f64::NAN;
        let e = format!("{:#}", shape_of(&bad).unwrap_err());
        assert!(e.contains("DoughState") && e.contains("radii"), "{e}");
    }

    #[test]
    fn a_dough_state_of_another_schema_or_with_an_unknown_status_is_never_planned_on() {
        let y = DoughShape::ellipse([0.0, 0.0], 0.1, 0.07, 0.3, 36, 0.012);
        let good = DoughState {
            frame_timestamp_ns: 10,
            ..dough_state(&y)
        };
        // The same message as it should be: a fresh state, as canonicalised.
        assert_eq!(receive(&good, 5), Received::Fresh(shape_of(&good).unwrap()));
        // Another schema's fields may mean other things: refused by its version, whatever
        // else the message says.
        let other = DoughState {
            version: ipc_schema::SCHEMA_VERSION + 1,
            ..good
        };
        let r = receive(&other, 5);
        assert_eq!(
            r,
            Received::Refused(Refused::Schema {
                got: ipc_schema::SCHEMA_VERSION + 1
            })
        );
        let Received::Refused(e) = r else {
            unreachable!()
        };
        assert_eq!(
            e.to_string(),
            format!(
                "DoughState of schema {} (this planner reads schema {})",
                ipc_schema::SCHEMA_VERSION + 1,
                ipc_schema::SCHEMA_VERSION
            )
        );
        // A status no PerceptionStatus has is not Ok, and not a failure perception reported.
        let unknown = DoughState { status: 99, ..good };
        let r = receive(&unknown, 5);
        let Received::Refused(e @ Refused::Status(_)) = &r else {
            panic!("{r:?}");
        };
        assert_eq!(
            e.to_string(),
            "DoughState: unknown PerceptionStatus code 99"
        );
        // The known cases around them: a reported failure, an old frame.
        let failed = DoughState {
            status: PerceptionStatus::NoDough.code(),
            ..good
        };
        assert_eq!(
            receive(&failed, 5),
            Received::Failure(PerceptionStatus::NoDough)
        );
        assert_eq!(receive(&good, 10), Received::Stale);
    }
}
