//! Neck pointing: keeps the head camera's optical axis on a point of the plate.
//!
//! Commanded on its own, beside the bimanual CLIK (issue 3): the torso joints belong to the arm
//! task, so the neck compensates whatever the torso does and turns the camera so that its optical
//! axis (z of the optical frame) passes through the target (`rt.neck_target_in_plate` through
//! `plate_in_base`), for perception after each action. The chain is base -> camera optical frame
//! (torso 2 + neck 2); only the two neck joints are solved, by damped least squares on the
//! pointing error, with the same whole-step limiting as the arms.

use crate::limits::{limit_step, JointBounds, Limiting};
use hw_config::kinematics::Chain;
use nalgebra::{Matrix2, SVector, Vector2, Vector3};

/// Joints of the camera chain: torso 2 + neck 2.
pub const CAMERA_CHAIN_JOINTS: usize = 4;

/// Damping of the 2 x 2 pointing solve: keeps the step bounded when the target is along a
/// neck axis.
const POINTING_DAMPING: f64 = 0.05;

/// Result of one neck step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeckStep {
    /// Neck joint velocities (neck 1, neck 2).
    pub dq: Vector2<f64>,
    /// Angle between the optical axis and the direction to the target, radians.
    pub pointing_error: f64,
    /// How the step was limited.
    pub limiting: Limiting,
}

/// The neck pointing controller.
#[derive(Debug, Clone)]
pub struct NeckPointer {
    chain: Chain<CAMERA_CHAIN_JOINTS>,
    target: Vector3<f64>,
    gain: f64,
    bounds: JointBounds<2>,
    dt: f64,
}

impl NeckPointer {
    /// Points the camera of `chain` (base -> optical frame, torso first) at `target_in_base`.
    pub fn new(
        chain: Chain<CAMERA_CHAIN_JOINTS>,
        target_in_base: Vector3<f64>,
        gain: f64,
        bounds: JointBounds<2>,
        dt: f64,
    ) -> Self {
        NeckPointer {
            chain,
            target: target_in_base,
            gain,
            bounds,
            dt,
        }
    }

    /// The target in base coordinates.
    pub fn target(&self) -> Vector3<f64> {
        self.target
    }

    /// Angle between the optical axis and the target direction at torso `torso`, neck `neck`.
    pub fn pointing_error(&self, torso: &Vector2<f64>, neck: &Vector2<f64>) -> f64 {
        let q = SVector::<f64, 4>::new(torso[0], torso[1], neck[0], neck[1]);
        let cam = self.chain.fk(&q);
        let axis = cam.rotation * Vector3::z();
        let to = (self.target - cam.translation.vector).normalize();
        axis.dot(&to).clamp(-1.0, 1.0).acos()
    }

    /// One step: neck velocity for this period, given the torso position and the torso velocity
    /// the arm CLIK commands (compensated), and the neck position and last velocity.
    pub fn step(
        &self,
        torso: &Vector2<f64>,
        torso_velocity: &Vector2<f64>,
        neck: &Vector2<f64>,
        neck_velocity: &Vector2<f64>,
    ) -> NeckStep {
        let q = SVector::<f64, 4>::new(torso[0], torso[1], neck[0], neck[1]);
        let (cam, jac) = self.chain.fk_jacobian(&q);
        let axis = cam.rotation * Vector3::z();
        let to = (self.target - cam.translation.vector)
            .try_normalize(1e-9)
            .unwrap_or(axis);
        // Rotation vector taking the axis onto the direction: |a x d| = sin(angle).
        let cross = axis.cross(&to);
        let sin = cross.norm();
        let cos = axis.dot(&to).clamp(-1.0, 1.0);
        let angle = sin.atan2(cos);
        let error_vec = if sin > 1e-12 {
            cross * (angle / sin)
        } else {
            Vector3::zeros()
        };
        // Angular rows: columns 0..2 torso (known motion), 2..4 neck (solved).
        let w_torso = jac.fixed_view::<3, 2>(3, 0) * torso_velocity;
        let jn = jac.fixed_view::<3, 2>(3, 2).into_owned();
        // Only rotation about axes perpendicular to the optical axis moves the pointing; the
        // roll about the optical axis is left free.
        let project = |w: Vector3<f64>| w - axis * axis.dot(&w);
        let wanted = project(error_vec * self.gain - w_torso);
        let jp = nalgebra::Matrix3x2::from_columns(&[
            project(jn.column(0).into_owned()),
            project(jn.column(1).into_owned()),
        ]);
        let m: Matrix2<f64> =
            jp.transpose() * jp + Matrix2::identity() * (POINTING_DAMPING * POINTING_DAMPING);
        let proposed = m
            .try_inverse()
            .map(|mi| mi * (jp.transpose() * wanted))
            .unwrap_or_else(Vector2::zeros);
        let proposed = if proposed.iter().all(|v| v.is_finite()) {
            proposed
        } else {
            Vector2::zeros()
        };
        let (dq, limiting) = limit_step(&self.bounds, neck, neck_velocity, &proposed, self.dt);
        NeckStep {
            dq,
            pointing_error: angle,
            limiting,
        }
    }
}
