//! The dough state descriptor of eq. 9.1/9.2 (DESIGN.md section 6), shared by perception, the
//! planner and the SPH simulator so that all three describe a shape the same way.
//!
//! A state is the area centroid `(cx, cy)` in the plate frame D, `N` radii from the centroid to the
//! boundary along rays at angles `theta - k 2 pi / N` (clockwise, `k = 0..N`), `theta` the angle of
//! the longest ray from +x of D in (-pi, pi], and the thickness `h`. The boundary between two
//! consecutive ray tips is the straight segment joining them: the shape is the star polygon of the
//! ray tips, and every function here (area, containment, radius at an angle) uses that same
//! polygon, so a state rasterised and described again gives itself back.

use std::f64::consts::PI;

/// Errors building a dough state from outside data.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DoughError {
    /// Fewer than three radii, or more than a state can carry.
    #[error("a dough state needs between 3 and {max} radii, got {got}")]
    BadRadiusCount {
        /// Radii given.
        got: usize,
        /// Largest count allowed.
        max: usize,
    },
    /// A radius or pose value that is negative, NaN or infinite.
    #[error("dough state field `{field}` is not a finite non-negative number: {value}")]
    BadValue {
        /// Name of the field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// The boundary polygon has no area (fewer than 3 points or degenerate).
    #[error("the dough boundary has no area ({points} points)")]
    EmptyBoundary {
        /// Points in the boundary.
        points: usize,
    },
    /// The occupancy grid holds no dough.
    #[error("the occupancy grid holds no dough")]
    EmptyGrid,
}

/// Most radii a state may carry (matches `ipc_schema::MAX_RADII`).
pub const MAX_RADII: usize = 72;
/// The default number of radii (DESIGN.md section 6).
pub const DEFAULT_RADII: usize = 36;

/// A dough state C_Y: chi (radii, longest first) plus centre, angle and thickness. Metres, radians.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DoughShape {
    /// Area centroid (cx, cy) in D.
    pub center: [f64; 2],
    /// Angle of the longest ray from +x of D, in (-pi, pi].
    pub theta: f64,
    /// Radii at angles theta - k 2 pi / N; `radii[0]` is the longest.
    pub radii: Vec<f64>,
    /// Thickness h.
    pub thickness: f64,
}

