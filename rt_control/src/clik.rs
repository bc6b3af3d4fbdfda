//! Bimanual closed-loop inverse kinematics (CLIK) in the cooperative task space (chapter 9.7,
//! seed ref. \[284\], Siciliano et al.; DESIGN.md section 4).
//!
//! Place in the data flow: the controller hands each 1 kHz cycle the rolling-pin reference
//! (a ToolPath sample) and the commanded joint state; [`BimanualClik::step`] returns the joint
//! velocity for this period, already limited, which the controller integrates into the position
//! setpoints for the drives.
//!
//! Joints: the 16 CLIK joints in `hw_config::model::JOINT_NAMES` order, torso 2 (shared by both
//! arms) + left arm 7 + right arm 7, from two `Chain<9>` (base -> left grasp, base -> right grasp).
//!
//! Task (12 rows), all in base axes:
//! - absolute: position of the pin's middle (midpoint of the two holding points) and orientation
//!   of the pin (the midpoint rotation of the two pin frames implied by each hand through its grasp);
//! - relative: right holding point minus left one, held at `grip_separation` along the pin axis,
//!   and the two hands' pin frames held equal (the grasp is rigid).
//!
//! J_abs = (J_L + J_R) / 2 and J_rel = J_R - J_L with each arm's Jacobian spread over the 16
//! columns. J_abs's angular rows are exact only where the two hands' pin frames coincide: the pin
//! turns at w_M = (w_L + w_R) / 2 - tan(theta / 4) / 2 * n x (w_R - w_L), theta n the rotation
//! from the left hand's pin frame to the right one's, so the mean is off by at most
//! tan(theta / 4) / 2 |w_R - w_L| (`tests/clik.rs` checks both against central differences). The
//! relative task holds theta near zero (a grasp held to 1 mrad leaves 1.3e-4 of |w_R - w_L|), and
//! the feedback on the pin's orientation error absorbs the rest.
//!
//! The step is damped least squares with a damping that rises only near singularities
//! (Nakamura/Maciejewski: lambda^2 = (1 - (s_min/eps)^2) lambda_max^2 below eps), where s_min is
//! tracked by inverse iteration on J J^T (the Cholesky factor is needed anyway, and the vector of
//! the previous cycle is an excellent start, so three triangular solves replace an SVD). The
//! redundancy (16 - 12 = 4 DoF) drives a natural posture (Fig. 9.10/9.11) and keeps joints away
//! from their limits through the projector I - J^+ J. Joint velocity, acceleration and position
//! limits scale the whole step (`crate::limits`), never one joint.
//!
//! Pin frame convention: x along the pin axis from the left holding point to the right one, z up
//! for a level pin. The pin is symmetric about its middle, so a reference whose x axis points the
//! other way is taken turned by 180 degrees about its z axis (the same physical pose), and the
//! roll of a reference about the pin axis is honoured as given.

use crate::limits::{
    limit_step_saturated, velocity_box, JointBounds, Limiting, PLANNED_BRAKING_SHARE,
};
use hw_config::kinematics::Chain;
use nalgebra::{Cholesky, Isometry3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

/// Number of CLIK joints.
pub const CLIK_JOINTS: usize = 16;
/// Rows of the cooperative task.
pub const TASK_ROWS: usize = 12;
/// Joints of one arm chain (torso 2 + arm 7).
pub const ARM_CHAIN_JOINTS: usize = 9;

/// Joint-space vector of the 16 CLIK joints.
pub type JointVec = SVector<f64, CLIK_JOINTS>;
/// Task-space vector: absolute linear, absolute angular, relative linear, relative angular.
pub type TaskVec = SVector<f64, TASK_ROWS>;
/// Cooperative task Jacobian.
pub type TaskJacobian = SMatrix<f64, TASK_ROWS, CLIK_JOINTS>;
/// One arm chain's joint vector.
pub type ArmVec = SVector<f64, ARM_CHAIN_JOINTS>;

/// Regularisation of J J^T for the null-space projector and the inverse iteration: small against
/// any physical singular value squared (1e-4 m^2 scale), large enough to keep the Cholesky
/// factor finite at an exact singularity.
const PROJECTOR_EPS: f64 = 1e-10;
/// Inverse-iteration steps per cycle (warm-started from the previous cycle).
const INVERSE_ITERATIONS: usize = 3;

/// Why a CLIK step was refused. Small and `Copy`: returned from the 1 kHz thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ClikError {
    /// The reference has a NaN/infinite component or a quaternion far from unit norm.
    #[error("reference is not a finite pose with a unit quaternion")]
    NanReference,
    /// The reference lies outside the arms' reach, or the pin could not get within the
    /// configured distance of it for the configured number of cycles.
    #[error("reference outside the reachable workspace")]
    UnreachableReference,
    /// The joint state handed in is not finite.
    #[error("joint state is not finite")]
    NanState,
}

