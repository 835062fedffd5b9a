# yaml-language-server: $schema=mission.schema.json
#
# Section 6.5 of Di Lillo et al., "A Framework for Set-based Kinematic Control of Multi-robot
# Systems" (second aerial case study, Fig. 4): the left end effector follows a pose path in the
# world and the right one a position path in its arm base frame; the paths bring the end effectors
# toward each other, past the vehicle's mid-plane, so the virtual walls between the arms activate
# and hold them at the minimum distance to the end. `companion sim missions/aerial_case2.yaml`
# flies it through the whole stack.
name: aerial_case2
description: >
  Hexarotor with the dual arm (section 6.5): joint limits on the 8 arm joints, 4 virtual walls,
  global pose of the left end effector on a path, position of the right end effector on a path
  (its arm base frame, non-cooperative), centre of mass, manipulability. Both paths end past the
  vehicle's mid-plane, so both walls between the arms activate and hold each end effector 3 cm
  from it (6 cm apart) until the end; the IK runs on its references (ik.vehicle_pose).
source: >
  Paper: hierarchy and levels of section 6.5 (levels 1-6 explicit: Table 1 would merge joint
  limits with walls and centre of mass with manipulability); gains of Table 4, second case study
  (joint limits 2, walls 2.5, global position 35, global orientation 7, right end-effector
  position 35, centre of mass 1, manipulability 20); joint ranges of Table 2; the two walls
  between the arms are the same plane seen from each arm (section 6.5).
  Chosen here (the paper does not give them), searched on the kinematic model (the mission's IK
  in closed loop on its own state, which is what ik.vehicle_pose reference flies) for Fig. 4's
  claims, then confirmed in the whole stack (issue 13, docs/paper-reproduction.md): the initial
  arm joints; both paths (relative to the start, minimum jerk to their end at 11.7 s, then held
  to the end of the 30 s execution): the left one the world pose the left end effector would
  take if its joints went to (-2.8, 3.3, -107.9, -149.4) deg with the vehicle still, plus 1.5,
  6.8, 13.1 cm (north, east, down), past its shoulder-yaw and elbow limits and past the
  mid-plane (the vehicle serves what the held arm cannot: it moves 14-28 cm and yaws 72 deg
  over the hold); the right one the arm-base-frame position of its joints going
  to (-14.8, 3.2, 112.5, -68.2) deg plus -23.1, 9.9, 3.4 cm, past the mid-plane; ik.vehicle_pose
  reference (with the IK on the estimate the left pose, held by the wall, closes its gain-35 loop
  through the vehicle's lag: the wall toggled and the pose was lost, 89-352 mm); joint-limit
  thresholds (safety 5 deg, activation 10 deg inside Table 2's ranges); wall planes (y_V = 0
  between the arms, z_V = -0.10 m below the body; safety 3 cm, activation 6 cm), as
  companion.models.hierarchies; the altitude 1.5 m; base weight 1000 against 1 for the arm
  joints (section 5.2 penalises the base); 100 Hz control, 50 Hz setpoints.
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
  joints:           # rad (chosen here, see source): [-32.6, 79.8, -65.4, -82.9] and [-65.2, -14.0, -71.3, -61.1] deg
    left_shoulder_pitch: -0.5697
    left_shoulder_roll: 1.3934
    left_shoulder_yaw: -1.1406
    left_elbow_pitch: -1.4469
    right_shoulder_pitch: -1.1381
    right_shoulder_roll: -0.2449
    right_shoulder_yaw: -1.2445
    right_elbow_pitch: -1.0669

ik:
  vehicle_pose: reference   # the tasks on the integrated references, level (see source)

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
  left_path:                  # toward the right (east in NED), past the mid-plane: the world pose
    type: waypoints           # of a left-arm motion past its shoulder-yaw and elbow limits (see
    frame: world_ned          # source), reached at 11.7 s and held; the 4-DOF arm cannot turn
    relative: true            # and move this way at once: the vehicle takes the rest
    interpolation: min_jerk
    waypoints:
      - {t_s: 0.0, position: [0.0, 0.0, 0.0], orientation: {rpy_deg: [0, 0, 0]}}
      - {t_s: 11.7, position: [-0.2558, 0.4234, 0.0022], orientation: {rpy_deg: [-122.2677, 45.3276, 59.7525]}}
      - {t_s: 30.0, position: [-0.2558, 0.4234, 0.0022], orientation: {rpy_deg: [-122.2677, 45.3276, 59.7525]}}
  right_path:                 # toward the left (+y of the right arm base frame), past the mid-plane,
                              # and back and up: its wall holds it short of the end
    type: waypoints
    frame: right_arm_base
    relative: true
    interpolation: min_jerk
    waypoints:
      - {t_s: 0.0, position: [0.0, 0.0, 0.0]}
      - {t_s: 11.7, position: [-0.6278, 0.4053, -0.2236]}
      - {t_s: 30.0, position: [-0.6278, 0.4053, -0.2236]}

phases:
  - {type: takeoff, altitude_m: 1.5}
  - {type: move_to_start, position_ned: [0.0, 0.0, -1.5], yaw_deg: 0, max_speed_m_s: 0.5}
  - {type: execute, duration_s: 30}
  - {type: hold, duration_s: 2}
  - {type: land}

success:
  safety_thresholds_respected: true
