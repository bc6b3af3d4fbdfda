//! Where the two hands can hold the rolling pin: the planner's robot-reach check (chapter 9.5's
//! feasibility of an action, DESIGN.md section 7).
//!
//! [`PinReach`] answers one pin pose (midpoint and axis yaw in the plate frame D, axis level)
//! with a bimanual damped-least-squares IK over the 16 CLIK joints (torso 2 + two arms 7), held
//! inside the joint limits rt_control commands (drive limits within the URDF's, 1 % in from each
//! end, `rt_control::controller`) and a further [`LIMIT_MARGIN`]. The hands hold the pin as at the
//! natural posture: left holding point at -grip_separation/2 on the pin's x axis, right at +, each
//! hand's orientation in the pin frame that of the natural posture (rt_control's
//! `Grasp::capture` records the same at drive-up).
//!
//! [`ReachMap`] memoises those answers on a grid over D (x, y, z, yaw) and answers a query from
//! its nearest node, solving the node on first use. The solve starts from fixed seeds, never
//! from a neighbour, so a node's answer does not depend on the order of the queries (plans are
//! reproducible) and the map can be shared between threads. A node counts as reachable only with
//! every joint [`LIMIT_MARGIN`] inside its commanded range, which covers the half-cell between
//! a query and its node (at most 1 cm and 7.5 degrees of yaw; the arms' joints move less than
//! 0.05 rad for that, `tests` below).
//!
//! Local IK cannot prove a pose unreachable: a node whose seeds all fail is reported as out of
//! reach, which errs on the side of refusing an action. rt_control still refuses, at run time, a
//! reference its arms cannot follow (`UnreachableReference`).

use std::f64::consts::PI;
use std::sync::atomic::{AtomicU8, Ordering};

use nalgebra::{
    Cholesky, Isometry3, Matrix3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
};

use crate::kinematics::{Chain, ChainError};
use crate::map::HardwareMap;
use crate::model::{BASE_LINK, JOINT_NAMES, LEFT_GRASP_LINK, RIGHT_GRASP_LINK};

/// Joint values of the 16 CLIK joints, in [`JOINT_NAMES`] order.
pub type Q16 = SVector<f64, 16>;

/// How far inside its commanded range every joint of a reachable pose must stay, rad.
pub const LIMIT_MARGIN: f64 = 0.05;

/// Position error below which a pose counts as reached, metres.
pub const POSITION_TOLERANCE: f64 = 1e-3;

/// Orientation error below which a pose counts as reached, rad.
pub const ORIENTATION_TOLERANCE: f64 = 1e-2;

/// Iterations per seed.
const MAX_ITERATIONS: usize = 200;

/// Iterations over which a seed's error must fall by 1 %.
const STALL_WINDOW: usize = 20;

/// Torso yaw offsets of the seeds (rad): the solver is local, and the robot reaches a far pose
/// by turning its torso along a continuous path that a fixed start cannot reproduce.
const SEED_TORSO_YAWS: [f64; 5] = [0.0, -0.5, 0.5, -1.0, 1.0];

/// Why a reach model cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReachError {
    /// A grasp chain cannot be built from the URDF.
    #[error("reach model: {0}")]
    Chain(#[from] ChainError),
    /// A CLIK joint has no drive in the map.
    #[error("reach model: joint `{0}` has no drive in the hardware map")]
    MissingDrive(&'static str),
    /// A joint's commanded range is empty once the margins are taken off.
    #[error("reach model: joint `{joint}` has no range left inside its limits [{lower}, {upper}] and the {LIMIT_MARGIN} rad margin")]
    NoRange {
        /// The joint.
        joint: &'static str,
        /// Lower commanded limit, rad.
        lower: f64,
        /// Upper commanded limit, rad.
        upper: f64,
    },
}

/// The answer for one pin pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// Joint values found (inside the limits less [`LIMIT_MARGIN`]).
    pub q: Q16,
    /// Worst position error of the two hands at `q`, metres (forward kinematics).
    pub position_error: f64,
    /// Worst orientation error of the two hands at `q`, rad.
    pub orientation_error: f64,
}