/// Rolling-pin reference of one cycle, in base axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinReference {
    /// Pose of the pin frame (middle of the pin).
    pub pose: Isometry3<f64>,
    /// Linear velocity of the middle, m/s.
    pub linear_velocity: Vector3<f64>,
    /// Angular velocity, rad/s.
    pub angular_velocity: Vector3<f64>,
}

impl PinReference {
    /// A still reference at `pose`.
    pub fn hold(pose: Isometry3<f64>) -> Self {
        PinReference {
            pose,
            linear_velocity: Vector3::zeros(),
            angular_velocity: Vector3::zeros(),
        }
    }

    /// From a ToolPath sample; refuses non-finite values and non-unit quaternions.
    pub fn from_sample(s: &ipc_schema::PinSample) -> Result<Self, ClikError> {
        let p = s.pose.position;
        let o = s.pose.orientation_xyzw;
        let all_finite = p.iter().chain(o.iter()).all(|v| v.is_finite())
            && s.linear_velocity.iter().all(|v| v.is_finite())
            && s.angular_velocity.iter().all(|v| v.is_finite());
        if !all_finite {
            return Err(ClikError::NanReference);
        }
        let quat = nalgebra::Quaternion::new(o[3], o[0], o[1], o[2]);
        let norm = quat.norm();
        if !(0.99..=1.01).contains(&norm) {
            return Err(ClikError::NanReference);
        }
        Ok(PinReference {
            pose: Isometry3::from_parts(
                Translation3::new(p[0], p[1], p[2]),
                UnitQuaternion::from_quaternion(quat),
            ),
            linear_velocity: Vector3::from(s.linear_velocity),
            angular_velocity: Vector3::from(s.angular_velocity),
        })
    }
}

/// How each hand holds the pin: its orientation in the pin frame, and the distance between the
/// holding points along the pin axis (left at -separation/2, right at +separation/2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grasp {
    /// Distance between the two holding points, metres.
    pub separation: f64,
    /// Orientation of the left grasp link in the pin frame.
    pub left_in_pin: UnitQuaternion<f64>,
    /// Orientation of the right grasp link in the pin frame.
    pub right_in_pin: UnitQuaternion<f64>,
}

impl Grasp {
    /// The grasp as the hands hold the pin now: the pin axis runs from the left holding point to
    /// the right one, the pin frame's z is the base z made orthogonal to it (base x when the pin
    /// is vertical), and each hand's orientation in that frame is recorded. Done once when the
    /// drives come up, so whatever grasp the robot has is the one it keeps.
    pub fn capture(hands: &HandPoses, separation: f64) -> Self {
        let pin =
            pin_frame_from_axis(&(hands.right.translation.vector - hands.left.translation.vector));
        Grasp {
            separation,
            left_in_pin: pin.inverse() * hands.left.rotation,
            right_in_pin: pin.inverse() * hands.right.rotation,
        }
    }
}

/// Orientation whose x axis is `axis` and whose z axis is as close to base z as possible.
fn pin_frame_from_axis(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    let x = axis
        .try_normalize(1e-9)
        .unwrap_or_else(|| Vector3::new(0.0, -1.0, 0.0));
    let up = if x.z.abs() < 0.95 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let y = up.cross(&x).normalize();
    let z = x.cross(&y);
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]))
}

