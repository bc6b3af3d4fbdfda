//! Similarities of eq. 9.11/9.12 and the kernel interpolation of eq. 9.13/9.14: the planner's
//! transition model T-bar, built on the LUT.
//!
//! Reading of eq. 9.11: `sim_X = sqrt(||chi_1 - chi_2||_{S_X^-1})` with the norm the diagonal
//! Mahalanobis norm `||v||_{S^-1} = sqrt(v^T S^-1 v)`. So the similarity is the square root of a
//! distance, `(sum_k (r1_k - r2_k)^2 + beta (h1 - h2)^2)^(1/4)` with `S_X = diag(1, 1/beta)` over
//! (radius, thickness) and the thickness counted once (it is one number of the state). This is
//! also what the SPH generator uses to decide whether a simulated result is a new LUT state
//! (`dough_sim::scenario::similarity_x`), so one kernel range means the same thing in both. The
//! square root is monotone, so it only changes the kernel's profile over the distance (a range
//! `h` over sim is a range `h^2` over the Mahalanobis distance); ranges are in sqrt-metres.
//! Likewise `sim_A = (gamma (delta_1 - delta_2)^2 + wrap(phi_1 - phi_2)^2)^(1/4)` with
//! `S_A = diag(1/gamma, 1)`, heights in metres and angles in radians.
//!
//! The kernel is Wendland's C2 function, smooth and zero beyond its range. A query with no LUT
//! state within `h_y`, or with no transition within `h_a` of the action on the states that are,
//! is an error that says so: the model never extrapolates silently.
//!
//! Results are averaged as boundaries: each neighbour's resulting shape is resampled along the
//! same fixed directions of the local frame before the weighted sum, and the sum re-canonicalised.
//! Averaging raw C_Y vectors would average theta, and theta of a nearly symmetric shape flips by
//! pi between neighbours (either end of the long axis), which would rotate the prediction.

use std::f64::consts::PI;

use hw_config::dough::{wrap_angle, DoughShape};

use crate::lut::Lut;
use crate::state::{
    canonicalize, canonicalize_refined, extend, local_angle, resample, resample_smooth, Action,
};

/// Weights and kernel ranges of the interpolation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InterpConfig {
    /// beta of S_X (weight of the thickness against the radii), > 1.
    pub beta: f64,
    /// gamma of S_A (weight of the height, m^-2, against the angle, rad), > 1.
    pub gamma: f64,
    /// Kernel range h_y over sim_X, sqrt-metres.
    pub h_y: f64,
    /// Kernel range h_a over sim_A.
    pub h_a: f64,
    /// Average what each neighbour's transition changed (result minus start, along the local
    /// directions) and add it to the query's own profile, instead of averaging the neighbours'
    /// results themselves (eq. 9.13 as written, the default). Leaving one state out of the
    /// table, it predicts the simulated footprints better (`examples/lut_crossval.rs`, mean
    /// 1 - IoU: 0.052 against 0.095 on the shipped coupled-solver table, 0.107 against 0.149 on
    /// the split one before it), but closed-loop `stretch` runs (on the 3.75 mm plant of the
    /// time, before the sheet floor) did not follow: worse on 6 of 7 targets with the split
    /// table, and on the coupled one better on circle:0.16 (0.141 against 0.198) and
    /// circle:0.20 (0.103 against 0.114) but lost on circle:0.18 (0.607 against 0.137). With
    /// the 13-state table, the sheet floor and the 2.5 mm plant (2026-12-23, 23 targets) it
    /// reached 21 against the default's 22, so it is not the default reading; the search falls
    /// back to it when eq. 9.13 finds no action ([`SearchConfig::change_fallback`], which
    /// reaches all 23).
    ///
    /// [`SearchConfig::change_fallback`]: crate::search::SearchConfig::change_fallback
    #[serde(default)]
    pub change: bool,
    /// Blend the neighbours' results along a smooth boundary ([`resample_smooth`]) and find the
    /// blend's long axis between the rays ([`canonicalize_refined`]), instead of along chords
    /// with the axis on a ray. Off (the default), a prediction can only turn the dough in whole
    /// ray steps: from the ball, a pass at 45 degrees leaves the predicted axis at 40, and a
    /// 45 degree target is then passed along 5 degrees off. Leaving one state out of the shipped
    /// table it predicts the footprints as well (mean 1 - IoU 0.096 either way). Measured
    /// 2026-12-21 with `search.round_frame` over 23 targets from the ball: open-loop plans reach
    /// 19 (21 without either option) and are the same at 0 and 90 degrees and at 45 and 135,
    /// but closed-loop `stretch` reaches 15 (18 without), losing circles of 0.14, 0.18 and
    /// 0.20 m at 0.101-0.107 where the default ends at 0.096-0.098. So an option, not the
    /// default.
    #[serde(default)]
    pub smooth_axis: bool,
}

