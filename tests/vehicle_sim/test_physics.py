"""MuJoCo model of the aerial manipulator: kinematics against Pinocchio, mass, rotors, contact."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from aerial_interfaces.description import dual_arm_urdf_path
from aerial_interfaces.frames import quat_to_euler_zyx
from vehicle_sim.model import (
    ARM_HOME_POSITION_RAD,
    ARM_JOINTS,
    ARM_PREFIX,
    BODY_MASS_KG,
    GEAR_HEIGHT_M,
    KM_M,
    MAX_THRUST_N,
    MOTOR_TAU_S,
    ROTOR_ARM_M,
    ROTOR_DIRECTIONS_FRD,
    build_model,
)
from vehicle_sim.physics import Physics
from vehicle_sim.vehicle import VehicleSim


def _relative_pose(ph: Physics, side: str) -> tuple[np.ndarray, np.ndarray]:
    p_b, r_b = ph.body_pose_world()
    p_e, r_e = ph.ee_pose_world(side)
    return r_b.T @ (p_e - p_b), r_b.T @ r_e


def test_mujoco_fk_matches_pinocchio_on_random_configurations() -> None:
    pmodel = pin.buildModelFromUrdf(str(dual_arm_urdf_path()))
    pdata = pmodel.createData()
    ph = Physics()
    rng = np.random.default_rng(1234)
    m = ph.model
    for _ in range(25):
        q_pin = pin.neutral(pmodel)
        # a random body pose in the world: FK relative to the body must not depend on it
        ph.data.qpos[0:3] = rng.uniform(-3.0, 3.0, 3)
        quat = rng.normal(size=4)
        ph.data.qpos[3:7] = quat / np.linalg.norm(quat)
        for side, joints in ARM_JOINTS.items():
            for jname, qadr in zip(joints, ph.info.arm_qpos[side], strict=True):
                jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, ARM_PREFIX + jname)
                lo, hi = m.jnt_range[jid]
                v = rng.uniform(lo, hi)
                ph.data.qpos[qadr] = v
                q_pin[pmodel.joints[pmodel.getJointId(jname)].idx_q] = v
        mujoco.mj_kinematics(m, ph.data)
        pin.forwardKinematics(pmodel, pdata, q_pin)
        pin.updateFramePlacements(pmodel, pdata)
        for side in ARM_JOINTS:
            p_mj, r_mj = _relative_pose(ph, side)
            oMf = pdata.oMf[pmodel.getFrameId(f"{side}_ee")]
            np.testing.assert_allclose(p_mj, oMf.translation, atol=1e-6)
            np.testing.assert_allclose(r_mj, oMf.rotation, atol=1e-6)


def test_mass_inertia_and_rotor_geometry() -> None:
    model, info = build_model()
    assert info.total_mass_kg == pytest.approx(9.0, abs=1e-9)  # Table 3
    assert model.body_mass[info.body_id] == pytest.approx(BODY_MASS_KG)
    np.testing.assert_allclose(model.body_inertia[info.body_id], [0.30, 0.30, 0.52])
    for i, (dx, dy) in enumerate(ROTOR_DIRECTIONS_FRD):
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"rotor{i}")
        x, y, _ = model.site_pos[sid]
        np.testing.assert_allclose([x, -y], [ROTOR_ARM_M * dx, ROTOR_ARM_M * dy], atol=1e-12)
    # SIH numbering: clockwise from front-right 30 deg
    angles = [math.degrees(math.atan2(dy, dx)) for dx, dy in ROTOR_DIRECTIONS_FRD]
    np.testing.assert_allclose(angles, [30, 90, 150, -150, -90, -30], atol=1e-9)


def test_motor_first_order_lag() -> None:
    ph = Physics()
    ph.set_body_pose((0.0, 0.0, -50.0))
    ph.model.opt.gravity[:] = 0.0
    ph.set_motor_commands([1.0] * 6)
    steps = int(round(MOTOR_TAU_S / ph.dt_s))
    ph.step(steps)
    np.testing.assert_allclose(ph.motor_states, [1.0 - math.exp(-1.0)] * 6, rtol=1e-3)
    ph.step(steps * 4)
    np.testing.assert_allclose(ph.motor_states, [1.0 - math.exp(-5.0)] * 6, rtol=1e-3)


def _free_physics(u: float) -> Physics:
    ph = Physics()
    ph.set_body_pose((0.0, 0.0, -50.0))
    ph.data.act[:6] = u
    return ph


def test_thrust_and_torques_act_on_the_body() -> None:
    # collective: six rotors at u give 6 * MAX_THRUST_N * u up (NED -z) on the 9 kg vehicle
    u = 0.6
    ph = _free_physics(u)
    ph.set_motor_commands([u] * 6)
    ph.step(10)
    # the centre of mass of the whole vehicle obeys m a = F, whatever the arms do inside
    mujoco.mj_forward(ph.model, ph.data)  # cvel of the current state
    mujoco.mj_subtreeVel(ph.model, ph.data)
    a_com_up = ph.data.subtree_linvel[ph.info.body_id][2] / ph.time_s
    assert a_com_up == pytest.approx(6 * MAX_THRUST_N * u / 9.0 - 9.80665, abs=0.02)

    # roll: more thrust on m1 (right) rolls left (negative roll rate, FRD)
    ph = _free_physics(0.5)
    cmd = [0.5] * 6
    cmd[1] = 1.0
    ph.data.act[1] = 1.0
    ph.set_motor_commands(cmd)
    ph.step(20)
    assert ph.angular_velocity_frd()[0] < -0.05
    # pitch: more thrust on the front rotors m0, m5 pitches nose up (positive, FRD)
    ph = _free_physics(0.5)
    cmd = [0.5] * 6
    cmd[0] = cmd[5] = 0.8
    ph.data.act[0] = ph.data.act[5] = 0.8
    ph.set_motor_commands(cmd)
    ph.step(20)
    assert ph.angular_velocity_frd()[1] > 0.05
    # yaw: the counter-clockwise rotors m0, m2, m4 turn the body clockwise (positive yaw, FRD)
    ph = _free_physics(0.5)
    cmd = [0.7, 0.3, 0.7, 0.3, 0.7, 0.3]
    ph.data.act[:6] = cmd
    ph.set_motor_commands(cmd)
    ph.step(50)
    r = ph.angular_velocity_frd()[2]
    expected_torque = 3 * KM_M * MAX_THRUST_N * 0.4
    assert r > 0.0
    # magnitude: r ~ torque / Izz * t with Izz between the body's 0.52 and 1.0 kg m^2
    assert expected_torque / 1.0 * 0.05 < r < expected_torque / 0.52 * 0.05


def test_vehicle_rests_on_its_landing_gear_with_the_arms_clear_of_the_ground() -> None:
    sim = VehicleSim(seed=0)
    sim.run_for(2.0)
    tr = sim.truth()
    # local NED origin where the body rests at the start (PX4's EKF origin): z = 0 on the ground
    np.testing.assert_allclose(tr.position_ned, (0.0, 0.0, 0.0), atol=2e-3)
    np.testing.assert_allclose(sim.physics.body_pose_world()[0], (0.0, 0.0, GEAR_HEIGHT_M),
                               atol=2e-3)
    np.testing.assert_allclose(tr.velocity_ned, (0.0, 0.0, 0.0), atol=1e-3)
    for side in ARM_JOINTS:
        np.testing.assert_allclose(sim.arm_joint_positions(side), ARM_HOME_POSITION_RAD[side],
                                   atol=0.03)
        p_ee, _ = sim.physics.ee_pose_world(side)
        assert p_ee[2] > 0.15  # well above the floor (z up)
    assert sim.physics.in_ground_contact()


def test_arm_reaction_reaches_the_body() -> None:
    # In zero gravity a moving arm must turn the free-floating body the other way
    # (conservation of angular momentum), and shift it (the centre of mass stays put).
    ph = Physics()
    ph.model.opt.gravity[:] = 0.0
    ph.set_body_pose((0.0, 0.0, -5.0))
    # swing the left arm down: shoulder roll +90 -> 0 deg, a rotation about -x (FLU)
    ph.set_arm_targets("left", [0.0, 0.0, 0.0, 0.0])
    com0 = ph.data.subtree_com[ph.info.body_id].copy()
    ph.step(1000)
    roll_flu, _, _ = quat_to_euler_zyx(ph.data.qpos[3:7])
    assert roll_flu > 0.02  # the body turned the other way about +x
    # the centre of mass stays (to the integrator's momentum drift) while the body moves
    np.testing.assert_allclose(ph.data.subtree_com[ph.info.body_id], com0, atol=1e-3)
    assert np.linalg.norm(ph.data.qpos[0:3] - np.array([0.0, 0.0, 5.0 + GEAR_HEIGHT_M])) > 5e-3


def test_arm_targets_validation_and_non_finite_ignored() -> None:
    sim = VehicleSim(seed=0)
    before = sim.physics.arm_targets("left")
    sim.set_arm_joint_targets("left", [float("nan"), float("inf"), 0.3, None])  # type: ignore[list-item]
    after = sim.physics.arm_targets("left")
    assert after[0] == before[0] and after[1] == before[1] and after[3] == before[3]
    assert after[2] == pytest.approx(0.3)
    with pytest.raises(ValueError, match="arm side must be one of"):
        sim.set_arm_joint_targets("middle", [0.0] * 4)
    with pytest.raises(ValueError, match="4 joint positions expected"):
        sim.set_arm_joint_targets("left", [0.0] * 3)
    sim.set_arm_joint_targets("right", [5.0, 5.0, 5.0, 5.0])  # clipped to the URDF ranges
    np.testing.assert_allclose(sim.physics.arm_targets("right"),
                               [1.570796, 2.094395, 1.570796, 2.356194], atol=1e-6)


@pytest.mark.parametrize("rate", [999.0, 1250.0, float("nan")])
def test_physics_rate_is_validated(rate: float) -> None:
    with pytest.raises(ValueError, match="physics_rate_hz"):
        VehicleSim(physics_rate_hz=rate)


def test_runs_at_2khz() -> None:
    sim = VehicleSim(physics_rate_hz=2000.0)
    sim.step(2000)
    assert sim.time_s == pytest.approx(1.0)


def test_model_steps_under_random_controls_without_mujoco_warnings() -> None:
    # as mujoco_menagerie checks its models: pseudo-random controls, no warning, finite state
    ph = Physics()
    rng = np.random.default_rng(99)
    for _ in range(100):
        ph.set_motor_commands(rng.uniform(0.0, 1.0, 6))
        for side in ARM_JOINTS:
            ph.set_arm_targets(side, rng.uniform(-2.5, 2.5, 4))
        ph.step(10)
    assert all(int(w.number) == 0 for w in ph.data.warning)
    assert np.isfinite(ph.data.qpos).all() and np.isfinite(ph.data.qvel).all()
    assert ph.time_s == pytest.approx(1.0)
