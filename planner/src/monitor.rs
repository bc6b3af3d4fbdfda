//! Replanning monitor (end of chapter 9.5.4.2, DESIGN.md section 1): after each action the
//! observed state is compared with the prediction for that action; within bounds the plan goes
//! on, beyond them the planner replans from the observation. Every decision is logged with its
//! reason, so a run can be audited afterwards.
//!
//! Compared: sim_X of eq. 9.11 on chi, the drift of the centroid, and the drift of the long axis.
//! The axis is compared modulo pi (either end of an elongated dough may be its longest ray) and
//! only when the predicted shape is elongated enough for its direction to mean something.
//!
//! A second check, on the cost rather than the shape ([`overworked`]), stops the run when the
//! model has shown it cannot tell whether the next pass helps: rolling only thins the dough, so a
//! pass that makes it worse cannot be undone, and repeating such passes on an optimistic model
//! ruins the dough a little more each time.

use std::f64::consts::PI;

use hw_config::dough::{wrap_angle, DoughShape};

use crate::interp::sim_x;
use crate::search::{Bounds, Plan};
use crate::state::elongation;

/// Bounds of the monitor.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MonitorConfig {
    /// Largest sim_X (eq. 9.11) between observation and prediction, sqrt-metres.
    pub max_sim_x: f64,
    /// Largest centroid drift, metres.
    pub max_center_drift: f64,
    /// Largest drift of the long axis, radians.
    pub max_angle_drift: f64,
    /// The axis is compared only when the predicted elongation exceeds this.
    pub min_elongation: f64,
    /// beta of eq. 9.11.
    pub beta: f64,
    /// Stop instead of taking the next action when [`overworked`] says so.
    ///
    /// Measured in closed loop (`rodyman stretch`, shipped LUT, 2.5 mm plant, 23 disks and
    /// ellipses, 2026-12-21): it fires on none of the 19 runs that reach the target, and ends
    /// ellipse:0.18x0.12@0 at 0.115 after 4 actions and @90 at 0.112 after 4, where the planner
    /// went on to 0.151 and 0.146 after 7 (each 16 mm pass predicted to help by 0.01 and raising
    /// the cost by about as much).
    pub stop_when_overworked: bool,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        MonitorConfig {
            max_sim_x: 0.2,
            max_center_drift: 0.01,
            max_angle_drift: 15f64.to_radians(),
            min_elongation: 1.15,
            beta: 10.0,
            stop_when_overworked: true,
        }
    }
}

impl MonitorConfig {
    /// Refuses bounds that cannot be compared with: a NaN bound is never exceeded, so the
    /// monitor would silently never replan, and a negative one always is. The axis drift is
    /// compared modulo pi, so it is at most pi/2 and a `max_angle_drift` of pi/2 or more never
    /// fires either (15 meant as degrees would be 860 degrees).
    pub fn validate(&self) -> Result<(), crate::BadSetting> {
        crate::finite_positive("monitor.max_sim_x", self.max_sim_x)?;
        crate::finite_positive("monitor.max_center_drift", self.max_center_drift)?;
        crate::finite_positive("monitor.max_angle_drift", self.max_angle_drift)?;
        if self.max_angle_drift >= 0.5 * PI {
            return Err(crate::BadSetting {
                field: "monitor.max_angle_drift",
                rule: "below pi/2 radians (the largest drift of an axis)".into(),
                value: self.max_angle_drift,
            });
        }
        // 0 (or anything up to 1, a disk's elongation) compares the axis of every shape.
        crate::finite_non_negative("monitor.min_elongation", self.min_elongation)?;
        crate::finite_positive("monitor.beta", self.beta)
    }
}

/// What one executed action did to the cost (raw costs of eq. 9.6/9.7).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ActionOutcome {
    /// Observed before the action.
    pub before: f64,
    /// Predicted for after it.
    pub predicted: f64,
    /// Observed after it.
    pub observed: f64,
}