impl Solution {
    /// Both hands within [`POSITION_TOLERANCE`] and [`ORIENTATION_TOLERANCE`].
    pub fn reached(&self) -> bool {
        self.position_error < POSITION_TOLERANCE && self.orientation_error < ORIENTATION_TOLERANCE
    }
}

/// Bimanual IK for pin poses in D.
#[derive(Debug, Clone)]
pub struct PinReach {
    left: Chain<9>,
    right: Chain<9>,
    lower: Q16,
    upper: Q16,
    posture: Q16,
    plate_in_base: Isometry3<f64>,
    separation: f64,
    left_in_pin: UnitQuaternion<f64>,
    right_in_pin: UnitQuaternion<f64>,
}

fn split(q: &Q16) -> (SVector<f64, 9>, SVector<f64, 9>) {
    let mut l = SVector::<f64, 9>::zeros();
    let mut r = SVector::<f64, 9>::zeros();
    for i in 0..2 {
        l[i] = q[i];
        r[i] = q[i];
    }
    for i in 0..7 {
        l[2 + i] = q[2 + i];
        r[2 + i] = q[9 + i];
    }
    (l, r)
}

/// Orientation error as a rotation vector (target * current^-1).
fn rot_err(target: &UnitQuaternion<f64>, current: &UnitQuaternion<f64>) -> Vector3<f64> {
    (target * current.inverse()).scaled_axis()
}

/// Orientation whose x axis is `axis` and whose z axis is as close to base z as possible (the pin
/// frame, as rt_control's `clik` builds it).
fn pin_frame_from_axis(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    let x = axis.normalize();
    let up = if x.z.abs() > 0.9 {
        Vector3::x()
    } else {
        Vector3::z()
    };
    let z = (up - x * x.dot(&up)).normalize();
    let y = z.cross(&x);
    UnitQuaternion::from_matrix(&Matrix3::from_columns(&[x, y, z]))
}

