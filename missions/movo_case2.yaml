# yaml-language-server: $schema=mission.schema.json
#
# Section 7.2 of Di Lillo et al., "A Framework for Set-based Kinematic Control of Multi-robot
# Systems": as section 7.1 (movo_case1.yaml) plus the base configuration optimization of eq. 54,
# which moves the base behind the tray. `companion sim missions/movo_case2.yaml` runs it on the
# in-process kinematic simulation; tests/paper/ judges the log.
name: movo_case2
description: >
  Kinova Movo, safety + operational + optimization tasks (section 7.2, Fig. 8b, 10): the
  hierarchy of section 7.1 (joint limits on joints 2, 4, 6 of both arms, 12 virtual walls,
  relative pose held, global pose of the left hand to a constant target behind the robot) plus
  the base configuration optimization: the base 0.7 m behind the mid-point of the hands and
  aligned with it. Expected (paper): the optimization error vanishes and every safety task is
  inactive at the end (a natural posture).
source: >
  Paper: hierarchy and levels of section 7.2; base optimization of eq. 46-48 with the selection
  of eq. 54 (L_p = [[1 0 0], [0 1 0]], L_o = [0 0 1]), desired L_p p_V^A = [-0.7, 0] m and
  theta^A = 0, F_A at the mid-point of the hands (Fig. 9), gain 0.8 (Table 5); gains of Table 5
  (joint limits 1.5, walls 1.2,
  relative position 3, relative orientation 4, global position 0.3, global orientation 0.7);
  initial condition of section 7 (platform at [0 0 0.2], left hand at [0.66 0.15 0.85] m with
  quaternion (w, x, y, z) = (0, -0.7071, 0.7071, 0), 40 cm tray: the right hand 0.40 m to its
  right with the same orientation). Chosen here: the joint angles solving it: the right arm
  as companion.models.movo.initial_state(), the left arm another point of its self-motion
  (same hand pose within 1e-5 m, shoulder lift joint 2 at 272 deg instead of 278 deg, found by
  least squares): from initial_state()'s left arm the transient drives left joint 2 onto its
  upper limit and the paper's release rule keeps it there in both cases; target orientation -90 deg about the world y axis from
  the initial one, q = (0.5, -0.5, 0.5, -0.5); relative pose reference = initial.
  Chosen here (the paper does not give them): the target position [-0.55, 0.15, 1.05] m (behind
  the robot, 0.2 m above the initial height, as movo_case1.yaml); joint-limit thresholds (safety 5 deg, activation 10 deg inside
  Kinova's ranges); the wall box x in [-0.30, 0.70], y in [-0.45, 0.45], z in [-0.25, 0.55] m in
  each arm base frame (safety 3 cm, activation 6 cm inside); weights 10 on the base x, y, theta and 1000 on
  the torso against 1 for the arm joints (section 5.2 penalises the base; the torso's 0.6 m
  stroke has no safety task in the paper's hierarchy, so it is kept almost still: with weight 10
  it reaches its lower end stop and the global pose stalls); 100 Hz; 40 s of execution; the kinematic plant's
  first-order velocity tracking (0.3 s base, 0.05 s joints).
platform: movo

rates:
  control_hz: 100

weights:
  base: [10, 10, 1000, 10]   # x, y, torso z, theta: the base penalised (section 5.2), the torso most (see source)
  left_arm: 1
  right_arm: 1

initial:
  base: {position_m: [0.0, 0.0, 0.2], yaw_deg: 0}     # section 7: p_V,ini = [0 0 0.2]
  joints:           # rad; left hand at [0.66 0.15 0.85] m, right hand 0.40 m to its right (left: a self-motion of initial_state(), see source)
    left_joint_1: 0.284573684
    left_joint_2: 4.754587852
    left_joint_3: 3.102454634
    left_joint_4: 4.077295290
    left_joint_5: -1.310696781
    left_joint_6: 1.443810317
    left_joint_7: 2.559725314
    right_joint_1: 2.50058189
    right_joint_2: 1.609568759
    right_joint_3: 0.768343007
    right_joint_4: 4.282790599
    right_joint_5: 0.65686165
    right_joint_6: 1.815574431
    right_joint_7: 0.854411722

tasks:
  # --- level 1, safety (eq. 20-22): joints 2, 4, 6 of each Jaco2 (section 7.1 item 1); Table 5 gain 1.5.
  #     Kinova ranges [47, 313], [30, 330], [65, 295] deg; safety 5 deg inside, activation 10 deg inside (chosen here).
  - {type: joint_limit, name: left_joint_2_limit, joint: left_joint_2, gain: 1.5, priority: 1,
     thresholds: {lower_safety: 0.9076, lower_activation: 0.9948, upper_activation: 5.2883, upper_safety: 5.3756}}  # [52, 57, 303, 308] deg
  - {type: joint_limit, name: left_joint_4_limit, joint: left_joint_4, gain: 1.5, priority: 1,
     thresholds: {lower_safety: 0.6109, lower_activation: 0.6981, upper_activation: 5.5851, upper_safety: 5.6723}}  # [35, 40, 320, 325] deg
  - {type: joint_limit, name: left_joint_6_limit, joint: left_joint_6, gain: 1.5, priority: 1,
     thresholds: {lower_safety: 1.2217, lower_activation: 1.309, upper_activation: 4.9742, upper_safety: 5.0615}}  # [70, 75, 285, 290] deg
  - {type: joint_limit, name: right_joint_2_limit, joint: right_joint_2, gain: 1.5, priority: 1,
     thresholds: {lower_safety: 0.9076, lower_activation: 0.9948, upper_activation: 5.2883, upper_safety: 5.3756}}  # [52, 57, 303, 308] deg
  - {type: joint_limit, name: right_joint_4_limit, joint: right_joint_4, gain: 1.5, priority: 1,
     thresholds: {lower_safety: 0.6109, lower_activation: 0.6981, upper_activation: 5.5851, upper_safety: 5.6723}}  # [35, 40, 320, 325] deg
  - {type: joint_limit, name: right_joint_6_limit, joint: right_joint_6, gain: 1.5, priority: 1,
     thresholds: {lower_safety: 1.2217, lower_activation: 1.309, upper_activation: 4.9742, upper_safety: 5.0615}}  # [70, 75, 285, 290] deg
  # --- level 2, safety (eq. 23-26): a box around each arm base (section 7.1 item 2), arm base frame,
  #     x in [-0.30, 0.70], y in [-0.45, 0.45], z in [-0.25, 0.55] m, inward normals (chosen here,
  #     companion.models.hierarchies.MOVO_WALL_BOX_M); safety 3 cm, activation 6 cm; Table 5 gain 1.2.
  - {type: virtual_wall, name: wall_left_x_min, arm: left, gain: 1.2, priority: 2,
     p1: [-0.3, 0, 0], p2: [-0.3, 0.1, 0], p3: [-0.3, 0, 0.1], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_left_x_max, arm: left, gain: 1.2, priority: 2,
     p1: [0.7, 0, 0], p2: [0.7, 0, 0.1], p3: [0.7, 0.1, 0], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_left_y_min, arm: left, gain: 1.2, priority: 2,
     p1: [0, -0.45, 0], p2: [0, -0.45, 0.1], p3: [0.1, -0.45, 0], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_left_y_max, arm: left, gain: 1.2, priority: 2,
     p1: [0, 0.45, 0], p2: [0.1, 0.45, 0], p3: [0, 0.45, 0.1], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_left_z_min, arm: left, gain: 1.2, priority: 2,
     p1: [0, 0, -0.25], p2: [0.1, 0, -0.25], p3: [0, 0.1, -0.25], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_left_z_max, arm: left, gain: 1.2, priority: 2,
     p1: [0, 0, 0.55], p2: [0, 0.1, 0.55], p3: [0.1, 0, 0.55], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_right_x_min, arm: right, gain: 1.2, priority: 2,
     p1: [-0.3, 0, 0], p2: [-0.3, 0.1, 0], p3: [-0.3, 0, 0.1], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_right_x_max, arm: right, gain: 1.2, priority: 2,
     p1: [0.7, 0, 0], p2: [0.7, 0, 0.1], p3: [0.7, 0.1, 0], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_right_y_min, arm: right, gain: 1.2, priority: 2,
     p1: [0, -0.45, 0], p2: [0, -0.45, 0.1], p3: [0.1, -0.45, 0], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_right_y_max, arm: right, gain: 1.2, priority: 2,
     p1: [0, 0.45, 0], p2: [0.1, 0.45, 0], p3: [0, 0.45, 0.1], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_right_z_min, arm: right, gain: 1.2, priority: 2,
     p1: [0, 0, -0.25], p2: [0.1, 0, -0.25], p3: [0, 0.1, -0.25], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_right_z_max, arm: right, gain: 1.2, priority: 2,
     p1: [0, 0, 0.55], p2: [0, 0.1, 0.55], p3: [0.1, 0, 0.55], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  # --- level 3, operational (eq. 35-38): relative pose of the hands, reference = initial (section 7)
  - type: relative_pose
    name: relative_pose
    priority: 3
    reference: initial
    gains: {position: 3, orientation: 4}
  # --- level 4, operational (eq. 27-31): global pose of the left hand, constant target (Fig. 6)
  - type: global_pose
    name: global_pose
    priority: 4
    ee: left
    reference:
      frame: world_nwu
      position: [-0.55, 0.15, 1.05]
      orientation: {quaternion_wxyz: [0.5, -0.5, 0.5, -0.5]}
    gains: {position: 0.3, orientation: 0.7}
  # --- level 5, optimization (eq. 46-48, 54): base configuration in the frame F_A at the mid-point
  #     of the hands (section 7.2): L_p = [[1 0 0], [0 1 0]], L_o = [0 0 1], desired L_p p_V^A =
  #     [-0.7, 0] m and theta^A = 0; Table 5 gain 0.8
  - type: base_optimization
    name: base_optimization
    priority: 5
    select_position: [x, y]
    select_orientation: [yaw]
    desired_position_m: [-0.7, 0.0]
    desired_orientation_deg: [0.0]
    gain: 0.8

phases:
  - {type: execute, duration_s: 40}

success:
  tracking:
    - {task: relative_pose, max_error_norm: 0.02, after_s: 0.0}
    - {task: global_pose, max_error_norm: 0.01, after_s: 30.0}
    - {task: base_optimization, max_error_norm: 0.01, after_s: 30.0}
  safety_thresholds_respected: true