impl Default for InterpConfig {
    fn default() -> Self {
        // gamma makes one 2 mm height step as far as one 45 degree angle step; h_a is that step,
        // so an action on the grid uses exactly its own transition (the neighbours' weights are
        // zero at the edge of the kernel) and an action between grid points blends the two.
        let step = PI / 4.0;
        InterpConfig {
            beta: 10.0,
            gamma: (step / 0.002).powi(2),
            h_y: 0.35,
            h_a: step.sqrt() * 1.0001,
            change: false,
            smooth_axis: false,
        }
    }
}

impl InterpConfig {
    /// The defaults fitted to `grid`: gamma makes its smallest height step as far as its
    /// smallest angle step, and h_a is that step (times 1.0001), so that an action on the grid
    /// uses its own transition and one between two grid actions blends the two. On the
    /// chapter's grid this is [`InterpConfig::default`]. A grid with one height or one angle
    /// keeps the default gamma.
    pub fn for_grid(grid: &crate::lut::ActionGrid) -> InterpConfig {
        let smallest = |v: &[f64]| {
            v.windows(2)
                .map(|w| (w[1] - w[0]).abs())
                .filter(|d| *d > 0.0)
                .fold(f64::INFINITY, f64::min)
        };
        let d = InterpConfig::default();
        let mut angles: Vec<f64> = grid.angles_deg.iter().map(|a| a.to_radians()).collect();
        // The angles wrap: the step from the last back to the first counts too.
        if let Some(&first) = angles.first() {
            angles.push(first + 2.0 * PI);
        }
        let (a, h) = (smallest(&angles), smallest(&grid.heights_m));
        if !(a.is_finite() && h.is_finite()) {
            return d;
        }
        InterpConfig {
            gamma: (a / h).powi(2),
            h_a: a.sqrt() * 1.0001,
            ..d
        }
    }

    /// Refuses a weight or kernel range that is not finite and > 0: a NaN range or weight makes
    /// every query "outside the LUT's support" (or a NaN similarity), far from the setting that
    /// caused it.
    /// beta and gamma must also be > 1, as eq. 9.11/9.12 have them: the thickness (a few
    /// millimetres, against radii of centimetres) and the height (steps of 2 mm, against angle
    /// steps of 0.8 rad) weigh more than their raw numbers, never less.
    pub fn validate(&self) -> Result<(), crate::BadSetting> {
        for (field, value, eq) in [
            ("interp.beta", self.beta, "eq. 9.11"),
            ("interp.gamma", self.gamma, "eq. 9.12"),
        ] {
            if !(value.is_finite() && value > 1.0) {
                return Err(crate::BadSetting {
                    field,
                    rule: format!("finite and > 1 ({eq})").into(),
                    value,
                });
            }
        }
        crate::finite_positive("interp.h_y", self.h_y)?;
        crate::finite_positive("interp.h_a", self.h_a)
    }
}