/// Poses of the two grasp links in base axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandPoses {
    /// Left grasp link.
    pub left: Isometry3<f64>,
    /// Right grasp link.
    pub right: Isometry3<f64>,
}

/// Gains, damping and limits of the CLIK.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClikSettings {
    /// Control period, seconds.
    pub dt: f64,
    /// Absolute position gain, 1/s.
    pub position_gain: f64,
    /// Absolute orientation gain, 1/s.
    pub orientation_gain: f64,
    /// Relative (grasp) gain, 1/s.
    pub relative_gain: f64,
    /// Largest damping lambda_max (m or rad per unit velocity).
    pub damping_max: f64,
    /// Smallest singular value eps below which damping starts.
    pub singular_threshold: f64,
    /// Null-space joint-limit avoidance gain, rad/s at the limit.
    pub joint_limit_gain: f64,
    /// Fraction of each joint's range, at either end, where the joint-limit term acts.
    pub joint_limit_band: f64,
    /// Null-space natural-posture gain, 1/s.
    pub posture_gain: f64,
    /// Natural posture of the 16 joints (chapter Fig. 9.11).
    pub posture: JointVec,
    /// Position, velocity and acceleration limits of the 16 joints.
    pub bounds: JointBounds<CLIK_JOINTS>,
    /// Distance between the holding points, metres.
    pub grip_separation: f64,
    /// Pin position error (m) beyond which a lack of progress for `unreachable_cycles` refuses
    /// the reference.
    pub unreachable_error: f64,
    /// See `unreachable_error`.
    pub unreachable_cycles: u32,
}

/// Task-space errors of one cycle (before the step).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TaskErrors {
    /// |p_ref - p_pin|, metres.
    pub pin_position: f64,
    /// Angle between the reference and the pin orientation, radians.
    pub pin_orientation: f64,
    /// |p_R - p_L - separation * axis|, metres.
    pub relative_position: f64,
    /// Angle between the two hands' pin frames, radians.
    pub relative_orientation: f64,
}

/// Result of one CLIK step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClikStep {
    /// Joint velocity to apply over this period (limits included).
    pub dq: JointVec,
    /// How the proposed step was limited.
    pub limiting: Limiting,
    /// Estimated smallest singular value of the task Jacobian.
    pub sigma_min: f64,
    /// Damping lambda used.
    pub damping: f64,
    /// Errors at the start of the step.
    pub errors: TaskErrors,
    /// Pin pose at the start of the step.
    pub pin: Isometry3<f64>,
}

/// Everything of one evaluation of the two chains at `q`.
#[derive(Debug, Clone, Copy)]
pub struct TaskState {
    /// Grasp link poses.
    pub hands: HandPoses,
    /// Pin pose.
    pub pin: Isometry3<f64>,
    /// Cooperative task Jacobian.
    pub jacobian: TaskJacobian,
}

/// The bimanual CLIK solver. Construction allocates (chains, envelope); [`BimanualClik::step`]
/// does not.
#[derive(Debug, Clone)]
pub struct BimanualClik {
    left: Chain<ARM_CHAIN_JOINTS>,
    right: Chain<ARM_CHAIN_JOINTS>,
    settings: ClikSettings,
    grasp: Grasp,
    /// Warm start of the inverse iteration (unit vector, last smallest eigenvector of J J^T).
    min_direction: TaskVec,
    /// Largest distance of a grasp link from the base origin over the sampled joint space.
    reach: f64,
    far_cycles: u32,
    best_error: f64,
}

/// Splits the 16 CLIK joints into the two arm chains' vectors (the torso appears in both).
pub fn split_joints(q: &JointVec) -> (ArmVec, ArmVec) {
    let left = ArmVec::from_fn(|i, _| q[i]);
    let right = ArmVec::from_fn(|i, _| if i < 2 { q[i] } else { q[i + 7] });
    (left, right)
}

