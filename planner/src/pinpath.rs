//! Rolling-pin path of chapter 9.6 (Fig. 9.8/9.9): for one action, the routine
//! ready pose -> above the dough centre -> down to the pin height -> the primitive at constant
//! height and angle from the centre outward past the edge -> up -> final pose -> ready pose,
//! each move jerk-limited with the official `ruckig` crate and sampled at 1 kHz into
//! `ipc_schema::ToolPath` chunks for rt_control, with the two holding points' paths.
//!
//! Every move is a straight line in (x, y, z, yaw) of the plate frame D, so one ruckig DoF is
//! planned per move, the path parameter s in [0, 1], with its limits taken from the linear and
//! angular limits over the move's length and turn: the pin then follows the line exactly and
//! every coordinate inherits the jerk limit. Ruckig allocates on every call, which is why this
//! runs in the planner and never in rt_control's 1 kHz loop (DESIGN.md section 3).
//!
//! Pin frame: x along the pin axis (horizontal, perpendicular to the travel phi), z up as D's.
//! Of the axis's two senses (the same line, the hands swapped) [`axis_yaw`] gives the one within
//! 90 degrees of the ready pose's yaw, and the caller may take the other ([`other_sense`]) when
//! the arms cannot reach the first: the planner chooses by its reach model
//! (`search::Bounds::pass_yaw`, `hw_config::reach`).

use std::f64::consts::PI;

use hw_config::dough::{wrap_angle, DoughShape};
use hw_config::map::HardwareMap;
use ipc_schema::{PathPhase, PinSample, Pose, ToolPath, TOOL_PATH_CHUNK};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

use crate::state::Action;

/// Why a path could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    /// Limits that are zero, negative or not finite.
    #[error("pin path limits: {0}")]
    BadLimits(String),
    /// Ruckig refused a move.
    #[error("ruckig could not plan the {phase} move: {result}")]
    Ruckig {
        /// Which move.
        phase: &'static str,
        /// Ruckig's result code.
        result: String,
    },
}

/// Everything the path needs from the hardware map.
#[derive(Debug, Clone, PartialEq)]
pub struct PinPathParams {
    /// Pin midpoint at the ready pose, in D.
    pub ready: [f64; 3],
    /// Pin midpoint after an action, in D.
    pub final_pose: [f64; 3],
    /// Height above the dough top for the moves above it.
    pub clearance: f64,
    /// Speed along the primitive, m/s.
    pub primitive_speed: f64,
    /// [linear m/s, angular rad/s].
    pub max_velocity: [f64; 2],
    /// [linear, angular].
    pub max_acceleration: [f64; 2],
    /// [linear, angular].
    pub max_jerk: [f64; 2],
    /// Start and end of the primitive beyond the dough edge, metres.
    pub pass_margin: f64,
    /// Pin radius (the height delta is from the plate to the pin surface).
    pub pin_radius: f64,
    /// Distance between the holding points.
    pub grip_separation: f64,
    /// Plate frame D in the robot base frame.
    pub plate_in_base: Isometry3<f64>,
    /// Sample period, seconds (rt_control's period).
    pub dt: f64,
}

impl PinPathParams {
    /// The parameters of a hardware map.
    pub fn from_map(map: &HardwareMap) -> Self {
        let p = &map.pin_path;
        PinPathParams {
            ready: p.ready_position_in_plate,
            final_pose: p.final_position_in_plate,
            clearance: p.clearance,
            primitive_speed: p.primitive_speed,
            max_velocity: p.max_velocity,
            max_acceleration: p.max_acceleration,
            max_jerk: p.max_jerk,
            pass_margin: p.pass_margin,
            pin_radius: map.rolling_pin.radius,
            grip_separation: map.rolling_pin.grip_separation,
            plate_in_base: map.plate_in_base(),
            dt: map.period(),
        }
    }
}

/// One 1 kHz sample in D.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PathPoint {
    /// Time since the start of the path, s.
    pub t: f64,
    /// Which part of the routine.
    #[serde(serialize_with = "phase_name")]
    pub phase: PathPhase,
    /// Pin midpoint in D.
    pub position: [f64; 3],
    /// Direction of the pin axis from +x of D, radians.
    pub yaw: f64,
    /// Midpoint velocity in D.
    pub velocity: [f64; 3],
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
}

fn phase_name<S: serde::Serializer>(p: &PathPhase, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(match p {
        PathPhase::Connecting => "connecting",
        PathPhase::Primitive => "primitive",
        PathPhase::Hold => "hold",
    })
}

