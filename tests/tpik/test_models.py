"""The two robot models: forward kinematics by hand, DH sanity, the paper's initial condition,
state layout, centre of mass, integration and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerial_interfaces.frames import euler_zyx_to_quat, quat_to_matrix
from companion.models import AerialConfiguration, ModelError, MovoConfiguration
from companion.models.movo import JACO2_DH, MOVO_ARM_MOUNTS


@pytest.fixture(scope="module")
def aerial() -> AerialConfiguration:
    return AerialConfiguration()


@pytest.fixture(scope="module")
def movo() -> MovoConfiguration:
    return MovoConfiguration()


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_aerial_layout(aerial):
    assert aerial.n == 14
    assert aerial.agent_names == ("base", "left_arm", "right_arm")
    assert aerial.agent_sizes == (6, 4, 4)
    assert aerial.state_names[:6] == ("x", "y", "z", "roll", "pitch", "yaw")
    assert aerial.controlled_indices.tolist() == [0, 1, 2, 5, 6, 7, 8, 9, 10, 11, 12, 13]
    assert aerial.uncontrolled_indices.tolist() == [3, 4]
    # Table 2 ranges on both arms.
    for side in ("left", "right"):
        lo = [math.degrees(aerial.state_lower[aerial.state_index(f"{side}_{j}")]) for j in
              ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch")]
        hi = [math.degrees(aerial.state_upper[aerial.state_index(f"{side}_{j}")]) for j in
              ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch")]
        np.testing.assert_allclose(lo, [-90, -30, -90, -135], atol=1e-4)
        np.testing.assert_allclose(hi, [90, 120, 90, 135], atol=1e-4)
    assert aerial.arm_mass_kg == pytest.approx(1.3)


def test_aerial_left_ee_forward_kinematics_by_hand(aerial):
    """left_ee = p_V + R_V (p_mount + Ry(q1) Rx(q2) Rz(q3) (-L e3 + Ry(q4) (-L e3)))."""
    q = [0.4, 0.3, -0.6, -1.1]
    p_v = np.array([1.0, -2.0, 3.0])
    roll, pitch, yaw = 0.1, -0.2, 0.7
    x = np.concatenate([p_v, [roll, pitch, yaw], q, [0.0, 0.0, 0.0, 0.0]])
    aerial.update(x)
    r_v = _rz(yaw) @ _ry(pitch) @ _rx(roll)
    ell = 0.25
    down = np.array([0.0, 0.0, -ell])
    r_shoulder = _ry(q[0]) @ _rx(q[1]) @ _rz(q[2])
    p_ee_v = np.array([0.15, 0.15, -0.15]) + r_shoulder @ (down + _ry(q[3]) @ down)
    slot = aerial.frame_slot("left_ee")
    np.testing.assert_allclose(aerial.positions[slot], p_v + r_v @ p_ee_v, atol=1e-6)
    # ee frame: z along the forearm, out of the hand (rotation pi about x at the wrist).
    r_ee = r_v @ r_shoulder @ _ry(q[3]) @ _rx(math.pi)
    np.testing.assert_allclose(aerial.rotations[slot], r_ee, atol=1e-6)
    np.testing.assert_allclose(aerial.vehicle_rotation, r_v, atol=1e-12)
    np.testing.assert_allclose(aerial.vehicle_rotation, quat_to_matrix(euler_zyx_to_quat(roll, pitch, yaw)), atol=1e-12)


def test_aerial_arms_hanging_centre_of_mass(aerial):
    """q = 0: both arms straight down; c^V = (0.15, 0, -0.15 - 0.10625 / 0.65) by hand."""
    aerial.update(np.zeros(14))
    np.testing.assert_allclose(aerial.com_vehicle, [0.15, 0.0, -0.15 - 0.10625 / 0.65], atol=1e-9)
    np.testing.assert_allclose(aerial.positions[aerial.frame_slot("left_ee")], [0.15, 0.15, -0.65], atol=1e-6)
    np.testing.assert_allclose(aerial.positions[aerial.frame_slot("right_ee")], [0.15, -0.15, -0.65], atol=1e-6)
    # CoM of the arms does not depend on the vehicle pose in F_V; its Jacobian has no base block.
    x = np.zeros(14)
    x[0:6] = [1.0, 2.0, 3.0, 0.2, 0.1, -1.0]
    aerial.update(x)
    np.testing.assert_allclose(aerial.com_vehicle, [0.15, 0.0, -0.15 - 0.10625 / 0.65], atol=1e-9)
    np.testing.assert_allclose(aerial.com_jacobian_vehicle[:, 0:6], 0.0)


def test_aerial_state_from_pose_round_trip(aerial):
    q = euler_zyx_to_quat(0.1, -0.3, 2.0)
    x = AerialConfiguration.state_from_pose([1, 2, 3], q, [0.1, 0.2, 0.3, 0.4], [0.5, 0.6, 0.7, 0.8])
    np.testing.assert_allclose(x[3:6], [0.1, -0.3, 2.0], atol=1e-12)
    np.testing.assert_allclose(x[6:], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8])
    with pytest.raises(ModelError, match="quaternion_wxyz"):
        AerialConfiguration.state_from_pose([1, 2, 3], [0, 0, 0, 0], [0] * 4, [0] * 4)
    with pytest.raises(ModelError, match="q_left_rad"):
        AerialConfiguration.state_from_pose([1, 2, 3], q, [0.0, math.nan, 0, 0], [0] * 4)


def _dh_chain(q):
    """Independent DH product: prod_i Rz(q_i) Tz(d_i) Rx(alpha_i), from DH frame 0."""
    t = np.eye(4)
    for qi, (alpha, d) in zip(q, JACO2_DH, strict=True):
        step = np.eye(4)
        step[:3, :3] = _rz(qi) @ _rx(alpha)
        step[:3, 3] = _rz(qi) @ np.array([0.0, 0.0, d])
        t = t @ step
    return t


def test_movo_dh_matches_pinocchio_and_candle(movo):
    rng = np.random.default_rng(5)
    p_mount, r_mount = MOVO_ARM_MOUNTS["left"]
    for trial in range(4):
        x = movo.initial_state()
        x[0:4] = [0.3, -0.2, 0.25, 0.4] if trial else [0.0, 0.0, 0.0, 0.0]
        q = rng.uniform(-3.0, 3.0, 7) if trial else np.array([0, math.pi, 0, math.pi, 0, math.pi, 0])
        x[4:11] = q
        movo.update(x)
        t_world_v = np.eye(4)
        t_world_v[:3, :3] = _rz(x[3])
        t_world_v[:3, 3] = x[0:3]
        t_v_base = np.eye(4)
        t_v_base[:3, :3] = r_mount
        t_v_base[:3, 3] = p_mount
        t_base_dh0 = np.eye(4)
        t_base_dh0[:3, :3] = _rx(math.pi)
        t = t_world_v @ t_v_base @ t_base_dh0 @ _dh_chain(q)
        slot = movo.frame_slot("left_ee")
        np.testing.assert_allclose(movo.positions[slot], t[:3, 3], atol=1e-9)
        np.testing.assert_allclose(movo.rotations[slot], t[:3, :3], atol=1e-9)
        if trial == 0:
            # Candle: straight along the base z axis (+y_V for the left arm), 1.2604 m, minus the
            # e2 = 9.8 mm lateral offset.
            base = p_mount
            np.testing.assert_allclose(movo.positions[slot], base + [0.0, 1.2604, -0.0098], atol=1e-9)


def test_movo_layout_and_limits(movo):
    assert movo.n == 18
    assert movo.agent_sizes == (4, 7, 7)
    assert movo.state_names[:4] == ("x", "y", "z_torso", "theta")
    assert movo.uncontrolled_indices.size == 0
    for side in ("left", "right"):
        for joint, (lo, hi) in ((2, (47, 313)), (4, (30, 330)), (6, (65, 295))):
            i = movo.state_index(f"{side}_joint_{joint}")
            assert math.degrees(movo.state_lower[i]) == pytest.approx(lo)
            assert math.degrees(movo.state_upper[i]) == pytest.approx(hi)
        for joint in (1, 3, 5, 7):
            assert not math.isfinite(movo.state_lower[movo.state_index(f"{side}_joint_{joint}")])


def test_movo_initial_condition_is_the_papers(movo):
    """Platform at [0 0 0.2]; left hand at [0.66 0.15 0.85] with Q = (0, -0.7071, 0.7071, 0);
    the right hand 0.40 m to its right, same orientation (the 40 cm tray)."""
    x = movo.initial_state()
    movo.update(x)
    np.testing.assert_allclose(movo.vehicle_position, [0.0, 0.0, 0.2])
    r_d = quat_to_matrix([0.0, -0.7071, 0.7071, 0.0])
    left, right = movo.frame_slot("left_ee"), movo.frame_slot("right_ee")
    np.testing.assert_allclose(movo.positions[left], [0.66, 0.15, 0.85], atol=1e-6)
    np.testing.assert_allclose(movo.rotations[left], r_d, atol=1e-4)
    np.testing.assert_allclose(movo.positions[right], [0.66, -0.25, 0.85], atol=1e-6)
    np.testing.assert_allclose(movo.rotations[right], r_d, atol=1e-4)
    inside = (x - movo.state_lower > 0.5) & (movo.state_upper - x > 0.5)
    assert inside[4:].all()


def test_movo_torso_lifts_the_arms(movo):
    x = movo.initial_state()
    movo.update(x)
    p0 = movo.positions[movo.frame_slot("right_ee")].copy()
    x[2] += 0.1
    movo.update(x)
    np.testing.assert_allclose(movo.positions[movo.frame_slot("right_ee")], p0 + [0, 0, 0.1], atol=1e-12)


def test_integrate_is_exact_in_the_papers_coordinates(aerial):
    x = aerial.nominal_state()
    zeta = np.linspace(-1.0, 1.0, 14)
    np.testing.assert_allclose(aerial.integrate(x, zeta, 0.01), x + 0.01 * zeta)
    with pytest.raises(ModelError, match="zeta"):
        aerial.integrate(x, np.full(14, math.nan), 0.01)
    with pytest.raises(ModelError, match="dt_s"):
        aerial.integrate(x, zeta, -1.0)


def test_closed_loop_pose_converges_through_the_floating_base(aerial):
    """zeta = J^+ A e integrated at 100 Hz: the global pose error of the left hand decays (checks
    that the Jacobian is in the coordinates integrate() uses)."""
    from companion.tpik.tasks import GlobalPoseTask

    x = aerial.nominal_state()
    aerial.update(x)
    task = GlobalPoseTask(aerial, "left_ee", gain=5.0)
    target = task.evaluate(aerial).value.copy()
    target[0:3] += [0.1, -0.05, 0.08]
    target[3:7] = euler_zyx_to_quat(0.2, -0.1, 0.3)
    task.set_reference(target)
    norms = []
    for _ in range(300):
        aerial.update(x)
        ev = task.evaluate(aerial)
        norms.append(float(np.linalg.norm(ev.error)))
        zeta = np.linalg.pinv(ev.jacobian) @ (task.gain @ ev.error)
        x = aerial.integrate(x, zeta, 0.01)
    # Position: de/dt = -A e; orientation: d eps/dt ~ -A/2 eps (quaternion error), t = 3 s.
    assert norms[-1] < 2.0 * math.exp(-2.5 * 3.0) * norms[0]
    aerial.update(x)
    assert float(np.linalg.norm(task.evaluate(aerial).error[0:3])) < 1e-5
    assert all(b <= a + 1e-12 for a, b in zip(norms, norms[1:], strict=False))


def test_bad_configuration_input(aerial, movo):
    x = aerial.nominal_state()
    x[3] = math.nan
    with pytest.raises(ModelError, match=r"field 'x' has non-finite entries \['roll'\]"):
        aerial.update(x)
    with pytest.raises(ModelError, match=r"shape \(13,\), expected \(14,\)"):
        aerial.update(np.zeros(13))
    y = movo.initial_state()
    y[7] = math.inf
    with pytest.raises(ModelError, match="left_joint_4"):
        movo.update(y)
    with pytest.raises(ModelError, match="unknown frame 'left_hand'; valid frames: .*left_ee"):
        aerial.frame_slot("left_hand")
    with pytest.raises(ModelError, match="unknown state variable 'elbow'; valid names: .*left_elbow_pitch"):
        aerial.state_index("elbow")
    with pytest.raises(ModelError, match="unknown arm"):
        movo.arm("middle_arm")
    # The configuration keeps the last good state; q is read-only.
    aerial.update(aerial.nominal_state())
    with pytest.raises(ValueError):
        aerial.x[0] = 1.0


def test_world_data_and_pinocchio_configuration_agree_with_the_tracked_frames(aerial, movo):
    """``config.data`` (world kinematics for logs/viewers) matches the composed world frames."""
    import pinocchio as pin

    rng = np.random.default_rng(21)
    for config in (aerial, movo):
        x = config.random_state(rng)
        config.update(x)
        data = config.data
        pin.updateFramePlacements(config.model, data)
        for name in ("left_ee", "right_ee"):
            slot = config.frame_slot(name)
            fid = config.model.getFrameId(name)
            np.testing.assert_allclose(data.oMf[fid].translation, config.positions[slot], atol=1e-12)
            np.testing.assert_allclose(data.oMf[fid].rotation, config.rotations[slot], atol=1e-12)
            pin.computeJointJacobians(config.model, data, config.pinocchio_configuration())
            j_pin = pin.getFrameJacobian(config.model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            # Arm columns are joint rates in both coordinates (pinocchio's nv equals n here).
            first_arm = config.agent_sizes[0]
            np.testing.assert_allclose(
                j_pin[:, first_arm:], config.jacobians[slot][:, first_arm:], atol=1e-12
            )
