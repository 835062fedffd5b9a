"""The servo model against its own limits (in-process, seeded and property-based)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerial_interfaces.arm_protocol import HOME_POSITION_RAD, joint_limits
from arms.servo import ServoChain, ServoParams

P = ServoParams()
LIM = joint_limits("right")
LOWER = np.array([x.lower_rad for x in LIM])
UPPER = np.array([x.upper_rad for x in LIM])
VMAX = np.array([x.velocity_rad_s for x in LIM])


def chain(q0=None) -> ServoChain:
    return ServoChain(LIM, P, HOME_POSITION_RAD["right"] if q0 is None else q0)


def run(c: ServoChain, duration: float, dt: float = 0.001):
    q, v = [], []
    for _ in range(round(duration / dt)):
        c.step(dt)
        q.append(c.true_position_rad)
        v.append(c.true_velocity_rad_s)
    return np.array(q), np.array(v)


command = st.tuples(
    st.lists(st.floats(-4.0, 4.0), min_size=4, max_size=4),
    st.none() | st.lists(st.floats(-6.0, 6.0), min_size=4, max_size=4),
    st.floats(0.001, 0.3),
)


@settings(max_examples=150, deadline=None)
@given(commands=st.lists(command, min_size=1, max_size=12), stuck=st.none() | st.integers(0, 3))
def test_never_past_the_stops_nor_the_speed_and_acceleration_bounds(commands, stuck):
    c = chain()
    if stuck is not None:
        c.set_stuck(stuck)
    q_prev, v_prev = np.array(c.true_position_rad), np.array(c.true_velocity_rad_s)
    for position, velocity, duration in commands:
        clamped = c.set_reference(position, velocity)
        expect = (np.array(position) < LOWER) | (np.array(position) > UPPER)
        if velocity is not None:
            expect |= np.abs(velocity) > VMAX
        assert clamped == tuple(expect)
        assert np.all(np.array(c.reference_rad) >= LOWER) and np.all(np.array(c.reference_rad) <= UPPER)
        for _ in range(max(1, round(duration / 0.01))):
            c.step(0.01)
            q, v = np.array(c.true_position_rad), np.array(c.true_velocity_rad_s)
            assert np.all(q >= LOWER) and np.all(q <= UPPER)
            assert np.all(np.abs(v) <= VMAX + 1e-9)
            # |a| <= a_max everywhere: the angle limits brake the joint before it meets a stop
            assert np.all(np.abs(v - v_prev) <= P.max_acceleration_rad_s2 * 0.01 + 1e-9)
            meas = np.array(c.measured_position_rad())
            assert np.all(meas >= LOWER) and np.all(meas <= UPPER)
            assert np.all(np.abs(meas - q) <= P.encoder_resolution_rad / 2 + 1e-12)
            if stuck is not None:
                assert q[stuck] == q_prev[stuck] and v[stuck] == 0.0
            q_prev, v_prev = q, v


@pytest.mark.parametrize("distance", [0.05, 0.3, 1.0, 2.5])
def test_step_response(distance):
    q0 = np.array([-1.2, -0.5, -1.3, -1.0])
    c = chain(q0)
    target = q0 + distance
    c.set_reference(target)
    q, v = run(c, 2.0)
    # no overshoot, settles to the target, within the minimum time of an a_max/v_max trapezoid + lag
    assert np.max(q - target) <= 1e-4
    np.testing.assert_allclose(q[-1], target, atol=1e-5)
    t_min = (distance / VMAX[0] + VMAX[0] / P.max_acceleration_rad_s2
             if distance > VMAX[0] ** 2 / P.max_acceleration_rad_s2 else 2 * math.sqrt(distance / P.max_acceleration_rad_s2))
    outside = np.nonzero(np.any(np.abs(q - target) > 0.0015, axis=1))[0]
    settle = (outside[-1] + 1) * 0.001
    assert t_min - 1e-3 <= settle <= t_min + 0.1, (settle, t_min)
    if distance > 1.0:
        np.testing.assert_allclose(np.abs(v).max(), VMAX[0], atol=1e-6)  # cruises at the rating


def test_ramp_with_feed_forward_tracks_without_lag():
    c = chain(np.zeros(4))
    rate = np.array([0.5, 0.8, -0.5, 1.5])
    t = 0.0
    errors = []
    for _ in range(150):  # 1.5 s of a 100 Hz reference stream with velocity feed-forward
        c.set_reference(rate * t, rate)
        c.step(0.01)
        t += 0.01
        errors.append(np.array(c.true_position_rad) - rate * t)
    errors = np.array(errors)
    # after the start transient the only lag left is the half period of the 100 Hz reference hold
    np.testing.assert_allclose(errors[50:], np.broadcast_to(-rate * 0.005, errors[50:].shape), atol=1e-3)
    np.testing.assert_allclose(c.true_velocity_rad_s, rate, rtol=0.03)


def test_hold_stops_within_braking_distance():
    c = chain(np.zeros(4))
    c.set_reference(UPPER, [2.0] * 4)
    run(c, 0.15)
    v0 = np.array(c.true_velocity_rad_s)
    q0 = np.array(c.true_position_rad)
    c.hold()
    q, v = run(c, 0.6)
    np.testing.assert_allclose(v[-1], 0.0, atol=1e-6)
    travel = q[-1] - q0
    np.testing.assert_allclose(travel, v0 * np.abs(v0) / (2 * P.max_acceleration_rad_s2), atol=0.01)


def test_stepping_granularity_does_not_change_the_response():
    a, b = chain(), chain()
    for c in (a, b):
        c.set_reference([1.0, 0.3, -0.7, 2.0])
    for _ in range(40):
        a.step(0.01)
    b.step(0.4)
    np.testing.assert_allclose(a.true_position_rad, b.true_position_rad, atol=1e-12)
    np.testing.assert_allclose(a.true_velocity_rad_s, b.true_velocity_rad_s, atol=1e-12)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="substep_s"):
        ServoParams(substep_s=0.05)
    with pytest.raises(ValueError, match="max_acceleration_rad_s2"):
        ServoParams(max_acceleration_rad_s2=0.0)
    with pytest.raises(ValueError, match="latency_s"):
        ServoParams(latency_s=float("nan"))
    with pytest.raises(ValueError, match="duration"):
        chain().step(-1.0)