impl PinReach {
    /// The model of `map` on the robot description `robot`.
    pub fn new(map: &HardwareMap, robot: &urdf_rs::Robot) -> Result<Self, ReachError> {
        let left = Chain::<9>::from_urdf(robot, BASE_LINK, LEFT_GRASP_LINK)?;
        let right = Chain::<9>::from_urdf(robot, BASE_LINK, RIGHT_GRASP_LINK)?;
        let urdf = |name: &str| {
            [&left, &right].iter().find_map(|c| {
                c.joint_names()
                    .iter()
                    .position(|n| n == name)
                    .map(|i| c.limits()[i])
            })
        };
        let mut lower = Q16::zeros();
        let mut upper = Q16::zeros();
        for (i, &name) in JOINT_NAMES[..16].iter().enumerate() {
            let d = map
                .drive_for_joint(name)
                .ok_or(ReachError::MissingDrive(name))?;
            let (mut lo, mut hi) = (d.lower, d.upper);
            if let Some(l) = urdf(name) {
                if l.lower.is_finite() {
                    lo = lo.max(l.lower);
                }
                if l.upper.is_finite() {
                    hi = hi.min(l.upper);
                }
            }
            // rt_control commands 1 % inside the limits; the reach margin comes on top.
            let m = 0.01 * (hi - lo);
            let (lo, hi) = (lo + m + LIMIT_MARGIN, hi - m - LIMIT_MARGIN);
            // Refuses NaN limits as well as an empty range.
            if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
                return Err(ReachError::NoRange {
                    joint: name,
                    lower: d.lower,
                    upper: d.upper,
                });
            }
            lower[i] = lo;
            upper[i] = hi;
        }
        let posture = Q16::from_column_slice(&map.gains.posture);
        let (ql, qr) = split(&posture);
        let (hl, hr) = (left.fk(&ql), right.fk(&qr));
        let pin = pin_frame_from_axis(&(hr.translation.vector - hl.translation.vector));
        Ok(PinReach {
            left_in_pin: pin.inverse() * hl.rotation,
            right_in_pin: pin.inverse() * hr.rotation,
            left,
            right,
            lower,
            upper,
            posture: posture.zip_zip_map(&lower, &upper, |q, lo, hi| q.clamp(lo, hi)),
            plate_in_base: map.plate_in_base(),
            separation: map.rolling_pin.grip_separation,
        })
    }

    /// The joint range a reachable pose must stay in (commanded limits less [`LIMIT_MARGIN`]).
    pub fn joint_range(&self) -> (&Q16, &Q16) {
        (&self.lower, &self.upper)
    }

    /// The two grasp-link targets (base frame) for the pin midpoint `mid` (D) with axis yaw `yaw`
    /// (about D's z, from D's x), the pin level.
    pub fn hand_targets(&self, mid: [f64; 3], yaw: f64) -> (Isometry3<f64>, Isometry3<f64>) {
        let pin = self.plate_in_base
            * Isometry3::from_parts(
                Translation3::new(mid[0], mid[1], mid[2]),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            );
        let h = 0.5 * self.separation;
        let at = |x: f64, rot: &UnitQuaternion<f64>| {
            Isometry3::from_parts(
                Translation3::from((pin * nalgebra::Point3::new(x, 0.0, 0.0)).coords),
                pin.rotation * rot,
            )
        };
        (at(-h, &self.left_in_pin), at(h, &self.right_in_pin))
    }

    /// Worst position and orientation errors of the hands at `q` against the targets.
    pub fn hand_errors(
        &self,
        q: &Q16,
        left: &Isometry3<f64>,
        right: &Isometry3<f64>,
    ) -> (f64, f64) {
        let (ql, qr) = split(q);
        let (l, r) = (self.left.fk(&ql), self.right.fk(&qr));
        let ep = (l.translation.vector - left.translation.vector)
            .norm()
            .max((r.translation.vector - right.translation.vector).norm());
        let eo = rot_err(&left.rotation, &l.rotation)
            .norm()
            .max(rot_err(&right.rotation, &r.rotation).norm());
        (ep, eo)
    }

    /// Searches joint values holding the pin at `mid` (D) with axis yaw `yaw`: from the natural
    /// posture, then from it with the torso turned, until one seed reaches the pose. Returns the
    /// first solution that reaches it, else the one with the smallest error.
    pub fn solve(&self, mid: [f64; 3], yaw: f64) -> Solution {
        let (tl, tr) = self.hand_targets(mid, yaw);
        let mut best: Option<Solution> = None;
        for dyaw in SEED_TORSO_YAWS {
            let mut seed = self.posture;
            seed[0] = (seed[0] + dyaw).clamp(self.lower[0], self.upper[0]);
            let q = self.descend(&tl, &tr, seed);
            let (position_error, orientation_error) = self.hand_errors(&q, &tl, &tr);
            let s = Solution {
                q,
                position_error,
                orientation_error,
            };
            if s.reached() {
                return s;
            }
            let score = |s: &Solution| s.position_error + 0.1 * s.orientation_error;
            if best.is_none_or(|b| score(&s) < score(&b)) {
                best = Some(s);
            }
        }
        best.expect("at least one seed")
    }

    /// Damped least squares with a null-space pull toward the natural posture, clamped into the
    /// range after each step.
    fn descend(&self, tl: &Isometry3<f64>, tr: &Isometry3<f64>, mut q: Q16) -> Q16 {
        let mut jl = SMatrix::<f64, 6, 9>::zeros();
        let mut jr = SMatrix::<f64, 6, 9>::zeros();
        // Error norm STALL_WINDOW iterations ago: a seed whose error has not fallen by 1 % over
        // that window is stuck (at a joint limit, as nearly every unreachable pose is).
        let mut history = [f64::INFINITY; STALL_WINDOW];
        for k in 0..MAX_ITERATIONS {
            let (ql, qr) = split(&q);
            let hl = self.left.fk_jacobian_into(&ql, &mut jl);
            let hr = self.right.fk_jacobian_into(&qr, &mut jr);
            let mut e = SVector::<f64, 12>::zeros();
            let el = tl.translation.vector - hl.translation.vector;
            let er = tr.translation.vector - hr.translation.vector;
            let wl = rot_err(&tl.rotation, &hl.rotation);
            let wr = rot_err(&tr.rotation, &hr.rotation);
            let (ep, eo) = (el.norm().max(er.norm()), wl.norm().max(wr.norm()));
            if ep < 0.1 * POSITION_TOLERANCE && eo < 0.1 * ORIENTATION_TOLERANCE {
                break;
            }
            let norm = ep + 0.1 * eo;
            if norm > 0.99 * history[k % STALL_WINDOW] {
                break;
            }
            history[k % STALL_WINDOW] = norm;
            e.fixed_rows_mut::<3>(0).copy_from(&el);
            e.fixed_rows_mut::<3>(3).copy_from(&wl);
            e.fixed_rows_mut::<3>(6).copy_from(&er);
            e.fixed_rows_mut::<3>(9).copy_from(&wr);
            let mut j = SMatrix::<f64, 12, 16>::zeros();
            for row in 0..6 {
                for c in 0..2 {
                    j[(row, c)] = jl[(row, c)];
                    j[(6 + row, c)] = jr[(row, c)];
                }
                for c in 0..7 {
                    j[(row, 2 + c)] = jl[(row, 2 + c)];
                    j[(6 + row, 9 + c)] = jr[(row, 2 + c)];
                }
            }
            let jjt = j * j.transpose() + SMatrix::<f64, 12, 12>::identity() * 1e-4;
            let Some(chol) = Cholesky::new(jjt) else {
                break;
            };
            // Null-space term: the posture pull projected so that it does not disturb the task.
            let pull = (self.posture - q) * 0.05;
            let task = e - j * pull;
            let dq = j.transpose() * chol.solve(&task) + pull;
            // A step of more than 0.3 rad on any joint is scaled down: the linearisation holds
            // only near q.
            let scale = (0.3 / dq.amax()).min(1.0);
            q += dq * scale;
            q = q.zip_zip_map(&self.lower, &self.upper, |v, lo, hi| v.clamp(lo, hi));
        }
        q
    }
}

