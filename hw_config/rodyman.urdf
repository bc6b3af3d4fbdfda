<?xml version="1.0"?>
<!--
  RoDyMan (RObotic DYnamic MANipulation, PRISMA Lab, Naples): kinematic and inertial model used by
  the dough-stretching stack.

  THIS MODEL APPROXIMATES THE REAL ROBOT. It is built from public material only (photos, papers and
  talks: a fixed mobile base, a 2-DoF torso, a 2-DoF neck carrying an RGB-D camera, two 7-DoF
  anthropomorphic arms). Link lengths, joint limits, masses and inertias are plausible values chosen
  so that both hands can hold a 0.40 m rolling pin (holding points 0.30 m apart) over a 0.40 x 0.30 m
  plate at table height in front of the robot; they are NOT calibrated.

  To use the calibrated model of your robot:
    * keep the joint names below (JOINT_NAMES in hw_config/src/model.rs) and the frames
      base_link, hand_left_grasp_link, hand_right_grasp_link, head_camera_optical_frame;
    * point the stack at it: `urdf = "/path/to/rodyman_calibrated.urdf"` in the hardware map
      (hw_config/config/rodyman.toml), or pass the file to the rodyman commands that take a URDF option;
    * run `rodyman hwmap` with the urdf option to check that the drive limits lie inside the new model's.

  The arm joint ranges are those of a robot arm rather than a human one (wrist flexion and
  deviation +-2.0 rad, shoulder adduction to -1.0 rad): with a fixed grasp on the pin, turning the
  pin axis from across the robot to pointing away from it needs them (hw_config/tests/workspace.rs).

  Conventions: base_link on the floor at the centre of the mobile base, x forward, y left, z up.
  At q = 0 the torso is upright and the arms hang down along -z; every arm joint of the right arm
  mirrors the left one (same positive direction as seen by a person facing the robot's side), so a
  symmetric posture has the same joint values on both sides.

  Grasp frames (hand_*_grasp_link): origin on the rolling-pin axis at the holding point in the palm;
  y along the pin axis, pointing from the right holding point toward the left one; z up and x
  forward when the hand holds the pin palm down with the fingers pointing 27 degrees below the
  horizontal (the grasp frame is the hand frame pitched by 1.1 rad). When both hands hold the pin the two grasp frames have the same orientation and
  the left one sits at +grip_separation along y of the right one.
-->
<robot name="rodyman">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.22" rpy="0 0 0"/>
      <mass value="80"/>
      <inertia ixx="3.75" ixy="0" ixz="0" iyy="3.75" iyz="0" izz="4.8"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.3" length="0.45"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.3" length="0.45"/></geometry>
    </collision>
  </link>
  <!-- Torso yaw about the vertical axis of the base. -->
  <joint name="torso_1_joint" type="revolute">
    <parent link="base_link"/>
    <child link="torso_1_link"/>
    <origin xyz="0 0 0.45" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.6" upper="1.6" velocity="1" effort="150"/>
    <dynamics damping="1" friction="0"/>
  </joint>
  <link name="torso_1_link">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="8"/>
      <inertia ixx="0.086667" ixy="0" ixz="0" iyy="0.086667" iyz="0" izz="0.053333"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.3"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.3"/></geometry>
    </collision>
  </link>
  <!-- Torso pitch: positive leans the chest forward. -->
  <joint name="torso_2_joint" type="revolute">
    <parent link="torso_1_link"/>
    <child link="torso_2_link"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.25" upper="0.9" velocity="0.8" effort="250"/>
    <dynamics damping="1" friction="0"/>
  </joint>
  <link name="torso_2_link">
    <inertial>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <mass value="15"/>
      <inertia ixx="0.5125" ixy="0" ixz="0" iyy="0.39062" iyz="0" izz="0.27813"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <geometry><cylinder radius="0.14" length="0.5"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <geometry><cylinder radius="0.14" length="0.5"/></geometry>
    </collision>
  </link>
  <!-- left shoulder flexion: positive raises the arm forward. -->
  <joint name="arm_left_1_joint" type="revolute">
    <parent link="torso_2_link"/>
    <child link="arm_left_1_link"/>
    <origin xyz="0 0.21 0.45" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.2" upper="3" velocity="1.5" effort="120"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="arm_left_1_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0033333" ixy="0" ixz="0" iyy="0.0033333" iyz="0" izz="0.0033333"/>
    </inertial>
  </link>
  <!-- left shoulder abduction: positive moves the arm away from the body. -->
  <joint name="arm_left_2_joint" type="revolute">
    <parent link="arm_left_1_link"/>
    <child link="arm_left_2_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1" upper="2" velocity="1.5" effort="120"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="arm_left_2_link">
    <inertial>
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0054167" ixy="0" ixz="0" iyy="0.0054167" iyz="0" izz="0.0033333"/>
    </inertial>
  </link>
  <!-- left upper-arm rotation about its own axis. -->
  <joint name="arm_left_3_joint" type="revolute">
    <parent link="arm_left_2_link"/>
    <child link="arm_left_3_link"/>
    <origin xyz="0 0 -0.14" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" velocity="1.8" effort="60"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <link name="arm_left_3_link">
    <inertial>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <mass value="2.2"/>
      <inertia ixx="0.007425" ixy="0" ixz="0" iyy="0.007425" iyz="0" izz="0.00297"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.18"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.18"/></geometry>
    </collision>
  </link>
  <!-- left elbow flexion: positive folds the forearm forward/up. -->
  <joint name="arm_left_4_joint" type="revolute">
    <parent link="arm_left_3_link"/>
    <child link="arm_left_4_link"/>
    <origin xyz="0 0 -0.18" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.1" upper="2.5" velocity="1.8" effort="60"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <link name="arm_left_4_link">
    <inertial>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00208" ixy="0" ixz="0" iyy="0.00208" iyz="0" izz="0.00128"/>
    </inertial>
  </link>
  <!-- left forearm rotation (pronation/supination). -->
  <joint name="arm_left_5_joint" type="revolute">
    <parent link="arm_left_4_link"/>
    <child link="arm_left_5_link"/>
    <origin xyz="0 0 -0.12" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="2.5" effort="25"/>
    <dynamics damping="0.2" friction="0"/>
  </joint>
  <link name="arm_left_5_link">
    <inertial>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.0031083" ixy="0" ixz="0" iyy="0.0031083" iyz="0" izz="0.00081667"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.18"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.18"/></geometry>
    </collision>
  </link>
  <!-- left wrist flexion. -->
  <joint name="arm_left_6_joint" type="revolute">
    <parent link="arm_left_5_link"/>
    <child link="arm_left_6_link"/>
    <origin xyz="0 0 -0.18" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2" upper="2" velocity="2.5" effort="20"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <link name="arm_left_6_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.00016667" ixy="0" ixz="0" iyy="0.00016667" iyz="0" izz="0.00016667"/>
    </inertial>
  </link>
  <!-- left wrist deviation (axis crosses the flexion axis). -->
  <joint name="arm_left_7_joint" type="revolute">
    <parent link="arm_left_6_link"/>
    <child link="arm_left_7_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" velocity="2.5" effort="20"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <link name="arm_left_7_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.000125" ixy="0" ixz="0" iyy="0.000125" iyz="0" izz="0.000125"/>
    </inertial>
  </link>
  <!-- left hand flange. -->
  <joint name="hand_left_joint" type="fixed">
    <parent link="arm_left_7_link"/>
    <child link="hand_left_link"/>
    <origin xyz="0 0 -0.04" rpy="0 0 0"/>
  </joint>
  <link name="hand_left_link">
    <inertial>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.001125" iyz="0" izz="0.000485"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.12"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.12"/></geometry>
    </collision>
  </link>
  <!-- left rolling-pin holding point in the palm (see the grasp-frame convention above). -->
  <joint name="hand_left_grasp_joint" type="fixed">
    <parent link="hand_left_link"/>
    <child link="hand_left_grasp_link"/>
    <origin xyz="0 0 -0.08" rpy="0 1.1 0"/>
  </joint>
  <link name="hand_left_grasp_link">
  </link>
  <!-- right shoulder flexion: positive raises the arm forward. -->
  <joint name="arm_right_1_joint" type="revolute">
    <parent link="torso_2_link"/>
    <child link="arm_right_1_link"/>
    <origin xyz="0 -0.21 0.45" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.2" upper="3" velocity="1.5" effort="120"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="arm_right_1_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0033333" ixy="0" ixz="0" iyy="0.0033333" iyz="0" izz="0.0033333"/>
    </inertial>
  </link>
  <!-- right shoulder abduction: positive moves the arm away from the body. -->
  <joint name="arm_right_2_joint" type="revolute">
    <parent link="arm_right_1_link"/>
    <child link="arm_right_2_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1" upper="2" velocity="1.5" effort="120"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="arm_right_2_link">
    <inertial>
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0054167" ixy="0" ixz="0" iyy="0.0054167" iyz="0" izz="0.0033333"/>
    </inertial>
  </link>
  <!-- right upper-arm rotation about its own axis. -->
  <joint name="arm_right_3_joint" type="revolute">
    <parent link="arm_right_2_link"/>
    <child link="arm_right_3_link"/>
    <origin xyz="0 0 -0.14" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-2.6" upper="2.6" velocity="1.8" effort="60"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <link name="arm_right_3_link">
    <inertial>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <mass value="2.2"/>
      <inertia ixx="0.007425" ixy="0" ixz="0" iyy="0.007425" iyz="0" izz="0.00297"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.18"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.18"/></geometry>
    </collision>
  </link>
  <!-- right elbow flexion: positive folds the forearm forward/up. -->
  <joint name="arm_right_4_joint" type="revolute">
    <parent link="arm_right_3_link"/>
    <child link="arm_right_4_link"/>
    <origin xyz="0 0 -0.18" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.1" upper="2.5" velocity="1.8" effort="60"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <link name="arm_right_4_link">
    <inertial>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00208" ixy="0" ixz="0" iyy="0.00208" iyz="0" izz="0.00128"/>
    </inertial>
  </link>
  <!-- right forearm rotation (pronation/supination). -->
  <joint name="arm_right_5_joint" type="revolute">
    <parent link="arm_right_4_link"/>
    <child link="arm_right_5_link"/>
    <origin xyz="0 0 -0.12" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-2.8" upper="2.8" velocity="2.5" effort="25"/>
    <dynamics damping="0.2" friction="0"/>
  </joint>
  <link name="arm_right_5_link">
    <inertial>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.0031083" ixy="0" ixz="0" iyy="0.0031083" iyz="0" izz="0.00081667"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.18"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.18"/></geometry>
    </collision>
  </link>
  <!-- right wrist flexion. -->
  <joint name="arm_right_6_joint" type="revolute">
    <parent link="arm_right_5_link"/>
    <child link="arm_right_6_link"/>
    <origin xyz="0 0 -0.18" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2" upper="2" velocity="2.5" effort="20"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <link name="arm_right_6_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.00016667" ixy="0" ixz="0" iyy="0.00016667" iyz="0" izz="0.00016667"/>
    </inertial>
  </link>
  <!-- right wrist deviation (axis crosses the flexion axis). -->
  <joint name="arm_right_7_joint" type="revolute">
    <parent link="arm_right_6_link"/>
    <child link="arm_right_7_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2" upper="2" velocity="2.5" effort="20"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <link name="arm_right_7_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.000125" ixy="0" ixz="0" iyy="0.000125" iyz="0" izz="0.000125"/>
    </inertial>
  </link>
  <!-- right hand flange. -->
  <joint name="hand_right_joint" type="fixed">
    <parent link="arm_right_7_link"/>
    <child link="hand_right_link"/>
    <origin xyz="0 0 -0.04" rpy="0 0 0"/>
  </joint>
  <link name="hand_right_link">
    <inertial>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.001125" iyz="0" izz="0.000485"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.12"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.12"/></geometry>
    </collision>
  </link>
  <!-- right rolling-pin holding point in the palm (see the grasp-frame convention above). -->
  <joint name="hand_right_grasp_joint" type="fixed">
    <parent link="hand_right_link"/>
    <child link="hand_right_grasp_link"/>
    <origin xyz="0 0 -0.08" rpy="0 1.1 0"/>
  </joint>
  <link name="hand_right_grasp_link">
  </link>
  <!-- Neck pan. -->
  <joint name="neck_1_joint" type="revolute">
    <parent link="torso_2_link"/>
    <child link="neck_1_link"/>
    <origin xyz="0 0 0.55" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" velocity="1.5" effort="10"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <link name="neck_1_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.00041667" ixy="0" ixz="0" iyy="0.00041667" iyz="0" izz="0.0003"/>
    </inertial>
  </link>
  <!-- Neck tilt: positive looks down. -->
  <joint name="neck_2_joint" type="revolute">
    <parent link="neck_1_link"/>
    <child link="head_link"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="1.3" velocity="1.5" effort="10"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <link name="head_link">
    <inertial>
      <origin xyz="0.03 0 0.06" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0068625" ixy="0" ixz="0" iyy="0.005625" iyz="0" izz="0.0068625"/>
    </inertial>
  </link>
  <!-- RGB-D camera body, looking along +x of the head. -->
  <joint name="head_camera_joint" type="fixed">
    <parent link="head_link"/>
    <child link="head_camera_link"/>
    <origin xyz="0.1 0 0.08" rpy="0 0 0"/>
  </joint>
  <link name="head_camera_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.000255" ixy="0" ixz="0" iyy="3e-05" iyz="0" izz="0.000255"/>
    </inertial>
  </link>
  <!-- Optical frame (REP 103): z along the optical axis, x right, y down in the image. -->
  <joint name="head_camera_optical_joint" type="fixed">
    <parent link="head_camera_link"/>
    <child link="head_camera_optical_frame"/>
    <origin xyz="0 0 0" rpy="-1.57079633 0 -1.57079633"/>
  </joint>
  <link name="head_camera_optical_frame">
  </link>
</robot>