/// Why to stop rather than take a next action predicted to end at `next_predicted`, or None to
/// go on. Stops when the last action did not lower the observed cost although it was chosen to,
/// and the prediction it missed by is at least the gain now predicted for the next one: the
/// model is then wrong by as much as the improvement it promises, or more, and a pass that
/// worsens the dough cannot be taken back (passes only thin it). A pass that changed nothing
/// counts too (the pin riding over the dough, say): the model, asked again from the same state,
/// promises the same gain it just failed to deliver. A last action that lowered the cost,
/// however far off its prediction, never stops the run: the model may be biased, but it points
/// the right way. Non-finite costs never stop it either; they are the cost model's to refuse.
pub fn overworked(last: &ActionOutcome, next_predicted: f64) -> Option<String> {
    let ActionOutcome {
        before,
        predicted,
        observed,
    } = *last;
    if ![before, predicted, observed, next_predicted]
        .iter()
        .all(|c| c.is_finite())
    {
        return None;
    }
    let missed_by = observed - predicted;
    let gain = observed - next_predicted;
    (observed >= before && missed_by >= gain).then(|| {
        format!(
            "the last action did not lower the cost: {before:.3} -> {observed:.3} (predicted {predicted:.3}), \
             and the next one's predicted gain {gain:.3} is no more than that miss {missed_by:.3}: \
             stopping before the model works the dough further"
        )
    })
}

/// What to do after an observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Verdict {
    /// The observation matches the prediction: execute the next planned action.
    Continue,
    /// The observation diverged (or the plan ran out): plan again from the observation.
    Replan,
}

/// One logged decision.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Decision {
    /// Actions executed before this observation.
    pub after_action: usize,
    /// The verdict.
    pub verdict: Verdict,
    /// Why, in words.
    pub reason: String,
    /// sim_X between observation and prediction.
    pub sim_x: f64,
    /// Centroid drift, metres.
    pub center_drift: f64,
    /// Long-axis drift, radians (None when the shape is too round to tell).
    pub angle_drift: Option<f64>,
}

/// The monitor and its log.
#[derive(Debug, Clone, Default)]
pub struct Monitor {
    /// Bounds.
    pub config: MonitorConfig,
    /// Every decision so far.
    pub log: Vec<Decision>,
}

impl Monitor {
    /// A monitor with these bounds.
    pub fn new(config: MonitorConfig) -> Self {
        Monitor {
            config,
            log: Vec::new(),
        }
    }

    /// Compares `observed` with `predicted` after action number `after_action`, logs and returns
    /// the decision.
    pub fn check(
        &mut self,
        after_action: usize,
        predicted: &DoughShape,
        observed: &DoughShape,
    ) -> &Decision {
        let c = &self.config;
        let sx = if predicted.radii.len() == observed.radii.len() {
            sim_x(predicted, observed, c.beta)
        } else {
            f64::INFINITY
        };
        let drift = (predicted.center[0] - observed.center[0])
            .hypot(predicted.center[1] - observed.center[1]);
        let angle = (elongation(predicted) >= c.min_elongation).then(|| {
            let d = wrap_angle(observed.theta - predicted.theta).abs();
            d.min(PI - d)
        });
        let mut why = Vec::new();
        if sx > c.max_sim_x {
            why.push(format!(
                "shape differs (sim_X {:.3} > {:.3})",
                sx, c.max_sim_x
            ));
        }
        if drift > c.max_center_drift {
            why.push(format!(
                "centre drifted {:.1} mm > {:.1} mm",
                drift * 1e3,
                c.max_center_drift * 1e3
            ));
        }
        if let Some(a) = angle.filter(|a| *a > c.max_angle_drift) {
            why.push(format!(
                "long axis turned {:.1} deg > {:.1} deg",
                a.to_degrees(),
                c.max_angle_drift.to_degrees()
            ));
        }
        let (verdict, reason) = if why.is_empty() {
            (
                Verdict::Continue,
                format!(
                    "observation matches the prediction (sim_X {:.3}, centre {:.1} mm{})",
                    sx,
                    drift * 1e3,
                    angle
                        .map(|a| format!(", axis {:.1} deg", a.to_degrees()))
                        .unwrap_or_default()
                ),
            )
        } else {
            (Verdict::Replan, why.join("; "))
        };
        self.log.push(Decision {
            after_action,
            verdict,
            reason,
            sim_x: sx,
            center_drift: drift,
            angle_drift: angle,
        });
        &self.log[self.log.len() - 1]
    }
}

