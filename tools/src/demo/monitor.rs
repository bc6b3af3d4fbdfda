//! The demo's observer: subscribes to what every process publishes (PlanStatus, RobotState,
//! RtStats, FaultReport, DoughState), keeps the history the report plots, prints the live
//! progress line, and checks the behaviour the fault drills expect.
//!
//! It only reads; it never commands the robot. RobotState arrives at 1 kHz latest-wins: the
//! monitor keeps one sample every [`ROBOT_SAMPLE_PERIOD_NS`], enough for the plots, while loop
//! timing comes from rt_control's own RtStats windows (measured inside the loop).

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use hw_config::dough::DoughShape;
use ipc_schema::ports::{self, IpcNode, Subscriber};
use ipc_schema::{
    service, DoughState, FaultCode, FaultReport, PathPhase, PerceptionStatus, PlanPhase,
    PlanStatus, RobotState, RtMode, RtStats, ROBOT_JOINTS,
};

use super::report::{DemoSummary, Figure};
use super::supervisor::Supervisor;

/// Decimation of the RobotState history kept for plots.
pub const ROBOT_SAMPLE_PERIOD_NS: u64 = 10_000_000;

/// One kept RobotState.
#[derive(Debug, Clone, Copy)]
pub struct RobotSample {
    /// Seconds since the monitor opened.
    pub t: f64,
    /// Joint positions.
    pub q: [f64; ROBOT_JOINTS],
    /// Measured pin position, base frame.
    pub pin: [f64; 3],
    /// Measured pin orientation (x, y, z, w).
    pub pin_q: [f64; 4],
    /// Reference pin position.
    pub pin_ref: [f64; 3],
    /// Pin position error, metres.
    pub pos_err: f64,
    /// Pin orientation error, radians.
    pub ori_err: f64,
    /// Hands' relative error, metres.
    pub rel_err: f64,
    /// rt_control mode code.
    pub mode: u32,
    /// Phase code of the tracked sample.
    pub phase: u32,
}

/// What happened since the last poll.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MonitorEvent {
    /// Keep going.
    Running,
    /// The planner reports the target reached (or the budget spent with the target reached).
    Done,
    /// The planner gave up (budget spent, infeasible).
    Failed,
    /// rt_control reported a fault.
    Fault(FaultCode),
}

/// One action's record for the report.
#[derive(Debug, Clone)]
pub struct ActionRecord {
    /// 1-based action number.
    pub index: u32,
    /// Height delta of the action, metres.
    pub height: f64,
    /// Angle phi, radians in D.
    pub angle: f64,
    /// Predicted cost after the action.
    pub predicted_cost: f64,
    /// Observed cost after the action.
    pub cost: f64,
    /// Observed IoU after the action.
    pub iou: f64,
    /// Observed dough state after the action.
    pub shape: Option<DoughShape>,
    /// Whether cost, IoU and shape are the observation after the action (false until the
    /// planner has it: the status that counts the action done still carries the cost before).
    pub observed: bool,
}

/// How a demo run ended, for its report.
#[derive(Debug, Clone, Copy)]
pub struct RunEnd<'a> {
    /// The target as given on the command line.
    pub target_spec: &'a str,
    /// How CAN was carried.
    pub can_note: &'a str,
    /// Wall time of the run, s.
    pub duration_s: f64,
    /// Notes for the report (fault drills).
    pub notes: &'a [String],
    /// The outcome.
    pub outcome: &'a super::Outcome,
    /// Milliseconds the host took from the rt_control CPU during the run, where one was
    /// reserved and `/proc/stat` tells (see [`super::steal`]).
    pub rt_cpu_steal_ms: Option<f64>,
}

