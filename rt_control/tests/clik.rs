//! The bimanual CLIK on the RoDyMan model: convergence, null-space behaviour, singularities,
//! limits, refused references. Checked against an SVD (nalgebra) and finite differences where
//! the solver uses its own shortcut.

mod common;

use common::*;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rt_control::clik::{BimanualClik, ClikError, JointVec, PinReference, TaskJacobian};

fn errors_at(clik: &mut BimanualClik, q: &JointVec, r: &PinReference) -> (f64, f64, f64, f64) {
    let step = clik.step(q, &JointVec::zeros(), r).expect("step succeeds");
    let e = step.errors;
    (
        e.pin_position,
        e.pin_orientation,
        e.relative_position,
        e.relative_orientation,
    )
}

#[test]
fn clik_converges_on_reachable_pin_poses_from_many_seeded_starts() {
    let (map, mut clik, q0) = clik_at_posture();
    let home = clik.pin_pose(&clik.hands(&q0));
    let b = clik.settings().bounds;
    let fk = HandFk::new();
    let at_q0 = fk.pin(q0.as_slice());
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let cases = 40;
    for case in 0..cases {
        // Targets over and around the plate region in front of the ready pose.
        let dp = Vector3::new(
            rng.random_range(-0.08..0.08),
            rng.random_range(-0.08..0.08),
            rng.random_range(-0.06..0.04),
        );
        let yaw = rng.random_range(-0.4..0.4);
        let target = displaced(&home, dp, Vector3::new(0.0, 0.0, yaw));
        let reference = PinReference::hold(target);
        // Starts: the natural posture disturbed joint by joint, kept inside the limits.
        let mut q = JointVec::from_fn(|i, _| {
            (q0[i] + rng.random_range(-0.15..0.15)).clamp(b.lower[i], b.upper[i])
        });
        let mut dq = JointVec::zeros();
        clik.reset();
        run_clik(&mut clik, &mut q, &mut dq, &reference, 4000);
        let (ep, eo, erp, ero) = errors_at(&mut clik, &q, &reference);
        assert!(
            ep < 1e-4 && eo < 1e-3 && erp < 1e-4 && ero < 1e-3,
            "case {case}: pin {ep} m {eo} rad, hands {erp} m {ero} rad"
        );
        // The same, judged from hw_config's forward kinematics of the final joints against the
        // commanded target: the pin's middle on the target's origin, its axis along the
        // target's x, the holding points the map's grip apart (the thresholds above, the axis
        // from positions taking erp / separation on top of eo).
        let pin = fk.pin(q.as_slice());
        let middle_error = (pin.middle - target.translation.vector).norm();
        let axis_error = angle_between(&pin.axis, &(target.rotation * Vector3::x()));
        let separation_error = (pin.separation - map.rolling_pin.grip_separation).abs();
        assert!(
            middle_error < 1e-4 && axis_error < 2e-3 && separation_error < 1e-4,
            "case {case}: middle {middle_error} m, axis {axis_error} rad, grip \
             {separation_error} m off"
        );
        // The grasp is rigid: each hand turned as the target turned the pin from home, a yaw
        // about base z (roll about the pin axis included, which the axis alone does not show).
        let turn = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        for (name, now, then) in [
            ("left", pin.left.rotation, at_q0.left.rotation),
            ("right", pin.right.rotation, at_q0.right.rotation),
        ] {
            let e = (now * then.inverse()).angle_to(&turn);
            assert!(
                e < 2e-3,
                "case {case}: {name} hand turned {e} rad off the target"
            );
        }
    }
}

#[test]
fn null_space_projection_leaves_the_task_velocity_unchanged() {
    let (_map, clik, q0) = clik_at_posture();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..200 {
        let q = JointVec::from_fn(|i, _| q0[i] + rng.random_range(-0.5..0.5));
        let j = clik.task_state(&q).jacobian;
        let z = JointVec::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let nz = BimanualClik::project_null(&j, &z).expect("projector exists");
        let jnz = (j * nz).norm();
        assert!(jnz < 1e-7 * z.norm(), "|J N z| = {jnz}");
        // It is a projection: applying it twice changes nothing, and it removes something.
        let nnz = BimanualClik::project_null(&j, &nz).unwrap();
        assert!((nnz - nz).norm() < 1e-7);
        assert!(nz.norm() < z.norm());
    }
}