impl BimanualClik {
    /// A solver over the two chains (base -> left grasp, base -> right grasp), whose first two
    /// joints must be the torso. The grasp starts as the nominal one (hands' orientation equal to
    /// the pin frame's); call [`BimanualClik::set_grasp`] with the captured grasp.
    pub fn new(
        left: Chain<ARM_CHAIN_JOINTS>,
        right: Chain<ARM_CHAIN_JOINTS>,
        settings: ClikSettings,
    ) -> Self {
        let reach = sampled_reach(&left).max(sampled_reach(&right));
        BimanualClik {
            left,
            right,
            grasp: Grasp {
                separation: settings.grip_separation,
                left_in_pin: UnitQuaternion::identity(),
                right_in_pin: UnitQuaternion::identity(),
            },
            settings,
            min_direction: TaskVec::from_element(1.0 / (TASK_ROWS as f64).sqrt()),
            reach,
            far_cycles: 0,
            best_error: f64::INFINITY,
        }
    }

    /// The settings.
    pub fn settings(&self) -> &ClikSettings {
        &self.settings
    }

    /// Replaces the settings (gains, posture, limits); the grasp is kept.
    pub fn set_settings(&mut self, settings: ClikSettings) {
        self.settings = settings;
    }

    /// The grasp in use.
    pub fn grasp(&self) -> &Grasp {
        &self.grasp
    }

    /// Uses `grasp` from now on.
    pub fn set_grasp(&mut self, grasp: Grasp) {
        self.grasp = grasp;
    }

    /// Largest distance of a grasp link from the base origin (sampled at construction).
    pub fn reach(&self) -> f64 {
        self.reach
    }

    /// Forgets the unreachable-reference counter (e.g. at the start of a path).
    pub fn reset(&mut self) {
        self.far_cycles = 0;
        self.best_error = f64::INFINITY;
    }

    /// The grasp link poses at `q`.
    pub fn hands(&self, q: &JointVec) -> HandPoses {
        let (ql, qr) = split_joints(q);
        HandPoses {
            left: self.left.fk(&ql),
            right: self.right.fk(&qr),
        }
    }

    /// The pin pose the hands imply through the grasp: middle of the holding points, midpoint of
    /// the two pin orientations.
    pub fn pin_pose(&self, hands: &HandPoses) -> Isometry3<f64> {
        let p = (hands.left.translation.vector + hands.right.translation.vector) * 0.5;
        let (rl, rr) = self.pin_rotations(hands);
        Isometry3::from_parts(Translation3::from(p), midpoint(&rl, &rr))
    }

    fn pin_rotations(&self, hands: &HandPoses) -> (UnitQuaternion<f64>, UnitQuaternion<f64>) {
        (
            hands.left.rotation * self.grasp.left_in_pin.inverse(),
            hands.right.rotation * self.grasp.right_in_pin.inverse(),
        )
    }

    /// Hands, pin and cooperative Jacobian at `q`.
    pub fn task_state(&self, q: &JointVec) -> TaskState {
        let (ql, qr) = split_joints(q);
        let (tl, jl) = self.left.fk_jacobian(&ql);
        let (tr, jr) = self.right.fk_jacobian(&qr);
        let mut j = TaskJacobian::zeros();
        for r in 0..6 {
            for c in 0..2 {
                j[(r, c)] = 0.5 * (jl[(r, c)] + jr[(r, c)]);
                j[(6 + r, c)] = jr[(r, c)] - jl[(r, c)];
            }
            for c in 0..7 {
                j[(r, 2 + c)] = 0.5 * jl[(r, 2 + c)];
                j[(r, 9 + c)] = 0.5 * jr[(r, 2 + c)];
                j[(6 + r, 2 + c)] = -jl[(r, 2 + c)];
                j[(6 + r, 9 + c)] = jr[(r, 2 + c)];
            }
        }
        let hands = HandPoses {
            left: tl,
            right: tr,
        };
        TaskState {
            pin: self.pin_pose(&hands),
            hands,
            jacobian: j,
        }
    }

