"""Offboard setpoint types with PX4's semantics: velocity, yaw rate, acceleration feed-forward,
attitude (started before arming, as PX4's MAVSDK test), body rates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerial_interfaces.frames import euler_zyx_to_quat, quat_to_euler_zyx
from tests.vehicle_sim import airborne_sim
from vehicle_sim.commander import (
    MAIN_MODE_OFFBOARD,
    AttitudeSetpoint,
    MavResult,
    OffboardSetpoint,
)
from vehicle_sim.control import yaw_of
from vehicle_sim.vehicle import VehicleSim


def _stream(sim: VehicleSim, sp, seconds: float) -> None:
    for _ in range(int(round(seconds / 0.05))):
        assert sim.commander.offboard_setpoint(sp).result == MavResult.ACCEPTED
        sim.run_for(0.05)


def _enter_offboard(sim: VehicleSim, sp) -> None:
    assert sim.commander.offboard_setpoint(sp).result == MavResult.ACCEPTED
    assert sim.commander.set_mode(MAIN_MODE_OFFBOARD, 0).result == MavResult.ACCEPTED


def test_velocity_setpoint_and_yaw_rate() -> None:
    sim = airborne_sim(3.0, seed=51)
    sp = OffboardSetpoint(velocity_ned=(1.0, -0.5, 0.0), yaw_rate_rad_s=0.3)
    _enter_offboard(sim, sp)
    _stream(sim, sp, 4.0)
    yaw0 = yaw_of(sim.truth().quaternion_wxyz)
    _stream(sim, sp, 2.0)
    np.testing.assert_allclose(sim.truth().velocity_ned, (1.0, -0.5, 0.0), atol=0.1)
    dyaw = (yaw_of(sim.truth().quaternion_wxyz) - yaw0 + math.pi) % (2 * math.pi) - math.pi
    assert dyaw == pytest.approx(0.6, abs=0.06)


def test_position_with_velocity_feed_forward_tracks_a_moving_point() -> None:
    sim = airborne_sim(3.0, seed=52)
    start = np.array(sim.truth().position_ned)
    t0 = sim.time_s
    v = np.array([0.8, 0.4, 0.0])

    def sp_at(t: float) -> OffboardSetpoint:
        return OffboardSetpoint(position_ned=tuple(start + v * (t - t0)), velocity_ned=tuple(v),
                                yaw_rad=0.0)

    _enter_offboard(sim, sp_at(sim.time_s))
    errs = []
    for _ in range(200):  # 10 s
        sim.commander.offboard_setpoint(sp_at(sim.time_s))
        sim.run_for(0.05)
        errs.append(np.linalg.norm(np.array(sim.truth().position_ned)
                                   - np.array(sp_at(sim.time_s).position_ned)))
    # with the feed-forward the steady tracking error is small (P alone would lag v / MPC_XY_P)
    assert max(errs[100:]) < 0.15


def test_acceleration_feed_forward_tilts_the_vehicle() -> None:
    sim = airborne_sim(3.0, seed=53)
    here = sim.truth().position_ned
    sp = OffboardSetpoint(position_ned=(None, None, here[2]), velocity_ned=None,
                          acceleration_ned=(1.5, None, None), yaw_rad=0.0)
    _enter_offboard(sim, sp)
    _stream(sim, sp, 1.0)
    _, pitch, _ = quat_to_euler_zyx(sim.truth().quaternion_wxyz)
    assert pitch == pytest.approx(-math.atan2(1.5, 9.80665), abs=0.04)  # nose down to go north
    assert sim.truth().velocity_ned[0] > 1.0
    assert abs(sim.truth().position_ned[2] - here[2]) < 0.2


def test_attitude_offboard_started_before_arming() -> None:
    sim = VehicleSim(seed=54)
    sim.run_for(1.2)
    c = sim.commander
    level = AttitudeSetpoint(quaternion_wxyz=(1.0, 0.0, 0.0, 0.0), thrust=0.0)
    _enter_offboard(sim, level)
    _stream(sim, level, 0.5)
    assert c.mode_name == "OFFBOARD" and not c.armed
    assert c.arm().result == MavResult.ACCEPTED
    climb = AttitudeSetpoint(quaternion_wxyz=(1.0, 0.0, 0.0, 0.0), thrust=0.6)
    _stream(sim, climb, 3.0)
    assert sim.truth().position_ned[2] < -2.0 and sim.truth().velocity_ned[2] < -0.5
    assert not c.landed
    # 10 deg roll at slightly more than hover thrust: the vehicle accelerates east
    q = tuple(euler_zyx_to_quat(math.radians(10.0), 0.0, 0.0))
    tilt = AttitudeSetpoint(quaternion_wxyz=q, thrust=0.5)
    _stream(sim, tilt, 1.5)
    roll, _, _ = quat_to_euler_zyx(sim.truth().quaternion_wxyz)
    assert roll == pytest.approx(math.radians(10.0), abs=math.radians(1.5))
    assert sim.truth().velocity_ned[1] > 1.0


def test_body_rate_setpoint() -> None:
    sim = airborne_sim(5.0, seed=55)
    sp = AttitudeSetpoint(body_rates_frd=(0.0, 0.0, 0.5), thrust=0.49)
    _enter_offboard(sim, sp)
    _stream(sim, sp, 2.0)
    np.testing.assert_allclose(sim.truth().angular_velocity_frd, (0.0, 0.0, 0.5), atol=0.05)
    # back to position hold: the companion takes over again
    hold = OffboardSetpoint(position_ned=sim.estimate().position_ned, yaw_rad=0.0)
    _stream(sim, hold, 6.0)
    assert np.linalg.norm(sim.truth().angular_velocity_frd) < 0.05
