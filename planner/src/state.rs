//! The configuration spaces C_X and C_Y (eq. 9.1/9.2) and the change of frame of eq. 9.10.
//!
//! The LUT knows only chi, the shape seen from its own centroid with its longest ray on +x (the
//! local frame). A prediction for a state y of C_Y and an action phi in the plate frame D is made
//! in that local frame (projection: drop centre and theta, turn phi into phi - theta) and carried
//! back to D (extension: rotate the predicted centre offset by theta, add the centre, add theta to
//! the predicted angle, and re-canonicalise so `radii[0]` stays the longest ray).

use std::f64::consts::PI;

use hw_config::dough::{periodic_peak, wrap_angle, DoughShape};

/// A rolling action of eq. 9.8 in the plate frame D: the pin at `height` above the plate travels
/// in direction `angle` (radians from +x of D) through the dough's area centroid, its axis
/// perpendicular to that direction, so the dough is stretched along `angle`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Action {
    /// Pin height delta above the plate, metres.
    pub height: f64,
    /// Direction of travel phi, radians in D.
    pub angle: f64,
}

/// The local action angle of eq. 9.10, phi - theta, in [0, 2 pi).
pub fn local_angle(phi: f64, theta: f64) -> f64 {
    (phi - theta).rem_euclid(2.0 * PI)
}

/// Rotates the radii so that `radii[0]` is the longest, moving theta with them (a state that came
/// out of an average or a simulation keeps the C_Y convention). Ties keep the lowest index.
pub fn canonicalize(mut s: DoughShape) -> DoughShape {
    let n = s.radii.len();
    if n == 0 {
        return s;
    }
    let (k, _) =
        s.radii.iter().enumerate().fold(
            (0, f64::NEG_INFINITY),
            |b, (i, &r)| if r > b.1 { (i, r) } else { b },
        );
    if k != 0 {
        s.radii.rotate_left(k);
        s.theta -= k as f64 * 2.0 * PI / n as f64;
    }
    s.theta = wrap_angle(s.theta);
    s
}

/// Like [`canonicalize`], but the longest direction is found between the rays: a parabola through
/// the longest ray and its two neighbours gives its angle, and the boundary is resampled along
/// rays from there (periodic Catmull-Rom in angle, exact on a disk). A blend of boundaries along
/// fixed directions (eq. 9.13's average) otherwise comes out with theta on those directions, so a
/// prediction could only turn the dough in whole ray steps: a pass at 45 degrees from a ball was
/// predicted to leave the long axis at 40 with 36 rays, and every later pass along that axis
/// missed a 45 degree target by 5 degrees.
pub fn canonicalize_refined(s: DoughShape) -> DoughShape {
    let r = &s.radii;
    // The vertex, in ray steps from ray k towards ray k + 1 (clockwise); none (0) on fewer than
    // three rays.
    let (k, shift) = periodic_peak(r);
    if shift == 0.0 {
        return canonicalize(s);
    }
    let n = r.len();
    let (rm, r0, rp) = (r[(k + n - 1) % n], r[k], r[(k + 1) % n]);
    let start = k as f64 + shift;
    let mut radii: Vec<f64> = (0..n)
        .map(|j| periodic_catmull_rom(r, start + j as f64))
        .collect();
    // The parabola's peak is the longest ray; keep radii[0] the longest whatever the cubic says.
    let peak = r0 + 0.25 * (rp - rm) * shift;
    let longest = radii.iter().cloned().fold(peak, f64::max);
    radii[0] = longest;
    DoughShape {
        theta: wrap_angle(s.theta - start * 2.0 * PI / n as f64),
        radii,
        ..s
    }
}

/// Extension of eq. 9.10: the result `local` of a transition computed in the local frame of `y`,
/// expressed in D.
pub fn extend(y: &DoughShape, local: &DoughShape) -> DoughShape {
    let (s, c) = y.theta.sin_cos();
    let [ox, oy] = local.center;
    canonicalize(DoughShape {
        center: [y.center[0] + c * ox - s * oy, y.center[1] + s * ox + c * oy],
        theta: y.theta + local.theta,
        radii: local.radii.clone(),
        thickness: local.thickness,
    })
}