    /// The reference with its axis turned to the side the hands hold (the pin is symmetric).
    fn oriented_reference(&self, state: &TaskState, reference: &PinReference) -> PinReference {
        let axis_ref = reference.pose.rotation * Vector3::x();
        let axis_now = state.pin.rotation * Vector3::x();
        if axis_ref.dot(&axis_now) >= 0.0 {
            return *reference;
        }
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), core::f64::consts::PI);
        let mut r = *reference;
        r.pose.rotation = reference.pose.rotation * turn;
        r
    }

    /// Task errors and the commanded task velocity (feed-forward plus feedback).
    fn task_velocity(&self, state: &TaskState, r: &PinReference) -> (TaskVec, TaskErrors) {
        let s = &self.settings;
        let pin = &state.pin;
        let e_ap = r.pose.translation.vector - pin.translation.vector;
        let e_ao = (r.pose.rotation * pin.rotation.inverse()).scaled_axis();
        let axis_ref = r.pose.rotation * Vector3::x();
        let rel_des = axis_ref * self.grasp.separation;
        let rel = state.hands.right.translation.vector - state.hands.left.translation.vector;
        let e_rp = rel_des - rel;
        let (rl, rr) = self.pin_rotations(&state.hands);
        // Rotation that takes the right hand's pin frame onto the left one's: commanding the
        // relative angular velocity w_R - w_L along it closes the gap.
        let e_ro = (rl * rr.inverse()).scaled_axis();
        // The holding points turn with the reference: d/dt (R_ref s x) = w_ref x (R_ref s x).
        let rel_ff = r.angular_velocity.cross(&rel_des);
        let mut v = TaskVec::zeros();
        for i in 0..3 {
            v[i] = r.linear_velocity[i] + s.position_gain * e_ap[i];
            v[3 + i] = r.angular_velocity[i] + s.orientation_gain * e_ao[i];
            v[6 + i] = rel_ff[i] + s.relative_gain * e_rp[i];
            v[9 + i] = s.relative_gain * e_ro[i];
        }
        let errors = TaskErrors {
            pin_position: e_ap.norm(),
            pin_orientation: e_ao.norm(),
            relative_position: e_rp.norm(),
            relative_orientation: e_ro.norm(),
        };
        (v, errors)
    }

    /// Null-space velocity: keep joints out of the end bands of their ranges and drift toward
    /// the natural posture.
    pub fn null_space_velocity(&self, q: &JointVec) -> JointVec {
        let s = &self.settings;
        let b = &s.bounds;
        JointVec::from_fn(|i, _| {
            let band = s.joint_limit_band * (b.upper[i] - b.lower[i]);
            let mut z = -s.posture_gain * (q[i] - s.posture[i]);
            if band > 0.0 {
                if q[i] > b.upper[i] - band {
                    z -= s.joint_limit_gain * (q[i] - (b.upper[i] - band)) / band;
                } else if q[i] < b.lower[i] + band {
                    z += s.joint_limit_gain * ((b.lower[i] + band) - q[i]) / band;
                }
            }
            z
        })
    }

    /// Projects `z` onto the null space of `j`: z - J^T (J J^T)^-1 J z (regularised by
    /// `PROJECTOR_EPS`), so that J times the result is zero up to rounding.
    pub fn project_null(j: &TaskJacobian, z: &JointVec) -> Option<JointVec> {
        let a =
            j * j.transpose() + SMatrix::<f64, TASK_ROWS, TASK_ROWS>::identity() * PROJECTOR_EPS;
        let chol = Cholesky::new(a)?;
        Some(z - j.transpose() * chol.solve(&(j * z)))
    }

    /// Smallest singular value of the task Jacobian by inverse iteration on J J^T, warm-started
    /// from the previous cycle's vector. Exposed for tests against an SVD.
    pub fn estimate_sigma_min(&mut self, j: &TaskJacobian) -> Option<f64> {
        let a = j * j.transpose();
        let chol =
            Cholesky::new(a + SMatrix::<f64, TASK_ROWS, TASK_ROWS>::identity() * PROJECTOR_EPS)?;
        Some(self.inverse_iteration(&a, &chol))
    }

    fn inverse_iteration(
        &mut self,
        a: &SMatrix<f64, TASK_ROWS, TASK_ROWS>,
        chol: &Cholesky<f64, nalgebra::Const<TASK_ROWS>>,
    ) -> f64 {
        let mut x = self.min_direction;
        for _ in 0..INVERSE_ITERATIONS {
            let y = chol.solve(&x);
            let n = y.norm();
            if !(n.is_finite() && n > 0.0) {
                break;
            }
            x = y / n;
        }
        self.min_direction = x;
        // Rayleigh quotient: an upper bound of the smallest eigenvalue, exact at convergence.
        (x.dot(&(a * x))).max(0.0).sqrt()
    }

    /// Damping for a smallest singular value `sigma_min`.
    pub fn damping_for(&self, sigma_min: f64) -> f64 {
        let eps = self.settings.singular_threshold;
        if sigma_min >= eps || eps <= 0.0 {
            0.0
        } else {
            let r = sigma_min / eps;
            ((1.0 - r * r) * self.settings.damping_max * self.settings.damping_max).sqrt()
        }
    }

    /// Whether a reference is outside the arms' envelope: a holding point farther from the base
    /// origin than any grasp link gets.
    pub fn outside_envelope(&self, reference: &PinReference) -> bool {
        let half = reference.pose.rotation * Vector3::x() * (self.grasp.separation * 0.5);
        let c = reference.pose.translation.vector;
        let margin = 0.02;
        (c - half).norm() > self.reach + margin || (c + half).norm() > self.reach + margin
    }

    /// Damped least-squares task velocity plus the projected null-space velocity `z` for the
    /// task Jacobian `j`; returns the joint velocity, the estimated s_min and the damping.
    fn solve_dls(
        &mut self,
        j: &TaskJacobian,
        v: &TaskVec,
        z: &JointVec,
    ) -> Result<(JointVec, f64, f64), ClikError> {
        let eye = SMatrix::<f64, TASK_ROWS, TASK_ROWS>::identity();
        let a = j * j.transpose();
        let chol_proj = Cholesky::new(a + eye * PROJECTOR_EPS).ok_or(ClikError::NanState)?;
        let sigma_min = self.inverse_iteration(&a, &chol_proj);
        let damping = self.damping_for(sigma_min);
        let task_dq = if damping > 0.0 {
            let chol = Cholesky::new(a + eye * (damping * damping + PROJECTOR_EPS))
                .ok_or(ClikError::NanState)?;
            j.transpose() * chol.solve(v)
        } else {
            j.transpose() * chol_proj.solve(v)
        };
        let null_dq = z - j.transpose() * chol_proj.solve(&(j * z));
        let dq = task_dq + null_dq;
        if dq.iter().all(|x| x.is_finite()) {
            Ok((dq, sigma_min, damping))
        } else {
            Err(ClikError::NanState)
        }
    }

    /// One CLIK step from the commanded joint positions `q` (with last period's velocity
    /// `dq_prev`) toward `reference`. Real-time safe: fixed-size arithmetic, no allocation, no
    /// panic.
    pub fn step(
        &mut self,
        q: &JointVec,
        dq_prev: &JointVec,
        reference: &PinReference,
    ) -> Result<ClikStep, ClikError> {
        if !(q.iter().all(|v| v.is_finite()) && dq_prev.iter().all(|v| v.is_finite())) {
            return Err(ClikError::NanState);
        }
        if !reference_is_finite(reference) {
            return Err(ClikError::NanReference);
        }
        if self.outside_envelope(reference) {
            return Err(ClikError::UnreachableReference);
        }
        let state = self.task_state(q);
        let r = self.oriented_reference(&state, reference);
        let (v, errors) = self.task_velocity(&state, &r);
        let s = self.settings;
        // Unreachable: farther than `unreachable_error` and no millimetre of progress for
        // `unreachable_cycles` (a large but feasible move keeps making progress).
        if errors.pin_position <= s.unreachable_error {
            self.far_cycles = 0;
            self.best_error = errors.pin_position;
        } else if errors.pin_position < self.best_error - 1e-3 {
            self.best_error = errors.pin_position;
            self.far_cycles = 0;
        } else {
            self.far_cycles = self.far_cycles.saturating_add(1);
            if self.far_cycles >= s.unreachable_cycles {
                return Err(ClikError::UnreachableReference);
            }
        }

        // Joints that the task would push through a position limit (the braking-distance bound
        // of `crate::limits`) are taken out of the task at the speed that bound allows, and the
        // other joints re-solved for the rest of the task velocity: saturation in the null space
        // (Flacco, De Luca, Khatib), reduced to a few passes. Without it, a joint at its limit
        // would freeze the whole robot through the uniform scaling that follows.
        let (lo, hi) = velocity_box(&s.bounds, q, PLANNED_BRAKING_SHARE, s.dt);
        let z_full = self.null_space_velocity(q);
        let mut active = [true; CLIK_JOINTS];
        let mut saturated = JointVec::zeros();
        let mut proposed = JointVec::zeros();
        let mut sigma_min = 0.0;
        let mut damping = 0.0;
        for pass in 0..4 {
            let mut j = state.jacobian;
            let mut z = z_full;
            for (c, on) in active.iter().enumerate() {
                if !on {
                    j.column_mut(c).fill(0.0);
                    z[c] = 0.0;
                }
            }
            let v_rest = v - state.jacobian * saturated;
            let (dq, sm, dmp) = self.solve_dls(&j, &v_rest, &z)?;
            proposed = dq + saturated;
            sigma_min = sm;
            damping = dmp;
            let mut changed = false;
            for c in 0..CLIK_JOINTS {
                if !active[c] {
                    continue;
                }
                // Only position-derived bounds saturate; plain speed limits are left to the
                // uniform scaling, which keeps the path.
                if hi[c] < s.bounds.velocity[c] && proposed[c] > hi[c] {
                    active[c] = false;
                    saturated[c] = hi[c];
                    changed = true;
                } else if lo[c] > -s.bounds.velocity[c] && proposed[c] < lo[c] {
                    active[c] = false;
                    saturated[c] = lo[c];
                    changed = true;
                }
            }
            if !changed || pass == 3 {
                break;
            }
        }
        let saturated: [bool; CLIK_JOINTS] = core::array::from_fn(|c| !active[c]);
        let (dq, limiting) =
            limit_step_saturated(&s.bounds, q, dq_prev, &proposed, &saturated, s.dt);
        Ok(ClikStep {
            dq,
            limiting,
            sigma_min,
            damping,
            errors,
            pin: state.pin,
        })
    }
}

