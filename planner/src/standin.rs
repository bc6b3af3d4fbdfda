//! TEST FIXTURE ONLY (feature `test-fixture`): an analytic stand-in for the SPH simulator, to
//! build small LUTs in tests and benchmarks before the SPH LUT exists. It is not physics: a pass
//! flattens the dough toward 1.2 x the pin height (at most 35 % thinner per pass) and stretches the shape affinely, more along
//! the direction of travel than across it, with the area scaled to keep the volume. Never shipped,
//! never used by the `rodyman` commands.

use hw_config::dough::DoughShape;

use crate::interp::sim_x;
use crate::lut::{ActionGrid, Lut, LutBuilder, LutHeader};

/// Result of the pass (height, local angle rad) on `chi` (local frame), in the local frame.
pub fn apply(chi: &DoughShape, height: f64, angle: f64) -> DoughShape {
    let h = chi.thickness;
    // One pass thins the dough by at most 35 %, so it takes several passes to flatten a ball.
    let t = (1.2 * height).max(0.65 * h);
    if 1.2 * height >= h {
        // The pin passes over the dough.
        return chi.local();
    }
    let ratio = h / t;
    let (sa, sc) = (ratio.powf(0.7), ratio.powf(0.3));
    let (s, c) = angle.sin_cos();
    // The dough is pushed ahead of the pin a little.
    let push = 0.05 * (sa - 1.0) * chi.radius_at(angle);
    let n = chi.radii.len();
    let pts: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let p = chi.local().ray_tip(k);
            let (u, v) = (c * p[0] + s * p[1], -s * p[0] + c * p[1]);
            let (u, v) = (sa * u + push, sc * v);
            [c * u - s * v, s * u + c * v]
        })
        .collect();
    // An affine image of a star polygon described again with the same rays.
    let fine: Vec<[f64; 2]> = (0..4 * n)
        .map(|i| {
            let k = i / 4;
            let f = (i % 4) as f64 / 4.0;
            let p = pts[k];
            let q = pts[(k + 1) % n];
            [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]
        })
        .collect();
    // from_polygon cannot fail here: the polygon is the image of a valid state.
    DoughShape::from_polygon(&fine, n, h / (sa * sc)).unwrap_or_else(|_| chi.local())
}

/// A LUT of `n_states` states found breadth-first from `start` with the stand-in model, every
/// action of `grid` simulated on each.
pub fn lut(start: &DoughShape, n_states: usize, grid: &ActionGrid) -> Lut {
    let n = start.radii.len();
    let mut b = LutBuilder::new(LutHeader {
        n_radii: n,
        grid: grid.clone(),
        sim_params: "standin test fixture".into(),
    })
    .unwrap_or_else(|e| panic!("stand-in grid: {e}"));
    let mut states = vec![start.local()];
    let mut i = 0;
    while i < states.len() {
        let chi = states[i].clone();
        let _ = b.add_state(&chi);
        for a in 0..grid.len() {
            let (hgt, deg) = grid.action(a);
            let r = apply(&chi, hgt, deg.to_radians());
            let _ = b.add_transition(i, a, &r);
            if states.len() < n_states && states.iter().all(|s| sim_x(s, &r, 10.0) > 0.12) {
                states.push(r.local());
            }
        }
        i += 1;
    }
    b.build()
}