/// The peak of a periodic sequence, found between its samples: the index `k` of the largest
/// value and the vertex of the parabola through it and its two neighbours, as a shift in samples
/// from `k` towards `k + 1` (within +-0.5; 0 where the three do not bend down). Empty or short
/// sequences give (0, 0).
pub fn periodic_peak(values: &[f64]) -> (usize, f64) {
    let n = values.len();
    let (k, _) =
        values.iter().enumerate().fold(
            (0, f64::NEG_INFINITY),
            |b, (i, &x)| if x > b.1 { (i, x) } else { b },
        );
    if n < 3 {
        return (k, 0.0);
    }
    let (rm, r0, rp) = (values[(k + n - 1) % n], values[k], values[(k + 1) % n]);
    let den = rm - 2.0 * r0 + rp;
    let shift = if den < 0.0 {
        (0.5 * (rm - rp) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    (k, shift)
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let mut x = a.rem_euclid(2.0 * PI);
    if x > PI {
        x -= 2.0 * PI;
    }
    x
}

impl DoughShape {
    /// Checks counts and values of a state that came from outside (a file, a message).
    pub fn validate(&self) -> Result<(), DoughError> {
        let n = self.radii.len();
        if !(3..=MAX_RADII).contains(&n) {
            return Err(DoughError::BadRadiusCount {
                got: n,
                max: MAX_RADII,
            });
        }
        for &r in &self.radii {
            if !r.is_finite() || r < 0.0 {
                return Err(DoughError::BadValue {
                    field: "radii",
                    value: r,
                });
            }
        }
        for (field, v) in [
            ("center.x", self.center[0]),
            ("center.y", self.center[1]),
            ("theta", self.theta),
        ] {
            if !v.is_finite() {
                return Err(DoughError::BadValue { field, value: v });
            }
        }
        if !self.thickness.is_finite() || self.thickness < 0.0 {
            return Err(DoughError::BadValue {
                field: "thickness",
                value: self.thickness,
            });
        }
        Ok(())
    }

    /// A disk of radius `r` at `center` with `n` radii.
    pub fn disk(center: [f64; 2], r: f64, n: usize, thickness: f64) -> Self {
        DoughShape {
            center,
            theta: 0.0,
            radii: vec![r; n],
            thickness,
        }
    }

    /// An ellipse with semi-axes `a >= b`, long axis at `angle` from +x of D, described with `n`
    /// radii (the longest ray lies on the long axis).
    pub fn ellipse(center: [f64; 2], a: f64, b: f64, angle: f64, n: usize, thickness: f64) -> Self {
        let (a, b, angle) = if a >= b {
            (a, b, angle)
        } else {
            (b, a, angle + PI / 2.0)
        };
        let dt = 2.0 * PI / n as f64;
        let radii = (0..n)
            .map(|k| {
                let t = k as f64 * dt; // angle from the long axis
                a * b / ((b * t.cos()).powi(2) + (a * t.sin()).powi(2)).sqrt()
            })
            .collect();
        DoughShape {
            center,
            theta: wrap_angle(angle),
            radii,
            thickness,
        }
    }

    /// The default dough: a ball of `volume` m^3 seen from above as a disk of its radius.
    pub fn ball(volume: f64, n: usize) -> Self {
        let r = (3.0 * volume / (4.0 * PI)).cbrt();
        DoughShape::disk([0.0, 0.0], r, n, 2.0 * r)
    }

    /// Number of radii N.
    pub fn n(&self) -> usize {
        self.radii.len()
    }

    /// Angle between consecutive rays.
    pub fn ray_step(&self) -> f64 {
        2.0 * PI / self.radii.len() as f64
    }

    /// Absolute angle (in D) of ray `k`.
    pub fn ray_angle(&self, k: usize) -> f64 {
        wrap_angle(self.theta - k as f64 * self.ray_step())
    }

    /// Tip of ray `k` in D.
    pub fn ray_tip(&self, k: usize) -> [f64; 2] {
        let a = self.theta - k as f64 * self.ray_step();
        let r = self.radii[k];
        [self.center[0] + r * a.cos(), self.center[1] + r * a.sin()]
    }

    /// The boundary polygon (the ray tips, clockwise).
    pub fn boundary(&self) -> Vec<[f64; 2]> {
        (0..self.n()).map(|k| self.ray_tip(k)).collect()
    }

    /// Area of the star polygon.
    pub fn area(&self) -> f64 {
        let n = self.n();
        let s = self.ray_step().sin();
        (0..n)
            .map(|k| 0.5 * self.radii[k] * self.radii[(k + 1) % n] * s)
            .sum()
    }

    /// Volume, taking the dough as a slab of its thickness.
    pub fn volume(&self) -> f64 {
        self.area() * self.thickness
    }

    /// Distance from the centre to the boundary along the absolute direction `angle` (in D).
    pub fn radius_at(&self, angle: f64) -> f64 {
        let n = self.n();
        let dt = self.ray_step();
        // Clockwise angle from ray 0 to the direction, in [0, 2 pi).
        let from0 = (self.theta - angle).rem_euclid(2.0 * PI);
        let k = ((from0 / dt).floor() as usize).min(n - 1);
        let phi = from0 - k as f64 * dt;
        let (r0, r1) = (self.radii[k], self.radii[(k + 1) % n]);
        let den = r0 * phi.sin() + r1 * (dt - phi).sin();
        if den <= 0.0 {
            return 0.0;
        }
        r0 * r1 * dt.sin() / den
    }

    /// Whether point `p` of D lies inside the shape.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        let d = [p[0] - self.center[0], p[1] - self.center[1]];
        let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
        if dist == 0.0 {
            return self.radii.iter().any(|&r| r > 0.0);
        }
        dist <= self.radius_at(d[1].atan2(d[0]))
    }

    /// chi of eq. 9.10: the same radii at centre 0 and angle 0 (the local frame of the LUT).
    pub fn local(&self) -> DoughShape {
        DoughShape {
            center: [0.0, 0.0],
            theta: 0.0,
            radii: self.radii.clone(),
            thickness: self.thickness,
        }
    }

    /// Describes the star polygon of `boundary` (any orientation) seen from its area centroid.
    ///
    /// The longest ray points to the boundary vertex farthest from the centroid; the radii are the
    /// farthest crossing of each ray with the boundary (the outer contour), so a non-convex blob
    /// keeps its outer extent.
    pub fn from_polygon(
        boundary: &[[f64; 2]],
        n: usize,
        thickness: f64,
    ) -> Result<DoughShape, DoughError> {
        if !(3..=MAX_RADII).contains(&n) {
            return Err(DoughError::BadRadiusCount {
                got: n,
                max: MAX_RADII,
            });
        }
        let m = boundary.len();
        if m < 3 {
            return Err(DoughError::EmptyBoundary { points: m });
        }
        // Shoelace area and centroid; the sign tells the orientation, which does not matter here.
        let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
        for i in 0..m {
            let p = boundary[i];
            let q = boundary[(i + 1) % m];
            let c = p[0] * q[1] - q[0] * p[1];
            a2 += c;
            cx += (p[0] + q[0]) * c;
            cy += (p[1] + q[1]) * c;
        }
        if a2.abs() < 1e-18 || !a2.is_finite() {
            return Err(DoughError::EmptyBoundary { points: m });
        }
        let center = [cx / (3.0 * a2), cy / (3.0 * a2)];
        let (mut best, mut theta) = (-1.0, 0.0);
        for p in boundary {
            let d = (p[0] - center[0]).hypot(p[1] - center[1]);
            if d > best {
                best = d;
                theta = (p[1] - center[1]).atan2(p[0] - center[0]);
            }
        }
        let theta = wrap_angle(theta);
        let dt = 2.0 * PI / n as f64;
        let radii = (0..n)
            .map(|k| farthest_crossing(boundary, center, theta - k as f64 * dt))
            .collect();
        Ok(DoughShape {
            center,
            theta,
            radii,
            thickness,
        })
    }

    /// Describes the dough in an occupancy grid (values in [0, 1], 0.5 is the boundary), with
    /// sub-cell accuracy: the centroid is the occupancy-weighted mean of the cells, each radius the
    /// outermost 0.5 crossing of the bilinearly interpolated field along its ray, and the longest
    /// ray is searched on a fine fan of rays and refined by a parabola through the best three.
    pub fn from_grid(
        grid: &ScalarGrid,
        n: usize,
        thickness: f64,
    ) -> Result<DoughShape, DoughError> {
        if !(3..=MAX_RADII).contains(&n) {
            return Err(DoughError::BadRadiusCount {
                got: n,
                max: MAX_RADII,
            });
        }
        let (mut m, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let v = grid.get(i, j).clamp(0.0, 1.0) as f64;
                if v > 0.0 {
                    let [x, y] = grid.cell_center(i, j);
                    m += v;
                    sx += v * x;
                    sy += v * y;
                }
            }
        }
        if m <= 0.0 {
            return Err(DoughError::EmptyGrid);
        }
        let center = [sx / m, sy / m];
        const FAN: usize = 1440;
        let fan: Vec<f64> = (0..FAN)
            .map(|i| grid.outer_crossing(center, 2.0 * PI * i as f64 / FAN as f64))
            .collect();
        let (ib, shift) = periodic_peak(&fan);
        let theta = wrap_angle(2.0 * PI * (ib as f64 + shift) / FAN as f64);
        let dt = 2.0 * PI / n as f64;
        let mut radii: Vec<f64> = (0..n)
            .map(|k| grid.outer_crossing(center, theta - k as f64 * dt))
            .collect();
        // The refined longest ray can land a hair short of a neighbour sampled on the fan; the
        // convention is that radii[0] is the longest, so keep it so.
        let longest = radii.iter().cloned().fold(0.0, f64::max);
        radii[0] = longest;
        Ok(DoughShape {
            center,
            theta,
            radii,
            thickness,
        })
    }

    /// Rasterises the shape into `grid` as exact-ish coverage (`samples` x `samples` sub-samples
    /// per cell), the inverse of [`DoughShape::from_grid`].
    pub fn rasterize(&self, grid: &mut ScalarGrid, samples: usize) {
        let s = samples.max(1);
        let rmax = self.radii.iter().cloned().fold(0.0, f64::max);
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let [x, y] = grid.cell_center(i, j);
                let d = (x - self.center[0]).hypot(y - self.center[1]);
                let v = if d > rmax + grid.cell {
                    0.0
                } else {
                    let mut hits = 0usize;
                    for sj in 0..s {
                        for si in 0..s {
                            let px = x + grid.cell * ((si as f64 + 0.5) / s as f64 - 0.5);
                            let py = y + grid.cell * ((sj as f64 + 0.5) / s as f64 - 0.5);
                            if self.contains([px, py]) {
                                hits += 1;
                            }
                        }
                    }
                    hits as f32 / (s * s) as f32
                };
                grid.set(i, j, v);
            }
        }
    }
}