/// Grid of [`ReachMap`] nodes over D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachGrid {
    /// Smallest x and y of the nodes, metres.
    pub xy_min: [f64; 2],
    /// Nodes along x and y.
    pub xy_count: [usize; 2],
    /// Node spacing along x and y, metres.
    pub xy_step: f64,
    /// Lowest pin midpoint height above D of the nodes, metres.
    pub z_min: f64,
    /// Nodes along z.
    pub z_count: usize,
    /// Node spacing along z, metres.
    pub z_step: f64,
    /// Yaw nodes over the circle, the first at 0 (the pin held either way round: yaw and
    /// yaw + pi are the same axis with the hands swapped).
    pub yaw_count: usize,
}

impl ReachGrid {
    /// The grid for a plate of half extents `half` (D): 2 cm over the plate enlarged by
    /// `margin` on each side, 1 cm in height from the plate up to `z_max`, yaw every 5 degrees
    /// over the whole circle.
    pub fn around_plate(half: [f64; 2], margin: f64, z_max: f64) -> Self {
        let xy_step = 0.02;
        let z_step = 0.01;
        let count = |h: f64| (2.0 * (h + margin) / xy_step).ceil() as usize + 1;
        ReachGrid {
            xy_min: [-half[0] - margin, -half[1] - margin],
            xy_count: [count(half[0]), count(half[1])],
            xy_step,
            z_min: 0.0,
            z_count: (z_max / z_step).ceil() as usize + 1,
            z_step,
            yaw_count: 72,
        }
    }

    fn yaw_step(&self) -> f64 {
        2.0 * PI / self.yaw_count as f64
    }

    /// Index of the node nearest to the query, `None` outside the grid (by more than half a
    /// step); `yaw` is taken modulo 2 pi.
    pub fn nearest(&self, p: [f64; 3], yaw: f64) -> Option<usize> {
        let idx = |v: f64, min: f64, step: f64, n: usize| {
            let k = ((v - min) / step).round();
            (k >= 0.0 && k < n as f64).then_some(k as usize)
        };
        let ix = idx(p[0], self.xy_min[0], self.xy_step, self.xy_count[0])?;
        let iy = idx(p[1], self.xy_min[1], self.xy_step, self.xy_count[1])?;
        let iz = idx(p[2], self.z_min, self.z_step, self.z_count)?;
        if !yaw.is_finite() {
            return None;
        }
        let iw = (yaw.rem_euclid(2.0 * PI) / self.yaw_step()).round() as usize % self.yaw_count;
        Some(((iw * self.z_count + iz) * self.xy_count[1] + iy) * self.xy_count[0] + ix)
    }

