//! The cost of eq. 9.6/9.7 and the IoU with the target, on an occupancy grid of the plate.
//!
//! A cell of the plate grid is occupied by a shape when its centre lies inside the shape's star
//! polygon (the boundary convention of `hw_config::dough`). Cells are counted by scanlines: each
//! row's crossings with the polygon edges give the occupied spans, and the target's spans are
//! computed once, so one cost costs O(rows x N) instead of O(cells) point tests. The search calls
//! this for every candidate action, which is why it must be cheap.
//!
//! V(q) = 1 - (|A(q) & A(G)| - kappa |A(q) & !A(G)|) / |A(G)|, clamped to [0, 1] and saturated to
//! 0 below `saturation` (0.1: about 90 % of the target covered, the chapter's recommendation).

use hw_config::dough::DoughShape;
use hw_config::plate::PlateConfig;

/// Grid and weights of the cost.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CostConfig {
    /// Cell side of the occupancy grid, metres.
    pub cell: f64,
    /// Penalty kappa of eq. 9.7 for dough outside the target.
    pub kappa: f64,
    /// Costs below this are reported as 0 (the target counts as reached).
    pub saturation: f64,
}

impl Default for CostConfig {
    fn default() -> Self {
        CostConfig {
            cell: 0.002,
            kappa: 0.5,
            saturation: 0.1,
        }
    }
}

impl CostConfig {
    /// Refuses a grid, kappa or saturation [`CostModel::new`] cannot use, by field. The
    /// saturation is a cost (in [0, 1]) below which the target counts as reached: NaN would
    /// never reach it, and 1 or more would call any overlap reached.
    pub fn validate(&self) -> Result<(), crate::BadSetting> {
        crate::finite_positive("cost.cell", self.cell)?;
        if self.cell > 0.05 {
            return Err(crate::BadSetting {
                field: "cost.cell",
                rule: "at most 0.05 m".into(),
                value: self.cell,
            });
        }
        crate::finite_non_negative("cost.kappa", self.kappa)?;
        if !(self.saturation >= 0.0 && self.saturation < 1.0) {
            return Err(crate::BadSetting {
                field: "cost.saturation",
                rule: "in [0, 1)".into(),
                value: self.saturation,
            });
        }
        Ok(())
    }
}

/// Cost and overlap of one state against the target.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Cost {
    /// Eq. 9.6 clamped to [0, 1], before saturation: what the search ranks by.
    pub raw: f64,
    /// Eq. 9.6 with the saturation below the threshold: 0 means the target is reached.
    pub value: f64,
    /// Intersection over union with the target.
    pub iou: f64,
    /// Occupied cells inside the target.
    pub inside: usize,
    /// Occupied cells outside the target.
    pub outside: usize,
}

/// Occupied spans `[i0, i1)` of one grid row.
type Spans = Vec<(i32, i32)>;

/// The target rasterised once on the plate grid; evaluates the cost of candidate states.
#[derive(Debug, Clone)]
pub struct CostModel {
    config: CostConfig,
    x0: f64,
    y0: f64,
    nx: i32,
    ny: i32,
    target: DoughShape,
    target_rows: Vec<Spans>,
    target_cells: usize,
}

/// Errors building a cost model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CostError {
    /// Cell size or kappa unusable.
    #[error("cost configuration: {0}")]
    BadConfig(String),
    /// The target covers no cell of the plate grid.
    #[error("the target covers no cell of the plate grid")]
    EmptyTarget,
}

impl CostModel {
    /// A model for `target` on the plate `plate`.
    pub fn new(
        plate: &PlateConfig,
        target: &DoughShape,
        config: CostConfig,
    ) -> Result<Self, CostError> {
        if !(config.cell > 0.0 && config.cell.is_finite()) || config.cell > 0.05 {
            return Err(CostError::BadConfig(format!("cell {} m", config.cell)));
        }
        if !(config.kappa >= 0.0 && config.kappa.is_finite()) {
            return Err(CostError::BadConfig(format!("kappa {}", config.kappa)));
        }
        // The rest of the settings by field (cell and kappa keep their messages above).
        config
            .validate()
            .map_err(|e| CostError::BadConfig(e.to_string()))?;
        let nx = (plate.width / config.cell).round() as i32;
        let ny = (plate.height / config.cell).round() as i32;
        let mut m = CostModel {
            x0: -0.5 * nx as f64 * config.cell,
            y0: -0.5 * ny as f64 * config.cell,
            nx,
            ny,
            config,
            target: target.clone(),
            target_rows: Vec::new(),
            target_cells: 0,
        };
        let mut rows = vec![Spans::new(); ny as usize];
        m.for_each_row(target, |j, spans| rows[j] = spans.to_vec());
        m.target_cells = rows
            .iter()
            .flat_map(|r| r.iter())
            .map(|(a, b)| (b - a) as usize)
            .sum();
        m.target_rows = rows;
        if m.target_cells == 0 {
            return Err(CostError::EmptyTarget);
        }
        Ok(m)
    }

