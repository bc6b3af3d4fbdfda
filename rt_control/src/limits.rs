//! Joint position, velocity and acceleration limits applied to one CLIK joint step.
//!
//! Sits between the CLIK solver (which proposes a joint velocity) and the drives (which receive
//! the integrated position). The proposed velocity is never clipped joint by joint: that would
//! bend the end-effector path. Instead the whole vector is scaled by one factor in `[0, 1]`, so
//! the pin keeps its direction of motion and only slows down (the task is time-scaled). Position
//! limits are turned into velocity bounds with the braking distance at the joint's acceleration
//! limit, so a joint can always stop before its limit.

use nalgebra::SVector;

/// Limits of `N` joints, in joint units (rad or m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointBounds<const N: usize> {
    /// Lowest position the controller commands (the URDF/drive limit plus the margin).
    pub lower: SVector<f64, N>,
    /// Highest position the controller commands.
    pub upper: SVector<f64, N>,
    /// Largest speed, per joint.
    pub velocity: SVector<f64, N>,
    /// Largest acceleration, per joint.
    pub acceleration: SVector<f64, N>,
}

impl<const N: usize> JointBounds<N> {
    /// Whether `q` lies inside `[lower, upper]` for every joint.
    pub fn contains(&self, q: &SVector<f64, N>) -> bool {
        (0..N).all(|i| q[i] >= self.lower[i] && q[i] <= self.upper[i])
    }

    /// Index of the first joint outside its position range, if any.
    pub fn first_outside(&self, q: &SVector<f64, N>, tolerance: f64) -> Option<usize> {
        (0..N).find(|&i| {
            !q[i].is_finite()
                || q[i] < self.lower[i] - tolerance
                || q[i] > self.upper[i] + tolerance
        })
    }
}

/// How a proposed step was limited. Both factors are 1 when the step passed unchanged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limiting {
    /// Factor on the proposed velocity from the velocity and position limits (direction kept).
    pub velocity_scale: f64,
    /// Factor on the change of velocity from the acceleration limits (direction of the joint
    /// acceleration kept).
    pub acceleration_scale: f64,
}

impl Limiting {
    /// Unchanged.
    pub const FREE: Limiting = Limiting {
        velocity_scale: 1.0,
        acceleration_scale: 1.0,
    };

    /// Whether the step passed unchanged.
    pub fn is_free(&self) -> bool {
        self.velocity_scale >= 1.0 && self.acceleration_scale >= 1.0
    }

    /// The smaller of the two factors.
    pub fn factor(&self) -> f64 {
        self.velocity_scale.min(self.acceleration_scale)
    }
}

/// Share of the acceleration limit that the braking-distance bound plans with. The rest is
/// slack: a joint whose velocity the uniform acceleration scaling leaves a little above the
/// planned bound can still stop in time at the full limit, so position never has to override
/// the acceleration scaling (see [`limit_step`]).
pub const PLANNED_BRAKING_SHARE: f64 = 0.5;

/// Velocity interval of each joint allowed by the position limits (braking at `brake_share` of
/// the acceleration limit, and never crossing a limit within one period) and the velocity limit.
pub fn velocity_box<const N: usize>(
    bounds: &JointBounds<N>,
    q: &SVector<f64, N>,
    brake_share: f64,
    dt: f64,
) -> (SVector<f64, N>, SVector<f64, N>) {
    let mut lo = SVector::<f64, N>::zeros();
    let mut hi = SVector::<f64, N>::zeros();
    for i in 0..N {
        let room_up = (bounds.upper[i] - q[i]).max(0.0);
        let room_down = (q[i] - bounds.lower[i]).max(0.0);
        let a = bounds.acceleration[i] * brake_share;
        // The distance to stop from v in steps of a*dt, v^2/(2a) + v*dt/2 in discrete time,
        // must fit in the room left: this bound falls by exactly a*dt per step along a braking
        // approach.
        hi[i] = bounds.velocity[i]
            .min(braking_speed(a, room_up, dt))
            .min(room_up / dt);
        lo[i] = -bounds.velocity[i]
            .min(braking_speed(a, room_down, dt))
            .min(room_down / dt);
    }
    (lo, hi)
}

/// Largest speed from which braking at `a` in steps of `dt` stops within `room`.
fn braking_speed(a: f64, room: f64, dt: f64) -> f64 {
    let half = 0.5 * a * dt;
    (half * half + 2.0 * a * room).sqrt() - half
}

/// Largest `s` in `[0, 1]` with `lo <= s * d <= hi` for every joint, if one exists.
fn largest_scale<const N: usize>(
    d: &SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
) -> Option<f64> {
    let mut s_min = 0.0_f64;
    let mut s_max = 1.0_f64;
    for i in 0..N {
        let di = d[i];
        // A relative tolerance keeps a joint sitting exactly on a bound from making the set
        // empty through rounding.
        let tol = 1e-12 * (1.0 + lo[i].abs() + hi[i].abs());
        if di.abs() < 1e-15 {
            if lo[i] > tol || hi[i] < -tol {
                return None;
            }
            continue;
        }
        let (a, b) = if di > 0.0 {
            (lo[i] / di, hi[i] / di)
        } else {
            (hi[i] / di, lo[i] / di)
        };
        s_min = s_min.max(a);
        s_max = s_max.min(b);
    }
    if s_min <= s_max + 1e-12 {
        Some(s_max.max(0.0))
    } else {
        None
    }
}