    /// Pose of node `i`: midpoint in D and yaw.
    pub fn node(&self, i: usize) -> ([f64; 3], f64) {
        let ix = i % self.xy_count[0];
        let iy = (i / self.xy_count[0]) % self.xy_count[1];
        let iz = (i / (self.xy_count[0] * self.xy_count[1])) % self.z_count;
        let iw = i / (self.xy_count[0] * self.xy_count[1] * self.z_count);
        (
            [
                self.xy_min[0] + ix as f64 * self.xy_step,
                self.xy_min[1] + iy as f64 * self.xy_step,
                self.z_min + iz as f64 * self.z_step,
            ],
            crate::dough::wrap_angle(iw as f64 * self.yaw_step()),
        )
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.xy_count[0] * self.xy_count[1] * self.z_count * self.yaw_count
    }

    /// Whether the grid has no nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

const UNKNOWN: u8 = 0;
const REACHABLE: u8 = 1;
const UNREACHABLE: u8 = 2;

/// Memoised reach over a [`ReachGrid`]; `Sync`, filled on demand.
#[derive(Debug)]
pub struct ReachMap {
    reach: PinReach,
    grid: ReachGrid,
    nodes: Vec<AtomicU8>,
}

impl ReachMap {
    /// An empty map (no node solved yet).
    pub fn new(reach: PinReach, grid: ReachGrid) -> Self {
        let nodes = (0..grid.len()).map(|_| AtomicU8::new(UNKNOWN)).collect();
        ReachMap { reach, grid, nodes }
    }

    /// The grid.
    pub fn grid(&self) -> &ReachGrid {
        &self.grid
    }

    /// The IK behind the map.
    pub fn pin_reach(&self) -> &PinReach {
        &self.reach
    }

    /// Whether the hands can hold the pin at `mid` (D) with axis yaw `yaw`, by the nearest node;
    /// false outside the grid.
    pub fn reachable(&self, mid: [f64; 3], yaw: f64) -> bool {
        let Some(i) = self.grid.nearest(mid, yaw) else {
            return false;
        };
        match self.nodes[i].load(Ordering::Relaxed) {
            REACHABLE => true,
            UNREACHABLE => false,
            _ => {
                // Two threads may solve the same node at once; both store the same answer
                // (the solve is deterministic), so the race is harmless.
                let (p, w) = self.grid.node(i);
                let ok = self.reach.solve(p, w).reached();
                self.nodes[i].store(if ok { REACHABLE } else { UNREACHABLE }, Ordering::Relaxed);
                ok
            }
        }
    }

