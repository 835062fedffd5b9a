<?xml version="1.0"?>
<!--
  Anthropomorphic dual arm of the aerial manipulator (paper, section 6.1 and Table 2).

  One description, loaded by the companion (Pinocchio, as the arms of a floating-base model)
  and by the simulator (MuJoCo). Frames follow ROS conventions: base_link is the vehicle body
  frame, FLU (x forward, y left, z up), at the vehicle's centre of mass. base_link carries no
  mass here: the vehicle body (7.7 kg, so 9 kg in total with the 1.3 kg of arms, Table 3) is
  added by whoever builds the whole vehicle.

  Each arm: shoulder pitch (about y), shoulder roll (about x, positive outward), shoulder yaw
  (about the upper arm), elbow pitch (about y); upper arm and forearm 0.25 m; shoulders 0.30 m
  apart (Table 2). Joint ranges of Table 2: pitch +-90 deg, roll [-30, 120] deg, yaw +-90 deg,
  elbow +-135 deg. Masses: 0.10 + 0.10 + 0.25 + 0.20 = 0.65 kg an arm, 1.3 kg in total.
  At q = 0 both arms hang straight down. The end-effector frames {left,right}_ee have their z
  axis along the forearm, pointing out of the hand; the camera of section 6.4 sits on right_ee.
-->
<robot name="dual_arm">
  <link name="base_link"/>

  <!-- ===================== left arm ===================== -->
  <link name="left_arm_base"/>
  <joint name="left_arm_mount" type="fixed">
    <parent link="base_link"/>
    <child link="left_arm_base"/>
    <origin xyz="0.15 0.15 -0.15" rpy="0 0 0"/>
  </joint>

  <link name="left_shoulder_pitch_link">
    <inertial>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="2.7e-05" ixy="0" ixz="0" iyy="2.7e-05" iyz="0" izz="2.7e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder length="0.04" radius="0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder length="0.04" radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="left_shoulder_pitch" type="revolute">
    <parent link="left_arm_base"/>
    <child link="left_shoulder_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.570796" upper="1.570796" effort="3.0" velocity="3.0"/>
  </joint>

  <link name="left_shoulder_roll_link">
    <inertial>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="2.7e-05" ixy="0" ixz="0" iyy="2.7e-05" iyz="0" izz="2.7e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder length="0.04" radius="0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder length="0.04" radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="left_shoulder_roll" type="revolute">
    <parent link="left_shoulder_pitch_link"/>
    <child link="left_shoulder_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523599" upper="2.094395" effort="3.0" velocity="3.0"/>
  </joint>

  <link name="left_upper_arm_link">
    <inertial>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="0.00133" ixy="0" ixz="0" iyy="0.00133" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder length="0.25" radius="0.015"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder length="0.25" radius="0.015"/></geometry>
    </collision>
  </link>
  <joint name="left_shoulder_yaw" type="revolute">
    <parent link="left_shoulder_roll_link"/>
    <child link="left_upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.570796" upper="1.570796" effort="3.0" velocity="3.0"/>
  </joint>

  <link name="left_forearm_link">
    <inertial>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.00106" ixy="0" ixz="0" iyy="0.00106" iyz="0" izz="8e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder length="0.25" radius="0.012"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder length="0.25" radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="left_elbow_pitch" type="revolute">
    <parent link="left_upper_arm_link"/>
    <child link="left_forearm_link"/>
    <origin xyz="0 0 -0.25" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.356194" upper="2.356194" effort="3.0" velocity="3.0"/>
  </joint>

  <!-- End effector: z axis is the outgoing direction along the forearm (eq. 39 uses e3). -->
  <link name="left_ee"/>
  <joint name="left_ee_joint" type="fixed">
    <parent link="left_forearm_link"/>
    <child link="left_ee"/>
    <origin xyz="0 0 -0.25" rpy="3.141593 0 0"/>
  </joint>


  <!-- ===================== right arm ===================== -->
  <link name="right_arm_base"/>
  <joint name="right_arm_mount" type="fixed">
    <parent link="base_link"/>
    <child link="right_arm_base"/>
    <origin xyz="0.15 -0.15 -0.15" rpy="0 0 0"/>
  </joint>

  <link name="right_shoulder_pitch_link">
    <inertial>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="2.7e-05" ixy="0" ixz="0" iyy="2.7e-05" iyz="0" izz="2.7e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder length="0.04" radius="0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder length="0.04" radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="right_shoulder_pitch" type="revolute">
    <parent link="right_arm_base"/>
    <child link="right_shoulder_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.570796" upper="1.570796" effort="3.0" velocity="3.0"/>
  </joint>

  <link name="right_shoulder_roll_link">
    <inertial>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="2.7e-05" ixy="0" ixz="0" iyy="2.7e-05" iyz="0" izz="2.7e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder length="0.04" radius="0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder length="0.04" radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="right_shoulder_roll" type="revolute">
    <parent link="right_shoulder_pitch_link"/>
    <child link="right_shoulder_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.523599" upper="2.094395" effort="3.0" velocity="3.0"/>
  </joint>

  <link name="right_upper_arm_link">
    <inertial>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="0.00133" ixy="0" ixz="0" iyy="0.00133" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder length="0.25" radius="0.015"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder length="0.25" radius="0.015"/></geometry>
    </collision>
  </link>
  <joint name="right_shoulder_yaw" type="revolute">
    <parent link="right_shoulder_roll_link"/>
    <child link="right_upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.570796" upper="1.570796" effort="3.0" velocity="3.0"/>
  </joint>

  <link name="right_forearm_link">
    <inertial>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.00106" ixy="0" ixz="0" iyy="0.00106" iyz="0" izz="8e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder length="0.25" radius="0.012"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder length="0.25" radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="right_elbow_pitch" type="revolute">
    <parent link="right_upper_arm_link"/>
    <child link="right_forearm_link"/>
    <origin xyz="0 0 -0.25" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.356194" upper="2.356194" effort="3.0" velocity="3.0"/>
  </joint>

  <!-- End effector: z axis is the outgoing direction along the forearm (eq. 39 uses e3). -->
  <link name="right_ee"/>
  <joint name="right_ee_joint" type="fixed">
    <parent link="right_forearm_link"/>
    <child link="right_ee"/>
    <origin xyz="0 0 -0.25" rpy="3.141593 0 0"/>
  </joint>

  <link name="right_camera"/>
  <joint name="right_camera_joint" type="fixed">
    <parent link="right_ee"/>
    <child link="right_camera"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
