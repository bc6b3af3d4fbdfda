//! Shared fixtures of rt_control's integration tests: the default RoDyMan model and map.
#![allow(dead_code)]

use hw_config::map::HardwareMap;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rt_control::clik::{BimanualClik, Grasp, JointVec, PinReference};
use rt_control::controller::Kinematics;

/// The default map, its URDF and the solvers built from them.
pub fn kinematics() -> (HardwareMap, Kinematics) {
    let map = HardwareMap::default_map();
    let robot = hw_config::model::rodyman_urdf();
    let k = Kinematics::from_map(&map, &robot).expect("default map builds");
    (map, k)
}

/// The natural posture of the map.
pub fn posture(map: &HardwareMap) -> JointVec {
    JointVec::from_fn(|i, _| map.gains.posture[i])
}

/// A CLIK solver whose grasp is captured at the natural posture.
pub fn clik_at_posture() -> (HardwareMap, BimanualClik, JointVec) {
    let (map, k) = kinematics();
    let mut clik = k.clik;
    let q0 = posture(&map);
    let hands = clik.hands(&q0);
    clik.set_grasp(Grasp::capture(&hands, map.rolling_pin.grip_separation));
    (map, clik, q0)
}

/// `pose` moved by `dp` and turned by `rpy` (base axes).
pub fn displaced(pose: &Isometry3<f64>, dp: Vector3<f64>, rpy: Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + dp),
        UnitQuaternion::from_euler_angles(rpy.x, rpy.y, rpy.z) * pose.rotation,
    )
}

/// Runs the CLIK toward a still `reference` for `cycles` periods from `q`, checking the joint
/// limits after every step; returns the final joints and velocity.
pub fn run_clik(
    clik: &mut BimanualClik,
    q: &mut JointVec,
    dq: &mut JointVec,
    reference: &PinReference,
    cycles: usize,
) {
    let dt = clik.settings().dt;
    let b = clik.settings().bounds;
    for c in 0..cycles {
        let step = clik.step(q, dq, reference).expect("step succeeds");
        *dq = step.dq;
        *q += step.dq * dt;
        assert!(b.contains(q), "cycle {c}: joints left their limits: {q}");
    }
}