#[test]
fn null_space_motion_in_a_run_moves_the_joints_but_not_the_pin() {
    let (map, mut clik, q0) = clik_at_posture();
    let home = clik.pin_pose(&clik.hands(&q0));
    let reference = PinReference::hold(home);
    let mut q = q0;
    let mut dq = JointVec::zeros();
    run_clik(&mut clik, &mut q, &mut dq, &reference, 500);
    // A new natural posture: the redundancy drives the joints toward it.
    let mut s = *clik.settings();
    s.posture = q0 + JointVec::from_fn(|i, _| if i < 2 { 0.25 } else { 0.0 });
    s.posture_gain = map.gains.posture_gain.max(1.0) * 2.0;
    let mut moved = clik.clone();
    moved.set_settings(s);
    let start = q;
    let fk = HandFk::new();
    let home_axis = home.rotation * Vector3::x();
    let mut worst = 0.0_f64;
    // Judged independently too: hw_config's forward kinematics of every step's joints.
    let (mut worst_middle, mut worst_axis) = (0.0_f64, 0.0_f64);
    for _ in 0..3000 {
        let step = moved.step(&q, &dq, &reference).unwrap();
        worst = worst.max(step.errors.pin_position);
        dq = step.dq;
        q += dq * s.dt;
        let pin = fk.pin(q.as_slice());
        worst_middle = worst_middle.max((pin.middle - home.translation.vector).norm());
        worst_axis = worst_axis.max(angle_between(&pin.axis, &home_axis));
    }
    let travel = (q - start).norm();
    assert!(travel > 0.05, "the joints barely moved: {travel} rad");
    assert!(
        worst < 1e-3,
        "the pin moved by {worst} m during null-space motion"
    );
    // The solver's bound on the middle; on the axis, 1 mm of either holding point over the
    // 0.3 m grip.
    assert!(
        worst_middle < 1e-3 && worst_axis < 1e-3 / map.rolling_pin.grip_separation,
        "the pin's middle moved {worst_middle} m and its axis {worst_axis} rad"
    );
}

#[test]
fn the_smallest_singular_value_tracked_by_inverse_iteration_matches_an_svd() {
    let (_map, mut clik, q0) = clik_at_posture();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // A smooth joint trajectory, as in the loop (the estimate is warm-started cycle to cycle).
    let amp = JointVec::from_fn(|_, _| rng.random_range(-0.8..0.8));
    let freq = JointVec::from_fn(|_, _| rng.random_range(0.2..1.0));
    let mut worst = 0.0_f64;
    for c in 0..3000 {
        let t = c as f64 * 1e-3;
        let q = JointVec::from_fn(|i, _| q0[i] + amp[i] * (freq[i] * t * 6.0).sin());
        let j: TaskJacobian = clik.task_state(&q).jacobian;
        let est = clik.estimate_sigma_min(&j).unwrap();
        if c >= 10 {
            let truth = j.svd(false, false).singular_values.min();
            worst = worst.max((est - truth).abs() / truth);
        }
    }
    assert!(worst < 0.02, "worst relative error {worst}");
}

#[test]
fn damping_rises_only_below_the_singular_threshold() {
    let (map, clik, _) = clik_at_posture();
    let eps = map.gains.singular_threshold;
    let lmax = map.gains.damping_max;
    assert_eq!(clik.damping_for(eps), 0.0);
    assert_eq!(clik.damping_for(2.0 * eps), 0.0);
    assert!((clik.damping_for(0.0) - lmax).abs() < 1e-15);
    let half = clik.damping_for(0.5 * eps);
    assert!((half - (0.75f64).sqrt() * lmax).abs() < 1e-12);
}

