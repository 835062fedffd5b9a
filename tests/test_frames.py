"""Frame conversions: the one module every process converts through."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aerial_interfaces import frames

angles = st.floats(min_value=-3.1, max_value=3.1, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(angles, st.floats(-1.5, 1.5), angles)
def test_attitude_round_trip_and_matrix_agreement(roll, pitch, yaw):
    q_ned = frames.euler_zyx_to_quat(roll, pitch, yaw)
    q_nwu = frames.quat_ned_frd_to_nwu_flu(q_ned)
    R_expected = frames.FLIP @ frames.quat_to_matrix(q_ned) @ frames.FLIP
    np.testing.assert_allclose(frames.quat_to_matrix(q_nwu), R_expected, atol=1e-12)
    back = frames.quat_nwu_flu_to_ned_frd(q_nwu)
    # q and -q are the same rotation
    assert min(np.linalg.norm(back - q_ned), np.linalg.norm(back + q_ned)) < 1e-12
    r2, p2, y2 = frames.quat_to_euler_zyx(q_ned)
    np.testing.assert_allclose([frames.wrap_pi(r2 - roll), p2 - pitch, frames.wrap_pi(y2 - yaw)], 0, atol=1e-9)
    # NWU yaw is the negated NED yaw
    _, _, yaw_nwu = frames.quat_to_euler_zyx(q_nwu)
    np.testing.assert_allclose(frames.wrap_pi(yaw_nwu - frames.yaw_ned_to_nwu(yaw)), 0, atol=1e-9)


def test_positions_and_matrix_to_quat():
    np.testing.assert_allclose(frames.ned_to_nwu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    np.testing.assert_allclose(frames.ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(frames.matrix_to_quat(frames.quat_to_matrix(q)), q, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(angles, st.floats(-1.5, 1.5), angles)
def test_euler_flip_matches_quaternion_flip(roll, pitch, yaw):
    q_ned = frames.euler_zyx_to_quat(roll, pitch, yaw)
    r, p, y = frames.euler_ned_frd_to_nwu_flu(roll, pitch, yaw)
    q_nwu = frames.euler_zyx_to_quat(r, p, y)
    np.testing.assert_allclose(frames.quat_to_matrix(q_nwu), frames.quat_to_matrix(frames.quat_ned_frd_to_nwu_flu(q_ned)), atol=1e-12)


def test_world_quaternion_flip_only_changes_the_world_frame():
    rng = np.random.default_rng(5)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    R = frames.quat_to_matrix(q)
    np.testing.assert_allclose(frames.quat_to_matrix(frames.world_quat_ned_to_nwu(q)), frames.FLIP @ R, atol=1e-12)