/// Farthest distance from `c` along direction `angle` at which the ray crosses `poly`'s edges.
fn farthest_crossing(poly: &[[f64; 2]], c: [f64; 2], angle: f64) -> f64 {
    let d = [angle.cos(), angle.sin()];
    let m = poly.len();
    let mut best = 0.0f64;
    for i in 0..m {
        let p = [poly[i][0] - c[0], poly[i][1] - c[1]];
        let q = [poly[(i + 1) % m][0] - c[0], poly[(i + 1) % m][1] - c[1]];
        let e = [q[0] - p[0], q[1] - p[1]];
        // Solve t d = p + s e for t >= 0, s in [0, 1].
        let den = d[0] * (-e[1]) - d[1] * (-e[0]);
        if den.abs() < 1e-15 {
            continue;
        }
        let t = (p[0] * (-e[1]) - p[1] * (-e[0])) / den;
        let s = (d[0] * p[1] - d[1] * p[0]) / den;
        if t >= 0.0 && (-1e-12..=1.0 + 1e-12).contains(&s) {
            best = best.max(t);
        }
    }
    best
}

/// A scalar field on a regular grid over the plate (occupancy, coverage, depth), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarGrid {
    /// x of the lower-left corner of cell (0, 0), in D.
    pub x0: f64,
    /// y of the lower-left corner of cell (0, 0), in D.
    pub y0: f64,
    /// Cell side, metres.
    pub cell: f64,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Values, `data[j * nx + i]`.
    pub data: Vec<f32>,
}

