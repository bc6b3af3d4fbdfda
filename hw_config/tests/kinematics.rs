//! Kinematic chains checked against theory and an independent implementation:
//! the Jacobian against central differences of FK, FK and Jacobian against the `k` crate on the
//! RoDyMan model and on third-party robots (Panda, PR2, TIAGo dual; see tests/data/README.md), mimic
//! joints against a hand computation, and every refusal with the joint or link it names.

use std::path::PathBuf;

use hw_config::kinematics::{Chain, ChainError, DynChain};
use hw_config::model::{
    load_urdf, rodyman_urdf, BASE_LINK, CAMERA_OPTICAL_LINK, LEFT_GRASP_LINK, RIGHT_GRASP_LINK,
};
use nalgebra::{DMatrix, Isometry3, Matrix3, SVector, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// Random joint values inside the limits (continuous joints: [-pi, pi]).
fn random_q(rng: &mut ChaCha8Rng, chain: &DynChain) -> Vec<f64> {
    chain
        .limits()
        .iter()
        .map(|l| {
            let lo = if l.lower.is_finite() {
                l.lower
            } else {
                -std::f64::consts::PI
            };
            let hi = if l.upper.is_finite() {
                l.upper
            } else {
                std::f64::consts::PI
            };
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        })
        .collect()
}

/// Angular velocity vector of dR/dt R^T (a skew matrix).
fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5
}

/// Jacobian by central differences of FK, in the crate's convention.
fn numeric_jacobian(chain: &DynChain, q: &[f64]) -> DMatrix<f64> {
    let h = 1e-6;
    let n = q.len();
    let r0 = chain.fk(q).unwrap().rotation.to_rotation_matrix();
    let mut jac = DMatrix::zeros(6, n);
    for i in 0..n {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[i] += h;
        qm[i] -= h;
        let tp = chain.fk(&qp).unwrap();
        let tm = chain.fk(&qm).unwrap();
        let dp = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
        let dr = (tp.rotation.to_rotation_matrix().matrix()
            - tm.rotation.to_rotation_matrix().matrix())
            / (2.0 * h);
        let w = vee(&(dr * r0.matrix().transpose()));
        for k in 0..3 {
            jac[(k, i)] = dp[k];
            jac[(k + 3, i)] = w[k];
        }
    }
    jac
}

fn assert_jacobian_matches_differences(robot: &urdf_rs::Robot, base: &str, tip: &str, seed: u64) {
    let chain = DynChain::from_urdf(robot, base, tip).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..25 {
        let q = random_q(&mut rng, &chain);
        let (_, jac) = chain.fk_jacobian(&q).unwrap();
        let num = numeric_jacobian(&chain, &q);
        let err = (&jac - &num).abs().max();
        assert!(
            err < 1e-6,
            "{base} -> {tip} at {q:?}: |J - J_num| = {err}\nJ = {jac}\nJ_num = {num}"
        );
    }
}

#[test]
fn rodyman_jacobians_match_central_differences_of_fk() {
    let robot = rodyman_urdf();
    assert_jacobian_matches_differences(&robot, BASE_LINK, LEFT_GRASP_LINK, 1);
    assert_jacobian_matches_differences(&robot, BASE_LINK, RIGHT_GRASP_LINK, 2);
    assert_jacobian_matches_differences(&robot, BASE_LINK, CAMERA_OPTICAL_LINK, 3);
    // A chain that walks up the tree and down again (joints entered inverted).
    assert_jacobian_matches_differences(&robot, RIGHT_GRASP_LINK, LEFT_GRASP_LINK, 4);
    assert_jacobian_matches_differences(&robot, CAMERA_OPTICAL_LINK, LEFT_GRASP_LINK, 5);
}

#[test]
fn third_party_jacobians_match_central_differences_including_mimic_and_prismatic_joints() {
    let panda = load_urdf(&data("panda.urdf")).unwrap();
    assert_jacobian_matches_differences(&panda, "panda_link0", "panda_rightfinger", 6);
    let pr2 = load_urdf(&data("pr2.urdf")).unwrap();
    // Torso lift (prismatic), 7 arm joints (two continuous) and the gripper: the finger tip link
    // hangs below two mimic joints of r_gripper_l_finger_joint, which is not on the path itself.
    assert_jacobian_matches_differences(&pr2, "base_link", "r_gripper_r_finger_tip_link", 7);
    assert_jacobian_matches_differences(&pr2, "l_gripper_palm_link", "r_gripper_palm_link", 8);
    let tiago = load_urdf(&data("tiago_dual.urdf")).unwrap();
    assert_jacobian_matches_differences(&tiago, "base_footprint", "arm_left_tool_link", 9);
}

