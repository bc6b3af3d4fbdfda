//! Replanning monitor (end of chapter 9.5.4.2, DESIGN.md section 1): after each action the
//! observed state is compared with the prediction for that action; within bounds the plan goes
//! on, beyond them the planner replans from the observation. Every decision is logged with its
//! reason, so a run can be audited afterwards.
//!
//! Compared: sim_X of eq. 9.11 on chi, the drift of the centroid, and the drift of the long axis.
//! The axis is compared modulo pi (either end of an elongated dough may be its longest ray) and
//! only when the predicted shape is elongated enough for its direction to mean something.

use std::f64::consts::PI;

use hw_config::dough::{wrap_angle, DoughShape};

use crate::interp::sim_x;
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
}

impl Default for MonitorConfig {
    fn default() -> Self {
        MonitorConfig {
            max_sim_x: 0.2,
            max_center_drift: 0.01,
            max_angle_drift: 15f64.to_radians(),
            min_elongation: 1.15,
            beta: 10.0,
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