    /// The configuration.
    pub fn config(&self) -> &CostConfig {
        &self.config
    }

    /// The target shape.
    pub fn target(&self) -> &DoughShape {
        &self.target
    }

    /// Area of the target on the grid, m^2.
    pub fn target_area(&self) -> f64 {
        self.target_cells as f64 * self.config.cell * self.config.cell
    }

    /// Cost and IoU of `q` (eq. 9.6/9.7).
    pub fn cost(&self, q: &DoughShape) -> Cost {
        let (mut inside, mut occupied) = (0usize, 0usize);
        self.for_each_row(q, |j, spans| {
            for &(a, b) in spans {
                occupied += (b - a) as usize;
                for &(ta, tb) in &self.target_rows[j] {
                    let (lo, hi) = (a.max(ta), b.min(tb));
                    if hi > lo {
                        inside += (hi - lo) as usize;
                    }
                }
            }
        });
        let outside = occupied - inside;
        let g = self.target_cells as f64;
        let raw = (1.0 - (inside as f64 - self.config.kappa * outside as f64) / g).clamp(0.0, 1.0);
        let value = if raw < self.config.saturation {
            0.0
        } else {
            raw
        };
        let union = occupied + self.target_cells - inside;
        Cost {
            raw,
            value,
            iou: inside as f64 / union as f64,
            inside,
            outside,
        }
    }

