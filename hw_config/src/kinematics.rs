//! Kinematic chains between any two links of a URDF: forward kinematics and the geometric
//! Jacobian, fixed-size and allocation-free after construction.
//!
//! `rt_control` runs the bimanual CLIK on two [`Chain<9>`] (torso + one arm each) every 1 kHz
//! cycle, the planner and the tests use them offline, and `rodyman kin` uses [`DynChain`] on any
//! third-party URDF.
//!
//! Construction walks the URDF tree from the base link up to the common ancestor and down to the
//! tip, and compiles the path into a flat list of steps `C0 * M1(q) * C1 * M2(q) * ... * Ck`: each
//! `Ci` a constant rigid transform (all fixed joints and joint origins folded in), each `Mi` a
//! rotation about or translation along a unit axis by `coef * q[var] + bias`. A joint walked
//! upward (tip side toward the root) enters inverted; a mimic joint is a step driven by its
//! leader's variable (multiplier and offset folded into `coef` and `bias`), so it is not a chain
//! variable of its own. Evaluation is one pass over the steps.
//!
//! Jacobian convention (DESIGN.md section 4): 6 x n, linear rows first then angular, axes of the
//! chain's base link, reference point at the tip link origin (Pinocchio's LOCAL_WORLD_ALIGNED
//! expressed in base axes). The pass accumulates, per variable, `sum coef * (-a x p_joint)` and
//! `sum coef * a` and adds `omega x p_tip` at the end, so no per-joint frames are stored.

use std::collections::HashMap;

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
};
use urdf_rs::JointType;

/// Most variables a [`DynChain`] accepts.
pub const MAX_DYN_JOINTS: usize = 32;

/// Why a chain cannot be built (or evaluated, for [`DynChain`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChainError {
    /// A link named by the caller is not in the URDF.
    #[error("link `{link}` is not in URDF `{robot}` (links: {known})")]
    UnknownLink {
        /// The requested link.
        link: String,
        /// The robot's name.
        robot: String,
        /// A few of the known links, comma-separated.
        known: String,
    },
    /// The chain has another number of movable joints than the caller's fixed size.
    #[error("chain {base} -> {tip} has {found} movable joints, expected {expected}: [{joints}]")]
    JointCount {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
        /// The const-generic size asked for.
        expected: usize,
        /// Joints found.
        found: usize,
        /// Their names, comma-separated.
        joints: String,
    },
    /// A joint type the chain cannot represent (floating, planar, spherical).
    #[error("joint `{joint}` on chain {base} -> {tip} is {kind}, which a kinematic chain cannot handle (only revolute, continuous, prismatic, fixed)")]
    UnsupportedJoint {
        /// Joint name.
        joint: String,
        /// Its type.
        kind: String,
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
    },
    /// A movable joint with a zero or non-finite axis.
    #[error("joint `{joint}` has an invalid axis {axis:?} (zero or not finite)")]
    BadAxis {
        /// Joint name.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A joint origin with a non-finite value.
    #[error("joint `{joint}` has a non-finite origin")]
    BadOrigin {
        /// Joint name.
        joint: String,
    },
    /// A mimic joint whose leader does not exist, or a mimic cycle.
    #[error("joint `{joint}` mimics `{leader}`, which {why}")]
    BadMimic {
        /// The mimic joint.
        joint: String,
        /// Its leader.
        leader: String,
        /// What is wrong.
        why: &'static str,
    },
    /// The URDF is not a tree (a link with two parents).
    #[error("link `{link}` is the child of two joints (`{first}` and `{second}`): the URDF is not a tree")]
    NotATree {
        /// The link.
        link: String,
        /// First parent joint.
        first: String,
        /// Second parent joint.
        second: String,
    },
    /// The two links are in different trees of the file.
    #[error("links `{base}` and `{tip}` are not connected by joints")]
    NotConnected {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
    },
    /// More variables than [`MAX_DYN_JOINTS`].
    #[error("chain {base} -> {tip} has {found} movable joints, more than the {max} supported")]
    TooManyJoints {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
        /// Joints found.
        found: usize,
        /// The limit.
        max: usize,
    },
    /// [`DynChain`] evaluated with a joint vector of the wrong length.
    #[error("expected {expected} joint values ({joints}), got {found}")]
    WrongLength {
        /// Chain variables.
        expected: usize,
        /// Values given.
        found: usize,
        /// Chain joint names, comma-separated.
        joints: String,
    },
}