/// Limits the proposed joint velocity `dq` for one period `dt` from position `q`, given the
/// velocity `dq_prev` commanded in the previous period. Returns the velocity to apply and how it
/// was limited.
///
/// Two uniform scalings, never a clip of one joint: the proposed velocity is scaled by the
/// largest factor in `[0, 1]` that fits the velocity limits and the position limits (with the
/// braking distance), which keeps the direction of motion; then the change from `dq_prev` to that
/// target is scaled to fit the acceleration limits, which keeps the direction of the joint
/// acceleration. When `q` is inside the limits, `q + result * dt` is too.
///
/// Real-time safe: fixed-size arithmetic only.
pub fn limit_step<const N: usize>(
    bounds: &JointBounds<N>,
    q: &SVector<f64, N>,
    dq_prev: &SVector<f64, N>,
    dq: &SVector<f64, N>,
    dt: f64,
) -> (SVector<f64, N>, Limiting) {
    limit_step_saturated(bounds, q, dq_prev, dq, &[false; N], dt)
}

/// [`limit_step`] where the joints flagged in `saturated` have been taken out of the task at a
/// position bound (saturation in the null space, see `crate::clik`): they follow their target
/// under their own acceleration limit, and the uniform acceleration scaling covers the others.
/// Otherwise a joint braking for its limit would brake only as hard as the joint with the
/// largest velocity change allows.
pub fn limit_step_saturated<const N: usize>(
    bounds: &JointBounds<N>,
    q: &SVector<f64, N>,
    dq_prev: &SVector<f64, N>,
    dq: &SVector<f64, N>,
    saturated: &[bool; N],
    dt: f64,
) -> (SVector<f64, N>, Limiting) {
    let (lo, hi) = velocity_box(bounds, q, PLANNED_BRAKING_SHARE, dt);
    let velocity_scale = largest_scale(dq, &lo, &hi).unwrap_or(0.0);
    let target = dq * velocity_scale;
    let delta = target - dq_prev;
    let mut beta = 1.0_f64;
    for i in 0..N {
        let room = bounds.acceleration[i] * dt;
        if !saturated[i] && delta[i].abs() > room {
            beta = beta.min(room / delta[i].abs());
        }
    }
    // Smallest blend that brings a velocity outside the full-acceleration position box back
    // inside (only when the slack of PLANNED_BRAKING_SHARE was not enough: tiny speeds a few
    // micro-radians from a limit, or a state disturbed from outside).
    let (lo, hi) = velocity_box(bounds, q, 1.0, dt);
    let mut beta_min = 0.0_f64;
    for i in 0..N {
        if saturated[i] {
            continue;
        }
        let v0 = dq_prev[i];
        // A velocity a rounding error outside the box (e.g. exactly at its speed limit) is
        // inside: without the tolerance, 1e-16 / 1e-16 would force a full blend.
        let tol = 1e-9;
        if v0 > hi[i] + tol && delta[i] < 0.0 {
            beta_min = beta_min.max((v0 - hi[i]) / -delta[i]);
        } else if v0 < lo[i] - tol && delta[i] > 0.0 {
            beta_min = beta_min.max((lo[i] - v0) / delta[i]);
        }
    }
    let acceleration_scale = beta.max(beta_min.min(1.0));
    let mut out = dq_prev + delta * acceleration_scale;
    for i in 0..N {
        if saturated[i] {
            let room = bounds.acceleration[i] * dt;
            let v = dq_prev[i] + delta[i].clamp(-room, room);
            // Position is hard: the limit wins over the acceleration bound.
            out[i] = v.clamp(lo[i], hi[i]);
        }
    }
    (
        out,
        Limiting {
            velocity_scale,
            acceleration_scale,
        },
    )
}