/// The inverse of [`extend`]: `y_next` (in D) seen from the local frame of `y`. The SPH generator
/// uses it to store a simulated result as a LUT transition.
pub fn to_local(y: &DoughShape, y_next: &DoughShape) -> DoughShape {
    let (s, c) = y.theta.sin_cos();
    let d = [
        y_next.center[0] - y.center[0],
        y_next.center[1] - y.center[1],
    ];
    DoughShape {
        center: [c * d[0] + s * d[1], -s * d[0] + c * d[1]],
        theta: wrap_angle(y_next.theta - y.theta),
        radii: y_next.radii.clone(),
        thickness: y_next.thickness,
    }
}

/// Radii of `s` resampled along the rays of a state with angle `theta0` (`n` rays, clockwise from
/// `theta0`): the same boundary described in another frame, the chords between ray tips
/// ([`DoughShape::radius_at`]) between the rays.
pub fn resample(s: &DoughShape, theta0: f64, n: usize) -> Vec<f64> {
    let dt = 2.0 * PI / n as f64;
    (0..n)
        .map(|k| s.radius_at(theta0 - k as f64 * dt))
        .collect()
}

/// [`resample`] along a smooth boundary: between its rays the boundary is the
/// periodic Catmull-Rom curve through the ray tips (in angle), not the chords between them: the
/// rays were measured on a smooth boundary, and near the tip of a long shape a chord sags inside
/// it (0.8 % of the long radius 5 degrees off the axis of a 0.09 x 0.06 m ellipse on 36 rays,
/// against 0.03 % for the curve). Exact on a disk.
pub fn resample_smooth(s: &DoughShape, theta0: f64, n: usize) -> Vec<f64> {
    let dt = 2.0 * PI / n as f64;
    let own = s.ray_step();
    (0..n)
        .map(|k| {
            let from0 = (s.theta - (theta0 - k as f64 * dt)).rem_euclid(2.0 * PI);
            periodic_catmull_rom(&s.radii, from0 / own)
        })
        .collect()
}

/// The periodic Catmull-Rom curve through `r` at the fractional index `x` (non-negative).
fn periodic_catmull_rom(r: &[f64], x: f64) -> f64 {
    let n = r.len() as i64;
    let i = x.floor();
    let t = x - i;
    let i = i as i64;
    let p = |j: i64| r[j.rem_euclid(n) as usize];
    let (p0, p1, p2, p3) = (p(i - 1), p(i), p(i + 1), p(i + 2));
    let v = 0.5
        * (2.0 * p1
            + (p2 - p0) * t
            + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t * t
            + (3.0 * (p1 - p2) + p3 - p0) * t * t * t);
    v.max(0.0)
}