/// The stop rule over one run: what the last executed action did, and whether the rule is on
/// (`MonitorConfig::stop_when_overworked`). `stretch` and the `planner` process both keep one.
#[derive(Debug, Clone, PartialEq)]
pub struct OverworkGuard {
    enabled: bool,
    last: Option<ActionOutcome>,
    actions: usize,
}

impl OverworkGuard {
    /// A guard with no action executed yet.
    pub fn new(config: &MonitorConfig) -> Self {
        OverworkGuard {
            enabled: config.stop_when_overworked,
            last: None,
            actions: 0,
        }
    }

    /// Records what the action just executed did to the cost.
    pub fn executed(&mut self, outcome: ActionOutcome) {
        self.last = Some(outcome);
        self.actions += 1;
    }

    /// Why to stop before a next action predicted to end at `next_predicted` ([`overworked`] on
    /// the last action), or None to take it.
    pub fn stop_before(&self, next_predicted: f64) -> Option<String> {
        let last = self.last.filter(|_| self.enabled)?;
        overworked(&last, next_predicted)
            .map(|why| format!("stopped after action {}: {why}", self.actions))
    }
}

/// What a closed loop (the `planner` process, `rodyman stretch`) does with its plan on a fresh
/// observation.
#[derive(Debug, Clone, PartialEq)]
pub enum OnObservation {
    /// There is no plan yet: the first one is made from this observation.
    NoPlan,
    /// The plan goes on; its next pass runs with the pin's axis at `yaw` (in D), chosen on the
    /// observed dough.
    Continue {
        /// Yaw of the pin axis in D, radians.
        yaw: f64,
        /// The monitor's reason.
        reason: String,
    },
    /// The plan is dropped and a new one made from the observation.
    Replan {
        /// Why, in words.
        reason: String,
    },
}

/// What a decision log says of the first plan's first action (`OnObservation::NoPlan`).
pub const FIRST_PLAN: &str = "the first plan, from the first observation";

impl OnObservation {
    /// The decision in words, as the decision logs record it: [`FIRST_PLAN`], `Continue: why`
    /// or `Replan: why`.
    pub fn why(&self) -> String {
        match self {
            OnObservation::NoPlan => FIRST_PLAN.to_owned(),
            OnObservation::Continue { reason, .. } => format!("Continue: {reason}"),
            OnObservation::Replan { reason } => format!("Replan: {reason}"),
        }
    }

    /// The pin's yaw for the plan's next pass when the plan goes on; None when a plan is to be
    /// made from the observation.
    pub fn continue_yaw(&self) -> Option<f64> {
        match self {
            OnObservation::Continue { yaw, .. } => Some(*yaw),
            OnObservation::NoPlan | OnObservation::Replan { .. } => None,
        }
    }
}