/// One period of a controlled stop: the velocity `dq` shrinks uniformly so that the fastest
/// joint decelerates at `deceleration`, i.e. the robot keeps its current direction in joint space
/// and every joint reaches zero at the same instant. Position limits still hold.
pub fn braking_step<const N: usize>(
    bounds: &JointBounds<N>,
    q: &SVector<f64, N>,
    dq: &SVector<f64, N>,
    deceleration: f64,
    dt: f64,
) -> SVector<f64, N> {
    let fastest = dq.amax();
    if !(fastest.is_finite()) || fastest <= deceleration * dt {
        return SVector::zeros();
    }
    let r = 1.0 - deceleration * dt / fastest;
    let next = dq * r;
    let (lo, hi) = velocity_box(bounds, q, 1.0, dt);
    let s = largest_scale(&next, &lo, &hi).unwrap_or(0.0);
    next * s
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    type V4 = SVector<f64, 4>;

    fn bounds() -> JointBounds<4> {
        JointBounds {
            lower: V4::repeat(-1.0),
            upper: V4::repeat(1.0),
            velocity: V4::new(1.0, 2.0, 1.0, 0.5),
            acceleration: V4::repeat(10.0),
        }
    }

    #[test]
    fn velocity_scaling_preserves_the_direction_of_the_proposed_step() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let b = bounds();
        let dt = 1e-3;
        for _ in 0..2000 {
            let q = V4::from_fn(|_, _| rng.random_range(-0.5..0.5));
            let dq = V4::from_fn(|_, _| rng.random_range(-3.0..3.0));
            // Start from the velocity the limiter settles on, so acceleration does not bind.
            let (settled, _) = limit_step(&b, &q, &dq, &dq, dt);
            let (out, lim) = limit_step(&b, &q, &settled, &dq, dt);
            assert!(
                (out - dq * lim.velocity_scale).amax() < 1e-9,
                "{out} vs {dq}"
            );
            assert!((0.0..=1.0).contains(&lim.velocity_scale));
            for i in 0..4 {
                assert!(
                    out[i].abs() <= b.velocity[i] + 1e-12,
                    "joint {i} speed {}",
                    out[i]
                );
            }
        }
    }

    #[test]
    fn acceleration_scaling_keeps_the_direction_of_the_velocity_change() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let b = bounds();
        let dt = 1e-3;
        for _ in 0..2000 {
            let q = V4::from_fn(|_, _| rng.random_range(-0.5..0.5));
            let prev = V4::from_fn(|_, _| rng.random_range(-0.4..0.4));
            let dq = V4::from_fn(|_, _| rng.random_range(-0.4..0.4));
            let (out, lim) = limit_step(&b, &q, &prev, &dq, dt);
            let change = out - prev;
            for i in 0..4 {
                assert!(change[i].abs() <= b.acceleration[i] * dt + 1e-12);
            }
            let wanted = dq * lim.velocity_scale - prev;
            assert!((change - wanted * lim.acceleration_scale).amax() < 1e-12);
        }
    }

    #[test]
    fn position_limits_hold_when_driving_a_joint_into_its_limit_for_a_long_time() {
        let b = bounds();
        let dt = 1e-3;
        let mut q = V4::new(0.5, 0.0, 0.0, 0.0);
        let mut v = V4::zeros();
        let push = V4::new(1.0, 0.3, -0.2, 0.1);
        let mut max_q0 = f64::MIN;
        for _ in 0..5000 {
            let (out, _) = limit_step(&b, &q, &v, &push, dt);
            v = out;
            q += v * dt;
            max_q0 = max_q0.max(q[0]);
            assert!(b.contains(&q), "left the limits at {q}");
        }
        // It gets to the limit (not stuck far away), and never beyond it.
        assert!(max_q0 > 0.99 && max_q0 <= 1.0, "{max_q0}");
    }

    #[test]
    fn a_reversal_slows_down_at_the_acceleration_limit_instead_of_jumping() {
        let b = bounds();
        let dt = 1e-3;
        let mut v = V4::new(0.8, 0.4, 0.0, 0.0);
        let mut q = V4::zeros();
        let wanted = -v;
        let mut cycles = 0;
        while (v - wanted).amax() > 1e-9 {
            let (out, lim) = limit_step(&b, &q, &v, &wanted, dt);
            assert!((out - v).amax() <= b.acceleration[0] * dt + 1e-12);
            assert!(lim.acceleration_scale < 1.0 || (out - wanted).amax() < 1e-9);
            v = out;
            q += v * dt;
            cycles += 1;
            assert!(cycles < 1000);
        }
        // 1.6 rad/s of change at 10 rad/s^2: 160 cycles.
        assert!((159..=161).contains(&cycles), "{cycles}");
    }

    #[test]
    fn a_controlled_stop_reaches_zero_with_every_joint_at_the_same_instant() {
        let b = bounds();
        let dt = 1e-3;
        let mut q = V4::zeros();
        let mut v = V4::new(0.4, -0.2, 0.1, 0.0);
        let decel = 2.0;
        let mut cycles = 0;
        while v.amax() > 0.0 {
            let next = braking_step(&b, &q, &v, decel, dt);
            assert!((v - next).amax() <= decel * dt + 1e-12);
            // Same direction: the ratio between joints is kept.
            if next[0] != 0.0 {
                assert!((next[1] / next[0] + 0.5).abs() < 1e-12);
            }
            v = next;
            q += v * dt;
            cycles += 1;
            assert!(cycles < 10_000);
        }
        // 0.4 rad/s at 2 rad/s^2: 200 ms, i.e. about 200 cycles.
        assert!((199..=201).contains(&cycles), "{cycles}");
    }
}