/// The sampled path of one action.
#[derive(Debug, Clone)]
pub struct PinPath {
    /// Samples at the period, first at t = 0.
    pub points: Vec<PathPoint>,
    /// Plate frame in the base frame.
    pub plate_in_base: Isometry3<f64>,
    /// Distance between the holding points.
    pub grip_separation: f64,
}

/// The pin axis direction for travel `phi`: perpendicular to it, folded into [-pi/2, pi/2], so
/// that the pin turns at most 90 degrees from the ready pose's yaw (0). For a travel along D's
/// x (the two ends of that range) the axis points to the right of the travel: toward the robot
/// for a pass to the robot's right (+x), so the right hand holds the near end there, and away
/// from it for a pass to the left; the arms reach those and not the swapped grasps (measured
/// with `hw_config::reach` on the shipped map: the pin along D's y with the left hand near is
/// out of reach beyond x = 0.04-0.07 m, and its mirror image beyond x = -0.04 to -0.07 m).
pub fn axis_yaw(phi: f64) -> f64 {
    let a = wrap_angle(phi - PI / 2.0);
    if a > PI / 2.0 {
        a - PI
    } else if a < -PI / 2.0 {
        a + PI
    } else {
        a
    }
}

/// The other sense of the pin axis `yaw`: the same line with the hands swapped.
pub fn other_sense(yaw: f64) -> f64 {
    wrap_angle(yaw + PI)
}

/// A pin pose in D: midpoint and axis yaw.
pub type Waypoint = ([f64; 3], f64);

/// The measured pin pose of a RobotState (base frame: position and orientation as x, y, z, w) as a
/// waypoint in D: where a new path must start when the pin is not at the ready pose (a planner
/// restarted after the pin stopped mid-action). The yaw is that of the pin's x axis, in the
/// sense the hands hold it.
pub fn waypoint_in_plate(
    plate_in_base: &nalgebra::Isometry3<f64>,
    position: [f64; 3],
    orientation_xyzw: [f64; 4],
) -> Waypoint {
    let p = plate_in_base.inverse_transform_point(&nalgebra::Point3::from(position));
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        orientation_xyzw[3],
        orientation_xyzw[0],
        orientation_xyzw[1],
        orientation_xyzw[2],
    ));
    let axis = plate_in_base.rotation.inverse() * (q * nalgebra::Vector3::x());
    // Not folded: the sense the hands hold is the one the path must start from (a pin held at
    // -95 degrees and taken as +85 would be turned the long way round).
    ([p.x, p.y, p.z], axis.y.atan2(axis.x))
}