#[test]
fn a_mimic_joint_off_the_path_makes_its_leader_the_chain_variable() {
    let pr2 = load_urdf(&data("pr2.urdf")).unwrap();
    let chain = DynChain::from_urdf(&pr2, "base_link", "r_gripper_r_finger_tip_link").unwrap();
    let names: Vec<&str> = chain.joint_names().iter().map(String::as_str).collect();
    assert_eq!(names.len(), 9, "{names:?}");
    assert_eq!(names[0], "torso_lift_joint");
    assert_eq!(names[8], "r_gripper_l_finger_joint");
    assert!(!names.iter().any(|n| n.contains("r_finger")), "{names:?}");
}

/// Two revolute z joints, the second mimicking the first with multiplier 2 and offset 0.1, then a
/// 1 m link along x: the tip angle is q + (2q + 0.1) by hand.
#[test]
fn mimic_multiplier_and_offset_give_the_hand_computed_pose() {
    let urdf = r#"<robot name="mimic">
      <link name="a"/><link name="b"/><link name="c"/><link name="tip"/>
      <joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="j2" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>
        <origin xyz="1 0 0"/><mimic joint="j1" multiplier="2" offset="0.1"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="j3" type="fixed"><parent link="c"/><child link="tip"/><origin xyz="1 0 0"/></joint>
    </robot>"#;
    let robot = urdf_rs::read_from_string(urdf).unwrap();
    let chain = Chain::<1>::from_urdf(&robot, "a", "tip").unwrap();
    let q = 0.3_f64;
    let (pose, jac) = chain.fk_jacobian(&SVector::<f64, 1>::new(q));
    let a2 = q + 2.0 * q + 0.1;
    let expected = Vector3::new(q.cos() + a2.cos(), q.sin() + a2.sin(), 0.0);
    assert!((pose.translation.vector - expected).norm() < 1e-12);
    assert!((pose.rotation.angle() - a2).abs() < 1e-12);
    // d/dq: dx = -sin q - 3 sin a2, dy = cos q + 3 cos a2, wz = 3.
    let dj = [
        -q.sin() - 3.0 * a2.sin(),
        q.cos() + 3.0 * a2.cos(),
        0.0,
        0.0,
        0.0,
        3.0,
    ];
    for (k, v) in dj.iter().enumerate() {
        assert!(
            (jac[(k, 0)] - v).abs() < 1e-12,
            "row {k}: {} vs {v}",
            jac[(k, 0)]
        );
    }
}

// --- against the `k` crate (independent implementation, nalgebra 0.30, urdf-rs 0.9) ------------

struct KModel {
    chain: k::Chain<f64>,
}

impl KModel {
    fn load(path: &std::path::Path) -> KModel {
        KModel {
            chain: k::Chain::<f64>::from_urdf_file(path).unwrap(),
        }
    }

    /// Sets named leader joints (k propagates to their mimic joints) and returns T_base^-1 T_tip
    /// as (position, row-major rotation).
    fn pose(
        &self,
        names: &[String],
        q: &[f64],
        base: &str,
        tip: &str,
    ) -> ([f64; 3], [[f64; 3]; 3]) {
        for (n, v) in names.iter().zip(q) {
            self.chain
                .find(n)
                .unwrap_or_else(|| panic!("k has no joint {n}"))
                .set_joint_position(*v)
                .unwrap();
        }
        self.chain.update_transforms();
        let world = |link: &str| {
            self.chain
                .find_link(link)
                .unwrap_or_else(|| panic!("k has no link {link}"))
                .world_transform()
                .unwrap()
        };
        let t = world(base).inverse() * world(tip);
        let p = t.translation.vector;
        let r = t.rotation.to_rotation_matrix();
        let m = r.matrix();
        (
            [p[0], p[1], p[2]],
            std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])),
        )
    }

    /// k's Jacobian of the serial chain root -> tip (root axes, tip origin as reference).
    fn jacobian(&self, names: &[String], q: &[f64], tip: &str) -> Vec<[f64; 6]> {
        self.pose(names, q, tip, tip);
        let end = self.chain.find_link(tip).unwrap();
        let serial = k::SerialChain::from_end(end);
        let j = k::jacobian(&serial);
        (0..j.ncols())
            .map(|c| std::array::from_fn(|r| j[(r, c)]))
            .collect()
    }
}