    /// Calls `f(row, spans)` for every grid row the shape occupies, with that row's occupied
    /// cell spans (cell centres inside the polygon, even-odd rule).
    fn for_each_row(&self, s: &DoughShape, mut f: impl FnMut(usize, &[(i32, i32)])) {
        let n = s.radii.len();
        if n < 3 {
            return;
        }
        let tips = s.boundary();
        let (mut ymin, mut ymax) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in &tips {
            ymin = ymin.min(p[1]);
            ymax = ymax.max(p[1]);
        }
        let c = self.config.cell;
        let j0 = (((ymin - self.y0) / c - 0.5).ceil() as i32).max(0);
        let j1 = (((ymax - self.y0) / c - 0.5).floor() as i32).min(self.ny - 1);
        let mut xs: Vec<f64> = Vec::with_capacity(8);
        let mut spans: Vec<(i32, i32)> = Vec::with_capacity(4);
        for j in j0..=j1 {
            let yc = self.y0 + (j as f64 + 0.5) * c;
            xs.clear();
            for k in 0..n {
                let p = tips[k];
                let q = tips[(k + 1) % n];
                if (p[1] <= yc && yc < q[1]) || (q[1] <= yc && yc < p[1]) {
                    xs.push(p[0] + (yc - p[1]) * (q[0] - p[0]) / (q[1] - p[1]));
                }
            }
            xs.sort_by(|a, b| a.total_cmp(b));
            spans.clear();
            for pair in xs.chunks_exact(2) {
                // Cells whose centre x0 + (i + 0.5) c lies in [xa, xb).
                let ia = (((pair[0] - self.x0) / c - 0.5).ceil() as i32).clamp(0, self.nx);
                let ib = (((pair[1] - self.x0) / c - 0.5).ceil() as i32).clamp(0, self.nx);
                if ib > ia {
                    spans.push((ia, ib));
                }
            }
            if !spans.is_empty() {
                f(j as usize, &spans);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Independent reference: test every cell centre with `DoughShape::contains`.
    fn brute(
        plate: &PlateConfig,
        cfg: &CostConfig,
        q: &DoughShape,
        g: &DoughShape,
    ) -> (usize, usize, usize) {
        let nx = (plate.width / cfg.cell).round() as i32;
        let ny = (plate.height / cfg.cell).round() as i32;
        let (x0, y0) = (-0.5 * nx as f64 * cfg.cell, -0.5 * ny as f64 * cfg.cell);
        let (mut inside, mut outside, mut target) = (0, 0, 0);
        for j in 0..ny {
            for i in 0..nx {
                let p = [
                    x0 + (i as f64 + 0.5) * cfg.cell,
                    y0 + (j as f64 + 0.5) * cfg.cell,
                ];
                let (a, b) = (q.contains(p), g.contains(p));
                target += b as usize;
                if a && b {
                    inside += 1;
                } else if a {
                    outside += 1;
                }
            }
        }
        (inside, outside, target)
    }

    #[test]
    fn scanline_counts_match_point_tests_on_every_cell() {
        let plate = PlateConfig::default();
        let cfg = CostConfig::default();
        let g = DoughShape::ellipse([0.01, -0.005], 0.12, 0.08, 0.4, 36, 0.01);
        let m = CostModel::new(&plate, &g, cfg.clone()).unwrap();
        let mut q = DoughShape::ellipse([-0.02, 0.01], 0.10, 0.06, -1.1, 36, 0.01);
        // A dented, non-convex shape too.
        q.radii[7] *= 0.4;
        for q in [q, DoughShape::disk([0.1, 0.0], 0.07, 36, 0.01)] {
            let c = m.cost(&q);
            let (i, o, t) = brute(&plate, &cfg, &q, &g);
            // A cell centre lying exactly on an edge may go either way: allow a handful.
            assert!(c.inside.abs_diff(i) <= 3, "{} vs {}", c.inside, i);
            assert!(c.outside.abs_diff(o) <= 3, "{} vs {}", c.outside, o);
            assert!(m.target_cells.abs_diff(t) <= 3);
        }
    }

    #[test]
    fn a_concentric_smaller_disk_costs_one_minus_the_area_ratio() {
        let plate = PlateConfig::default();
        let g = DoughShape::disk([0.0, 0.0], 0.1, 36, 0.01);
        let m = CostModel::new(
            &plate,
            &g,
            CostConfig {
                cell: 0.0005,
                ..Default::default()
            },
        )
        .unwrap();
        let c = m.cost(&DoughShape::disk([0.0, 0.0], 0.06, 36, 0.01));
        assert!((c.raw - (1.0 - 0.36)).abs() < 0.005, "{}", c.raw);
        assert_eq!(c.outside, 0);
        assert!((c.iou - 0.36).abs() < 0.005);
    }

    #[test]
    fn dough_outside_the_target_is_penalised_by_kappa() {
        let plate = PlateConfig::default();
        let g = DoughShape::disk([0.0, 0.0], 0.05, 36, 0.01);
        let q = DoughShape::disk([0.0, 0.0], 0.07, 36, 0.01);
        let cfg = CostConfig {
            cell: 0.0005,
            kappa: 0.25,
            saturation: 0.1,
        };
        let c = CostModel::new(&plate, &g, cfg).unwrap().cost(&q);
        // Everything of the target covered; the ring outside is (0.07^2 - 0.05^2) / 0.05^2 = 0.96
        // target areas, each cell costing kappa.
        assert!((c.raw - 0.25 * 0.96).abs() < 0.01, "{}", c.raw);
        assert!((c.iou - 0.25 / 0.49).abs() < 0.01);
    }

    #[test]
    fn a_cost_below_the_saturation_threshold_is_zero() {
        let plate = PlateConfig::default();
        let g = DoughShape::disk([0.0, 0.0], 0.1, 36, 0.01);
        let m = CostModel::new(&plate, &g, CostConfig::default()).unwrap();
        let c = m.cost(&DoughShape::disk(
            [0.0, 0.0],
            0.1 * (0.95f64).sqrt(),
            36,
            0.01,
        ));
        assert!(c.raw > 0.0 && c.raw < 0.1);
        assert_eq!(c.value, 0.0);
        let far = m.cost(&DoughShape::disk([0.0, 0.0], 0.03, 36, 0.01));
        assert_eq!(far.value, far.raw);
        assert!((far.raw - (1.0 - 0.09)).abs() < 0.02);
    }

    #[test]
    fn an_unusable_grid_or_a_target_off_the_plate_is_refused() {
        let plate = PlateConfig::default();
        let g = DoughShape::disk([0.0, 0.0], 0.1, 36, 0.01);
        assert!(CostModel::new(
            &plate,
            &g,
            CostConfig {
                cell: 0.0,
                ..Default::default()
            }
        )
        .is_err());
        assert!(CostModel::new(
            &plate,
            &g,
            CostConfig {
                kappa: f64::NAN,
                ..Default::default()
            }
        )
        .is_err());
        // A saturation that is not a cost in [0, 1) is refused by name here too.
        let e = CostModel::new(
            &plate,
            &g,
            CostConfig {
                saturation: f64::NAN,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("cost.saturation must be in [0, 1)"),
            "{e}"
        );
        let off = DoughShape::disk([5.0, 5.0], 0.1, 36, 0.01);
        assert_eq!(
            CostModel::new(&plate, &off, CostConfig::default()).unwrap_err(),
            CostError::EmptyTarget
        );
    }
}