fn reference_is_finite(r: &PinReference) -> bool {
    let c = r.pose.rotation.coords;
    r.pose.translation.vector.iter().all(|v| v.is_finite())
        && c.iter().all(|v| v.is_finite())
        && r.linear_velocity.iter().all(|v| v.is_finite())
        && r.angular_velocity.iter().all(|v| v.is_finite())
}

/// Rotation halfway between `a` and `b` along the shortest arc (no panic at 180 degrees, where
/// any halfway rotation is as good).
pub fn midpoint(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let delta = (a.inverse() * b).scaled_axis();
    a * UnitQuaternion::from_scaled_axis(delta * 0.5)
}

/// Largest distance of the chain's tip from the base origin over a seeded sample of its joint
/// space (construction only).
fn sampled_reach(chain: &Chain<ARM_CHAIN_JOINTS>) -> f64 {
    let limits = chain.limits();
    // Small LCG: deterministic, no dependency; quality is irrelevant for an envelope.
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut reach: f64 = 0.0;
    for _ in 0..4096 {
        let q = ArmVec::from_fn(|i, _| {
            let l = &limits[i];
            let (lo, hi) = if l.lower.is_finite() && l.upper.is_finite() && l.upper > l.lower {
                (l.lower, l.upper)
            } else {
                (-core::f64::consts::PI, core::f64::consts::PI)
            };
            lo + (hi - lo) * next()
        });
        reach = reach.max(chain.fk(&q).translation.vector.norm());
    }
    reach
}