fn assert_pose_eq(ours: &Isometry3<f64>, theirs: &([f64; 3], [[f64; 3]; 3]), what: &str) {
    let p = ours.translation.vector;
    let r = ours.rotation.to_rotation_matrix();
    for i in 0..3 {
        assert!(
            (p[i] - theirs.0[i]).abs() < 1e-9,
            "{what}: position {p:?} vs k {:?}",
            theirs.0
        );
        for j in 0..3 {
            assert!(
                (r[(i, j)] - theirs.1[i][j]).abs() < 1e-9,
                "{what}: rotation {r} vs k {:?}",
                theirs.1
            );
        }
    }
}

fn compare_with_k(path: &std::path::Path, base: &str, tip: &str, root_is_base: bool, seed: u64) {
    let robot = load_urdf(path).unwrap();
    let ours = DynChain::from_urdf(&robot, base, tip).unwrap();
    let theirs = KModel::load(path);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..25 {
        let q = random_q(&mut rng, &ours);
        let (pose, jac) = ours.fk_jacobian(&q).unwrap();
        let what = format!("{} {base} -> {tip} at {q:?}", path.display());
        assert_pose_eq(
            &pose,
            &theirs.pose(ours.joint_names(), &q, base, tip),
            &what,
        );
        if root_is_base {
            let kj = theirs.jacobian(ours.joint_names(), &q, tip);
            assert_eq!(kj.len(), ours.dof(), "{what}");
            for (c, col) in kj.iter().enumerate() {
                for r in 0..6 {
                    assert!(
                        (jac[(r, c)] - col[r]).abs() < 1e-9,
                        "{what}: J[{r},{c}] = {} vs k {}",
                        jac[(r, c)],
                        col[r]
                    );
                }
            }
        }
    }
}

fn write_embedded_urdf() -> tempfile::NamedTempFile {
    use std::io::Write;
    let mut f = tempfile::Builder::new().suffix(".urdf").tempfile().unwrap();
    f.write_all(hw_config::model::RODYMAN_URDF.as_bytes())
        .unwrap();
    f
}

#[test]
fn rodyman_fk_and_jacobian_agree_with_the_k_crate() {
    let f = write_embedded_urdf();
    compare_with_k(f.path(), BASE_LINK, LEFT_GRASP_LINK, true, 11);
    compare_with_k(f.path(), BASE_LINK, RIGHT_GRASP_LINK, true, 12);
    compare_with_k(f.path(), BASE_LINK, CAMERA_OPTICAL_LINK, true, 13);
    // FK between two leaves (our chain walks up and down; k composes world transforms).
    compare_with_k(f.path(), RIGHT_GRASP_LINK, LEFT_GRASP_LINK, false, 14);
}

#[test]
fn third_party_fk_and_jacobian_agree_with_the_k_crate() {
    compare_with_k(
        &data("panda.urdf"),
        "panda_link0",
        "panda_hand_tcp",
        true,
        21,
    );
    // Panda finger: prismatic joint; FK only (k's Jacobian is not defined on the finger here).
    compare_with_k(
        &data("panda.urdf"),
        "panda_link0",
        "panda_leftfinger",
        true,
        22,
    );
    // PR2 arm from the tree root (base_footprint): prismatic torso lift, continuous joints.
    compare_with_k(
        &data("pr2.urdf"),
        "base_footprint",
        "r_gripper_palm_link",
        true,
        23,
    );
    // PR2 finger tip below two mimic joints: FK (k propagates the leader to the mimic joints).
    // PR2's file gives the parallel-root joint (multiplier -1) the range [0, 0.548], which k
    // enforces on mimic joints too; a copy with that range mirrored lets k follow the leader.
    let text = std::fs::read_to_string(data("pr2.urdf")).unwrap();
    let widened = text.replace(
        r#"lower="0.0" upper="0.548""#,
        r#"lower="-0.548" upper="0.548""#,
    );
    let mut f = tempfile::Builder::new().suffix(".urdf").tempfile().unwrap();
    std::io::Write::write_all(&mut f, widened.as_bytes()).unwrap();
    compare_with_k(
        f.path(),
        "base_link",
        "r_gripper_r_finger_tip_link",
        false,
        24,
    );
    compare_with_k(
        &data("tiago_dual.urdf"),
        "base_footprint",
        "arm_right_tool_link",
        true,
        25,
    );
}

