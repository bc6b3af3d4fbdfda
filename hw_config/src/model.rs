//! The RoDyMan robot model: the embedded URDF (an approximation of the real robot, see the file's
//! header), the joint order every process uses, and the names of the frames the stack relies on.
//!
//! `rt_control` builds its chains from here, the planner and the dough plant use the grasp and
//! camera frames; a calibrated URDF with the same joint and frame names drops in through the
//! hardware map's `urdf` key or `--urdf` ([`load_urdf`]).

use std::path::Path;

use crate::error::{one_line, ConfigError};

/// The embedded approximate RoDyMan URDF.
pub const RODYMAN_URDF: &str = include_str!("../rodyman.urdf");

/// The joint order of `RobotState.q` and every joint vector of the stack: torso 2, left arm 7,
/// right arm 7, neck 2. The first 16 are the CLIK joints.
pub const JOINT_NAMES: [&str; 18] = [
    "torso_1_joint",
    "torso_2_joint",
    "arm_left_1_joint",
    "arm_left_2_joint",
    "arm_left_3_joint",
    "arm_left_4_joint",
    "arm_left_5_joint",
    "arm_left_6_joint",
    "arm_left_7_joint",
    "arm_right_1_joint",
    "arm_right_2_joint",
    "arm_right_3_joint",
    "arm_right_4_joint",
    "arm_right_5_joint",
    "arm_right_6_joint",
    "arm_right_7_joint",
    "neck_1_joint",
    "neck_2_joint",
];

/// Index ranges into [`JOINT_NAMES`].
pub const TORSO_JOINTS: std::ops::Range<usize> = 0..2;
/// Left arm joints in [`JOINT_NAMES`].
pub const LEFT_ARM_JOINTS: std::ops::Range<usize> = 2..9;
/// Right arm joints in [`JOINT_NAMES`].
pub const RIGHT_ARM_JOINTS: std::ops::Range<usize> = 9..16;
/// Neck joints in [`JOINT_NAMES`].
pub const NECK_JOINTS: std::ops::Range<usize> = 16..18;

/// Root of every chain: the mobile base (fixed), on the floor, x forward, z up.
pub const BASE_LINK: &str = "base_link";
/// Holding point of the rolling pin in the left hand (fixed joint from the hand).
pub const LEFT_GRASP_LINK: &str = "hand_left_grasp_link";
/// Holding point of the rolling pin in the right hand.
pub const RIGHT_GRASP_LINK: &str = "hand_right_grasp_link";
/// The head RGB-D camera's optical frame (z along the optical axis, x right, y down).
pub const CAMERA_OPTICAL_LINK: &str = "head_camera_optical_frame";

/// The embedded model, parsed.
pub fn rodyman_urdf() -> urdf_rs::Robot {
    // The embedded file is part of the build and parsed by a unit test: it cannot fail at run time.
    parse_urdf(RODYMAN_URDF, "<embedded rodyman.urdf>").expect("embedded rodyman.urdf parses")
}

/// Parses URDF text; `origin` names it in errors. A mimic joint whose multiplier or offset is not
/// finite is refused here, naming the joint: urdf-rs reads `inf` and `nan` as numbers, and a chain
/// through such a joint would compute NaN poses without any error.
pub fn parse_urdf(text: &str, origin: &str) -> Result<urdf_rs::Robot, ConfigError> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| ConfigError::Urdf {
        origin: origin.to_string(),
        message: one_line(&e.to_string()),
    })?;
    for j in &robot.joints {
        let Some(m) = &j.mimic else { continue };
        for (attr, v) in [("multiplier", m.multiplier), ("offset", m.offset)] {
            if let Some(v) = v.filter(|v| !v.is_finite()) {
                return Err(ConfigError::Urdf {
                    origin: origin.to_string(),
                    message: format!(
                        "joint `{}`: mimic {attr} {v} is not a finite number",
                        j.name
                    ),
                });
            }
        }
    }
    Ok(robot)
}

/// Reads and parses a URDF file.
pub fn load_urdf(path: &Path) -> Result<urdf_rs::Robot, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_urdf(&text, &path.display().to_string())
}