/// Limits of one chain variable, from the URDF `<limit>` (continuous joints: infinite position
/// limits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position limit (rad or m).
    pub lower: f64,
    /// Upper position limit (rad or m).
    pub upper: f64,
    /// Velocity limit (rad/s or m/s).
    pub velocity: f64,
    /// Effort limit (N m or N).
    pub effort: f64,
}

impl JointLimits {
    /// Whether `q` lies within the position limits (inclusive).
    pub fn contains(&self, q: f64) -> bool {
        q >= self.lower && q <= self.upper
    }
}

/// How a step moves.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// Rotation about the unit axis (in the frame just before the step).
    Revolute,
    /// Translation along the unit axis.
    Prismatic,
}

/// Axis of a step, with fast paths for the axis-aligned ones nearly every URDF uses.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Axis {
    X,
    Y,
    Z,
    General,
}

/// One compiled step: constant transform `pre`, then a motion by `coef * q[var] + bias`.
#[derive(Debug, Clone, Copy)]
struct Step {
    pre_rot: Matrix3<f64>,
    pre_trans: Vector3<f64>,
    /// Unit axis in the frame after `pre` (sign folded into `coef` for aligned axes).
    axis: Vector3<f64>,
    axis_kind: Axis,
    motion: Motion,
    var: usize,
    coef: f64,
    bias: f64,
}

/// The compiled path shared by [`Chain`] and [`DynChain`].
#[derive(Debug, Clone)]
struct Compiled {
    steps: Box<[Step]>,
    tip_rot: Matrix3<f64>,
    tip_trans: Vector3<f64>,
    names: Vec<String>,
    limits: Vec<JointLimits>,
}

fn pose_of(j: &urdf_rs::Joint) -> Result<(Matrix3<f64>, Vector3<f64>), ChainError> {
    let xyz = j.origin.xyz.0;
    let rpy = j.origin.rpy.0;
    if !xyz.iter().chain(rpy.iter()).all(|v| v.is_finite()) {
        return Err(ChainError::BadOrigin {
            joint: j.name.clone(),
        });
    }
    // URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z: R = Rz Ry Rx.
    let r = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]);
    Ok((*r.matrix(), Vector3::new(xyz[0], xyz[1], xyz[2])))
}

/// Rotation by `angle` about a unit axis (Rodrigues).
#[inline(always)]
fn axis_rotation(kind: Axis, axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    match kind {
        Axis::X => Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c),
        Axis::Y => Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
        Axis::Z => Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
        Axis::General => {
            let (x, y, z) = (axis.x, axis.y, axis.z);
            let t = 1.0 - c;
            Matrix3::new(
                t * x * x + c,
                t * x * y - s * z,
                t * x * z + s * y,
                t * x * y + s * z,
                t * y * y + c,
                t * y * z - s * x,
                t * x * z - s * y,
                t * y * z + s * x,
                t * z * z + c,
            )
        }
    }
}

/// `r * rot(axis, angle)` touching only the two columns that change for aligned axes.
#[inline(always)]
fn rotate_in_place(r: &mut Matrix3<f64>, kind: Axis, axis: &Vector3<f64>, angle: f64) {
    let (s, c) = angle.sin_cos();
    let (i, j) = match kind {
        // Rx mixes columns y and z: col_y' = c col_y + s col_z, col_z' = -s col_y + c col_z.
        Axis::X => (1, 2),
        // Ry: col_z' = c col_z + s col_x, col_x' = c col_x - s col_z.
        Axis::Y => (2, 0),
        Axis::Z => (0, 1),
        Axis::General => {
            *r *= axis_rotation(kind, axis, angle);
            return;
        }
    };
    for row in 0..3 {
        let a = r[(row, i)];
        let b = r[(row, j)];
        r[(row, i)] = c * a + s * b;
        r[(row, j)] = -s * a + c * b;
    }
}