/// Why a prediction could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InterpError {
    /// No LUT state within the kernel range of the query.
    #[error("state outside the LUT's support: nearest LUT state at similarity {nearest:.3}, kernel range {range:.3}")]
    OutOfSupport {
        /// Similarity of the nearest LUT state.
        nearest: f64,
        /// The kernel range h_y.
        range: f64,
    },
    /// The neighbour states have no transition near this action.
    #[error("no LUT transition near action (height {height:.4} m, local angle {angle_deg:.1} deg) on the {states} neighbouring states")]
    NoTransition {
        /// Height of the action.
        height: f64,
        /// Local angle of the action, degrees.
        angle_deg: f64,
        /// Neighbouring states searched.
        states: usize,
    },
    /// The query has another radius count than the LUT.
    #[error("state has {got} radii, the LUT {expected}")]
    RadiusCount {
        /// Radii of the query.
        got: usize,
        /// Radii of the LUT.
        expected: usize,
    },
}

/// Wendland C2 kernel (unnormalised: the sums of eq. 9.13/9.14 normalise it).
pub fn wendland(s: f64, h: f64) -> f64 {
    let q = s / h;
    if !(0.0..1.0).contains(&q) {
        return 0.0;
    }
    (1.0 - q).powi(4) * (4.0 * q + 1.0)
}

/// Action-kernel weights at or below this (the kernel's peak is 1) count as zero. An action one
/// grid step from an on-grid query sits just inside `h_a` (the range is the step times 1.0001),
/// where the kernel is about 5e-16, not 0. Kept, that dust would stand in for a state's missing
/// transition of the queried action: eq. 9.14 divides by the state's weight sum, so the state's
/// neighbouring actions (45 degrees or 2 mm off) would enter eq. 9.13 at the state's full
/// similarity weight. The shipped table lacks two transitions of state 7. A weight of 1e-9 is
/// reached 0.4 % of the range from its edge, so no real blend between grid actions is lost.
pub const ACTION_WEIGHT_FLOOR: f64 = 1e-9;

/// Eq. 9.11 (reading in the module docs).
pub fn sim_x(a: &DoughShape, b: &DoughShape, beta: f64) -> f64 {
    let r2: f64 = a
        .radii
        .iter()
        .zip(&b.radii)
        .map(|(x, y)| (x - y) * (x - y))
        .sum();
    let h = a.thickness - b.thickness;
    (r2 + beta * h * h).sqrt().sqrt()
}

/// Eq. 9.12 for actions (height m, angle rad).
pub fn sim_a(a: (f64, f64), b: (f64, f64), gamma: f64) -> f64 {
    let dh = a.0 - b.0;
    let da = wrap_angle(a.1 - b.1);
    (gamma * dh * dh + da * da).sqrt().sqrt()
}

/// LUT states near a query, with their kernel weights (eq. 9.13's W terms).
#[derive(Debug, Clone)]
pub struct Neighbours {
    /// (state index, weight), weights > 0.
    pub states: Vec<(usize, f64)>,
    /// The query's radii (local frame: longest first), for [`InterpConfig::change`].
    pub query_radii: Vec<f64>,
}

/// The interpolated transition model T-bar over a LUT.
#[derive(Debug, Clone)]
pub struct Predictor {
    lut: Lut,
    config: InterpConfig,
    /// `table[state][action]`: index of the transition, if simulated.
    table: Vec<Vec<Option<usize>>>,
    /// Per transition: boundary radii along the local directions -k 2pi/N around its centre.
    profiles: Vec<Vec<f64>>,
    /// Grid actions as (height, local angle rad).
    actions: Vec<(f64, f64)>,
}

impl Predictor {
    /// Indexes `lut` for queries.
    pub fn new(lut: Lut, config: InterpConfig) -> Self {
        let na = lut.header.grid.len();
        let mut table = vec![vec![None; na]; lut.states.len()];
        let n = lut.header.n_radii;
        let mut profiles = Vec::with_capacity(lut.transitions.len());
        for (i, t) in lut.transitions.iter().enumerate() {
            table[t.state][t.action] = Some(i);
            let mut r = t.result.clone();
            r.center = [0.0, 0.0];
            profiles.push(if config.smooth_axis {
                resample_smooth(&r, 0.0, n)
            } else {
                resample(&r, 0.0, n)
            });
        }
        let actions = (0..na)
            .map(|a| {
                let (h, deg) = lut.header.grid.action(a);
                (h, deg.to_radians())
            })
            .collect();
        Predictor {
            lut,
            config,
            table,
            profiles,
            actions,
        }
    }