#[test]
fn limits_hold_while_chasing_a_reference_at_the_edge_of_the_reach() {
    let (_map, mut clik, q0) = clik_at_posture();
    let home = clik.pin_pose(&clik.hands(&q0));
    let b = clik.settings().bounds;
    let dt = clik.settings().dt;
    // Pull the pin forward, then up and far to the side: the arms stretch into singular,
    // fully extended postures and the torso hits its limits.
    let far_targets = [
        Vector3::new(0.45, 0.0, 0.0),
        Vector3::new(0.6, 0.0, 0.2),
        Vector3::new(0.3, 0.0, -0.5),
        Vector3::new(0.2, 0.5, 0.1),
    ];
    let mut q = q0;
    let mut dq = JointVec::zeros();
    let mut damped = false;
    for dp in far_targets {
        let reference = PinReference::hold(displaced(&home, dp, Vector3::zeros()));
        clik.reset();
        for _ in 0..4000 {
            let step = match clik.step(&q, &dq, &reference) {
                Ok(s) => s,
                Err(ClikError::UnreachableReference) => break,
                Err(e) => panic!("unexpected {e:?}"),
            };
            damped |= step.damping > 0.0;
            for i in 0..16 {
                assert!(
                    step.dq[i].abs() <= b.velocity[i] + 1e-9,
                    "joint {i} too fast"
                );
                assert!(
                    (step.dq[i] - dq[i]).abs() <= b.acceleration[i] * dt + 1e-9,
                    "joint {i}: {} -> {} at q {} in [{}, {}], {:?}",
                    dq[i],
                    step.dq[i],
                    q[i],
                    b.lower[i],
                    b.upper[i],
                    step.limiting
                );
            }
            dq = step.dq;
            q += dq * dt;
            assert!(b.contains(&q), "joints left their limits: {q}");
            assert!(q.iter().all(|v| v.is_finite()));
        }
    }
    assert!(damped, "the run never came near a singularity");
}

#[test]
fn a_non_finite_reference_is_refused() {
    let (_map, mut clik, q0) = clik_at_posture();
    let home = clik.pin_pose(&clik.hands(&q0));
    let mut r = PinReference::hold(home);
    r.linear_velocity.x = f64::NAN;
    assert_eq!(
        clik.step(&q0, &JointVec::zeros(), &r).unwrap_err(),
        ClikError::NanReference
    );
    let mut s = ipc_schema::PinSample::default();
    s.pose.orientation_xyzw = [0.0, 0.0, 0.0, 2.0];
    assert_eq!(
        PinReference::from_sample(&s).unwrap_err(),
        ClikError::NanReference
    );
    s.pose.orientation_xyzw = [0.0, 0.0, 0.0, 1.0];
    s.pose.position[1] = f64::INFINITY;
    assert_eq!(
        PinReference::from_sample(&s).unwrap_err(),
        ClikError::NanReference
    );
}

#[test]
fn a_reference_out_of_reach_is_refused_at_once_and_a_persistently_missed_one_later() {
    let (_map, mut clik, q0) = clik_at_posture();
    let home = clik.pin_pose(&clik.hands(&q0));
    let far = PinReference::hold(displaced(
        &home,
        Vector3::new(3.0, 0.0, 0.0),
        Vector3::zeros(),
    ));
    assert_eq!(
        clik.step(&q0, &JointVec::zeros(), &far).unwrap_err(),
        ClikError::UnreachableReference
    );
    // Inside the envelope but not reachable with this grasp (pin pulled down through the base).
    let low = PinReference::hold(displaced(
        &home,
        Vector3::new(-0.3, 0.0, -0.9),
        Vector3::zeros(),
    ));
    assert!(!clik.outside_envelope(&low));
    let mut q = q0;
    let mut dq = JointVec::zeros();
    let limit = clik.settings().unreachable_cycles as usize + 5000;
    let mut refused = false;
    for _ in 0..limit {
        match clik.step(&q, &dq, &low) {
            Ok(s) => {
                dq = s.dq;
                q += dq * clik.settings().dt;
            }
            Err(e) => {
                assert_eq!(e, ClikError::UnreachableReference);
                refused = true;
                break;
            }
        }
    }
    assert!(refused, "an unreachable reference was chased forever");
}

