"""Reference trajectories of the mission tasks: timed waypoints and circles.

Every trajectory is a function of the mission time ``t`` in seconds (``t = 0`` at the start of the
execute phase that uses it) and returns a :class:`TrajectorySample`: position (m), velocity (m/s)
and acceleration (m/s^2) in the trajectory's frame, and, when the trajectory carries an
orientation, the quaternion (w, x, y, z) of the target frame in that frame and its angular
velocity (rad/s, expressed in the trajectory's frame). These are the sigma_d and sigma_dot_d of the
CLIK law (paper, eq. 3).

Interpolations:

* ``min_jerk``: a quintic per segment with position, velocity and acceleration continuous at every
  waypoint. The end points are at rest; an interior waypoint is passed with the average of the
  slopes of its two segments (per axis, zero where the slopes change sign, so the path does not
  overshoot a waypoint) and zero acceleration. With two waypoints this is the classical
  rest-to-rest minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 (Flash and Hogan, 1985).
* ``linear_blend``: straight segments at constant velocity joined by parabolic blends of duration
  ``blend_s`` (constant acceleration), centred on each interior waypoint; the first blend starts at
  rest at the first waypoint, the last one ends at rest on the last waypoint, at their times.
  Interior waypoints are passed at a distance |dv| blend_s / 8 at their corners, as with every
  linear-with-parabolic-blends profile through via points; position and velocity are continuous.
* Orientation: spherical linear interpolation between consecutive waypoint orientations with the
  minimum-jerk time scaling of the segment, so the angular velocity is zero at every waypoint.

Before the first waypoint the trajectory holds the first one; after the last, the last one.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from aerial_interfaces.frames import quat_multiply, quat_to_matrix
from companion.errors import CompanionError

__all__ = [
    "TrajectoryError",
    "TrajectorySample",
    "Trajectory",
    "ConstantPose",
    "WaypointTrajectory",
    "CircleTrajectory",
    "AnchoredTrajectory",
    "min_jerk_scaling",
    "quat_slerp",
]

Vec = NDArray[np.float64]


class TrajectoryError(CompanionError, ValueError):
    """A trajectory definition is invalid; the message names the field and what is allowed."""


@dataclass(frozen=True)
class TrajectorySample:
    """One sample of a reference.

    position: (3,) m; velocity: (3,) m/s; acceleration: (3,) m/s^2, all in the trajectory frame.
    quaternion_wxyz: (4,) orientation of the target frame in the trajectory frame, or None.
    angular_velocity: (3,) rad/s in the trajectory frame, or None (when no orientation).
    """

    position: Vec
    velocity: Vec
    acceleration: Vec
    quaternion_wxyz: Vec | None = None
    angular_velocity: Vec | None = None


def min_jerk_scaling(tau: float) -> tuple[float, float, float]:
    """Rest-to-rest minimum-jerk time scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5.

    Returns (s, ds/dtau, d2s/dtau2), with tau clamped to [0, 1].
    """
    tau = min(max(tau, 0.0), 1.0)
    t2 = tau * tau
    t3 = t2 * tau
    s = t3 * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


def _normalize_quat(q: ArrayLike, what: str) -> Vec:
    a = np.asarray(q, dtype=float).reshape(-1)
    if a.shape != (4,) or not np.all(np.isfinite(a)):
        raise TrajectoryError(f"{what}: a quaternion_wxyz needs 4 finite numbers, got {a.tolist()}")
    n = float(np.linalg.norm(a))
    if n < 1e-9:
        raise TrajectoryError(f"{what}: quaternion_wxyz must not be zero")
    return a / n


def _quat_conj(q: Vec) -> Vec:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def _quat_log(q: Vec) -> tuple[Vec, float]:
    """Unit axis and angle (rad, in [0, pi]) of a unit quaternion, taking the short way."""
    if q[0] < 0.0:
        q = -q
    v = q[1:]
    s = float(np.linalg.norm(v))
    angle = 2.0 * math.atan2(s, float(q[0]))
    if s < 1e-12:
        return np.array([1.0, 0.0, 0.0]), 0.0
    return v / s, angle


def _quat_from_axis_angle(axis: Vec, angle: float) -> Vec:
    h = 0.5 * angle
    return np.concatenate(([math.cos(h)], math.sin(h) * axis))


def quat_slerp(q0: ArrayLike, q1: ArrayLike, s: float) -> Vec:
    """Spherical linear interpolation between unit quaternions (w, x, y, z), the short way."""
    a = _normalize_quat(q0, "slerp q0")
    b = _normalize_quat(q1, "slerp q1")
    axis, angle = _quat_log(quat_multiply(_quat_conj(a), b))
    return quat_multiply(a, _quat_from_axis_angle(axis, s * angle))


class Trajectory:
    """Base of the references. ``frame`` names the frame the samples are expressed in."""

    frame: str = "world_ned"
    has_orientation: bool = False

    def evaluate(self, t: float) -> TrajectorySample:  # pragma: no cover - abstract
        """Sample at mission time ``t`` (s)."""
        raise NotImplementedError

    @property
    def duration_s(self) -> float:
        """Time (s) after which the reference is constant (inf for periodic ones)."""
        return 0.0


class ConstantPose(Trajectory):
    """A constant reference (a set point): position (m) and optional orientation."""

    def __init__(
        self,
        position: ArrayLike,
        quaternion_wxyz: ArrayLike | None = None,
        *,
        frame: str = "world_ned",
    ) -> None:
        self.position = np.asarray(position, dtype=float).reshape(3)
        self.quaternion_wxyz = (
            None if quaternion_wxyz is None else _normalize_quat(quaternion_wxyz, "constant")
        )
        self.has_orientation = self.quaternion_wxyz is not None
        self.frame = frame

    def evaluate(self, t: float) -> TrajectorySample:
        z = np.zeros(3)
        return TrajectorySample(
            self.position.copy(),
            z,
            z.copy(),
            None if self.quaternion_wxyz is None else self.quaternion_wxyz.copy(),
            None if self.quaternion_wxyz is None else np.zeros(3),
        )


def _via_velocities(times: Vec, points: Vec) -> Vec:
    """Per-axis via velocities: the mean of the two adjacent slopes, zero at a change of sign."""
    n = len(times)
    v = np.zeros_like(points)
    slopes = np.diff(points, axis=0) / np.diff(times)[:, None]
    for i in range(1, n - 1):
        a, b = slopes[i - 1], slopes[i]
        same = (a * b) > 0.0
        v[i] = np.where(same, 0.5 * (a + b), 0.0)
    return v


class WaypointTrajectory(Trajectory):
    """A path through timed waypoints.

    Args:
        times_s: strictly increasing waypoint times (s), at least two.
        positions: (n, 3) waypoint positions (m).
        quaternions_wxyz: optional (n, 4) waypoint orientations.
        interpolation: ``"min_jerk"`` or ``"linear_blend"``.
        blend_s: blend duration (s) for ``linear_blend``; default a quarter of the shortest
            segment. Must satisfy 1.5 blend_s <= first and last segment durations and
            blend_s <= every interior segment duration (blends never overlap).
        frame: frame of the positions and orientations.
    """

    def __init__(
        self,
        times_s: Sequence[float],
        positions: ArrayLike,
        quaternions_wxyz: ArrayLike | None = None,
        *,
        interpolation: str = "min_jerk",
        blend_s: float | None = None,
        frame: str = "world_ned",
    ) -> None:
        t = np.asarray(times_s, dtype=float).reshape(-1)
        p = np.asarray(positions, dtype=float)
        if t.size < 2:
            raise TrajectoryError(f"waypoints: need at least 2, got {t.size}")
        if p.shape != (t.size, 3):
            raise TrajectoryError(f"waypoints: positions must be ({t.size}, 3), got {p.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise TrajectoryError("waypoints: times and positions must be finite")
        if np.any(np.diff(t) <= 0.0):
            i = int(np.argmax(np.diff(t) <= 0.0)) + 1
            raise TrajectoryError(
                f"waypoints[{i}].t_s: times must increase strictly, got {t[i]} after {t[i - 1]}"
            )
        if interpolation not in ("min_jerk", "linear_blend"):
            raise TrajectoryError(
                f"interpolation: must be 'min_jerk' or 'linear_blend', got {interpolation!r}"
            )
        self.times_s = t
        self.positions = p
        self.interpolation = interpolation
        self.frame = frame
        self.quaternions_wxyz: Vec | None = None
        if quaternions_wxyz is not None:
            q = np.asarray(quaternions_wxyz, dtype=float)
            if q.shape != (t.size, 4):
                raise TrajectoryError(f"waypoints: orientations must be ({t.size}, 4), got {q.shape}")
            qs = [_normalize_quat(q[i], f"waypoints[{i}].orientation") for i in range(t.size)]
            # Keep consecutive quaternions in the same hemisphere (q and -q are one rotation).
            for i in range(1, len(qs)):
                if float(np.dot(qs[i], qs[i - 1])) < 0.0:
                    qs[i] = -qs[i]
            self.quaternions_wxyz = np.array(qs)
        self.has_orientation = self.quaternions_wxyz is not None
        self._orientation_segments: dict[int, tuple[Vec, float, Vec]] = {}
        seg = np.diff(t)
        self._times_list = [float(v) for v in t]
        if interpolation == "min_jerk":
            self._vias = _via_velocities(t, p)
            # per segment k: [p_k, v_k T_k, p_k+1, v_k+1 T_k], the Hermite coefficients (4, 3)
            self._hermite = [np.stack([p[k], self._vias[k] * seg[k], p[k + 1], self._vias[k + 1] * seg[k]])
                             for k in range(t.size - 1)]
        else:
            tb = float(0.25 * seg.min()) if blend_s is None else float(blend_s)
            self.blend_s = tb
            self._build_blends(tb, seg)

    # ------------------------------------------------------------------ linear with blends
    def _build_blends(self, tb: float, seg: Vec) -> None:
        if not (math.isfinite(tb) and tb > 0.0):
            raise TrajectoryError(f"blend_s: must be a positive number of seconds, got {tb}")
        n = seg.size  # number of segments
        for k in range(n):
            ends = (k == 0) + (k == n - 1)  # full blends at the extremities take 1 tb each
            # Segment k hosts half a blend at each interior end and a full blend at an extremity.
            need = tb * (0.5 * (2 - ends) + 1.0 * ends)
            if need > seg[k] + 1e-12:
                raise TrajectoryError(
                    f"blend_s: {tb:g} s is too long for segment {k} ({seg[k]:.6g} s between waypoints "
                    f"{k} and {k + 1}); allowed at most {seg[k] / (need / tb):.6g} s"
                )
        t, p = self.times_s, self.positions
        # Corners (blend centres) and the line velocities between them.
        corners = np.concatenate(([t[0] + 0.5 * tb], t[1:-1], [t[-1] - 0.5 * tb]))
        anchors_t = corners.copy()
        vel = np.zeros((n + 2, 3))  # v_{-1} = 0, v_0 .. v_{n-1}, v_n = 0
        for k in range(n):
            vel[k + 1] = (p[k + 1] - p[k]) / (anchors_t[k + 1] - anchors_t[k])
        # Pieces: (t_start, p_start, v_start, a); built by integrating the velocity profile.
        pieces: list[tuple[float, Vec, Vec, Vec]] = []
        tc, pc, vc = float(t[0]), p[0].astype(float).copy(), np.zeros(3)
        for i in range(n + 1):  # blend i joins vel[i] -> vel[i+1] around corners[i]
            b0 = float(corners[i] - 0.5 * tb)
            if b0 > tc + 1e-12:  # a linear piece before the blend
                pieces.append((tc, pc.copy(), vc.copy(), np.zeros(3)))
                pc = pc + vc * (b0 - tc)
                tc = b0
            a = (vel[i + 1] - vel[i]) / tb
            pieces.append((tc, pc.copy(), vc.copy(), a))
            pc = pc + vc * tb + 0.5 * a * tb * tb
            vc = vel[i + 1].copy()
            tc = b0 + tb
        self._pieces = pieces
        self._piece_t = np.array([pc_[0] for pc_ in pieces])
        self._end_position = pc

    def _eval_blend(self, t: float) -> tuple[Vec, Vec, Vec]:
        if t <= self.times_s[0]:
            return self.positions[0].copy(), np.zeros(3), np.zeros(3)
        if t >= self.times_s[-1]:
            return self.positions[-1].copy(), np.zeros(3), np.zeros(3)
        k = int(np.searchsorted(self._piece_t, t, side="right")) - 1
        t0, p0, v0, a = self._pieces[k]
        d = t - t0
        return p0 + v0 * d + 0.5 * a * d * d, v0 + a * d, a.copy()

    # ------------------------------------------------------------------ minimum jerk
    def _segment(self, t: float) -> tuple[int, float, float]:
        """Index k of the segment containing t, its duration T and tau in [0, 1]."""
        ts = self._times_list
        k = min(max(bisect.bisect_right(ts, t) - 1, 0), len(ts) - 2)
        T = ts[k + 1] - ts[k]
        return k, T, (t - ts[k]) / T

    def _eval_min_jerk(self, t: float) -> tuple[Vec, Vec, Vec]:
        ts = self._times_list
        if t <= ts[0]:
            return self.positions[0].copy(), np.zeros(3), np.zeros(3)
        if t >= ts[-1]:
            return self.positions[-1].copy(), np.zeros(3), np.zeros(3)
        k, T, tau = self._segment(t)
        # Quintic Hermite with zero end accelerations: the basis functions of tau (position,
        # d/dtau, d2/dtau2; scalars) against the segment's [p0, v0 T, p1, v1 T] (vias in d/dtau
        # units), in one (3, 4) @ (4, 3) product.
        t2 = tau * tau
        t3 = t2 * tau
        t4 = t3 * tau
        t5 = t4 * tau
        d00 = -30 * t2 + 60 * t3 - 30 * t4
        a00 = -60 * tau + 180 * t2 - 120 * t3
        iT = 1.0 / T
        iT2 = iT * iT
        basis = np.array([
            [1 - 10 * t3 + 15 * t4 - 6 * t5, tau - 6 * t3 + 8 * t4 - 3 * t5,
             10 * t3 - 15 * t4 + 6 * t5, -4 * t3 + 7 * t4 - 3 * t5],
            [d00 * iT, (1 - 18 * t2 + 32 * t3 - 15 * t4) * iT, -d00 * iT, (-12 * t2 + 28 * t3 - 15 * t4) * iT],
            [a00 * iT2, (-36 * tau + 96 * t2 - 60 * t3) * iT2, -a00 * iT2, (-24 * tau + 84 * t2 - 60 * t3) * iT2],
        ])
        pos, vel, acc = basis @ self._hermite[k]
        return pos, vel, acc

    def _eval_orientation(self, t: float) -> tuple[Vec, Vec]:
        q = self.quaternions_wxyz
        assert q is not None
        if t <= self.times_s[0]:
            return q[0].copy(), np.zeros(3)
        if t >= self.times_s[-1]:
            return q[-1].copy(), np.zeros(3)
        k, T, tau = self._segment(t)
        seg = self._orientation_segments.get(k)
        if seg is None:  # the segment's constant rotation, once per segment (the loop's 100 Hz)
            axis, angle = _quat_log(quat_multiply(_quat_conj(q[k]), q[k + 1]))
            # The rotation axis is fixed in the body frame of q[k]; in the trajectory frame it is R_k axis.
            seg = self._orientation_segments[k] = (axis, angle, quat_to_matrix(q[k]) @ axis)
        axis, angle, world_axis = seg
        s, ds, _ = min_jerk_scaling(tau)
        qt = quat_multiply(q[k], _quat_from_axis_angle(axis, s * angle))
        omega = world_axis * (angle * ds / T)
        return qt, omega

    def evaluate(self, t: float) -> TrajectorySample:
        t = float(t)
        if self.interpolation == "min_jerk":
            pos, vel, acc = self._eval_min_jerk(t)
        else:
            pos, vel, acc = self._eval_blend(t)
        if self.quaternions_wxyz is None:
            return TrajectorySample(pos, vel, acc)
        q, w = self._eval_orientation(t)
        return TrajectorySample(pos, vel, acc, q, w)

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])


def _plane_basis(axis: Vec) -> tuple[Vec, Vec]:
    """Orthonormal (u, w) with u x w = axis; u is the projection of x (or y if x is parallel)."""
    ref = np.array([1.0, 0.0, 0.0])
    if abs(float(np.dot(ref, axis))) > 0.9:
        ref = np.array([0.0, 1.0, 0.0])
    u = ref - np.dot(ref, axis) * axis
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    return u, w


_PLANE_AXES = {"xy": (0, 1), "yz": (1, 2), "zx": (2, 0), "xz": (0, 2)}


class CircleTrajectory(Trajectory):
    """A circle traversed at a constant angular rate after an optional smooth start.

    p(t) = center + radius (cos theta u + sin theta w), theta = start_angle + 2 pi phase(t) / period,
    where (u, w) spans the plane ("xy": u = x, w = y; "yz": y, z; "zx": z, x; "xz": x, z) or is
    built around ``axis`` (u the projection of x on the plane, w = axis x u). A negative period
    runs the other way. ``ramp_s`` > 0 brings the angular rate from zero to its full value with a
    minimum-jerk profile, so the velocity is continuous at ``start_s``; phase(t) is the integral of
    that rate profile. Before ``start_s`` the reference holds the start point.

    Args: center (m), radius_m (> 0), period_s (!= 0), start_angle_rad, plane or axis,
    start_s (s), ramp_s (s, >= 0), quaternion_wxyz (constant orientation, optional), frame.
    """

    def __init__(
        self,
        center: ArrayLike,
        radius_m: float,
        period_s: float,
        *,
        start_angle_rad: float = 0.0,
        plane: str | None = "xy",
        axis: ArrayLike | None = None,
        start_s: float = 0.0,
        ramp_s: float = 0.0,
        quaternion_wxyz: ArrayLike | None = None,
        frame: str = "world_ned",
    ) -> None:
        self.center = np.asarray(center, dtype=float).reshape(3)
        if not (math.isfinite(radius_m) and radius_m > 0):
            raise TrajectoryError(f"radius_m: must be positive, got {radius_m}")
        if not (math.isfinite(period_s) and period_s != 0):
            raise TrajectoryError(f"period_s: must be non-zero, got {period_s}")
        if not (math.isfinite(ramp_s) and ramp_s >= 0):
            raise TrajectoryError(f"ramp_s: must be >= 0, got {ramp_s}")
        self.radius_m = float(radius_m)
        self.omega = 2.0 * math.pi / float(period_s)
        self.start_angle_rad = float(start_angle_rad)
        self.start_s = float(start_s)
        self.ramp_s = float(ramp_s)
        if axis is not None:
            a = np.asarray(axis, dtype=float).reshape(3)
            na = float(np.linalg.norm(a))
            if na < 1e-9:
                raise TrajectoryError("axis: must not be the zero vector")
            self.u, self.w = _plane_basis(a / na)
        else:
            if plane not in _PLANE_AXES:
                raise TrajectoryError(f"plane: must be one of {sorted(_PLANE_AXES)}, got {plane!r}")
            i, j = _PLANE_AXES[plane]
            self.u, self.w = np.eye(3)[i], np.eye(3)[j]
        self.quaternion_wxyz = (
            None if quaternion_wxyz is None else _normalize_quat(quaternion_wxyz, "circle")
        )
        self.has_orientation = self.quaternion_wxyz is not None
        self.frame = frame

    def _phase(self, t: float) -> tuple[float, float, float]:
        """Elapsed 'full-rate' time, its rate and its second derivative at t."""
        d = t - self.start_s
        if d <= 0.0:
            return 0.0, 0.0, 0.0
        T = self.ramp_s
        if T > 0.0 and d < T:
            tau = d / T
            s, ds, _ = min_jerk_scaling(tau)
            integral = T * (2.5 * tau**4 - 3.0 * tau**5 + tau**6)
            return integral, s, ds / T
        return d - 0.5 * T, 1.0, 0.0

    def evaluate(self, t: float) -> TrajectorySample:
        ph, rate, drate = self._phase(float(t))
        theta = self.start_angle_rad + self.omega * ph
        thd = self.omega * rate
        thdd = self.omega * drate
        c, s = math.cos(theta), math.sin(theta)
        r = self.radius_m
        radial = c * self.u + s * self.w
        tangent = -s * self.u + c * self.w
        pos = self.center + r * radial
        vel = r * thd * tangent
        acc = r * thdd * tangent - r * thd * thd * radial
        if self.quaternion_wxyz is None:
            return TrajectorySample(pos, vel, acc)
        return TrajectorySample(pos, vel, acc, self.quaternion_wxyz.copy(), np.zeros(3))

    @property
    def duration_s(self) -> float:
        return math.inf


class AnchoredTrajectory(Trajectory):
    """A trajectory written relative to where its task is when execution starts.

    position = anchor_position + base.position; orientation = base.orientation * anchor_quaternion,
    i.e. the base orientations are rotations applied (in the trajectory frame) to the anchor's.
    Velocities are those of the base. Used for missions whose trajectories say ``relative: true``.
    """

    def __init__(
        self, base: Trajectory, anchor_position: ArrayLike, anchor_quaternion_wxyz: ArrayLike | None
    ) -> None:
        self.base = base
        self.anchor_position = np.asarray(anchor_position, dtype=float).reshape(3)
        self.anchor_quaternion_wxyz = (
            None
            if anchor_quaternion_wxyz is None
            else _normalize_quat(anchor_quaternion_wxyz, "anchor")
        )
        self.frame = base.frame
        self.has_orientation = base.has_orientation or self.anchor_quaternion_wxyz is not None

    def evaluate(self, t: float) -> TrajectorySample:
        s = self.base.evaluate(t)
        q = s.quaternion_wxyz
        w = s.angular_velocity
        if self.anchor_quaternion_wxyz is not None:
            if q is None:
                q, w = self.anchor_quaternion_wxyz.copy(), np.zeros(3)
            else:
                q = quat_multiply(q, self.anchor_quaternion_wxyz)
        return TrajectorySample(s.position + self.anchor_position, s.velocity, s.acceleration, q, w)

    @property
    def duration_s(self) -> float:
        return self.base.duration_s