/// The observer.
#[derive(Debug)]
pub struct Monitor {
    _node: IpcNode,
    plan: Subscriber<PlanStatus>,
    robot: Subscriber<RobotState>,
    stats: Subscriber<RtStats>,
    faults: Subscriber<FaultReport>,
    dough: Subscriber<DoughState>,
    t0: Instant,
    target: DoughShape,
    /// Latest plan status.
    pub last_plan: Option<PlanStatus>,
    last_robot: Option<RobotState>,
    last_kept_ns: u64,
    /// Kept RobotState history.
    pub robot_history: Vec<RobotSample>,
    /// Every RtStats window.
    pub stats_history: Vec<(f64, RtStats)>,
    /// Every fault report.
    pub fault_history: Vec<(f64, FaultReport)>,
    /// Latest valid dough observation.
    pub last_dough: Option<DoughShape>,
    /// Initial observation (before the first action).
    pub initial_dough: Option<DoughShape>,
    /// Cost and IoU of the first observation, before any action (from the planner's status).
    pub initial_cost: Option<(f64, f64)>,
    /// Perception latency (frame timestamp to DoughState), microseconds.
    pub perception_latency_us: Vec<f64>,
    /// Per-action records.
    pub actions: Vec<ActionRecord>,
    last_progress: Instant,
    progress_printed: bool,
    /// Whether stderr is a terminal: the progress line is rewritten in place there, and written
    /// as a line of its own on a pipe or a file ([`ProgressLog`]).
    progress_tty: bool,
    progress_log: ProgressLog,
}

/// When the progress goes to a pipe or a file (a CI log, `2> demo.err`), a carriage return
/// leaves the whole run on one line of a few hundred kilobytes. There the line is written with
/// its newline when what it says changes (action, replans, rt mode, planner phase), and at
/// least every [`ProgressLog::EVERY`] in between.
#[derive(Debug, Clone, Default)]
struct ProgressLog {
    last: Option<(String, Instant)>,
}

impl ProgressLog {
    /// The longest a log goes without a progress line.
    const EVERY: Duration = Duration::from_secs(5);

    /// Whether to write the line whose state (its fields other than the clock and the live
    /// figures) is `state`, at `now`; records it when so.
    fn due(&mut self, state: &str, now: Instant) -> bool {
        let due = match &self.last {
            None => true,
            Some((last, at)) => last != state || now.duration_since(*at) >= Self::EVERY,
        };
        if due {
            self.last = Some((state.to_owned(), now));
        }
        due
    }
}

fn shape_of(d: &DoughState) -> Option<DoughShape> {
    if PerceptionStatus::try_from(d.status) != Ok(PerceptionStatus::Ok) {
        return None;
    }
    let n = (d.n_radii as usize).min(ipc_schema::MAX_RADII);
    let s = DoughShape {
        center: d.center,
        theta: d.theta,
        radii: d.radii[..n].to_vec(),
        thickness: d.thickness,
    };
    s.validate().ok().map(|_| s)
}

impl Monitor {
    /// Opens the monitor's node and subscribers.
    pub fn open(target: &DoughShape) -> Result<Monitor> {
        let node = ports::open_node("rodyman_demo_monitor")?;
        Ok(Monitor {
            plan: ports::subscriber(&node, service::PLAN_STATUS)?,
            robot: ports::subscriber(&node, service::ROBOT_STATE)?,
            stats: ports::subscriber(&node, service::RT_STATS)?,
            faults: ports::subscriber(&node, service::FAULT)?,
            dough: ports::subscriber(&node, service::DOUGH_STATE)?,
            _node: node,
            t0: Instant::now(),
            target: target.clone(),
            last_plan: None,
            last_robot: None,
            last_kept_ns: 0,
            robot_history: Vec::new(),
            stats_history: Vec::new(),
            fault_history: Vec::new(),
            last_dough: None,
            initial_dough: None,
            initial_cost: None,
            perception_latency_us: Vec::new(),
            actions: Vec::new(),
            last_progress: Instant::now(),
            progress_printed: false,
            progress_tty: std::io::IsTerminal::is_terminal(&std::io::stderr()),
            progress_log: ProgressLog::default(),
        })
    }