#[test]
fn a_reference_with_the_pin_axis_reversed_is_the_same_pose() {
    let (_map, mut clik, q0) = clik_at_posture();
    let home = clik.pin_pose(&clik.hands(&q0));
    let turned = nalgebra::Isometry3::from_parts(
        home.translation,
        home.rotation
            * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    );
    let (ep, eo, _, _) = errors_at(&mut clik, &q0, &PinReference::hold(turned));
    assert!(ep < 1e-12 && eo < 1e-9, "{ep} {eo}");
    // And the solver acts on it so, read through hw_config's forward kinematics: chasing it
    // moves the hands exactly as chasing the unturned pose does, and only by the grip's own
    // correction (the natural posture holds the hands a little off the map's separation),
    // where a reference taken as half a turn away would swap them over.
    let fk = HandFk::new();
    let chase = |clik: &mut BimanualClik, reference: &nalgebra::Isometry3<f64>| {
        let mut q = q0;
        let mut dq = JointVec::zeros();
        clik.reset();
        run_clik(clik, &mut q, &mut dq, &PinReference::hold(*reference), 500);
        fk.pin(q.as_slice())
    };
    let before = fk.pin(q0.as_slice());
    let plain = chase(&mut clik.clone(), &home);
    let after = chase(&mut clik, &turned);
    for (name, a, p, b) in [
        ("left", after.left, plain.left, before.left),
        ("right", after.right, plain.right, before.right),
    ] {
        let apart = (a.translation.vector - p.translation.vector).norm();
        let apart_angle = a.rotation.angle_to(&p.rotation);
        assert!(
            apart < 1e-9 && apart_angle < 1e-9,
            "{name} hand {apart} m, {apart_angle} rad from where the unturned pose puts it"
        );
        let moved = (a.translation.vector - b.translation.vector).norm();
        let turned = a.rotation.angle_to(&b.rotation);
        assert!(
            moved < 1e-4 && turned < 1e-4,
            "{name} hand moved {moved} m, turned {turned} rad"
        );
    }
}

/// What one column of the task Jacobian stands for, by central differences of the task
/// functions at `q` along joint `c`: pin middle velocity, pin angular velocity, relative
/// position velocity, and the two hands' angular velocities.
struct TaskRates {
    middle: Vector3<f64>,
    pin: Vector3<f64>,
    relative: Vector3<f64>,
    left: Vector3<f64>,
    right: Vector3<f64>,
}

fn task_rates(clik: &BimanualClik, q: &JointVec, c: usize, h: f64) -> TaskRates {
    let at = |sign: f64| {
        let mut q = *q;
        q[c] += sign * h;
        clik.task_state(&q)
    };
    let (plus, minus) = (at(1.0), at(-1.0));
    let rate = |a: Vector3<f64>, b: Vector3<f64>| (a - b) / (2.0 * h);
    // Spatial angular velocity: log(R(q+h) R(q-h)^T) / 2h, odd in h, so second-order exact.
    let spin = |a: &nalgebra::UnitQuaternion<f64>, b: &nalgebra::UnitQuaternion<f64>| {
        (a * b.inverse()).scaled_axis() / (2.0 * h)
    };
    let rel = |s: &rt_control::clik::TaskState| {
        s.hands.right.translation.vector - s.hands.left.translation.vector
    };
    TaskRates {
        middle: rate(plus.pin.translation.vector, minus.pin.translation.vector),
        pin: spin(&plus.pin.rotation, &minus.pin.rotation),
        relative: rate(rel(&plus), rel(&minus)),
        left: spin(&plus.hands.left.rotation, &minus.hands.left.rotation),
        right: spin(&plus.hands.right.rotation, &minus.hands.right.rotation),
    }
}