fn limits_of(j: &urdf_rs::Joint) -> JointLimits {
    match j.joint_type {
        JointType::Continuous => JointLimits {
            lower: f64::NEG_INFINITY,
            upper: f64::INFINITY,
            velocity: j.limit.velocity,
            effort: j.limit.effort,
        },
        _ => JointLimits {
            lower: j.limit.lower,
            upper: j.limit.upper,
            velocity: j.limit.velocity,
            effort: j.limit.effort,
        },
    }
}

impl Compiled {
    fn build(robot: &urdf_rs::Robot, base: &str, tip: &str) -> Result<Compiled, ChainError> {
        // Links may appear only in joints (some generators omit empty <link> elements): accept both.
        let mut known: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
        for j in &robot.joints {
            known.push(&j.parent.link);
            known.push(&j.child.link);
        }
        for link in [base, tip] {
            if !known.contains(&link) {
                let mut list: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
                let more = list.len() > 12;
                list.truncate(12);
                return Err(ChainError::UnknownLink {
                    link: link.to_string(),
                    robot: robot.name.clone(),
                    known: format!("{}{}", list.join(", "), if more { ", ..." } else { "" }),
                });
            }
        }
        let mut parent_of: HashMap<&str, usize> = HashMap::new();
        for (i, j) in robot.joints.iter().enumerate() {
            if let Some(&prev) = parent_of.get(j.child.link.as_str()) {
                return Err(ChainError::NotATree {
                    link: j.child.link.clone(),
                    first: robot.joints[prev].name.clone(),
                    second: j.name.clone(),
                });
            }
            parent_of.insert(&j.child.link, i);
        }
        let by_name: HashMap<&str, usize> = robot
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| (j.name.as_str(), i))
            .collect();

        // Joints from a link up to the root.
        let up = |start: &str| -> Result<Vec<usize>, ChainError> {
            let mut link: &str = start;
            let mut out = Vec::new();
            while let Some(&j) = parent_of.get(link) {
                if out.len() > robot.joints.len() {
                    // A cycle: every child has one parent but the links loop back.
                    return Err(ChainError::NotConnected {
                        base: base.to_string(),
                        tip: tip.to_string(),
                    });
                }
                out.push(j);
                link = &robot.joints[j].parent.link;
            }
            Ok(out)
        };
        let mut from_base = up(base)?;
        let mut from_tip = up(tip)?;
        let root_of = |path: &[usize], start: &str| -> String {
            path.last()
                .map(|&j| robot.joints[j].parent.link.clone())
                .unwrap_or_else(|| start.to_string())
        };
        if root_of(&from_base, base) != root_of(&from_tip, tip) {
            return Err(ChainError::NotConnected {
                base: base.to_string(),
                tip: tip.to_string(),
            });
        }
        // Drop the common part above the lowest common ancestor.
        while let (Some(a), Some(b)) = (from_base.last(), from_tip.last()) {
            if a == b {
                from_base.pop();
                from_tip.pop();
            } else {
                break;
            }
        }
        // Walk: up from base (inverted joints), then down to tip (in order root -> tip).
        let walk: Vec<(usize, bool)> = from_base
            .iter()
            .map(|&j| (j, true))
            .chain(from_tip.iter().rev().map(|&j| (j, false)))
            .collect();