#[test]
fn fixed_size_and_dynamic_chains_give_the_same_answers() {
    let robot = rodyman_urdf();
    let fixed = Chain::<9>::from_urdf(&robot, BASE_LINK, LEFT_GRASP_LINK).unwrap();
    let dynamic = DynChain::from_urdf(&robot, BASE_LINK, LEFT_GRASP_LINK).unwrap();
    assert_eq!(fixed.joint_names(), dynamic.joint_names());
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    for _ in 0..20 {
        let q = random_q(&mut rng, &dynamic);
        let qs = SVector::<f64, 9>::from_column_slice(&q);
        let (p1, j1) = fixed.fk_jacobian(&qs);
        let (p2, j2) = dynamic.fk_jacobian(&q).unwrap();
        assert!((p1.to_homogeneous() - p2.to_homogeneous()).abs().max() < 1e-14);
        assert!(
            (DMatrix::from_column_slice(6, 9, j1.as_slice()) - j2)
                .abs()
                .max()
                < 1e-14
        );
        assert!(
            (fixed.fk(&qs).to_homogeneous() - p1.to_homogeneous())
                .abs()
                .max()
                < 1e-14
        );
    }
}

#[test]
fn chain_joint_order_and_limits_follow_the_urdf() {
    let robot = rodyman_urdf();
    let left = Chain::<9>::from_urdf(&robot, BASE_LINK, LEFT_GRASP_LINK).unwrap();
    let expected: Vec<&str> = hw_config::model::JOINT_NAMES[..9].to_vec();
    assert_eq!(left.joint_names(), expected.as_slice());
    let right = Chain::<9>::from_urdf(&robot, BASE_LINK, RIGHT_GRASP_LINK).unwrap();
    assert_eq!(
        &right.joint_names()[2..],
        &hw_config::model::JOINT_NAMES[9..16]
    );
    for (name, lim) in left.joint_names().iter().zip(left.limits()) {
        let j = robot.joints.iter().find(|j| &j.name == name).unwrap();
        assert_eq!(
            (lim.lower, lim.upper, lim.velocity, lim.effort),
            (
                j.limit.lower,
                j.limit.upper,
                j.limit.velocity,
                j.limit.effort
            )
        );
    }
    // PR2's continuous forearm roll has no position limits.
    let pr2 = load_urdf(&data("pr2.urdf")).unwrap();
    let arm = DynChain::from_urdf(&pr2, "base_link", "r_gripper_palm_link").unwrap();
    let i = arm
        .joint_names()
        .iter()
        .position(|n| n == "r_forearm_roll_joint")
        .unwrap();
    assert!(arm.limits()[i].lower.is_infinite() && arm.limits()[i].upper.is_infinite());
}

// --- refusals -----------------------------------------------------------------------------------

#[test]
fn an_unknown_link_is_refused_with_its_name() {
    let robot = rodyman_urdf();
    let e = Chain::<9>::from_urdf(&robot, BASE_LINK, "hand_left_grsp_link").unwrap_err();
    assert!(
        matches!(&e, ChainError::UnknownLink { link, .. } if link == "hand_left_grsp_link"),
        "{e}"
    );
    assert!(e.to_string().contains("hand_left_grsp_link"), "{e}");
}

#[test]
fn a_wrong_joint_count_is_refused_naming_the_joints() {
    let robot = rodyman_urdf();
    let e = Chain::<7>::from_urdf(&robot, BASE_LINK, LEFT_GRASP_LINK).unwrap_err();
    let s = e.to_string();
    assert!(
        matches!(
            e,
            ChainError::JointCount {
                expected: 7,
                found: 9,
                ..
            }
        ),
        "{s}"
    );
    assert!(
        s.contains("torso_1_joint") && s.contains("arm_left_7_joint"),
        "{s}"
    );
}

#[test]
fn a_floating_joint_on_the_chain_is_refused_naming_it_but_not_elsewhere() {
    let urdf = r#"<robot name="f">
      <link name="world"/><link name="body"/><link name="arm"/><link name="other"/>
      <joint name="free" type="floating"><parent link="world"/><child link="body"/></joint>
      <joint name="j" type="revolute"><parent link="body"/><child link="arm"/><axis xyz="0 1 0"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="p" type="planar"><parent link="world"/><child link="other"/></joint>
    </robot>"#;
    let robot = urdf_rs::read_from_string(urdf).unwrap();
    let e = DynChain::from_urdf(&robot, "world", "arm").unwrap_err();
    assert!(
        matches!(&e, ChainError::UnsupportedJoint { joint, .. } if joint == "free"),
        "{e}"
    );
    assert!(e.to_string().contains("floating"), "{e}");
    // The same file serves a chain that does not cross the floating joint.
    assert_eq!(DynChain::from_urdf(&robot, "body", "arm").unwrap().dof(), 1);
}

