//! Turns the measured rolling-pin motion into the passes the dough plant must simulate.
//!
//! The plant does not know the plan: like the real dough, it only feels the pin. It watches the
//! pin's lowest line (pin axis height minus its radius) in the plate frame D; a pass begins when
//! that line comes below the dough's top while over the dough, and ends when the pin lifts off or
//! leaves the dough. The pass is then summarised as what the SPH simulator needs: the straight
//! line travelled, the height the pin held, and the direction of travel.

/// A pass of the pin over the dough, in the plate frame D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pass {
    /// Pin axis (x, y) where contact began.
    pub start: [f64; 2],
    /// Pin axis (x, y) where contact ended.
    pub end: [f64; 2],
    /// Lowest line of the pin above the plate during the pass (median), metres.
    pub height: f64,
    /// Direction of travel from +x of D, radians.
    pub angle: f64,
    /// Samples that made up the pass.
    pub samples: usize,
}

/// Streaming detector of passes.
#[derive(Debug, Clone)]
pub struct PassDetector {
    /// Extra margin above the dough top that still counts as contact (sensor noise), metres.
    contact_margin: f64,
    /// Shortest travel that counts as a pass, metres (filters touching while settling).
    min_travel: f64,
    current: Option<Episode>,
}

#[derive(Debug, Clone)]
struct Episode {
    start: [f64; 2],
    last: [f64; 2],
    heights: Vec<f64>,
}

impl PassDetector {
    /// A detector with the given contact margin and minimum travel.
    pub fn new(contact_margin: f64, min_travel: f64) -> Self {
        PassDetector {
            contact_margin,
            min_travel,
            current: None,
        }
    }

    /// Whether a pass is in progress.
    pub fn in_contact(&self) -> bool {
        self.current.is_some()
    }

    /// Feeds one measurement: pin axis position `xy` and its lowest line `bottom` (D, metres),
    /// whether `xy` is over the dough footprint (grown by the pin radius), and the dough's top
    /// height. Returns a pass when one just ended.
    pub fn update(
        &mut self,
        xy: [f64; 2],
        bottom: f64,
        over_dough: bool,
        dough_top: f64,
    ) -> Option<Pass> {
        let touching = over_dough && bottom < dough_top + self.contact_margin;
        match (&mut self.current, touching) {
            (None, true) => {
                self.current = Some(Episode {
                    start: xy,
                    last: xy,
                    heights: vec![bottom],
                });
                None
            }
            (Some(ep), true) => {
                ep.last = xy;
                ep.heights.push(bottom);
                None
            }
            (Some(_), false) => {
                let ep = self.current.take()?;
                let d = [ep.last[0] - ep.start[0], ep.last[1] - ep.start[1]];
                let travel = d[0].hypot(d[1]);
                if travel < self.min_travel {
                    return None;
                }
                let mut h = ep.heights.clone();
                h.sort_by(|a, b| a.total_cmp(b));
                Some(Pass {
                    start: ep.start,
                    end: ep.last,
                    height: h[h.len() / 2].max(0.0),
                    angle: d[1].atan2(d[0]),
                    samples: h.len(),
                })
            }
            (None, false) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_pass_at_45_degrees_is_reported_once_with_its_height_and_direction() {
        let mut det = PassDetector::new(0.001, 0.02);
        let mut passes = Vec::new();
        // Approach from above, come down to 10 mm over the dough, roll 0.2 m at 45 deg, lift off.
        for i in 0..=400 {
            let s = i as f64 / 400.0;
            let (xy, bottom) = if s < 0.2 {
                ([-0.07, -0.07], 0.06 - 0.25 * s)
            } else if s < 0.8 {
                let t = (s - 0.2) / 0.6 * 0.2 - 0.1;
                ([t / 2f64.sqrt(), t / 2f64.sqrt()], 0.010)
            } else {
                ([0.07, 0.07], 0.010 + 0.25 * (s - 0.8))
            };
            let over = xy[0].hypot(xy[1]) < 0.12;
            if let Some(p) = det.update(xy, bottom, over, 0.03) {
                passes.push(p);
            }
        }
        assert_eq!(passes.len(), 1);
        let p = passes[0];
        assert!((p.height - 0.010).abs() < 1e-9, "height {}", p.height);
        assert!(
            (p.angle - std::f64::consts::FRAC_PI_4).abs() < 1e-6,
            "angle {}",
            p.angle
        );
        assert!(!det.in_contact());
    }

    #[test]
    fn touching_the_dough_without_travelling_is_not_a_pass() {
        let mut det = PassDetector::new(0.001, 0.02);
        assert!(det.update([0.0, 0.0], 0.02, true, 0.03).is_none());
        assert!(det.update([0.005, 0.0], 0.02, true, 0.03).is_none());
        assert!(det.update([0.005, 0.0], 0.05, true, 0.03).is_none());
        assert!(!det.in_contact());
    }

    #[test]
    fn a_pin_moving_beside_the_dough_at_low_height_is_not_a_pass() {
        let mut det = PassDetector::new(0.001, 0.02);
        for i in 0..100 {
            assert!(det
                .update([0.15, -0.1 + 0.002 * i as f64], 0.005, false, 0.03)
                .is_none());
        }
    }
}