/// Elongation of a shape: the longest ray over the ray perpendicular to it (1 for a disk). The
/// direction theta of a nearly round dough means little; the monitor and the figures use this to
/// tell.
pub fn elongation(s: &DoughShape) -> f64 {
    let across = s
        .radius_at(s.theta + PI / 2.0)
        .max(s.radius_at(s.theta - PI / 2.0));
    if across <= 0.0 {
        return f64::INFINITY;
    }
    s.radii[0] / across
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonicalising_puts_the_longest_ray_first_and_keeps_the_boundary() {
        let e = DoughShape::ellipse([0.01, 0.02], 0.09, 0.05, 0.7, 36, 0.01);
        let mut rolled = e.clone();
        rolled.radii.rotate_right(5);
        rolled.theta += 5.0 * 2.0 * PI / 36.0;
        let back = canonicalize(rolled);
        assert!((back.theta - e.theta).abs() < 1e-12);
        for (a, b) in back.radii.iter().zip(&e.radii) {
            assert!((a - b).abs() < 1e-15);
        }
    }

    #[test]
    fn refined_canonicalising_finds_the_long_axis_between_the_rays() {
        // An ellipse whose long axis lies between two rays, described along rays that start
        // elsewhere: the refined theta is the axis to a fraction of a ray step, the radii are the
        // ellipse's along the new rays, and a disk is left as it is.
        let n = 36;
        let (a, b, axis) = (0.09, 0.06, 45f64.to_radians());
        let truth = DoughShape::ellipse([0.0, 0.0], a, b, axis, n, 0.01);
        let blend = DoughShape {
            theta: 0.0,
            radii: resample_smooth(&truth, 0.0, n),
            ..truth.clone()
        };
        // Resampling half a ray step off the ellipse's own rays follows the ellipse, where the
        // chords between its ray tips sag inside it near the tips.
        let half = truth.theta - PI / n as f64;
        let exact: Vec<f64> = (0..n)
            .map(|k| {
                let p = half - k as f64 * 2.0 * PI / n as f64 - axis;
                a * b / ((b * p.cos()).powi(2) + (a * p.sin()).powi(2)).sqrt()
            })
            .collect();
        let worst = |got: &[f64]| {
            got.iter()
                .zip(&exact)
                .map(|(g, e)| (g - e).abs())
                .fold(0.0, f64::max)
        };
        let chords: Vec<f64> = (0..n)
            .map(|k| truth.radius_at(half - k as f64 * 2.0 * PI / n as f64))
            .collect();
        assert!(worst(&resample_smooth(&truth, half, n)) < 5e-4 * a);
        assert!(worst(&chords) > 5e-3 * a);
        let plain = canonicalize(blend.clone());
        let refined = canonicalize_refined(blend);
        let off = |s: &DoughShape| {
            let d = wrap_angle(s.theta - axis).abs();
            d.min(PI - d)
        };
        assert!(off(&plain) > 4f64.to_radians(), "{}", plain.theta);
        assert!(off(&refined) < 0.5f64.to_radians(), "{}", refined.theta);
        for k in 0..n {
            let exact = truth.radius_at(refined.ray_angle(k));
            assert!(
                (refined.radii[k] - exact).abs() < 1e-3 * a,
                "ray {k}: {} vs {exact}",
                refined.radii[k]
            );
        }
        assert!(refined.radii.iter().all(|&x| x <= refined.radii[0]));
        let disk = DoughShape::disk([0.0, 0.0], 0.05, n, 0.02);
        assert_eq!(canonicalize_refined(disk.clone()), disk);
    }

    /// A boundary with no mirror symmetry about its longest ray, as radius by absolute angle
    /// `psi` around its centre: an egg (longest at `axis`) with a dent 70 degrees clockwise
    /// of its axis and none on the other side.
    fn lopsided(axis: f64) -> impl Fn(f64) -> f64 {
        move |psi: f64| {
            let u = wrap_angle(psi - axis);
            let dent = wrap_angle(u + 70f64.to_radians());
            let egg = 0.09 * (1.0 + 0.12 * u.cos()) / (1.0 + 0.3 * u.sin().powi(2));
            egg * (1.0 - 0.2 * (-(dent / 0.35).powi(2)).exp())
        }
    }

    #[test]
    fn extension_undoes_projection_for_any_pose() {
        // A result stored in the local frame of y, carried back to D, seen again from y's frame,
        // is the stored result (eq. 9.10 both ways).
        let y = DoughShape::ellipse([0.03, -0.02], 0.08, 0.05, 2.5, 36, 0.02);
        let local = DoughShape::ellipse([0.006, 0.002], 0.10, 0.06, 0.3, 36, 0.012);
        let d = extend(&y, &local);
        let back = to_local(&y, &d);
        assert!((back.center[0] - 0.006).abs() < 1e-12 && (back.center[1] - 0.002).abs() < 1e-12);
        assert!((back.theta - 0.3).abs() < 1e-12);
        // The boundary point along the local long axis lands at the rotated place in D.
        let tip = d.ray_tip(0);
        let expect = {
            let a: f64 = 2.5 + 0.3;
            let (ox, oy) = (
                0.006 * 2.5f64.cos() - 0.002 * 2.5f64.sin(),
                0.006 * 2.5f64.sin() + 0.002 * 2.5f64.cos(),
            );
            [0.03 + ox + 0.10 * a.cos(), -0.02 + oy + 0.10 * a.sin()]
        };
        assert!((tip[0] - expect[0]).abs() < 1e-12 && (tip[1] - expect[1]).abs() < 1e-12);
    }

    #[test]
    fn every_ray_is_carried_clockwise_by_extension_projection_and_resampling() {
        // Eq. 9.1: ray k points theta - k 2pi/N (clockwise). On a lopsided boundary a reversed
        // (counter-clockwise) ray order gives other radii, which a mirror-symmetric shape such
        // as an ellipse cannot tell; every ray is checked against the boundary, and against its
        // mirror image to show the two differ.
        let n = 36;
        let dt = 2.0 * PI / n as f64;
        let axis = 0.3;
        let g = lopsided(axis);
        let local = DoughShape {
            center: [0.006, 0.002],
            theta: axis,
            radii: (0..n).map(|k| g(axis - k as f64 * dt)).collect(),
            thickness: 0.012,
        };
        assert_eq!(
            canonicalize(local.clone()),
            local,
            "the test shape is canonical"
        );
        let y = DoughShape::ellipse([0.03, -0.02], 0.08, 0.05, 2.5, n, 0.02);
        let d = extend(&y, &local);
        // In D the boundary is g turned by y's theta, around the extended centre.
        let truth_d = |beta: f64| g(beta - y.theta);
        let (mut worst, mut mirror_worst) = (0.0f64, 0.0f64);
        for k in 0..n {
            let a = d.theta - k as f64 * dt;
            worst = worst.max((d.radii[k] - truth_d(a)).abs());
            mirror_worst = mirror_worst.max((d.radii[k] - truth_d(d.theta + k as f64 * dt)).abs());
            // The tip of ray k is that boundary point, at its place in D.
            let (s, c) = y.theta.sin_cos();
            let [ox, oy] = local.center;
            let o = [y.center[0] + c * ox - s * oy, y.center[1] + s * ox + c * oy];
            let tip = d.ray_tip(k);
            let want = [o[0] + truth_d(a) * a.cos(), o[1] + truth_d(a) * a.sin()];
            assert!(
                (tip[0] - want[0]).abs() < 1e-12 && (tip[1] - want[1]).abs() < 1e-12,
                "ray {k}: {tip:?} vs {want:?}"
            );
        }
        assert!(worst < 1e-12, "extension: {worst}");
        assert!(mirror_worst > 0.01, "the shape is lopsided: {mirror_worst}");
        // Projection back: every ray of the local result, clockwise from its theta.
        let back = to_local(&y, &d);
        for k in 0..n {
            let want = g(back.theta - k as f64 * dt);
            assert!((back.radii[k] - want).abs() < 1e-12, "projection ray {k}");
        }
        // Resampling along the shape's own rays gives its radii, not their mirror.
        for (k, (r, want)) in resample(&d, d.theta, n).iter().zip(&d.radii).enumerate() {
            assert!((r - want).abs() < 1e-12, "resample ray {k}: {r} vs {want}");
        }
        // Along the rays of another frame (the predictor's profiles, from 0 in the local
        // frame): the boundary there, to the sag of a chord between rays (under 1 %), and far
        // from its mirror image.
        let (mut worst, mut mirror_worst) = (0.0f64, 0.0f64);
        for (k, r) in resample(&local, 0.0, n).iter().enumerate() {
            let want = g(-(k as f64) * dt);
            assert!(
                (r - want).abs() < 1e-2 * want,
                "profile ray {k}: {r} vs {want}"
            );
            worst = worst.max((r - want).abs());
            mirror_worst = mirror_worst.max((r - g(k as f64 * dt)).abs());
        }
        assert!(
            mirror_worst > 10.0 * worst,
            "{worst} vs mirror {mirror_worst}"
        );
    }

    #[test]
    fn local_angle_is_phi_minus_theta_wrapped_to_a_turn() {
        assert!((local_angle(0.5, 0.2) - 0.3).abs() < 1e-12);
        assert!((local_angle(0.0, 0.5) - (2.0 * PI - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn a_disk_has_elongation_one_and_an_ellipse_its_axis_ratio() {
        assert!((elongation(&DoughShape::disk([0.0, 0.0], 0.05, 36, 0.01)) - 1.0).abs() < 1e-12);
        let e = DoughShape::ellipse([0.0, 0.0], 0.09, 0.06, 1.0, 36, 0.01);
        assert!((elongation(&e) - 1.5).abs() < 1e-9);
    }
}
