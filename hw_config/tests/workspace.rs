//! Is the approximate RoDyMan model fit for the task? Both grasp links must hold a 0.40 m rolling
//! pin (holding points `grip_separation` apart, the pin axis horizontal) over the whole plate at
//! heights 8 to 60 mm, in every rolling direction of the chapter's action grid, and the natural
//! posture of the map must put the grasp links at the ready pose without being near a singularity.
//!
//! The check is a plain bimanual damped-least-squares IK written here (not the controller's CLIK),
//! started from the natural posture, with joint values kept inside the drive limits of the map.
//! It is kept apart from `hw_config::reach` on purpose, down to the joint split and the
//! orientation error that read the same: the last test checks the planner's reach model against
//! it, and a shared helper would let one mistake pass both.

use hw_config::kinematics::Chain;
use hw_config::map::HardwareMap;
use hw_config::model::{rodyman_urdf, BASE_LINK, LEFT_GRASP_LINK, RIGHT_GRASP_LINK};
use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

type Q16 = SVector<f64, 16>;

#[derive(Debug)]
struct Bimanual {
    left: Chain<9>,
    right: Chain<9>,
    lower: Q16,
    upper: Q16,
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

impl Bimanual {
    fn new(map: &HardwareMap) -> Bimanual {
        let robot = rodyman_urdf();
        let left = Chain::<9>::from_urdf(&robot, BASE_LINK, LEFT_GRASP_LINK).unwrap();
        let right = Chain::<9>::from_urdf(&robot, BASE_LINK, RIGHT_GRASP_LINK).unwrap();
        let mut lower = Q16::zeros();
        let mut upper = Q16::zeros();
        for (i, name) in hw_config::model::JOINT_NAMES[..16].iter().enumerate() {
            let d = map.drive_for_joint(name).unwrap();
            lower[i] = d.lower;
            upper[i] = d.upper;
        }
        Bimanual {
            left,
            right,
            lower,
            upper,
        }
    }

    /// 12 x 16 task Jacobian (left pose rows then right pose rows) and the two poses.
    fn task(&self, q: &Q16) -> (Isometry3<f64>, Isometry3<f64>, SMatrix<f64, 12, 16>) {
        let (ql, qr) = split(q);
        let (tl, jl) = self.left.fk_jacobian(&ql);
        let (tr, jr) = self.right.fk_jacobian(&qr);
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
        (tl, tr, j)
    }

    /// Searches a joint configuration for the two grasp targets: damped least squares from the
    /// natural posture and from it with the torso turned (the solver is local; the robot reaches
    /// such poses along a continuous path, which a fixed start cannot reproduce).
    fn reach(
        &self,
        map: &HardwareMap,
        left: &Isometry3<f64>,
        right: &Isometry3<f64>,
    ) -> (Q16, f64, f64) {
        let rest = posture(map);
        let mut best = (rest, f64::INFINITY, f64::INFINITY);
        for yaw in [0.0, -1.0, 1.0, -0.5, 0.5] {
            let mut seed = rest;
            seed[0] = yaw;
            let r = self.solve(left, right, &seed, &seed);
            if r.1 < 1e-3 && r.2 < 1e-2 {
                return r;
            }
            if r.1 + r.2 < best.1 + best.2 {
                best = r;
            }
        }
        best
    }