#[test]
fn the_cooperative_jacobian_matches_central_differences_of_the_task_at_and_away_from_the_grasp() {
    let (_map, clik, q0) = clik_at_posture();
    let grasp = *clik.grasp();
    // The grasp posture (both hands' pin frames coincide: the grasp was captured there) and
    // seeded configurations away from it, where they do not.
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let mut configs = vec![q0];
    configs.extend((0..12).map(|_| JointVec::from_fn(|i, _| q0[i] + rng.random_range(-0.5..0.5))));
    let h = 1e-5;
    let (mut worst_exact, mut worst_theory, mut worst_approx, mut worst_theta) =
        (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    for (k, q) in configs.iter().enumerate() {
        let j = clik.task_state(q).jacobian;
        let hands = clik.hands(q);
        // The two hands' pin frames and the rotation between them (axis n, angle theta) in base
        // axes.
        let rl = hands.left.rotation * grasp.left_in_pin.inverse();
        let rr = hands.right.rotation * grasp.right_in_pin.inverse();
        let delta = (rr * rl.inverse()).scaled_axis();
        let theta = delta.norm();
        worst_theta = worst_theta.max(theta);
        assert!(
            theta < 2.5,
            "config {k}: the midpoint is ill-defined near pi ({theta})"
        );
        let n = if theta > 0.0 {
            delta / theta
        } else {
            Vector3::zeros()
        };
        for c in 0..16 {
            let r = task_rates(&clik, q, c, h);
            let col = |row: usize| Vector3::new(j[(row, c)], j[(row + 1, c)], j[(row + 2, c)]);
            // Rows that are exact derivatives: the middle (mean of the holding points), the
            // relative position, and the relative angular velocity w_R - w_L.
            for (rows, fd) in [(0, r.middle), (6, r.relative), (9, r.right - r.left)] {
                worst_exact = worst_exact.max((col(rows) - fd).amax());
            }
            // Absolute angular rows: the code takes (w_L + w_R) / 2. The pin's orientation is
            // the midpoint M = R_L exp(delta_L / 2) of the hands' pin frames (delta_L = theta n
            // in R_L's axes); differentiating with the left Jacobian Jl of SO(3),
            //   w_M = (w_L + w_R) / 2 - tan(theta / 4) / 2 * n x (w_R - w_L),
            // since Jl(d / 2) Jl(d)^-1 acts as 1 along n and as 2 / (1 + e^(i theta / 2)) =
            // 1 - i tan(theta / 4) across it. The mean is exact where the frames coincide
            // (theta = 0, the grasp posture) and off by at most tan(theta/4)/2 |w_R - w_L|.
            // First the formula against the differences alone, then the code against its bound.
            let w_rel = r.right - r.left;
            let theory = (r.left + r.right) * 0.5 - (theta / 4.0).tan() * 0.5 * n.cross(&w_rel);
            worst_theory = worst_theory.max((theory - r.pin).amax());
            let deviation = col(3) - r.pin;
            let bound = (theta / 4.0).tan() * 0.5 * w_rel.norm();
            assert!(
                deviation.norm() <= bound + 1e-8,
                "config {k} column {c}: |J_abs,w - w_pin| = {} above the bound {bound}",
                deviation.norm()
            );
            worst_approx = worst_approx.max(deviation.norm());
            if k == 0 {
                assert!(
                    deviation.amax() < 1e-8,
                    "at the grasp posture column {c} is off by {deviation}"
                );
            }
        }
    }
    eprintln!(
        "largest theta {worst_theta:.3} rad: |J - central difference| {worst_exact:.1e} on the \
         exact rows, {worst_theory:.1e} between the midpoint formula and the pin's; the \
         absolute angular rows deviate by up to {worst_approx:.2e} rad/s per rad/s"
    );
    // Central differences with h = 1e-5: truncation h^2/6 |d^3 f| ~ 2e-11 for lever arms and
    // angles of order 1, rounding ~ 1e-15 / h ~ 1e-10 (positions ~ 1 m summed over ~10 chain
    // steps). 1e-8 leaves two orders of magnitude above both and is four below any wrong
    // column (lever arms of 0.1 m and more).
    assert!(worst_exact < 1e-8, "max |J - J_num| = {worst_exact}");
    assert!(
        worst_theory < 1e-8,
        "the pin's angular velocity differs from the midpoint formula by {worst_theory}"
    );
    // The configurations are far enough from the grasp posture for the deviation to show.
    assert!(worst_theta > 0.3, "largest theta only {worst_theta}");
}