    /// The table.
    pub fn lut(&self) -> &Lut {
        &self.lut
    }

    /// The configuration.
    pub fn config(&self) -> &InterpConfig {
        &self.config
    }

    /// LUT states within `h_y` of chi (the local part of `y`), or why there are none.
    pub fn neighbours(&self, y: &DoughShape) -> Result<Neighbours, InterpError> {
        let n = self.lut.header.n_radii;
        if y.radii.len() != n {
            return Err(InterpError::RadiusCount {
                got: y.radii.len(),
                expected: n,
            });
        }
        let mut states = Vec::new();
        let mut nearest = f64::INFINITY;
        for (i, s) in self.lut.states.iter().enumerate() {
            let d = sim_x(y, s, self.config.beta);
            nearest = nearest.min(d);
            let w = wendland(d, self.config.h_y);
            if w > 0.0 {
                states.push((i, w));
            }
        }
        if states.is_empty() {
            return Err(InterpError::OutOfSupport {
                nearest,
                range: self.config.h_y,
            });
        }
        Ok(Neighbours {
            states,
            query_radii: y.radii.clone(),
        })
    }

    /// Eq. 9.13/9.14 in the local frame: the result of the action (height, local angle rad) on
    /// the state whose neighbours are `nb`, relative to that state's local frame.
    pub fn predict_local(
        &self,
        nb: &Neighbours,
        height: f64,
        angle: f64,
    ) -> Result<DoughShape, InterpError> {
        let n = self.lut.header.n_radii;
        let mut profile = vec![0.0; n];
        let (mut cx, mut cy, mut h, mut wsum) = (0.0, 0.0, 0.0, 0.0);
        let q_radii = &nb.query_radii;
        // The action kernel does not depend on the state: evaluate it once per query.
        let action_weights: Vec<(usize, f64)> = self
            .actions
            .iter()
            .enumerate()
            .map(|(a, &g)| {
                let w = wendland(
                    sim_a((height, angle), g, self.config.gamma),
                    self.config.h_a,
                );
                (a, w)
            })
            .filter(|&(_, w)| w > ACTION_WEIGHT_FLOOR)
            .collect();
        let mut acc = vec![0.0; n];
        for &(s, wy) in &nb.states {
            let start = &self.lut.states[s];
            // Eq. 9.14: T_a(y_i, alpha), the action-kernel average on state i.
            let mut wa_sum = 0.0;
            acc.iter_mut().for_each(|x| *x = 0.0);
            let (mut ax, mut ay, mut ah) = (0.0, 0.0, 0.0);
            for &(a, wa) in &action_weights {
                let Some(t) = self.table[s][a] else { continue };
                wa_sum += wa;
                let r = &self.lut.transitions[t].result;
                if self.config.change {
                    for ((x, p), r0) in acc.iter_mut().zip(&self.profiles[t]).zip(&start.radii) {
                        *x += wa * (p - r0);
                    }
                } else {
                    for (x, p) in acc.iter_mut().zip(&self.profiles[t]) {
                        *x += wa * p;
                    }
                }
                ax += wa * r.center[0];
                ay += wa * r.center[1];
                ah += wa * r.thickness;
            }
            if wa_sum <= 0.0 {
                continue;
            }
            // Eq. 9.13: weight the state's average by its similarity kernel.
            let k = wy / wa_sum;
            for (x, p) in profile.iter_mut().zip(&acc) {
                *x += k * p;
            }
            cx += k * ax;
            cy += k * ay;
            h += k * ah;
            wsum += wy;
        }
        if wsum <= 0.0 {
            return Err(InterpError::NoTransition {
                height,
                angle_deg: angle.to_degrees(),
                states: nb.states.len(),
            });
        }
        let inv = 1.0 / wsum;
        let radii = if self.config.change {
            // A change larger than the ray (a neighbour that shrank far more) cannot leave a
            // negative radius: keep a sliver.
            profile
                .iter()
                .zip(q_radii)
                .map(|(d, r)| (r + d * inv).max(0.05 * r))
                .collect()
        } else {
            profile.into_iter().map(|x| x * inv).collect()
        };
        let blend = DoughShape {
            center: [cx * inv, cy * inv],
            theta: 0.0,
            radii,
            thickness: h * inv,
        };
        Ok(if self.config.smooth_axis {
            canonicalize_refined(blend)
        } else {
            canonicalize(blend)
        })
    }