impl ScalarGrid {
    /// A zero grid covering `[x0, x0 + nx cell] x [y0, y0 + ny cell]`.
    pub fn new(x0: f64, y0: f64, cell: f64, nx: usize, ny: usize) -> Self {
        ScalarGrid {
            x0,
            y0,
            cell,
            nx,
            ny,
            data: vec![0.0; nx * ny],
        }
    }

    /// A zero grid centred on D's origin covering `width x height` metres.
    pub fn centered(width: f64, height: f64, cell: f64) -> Self {
        let nx = (width / cell).round() as usize;
        let ny = (height / cell).round() as usize;
        ScalarGrid::new(
            -0.5 * nx as f64 * cell,
            -0.5 * ny as f64 * cell,
            cell,
            nx,
            ny,
        )
    }

    /// Value of cell (i, j).
    pub fn get(&self, i: usize, j: usize) -> f32 {
        self.data[j * self.nx + i]
    }

    /// Sets cell (i, j).
    pub fn set(&mut self, i: usize, j: usize, v: f32) {
        self.data[j * self.nx + i] = v;
    }

    /// Centre of cell (i, j) in D.
    pub fn cell_center(&self, i: usize, j: usize) -> [f64; 2] {
        [
            self.x0 + (i as f64 + 0.5) * self.cell,
            self.y0 + (j as f64 + 0.5) * self.cell,
        ]
    }