/// A move of the routine: its name, phase, end waypoint and whether it is the primitive.
pub type Move = (&'static str, PathPhase, Waypoint, bool);

/// The routine's moves for `action` on `y` with the pin axis at `yaw` during the pass, each from
/// the previous one's end, the first from the ready pose: approach above the centre, descend,
/// primitive, lift, to the final pose, to the ready pose.
pub fn routine(params: &PinPathParams, y: &DoughShape, action: Action, yaw: f64) -> [Move; 6] {
    let (sn, cs) = action.angle.sin_cos();
    // The primitive starts at the centroid and rolls outward (as the LUT's transitions were
    // simulated, dough_sim::transition): the pin comes down onto the dough's centre.
    let fwd = y.radius_at(action.angle) + params.pass_margin;
    let start = y.center;
    let end = [y.center[0] + fwd * cs, y.center[1] + fwd * sn];
    let z_roll = action.height + params.pin_radius;
    let z_above = y.thickness.max(action.height) + params.clearance + params.pin_radius;
    [
        (
            "approach",
            PathPhase::Connecting,
            ([start[0], start[1], z_above], yaw),
            false,
        ),
        (
            "descend",
            PathPhase::Connecting,
            ([start[0], start[1], z_roll], yaw),
            false,
        ),
        (
            "primitive",
            PathPhase::Primitive,
            ([end[0], end[1], z_roll], yaw),
            true,
        ),
        (
            "lift",
            PathPhase::Connecting,
            ([end[0], end[1], z_above], yaw),
            false,
        ),
        (
            "to final pose",
            PathPhase::Connecting,
            (params.final_pose, 0.0),
            false,
        ),
        (
            "to ready pose",
            PathPhase::Connecting,
            (params.ready, 0.0),
            false,
        ),
    ]
}

/// Plans the routine of `action` on the dough `y` (in D) with the pin axis at `yaw` during the
/// pass ([`axis_yaw`] or its [`other_sense`]), starting from `from` (pin midpoint and axis yaw in
/// D; the ready pose between actions).
pub fn plan(
    params: &PinPathParams,
    y: &DoughShape,
    action: Action,
    yaw: f64,
    from: Option<Waypoint>,
) -> Result<PinPath, PathError> {
    let lim = |name: &str, v: [f64; 2]| {
        if v.iter().all(|x| x.is_finite() && *x > 0.0) {
            Ok(())
        } else {
            Err(PathError::BadLimits(format!("{name} {v:?}")))
        }
    };
    lim("max_velocity", params.max_velocity)?;
    lim("max_acceleration", params.max_acceleration)?;
    lim("max_jerk", params.max_jerk)?;
    if !(params.primitive_speed > 0.0 && params.dt > 0.0) {
        return Err(PathError::BadLimits(format!(
            "primitive_speed {} and period {} must be > 0",
            params.primitive_speed, params.dt
        )));
    }
    if !yaw.is_finite() {
        return Err(PathError::BadLimits(format!("pin axis yaw {yaw}")));
    }
    let moves = routine(params, y, action, yaw);
    let z_above = moves[0].2 .0[2];
    let ready: Waypoint = (params.ready, 0.0);
    let mut points = Vec::new();
    let mut at = from.unwrap_or(ready);
    let mut t0 = 0.0;
    points.push(PathPoint {
        t: 0.0,
        phase: PathPhase::Hold,
        position: at.0,
        yaw: at.1,
        velocity: [0.0; 3],
        yaw_rate: 0.0,
    });
    // A pin stopped mid-action (a restarted planner) may rest on or in the dough: it first rises
    // straight up to the clearance height, turning nowhere, so that the approach does not drag
    // it across the dough (the chapter's routine starts from above, at the ready pose).
    if from.is_some() && at.0[2] < z_above {
        let rise: Waypoint = ([at.0[0], at.0[1], z_above], at.1);
        t0 = segment(
            params,
            "rise",
            PathPhase::Connecting,
            at,
            rise,
            false,
            t0,
            &mut points,
        )?;
        at = rise;
    }
    for (name, phase, to, primitive) in moves {
        t0 = segment(params, name, phase, at, to, primitive, t0, &mut points)?;
        at = to;
    }
    Ok(PinPath {
        points,
        plate_in_base: params.plate_in_base,
        grip_separation: params.grip_separation,
    })
}

/// Appends the samples of one straight move after time `t0`; returns the end time.
#[allow(clippy::too_many_arguments)]
fn segment(
    params: &PinPathParams,
    name: &'static str,
    phase: PathPhase,
    a: Waypoint,
    b: Waypoint,
    primitive: bool,
    t0: f64,
    out: &mut Vec<PathPoint>,
) -> Result<f64, PathError> {
    let d = [b.0[0] - a.0[0], b.0[1] - a.0[1], b.0[2] - a.0[2]];
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let turn = wrap_angle(b.1 - a.1);
    if len < 1e-9 && turn.abs() < 1e-9 {
        return Ok(t0);
    }
    // Limits of s in [0, 1]: the tighter of the linear and the angular ones.
    let scale = |lin: f64, ang: f64| {
        let l = if len > 1e-9 { lin / len } else { f64::INFINITY };
        let r = if turn.abs() > 1e-9 {
            ang / turn.abs()
        } else {
            f64::INFINITY
        };
        l.min(r)
    };
    let vlin = if primitive {
        params.primitive_speed.min(params.max_velocity[0])
    } else {
        params.max_velocity[0]
    };
    let mut input = ruckig::InputParameter::new(1);
    input.current_position = vec![0.0];
    input.target_position = vec![1.0];
    input.max_velocity = vec![scale(vlin, params.max_velocity[1])];
    input.max_acceleration = vec![scale(
        params.max_acceleration[0],
        params.max_acceleration[1],
    )];
    input.max_jerk = vec![scale(params.max_jerk[0], params.max_jerk[1])];
    let mut rk = ruckig::Ruckig::new_direct_and_offline(1);
    let mut traj = ruckig::Trajectory::new_direct(1);
    let r = rk.calculate(&mut input, &mut traj);
    if !matches!(r, ruckig::Result::Working | ruckig::Result::Finished) {
        return Err(PathError::Ruckig {
            phase: name,
            result: format!("{r:?}"),
        });
    }
    let dur = traj.get_duration();
    // Samples continue the global 1 kHz grid: the first one after t0.
    let k0 = out.len();
    let mut k = k0;
    loop {
        let t = k as f64 * params.dt;
        let local = (t - t0).min(dur);
        let (p, v, _) = traj.at_time(local);
        let (s, ds) = (p[0], v[0]);
        out.push(PathPoint {
            t,
            phase,
            position: [a.0[0] + s * d[0], a.0[1] + s * d[1], a.0[2] + s * d[2]],
            yaw: a.1 + s * turn,
            velocity: [ds * d[0], ds * d[1], ds * d[2]],
            yaw_rate: ds * turn,
        });
        if t - t0 >= dur {
            break;
        }
        k += 1;
    }
    Ok(k as f64 * params.dt)
}

impl PinPath {
    /// Duration, seconds.
    pub fn duration(&self) -> f64 {
        self.points.last().map(|p| p.t).unwrap_or(0.0)
    }

    /// The two holding points (left, right) of sample `i`, in D. The pin frame's x runs from the
    /// left holding point to the right one (rt_control's `clik` convention), so left is at
    /// -axis/2 and right at +axis/2. With [`axis_yaw`]'s sense (yaw within 90 degrees of D's
    /// x, which the shipped plate puts along the robot's right, base -y) left is the robot's
    /// left; in the [`other_sense`] the hands are swapped.
    pub fn holding_points(&self, i: usize) -> ([f64; 3], [f64; 3]) {
        let p = &self.points[i];
        let h = 0.5 * self.grip_separation;
        let (s, c) = p.yaw.sin_cos();
        (
            [p.position[0] - h * c, p.position[1] - h * s, p.position[2]],
            [p.position[0] + h * c, p.position[1] + h * s, p.position[2]],
        )
    }

    /// Sample `i` as an rt_control reference in the robot base frame.
    pub fn pin_sample(&self, i: usize) -> PinSample {
        let p = &self.points[i];
        let iso = &self.plate_in_base;
        let pos = iso * Point3::from(p.position);
        let rot = iso.rotation * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), p.yaw);
        let q = rot.as_ref().coords; // x, y, z, w
        let v = iso.rotation * Vector3::from(p.velocity);
        let w = iso.rotation * Vector3::new(0.0, 0.0, p.yaw_rate);
        PinSample {
            pose: Pose {
                position: [pos.x, pos.y, pos.z],
                orientation_xyzw: [q[0], q[1], q[2], q[3]],
            },
            linear_velocity: [v.x, v.y, v.z],
            angular_velocity: [w.x, w.y, w.z],
        }
    }

    /// Number of ToolPath chunks.
    pub fn n_chunks(&self) -> usize {
        self.points.len().div_ceil(TOOL_PATH_CHUNK)
    }

    /// Writes chunk `chunk` of the path in place (the message may be a shared-memory loan).
    pub fn fill_chunk(&self, chunk: usize, path_id: u64, action_index: u32, out: &mut ToolPath) {
        let first = chunk * TOOL_PATH_CHUNK;
        let n = TOOL_PATH_CHUNK.min(self.points.len().saturating_sub(first));
        out.version = ipc_schema::SCHEMA_VERSION;
        out.n_samples = n as u32;
        out.path_id = path_id;
        out.first_index = first as u64;
        out.path_len = self.points.len() as u64;
        out.action_index = action_index;
        for k in 0..TOOL_PATH_CHUNK {
            if k < n {
                out.samples[k] = self.pin_sample(first + k);
                out.phase[k] = self.points[first + k].phase.code();
            } else {
                out.samples[k] = PinSample::default();
                out.phase[k] = PathPhase::Hold.code();
            }
        }
        out.timestamp_ns = ipc_schema::monotonic_ns();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> PinPathParams {
        PinPathParams {
            ready: [0.0, -0.10, 0.12],
            final_pose: [0.0, -0.10, 0.12],
            clearance: 0.03,
            primitive_speed: 0.05,
            max_velocity: [0.25, 1.0],
            max_acceleration: [1.0, 3.0],
            max_jerk: [10.0, 30.0],
            pass_margin: 0.03,
            pin_radius: 0.025,
            grip_separation: 0.3,
            plate_in_base: Isometry3::from_parts(
                nalgebra::Translation3::new(0.6, 0.0, 0.8),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
            ),
            dt: 0.001,
        }
    }

    fn dough() -> DoughShape {
        DoughShape::ellipse([0.01, 0.02], 0.08, 0.06, 0.4, 36, 0.02)
    }

    #[test]
    fn the_routine_goes_ready_start_primitive_end_final_ready_within_the_limits() {
        let p = params();
        let y = dough();
        let a = Action {
            height: 0.012,
            angle: 60f64.to_radians(),
        };
        let path = plan(&p, &y, a, axis_yaw(a.angle), None).unwrap();
        let pts = &path.points;
        assert_eq!(pts[0].position, p.ready);
        let last = pts.last().unwrap();
        assert!((0..3).all(|i| (last.position[i] - p.ready[i]).abs() < 1e-9));
        // Consecutive 1 ms samples: finite differences within the limits (a small margin for
        // the sampling).
        for w in pts.windows(3) {
            let dt = w[1].t - w[0].t;
            assert!((dt - 0.001).abs() < 1e-9);
            let v: Vec<f64> = (0..3)
                .map(|i| (w[1].position[i] - w[0].position[i]) / dt)
                .collect();
            let sp = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!(sp <= 0.25 * 1.01, "speed {sp}");
            let v2: Vec<f64> = (0..3)
                .map(|i| (w[2].position[i] - w[1].position[i]) / dt)
                .collect();
            let acc = (0..3)
                .map(|i| ((v2[i] - v[i]) / dt).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(acc <= 1.0 * 1.05, "acceleration {acc}");
        }
        // The primitive: constant height, constant yaw, straight through the centroid along phi,
        // at the primitive speed in its middle.
        let prim: Vec<&PathPoint> = pts
            .iter()
            .filter(|q| q.phase == PathPhase::Primitive)
            .collect();
        assert!(!prim.is_empty());
        let z = 0.012 + 0.025;
        assert!(prim.iter().all(|q| (q.position[2] - z).abs() < 1e-12));
        let yaw = axis_yaw(a.angle);
        assert!(prim.iter().all(|q| (q.yaw - yaw).abs() < 1e-12));
        let mid = prim[prim.len() / 2];
        let sp = mid.velocity.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!((sp - 0.05).abs() < 1e-6, "primitive speed {sp}");
        for q in &prim {
            let d = [q.position[0] - y.center[0], q.position[1] - y.center[1]];
            // Perpendicular distance from the line through the centroid along phi.
            let off = -d[0] * a.angle.sin() + d[1] * a.angle.cos();
            assert!(off.abs() < 1e-12);
        }
        // It starts at the centroid and ends pass_margin beyond the dough edge.
        let first = prim[0].position;
        let start = (first[0] - y.center[0]).hypot(first[1] - y.center[1]);
        assert!(start < 1e-3, "primitive starts {start} m from the centre");
        let last = prim[prim.len() - 1].position;
        let fwd = y.radius_at(a.angle) + 0.03;
        let dist = (last[0] - y.center[0]).hypot(last[1] - y.center[1]);
        assert!((dist - fwd).abs() < 1e-3, "{dist} vs {fwd}");
    }

    #[test]
    fn the_pin_axis_is_perpendicular_to_the_travel_and_turns_at_most_90_degrees() {
        for deg in [
            0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0, -1.0, 1.0f64,
        ] {
            let phi = deg.to_radians();
            let y = axis_yaw(phi);
            assert!((-PI / 2.0..=PI / 2.0).contains(&y), "{deg}: {y}");
            assert!(
                (y - phi).cos().abs() < 1e-12,
                "axis not perpendicular at {deg}"
            );
            let o = other_sense(y);
            assert!((o - y).abs() > PI - 1e-12 && (o - y).abs() < PI + 1e-12);
        }
        // Along D's x the axis points to the right of the travel: toward the robot (-y) for a
        // pass to +x, away from it for a pass to -x.
        assert!((axis_yaw(0.0) + PI / 2.0).abs() < 1e-12);
        assert!((axis_yaw(PI) - PI / 2.0).abs() < 1e-12);
        assert!((axis_yaw(-PI) - PI / 2.0).abs() < 1e-12);
        // Away from the robot and toward it: the ready pose's yaw.
        assert!(axis_yaw(PI / 2.0).abs() < 1e-12);
        assert!(axis_yaw(-PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_path_holds_the_yaw_it_is_given_and_a_bad_yaw_is_refused() {
        let p = params();
        let a = Action {
            height: 0.012,
            angle: 0.0,
        };
        for yaw in [axis_yaw(a.angle), other_sense(axis_yaw(a.angle))] {
            let path = plan(&p, &dough(), a, yaw, None).unwrap();
            let prim: Vec<&PathPoint> = path
                .points
                .iter()
                .filter(|q| q.phase == PathPhase::Primitive)
                .collect();
            assert!(prim.iter().all(|q| (q.yaw - yaw).abs() < 1e-12));
            // The turn from the ready pose is the straight one, never the long way round.
            let turned = path.points.iter().map(|q| q.yaw.abs()).fold(0.0, f64::max);
            assert!((turned - yaw.abs()).abs() < 1e-9, "{turned} vs {yaw}");
        }
        assert!(matches!(
            plan(&p, &dough(), a, f64::NAN, None),
            Err(PathError::BadLimits(_))
        ));
    }

    #[test]
    fn samples_in_the_base_frame_are_the_plate_samples_moved_by_plate_in_base() {
        let p = params();
        let path = plan(
            &p,
            &dough(),
            Action {
                height: 0.01,
                angle: 0.0,
            },
            -PI / 2.0,
            None,
        )
        .unwrap();
        // Every sample against the plate transform written out by hand: params() puts D at
        // (0.6, 0, 0.8) in the base, turned 0.3 rad about z. Samples that move and turn (the
        // approach) are among them.
        let (sn, cs) = 0.3f64.sin_cos();
        let turn = |v: [f64; 3]| [cs * v[0] - sn * v[1], sn * v[0] + cs * v[1], v[2]];
        let mut moving = 0;
        for (i, q) in path.points.iter().enumerate() {
            let s = path.pin_sample(i);
            let r = turn(q.position);
            let want = [0.6 + r[0], r[1], 0.8 + r[2]];
            for (got, want) in s.pose.position.iter().zip(want) {
                assert!((got - want).abs() < 1e-12, "sample {i}");
            }
            let v = turn(q.velocity);
            for (got, want) in s.linear_velocity.iter().zip(v) {
                assert!((got - want).abs() < 1e-12, "sample {i}");
            }
            assert_eq!(s.angular_velocity[..2], [0.0, 0.0]);
            assert!((s.angular_velocity[2] - q.yaw_rate).abs() < 1e-12);
            // A turn about z by 0.3 + yaw: quaternion (0, 0, sin, cos) of half of it, up to sign.
            let half = 0.5 * (0.3 + q.yaw);
            let o = s.pose.orientation_xyzw;
            let dot = o[2] * half.sin() + o[3] * half.cos();
            assert!(
                o[0].abs() < 1e-12 && o[1].abs() < 1e-12,
                "sample {i}: {o:?}"
            );
            assert!((dot.abs() - 1.0).abs() < 1e-12, "sample {i}: {o:?}");
            if q.yaw_rate.abs() > 1e-3 && q.velocity.iter().any(|x| x.abs() > 1e-3) {
                moving += 1;
            }
        }
        assert!(moving > 10, "no sample both moves and turns");
        // Holding points are grip_separation apart along the axis, right minus left along the
        // pin frame's x (rt_control's convention: from the left holding point to the right one).
        let i = path.points.len() / 2;
        let (l, r) = path.holding_points(i);
        let d = ((l[0] - r[0]).powi(2) + (l[1] - r[1]).powi(2) + (l[2] - r[2]).powi(2)).sqrt();
        assert!((d - 0.3).abs() < 1e-12);
        let yaw = path.points[i].yaw;
        assert!((r[0] - l[0] - 0.3 * yaw.cos()).abs() < 1e-12);
        assert!((r[1] - l[1] - 0.3 * yaw.sin()).abs() < 1e-12);
        // Chunks cover the path without gaps.
        let mut tp = Box::new(empty_tool_path());
        let mut total = 0;
        for c in 0..path.n_chunks() {
            path.fill_chunk(c, 7, 0, &mut tp);
            assert_eq!(tp.first_index as usize, total);
            total += tp.n_samples as usize;
        }
        assert_eq!(total, path.points.len());
    }

    /// Largest |first|, |second| and |third| finite difference of `f` over consecutive samples.
    fn difference_peaks(pts: &[PathPoint], f: impl Fn(&PathPoint) -> [f64; 3]) -> [f64; 3] {
        let dt = 0.001;
        let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let diff =
            |a: [f64; 3], b: [f64; 3]| [(b[0] - a[0]) / dt, (b[1] - a[1]) / dt, (b[2] - a[2]) / dt];
        let x: Vec<[f64; 3]> = pts.iter().map(f).collect();
        let v: Vec<[f64; 3]> = x.windows(2).map(|w| diff(w[0], w[1])).collect();
        let a: Vec<[f64; 3]> = v.windows(2).map(|w| diff(w[0], w[1])).collect();
        let j: Vec<[f64; 3]> = a.windows(2).map(|w| diff(w[0], w[1])).collect();
        let peak = |s: &[[f64; 3]]| s.iter().map(|&q| norm(q)).fold(0.0, f64::max);
        [peak(&v), peak(&a), peak(&j)]
    }

    #[test]
    fn the_sampled_path_keeps_the_jerk_and_every_angular_limit() {
        // A move along a line is jerk-limited in s, so each difference of the samples (a mean of
        // the derivative over one to three periods) stays within its limit. The actions turn
        // the pin between 0 and 90 degrees from the ready pose's yaw, so the yaw limits bind.
        let p = params();
        for deg in [0.0, 45.0, 90.0, 135.0, 200.0, 300.0f64] {
            let a = Action {
                height: 0.01,
                angle: deg.to_radians(),
            };
            let path = plan(&p, &dough(), a, axis_yaw(a.angle), None).unwrap();
            let [v, acc, jerk] = difference_peaks(&path.points, |q| q.position);
            assert!(v <= p.max_velocity[0] * 1.001, "{deg}: speed {v}");
            assert!(
                acc <= p.max_acceleration[0] * 1.001,
                "{deg}: acceleration {acc}"
            );
            assert!(jerk <= p.max_jerk[0] * 1.001, "{deg}: jerk {jerk}");
            let [w, dw, ddw] = difference_peaks(&path.points, |q| [q.yaw, 0.0, 0.0]);
            assert!(w <= p.max_velocity[1] * 1.001, "{deg}: yaw rate {w}");
            assert!(
                dw <= p.max_acceleration[1] * 1.001,
                "{deg}: yaw acceleration {dw}"
            );
            assert!(ddw <= p.max_jerk[1] * 1.001, "{deg}: yaw jerk {ddw}");
            // The limits are not met by standing still: some move reaches most of them.
            assert!(
                v > 0.5 * p.max_velocity[0] && jerk > 0.5 * p.max_jerk[0],
                "{deg}"
            );
            if deg % 180.0 != 90.0 {
                assert!(
                    w > 0.5 * p.max_velocity[1],
                    "{deg}: the pin never turned ({w})"
                );
            }
        }
    }

    #[test]
    fn after_the_lift_the_pin_goes_to_the_final_pose_and_then_back_to_the_ready_pose() {
        let mut p = params();
        p.final_pose = [0.05, -0.15, 0.10];
        let a = Action {
            height: 0.012,
            angle: 30f64.to_radians(),
        };
        let path = plan(&p, &dough(), a, axis_yaw(a.angle), None).unwrap();
        let pts = &path.points;
        // The last sample at a waypoint is the move's end, at rest.
        let at = |w: [f64; 3]| {
            pts.iter()
                .rposition(|q| (0..3).all(|k| (q.position[k] - w[k]).abs() < 1e-9))
        };
        let last_primitive = pts
            .iter()
            .rposition(|q| q.phase == PathPhase::Primitive)
            .unwrap();
        let at_final = at(p.final_pose).expect("the path passes the final pose");
        assert!(
            at_final > last_primitive,
            "final pose before the primitive ended"
        );
        assert!(pts[at_final].velocity.iter().all(|v| v.abs() < 1e-9));
        assert!(pts[at_final].yaw.abs() < 1e-12, "{}", pts[at_final].yaw);
        let end = pts.last().unwrap();
        assert!((0..3).all(|k| (end.position[k] - p.ready[k]).abs() < 1e-9));
        assert!(
            pts.len() - 1 > at_final + 100,
            "no move from the final pose to ready"
        );
        // From the final pose on, the pin goes straight to the ready pose.
        let dir = [p.ready[0] - p.final_pose[0], p.ready[1] - p.final_pose[1]];
        for q in &pts[at_final..] {
            let d = [
                q.position[0] - p.final_pose[0],
                q.position[1] - p.final_pose[1],
            ];
            assert!((d[0] * dir[1] - d[1] * dir[0]).abs() < 1e-12);
        }
    }

    #[test]
    fn a_path_from_a_pin_resting_in_the_dough_first_rises_straight_up() {
        // A planner restarted after the pin stopped mid-pass: the pin is at rolling height on the
        // dough, away from the centre. It must not be dragged across the dough to the approach.
        let p = params();
        let y = dough();
        let from: Waypoint = ([y.center[0] + 0.05, y.center[1], 0.012 + p.pin_radius], 0.2);
        let a = Action {
            height: 0.012,
            angle: 1.0,
        };
        let path = plan(&p, &y, a, axis_yaw(a.angle), Some(from)).unwrap();
        let z_above = y.thickness + p.clearance + p.pin_radius;
        let up_to = path
            .points
            .iter()
            .position(|q| q.position[2] >= z_above - 1e-9)
            .expect("the pin reaches the clearance height");
        assert!(up_to > 10);
        for q in &path.points[..=up_to] {
            assert!((q.position[0] - from.0[0]).abs() < 1e-12);
            assert!((q.position[1] - from.0[1]).abs() < 1e-12);
            assert!((q.yaw - from.1).abs() < 1e-12);
        }
        // From above, the routine goes on as from the ready pose: over the centre, then down.
        let prim = path
            .points
            .iter()
            .find(|q| q.phase == PathPhase::Primitive)
            .unwrap();
        assert!((prim.position[0] - y.center[0]).hypot(prim.position[1] - y.center[1]) < 1e-3);
        // From the ready pose, above the dough already, there is no rise.
        let ready = plan(&p, &y, a, axis_yaw(a.angle), Some((p.ready, 0.0))).unwrap();
        let plain = plan(&p, &y, a, axis_yaw(a.angle), None).unwrap();
        assert_eq!(ready.points.len(), plain.points.len());
    }

    #[test]
    fn the_left_holding_point_is_on_the_robots_left_for_every_action() {
        // With the shipped plate, base y is the robot's left (REP 103). The CLIK's left hand
        // holds the end the pin frame's x starts from.
        let map = HardwareMap::default_map();
        let p = PinPathParams::from_map(&map);
        let iso = p.plate_in_base;
        for deg in [
            0.0, 30.0, 60.0, 120.0, 150.0, 180.0, 210.0, 240.0, 300.0, 330.0f64,
        ] {
            let a = Action {
                height: 0.01,
                angle: deg.to_radians(),
            };
            let path = plan(&p, &dough(), a, axis_yaw(a.angle), None).unwrap();
            for i in (0..path.points.len()).step_by(97) {
                let (l, r) = path.holding_points(i);
                let (l, r) = (iso * Point3::from(l), iso * Point3::from(r));
                // A pin pointing straight ahead (travel across the robot) is at the end of the
                // yaw range: there the hand on the side of the travel is the nearer one, the
                // right hand for a pass to the robot's right (+x of D, base -y), the left hand
                // for one to its left (axis_yaw).
                let lateral = l.y - r.y;
                let near_first = if a.angle.cos() > 0.0 {
                    r.x < l.x
                } else {
                    l.x < r.x
                };
                assert!(
                    lateral > 1e-9 || (lateral.abs() <= 1e-9 && near_first),
                    "{deg} deg, sample {i}: left {l} right {r}"
                );
                // And along the pin frame's x of the sample rt_control receives.
                let s = path.pin_sample(i);
                let o = s.pose.orientation_xyzw;
                let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    o[3], o[0], o[1], o[2],
                ));
                let x = q * Vector3::x();
                assert!(
                    ((r - l) / p.grip_separation - x).norm() < 1e-9,
                    "{deg} deg, sample {i}"
                );
            }
        }
    }

    #[test]
    fn a_measured_pin_pose_in_the_base_frame_is_the_same_waypoint_in_d() {
        let map = HardwareMap::default_map();
        let plate = map.plate_in_base.isometry();
        let w: Waypoint = ([0.03, -0.05, 0.07], 0.4);
        let r = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, w.1);
        let pose = plate
            * nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::from(nalgebra::Vector3::from(w.0)),
                r,
            );
        let q = pose.rotation;
        let back = waypoint_in_plate(
            &plate,
            [pose.translation.x, pose.translation.y, pose.translation.z],
            [q.i, q.j, q.k, q.w],
        );
        for k in 0..3 {
            assert!((back.0[k] - w.0[k]).abs() < 1e-12);
        }
        assert!((back.1 - w.1).abs() < 1e-12);
        // The axis reversed (the hands swapped) keeps its sense: a path from there must turn
        // the pin the way the hands hold it.
        let flipped = q * nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, PI);
        let back = waypoint_in_plate(
            &plate,
            [pose.translation.x, pose.translation.y, pose.translation.z],
            [flipped.i, flipped.j, flipped.k, flipped.w],
        );
        assert!((back.1 - other_sense(w.1)).abs() < 1e-9, "{}", back.1);
    }

    #[test]
    fn zero_or_infinite_limits_are_refused() {
        let mut p = params();
        p.max_jerk = [0.0, 30.0];
        let e = plan(
            &p,
            &dough(),
            Action {
                height: 0.01,
                angle: 0.0,
            },
            -PI / 2.0,
            None,
        )
        .unwrap_err();
        assert!(matches!(e, PathError::BadLimits(_)), "{e}");
        let mut p = params();
        p.max_velocity = [f64::INFINITY, 1.0];
        assert!(plan(
            &p,
            &dough(),
            Action {
                height: 0.01,
                angle: 0.0
            },
            -PI / 2.0,
            None
        )
        .is_err());
    }

    fn empty_tool_path() -> ToolPath {
        ToolPath {
            version: 0,
            n_samples: 0,
            path_id: 0,
            first_index: 0,
            path_len: 0,
            action_index: 0,
            phase: [0; TOOL_PATH_CHUNK],
            samples: [PinSample::default(); TOOL_PATH_CHUNK],
            timestamp_ns: 0,
        }
    }
}