    fn now(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    /// Drains every subscriber and reports what happened.
    pub fn poll(&mut self) -> Result<MonitorEvent> {
        while let Some(s) = self.robot.receive().map_err(ports::IpcError::Receive)? {
            let r = *s.payload();
            if r.timestamp_ns >= self.last_kept_ns + ROBOT_SAMPLE_PERIOD_NS {
                self.last_kept_ns = r.timestamp_ns;
                self.robot_history.push(RobotSample {
                    t: self.now(),
                    q: r.q,
                    pin: r.pin_measured.position,
                    pin_q: r.pin_measured.orientation_xyzw,
                    pin_ref: r.pin_reference.position,
                    pos_err: r.pin_position_error,
                    ori_err: r.pin_orientation_error,
                    rel_err: r.hands_relative_error,
                    mode: r.mode,
                    phase: r.phase,
                });
            }
            self.last_robot = Some(r);
        }
        while let Some(s) = self.stats.receive().map_err(ports::IpcError::Receive)? {
            let t = self.now();
            self.stats_history.push((t, *s.payload()));
        }
        while let Some(s) = self.dough.receive().map_err(ports::IpcError::Receive)? {
            let d = *s.payload();
            if d.timestamp_ns > d.frame_timestamp_ns && d.frame_timestamp_ns > 0 {
                self.perception_latency_us
                    .push((d.timestamp_ns - d.frame_timestamp_ns) as f64 / 1e3);
            }
            if let Some(shape) = shape_of(&d) {
                if self.initial_dough.is_none() {
                    self.initial_dough = Some(shape.clone());
                }
                self.last_dough = Some(shape);
            }
        }
        while let Some(s) = self.plan.receive().map_err(ports::IpcError::Receive)? {
            let p = *s.payload();
            let done_before = self.last_plan.map(|l| l.actions_done).unwrap_or(0);
            if p.actions_done > done_before {
                // The planner counts an action done once it has the fresh observation after it:
                // record that observation with the plan's view of cost and IoU.
                let prev = self.last_plan;
                self.actions.push(ActionRecord {
                    index: p.actions_done,
                    height: prev.map(|l| l.action_height).unwrap_or(f64::NAN),
                    angle: prev.map(|l| l.action_angle).unwrap_or(f64::NAN),
                    predicted_cost: prev.map(|l| l.predicted_cost).unwrap_or(f64::NAN),
                    cost: p.cost,
                    iou: p.iou,
                    shape: self.last_dough.clone(),
                    observed: false,
                });
            } else if PlanPhase::try_from(p.phase) != Ok(PlanPhase::WaitingObservation) {
                if p.actions_done == 0 && self.initial_cost.is_none() {
                    self.initial_cost = Some((p.cost, p.iou));
                }
                // The first status after the fresh observation (planning, executing the next
                // action, done or failed) carries that observation's cost: the action's result.
                if let Some(last) = self.actions.last_mut() {
                    if last.index == p.actions_done && !last.observed {
                        last.cost = p.cost;
                        last.iou = p.iou;
                        last.shape = self.last_dough.clone();
                        last.observed = true;
                    }
                }
            }
            self.last_plan = Some(p);
        }
        while let Some(s) = self.faults.receive().map_err(ports::IpcError::Receive)? {
            let t = self.now();
            self.fault_history.push((t, *s.payload()));
        }
        if let Some(r) = &self.last_robot {
            if let Ok(code) = FaultCode::try_from(r.fault) {
                if code != FaultCode::None && RtMode::try_from(r.mode) == Ok(RtMode::Fault) {
                    return Ok(MonitorEvent::Fault(code));
                }
            }
        }
        Ok(match self.last_plan.map(|p| PlanPhase::try_from(p.phase)) {
            Some(Ok(PlanPhase::Done)) => MonitorEvent::Done,
            Some(Ok(PlanPhase::Failed)) => MonitorEvent::Failed,
            _ => MonitorEvent::Running,
        })
    }

    /// Waits until rt_control holds with its drives enabled.
    pub fn wait_for_holding(&mut self, sup: &mut Supervisor, timeout: Duration) -> Result<()> {
        let t = Instant::now();
        loop {
            self.poll()?;
            if let Some(r) = &self.last_robot {
                match RtMode::try_from(r.mode) {
                    Ok(RtMode::Holding) | Ok(RtMode::Tracking) => return Ok(()),
                    Ok(RtMode::Fault) => anyhow::bail!(
                        "rt_control faulted while enabling the drives ({:?})",
                        FaultCode::try_from(r.fault)
                    ),
                    _ => {}
                }
            }
            if let Some((name, st)) = sup.reap().into_iter().next() {
                anyhow::bail!("{name} exited while the drives were being enabled ({st})");
            }
            anyhow::ensure!(
                t.elapsed() < timeout,
                "rt_control did not reach Holding within {timeout:?} (see logs/rt_control.log)"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// 1-based number of the action being executed, if one is.
    pub fn executing_action(&self) -> Option<u32> {
        let p = self.last_plan?;
        (PlanPhase::try_from(p.phase) == Ok(PlanPhase::Executing)).then_some(p.actions_done + 1)
    }

    /// Actions completed.
    pub fn actions_done(&self) -> u32 {
        self.last_plan.map(|p| p.actions_done).unwrap_or(0)
    }

    /// The fault rt_control reports in its latest RobotState, whatever its mode: the controlled
    /// stop runs in Stopping before the mode reads Fault (34 ms in a CI run).
    pub fn rt_fault(&self) -> Option<FaultCode> {
        self.last_robot
            .and_then(|r| FaultCode::try_from(r.fault).ok())
            .filter(|c| *c != FaultCode::None)
    }

    /// Whether the planner waits for an observation.
    pub fn waiting_observation(&self) -> bool {
        self.last_plan.map(|p| PlanPhase::try_from(p.phase))
            == Some(Ok(PlanPhase::WaitingObservation))
    }

    /// Whether the pin is in a primitive action right now.
    pub fn pin_moving(&self) -> bool {
        self.last_robot
            .map(|r| {
                RtMode::try_from(r.mode) == Ok(RtMode::Tracking)
                    && PathPhase::try_from(r.phase) == Ok(PathPhase::Primitive)
            })
            .unwrap_or(false)
    }

    fn pin_now(&self) -> Option<[f64; 3]> {
        self.last_robot.map(|r| r.pin_measured.position)
    }

    /// After the planner was killed: rt_control must leave Tracking (stale ToolPath) and the pin
    /// must come to rest within `timeout`. Returns a note for the report, or an error.
    pub fn expect_controlled_stop(&mut self, timeout: Duration) -> Result<String> {
        let t = Instant::now();
        let start = self.pin_now().context("no RobotState yet")?;
        let mut left_tracking = None;
        let mut still_since: Option<(Instant, [f64; 3])> = None;
        loop {
            self.poll()?;
            let r = self.last_robot.context("no RobotState")?;
            let mode = RtMode::try_from(r.mode);
            if left_tracking.is_none() && mode != Ok(RtMode::Tracking) {
                left_tracking = Some(t.elapsed());
            }
            let p = r.pin_measured.position;
            match still_since {
                Some((since, q)) if dist(p, q) < 1e-4 => {
                    if since.elapsed() > Duration::from_millis(300) && left_tracking.is_some() {
                        let travel = dist(p, start);
                        return Ok(format!(
                            "planner killed mid-action: rt_control left Tracking after {:.0} ms (mode {:?}), pin at rest after {:.0} ms, {:.1} mm travelled after the kill",
                            left_tracking.unwrap_or_default().as_secs_f64() * 1e3,
                            mode,
                            since.duration_since(t).as_secs_f64() * 1e3,
                            travel * 1e3
                        ));
                    }
                }
                _ => still_since = Some((Instant::now(), p)),
            }
            anyhow::ensure!(
                t.elapsed() < timeout,
                "drill failed: {:?} after killing the planner the pin still moves or rt_control still tracks (mode {:?})",
                timeout,
                mode
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// After the planner was killed and the pin stopped: rt_control either holds, or (the path
    /// ran dry mid-action) is in the StaleToolPath fault, which the operator resets here, as on
    /// the robot (`rodyman up --send reset-fault`). Waits until rt_control holds again; any other
    /// fault fails the drill.
    pub fn recover_after_planner_loss(&mut self, timeout: Duration) -> Result<String> {
        let t = Instant::now();
        let mut reset_sent = None;
        loop {
            self.poll()?;
            let r = self.last_robot.context("no RobotState")?;
            let mode = RtMode::try_from(r.mode);
            let fault = FaultCode::try_from(r.fault);
            match (mode, fault) {
                (Ok(RtMode::Holding), _) => {
                    return Ok(match reset_sent {
                        None => "rt_control held the pin without a fault".into(),
                        Some(at) => format!(
                            "the StaleToolPath fault was reset; rt_control holding again {:.0} ms after the reset",
                            (t.elapsed() - at).as_secs_f64() * 1e3
                        ),
                    });
                }
                (Ok(RtMode::Fault), Ok(FaultCode::StaleToolPath)) if reset_sent.is_none() => {
                    crate::cmd::up::send_command(ipc_schema::RtCommandKind::ResetFault)?;
                    reset_sent = Some(t.elapsed());
                }
                (Ok(RtMode::Fault), Ok(code)) if code != FaultCode::StaleToolPath => {
                    anyhow::bail!(
                        "drill failed: rt_control fault {code:?} after killing the planner"
                    );
                }
                _ => {}
            }
            anyhow::ensure!(
                t.elapsed() < timeout,
                "drill failed: rt_control not holding {timeout:?} after the planner was killed (mode {mode:?}, fault {fault:?})"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// After perception was killed: nothing may move for `window`.
    pub fn expect_no_motion(&mut self, window: Duration) -> Result<String> {
        let t = Instant::now();
        let start = self.pin_now().context("no RobotState yet")?;
        let mut worst: f64 = 0.0;
        while t.elapsed() < window {
            self.poll()?;
            if let Some(p) = self.pin_now() {
                worst = worst.max(dist(p, start));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        anyhow::ensure!(
            worst < 1e-3,
            "drill failed: the pin moved {:.1} mm while perception was down",
            worst * 1e3
        );
        Ok(format!(
            "perception killed: the planner waited, the pin moved {:.2} mm in {:.0} s (nothing moves without a fresh observation)",
            worst * 1e3,
            window.as_secs_f64()
        ))
    }

    /// Prints the live progress line (at most 4 times a second).
    pub fn print_progress(&mut self, budget: u32) {
        if self.last_progress.elapsed() < Duration::from_millis(250) {
            return;
        }
        self.last_progress = Instant::now();
        let p = self.last_plan;
        let jitter = self
            .stats_history
            .last()
            .map(|(_, s)| {
                format!(
                    "{:.0}/{:.0} us",
                    s.wakeup_jitter.p99_us, s.wakeup_jitter.max_us
                )
            })
            .unwrap_or_else(|| "-".into());
        let mode = self
            .last_robot
            .map(|r| format!("{:?}", RtMode::try_from(r.mode).ok()))
            .unwrap_or_else(|| "-".into());
        let phase = p
            .map(|p| format!("{:?}", PlanPhase::try_from(p.phase).ok()))
            .unwrap_or_else(|| "planner starting".into());
        let mode = mode.replace("Some(", "").replace(')', "");
        let phase = phase.replace("Some(", "").replace(')', "");
        let (done, replans) = p.map(|p| (p.actions_done, p.replans)).unwrap_or((0, 0));
        // The planner's status carries no cost until its first observation: not a cost of 0.
        let seen =
            p.filter(|p| p.actions_done > 0 || p.phase != PlanPhase::WaitingObservation.code());
        let line = format!(
            "[demo] {:>5.1} s | action {done}/{budget} | cost {} | IoU {} | replans {replans} | jitter p99/max {jitter} | rt {mode} | {phase}",
            self.now(),
            seen.map(|p| format!("{:.3}", p.cost)).unwrap_or_else(|| "-".into()),
            seen.map(|p| format!("{:.3}", p.iou)).unwrap_or_else(|| "-".into()),
        );
        if self.progress_tty {
            let mut err = std::io::stderr();
            let _ = write!(err, "\r{line:<130}");
            let _ = err.flush();
            self.progress_printed = true;
        } else if self
            .progress_log
            .due(&format!("{done} {replans} {mode} {phase}"), Instant::now())
        {
            eprintln!("{line}");
        }
    }

    /// Ends the progress line.
    pub fn finish(&mut self) {
        if self.progress_printed {
            eprintln!();
            self.progress_printed = false;
        }
    }

    /// Missed deadlines reported by rt_control (overruns of the last window).
    pub fn missed_deadlines(&self) -> u64 {
        self.stats_history
            .last()
            .map(|(_, s)| s.overruns)
            .unwrap_or(0)
    }

    /// Largest pin position error while tracking a primitive or connecting action.
    pub fn max_tracking_error(&self) -> f64 {
        self.robot_history
            .iter()
            .filter(|s| RtMode::try_from(s.mode) == Ok(RtMode::Tracking))
            .map(|s| s.pos_err)
            .fold(0.0, f64::max)
    }

    /// Writes the figures, `summary.json` and `report.html`.
    pub fn write_report(&self, out: &Path, run: &RunEnd, sup: &Supervisor) -> Result<DemoSummary> {
        let RunEnd {
            target_spec,
            can_note,
            duration_s,
            notes,
            outcome,
            rt_cpu_steal_ms,
        } = *run;
        let p = self.last_plan;
        let final_cost = p.map(|p| p.cost).unwrap_or(f64::NAN);
        let (longest_cycle_us, latest_wakeup_us) =
            worst_cycle_us(self.stats_history.iter().map(|(_, s)| s));
        let summary = DemoSummary {
            final_cost,
            iou: p.map(|p| p.iou).unwrap_or(f64::NAN),
            actions: p.map(|p| p.actions_done).unwrap_or(0),
            replans: p.map(|p| p.replans).unwrap_or(0),
            missed_deadlines: self.missed_deadlines(),
            rt_cpu_steal_ms,
            longest_cycle_us,
            latest_wakeup_us,
            max_tracking_error_m: self.max_tracking_error(),
            duration_s,
            target: target_spec.into(),
            can: can_note.into(),
            reached: final_cost <= 0.1,
            outcome: outcome.to_string(),
        };
        let mut figures: Vec<Figure> = Vec::new();
        let mut notes: Vec<String> = notes.to_vec();
        if !super::plots::ensure_font() {
            notes.push("no TrueType font found: figures are drawn without labels (install fonts-dejavu-core)".into());
        }
        super::figures::all(self, &self.target, out, &mut figures, &mut notes)
            .context("cannot draw the report's figures")?;
        for c in sup.children() {
            notes.push(format!(
                "{}: `{}` exit {:?}, log logs/{}.log",
                c.name,
                c.command_line,
                c.exit.map(|e| e.to_string()),
                c.name
            ));
        }
        super::report::write_report(out, &summary, &figures, &notes)?;
        Ok(summary)
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Longest cycle and latest wake-up of the loop over its RtStats windows, microseconds.
pub fn worst_cycle_us<'a>(windows: impl IntoIterator<Item = &'a RtStats>) -> (f64, f64) {
    windows.into_iter().fold((0.0, 0.0), |(c, w), s| {
        (c.max(s.compute.max_us), w.max(s.wakeup_jitter.max_us))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::Percentiles;

    #[test]
    fn a_progress_log_writes_a_line_on_each_change_and_every_five_seconds_between() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut log = ProgressLog::default();
        assert!(
            log.due("0 0 Holding WaitingObservation", at(0)),
            "the first line"
        );
        assert!(!log.due("0 0 Holding WaitingObservation", at(250)));
        assert!(log.due("0 0 Tracking Executing", at(500)), "a change");
        assert!(
            !log.due("0 0 Tracking Executing", at(5_250)),
            "4.75 s after the change"
        );
        assert!(
            log.due("0 0 Tracking Executing", at(5_500)),
            "5 s after the change"
        );
        assert!(!log.due("0 0 Tracking Executing", at(6_000)));
        assert!(
            log.due("1 0 Holding WaitingObservation", at(6_250)),
            "the next action"
        );
    }

    #[test]
    fn the_worst_cycle_is_the_largest_window_maximum_of_each_measure() {
        let window = |compute: f64, jitter: f64| RtStats {
            version: ipc_schema::SCHEMA_VERSION,
            realtime: 1,
            timestamp_ns: 0,
            cycles: 100,
            wakeup_jitter: Percentiles {
                p50_us: 1.0,
                p99_us: 2.0,
                max_us: jitter,
            },
            compute: Percentiles {
                p50_us: 1.0,
                p99_us: 2.0,
                max_us: compute,
            },
            overruns: 0,
            max_consecutive_overruns: 0,
            faults: 0,
            log_dropped: 0,
        };
        let w = [
            window(120.0, 40.0),
            window(80.0, 900.0),
            window(240.0, 10.0),
        ];
        // The two maxima come from different windows.
        assert_eq!(worst_cycle_us(&w), (240.0, 900.0));
        assert_eq!(worst_cycle_us(&[]), (0.0, 0.0));
    }
}