#[test]
fn a_mimic_of_a_missing_joint_is_refused() {
    let urdf = r#"<robot name="m">
      <link name="a"/><link name="b"/>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
        <mimic joint="ghost"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
    </robot>"#;
    let robot = urdf_rs::read_from_string(urdf).unwrap();
    let e = DynChain::from_urdf(&robot, "a", "b").unwrap_err();
    assert!(
        e.to_string().contains("ghost") && e.to_string().contains("`j`"),
        "{e}"
    );
}

#[test]
fn a_zero_axis_and_disconnected_links_are_refused() {
    let urdf = r#"<robot name="z">
      <link name="a"/><link name="b"/><link name="c"/><link name="d"/>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="k" type="fixed"><parent link="c"/><child link="d"/></joint>
    </robot>"#;
    let robot = urdf_rs::read_from_string(urdf).unwrap();
    let e = DynChain::from_urdf(&robot, "a", "b").unwrap_err();
    assert!(
        matches!(&e, ChainError::BadAxis { joint, .. } if joint == "j"),
        "{e}"
    );
    let e = DynChain::from_urdf(&robot, "a", "d").unwrap_err();
    assert!(matches!(e, ChainError::NotConnected { .. }), "{e}");
}

#[test]
fn a_dynamic_chain_refuses_a_joint_vector_of_the_wrong_length() {
    let robot = rodyman_urdf();
    let chain = DynChain::from_urdf(&robot, BASE_LINK, CAMERA_OPTICAL_LINK).unwrap();
    let e = chain.fk_jacobian(&[0.0; 3]).unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::WrongLength {
                expected: 4,
                found: 3,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn a_malformed_urdf_file_is_refused_with_its_path() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken.urdf");
    std::fs::write(&p, "<robot name=\"x\"><link name=\"a\"></robot>").unwrap();
    let e = load_urdf(&p).unwrap_err().to_string();
    assert!(
        e.contains("malformed URDF") && e.contains("broken.urdf"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
    let e = load_urdf(&dir.path().join("missing.urdf"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cannot read") && e.contains("missing.urdf"),
        "{e}"
    );
}

/// The mimic URDF of `mimic_multiplier_and_offset_give_the_hand_computed_pose` with the given
/// mimic attributes.
fn mimic_urdf(attrs: &str) -> String {
    format!(
        r#"<robot name="mimic">
      <link name="a"/><link name="b"/><link name="c"/>
      <joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="j2" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>
        <origin xyz="1 0 0"/><mimic joint="j1" {attrs}/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
    </robot>"#
    )
}

#[test]
fn a_non_finite_mimic_multiplier_or_offset_is_refused_at_loading_naming_the_joint() {
    for (attrs, what) in [
        (r#"multiplier="inf""#, "multiplier inf"),
        (r#"multiplier="-inf" offset="0""#, "multiplier -inf"),
        (r#"multiplier="2" offset="nan""#, "offset NaN"),
    ] {
        let e = hw_config::model::parse_urdf(&mimic_urdf(attrs), "m.urdf")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("m.urdf") && e.contains("`j2`") && e.contains(what),
            "{attrs}: {e}"
        );
    }
    // Finite values still load.
    hw_config::model::parse_urdf(&mimic_urdf(r#"multiplier="2" offset="0.1""#), "m.urdf").unwrap();
}

#[test]
fn a_chain_through_a_mimic_with_non_finite_factors_is_refused_even_without_parse_urdf() {
    // A robot built in code (or a mimic chain whose finite factors overflow) skips the loader.
    let mut robot = urdf_rs::read_from_string(&mimic_urdf(r#"multiplier="2""#)).unwrap();
    robot.joints[1].mimic.as_mut().unwrap().multiplier = Some(f64::INFINITY);
    let e = DynChain::from_urdf(&robot, "a", "c").unwrap_err();
    assert!(
        matches!(&e, ChainError::BadMimic { joint, .. } if joint == "j2"),
        "{e}"
    );
    robot.joints[1].mimic.as_mut().unwrap().multiplier = Some(1.0);
    robot.joints[1].mimic.as_mut().unwrap().offset = Some(f64::NAN);
    assert!(DynChain::from_urdf(&robot, "a", "c").is_err());
}
