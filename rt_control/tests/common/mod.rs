//! Shared fixtures of rt_control's integration tests: the default RoDyMan model and map.
#![allow(dead_code)]

use hw_config::kinematics::Chain;
use hw_config::map::HardwareMap;
use hw_config::model::{BASE_LINK, JOINT_NAMES, LEFT_GRASP_LINK, RIGHT_GRASP_LINK};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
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

/// A posture that holds the pin as the map's grasp says (holding points `grip_separation`
/// apart), found by running the CLIK from the natural posture to the pin pose it implies.
pub fn grasp_posture() -> [f64; 18] {
    let (_map, mut clik, q0) = clik_at_posture();
    let home = clik.pin_pose(&clik.hands(&q0));
    let mut q = q0;
    let mut dq = JointVec::zeros();
    run_clik(&mut clik, &mut q, &mut dq, &PinReference::hold(home), 3000);
    let mut out = [0.0; 18];
    out[..16].copy_from_slice(q.as_slice());
    out
}

/// ToolPath chunks of a path `path_id`: the pin moves from `start` at `velocity` for `moving`
/// samples, then stays for `still` samples.
pub fn line_path(
    path_id: u64,
    start: &Isometry3<f64>,
    velocity: Vector3<f64>,
    moving: usize,
    still: usize,
) -> Vec<Box<ipc_schema::ToolPath>> {
    use ipc_schema::{PathPhase, PinSample, Pose, ToolPath, SCHEMA_VERSION, TOOL_PATH_CHUNK};
    let n = moving + still;
    let q = start.rotation.coords;
    let mut chunks = Vec::new();
    let mut first = 0;
    while first < n {
        let len = (n - first).min(TOOL_PATH_CHUNK);
        let mut chunk = Box::new(ToolPath {
            version: SCHEMA_VERSION,
            n_samples: len as u32,
            path_id,
            first_index: first as u64,
            path_len: n as u64,
            action_index: 0,
            phase: [PathPhase::Primitive.code(); TOOL_PATH_CHUNK],
            samples: [PinSample::default(); TOOL_PATH_CHUNK],
            timestamp_ns: 0,
        });
        for k in 0..len {
            let i = first + k;
            let t = (i.min(moving)) as f64 * 1e-3;
            let p = start.translation.vector + velocity * t;
            let v = if i < moving {
                velocity
            } else {
                Vector3::zeros()
            };
            chunk.samples[k] = PinSample {
                pose: Pose {
                    position: [p.x, p.y, p.z],
                    orientation_xyzw: [q[0], q[1], q[2], q[3]],
                },
                linear_velocity: [v.x, v.y, v.z],
                angular_velocity: [0.0; 3],
            };
        }
        chunks.push(chunk);
        first += len;
    }
    chunks
}

/// The hands straight from hw_config's chains, each chain variable picked by its joint name from
/// the robot's joint vector: what the tests check the CLIK's own error measures against, sharing
/// none of its code (not its column layout, joint split, grasp or pin frame).
#[derive(Debug)]
pub struct HandFk {
    left: Chain<9>,
    right: Chain<9>,
    left_joints: [usize; 9],
    right_joints: [usize; 9],
}

/// The rolling pin as the two holding points place it.
#[derive(Debug, Clone, Copy)]
pub struct PinGeometry {
    /// Left grasp link.
    pub left: Isometry3<f64>,
    /// Right grasp link.
    pub right: Isometry3<f64>,
    /// Middle of the two holding points.
    pub middle: Vector3<f64>,
    /// Unit axis from the left holding point to the right one.
    pub axis: Unit<Vector3<f64>>,
    /// Distance between the holding points.
    pub separation: f64,
}

impl HandFk {
    /// The chains of the embedded RoDyMan model.
    pub fn new() -> Self {
        let robot = hw_config::model::rodyman_urdf();
        let chain = |tip| Chain::<9>::from_urdf(&robot, BASE_LINK, tip).expect("arm chain");
        let (left, right) = (chain(LEFT_GRASP_LINK), chain(RIGHT_GRASP_LINK));
        let index = |c: &Chain<9>| -> [usize; 9] {
            core::array::from_fn(|i| {
                let name = &c.joint_names()[i];
                JOINT_NAMES
                    .iter()
                    .position(|n| n == name)
                    .unwrap_or_else(|| panic!("{name} is not in JOINT_NAMES"))
            })
        };
        HandFk {
            left_joints: index(&left),
            right_joints: index(&right),
            left,
            right,
        }
    }

    /// The pin at the joints `q` (JOINT_NAMES order; the 16 CLIK joints are enough).
    pub fn pin(&self, q: &[f64]) -> PinGeometry {
        let pick = |idx: &[usize; 9]| nalgebra::SVector::<f64, 9>::from_fn(|i, _| q[idx[i]]);
        let left = self.left.fk(&pick(&self.left_joints));
        let right = self.right.fk(&pick(&self.right_joints));
        let (pl, pr) = (left.translation.vector, right.translation.vector);
        let (axis, separation) = Unit::new_and_get(pr - pl);
        PinGeometry {
            left,
            right,
            middle: (pl + pr) * 0.5,
            axis,
            separation,
        }
    }
}

/// Angle between two directions, radians; accurate near zero too (where `acos` of the dot
/// product rounds small angles to 0).
pub fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// The pin pose a RobotState reports as measured, as an isometry (base frame).
pub fn pose_iso(p: &ipc_schema::Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(Vector3::from(p.position)),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            p.orientation_xyzw[3],
            p.orientation_xyzw[0],
            p.orientation_xyzw[1],
            p.orientation_xyzw[2],
        )),
    )
}
