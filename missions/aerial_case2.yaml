# yaml-language-server: $schema=mission.schema.json
#
# Section 6.5 of Di Lillo et al., "A Framework for Set-based Kinematic Control of Multi-robot
# Systems" (second aerial case study, Fig. 4): the left end effector follows a pose path in the
# world and the right one a position path in its arm base frame; the paths bring the end effectors
# toward each other until the virtual walls between the arms activate and hold them at the
# minimum distance. `companion sim missions/aerial_case2.yaml` flies it through the whole stack.
name: aerial_case2
description: >
  Hexarotor with the dual arm (section 6.5): joint limits on the 8 arm joints, 4 virtual walls,
  global pose of the left end effector on a path, position of the right end effector on a path
  (its arm base frame, non-cooperative), centre of mass, manipulability. Both paths cross the
  vehicle's mid-plane, so both walls between the arms activate and hold each end effector 3 cm
  from it (6 cm apart) until the paths move them back.
source: >
  Paper: hierarchy and levels of section 6.5 (levels 1-6 explicit: Table 1 would merge joint
  limits with walls and centre of mass with manipulability); gains of Table 4, second case study
  (joint limits 2, walls 2.5, global position 35, global orientation 7, right end-effector
  position 35, centre of mass 1, manipulability 20); joint ranges of Table 2; the two walls
  between the arms are the same plane seen from each arm (section 6.5).
  Chosen here (the paper does not give them): both paths (relative to the start: 25 cm toward
  the mid-plane in 8 s, held, back by 26 s; the left one with the orientation of an inward turn
  of the shoulder yaw, computed on the model) and the 30 s of execution; joint-limit thresholds
  (safety 5 deg, activation 10 deg inside Table 2's ranges); wall planes (y_V = 0 between the
  arms, z_V = -0.10 m below the body; safety 3 cm, activation 6 cm), as
  companion.models.hierarchies; the initial arm joints (AerialConfiguration.nominal_state());
  the altitude 1.5 m; base weight 1000 against 1 for the arm joints (section 5.2
  penalises the base; with 10 the global-pose loop closed through the simulated vehicle
  oscillates, see aerial_case1.yaml); 100 Hz control, 50 Hz
  setpoints.
platform: aerial_dual_arm

connection:
  mavlink_url: udpin://0.0.0.0:14540
  namespace: uav1

rates:
  control_hz: 100
  setpoint_hz: 50

weights:
  base: 1000        # x, y, z, yaw of the vehicle: strongly penalised (section 5.2; see source)
  left_arm: 1
  right_arm: 1

initial:
  joints:           # rad; AerialConfiguration.nominal_state(): elbows bent, forearms turned inward
    left_shoulder_pitch: -0.3
    left_shoulder_roll: 0.15
    left_shoulder_yaw: 0.3
    left_elbow_pitch: -1.2
    right_shoulder_pitch: -0.3
    right_shoulder_roll: 0.15
    right_shoulder_yaw: -0.3
    right_elbow_pitch: -1.2