    /// T-bar(y, alpha) in D (eq. 9.10 around eq. 9.13): project y, interpolate, extend.
    pub fn predict(&self, y: &DoughShape, action: Action) -> Result<DoughShape, InterpError> {
        let nb = self.neighbours(y)?;
        let local = self.predict_local(&nb, action.height, local_angle(action.angle, y.theta))?;
        Ok(extend(y, &local))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lut::{ActionGrid, LutBuilder, LutHeader};

    fn header(n: usize) -> LutHeader {
        LutHeader {
            n_radii: n,
            grid: ActionGrid::default(),
            sim_params: "test".into(),
        }
    }

    #[test]
    fn the_kernel_is_one_at_zero_zero_at_its_range_and_decreasing() {
        assert_eq!(wendland(0.0, 1.0), 1.0);
        assert_eq!(wendland(1.0, 1.0), 0.0);
        assert_eq!(wendland(2.0, 1.0), 0.0);
        let mut last = 1.0;
        for i in 1..100 {
            let w = wendland(i as f64 / 100.0, 1.0);
            assert!(w < last && w > 0.0);
            last = w;
        }
    }

    #[test]
    fn similarity_is_the_square_root_of_the_weighted_distance() {
        let a = DoughShape::disk([0.0, 0.0], 0.05, 4, 0.02);
        let b = DoughShape::disk([0.3, 0.1], 0.06, 4, 0.01);
        // 4 rays 0.01 apart: 4e-4; thickness 0.01 weighted 10: 1e-3; total 1.4e-3.
        let expect = 1.4e-3f64.sqrt().sqrt();
        assert!((sim_x(&a, &b, 10.0) - expect).abs() < 1e-12);
        assert_eq!(sim_x(&a, &a, 10.0), 0.0);
        // Angles wrap: 350 and 10 degrees are 20 degrees apart.
        let d = sim_a((0.01, 350f64.to_radians()), (0.01, 10f64.to_radians()), 1.0);
        assert!((d - 20f64.to_radians().sqrt()).abs() < 1e-12);
    }

    #[test]
    fn a_query_on_a_table_entry_returns_that_entry() {
        let mut b = LutBuilder::new(header(36)).unwrap();
        let s = b
            .add_state(&DoughShape::disk([0.0, 0.0], 0.05, 36, 0.03))
            .unwrap();
        let r = DoughShape::ellipse([0.004, 0.0], 0.09, 0.06, 0.2, 36, 0.015);
        let grid = ActionGrid::default();
        b.add_transition(s, grid.index(2, 1), &r).unwrap();
        // A neighbouring action with another result must not leak into an on-grid query.
        b.add_transition(
            s,
            grid.index(2, 2),
            &DoughShape::disk([0.0, 0.0], 0.07, 36, 0.02),
        )
        .unwrap();
        let lut = b.build();
        let p = Predictor::new(lut.clone(), InterpConfig::default());
        let nb = p
            .neighbours(&DoughShape::disk([0.0, 0.0], 0.05, 36, 0.03))
            .unwrap();
        let out = p.predict_local(&nb, 0.012, 45f64.to_radians()).unwrap();
        // Either end of the long axis may come out as the longest ray, on the 10 degree rays.
        let dth = wrap_angle(out.theta - 0.2).abs();
        assert!(dth.min(PI - dth) < 0.09, "theta {}", out.theta);
        for k in 0..36 {
            let a = out.ray_angle(k);
            assert!((out.radius_at(a) - r.radius_at(a)).abs() < 1e-9);
        }
        assert!((out.center[0] - 0.004).abs() < 1e-12);
        // With smooth_axis the axis is found between those rays (0.2 rad is 11.5 degrees) and the
        // boundary follows the entry's to a fraction of a millimetre.
        let smooth = InterpConfig {
            smooth_axis: true,
            ..InterpConfig::default()
        };
        let p = Predictor::new(lut, smooth);
        let out = p.predict_local(&nb, 0.012, 45f64.to_radians()).unwrap();
        let dth = wrap_angle(out.theta - 0.2).abs();
        assert!(dth.min(PI - dth) < 0.01, "theta {}", out.theta);
        for k in 0..36 {
            let a = out.ray_angle(k);
            assert!(
                (out.radius_at(a) - r.radius_at(a)).abs() < 1e-4,
                "ray {k}: {} vs {}",
                out.radius_at(a),
                r.radius_at(a)
            );
        }
        assert!((out.center[0] - 0.004).abs() < 1e-12);
    }

    #[test]
    fn the_change_variant_adds_the_neighbours_change_to_the_querys_own_shape() {
        // One state, a 50 mm disk, that a pass grows to 60 mm. A 52 mm query: eq. 9.13 predicts
        // the neighbour's result (60 mm), the change variant the query plus its change (62 mm).
        let mut b = LutBuilder::new(header(36)).unwrap();
        let s = b
            .add_state(&DoughShape::disk([0.0, 0.0], 0.05, 36, 0.02))
            .unwrap();
        let grid = ActionGrid::default();
        let grown = DoughShape::disk([0.003, 0.0], 0.06, 36, 0.014);
        b.add_transition(s, grid.index(2, 0), &grown).unwrap();
        let lut = b.build();
        let query = DoughShape::disk([0.0, 0.0], 0.052, 36, 0.02);
        for (change, expect) in [(false, 0.06), (true, 0.062)] {
            let cfg = InterpConfig {
                change,
                ..InterpConfig::default()
            };
            let p = Predictor::new(lut.clone(), cfg);
            let nb = p.neighbours(&query).unwrap();
            let out = p.predict_local(&nb, 0.012, 0.0).unwrap();
            for r in &out.radii {
                assert!(
                    (r - expect).abs() < 1e-9,
                    "change {change}: {r} vs {expect}"
                );
            }
            // The centre offset and the thickness are the neighbour's either way.
            assert!((out.center[0] - 0.003).abs() < 1e-12);
            assert!((out.thickness - 0.014).abs() < 1e-12);
        }
    }

    #[test]
    fn between_two_states_the_prediction_blends_their_results() {
        let mut b = LutBuilder::new(header(36)).unwrap();
        let s0 = b
            .add_state(&DoughShape::disk([0.0, 0.0], 0.05, 36, 0.03))
            .unwrap();
        let s1 = b
            .add_state(&DoughShape::disk([0.0, 0.0], 0.06, 36, 0.03))
            .unwrap();
        b.add_transition(s0, 0, &DoughShape::disk([0.0, 0.0], 0.07, 36, 0.02))
            .unwrap();
        b.add_transition(s1, 0, &DoughShape::disk([0.0, 0.0], 0.09, 36, 0.02))
            .unwrap();
        let p = Predictor::new(b.build(), InterpConfig::default());
        // Equidistant from both: the mean of the two results.
        let q = DoughShape::disk([0.1, 0.0], 0.055, 36, 0.03);
        let out = p
            .predict(
                &q,
                Action {
                    height: 0.008,
                    angle: q.theta,
                },
            )
            .unwrap();
        assert!((out.radii[10] - 0.08).abs() < 1e-9, "{}", out.radii[10]);
        // Nearer s0: nearer its result, and never beyond the range of the two.
        let q = DoughShape::disk([0.0, 0.0], 0.052, 36, 0.03);
        let out = p
            .predict(
                &q,
                Action {
                    height: 0.008,
                    angle: 0.0,
                },
            )
            .unwrap();
        assert!(
            out.radii[3] > 0.07 && out.radii[3] < 0.08,
            "{}",
            out.radii[3]
        );
        assert!((out.center[0] - 0.0).abs() < 1e-12 && (out.center[1] - 0.0).abs() < 1e-12);
    }

    #[test]
    fn a_missing_transition_is_not_filled_in_by_the_states_neighbouring_actions() {
        // Two equally near states. s0 has only the action one angle step from the query's,
        // s1 has the query's own. An on-grid query must take s1's result alone: s0 has no
        // transition of that action, and its neighbour's weight is dust at the kernel's edge.
        let grid = ActionGrid::default();
        let (own, beside) = (grid.index(2, 1), grid.index(2, 2));
        let build = |with_s1: bool| {
            let mut b = LutBuilder::new(header(36)).unwrap();
            let s0 = b
                .add_state(&DoughShape::disk([0.0, 0.0], 0.050, 36, 0.03))
                .unwrap();
            b.add_transition(s0, beside, &DoughShape::disk([0.0, 0.0], 0.09, 36, 0.02))
                .unwrap();
            if with_s1 {
                let s1 = b
                    .add_state(&DoughShape::disk([0.0, 0.0], 0.056, 36, 0.03))
                    .unwrap();
                b.add_transition(s1, own, &DoughShape::disk([0.0, 0.0], 0.07, 36, 0.02))
                    .unwrap();
            }
            Predictor::new(b.build(), InterpConfig::default())
        };
        let (height, angle) = (grid.heights_m[2], grid.angles_deg[1].to_radians());
        let query = DoughShape::disk([0.0, 0.0], 0.053, 36, 0.03);
        let p = build(true);
        let nb = p.neighbours(&query).unwrap();
        assert_eq!(nb.states.len(), 2, "both states are neighbours");
        let out = p.predict_local(&nb, height, angle).unwrap();
        for r in &out.radii {
            assert!((r - 0.07).abs() < 1e-12, "{r}: s0's 0.09 m leaked in");
        }
        // With s0 alone, the action has no transition near it: an error, not s0's neighbour.
        let p = build(false);
        let nb = p.neighbours(&query).unwrap();
        let e = p.predict_local(&nb, height, angle).unwrap_err();
        assert!(matches!(e, InterpError::NoTransition { .. }), "{e}");
        // Between the two grid actions s0's transition is a real neighbour and is used.
        let half = (grid.angles_deg[1] + grid.angles_deg[2]) / 2.0;
        let out = p.predict_local(&nb, height, half.to_radians()).unwrap();
        assert!((out.radii[0] - 0.09).abs() < 1e-12, "{}", out.radii[0]);
    }

    #[test]
    fn the_kernel_fitted_to_the_chapters_grid_is_the_default_and_follows_another_grid() {
        let d = InterpConfig::default();
        let fit = InterpConfig::for_grid(&ActionGrid::default());
        assert!((fit.gamma - d.gamma).abs() < 1e-9 * d.gamma);
        assert!((fit.h_a - d.h_a).abs() < 1e-12);
        // 3 mm and 60 degree steps: an on-grid action's neighbours at the kernel's edge, one
        // between two at the middle of both.
        let grid = ActionGrid {
            heights_m: vec![0.008, 0.011, 0.014],
            angles_deg: (0..6).map(|i| 60.0 * i as f64).collect(),
        };
        let fit = InterpConfig::for_grid(&grid);
        let step = 60f64.to_radians();
        assert!((fit.gamma - (step / 0.003).powi(2)).abs() < 1e-6 * fit.gamma);
        let next_angle = sim_a((0.011, 0.0), (0.011, step), fit.gamma);
        let next_height = sim_a((0.011, 0.0), (0.014, 0.0), fit.gamma);
        for s in [next_angle, next_height] {
            assert!(
                wendland(s, fit.h_a) < ACTION_WEIGHT_FLOOR,
                "{s} vs {}",
                fit.h_a
            );
        }
        let between = sim_a((0.011, 0.0), (0.011, 0.5 * step), fit.gamma);
        assert!(wendland(between, fit.h_a) > 0.01);
    }

    #[test]
    fn beta_and_gamma_are_refused_unless_above_one_as_the_chapter_has_them() {
        assert!(InterpConfig::default().validate().is_ok());
        for (beta, gamma, field) in [
            (1.0, 100.0, "interp.beta"),
            (0.5, 100.0, "interp.beta"),
            (f64::NAN, 100.0, "interp.beta"),
            (10.0, 1.0, "interp.gamma"),
            (10.0, f64::INFINITY, "interp.gamma"),
        ] {
            let c = InterpConfig {
                beta,
                gamma,
                ..InterpConfig::default()
            };
            let e = c.validate().unwrap_err();
            assert_eq!(e.field, field);
            assert!(e.rule.contains("> 1 (eq. 9.1"), "{}", e.rule);
        }
    }

    #[test]
    fn a_state_far_from_every_table_entry_is_out_of_support() {
        let mut b = LutBuilder::new(header(36)).unwrap();
        let s = b
            .add_state(&DoughShape::disk([0.0, 0.0], 0.05, 36, 0.03))
            .unwrap();
        b.add_transition(s, 0, &DoughShape::disk([0.0, 0.0], 0.07, 36, 0.02))
            .unwrap();
        let p = Predictor::new(b.build(), InterpConfig::default());
        let far = DoughShape::disk([0.0, 0.0], 0.15, 36, 0.005);
        assert!(matches!(
            p.neighbours(&far),
            Err(InterpError::OutOfSupport { .. })
        ));
        let near = DoughShape::disk([0.0, 0.0], 0.05, 36, 0.03);
        let e = p
            .predict(
                &near,
                Action {
                    height: 0.02,
                    angle: 2.0,
                },
            )
            .unwrap_err();
        assert!(matches!(e, InterpError::NoTransition { .. }), "{e}");
        let wrong = DoughShape::disk([0.0, 0.0], 0.05, 12, 0.03);
        assert!(matches!(
            p.neighbours(&wrong),
            Err(InterpError::RadiusCount {
                got: 12,
                expected: 36
            })
        ));
    }

    #[test]
    fn the_prediction_turns_and_moves_with_the_state_in_the_plate_frame() {
        // Eq. 9.10: the same chi at another pose and the same local action give the same local
        // result, carried to the new pose.
        let mut b = LutBuilder::new(header(36)).unwrap();
        let e = DoughShape::ellipse([0.0, 0.0], 0.07, 0.05, 0.0, 36, 0.02);
        let s = b.add_state(&e).unwrap();
        let res = DoughShape::ellipse([0.01, 0.002], 0.10, 0.05, 0.0, 36, 0.012);
        b.add_transition(s, ActionGrid::default().index(0, 0), &res)
            .unwrap();
        let p = Predictor::new(b.build(), InterpConfig::default());
        let mut y = e.clone();
        y.center = [0.05, -0.03];
        y.theta = 1.0;
        let out = p
            .predict(
                &y,
                Action {
                    height: 0.008,
                    angle: 1.0,
                },
            )
            .unwrap();
        let (s1, c1) = 1.0f64.sin_cos();
        assert!((out.center[0] - (0.05 + 0.01 * c1 - 0.002 * s1)).abs() < 1e-9);
        assert!((out.center[1] - (-0.03 + 0.01 * s1 + 0.002 * c1)).abs() < 1e-9);
        let dth = wrap_angle(out.theta - 1.0).abs();
        assert!(dth.min(PI - dth) < 1e-9, "theta {}", out.theta);
        assert!((out.radii[0] - 0.10).abs() < 1e-9);
    }
}