/// The replanning monitor's verdict on the observation after `done` actions, `next` being the
/// index of the plan's next step, and then the arms' reach: the plan's next pass was found in
/// reach on its predicted dough, but it runs on the observed one, where the pin's sense is
/// chosen again. A pass out of reach there is replanned rather than sent for rt_control to
/// refuse mid-action.
pub fn on_observation(
    monitor: &mut Monitor,
    bounds: &Bounds,
    plan: Option<&Plan>,
    next: usize,
    done: usize,
    y: &DoughShape,
) -> OnObservation {
    // A plan is kept only once its first step is sent (next > 0); one with nothing run is
    // made again from the observation, as no plan is.
    let Some(p) = plan.filter(|_| next > 0) else {
        return OnObservation::NoPlan;
    };
    if next >= p.steps.len() {
        return OnObservation::Replan {
            reason: "the plan is used up".to_owned(),
        };
    }
    let d = monitor.check(done, &p.steps[next - 1].predicted, y);
    if d.verdict == Verdict::Replan {
        return OnObservation::Replan {
            reason: d.reason.clone(),
        };
    }
    let action = p.steps[next].action;
    match bounds.pass_yaw(y, action) {
        Some(yaw) => OnObservation::Continue {
            yaw,
            reason: d.reason.clone(),
        },
        None => OnObservation::Replan {
            reason: format!(
                "{}, but the next action (height {:.1} mm, angle {:.1} deg) is out of the \
                 arms' reach on the observed dough",
                d.reason,
                action.height * 1e3,
                action.angle.to_degrees()
            ),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pinpath;
    use crate::state::Action;
    use crate::{Planner, PlannerConfig};
    use hw_config::map::HardwareMap;

    fn outcome(before: f64, predicted: f64, observed: f64) -> ActionOutcome {
        ActionOutcome {
            before,
            predicted,
            observed,
        }
    }

    #[test]
    fn a_pass_that_raised_the_cost_by_more_than_the_next_one_promises_stops_the_run() {
        // ellipse:0.18x0.12@0 in closed loop: 0.108 -> 0.115 where 0.0995 was predicted, and the
        // next pass predicted to reach 0.1036 (gain 0.011 < miss 0.016).
        let last = outcome(0.108, 0.0995, 0.115);
        let why = overworked(&last, 0.1036).expect("stops");
        assert!(why.contains("0.108 -> 0.115"), "{why}");
        assert!(why.contains("gain 0.011"), "{why}");
        // A next pass promising more than the miss goes ahead.
        assert_eq!(overworked(&last, 0.095), None);
    }

    #[test]
    fn a_pass_that_lowered_the_cost_never_stops_the_run_however_far_off_its_prediction() {
        let last = outcome(0.20, 0.10, 0.18);
        assert_eq!(overworked(&last, 0.179), None);
    }

    #[test]
    fn a_pass_that_changed_nothing_stops_the_run_like_one_that_raised_the_cost() {
        let flat = outcome(0.123, 0.110, 0.123);
        let why = overworked(&flat, 0.118).expect("stops");
        assert!(why.contains("0.123 -> 0.123"), "{why}");
        // The same pass asked again from the same state promises what it missed by.
        assert!(overworked(&flat, 0.110).is_some());
        // A next pass that promises more than the last one missed by goes ahead.
        assert_eq!(overworked(&flat, 0.105), None);
    }

    #[test]
    fn the_guard_judges_the_last_action_only_and_not_when_switched_off() {
        let mut g = OverworkGuard::new(&MonitorConfig::default());
        assert_eq!(g.stop_before(0.3), None, "nothing executed yet");
        let raised = outcome(0.108, 0.0995, 0.115);
        g.executed(outcome(0.2, 0.12, 0.108));
        assert_eq!(g.stop_before(0.1036), None);
        g.executed(raised);
        let why = g.stop_before(0.1036).expect("stops");
        assert!(why.starts_with("stopped after action 2: "), "{why}");
        // A later pass that lowered the cost clears it.
        g.executed(outcome(0.115, 0.10, 0.11));
        assert_eq!(g.stop_before(0.1036), None);
        let mut off = OverworkGuard::new(&MonitorConfig {
            stop_when_overworked: false,
            ..MonitorConfig::default()
        });
        off.executed(raised);
        assert_eq!(off.stop_before(0.1036), None);
    }

    #[test]
    fn non_finite_costs_never_stop_the_run() {
        let last = outcome(0.1, 0.05, 0.2);
        assert!(overworked(&last, 0.19).is_some());
        assert_eq!(overworked(&last, f64::NAN), None);
        let bad = ActionOutcome {
            observed: f64::INFINITY,
            ..last
        };
        assert_eq!(overworked(&bad, 0.19), None);
    }

    #[test]
    fn an_observation_like_the_prediction_continues_the_plan() {
        let mut m = Monitor::default();
        let p = DoughShape::ellipse([0.01, 0.0], 0.10, 0.07, 0.3, 36, 0.012);
        let mut o = p.clone();
        o.center[0] += 0.002;
        o.radii.iter_mut().for_each(|r| *r *= 1.01);
        let d = m.check(1, &p, &o);
        assert_eq!(d.verdict, Verdict::Continue, "{}", d.reason);
    }

    #[test]
    fn a_drifted_centre_a_turned_axis_or_another_shape_replans_with_the_reason() {
        let mut m = Monitor::default();
        let p = DoughShape::ellipse([0.0, 0.0], 0.10, 0.07, 0.3, 36, 0.012);
        let mut o = p.clone();
        o.center = [0.02, 0.0];
        assert!(m.check(1, &p, &o).reason.contains("centre drifted"));
        let turned = DoughShape::ellipse([0.0, 0.0], 0.10, 0.07, 0.3 + 0.5, 36, 0.012);
        let d = m.check(2, &p, &turned);
        assert_eq!(d.verdict, Verdict::Replan);
        assert!(d.reason.contains("long axis"), "{}", d.reason);
        let other = DoughShape::disk([0.0, 0.0], 0.13, 36, 0.008);
        let d = m.check(3, &p, &other);
        assert!(d.reason.contains("shape differs"), "{}", d.reason);
        assert_eq!(m.log.len(), 3);
    }

    #[test]
    fn the_long_axis_is_compared_modulo_a_half_turn_and_ignored_on_round_dough() {
        let mut m = Monitor::default();
        let p = DoughShape::ellipse([0.0, 0.0], 0.10, 0.07, 0.3, 36, 0.012);
        let flipped = DoughShape::ellipse([0.0, 0.0], 0.10, 0.07, 0.3 + PI, 36, 0.012);
        assert_eq!(m.check(1, &p, &flipped).verdict, Verdict::Continue);
        let round = DoughShape::disk([0.0, 0.0], 0.1, 36, 0.01);
        let mut turned = round.clone();
        turned.theta = 1.0;
        let d = m.check(2, &round, &turned);
        assert_eq!(d.angle_drift, None);
        assert_eq!(d.verdict, Verdict::Continue);
    }

    /// A planner on the shipped map (its arms' reach included) and a two-step plan from the
    /// ball whose first prediction is `seen` and whose second action is `next_action`.
    fn plan_to_continue(seen: &DoughShape, next_action: Action) -> (Planner, Plan) {
        let map = HardwareMap::default_map();
        let ball = DoughShape::ball(map.dough.volume, map.dough.n_radii);
        let lut = crate::standin::lut(&ball, 400, &crate::lut::ActionGrid::default());
        let target = DoughShape::disk([0.0, 0.0], 0.08, map.dough.n_radii, 0.01);
        let planner = Planner::new(lut, &target, &map, PlannerConfig::default()).unwrap();
        assert!(
            planner.bounds.robot.is_some(),
            "the map's arms are in the bounds"
        );
        let mut p = planner.plan(&ball, false).unwrap();
        let first = p.steps[0].clone();
        p.steps = vec![first.clone(), first];
        p.steps[0].predicted = seen.clone();
        p.steps[1].action = next_action;
        (planner, p)
    }

    /// The decision on a ball observed at `center` exactly as the first step predicted it, the
    /// plan's next pass being 12 mm high at `angle`: the planner, the observation, that pass,
    /// the monitor and what `on_observation` decided.
    fn observed_as_predicted_at(
        center: [f64; 2],
        angle: f64,
    ) -> (Planner, DoughShape, Action, Monitor, OnObservation) {
        let map = HardwareMap::default_map();
        let mut y = DoughShape::ball(map.dough.volume, map.dough.n_radii);
        y.center = center;
        let a = Action {
            height: 0.012,
            angle,
        };
        let (planner, p) = plan_to_continue(&y, a);
        let mut monitor = Monitor::new(MonitorConfig::default());
        let d = on_observation(&mut monitor, &planner.bounds, Some(&p), 1, 1, &y);
        (planner, y, a, monitor, d)
    }

    #[test]
    fn an_observation_as_predicted_continues_with_the_pin_sense_chosen_on_it() {
        // Right of the plate, rolling to the left: only the swapped grasp reaches it (the
        // search's own test of pass_yaw), so the yaw must come from this observation.
        let (planner, y, a, monitor, d) =
            observed_as_predicted_at([0.12, 0.0], std::f64::consts::PI);
        let OnObservation::Continue { yaw, reason } = d else {
            panic!("{d:?}")
        };
        assert_eq!(Some(yaw), planner.bounds.pass_yaw(&y, a));
        assert!((yaw - pinpath::other_sense(pinpath::axis_yaw(a.angle))).abs() < 1e-12);
        assert!(reason.contains("matches the prediction"), "{reason}");
        assert_eq!(monitor.log.len(), 1);
    }

    #[test]
    fn an_observation_as_predicted_is_replanned_when_the_next_pass_is_beyond_the_arms() {
        // Past the plate's far edge (its half-depth is 0.15 m), rolling away from the robot:
        // inside the reach box, beyond the arms in either sense (search's test of the same
        // pass). tests/tests/plan_process_beyond_reach.rs has a dough on a plate.
        let (planner, y, a, monitor, d) =
            observed_as_predicted_at([0.0, 0.30], std::f64::consts::FRAC_PI_2);
        assert!(planner.bounds.pass_reachable(&y, a), "inside the box");
        let OnObservation::Replan { reason } = d else {
            panic!("{d:?}")
        };
        assert!(reason.contains("matches the prediction"), "{reason}");
        assert!(reason.contains("out of the arms' reach"), "{reason}");
        assert!(
            reason.contains("height 12.0 mm, angle 90.0 deg"),
            "{reason}"
        );
        // The monitor's own verdict was Continue: the reach made it a replan.
        assert_eq!(monitor.log[0].verdict, Verdict::Continue);
    }

    #[test]
    fn a_diverged_observation_a_used_up_plan_and_no_plan_each_plan_again() {
        let map = HardwareMap::default_map();
        let y = DoughShape::ball(map.dough.volume, map.dough.n_radii);
        let a = Action {
            height: 0.012,
            angle: 0.0,
        };
        let mut predicted = y.clone();
        predicted.center = [0.05, 0.0];
        let (planner, p) = plan_to_continue(&predicted, a);
        let mut monitor = Monitor::new(MonitorConfig::default());
        let b = &planner.bounds;
        match on_observation(&mut monitor, b, Some(&p), 1, 1, &y) {
            OnObservation::Replan { reason } => {
                assert!(reason.contains("centre drifted 50.0 mm"), "{reason}")
            }
            d => panic!("{d:?}"),
        }
        assert_eq!(
            on_observation(&mut monitor, b, Some(&p), 2, 2, &y),
            OnObservation::Replan {
                reason: "the plan is used up".to_owned()
            }
        );
        assert_eq!(
            on_observation(&mut monitor, b, None, 0, 0, &y),
            OnObservation::NoPlan
        );
        // Only the first was the monitor's to judge.
        assert_eq!(monitor.log.len(), 1);
    }
}
