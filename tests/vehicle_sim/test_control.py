"""The PX4 cascade in plain floats: thrust to attitude, attitude P, allocation and saturation,
position control limits, live parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerial_interfaces.frames import euler_zyx_to_quat, quat_to_euler_zyx, quat_to_matrix
from vehicle_sim.control import (
    ONE_G,
    AttitudeControl,
    ControlAllocator,
    PositionControl,
    RateControl,
    thrust_to_attitude,
)
from vehicle_sim.params import ParamStore

NAN = float("nan")


def test_level_thrust_gives_level_attitude_with_the_yaw_setpoint() -> None:
    q, thrust = thrust_to_attitude(0.0, 0.0, -0.49, 0.7)
    roll, pitch, yaw = quat_to_euler_zyx(q)
    np.testing.assert_allclose([roll, pitch, yaw, thrust], [0.0, 0.0, 0.7, 0.49], atol=1e-12)


@given(
    tx=st.floats(-0.5, 0.5), ty=st.floats(-0.5, 0.5), tz=st.floats(-1.0, -0.05),
    yaw=st.floats(-math.pi, math.pi),
)
@settings(max_examples=60, deadline=None)
def test_body_z_is_opposite_the_thrust_vector(tx: float, ty: float, tz: float, yaw: float) -> None:
    q, thrust = thrust_to_attitude(tx, ty, tz, yaw)
    r = quat_to_matrix(q)
    t = np.array([tx, ty, tz])
    np.testing.assert_allclose(r[:, 2], -t / np.linalg.norm(t), atol=1e-9)
    assert thrust == pytest.approx(np.linalg.norm(t))
    # body x lies in the vertical plane of the yaw setpoint (PX4's bodyzToAttitude)
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    assert abs(r[:, 0] @ y_c) < 1e-9
    assert r[:, 0] @ np.array([math.cos(yaw), math.sin(yaw), 0.0]) > 0.0


def test_attitude_p_for_small_errors_and_yaw_weight() -> None:
    params = ParamStore()
    ctrl = AttitudeControl(params)
    q = (1.0, 0.0, 0.0, 0.0)
    rates = ctrl.update(q, tuple(euler_zyx_to_quat(0.05, 0.0, 0.0)))
    np.testing.assert_allclose(rates, [params.get("MC_ROLL_P") * 0.05, 0.0, 0.0], rtol=1e-3,
                               atol=1e-9)
    rates = ctrl.update(q, tuple(euler_zyx_to_quat(0.0, -0.04, 0.0)))
    np.testing.assert_allclose(rates, [0.0, -params.get("MC_PITCH_P") * 0.04, 0.0], rtol=1e-3,
                               atol=1e-9)
    # pure yaw error: the yaw weight and the 1/weight gain compensation give MC_YAW_P * error
    rates = ctrl.update(q, tuple(euler_zyx_to_quat(0.0, 0.0, 0.1)))
    np.testing.assert_allclose(rates, [0.0, 0.0, params.get("MC_YAW_P") * 0.1], rtol=2e-3,
                               atol=1e-9)
    # rate limits (MC_*RATE_MAX)
    rates = ctrl.update(q, tuple(euler_zyx_to_quat(1.5, 0.0, 0.0)))
    assert rates[0] == pytest.approx(math.radians(params.get("MC_ROLLRATE_MAX")))
    params.set("MC_ROLLRATE_MAX", 90.0)  # read live
    rates = ctrl.update(q, tuple(euler_zyx_to_quat(1.5, 0.0, 0.0)))
    assert rates[0] == pytest.approx(math.radians(90.0))


def test_allocation_columns_and_signs() -> None:
    alloc = ControlAllocator()
    u = alloc.allocate(0.0, 0.0, 0.0, 0.49)
    np.testing.assert_allclose(u, [0.49] * 6)
    u = np.array(alloc.allocate(0.1, 0.0, 0.0, 0.5))
    # positive roll (right side down) needs more thrust on the left rotors m3, m4, m5
    assert u[3] > 0.5 and u[4] > 0.5 and u[5] > 0.5
    assert u[0] < 0.5 and u[1] < 0.5 and u[2] < 0.5
    u = np.array(alloc.allocate(0.0, 0.1, 0.0, 0.5))
    assert u[0] > 0.5 and u[5] > 0.5 and u[2] < 0.5 and u[3] < 0.5  # nose up: front rotors
    u = np.array(alloc.allocate(0.0, 0.0, 0.1, 0.5))
    np.testing.assert_allclose(u, [0.6, 0.4, 0.6, 0.4, 0.6, 0.4])  # CCW rotors m0, m2, m4
    np.testing.assert_allclose(alloc.achieved, (0.0, 0.0, 0.1), atol=1e-12)
    assert alloc.sat_pos == (False, False, False)


def test_saturation_keeps_outputs_in_range_and_flags_it() -> None:
    alloc = ControlAllocator()
    u = alloc.allocate(0.8, 0.0, 0.0, 0.9)
    assert min(u) >= 0.0 and max(u) <= 1.0
    assert alloc.achieved[0] > 0.2  # roll kept, thrust reduced to make room
    assert sum(u) / 6 < 0.9
    # yaw is the lowest priority: a huge yaw request does not cost roll
    u = alloc.allocate(0.3, 0.0, 5.0, 0.5)
    assert min(u) >= 0.0 and max(u) <= 1.0
    assert alloc.achieved[0] == pytest.approx(0.3, abs=1e-6)
    assert alloc.sat_pos[2] and not alloc.sat_neg[2]


@given(
    roll=st.floats(-3, 3), pitch=st.floats(-3, 3), yaw=st.floats(-3, 3), thrust=st.floats(0, 1)
)
@settings(max_examples=200, deadline=None)
def test_allocation_always_within_limits(roll: float, pitch: float, yaw: float,
                                         thrust: float) -> None:
    u = ControlAllocator().allocate(roll, pitch, yaw, thrust)
    assert all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in u)


def test_position_control_hover_trim_and_limits() -> None:
    params = ParamStore()
    pc = PositionControl(params)
    hover = params.get("MPC_THR_HOVER")
    thr = pc.update(0.02, (1.0, 2.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                    (1.0, 2.0, -5.0), (NAN, NAN, NAN), (NAN, NAN, NAN))
    np.testing.assert_allclose(thr, (0.0, 0.0, -hover), atol=1e-12)
    # a far position: velocity setpoint limited, tilt limited to MPC_TILTMAX_AIR
    pc.reset()
    thr = pc.update(0.02, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                    (100.0, 0.0, -5.0), (NAN, NAN, NAN), (NAN, NAN, NAN))
    assert pc.vel_sp[0] == pytest.approx(params.get("MPC_XY_VEL_MAX"))
    tilt = math.atan2(math.hypot(thr[0], thr[1]), -thr[2])
    assert tilt <= math.radians(params.get("MPC_TILTMAX_AIR")) + 1e-9
    assert thr[0] > 0.0
    # vertical limits
    pc.reset()
    pc.update(0.02, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
              (0.0, 0.0, -50.0), (NAN, NAN, NAN), (NAN, NAN, NAN), vel_max_up=1.5)
    assert pc.vel_sp[2] == pytest.approx(-1.5)
    pc.update(0.02, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
              (0.0, 0.0, 50.0), (NAN, NAN, NAN), (NAN, NAN, NAN))
    assert pc.vel_sp[2] == pytest.approx(params.get("MPC_Z_VEL_MAX_DN"))


def test_feed_forward_combinations_follow_px4() -> None:
    params = ParamStore()
    pc = PositionControl(params)
    # velocity only (position NaN): velocity setpoint = feed-forward
    pc.update(0.02, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
              (NAN, NAN, NAN), (1.0, -0.5, 0.2), (NAN, NAN, NAN))
    np.testing.assert_allclose(pc.vel_sp, (1.0, -0.5, 0.2))
    # position + velocity feed-forward: P term plus feed-forward
    pc.update(0.02, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
              (1.0, 0.0, -5.0), (0.5, 0.0, 0.0), (NAN, NAN, NAN))
    assert pc.vel_sp[0] == pytest.approx(params.get("MPC_XY_P") * 1.0 + 0.5)
    # acceleration only: the acceleration setpoint is the feed-forward, thrust tilts with it
    pc.reset()
    thr = pc.update(0.02, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                    (NAN, NAN, NAN), (NAN, NAN, NAN), (2.0, 0.0, 0.0))
    np.testing.assert_allclose(pc.acc_sp, (2.0, 0.0, 0.0))
    assert math.atan2(thr[0], -thr[2]) == pytest.approx(math.atan2(2.0, ONE_G), abs=1e-9)


def test_gains_are_read_live() -> None:
    params = ParamStore()
    pc = PositionControl(params)
    args = ((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, -5.0),
            (NAN, NAN, NAN), (NAN, NAN, NAN))
    pc.update(0.02, *args)
    v1 = pc.vel_sp[0]
    params.set("MPC_XY_P", 1.9)
    pc.update(0.02, *args)
    assert v1 == pytest.approx(0.95) and pc.vel_sp[0] == pytest.approx(1.9)


def test_rate_gains_are_read_live_through_the_cache() -> None:
    params = ParamStore()
    rc = RateControl(params)
    args = (0.002, (0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0), True,
            (False,) * 3, (False,) * 3)
    assert rc.update(*args)[0] == pytest.approx(0.015)  # MC_ROLLRATE_P 0.15 * 0.1 rad/s
    params.set("MC_ROLLRATE_P", 0.3)
    assert rc.update(*args)[0] == pytest.approx(0.03)