    /// Bilinear interpolation between cell centres; 0 outside the grid.
    pub fn sample(&self, p: [f64; 2]) -> f64 {
        let fx = (p[0] - self.x0) / self.cell - 0.5;
        let fy = (p[1] - self.y0) / self.cell - 0.5;
        let i0 = fx.floor();
        let j0 = fy.floor();
        let (tx, ty) = (fx - i0, fy - j0);
        let at = |i: f64, j: f64| -> f64 {
            if i < 0.0 || j < 0.0 || i >= self.nx as f64 || j >= self.ny as f64 {
                0.0
            } else {
                self.get(i as usize, j as usize) as f64
            }
        };
        let v00 = at(i0, j0);
        let v10 = at(i0 + 1.0, j0);
        let v01 = at(i0, j0 + 1.0);
        let v11 = at(i0 + 1.0, j0 + 1.0);
        (v00 * (1.0 - tx) + v10 * tx) * (1.0 - ty) + (v01 * (1.0 - tx) + v11 * tx) * ty
    }

    /// Outermost distance from `c` along `angle` where the interpolated field falls through 0.5.
    pub fn outer_crossing(&self, c: [f64; 2], angle: f64) -> f64 {
        let d = [angle.cos(), angle.sin()];
        let step = 0.25 * self.cell;
        let reach = ((self.nx as f64).hypot(self.ny as f64) + 2.0) * self.cell;
        let steps = (reach / step).ceil() as usize;
        let mut last = 0.0;
        let mut prev = self.sample(c);
        for s in 1..=steps {
            let t = s as f64 * step;
            let v = self.sample([c[0] + t * d[0], c[1] + t * d[1]]);
            if prev >= 0.5 && v < 0.5 {
                // Linear interpolation of the crossing inside this step.
                last = t - step + step * (prev - 0.5) / (prev - v);
            }
            prev = v;
        }
        last
    }