        // Resolve a (possibly chained) mimic joint to its root leader: value = m * q_leader + o.
        let resolve = |mut ji: usize| -> Result<(usize, f64, f64), ChainError> {
            let (mut m, mut o) = (1.0, 0.0);
            let mut hops = 0;
            while let Some(mimic) = &robot.joints[ji].mimic {
                let Some(&leader) = by_name.get(mimic.joint.as_str()) else {
                    return Err(ChainError::BadMimic {
                        joint: robot.joints[ji].name.clone(),
                        leader: mimic.joint.clone(),
                        why: "is not a joint of the URDF",
                    });
                };
                let mm = mimic.multiplier.unwrap_or(1.0);
                let mo = mimic.offset.unwrap_or(0.0);
                // q_ji = mm * q_leader + mo, and the outer expression is m * q_ji + o.
                o += m * mo;
                m *= mm;
                // A robot built in code skips parse_urdf's check, and finite factors can still
                // overflow along a mimic chain: either would make every pose NaN.
                if !(m.is_finite() && o.is_finite()) {
                    return Err(ChainError::BadMimic {
                        joint: robot.joints[ji].name.clone(),
                        leader: mimic.joint.clone(),
                        why: "it follows with a multiplier or offset that is not finite",
                    });
                }
                hops += 1;
                if hops > robot.joints.len() {
                    return Err(ChainError::BadMimic {
                        joint: robot.joints[ji].name.clone(),
                        leader: mimic.joint.clone(),
                        why: "closes a cycle of mimic joints",
                    });
                }
                if matches!(robot.joints[leader].joint_type, JointType::Fixed) {
                    return Err(ChainError::BadMimic {
                        joint: robot.joints[ji].name.clone(),
                        leader: mimic.joint.clone(),
                        why: "is a fixed joint",
                    });
                }
                ji = leader;
            }
            Ok((ji, m, o))
        };

        let mut steps = Vec::new();
        let mut names: Vec<String> = Vec::new();
        let mut limits = Vec::new();
        let mut var_of: HashMap<usize, usize> = HashMap::new();
        // Constant transform accumulated since the last motion.
        let mut acc_r = Matrix3::identity();
        let mut acc_t = Vector3::zeros();
        for (ji, inverted) in walk {
            let j = &robot.joints[ji];
            let motion = match j.joint_type {
                JointType::Revolute | JointType::Continuous => Some(Motion::Revolute),
                JointType::Prismatic => Some(Motion::Prismatic),
                JointType::Fixed => None,
                ref other => {
                    return Err(ChainError::UnsupportedJoint {
                        joint: j.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                        base: base.to_string(),
                        tip: tip.to_string(),
                    })
                }
            };
            let (or, ot) = pose_of(j)?;
            let Some(motion) = motion else {
                // Fixed: fold its origin (or its inverse when walked upward).
                let (r, t) = if inverted {
                    (or.transpose(), -(or.transpose() * ot))
                } else {
                    (or, ot)
                };
                acc_t += acc_r * t;
                acc_r *= r;
                continue;
            };
            let a = Vector3::from(j.axis.xyz.0);
            let norm = a.norm();
            if !(norm.is_finite() && norm > 1e-12) {
                return Err(ChainError::BadAxis {
                    joint: j.name.clone(),
                    axis: j.axis.xyz.0,
                });
            }
            let a = a / norm;
            let (leader, m, o) = resolve(ji)?;
            let var = *var_of.entry(leader).or_insert_with(|| {
                names.push(robot.joints[leader].name.clone());
                limits.push(limits_of(&robot.joints[leader]));
                names.len() - 1
            });
            // Classify the axis; a negative aligned axis becomes a positive one with -coef.
            let (axis_kind, axis, sign) = classify(&a);
            // Downward: X_origin * M(theta). Upward (child -> parent): M(-theta) * X_origin^-1.
            let (coef, bias) = if inverted {
                (-m * sign, -o * sign)
            } else {
                (m * sign, o * sign)
            };
            if !inverted {
                acc_t += acc_r * ot;
                acc_r *= or;
            }
            steps.push(Step {
                pre_rot: acc_r,
                pre_trans: acc_t,
                axis,
                axis_kind,
                motion,
                var,
                coef,
                bias,
            });
            acc_r = Matrix3::identity();
            acc_t = Vector3::zeros();
            if inverted {
                acc_r = or.transpose();
                acc_t = -(or.transpose() * ot);
            }
        }
        Ok(Compiled {
            steps: steps.into_boxed_slice(),
            tip_rot: acc_r,
            tip_trans: acc_t,
            names,
            limits,
        })
    }

    /// FK and, if `jac` is given (column-major 6 x n), the Jacobian. `q.len()` is checked by the
    /// callers.
    #[inline]
    fn eval(&self, q: &[f64], jac: Option<&mut [f64]>) -> (Matrix3<f64>, Vector3<f64>) {
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        match jac {
            None => {
                for s in self.steps.iter() {
                    p += r * s.pre_trans;
                    r *= s.pre_rot;
                    let v = s.coef * q[s.var] + s.bias;
                    match s.motion {
                        Motion::Revolute => rotate_in_place(&mut r, s.axis_kind, &s.axis, v),
                        Motion::Prismatic => p += r * (s.axis * v),
                    }
                }
            }
            Some(jac) => {
                jac.fill(0.0);
                for s in self.steps.iter() {
                    p += r * s.pre_trans;
                    r *= s.pre_rot;
                    let v = s.coef * q[s.var] + s.bias;
                    // The axis is invariant under its own motion: take it before moving.
                    let a = r * s.axis;
                    let col = &mut jac[6 * s.var..6 * s.var + 6];
                    match s.motion {
                        Motion::Revolute => {
                            // Linear part without the tip term: coef * (-a x p_joint).
                            let l = -a.cross(&p) * s.coef;
                            col[0] += l.x;
                            col[1] += l.y;
                            col[2] += l.z;
                            col[3] += s.coef * a.x;
                            col[4] += s.coef * a.y;
                            col[5] += s.coef * a.z;
                            rotate_in_place(&mut r, s.axis_kind, &s.axis, v);
                        }
                        Motion::Prismatic => {
                            col[0] += s.coef * a.x;
                            col[1] += s.coef * a.y;
                            col[2] += s.coef * a.z;
                            p += a * v;
                        }
                    }
                }
                p += r * self.tip_trans;
                r *= self.tip_rot;
                // Add omega x p_tip to every column (the angular rows hold omega per variable).
                for col in jac.chunks_exact_mut(6) {
                    let w = Vector3::new(col[3], col[4], col[5]);
                    let l = w.cross(&p);
                    col[0] += l.x;
                    col[1] += l.y;
                    col[2] += l.z;
                }
                return (r, p);
            }
        }
        p += r * self.tip_trans;
        r *= self.tip_rot;
        (r, p)
    }
}