    /// Damped least squares with a null-space pull toward `rest`; returns the final q and the
    /// position and orientation errors (worst of the two hands).
    fn solve(
        &self,
        left: &Isometry3<f64>,
        right: &Isometry3<f64>,
        start: &Q16,
        rest: &Q16,
    ) -> (Q16, f64, f64) {
        let mut q = *start;
        let mut errs = (f64::INFINITY, f64::INFINITY);
        for _ in 0..2000 {
            let (tl, tr, j) = self.task(&q);
            let mut e = SVector::<f64, 12>::zeros();
            let el = left.translation.vector - tl.translation.vector;
            let er = right.translation.vector - tr.translation.vector;
            let wl = rot_err(&left.rotation, &tl.rotation);
            let wr = rot_err(&right.rotation, &tr.rotation);
            e.fixed_rows_mut::<3>(0).copy_from(&el);
            e.fixed_rows_mut::<3>(3).copy_from(&wl);
            e.fixed_rows_mut::<3>(6).copy_from(&er);
            e.fixed_rows_mut::<3>(9).copy_from(&wr);
            errs = (el.norm().max(er.norm()), wl.norm().max(wr.norm()));
            if errs.0 < 1e-4 && errs.1 < 1e-3 {
                break;
            }
            let jjt = j * j.transpose() + SMatrix::<f64, 12, 12>::identity() * 1e-4;
            let Some(inv) = jjt.try_inverse() else { break };
            let pinv = j.transpose() * inv;
            let null = SMatrix::<f64, 16, 16>::identity() - pinv * j;
            let dq = pinv * (e * 0.5) + null * ((rest - q) * 0.02);
            q += dq;
            for i in 0..16 {
                q[i] = q[i].clamp(self.lower[i], self.upper[i]);
            }
        }
        (q, errs.0, errs.1)
    }
}

impl Bimanual {
    /// Worst position (m) and orientation (rad) error of the two grasp links at `q` against
    /// the targets, from forward kinematics alone.
    fn pose_error(&self, q: &Q16, tl: &Isometry3<f64>, tr: &Isometry3<f64>) -> (f64, f64) {
        let (l, r, _) = self.task(q);
        let ep = (l.translation.vector - tl.translation.vector)
            .norm()
            .max((r.translation.vector - tr.translation.vector).norm());
        let eo = rot_err(&tl.rotation, &l.rotation)
            .norm()
            .max(rot_err(&tr.rotation, &r.rotation).norm());
        (ep, eo)
    }
}

/// Grasp frames for the pin midpoint `mid` (base) with axis `u` (unit, horizontal, pointing to
/// the left holding point): both frames have y along u and z up.
fn grasp_targets(
    mid: Vector3<f64>,
    u: Vector3<f64>,
    separation: f64,
) -> (Isometry3<f64>, Isometry3<f64>) {
    let z = Vector3::z();
    let x = u.cross(&z);
    let rot = UnitQuaternion::from_matrix(&Matrix3::from_columns(&[x, u, z]));
    let l = Isometry3::from_parts(Translation3::from(mid + u * (0.5 * separation)), rot);
    let r = Isometry3::from_parts(Translation3::from(mid - u * (0.5 * separation)), rot);
    (l, r)
}

fn posture(map: &HardwareMap) -> Q16 {
    Q16::from_column_slice(&map.gains.posture)
}

/// Pin axis in base for rolling direction `phi` (travel direction in the plate frame D): the axis
/// is perpendicular to the travel; of its two senses the one whose left end is on the robot's
/// left (or, for an axis pointing away from the robot, the left hand nearer).
fn pin_axis(map: &HardwareMap, phi: f64) -> Vector3<f64> {
    let d = map.plate_in_base().rotation;
    let a = d * Vector3::new(-phi.sin(), phi.cos(), 0.0);
    if a.y > 1e-9 || (a.y.abs() <= 1e-9 && a.x < 0.0) {
        a
    } else {
        -a
    }
}

#[test]
fn the_natural_posture_holds_the_pin_at_the_ready_pose_away_from_singularities() {
    let map = HardwareMap::default_map();
    let bi = Bimanual::new(&map);
    let q = posture(&map);
    let mid = map.plate_point_in_base(map.pin_path.ready_position_in_plate);
    let (tl, tr) = grasp_targets(
        mid,
        pin_axis(&map, 0.5 * std::f64::consts::PI),
        map.rolling_pin.grip_separation,
    );
    let (l, r, j) = bi.task(&q);
    let el = (l.translation.vector - tl.translation.vector).norm();
    let er = (r.translation.vector - tr.translation.vector).norm();
    let wl = rot_err(&tl.rotation, &l.rotation).norm();
    let wr = rot_err(&tr.rotation, &r.rotation).norm();
    assert!(
        el < 2e-3 && er < 2e-3,
        "grasp positions off the ready pose by {el} / {er} m"
    );
    assert!(
        wl < 0.02 && wr < 0.02,
        "grasp orientations off the ready pose by {wl} / {wr} rad"
    );
    // Well conditioned: the smallest singular value of the 12 x 16 task Jacobian (units: m/rad and
    // rad/rad) clear of zero, and every joint clear of its limits.
    let s = j.singular_values();
    let smin = s.min();
    assert!(
        smin > 0.05,
        "natural posture near a singularity: singular values {s}"
    );
    for i in 0..16 {
        let margin = (q[i] - bi.lower[i]).min(bi.upper[i] - q[i]);
        assert!(
            margin > 0.15,
            "{} at {} is {margin} rad from a limit",
            hw_config::model::JOINT_NAMES[i],
            q[i]
        );
    }
}

#[test]
fn both_hands_reach_every_rolling_pass_over_the_plate_at_8_to_60_mm() {
    let map = HardwareMap::default_map();
    let bi = Bimanual::new(&map);
    let sep = map.rolling_pin.grip_separation;
    let z_of = |h: f64| h + map.rolling_pin.radius;
    let mut failures = Vec::new();
    let mut cases = 0;
    // Passes of the action grid (4 axes; forward and backward share the pin pose) through dough
    // centres on a 3 x 3 grid over the middle of the plate, each from -0.16 to +0.16 m along the
    // travel direction (a 0.25 m dough plus margin), at the lowest and highest pin height.
    for phi_deg in [0.0_f64, 45.0, 90.0, 135.0] {
        let phi = phi_deg.to_radians();
        let travel = Vector3::new(phi.cos(), phi.sin(), 0.0);
        for cx in [-0.05, 0.0, 0.05] {
            for cy in [-0.04, 0.0, 0.04] {
                for s in [-0.16, -0.08, 0.0, 0.08, 0.16] {
                    for h in [0.008, 0.060] {
                        let p_d = Vector3::new(cx, cy, z_of(h)) + travel * s;
                        let mid = map.plate_point_in_base([p_d.x, p_d.y, p_d.z]);
                        // The pin is symmetric: either hand may hold either end.
                        let (tl, tr) = grasp_targets(mid, pin_axis(&map, phi), sep);
                        let (q, ep, eo) = bi.reach(&map, &tl, &tr);
                        let (mut ep, mut eo) = if ep > 1e-3 || eo > 1e-2 {
                            (ep, eo)
                        } else {
                            // The solver's errors are those of its last iterate; the hands at
                            // the joints it returns (clamped into the drive limits) are what
                            // the robot would do.
                            bi.pose_error(&q, &tl, &tr)
                        };
                        if ep > 1e-3 || eo > 1e-2 {
                            let (tl, tr) = grasp_targets(mid, -pin_axis(&map, phi), sep);
                            let (q, _, _) = bi.reach(&map, &tl, &tr);
                            (ep, eo) = bi.pose_error(&q, &tl, &tr);
                        }
                        cases += 1;
                        if ep > 1e-3 || eo > 1e-2 {
                            failures.push(format!("phi {phi_deg} centre ({cx},{cy}) s {s} h {h}: {ep:.4} m {eo:.4} rad"));
                        }
                    }
                }
            }
        }
    }
    // The whole plate with the pin across the robot (ready orientation), corners included.
    for x in [-0.20, -0.10, 0.0, 0.10, 0.20] {
        for y in [-0.15, -0.075, 0.0, 0.075, 0.15] {
            for h in [0.008, 0.060] {
                let mid = map.plate_point_in_base([x, y, z_of(h)]);
                let (tl, tr) = grasp_targets(mid, pin_axis(&map, 0.5 * std::f64::consts::PI), sep);
                let (_, ep, eo) = bi.reach(&map, &tl, &tr);
                cases += 1;
                if ep > 1e-3 || eo > 1e-2 {
                    failures.push(format!("plate ({x},{y}) h {h}: {ep:.4} m {eo:.4} rad"));
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {cases} pin poses unreachable:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// The planner's reach model (`hw_config::reach`, bimanual IK inside the commanded joint ranges
/// less a margin) against this file's IK (more iterations, the drive limits alone): on pin poses
/// over the plate in every grid direction and both senses, whatever the model reaches the
/// forward kinematics confirm, and whatever this IK cannot reach the model refuses too.
#[test]
fn the_planners_reach_model_is_confirmed_by_forward_kinematics_and_never_more_generous() {
    use hw_config::reach::PinReach;
    let map = HardwareMap::default_map();
    let bi = Bimanual::new(&map);
    let model = PinReach::new(&map, &rodyman_urdf()).unwrap();
    let (mut both, mut model_only, mut this_only, mut neither) = (0, 0, 0, 0);
    let mut wrong = Vec::new();
    for x in [-0.20, -0.10, 0.0, 0.10, 0.20] {
        for y in [-0.15, 0.0, 0.15] {
            for z in [0.037, 0.09] {
                for deg in [0.0_f64, 45.0, 90.0, -45.0, -90.0, 180.0] {
                    let yaw = deg.to_radians();
                    let s = model.solve([x, y, z], yaw);
                    let (tl, tr) = model.hand_targets([x, y, z], yaw);
                    let (q, _, _) = bi.reach(&map, &tl, &tr);
                    let (ep, eo) = bi.pose_error(&q, &tl, &tr);
                    let this = ep <= 1e-3 && eo <= 1e-2;
                    if s.reached() {
                        let (ep, eo) = bi.pose_error(&s.q, &tl, &tr);
                        if ep > 1e-3 || eo > 1e-2 {
                            wrong.push(format!(
                                "({x},{y},{z}) {deg}: model's joints miss by {ep:.4} m {eo:.4} rad"
                            ));
                        }
                    }
                    match (s.reached(), this) {
                        (true, true) => both += 1,
                        (true, false) => {
                            model_only += 1;
                            wrong.push(format!(
                                "({x},{y},{z}) {deg}: model reaches what this IK cannot"
                            ));
                        }
                        (false, true) => {
                            this_only += 1;
                            // Refused for the margin: this IK's joints come within it of a
                            // drive limit (the model keeps LIMIT_MARGIN plus rt_control's 1 %).
                            let close = (0..16).any(|i| {
                                let m = hw_config::reach::LIMIT_MARGIN
                                    + 0.01 * (bi.upper[i] - bi.lower[i])
                                    + 1e-6;
                                q[i] < bi.lower[i] + m || q[i] > bi.upper[i] - m
                            });
                            if !close {
                                wrong.push(format!("({x},{y},{z}) {deg}: refused though this IK's joints clear every limit by the margin"));
                            }
                        }
                        (false, false) => neither += 1,
                    }
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "{}\n(both {both}, model only {model_only}, this only {this_only}, neither {neither})",
        wrong.join("\n")
    );
    // Both kinds of answer occur. On the shipped map the margin refused 20 of the 134 poses
    // this IK reaches (both 114, neither 46), all at the edge of the workspace.
    assert!(both > 0 && neither > 0, "both {both}, neither {neither}");
    assert!(
        this_only * 4 <= both,
        "margin refuses too much: this only {this_only}, both {both}"
    );
}
