"""Reference trajectories: boundary conditions, continuity at waypoints, velocities and angular
velocities against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerial_interfaces.frames import euler_zyx_to_quat, quat_multiply
from companion.missions.trajectories import (
    AnchoredTrajectory,
    CircleTrajectory,
    TrajectoryError,
    WaypointTrajectory,
    min_jerk_scaling,
)

H = 1e-6


def _fd(traj, t: float, attr: str) -> np.ndarray:
    a = getattr(traj.evaluate(t + H), attr)
    b = getattr(traj.evaluate(t - H), attr)
    return (a - b) / (2 * H)


def _random_waypoints(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    times = np.cumsum(rng.uniform(0.5, 3.0, size=n)) - 0.5
    times[0] = 0.0
    return times, rng.uniform(-1.0, 1.0, size=(n, 3))


def test_two_point_min_jerk_is_the_classical_profile() -> None:
    p0, p1 = np.array([0.0, 1.0, -2.0]), np.array([1.0, -1.0, 0.5])
    tr = WaypointTrajectory([1.0, 4.0], [p0, p1])
    for tau in np.linspace(0, 1, 11):
        s, ds, dds = min_jerk_scaling(tau)
        sample = tr.evaluate(1.0 + 3.0 * tau)
        np.testing.assert_allclose(sample.position, p0 + (p1 - p0) * s, atol=1e-12)
        np.testing.assert_allclose(sample.velocity, (p1 - p0) * ds / 3.0, atol=1e-12)
        np.testing.assert_allclose(sample.acceleration, (p1 - p0) * dds / 9.0, atol=1e-12)
    # rest at both ends, peak speed 1.875 |dp| / T at mid-time
    for t in (1.0, 4.0, 0.0, 9.0):
        np.testing.assert_allclose(tr.evaluate(t).velocity, 0.0, atol=1e-12)
        np.testing.assert_allclose(tr.evaluate(t).acceleration, 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.evaluate(2.5).velocity, 1.875 * (p1 - p0) / 3.0, atol=1e-12)
    np.testing.assert_allclose(tr.evaluate(0.0).position, p0)
    np.testing.assert_allclose(tr.evaluate(9.0).position, p1)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 6))
def test_min_jerk_passes_waypoints_continuously(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    times, pts = _random_waypoints(rng, n)
    tr = WaypointTrajectory(times, pts, interpolation="min_jerk")
    for i, ti in enumerate(times):
        np.testing.assert_allclose(tr.evaluate(ti).position, pts[i], atol=1e-12)
        lo, hi = tr.evaluate(ti - 1e-9), tr.evaluate(ti + 1e-9)
        np.testing.assert_allclose(lo.position, hi.position, atol=1e-7)
        np.testing.assert_allclose(lo.velocity, hi.velocity, atol=1e-6)
        np.testing.assert_allclose(lo.acceleration, hi.acceleration, atol=1e-5)
    for t in rng.uniform(times[0] + 0.01, times[-1] - 0.01, size=10):
        s = tr.evaluate(t)
        np.testing.assert_allclose(s.velocity, _fd(tr, t, "position"), atol=1e-6)
        np.testing.assert_allclose(s.acceleration, _fd(tr, t, "velocity"), atol=1e-5)


def test_min_jerk_does_not_overshoot_a_turning_waypoint() -> None:
    tr = WaypointTrajectory([0, 1, 2], [[0, 0, 0], [1, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(tr.evaluate(1.0).velocity, 0.0, atol=1e-12)
    xs = [tr.evaluate(t).position[0] for t in np.linspace(0, 2, 201)]
    assert max(xs) <= 1.0 + 1e-12


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 6))
def test_linear_blend_boundaries_continuity_and_velocity(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    times, pts = _random_waypoints(rng, n)
    tr = WaypointTrajectory(times, pts, interpolation="linear_blend")
    tb = tr.blend_s
    np.testing.assert_allclose(tr.evaluate(times[0]).position, pts[0], atol=1e-12)
    np.testing.assert_allclose(tr.evaluate(times[-1]).position, pts[-1], atol=1e-9)
    np.testing.assert_allclose(tr.evaluate(times[0]).velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.evaluate(times[-1] - 1e-12).velocity, 0.0, atol=1e-9)
    for t in rng.uniform(times[0] + 0.01, times[-1] - 0.01, size=20):
        np.testing.assert_allclose(tr.evaluate(t).velocity, _fd(tr, t, "position"), atol=1e-6)
    # velocity is continuous everywhere (sample densely, bounded jumps by |a| dt)
    ts = np.linspace(times[0], times[-1], 1001)
    v = np.array([tr.evaluate(t).velocity for t in ts])
    a_max = max(np.abs(tr.evaluate(t).acceleration).max() for t in ts)
    assert np.abs(np.diff(v, axis=0)).max() <= a_max * (ts[1] - ts[0]) + 1e-9
    # interior segments are straight at the segment velocity between the blends
    for k in range(1, n - 2):
        mid = 0.5 * (times[k] + times[k + 1])
        if times[k + 1] - times[k] > tb:
            np.testing.assert_allclose(
                tr.evaluate(mid).velocity, (pts[k + 1] - pts[k]) / (times[k + 1] - times[k]), atol=1e-9
            )


def test_linear_blend_on_a_straight_line_passes_the_waypoint_exactly() -> None:
    tr = WaypointTrajectory([0, 2, 4], [[0, 0, 0], [1, 0, 0], [2, 0, 0]], interpolation="linear_blend", blend_s=0.5)
    np.testing.assert_allclose(tr.evaluate(2.0).position, [1, 0, 0], atol=1e-12)
    # the cruise speed after a 0.5 s blend from rest: (1 m) / (2 s - 0.25 s)
    np.testing.assert_allclose(tr.evaluate(1.0).velocity, [1 / 1.75, 0, 0], atol=1e-12)


def test_linear_blend_rejects_overlapping_blends() -> None:
    with pytest.raises(TrajectoryError, match=r"blend_s: 2 s is too long for segment 0 .*allowed at most 0.666667 s"):
        WaypointTrajectory([0, 1, 2], [[0, 0, 0], [1, 0, 0], [2, 0, 0]], interpolation="linear_blend", blend_s=2.0)


def test_waypoints_reject_non_increasing_times() -> None:
    with pytest.raises(TrajectoryError, match=r"waypoints\[2\].t_s"):
        WaypointTrajectory([0, 1, 1], np.zeros((3, 3)))


def test_circle_radius_speed_and_smooth_start() -> None:
    c = CircleTrajectory([1.0, 2.0, -1.0], 0.3, 4.0, start_angle_rad=0.5, plane="xy", start_s=1.0, ramp_s=2.0)
    np.testing.assert_allclose(c.evaluate(0.0).position, [1 + 0.3 * math.cos(0.5), 2 + 0.3 * math.sin(0.5), -1])
    np.testing.assert_allclose(c.evaluate(1.0).velocity, 0.0, atol=1e-12)
    for t in np.linspace(0.0, 10.0, 41):
        s = c.evaluate(t)
        np.testing.assert_allclose(np.linalg.norm(s.position[:2] - [1, 2]), 0.3, atol=1e-12)
        np.testing.assert_allclose(s.position[2], -1.0)
        if t > 0:
            np.testing.assert_allclose(s.velocity, _fd(c, t, "position"), atol=1e-6)
            np.testing.assert_allclose(s.acceleration, _fd(c, t, "velocity"), atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(c.evaluate(5.0).velocity), 2 * math.pi * 0.3 / 4.0, atol=1e-12)


def test_circle_about_an_axis_stays_in_its_plane() -> None:
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    c = CircleTrajectory([0, 0, 0], 0.5, -3.0, axis=axis)
    for t in np.linspace(0, 3, 13):
        p = c.evaluate(t).position
        np.testing.assert_allclose(np.dot(p, axis), 0.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(p), 0.5, atol=1e-12)
    # negative period: rotation is clockwise about the axis
    p0, p1 = c.evaluate(0.0).position, c.evaluate(0.1).position
    assert np.dot(np.cross(p0, p1), axis) < 0


def _omega_fd(tr, t: float) -> np.ndarray:
    q1, q0 = tr.evaluate(t + H).quaternion_wxyz, tr.evaluate(t - H).quaternion_wxyz
    if np.dot(q1, q0) < 0:
        q1 = -q1
    qd = (q1 - q0) / (2 * H)
    q = tr.evaluate(t).quaternion_wxyz
    qc = np.array([q[0], -q[1], -q[2], -q[3]])
    return 2.0 * quat_multiply(qd, qc)[1:]  # world-frame angular velocity


def test_orientation_slerp_with_min_jerk_timing() -> None:
    rng = np.random.default_rng(3)
    quats = [euler_zyx_to_quat(*rng.uniform(-1.5, 1.5, 3)) for _ in range(4)]
    times = [0.0, 2.0, 3.5, 6.0]
    tr = WaypointTrajectory(times, rng.uniform(-1, 1, (4, 3)), quats)
    for ti, q in zip(times, quats, strict=True):
        qs = tr.evaluate(ti).quaternion_wxyz
        np.testing.assert_allclose(abs(np.dot(qs, q)), 1.0, atol=1e-12)  # q and -q are one rotation
        np.testing.assert_allclose(tr.evaluate(ti).angular_velocity, 0.0, atol=1e-12)
    for t in rng.uniform(0.01, 5.99, 15):
        s = tr.evaluate(t)
        np.testing.assert_allclose(np.linalg.norm(s.quaternion_wxyz), 1.0, atol=1e-12)
        np.testing.assert_allclose(s.angular_velocity, _omega_fd(tr, t), atol=1e-5)


def test_anchored_trajectory_offsets_position_and_orientation() -> None:
    base = WaypointTrajectory([0, 1], [[0, 0, 0], [0.1, 0, 0]], [[1, 0, 0, 0], euler_zyx_to_quat(0, 0, 0.3)])
    q0 = euler_zyx_to_quat(0.1, 0.2, 0.0)
    a = AnchoredTrajectory(base, [1.0, 2.0, 3.0], q0)
    np.testing.assert_allclose(a.evaluate(0.0).position, [1, 2, 3])
    np.testing.assert_allclose(a.evaluate(1.0).position, [1.1, 2, 3])
    np.testing.assert_allclose(a.evaluate(0.0).quaternion_wxyz, q0, atol=1e-12)
    np.testing.assert_allclose(a.evaluate(1.0).quaternion_wxyz, quat_multiply(euler_zyx_to_quat(0, 0, 0.3), q0), atol=1e-12)
    np.testing.assert_allclose(a.evaluate(0.4).angular_velocity, _omega_fd(a, 0.4), atol=1e-5)