    /// Nodes solved so far.
    pub fn solved(&self) -> usize {
        self.nodes
            .iter()
            .filter(|n| n.load(Ordering::Relaxed) != UNKNOWN)
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rodyman_urdf;

    fn reach() -> PinReach {
        PinReach::new(&HardwareMap::default_map(), &rodyman_urdf()).unwrap()
    }

    #[test]
    fn the_ready_pose_is_reached_with_joints_inside_the_range() {
        let map = HardwareMap::default_map();
        let r = reach();
        let s = r.solve(map.pin_path.ready_position_in_plate, 0.0);
        assert!(s.reached(), "{s:?}");
        let (lo, hi) = r.joint_range();
        assert!((0..16).all(|i| s.q[i] >= lo[i] && s.q[i] <= hi[i]));
    }

    #[test]
    fn the_hands_hold_the_pin_level_at_the_grip_separation() {
        let map = HardwareMap::default_map();
        let r = reach();
        let yaw = 0.4;
        let (l, rt) = r.hand_targets([0.05, -0.02, 0.03], yaw);
        let d = rt.translation.vector - l.translation.vector;
        assert!((d.norm() - map.rolling_pin.grip_separation).abs() < 1e-12);
        assert!(d.z.abs() < 1e-9 * d.norm() + 1e-9, "pin not level: {d}");
        // The axis from the left holding point to the right one has yaw `yaw` in D.
        let in_d = map.plate_in_base().rotation.inverse() * d;
        assert!((in_d.y.atan2(in_d.x) - yaw).abs() < 1e-9);
    }

    #[test]
    fn a_pose_beyond_the_arms_is_out_of_reach() {
        let s = reach().solve([0.0, 1.5, 0.05], 0.0);
        assert!(!s.reached());
        assert!(s.position_error > 0.5, "{s:?}");
    }

    #[test]
    fn nodes_round_trip_and_outside_queries_have_none() {
        let g = ReachGrid::around_plate([0.2, 0.15], 0.3, 0.15);
        for i in [0, 1, 17, g.len() / 2, g.len() - 1] {
            let (p, w) = g.node(i);
            assert_eq!(g.nearest(p, w), Some(i));
        }
        assert_eq!(
            g.nearest([0.0, 0.0, 0.05], PI - 0.02),
            g.nearest([0.0, 0.0, 0.05], -PI)
        );
        assert_eq!(g.nearest([0.9, 0.0, 0.0], 0.0), None);
        assert_eq!(g.nearest([0.0, 0.0, -0.02], 0.0), None);
        assert_eq!(g.nearest([0.0, 0.0, 0.05], f64::NAN), None);
        assert_eq!(g.nearest([f64::NAN, 0.0, 0.05], 0.0), None);
        // Yaw is taken modulo 2 pi.
        assert_eq!(
            g.nearest([0.0, 0.0, 0.05], 2.0 * PI + 0.1),
            g.nearest([0.0, 0.0, 0.05], 0.1)
        );
    }

    #[test]
    fn a_map_answers_like_the_ik_at_its_nodes_in_any_order() {
        let grid = ReachGrid::around_plate([0.2, 0.15], 0.3, 0.15);
        let queries = [
            ([0.0, 0.0, 0.02], 0.0),
            ([0.1, 0.05, 0.05], 0.785),
            ([0.0, 0.44, 0.02], 0.0),
            ([-0.4, -0.4, 0.1], -1.2),
        ];
        let a = ReachMap::new(reach(), grid);
        let b = ReachMap::new(reach(), grid);
        let fwd: Vec<bool> = queries.iter().map(|(p, w)| a.reachable(*p, *w)).collect();
        let mut back: Vec<bool> = queries
            .iter()
            .rev()
            .map(|(p, w)| b.reachable(*p, *w))
            .collect();
        back.reverse();
        assert_eq!(fwd, back);
        for ((p, w), got) in queries.iter().zip(&fwd) {
            let (np, nw) = grid.node(grid.nearest(*p, *w).unwrap());
            assert_eq!(*got, a.pin_reach().solve(np, nw).reached(), "{p:?} {w}");
        }
        assert!(fwd[0], "the plate's centre");
        assert!(!fwd[2], "0.44 m beyond the plate's centre");
        assert_eq!(a.solved(), 4);
        assert!(!ReachMap::new(reach(), grid).reachable([2.0, 0.0, 0.0], 0.0));
    }

    #[test]
    fn a_map_without_a_drive_for_a_joint_is_refused() {
        let mut map = HardwareMap::default_map();
        let i = map
            .drives
            .iter()
            .position(|d| d.joint == JOINT_NAMES[3])
            .unwrap();
        map.drives.remove(i);
        assert_eq!(
            PinReach::new(&map, &rodyman_urdf()).unwrap_err(),
            ReachError::MissingDrive(JOINT_NAMES[3])
        );
    }

    #[test]
    fn a_joint_range_narrower_than_the_margins_is_refused() {
        let mut map = HardwareMap::default_map();
        let d = map
            .drives
            .iter_mut()
            .find(|d| d.joint == JOINT_NAMES[5])
            .unwrap();
        d.upper = d.lower + 0.05;
        assert!(matches!(
            PinReach::new(&map, &rodyman_urdf()).unwrap_err(),
            ReachError::NoRange { joint, .. } if joint == JOINT_NAMES[5]
        ));
    }
}