fn classify(a: &Vector3<f64>) -> (Axis, Vector3<f64>, f64) {
    const EPS: f64 = 1e-12;
    for (i, kind) in [(0, Axis::X), (1, Axis::Y), (2, Axis::Z)] {
        let others = (0..3).filter(|&k| k != i).all(|k| a[k].abs() < EPS);
        if others {
            let sign = a[i].signum();
            let mut e = Vector3::zeros();
            e[i] = 1.0;
            return (kind, e, sign);
        }
    }
    (Axis::General, *a, 1.0)
}

fn isometry(r: Matrix3<f64>, p: Vector3<f64>) -> Isometry3<f64> {
    let rot = Rotation3::from_matrix_unchecked(r);
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// A chain with exactly `N` variables, for the hot paths (CLIK at 1 kHz).
#[derive(Debug, Clone)]
pub struct Chain<const N: usize> {
    compiled: Compiled,
    limits: [JointLimits; N],
    base: String,
    tip: String,
}

impl<const N: usize> Chain<N> {
    /// Builds the chain `base -> tip` of `robot`; refuses a chain whose number of variables
    /// (movable joints, a mimic joint counting as its leader) is not `N`, naming the joints.
    pub fn from_urdf(robot: &urdf_rs::Robot, base: &str, tip: &str) -> Result<Self, ChainError> {
        let compiled = Compiled::build(robot, base, tip)?;
        if compiled.names.len() != N {
            return Err(ChainError::JointCount {
                base: base.to_string(),
                tip: tip.to_string(),
                expected: N,
                found: compiled.names.len(),
                joints: compiled.names.join(", "),
            });
        }
        let limits = std::array::from_fn(|i| compiled.limits[i]);
        Ok(Chain {
            compiled,
            limits,
            base: base.to_string(),
            tip: tip.to_string(),
        })
    }

    /// Names of the chain variables, in the order of `q` (length `N`).
    pub fn joint_names(&self) -> &[String] {
        &self.compiled.names
    }

    /// Limits of the chain variables.
    pub fn limits(&self) -> &[JointLimits; N] {
        &self.limits
    }

    /// Base link name.
    pub fn base_link(&self) -> &str {
        &self.base
    }

    /// Tip link name.
    pub fn tip_link(&self) -> &str {
        &self.tip
    }

    /// Pose of the tip link in the base link.
    pub fn fk(&self, q: &SVector<f64, N>) -> Isometry3<f64> {
        let (r, p) = self.compiled.eval(q.as_slice(), None);
        isometry(r, p)
    }

    /// Pose of the tip link and the Jacobian (module docs: convention).
    pub fn fk_jacobian(&self, q: &SVector<f64, N>) -> (Isometry3<f64>, SMatrix<f64, 6, N>) {
        let mut jac = SMatrix::<f64, 6, N>::zeros();
        let iso = self.fk_jacobian_into(q, &mut jac);
        (iso, jac)
    }

    /// As [`Chain::fk_jacobian`], writing the Jacobian into `jac`.
    pub fn fk_jacobian_into(
        &self,
        q: &SVector<f64, N>,
        jac: &mut SMatrix<f64, 6, N>,
    ) -> Isometry3<f64> {
        let (r, p) = self.compiled.eval(q.as_slice(), Some(jac.as_mut_slice()));
        isometry(r, p)
    }

    /// Rotation matrix and position of the tip (skips the quaternion conversion).
    pub fn fk_matrix(&self, q: &SVector<f64, N>) -> (Matrix3<f64>, Vector3<f64>) {
        self.compiled.eval(q.as_slice(), None)
    }
}

/// A chain of any length up to [`MAX_DYN_JOINTS`] variables, for tools (`rodyman kin`).
#[derive(Debug, Clone)]
pub struct DynChain {
    compiled: Compiled,
}

impl DynChain {
    /// Builds the chain `base -> tip` of `robot`.
    pub fn from_urdf(robot: &urdf_rs::Robot, base: &str, tip: &str) -> Result<Self, ChainError> {
        let compiled = Compiled::build(robot, base, tip)?;
        if compiled.names.len() > MAX_DYN_JOINTS {
            return Err(ChainError::TooManyJoints {
                base: base.to_string(),
                tip: tip.to_string(),
                found: compiled.names.len(),
                max: MAX_DYN_JOINTS,
            });
        }
        Ok(DynChain { compiled })
    }

    /// Number of variables.
    pub fn dof(&self) -> usize {
        self.compiled.names.len()
    }

    /// Names of the chain variables, in the order of `q`.
    pub fn joint_names(&self) -> &[String] {
        &self.compiled.names
    }

    /// Limits of the chain variables.
    pub fn limits(&self) -> &[JointLimits] {
        &self.compiled.limits
    }

    fn check(&self, q: &[f64]) -> Result<(), ChainError> {
        if q.len() != self.dof() {
            return Err(ChainError::WrongLength {
                expected: self.dof(),
                found: q.len(),
                joints: self.compiled.names.join(", "),
            });
        }
        Ok(())
    }

    /// Pose of the tip link in the base link.
    pub fn fk(&self, q: &[f64]) -> Result<Isometry3<f64>, ChainError> {
        self.check(q)?;
        let (r, p) = self.compiled.eval(q, None);
        Ok(isometry(r, p))
    }

    /// Pose of the tip link and the 6 x n Jacobian (module docs: convention).
    pub fn fk_jacobian(&self, q: &[f64]) -> Result<(Isometry3<f64>, DMatrix<f64>), ChainError> {
        self.check(q)?;
        let mut jac = DMatrix::zeros(6, self.dof());
        let (r, p) = self.compiled.eval(q, Some(jac.as_mut_slice()));
        Ok((isometry(r, p), jac))
    }
}
