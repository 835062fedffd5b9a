# yaml-language-server: $schema=mission.schema.json
#
# Section 6.4 of Di Lillo et al., "A Framework for Set-based Kinematic Control of Multi-robot
# Systems" (first aerial case study, Fig. 3): the left end effector follows a path in the world
# while the camera on the right end effector keeps it in view. `companion sim
# missions/aerial_case1.yaml` flies it through the whole stack (vehicle-sim, arms-emulator,
# MAVLink, Zenoh); tests/paper/ judges the log.
name: aerial_case1
description: >
  Hexarotor with the dual arm (section 6.4): joint limits on the 8 arm joints, 4 virtual walls
  (between the arms, between arms and vehicle), global pose of the left end effector on a path,
  field of view of the right camera toward the left end effector, centre of mass, manipulability.
  The path sweeps the left end effector to the left and forward; the right arm, whose camera
  looks across the body at it, holds its shoulder yaw and elbow pitch on their limits (two
  right-arm joint limits, as in Fig. 3) while no wall and no left-arm limit activates.
source: >
  Paper: hierarchy and levels of section 6.4 (levels 1-6 given explicitly: Table 1 would merge
  joint limits with walls and centre of mass with manipulability); gains of Table 4 (joint limits
  2, walls 2.5, global position 35, global orientation 7, field of view 0.6, centre of mass 1,
  manipulability 20); joint ranges of Table 2; the camera axis e3 of the right end effector
  (eq. 39) and the direction to the left end effector as its target (eq. 41).
  Chosen here (the paper does not give them): the path (relative to where the left end effector
  is when execution starts), its timing and the 30 s of execution; joint-limit thresholds (safety
  5 deg, activation 10 deg inside Table 2's ranges); wall planes (y_V = 0 between the arms,
  z_V = -0.10 m below the body; safety 3 cm, activation 6 cm), as
  companion.models.hierarchies; the initial arm joints (searched offline on the kinematic model
  in closed loop, then confirmed by flights of the whole stack: the right arm's camera 15 deg
  from the left end effector, its shoulder yaw and elbow close to their upper and lower limits
  so that keeping the left end effector in view drives both onto them, its end effector well
  clear of the walls; the left arm far from its limits); the altitude 1.5 m; base weight 1000 against 1 for the arm
  joints (section 5.2 penalises the base heuristically; with 10 the tight global-pose loop closed
  through the simulated vehicle, which tracks its setpoints with a lag the kinematic IK does not
  model, oscillates at 20 deg of tilt and 0.3 m of error; with 1000 the arms do the motion and
  compensate the vehicle's measured motion); 100 Hz control, 50 Hz setpoints.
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
  joints:           # rad; reached from the take-off pose (shoulder roll 90 deg) during move_to_start.
    # Searched offline on the kinematic model (closed loop of this hierarchy), then confirmed in
    # the full stack: the right camera 15 deg from the left end effector, the right shoulder yaw
    # 13 deg and the elbow 5 deg from their activation thresholds (the camera has to look across
    # the body, which drives both onto their limits), its end effector 12 cm from the wall
    # between the arms; the left arm 50 deg or more inside every activation threshold.
    left_shoulder_pitch: -0.059
    left_shoulder_roll: 0.704
    left_shoulder_yaw: 0.166
    left_elbow_pitch: -0.872
    right_shoulder_pitch: -1.23
    right_shoulder_roll: 0.886
    right_shoulder_yaw: -1.177
    right_elbow_pitch: 2.091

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
  # --- level 4, operational (eq. 39-42): the right camera's axis e3 toward the left end effector
  - {type: field_of_view, name: right_camera_fov, priority: 4, camera: right, target: left, gain: 0.6}
  # --- level 5, optimization (eq. 49-52): centre of mass of the arms over the vehicle's
  - {type: center_of_mass, name: center_of_mass, priority: 5, gain: 1}
  # --- level 6, optimization (eq. 43-45): manipulability, maximised
  - {type: manipulability, name: manipulability, priority: 6, gain: 20}

trajectories:
  left_path:
    type: waypoints
    frame: world_ned
    relative: true            # offsets (m, NED: north, east, down) from the start pose
    interpolation: min_jerk
    waypoints:
      - {t_s: 0.0, position: [0.0, 0.0, 0.0], orientation: {rpy_deg: [0, 0, 0]}}
      - {t_s: 8.0, position: [0.10, -0.10, 0.0], orientation: {rpy_deg: [0, 0, 0]}}
      - {t_s: 16.0, position: [0.15, -0.20, -0.05], orientation: {rpy_deg: [0, 0, 0]}}
      - {t_s: 26.0, position: [0.05, -0.05, 0.0], orientation: {rpy_deg: [0, 0, 0]}}

phases:
  - {type: takeoff, altitude_m: 1.5}
  - {type: move_to_start, position_ned: [0.0, 0.0, -1.5], yaw_deg: 0, max_speed_m_s: 0.5}
  - {type: execute, duration_s: 30}
  - {type: hold, duration_s: 2}
  - {type: land}

success:
  tracking:
    - {task: left_ee_global_pose, max_error_norm: 0.05, after_s: 1.0}
    - {task: right_camera_fov, max_error_norm: 0.3, after_s: 10.0}
  safety_thresholds_respected: true