    /// Area of cells weighted by their value, m^2.
    pub fn weighted_area(&self) -> f64 {
        self.data
            .iter()
            .map(|&v| v.clamp(0.0, 1.0) as f64)
            .sum::<f64>()
            * self.cell
            * self.cell
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peak_of_sampled_parabolas_is_their_vertex_also_across_the_wrap() {
        // f(i) = 10 - (i - v)^2 sampled on 0..8: the vertex v comes back exactly.
        let f = |v: f64| {
            (0..8)
                .map(|i| 10.0 - (i as f64 - v).powi(2))
                .collect::<Vec<_>>()
        };
        let (k, s) = periodic_peak(&f(3.3));
        assert_eq!(k, 3);
        assert!((s - 0.3).abs() < 1e-12, "{s}");
        // Periodic: a peak 0.2 samples before sample 0 sits between samples 7 and 0.
        let wrapped: Vec<f64> = (0..8)
            .map(|i| {
                let d = (i as f64 + 0.2 + 4.0).rem_euclid(8.0) - 4.0;
                10.0 - d * d
            })
            .collect();
        let (k, s) = periodic_peak(&wrapped);
        assert_eq!(k, 0);
        assert!((s + 0.2).abs() < 1e-12, "{s}");
        // Flat or too short: no shift.
        assert_eq!(periodic_peak(&[1.0; 5]), (0, 0.0));
        assert_eq!(periodic_peak(&[1.0, 2.0]), (1, 0.0));
        assert_eq!(periodic_peak(&[]), (0, 0.0));
    }

    #[test]
    fn a_disk_has_equal_radii_and_the_disk_area() {
        let d = DoughShape::disk([0.01, -0.02], 0.1, 36, 0.01);
        let exact = PI * 0.01;
        // The star polygon of 36 tips under-covers the circle by sin(x)/x of the sector angle.
        let polygon = 0.5 * 36.0 * 0.01 * (2.0 * PI / 36.0).sin();
        assert!((d.area() - polygon).abs() < 1e-12);
        assert!((d.area() - exact).abs() / exact < 0.006);
        for k in 0..36 {
            assert!((d.radius_at(d.ray_angle(k)) - 0.1).abs() < 1e-12);
        }
    }

    #[test]
    fn ellipse_radii_match_the_polar_equation_and_theta_is_the_long_axis() {
        let (a, b, ang) = (0.15, 0.08, 0.6);
        let e = DoughShape::ellipse([0.0, 0.0], a, b, ang, 36, 0.01);
        assert!((e.radii[0] - a).abs() < 1e-12);
        assert!((e.theta - ang).abs() < 1e-12);
        // Ray 9 (90 degrees clockwise of the long axis) is the short semi-axis.
        assert!((e.radii[9] - b).abs() < 1e-12);
        // A point on the true ellipse at 30 degrees from the long axis lies on the boundary
        // within the chord error of the 10-degree polygon.
        let t: f64 = -30f64.to_radians();
        let r = a * b / ((b * t.cos()).powi(2) + (a * t.sin()).powi(2)).sqrt();
        assert!((e.radius_at(ang + t) - r).abs() < 1e-12, "on a ray tip");
    }

    #[test]
    fn polygon_description_recovers_a_rotated_offset_ellipse() {
        let (a, b, ang): (f64, f64, f64) = (0.12, 0.07, -2.0);
        let c = [0.03, 0.01];
        let fine: Vec<[f64; 2]> = (0..4000)
            .map(|i| {
                let t = 2.0 * PI * i as f64 / 4000.0;
                let (x, y) = (a * t.cos(), b * t.sin());
                [
                    c[0] + x * ang.cos() - y * ang.sin(),
                    c[1] + x * ang.sin() + y * ang.cos(),
                ]
            })
            .collect();
        let s = DoughShape::from_polygon(&fine, 36, 0.01).unwrap();
        assert!((s.center[0] - c[0]).abs() < 1e-6 && (s.center[1] - c[1]).abs() < 1e-6);
        // Either end of the long axis is a longest ray.
        let dth = wrap_angle(s.theta - ang).abs();
        assert!(dth.min(PI - dth) < 2e-3, "theta {} vs {}", s.theta, ang);
        assert!((s.radii[0] - a).abs() < 1e-6);
        assert!((s.radii[18] - a).abs() < 1e-5);
        assert!((s.radii[9] - b).abs() < 1e-5);
    }

    #[test]
    fn rasterised_state_described_from_the_grid_gives_itself_back() {
        let e = DoughShape::ellipse([0.02, -0.01], 0.11, 0.075, 0.4, 36, 0.01);
        let mut g = ScalarGrid::centered(0.40, 0.30, 0.001);
        e.rasterize(&mut g, 4);
        let back = DoughShape::from_grid(&g, 36, 0.01).unwrap();
        assert!((back.center[0] - 0.02).abs() < 2e-4);
        assert!((back.center[1] + 0.01).abs() < 2e-4);
        let dth = wrap_angle(back.theta - 0.4).abs();
        assert!(dth.min(PI - dth) < 0.02, "theta {}", back.theta);
        let rms = (0..36)
            .map(|k| {
                let a = back.ray_angle(k);
                (back.radii[k] - e.radius_at(a)).powi(2)
            })
            .sum::<f64>()
            / 36.0;
        assert!(rms.sqrt() < 3e-4, "radius rms {}", rms.sqrt());
        assert!((g.weighted_area() - e.area()).abs() / e.area() < 0.01);
    }

    #[test]
    fn validation_names_the_bad_field() {
        let mut s = DoughShape::disk([0.0, 0.0], 0.05, 36, 0.01);
        s.radii[3] = f64::NAN;
        assert!(matches!(
            s.validate(),
            Err(DoughError::BadValue { field: "radii", .. })
        ));
        let s = DoughShape::disk([0.0, 0.0], 0.05, 2, 0.01);
        assert!(matches!(
            s.validate(),
            Err(DoughError::BadRadiusCount { got: 2, .. })
        ));
        assert!(DoughShape::from_grid(&ScalarGrid::new(0.0, 0.0, 0.01, 4, 4), 36, 0.0).is_err());
        assert!(DoughShape::from_polygon(&[[0.0, 0.0], [1.0, 0.0]], 36, 0.0).is_err());
    }
}