tasks:
  # --- level 1, safety (eq. 20-22): the four joints of both arms (section 6.4 item 1), Table 4 gain 2.
  #     Ranges of Table 2; safety 5 deg inside, activation 10 deg inside (chosen here, as
  #     companion.models.hierarchies: JOINT_SAFETY_MARGIN_RAD + JOINT_ACTIVATION_MARGIN_RAD).
  - {type: joint_limit, name: left_shoulder_pitch_limit, joint: left_shoulder_pitch, gain: 2, priority: 1,
     thresholds: {lower_safety: -1.4835, lower_activation: -1.3963, upper_activation: 1.3963, upper_safety: 1.4835}}  # [-85, -80, 80, 85] deg
  - {type: joint_limit, name: left_shoulder_roll_limit, joint: left_shoulder_roll, gain: 2, priority: 1,
     thresholds: {lower_safety: -0.4363, lower_activation: -0.3491, upper_activation: 1.9199, upper_safety: 2.0071}}  # [-25, -20, 110, 115] deg
  - {type: joint_limit, name: left_shoulder_yaw_limit, joint: left_shoulder_yaw, gain: 2, priority: 1,
     thresholds: {lower_safety: -1.4835, lower_activation: -1.3963, upper_activation: 1.3963, upper_safety: 1.4835}}  # [-85, -80, 80, 85] deg
  - {type: joint_limit, name: left_elbow_pitch_limit, joint: left_elbow_pitch, gain: 2, priority: 1,
     thresholds: {lower_safety: -2.2689, lower_activation: -2.1817, upper_activation: 2.1817, upper_safety: 2.2689}}  # [-130, -125, 125, 130] deg
  - {type: joint_limit, name: right_shoulder_pitch_limit, joint: right_shoulder_pitch, gain: 2, priority: 1,
     thresholds: {lower_safety: -1.4835, lower_activation: -1.3963, upper_activation: 1.3963, upper_safety: 1.4835}}  # [-85, -80, 80, 85] deg
  - {type: joint_limit, name: right_shoulder_roll_limit, joint: right_shoulder_roll, gain: 2, priority: 1,
     thresholds: {lower_safety: -0.4363, lower_activation: -0.3491, upper_activation: 1.9199, upper_safety: 2.0071}}  # [-25, -20, 110, 115] deg
  - {type: joint_limit, name: right_shoulder_yaw_limit, joint: right_shoulder_yaw, gain: 2, priority: 1,
     thresholds: {lower_safety: -1.4835, lower_activation: -1.3963, upper_activation: 1.3963, upper_safety: 1.4835}}  # [-85, -80, 80, 85] deg
  - {type: joint_limit, name: right_elbow_pitch_limit, joint: right_elbow_pitch, gain: 2, priority: 1,
     thresholds: {lower_safety: -2.2689, lower_activation: -2.1817, upper_activation: 2.1817, upper_safety: 2.2689}}  # [-130, -125, 125, 130] deg
  # --- level 2, safety (eq. 23-26), Table 4 gain 2.5 (section 6.4 item 2; planes as
  #     companion.models.hierarchies.aerial_walls, chosen here): between the arms the vehicle's
  #     x-z mid-plane y_V = 0 (y = -0.15 m in the left arm base frame, +0.15 m in the right one),
  #     normals toward each arm's own side; between arms and vehicle the plane z_V = -0.10 m
  #     (z = +0.05 m in both arm base frames, the bottom of the body), normal down. Each end
  #     effector kept 3 cm from its wall (safety), activation at 6 cm.
  - {type: virtual_wall, name: wall_between_arms_left, arm: left, gain: 2.5, priority: 2,
     p1: [0, -0.15, 0], p2: [0, -0.15, 0.1], p3: [0.1, -0.15, 0], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_between_arms_right, arm: right, gain: 2.5, priority: 2,
     p1: [0, 0.15, 0], p2: [0.1, 0.15, 0], p3: [0, 0.15, 0.1], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_vehicle_left, arm: left, gain: 2.5, priority: 2,
     p1: [0, 0, 0.05], p2: [0, 0.1, 0.05], p3: [0.1, 0, 0.05], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  - {type: virtual_wall, name: wall_vehicle_right, arm: right, gain: 2.5, priority: 2,
     p1: [0, 0, 0.05], p2: [0, 0.1, 0.05], p3: [0.1, 0, 0.05], thresholds: {lower_safety: 0.03, lower_activation: 0.06}}
  # --- level 3, operational (eq. 27-31): global pose of the left end effector on `left_path`
  - type: global_pose
    name: left_ee_global_pose
    priority: 3
    ee: left
    reference: left_path
    gains: {position: 35, orientation: 7}
  # --- level 4, operational: position of the right end effector on `right_path` (its arm base
  #     frame: non-cooperative, eq. 32's position rows)
  - {type: ee_position, name: right_ee_position, priority: 4, ee: right, reference: right_path, gain: 35}
  # --- level 5, optimization (eq. 49-52): centre of mass of the arms over the vehicle's
  - {type: center_of_mass, name: center_of_mass, priority: 5, gain: 1}
  # --- level 6, optimization (eq. 43-45): manipulability, maximised
  - {type: manipulability, name: manipulability, priority: 6, gain: 20}

trajectories:
  left_path:                  # toward the right (east in NED), past the mid-plane: the pose the
    type: waypoints           # left end effector takes when its shoulder yaw turns from 0.3 to
    frame: world_ned          # -0.9 rad (the 4-DOF arm cannot move sideways at a fixed
    relative: true            # orientation, so the path turns the end effector as the arm would)
    interpolation: min_jerk
    waypoints:
      - {t_s: 0.0, position: [0.0, 0.0, 0.0], orientation: {rpy_deg: [0, 0, 0]}}
      - {t_s: 8.0, position: [-0.063, 0.249, 0.059], orientation: {rpy_deg: [11.1, -18.4, 63.9]}}
      - {t_s: 18.0, position: [-0.063, 0.249, 0.059], orientation: {rpy_deg: [11.1, -18.4, 63.9]}}
      - {t_s: 26.0, position: [0.0, 0.0, 0.0], orientation: {rpy_deg: [0, 0, 0]}}
  right_path:                 # toward the left (+y of the right arm base frame), past the mid-plane
    type: waypoints
    frame: right_arm_base
    relative: true
    interpolation: min_jerk
    waypoints:
      - {t_s: 0.0, position: [0.0, 0.0, 0.0]}
      - {t_s: 8.0, position: [0.05, 0.25, 0.0]}
      - {t_s: 18.0, position: [0.05, 0.25, 0.0]}
      - {t_s: 26.0, position: [0.0, 0.0, 0.0]}

phases:
  - {type: takeoff, altitude_m: 1.5}
  - {type: move_to_start, position_ned: [0.0, 0.0, -1.5], yaw_deg: 0, max_speed_m_s: 0.5}
  - {type: execute, duration_s: 30}
  - {type: hold, duration_s: 2}
  - {type: land}

success:
  safety_thresholds_respected: true
