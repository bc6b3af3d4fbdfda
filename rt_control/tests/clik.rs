//! The bimanual CLIK on the RoDyMan model: convergence, null-space behaviour, singularities,
//! limits, refused references. Checked against an SVD (nalgebra) and finite differences where
//! the solver uses its own shortcut.

mod common;

use common::*;
use nalgebra::{SMatrix, Vector3};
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
    let (_map, mut clik, q0) = clik_at_posture();
    let home = clik.pin_pose(&clik.hands(&q0));
    let b = clik.settings().bounds;
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let cases = 40;
    for case in 0..cases {
        // Targets over and around the plate region in front of the ready pose.
        let target = displaced(
            &home,
            Vector3::new(
                rng.random_range(-0.08..0.08),
                rng.random_range(-0.08..0.08),
                rng.random_range(-0.06..0.04),
            ),
            Vector3::new(0.0, 0.0, rng.random_range(-0.4..0.4)),
        );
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
    let mut worst = 0.0_f64;
    for _ in 0..3000 {
        let step = moved.step(&q, &dq, &reference).unwrap();
        worst = worst.max(step.errors.pin_position);
        dq = step.dq;
        q += dq * s.dt;
    }
    let travel = (q - start).norm();
    assert!(travel > 0.05, "the joints barely moved: {travel} rad");
    assert!(
        worst < 1e-3,
        "the pin moved by {worst} m during null-space motion"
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
}

#[test]
fn the_cooperative_jacobian_matches_finite_differences_of_the_task() {
    let (_map, clik, q0) = clik_at_posture();
    let j = clik.task_state(&q0).jacobian;
    let h = 1e-6;
    let mut num = SMatrix::<f64, 12, 16>::zeros();
    let f = |q: &JointVec| {
        let s = clik.task_state(q);
        let rel = s.hands.right.translation.vector - s.hands.left.translation.vector;
        (s.pin, rel, s.hands)
    };
    let (p0, r0, h0) = f(&q0);
    for c in 0..16 {
        let mut q = q0;
        q[c] += h;
        let (p1, r1, h1) = f(&q);
        let dp = (p1.translation.vector - p0.translation.vector) / h;
        let dw = (p1.rotation * p0.rotation.inverse()).scaled_axis() / h;
        let dr = (r1 - r0) / h;
        let wl = (h1.left.rotation * h0.left.rotation.inverse()).scaled_axis() / h;
        let wr = (h1.right.rotation * h0.right.rotation.inverse()).scaled_axis() / h;
        let dwr = wr - wl;
        for k in 0..3 {
            num[(k, c)] = dp[k];
            num[(3 + k, c)] = dw[k];
            num[(6 + k, c)] = dr[k];
            num[(9 + k, c)] = dwr[k];
        }
    }
    let err = (j - num).amax();
    assert!(err < 1e-4, "max |J - J_num| = {err}");
}
