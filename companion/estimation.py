"""Vehicle state estimation for the IK: motion capture fused with the IMU (filterpy Kalman filter).

What the IK needs (paper, eq. 5): the controlled variables' state (position, velocity, yaw) and the
*uncontrolled* ones, roll and pitch, with their rates. So:

* **position and velocity** (NED) come from a 9-state linear Kalman filter
  ``x = [p_ned (3), v_ned (3), b_frd (3)]``: motion capture (``{ns}/mocap/pose``, 100 Hz) measures
  ``p``; the IMU's specific force ``f_frd`` (HIGHRES_IMU) drives the prediction through
  ``a_ned = R (f_frd - b_frd) + g_ned``, R the attitude, g = (0, 0, 9.81) in NED, ``b_frd`` an
  accelerometer bias the filter estimates (observable because mocap pins the position);
* **attitude, roll and pitch and their rates** come from the autopilot's ATTITUDE (its EKF fuses
  the gyros at 250 Hz or more; we do not re-estimate it); the mocap quaternion is the fallback
  before the first ATTITUDE.

**Latency compensation.** A mocap sample describes the pose at its capture ``stamp`` (sim clock)
but arrives ``latency`` later. The filter keeps a short history (``history_s``, 0.5 s) of its
state after every IMU step; a late sample rewinds to the step just before its stamp, is fused at
its stamp, and the IMU samples since are re-applied (re-propagation), so the estimate is at *now*
and not ``latency`` behind. ``compensate_latency=False`` fuses samples at their arrival time
instead (for comparison).

**Dropouts.** Without mocap the filter coasts on the IMU; the estimate is marked ``degraded`` once
the newest sample is older than ``degraded_after_s`` (0.1 s) and ``mocap_lost`` after
``mocap_timeout_s`` (0.5 s), when the companion fails safe. Without IMU (none for
``imu_timeout_s``) it predicts with constant velocity and wider process noise.

**Bad samples** (not JSON, a missing or wrong field, NaN, a non-unit quaternion, a seq not after
the last one, an innovation far outside the covariance) are dropped and counted in
:class:`EstimatorStats`; none reaches the filter.

Time: every ``t_s`` is on one clock, the simulation clock when there is one
(:class:`aerial_interfaces.bus.Clock`); mocap stamps are on it by definition.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from filterpy.kalman import KalmanFilter
from filterpy.kalman import predict as kf_predict
from numpy.typing import NDArray

from aerial_interfaces.bus import (
    DropReason,
    PayloadError,
    decode_json_object,
    finite_float,
    finite_vector,
)
from aerial_interfaces.frames import euler_zyx_to_quat, quat_to_euler_zyx, quat_to_matrix

__all__ = [
    "EstimatorConfig",
    "EstimatorStats",
    "MocapSample",
    "StateEstimate",
    "StateEstimator",
    "attach_to_link",
    "parse_mocap_payload",
]

Vec3 = tuple[float, float, float]


class _HasNow(Protocol):
    def now(self) -> float: ...


class _BlockMasks:
    """Constant 0/1 block patterns of the filter's F, B and Q (state p, v, b; 3 each)."""

    def __init__(self) -> None:
        i3 = np.eye(3)
        z9 = np.zeros((9, 9))
        self.eye9 = np.eye(9)
        self.f_pv = z9.copy()
        self.f_pv[0:3, 3:6] = i3
        self.b_p = np.zeros((9, 3))
        self.b_p[0:3] = i3
        self.b_v = np.zeros((9, 3))
        self.b_v[3:6] = i3
        self.q_pp, self.q_pv, self.q_vv, self.q_bb = (z9.copy() for _ in range(4))
        self.q_pp[0:3, 0:3] = i3
        self.q_pv[0:3, 3:6] = i3
        self.q_pv[3:6, 0:3] = i3
        self.q_vv[3:6, 3:6] = i3
        self.q_bb[6:9, 6:9] = i3


_MASKS = _BlockMasks()


@dataclass(frozen=True)
class EstimatorConfig:
    """Tuning and timeouts; every value is checked when the estimator is built.

    Args:
        accel_noise_m_s2: 1-sigma white noise of the IMU acceleration (process noise) [m/s^2].
        no_imu_accel_std_m_s2: process noise when there is no IMU (unknown manoeuvres) [m/s^2].
        bias_walk_m_s2_sqrt_s: accelerometer bias random walk [m/s^2/sqrt(s)].
        mocap_position_std_m: 1-sigma mocap position noise [m].
        initial_velocity_std_m_s, initial_bias_std_m_s2: initial uncertainty.
        gate_sigma: innovations beyond this many sigmas are outliers (dropped) [-].
        reinit_after_outliers: this many outliers in a row re-initialise on mocap.
        degraded_after_s: mocap age that marks the estimate degraded [s].
        mocap_timeout_s: mocap age that reports mocap lost [s].
        imu_timeout_s: IMU silence after which prediction ignores it [s].
        attitude_timeout_s: ATTITUDE silence after which the mocap attitude is used [s].
        history_s: how far back a late mocap sample can be fused [s].
        time_jump_s: an IMU or mocap time this far from the filter's newest step (either way)
            means the time base changed (e.g. the sim clock arrived after samples were stamped on
            the wall clock) or the inputs stopped for that long: the filter re-initialises on the
            next mocap sample instead of predicting across the gap [s].
        max_extrapolation_s: how far past the last filter step :meth:`StateEstimator.estimate`
            extrapolates [s].
        compensate_latency: fuse mocap at its capture stamp (True) or at arrival (False).
        gravity_m_s2: local gravity [m/s^2].
    """

    accel_noise_m_s2: float = 0.5
    no_imu_accel_std_m_s2: float = 4.0
    bias_walk_m_s2_sqrt_s: float = 0.02
    mocap_position_std_m: float = 0.003
    initial_velocity_std_m_s: float = 0.5
    initial_bias_std_m_s2: float = 0.3
    gate_sigma: float = 6.0
    reinit_after_outliers: int = 20
    degraded_after_s: float = 0.1
    mocap_timeout_s: float = 0.5
    imu_timeout_s: float = 0.1
    attitude_timeout_s: float = 0.2
    history_s: float = 0.5
    time_jump_s: float = 1.0
    max_extrapolation_s: float = 0.05
    compensate_latency: bool = True
    gravity_m_s2: float = 9.80665
    max_accel_m_s2: float = 50.0
    """IMU samples beyond this (about 5 g: a manipulating hexarotor flies well inside 3 g; PX4's
    IMUs saturate at 16 g, and an impact is better left to mocap) are dropped: one
    corrupt-but-valid HIGHRES_IMU frame would otherwise throw the estimate off by 1e30 m, and the
    link fuzz showed that plausible junk up to 20 g still moved it 0.2 m between two mocap samples."""
    max_body_rate_rad_s: float = 35.0
    """ATTITUDE samples with a body rate beyond this (2000 deg/s, the gyros' range) or an angle
    outside [-pi, pi] (roll, pitch) / [-2 pi, 2 pi] (yaw) are dropped."""

    def __post_init__(self) -> None:
        for name in ("accel_noise_m_s2", "no_imu_accel_std_m_s2", "bias_walk_m_s2_sqrt_s",
                     "mocap_position_std_m", "initial_velocity_std_m_s", "initial_bias_std_m_s2",
                     "gate_sigma", "degraded_after_s", "mocap_timeout_s", "imu_timeout_s",
                     "attitude_timeout_s", "history_s", "gravity_m_s2", "max_accel_m_s2",
                     "max_body_rate_rad_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"EstimatorConfig.{name} must be a positive number, got {v!r}")
        if not (math.isfinite(self.max_extrapolation_s) and self.max_extrapolation_s >= 0):
            raise ValueError(f"EstimatorConfig.max_extrapolation_s must be >= 0, got {self.max_extrapolation_s!r}")
        if self.degraded_after_s >= self.mocap_timeout_s:
            raise ValueError(
                f"EstimatorConfig.degraded_after_s ({self.degraded_after_s}) must be below "
                f"mocap_timeout_s ({self.mocap_timeout_s})"
            )
        if self.reinit_after_outliers < 1:
            raise ValueError(f"EstimatorConfig.reinit_after_outliers must be >= 1, got {self.reinit_after_outliers}")


@dataclass(frozen=True)
class MocapSample:
    """One motion-capture sample (docs/interfaces.md): ``stamp`` is the capture time [s, sim
    clock], ``position_ned`` [m], ``quaternion_wxyz`` body FRD in NED."""

    seq: int
    stamp: float
    position_ned: Vec3
    quaternion_wxyz: tuple[float, float, float, float]


def parse_mocap_payload(payload: bytes | bytearray | memoryview, key: str = "mocap/pose") -> MocapSample:
    """Decode and validate a ``{ns}/mocap/pose`` payload; raise :class:`aerial_interfaces.bus.PayloadError`
    naming the field otherwise."""
    obj = decode_json_object(payload, key)
    seq = obj.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
        # as aerial_interfaces.arm_protocol judges a seq: absent, another JSON type (a bool is
        # not an integer here), or an integer out of range
        reason = (DropReason.MISSING_FIELD if "seq" not in obj
                  else DropReason.BAD_VALUE if isinstance(seq, int) and not isinstance(seq, bool)
                  else DropReason.WRONG_TYPE)
        raise PayloadError(f"{key}: field 'seq' must be a non-negative integer, got {seq!r}", reason)
    stamp = finite_float(obj, "stamp", key)
    pos = finite_vector(obj, "position_ned", key, 3)
    q = finite_vector(obj, "quaternion_wxyz", key, 4)
    norm = math.sqrt(sum(v * v for v in q))
    if not 0.9 < norm < 1.1:
        raise PayloadError(f"{key}: field 'quaternion_wxyz' must be a unit quaternion, norm is {norm:.3g}")
    q = [v / norm for v in q]
    return MocapSample(seq=seq, stamp=stamp, position_ned=(pos[0], pos[1], pos[2]),
                       quaternion_wxyz=(q[0], q[1], q[2], q[3]))


@dataclass(frozen=True)
class StateEstimate:
    """The vehicle state at ``time_s`` (the clock of the estimator).

    ``valid`` is False until the first mocap sample. ``roll_rate_rad_s``... are Euler-angle rates
    (d/dt of roll, pitch, yaw); ``body_rates_frd_rad_s`` the measured body rates (p, q, r).
    ``position_std_m`` is the filter's 1-sigma position uncertainty per axis.
    """

    time_s: float
    valid: bool
    position_ned: Vec3
    velocity_ned: Vec3
    quaternion_wxyz: tuple[float, float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    body_rates_frd_rad_s: Vec3
    degraded: bool
    mocap_lost: bool
    mocap_age_s: float
    imu_ok: bool
    attitude_source: str  #: "autopilot", "mocap" or "none"
    position_std_m: Vec3
    accel_bias_frd_m_s2: Vec3


@dataclass(frozen=True)
class EstimatorStats:
    mocap_accepted: int
    mocap_malformed: int
    mocap_out_of_order: int
    mocap_too_old: int
    mocap_outliers: int
    reinitialisations: int
    imu_samples: int
    imu_dropped: int
    attitude_samples: int


@dataclass
class _Node:
    """Filter state at ``t`` and the IMU input held from ``t`` on (zero-order hold)."""

    t: float
    x: NDArray[np.float64]
    P: NDArray[np.float64]
    f_frd: NDArray[np.float64] | None = None  # specific force, None: no IMU
    R: NDArray[np.float64] | None = None  # attitude used to rotate it
    imu_t: float | None = None


@dataclass
class _Attitude:
    t: float
    rpy: tuple[float, float, float]
    rates: tuple[float, float, float]
    R: NDArray[np.float64] = field(repr=False)


class StateEstimator:
    """See the module docstring. Thread-safe: feed it from the MAVLink and Zenoh threads, read
    :meth:`estimate` from the control loop.

    Args:
        config: tuning and timeouts.
        clock: the time source (an :class:`aerial_interfaces.bus.Clock` or anything with ``now()`` [s]),
            used when a ``t_s``/``now_s`` argument is omitted.
        on_event: ``on_event(kind, message, level)`` on degraded/lost/recovered transitions and
            re-initialisations (for the flight log's ``/events``).
    """

    def __init__(
        self,
        config: EstimatorConfig | None = None,
        *,
        clock: _HasNow | None = None,
        on_event: Callable[[str, str, str], None] | None = None,
    ) -> None:
        self.config = config or EstimatorConfig()
        self._clock = clock
        self._on_event = on_event
        self._lock = threading.RLock()
        self._kf = KalmanFilter(dim_x=9, dim_z=3, dim_u=3)
        self._kf.H = np.hstack([np.eye(3), np.zeros((3, 6))])
        self._kf.R = np.eye(3) * self.config.mocap_position_std_m**2
        self._nodes: deque[_Node] = deque()
        self._attitude: _Attitude | None = None
        self._mocap_att: tuple[float, NDArray[np.float64]] | None = None
        self._last_seq: int | None = None
        self._last_stamp: float | None = None
        self._last_imu_t: float | None = None
        self._last_imu: tuple[float, NDArray[np.float64], NDArray[np.float64]] | None = None
        self._outliers_in_row = 0
        self._flags = {"degraded": False, "mocap_lost": False}
        self._n = dict.fromkeys(
            ("accepted", "malformed", "out_of_order", "too_old", "outliers", "reinit", "imu", "imu_dropped",
             "attitude"), 0)

    # ------------------------------------------------------------------ time

    def _now(self, t_s: float | None) -> float:
        if t_s is not None:
            return float(t_s)
        if self._clock is None:
            raise ValueError("StateEstimator: no clock given, pass t_s/now_s explicitly")
        return self._clock.now()

    # ------------------------------------------------------------------ inputs

    def add_attitude(
        self,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        rollspeed_rad_s: float = 0.0,
        pitchspeed_rad_s: float = 0.0,
        yawspeed_rad_s: float = 0.0,
        *,
        t_s: float | None = None,
    ) -> bool:
        """The autopilot's ATTITUDE (ZYX Euler angles [rad], body rates [rad/s])."""
        vals = (roll_rad, pitch_rad, yaw_rad, rollspeed_rad_s, pitchspeed_rad_s, yawspeed_rad_s)
        if not all(math.isfinite(v) for v in vals):
            return False
        cfg = self.config
        if (abs(roll_rad) > math.pi + 1e-6 or abs(pitch_rad) > math.pi + 1e-6 or abs(yaw_rad) > 2 * math.pi + 1e-6
                or max(abs(v) for v in vals[3:]) > cfg.max_body_rate_rad_s):
            return False  # not a measurement (issue 7: corrupt frames must not reach the filter)
        t = self._now(t_s)
        R = quat_to_matrix(euler_zyx_to_quat(roll_rad, pitch_rad, yaw_rad))
        with self._lock:
            self._attitude = _Attitude(t, (roll_rad, pitch_rad, yaw_rad),
                                       (rollspeed_rad_s, pitchspeed_rad_s, yawspeed_rad_s), R)
            self._n["attitude"] += 1
        return True

    def add_imu(self, accel_frd_m_s2: Sequence[float], *, t_s: float | None = None) -> bool:
        """An IMU specific force sample (HIGHRES_IMU xacc, yacc, zacc) [m/s^2], body FRD.
        Predicts the filter to ``t_s``. Returns False if dropped (non-finite, out of order, no
        attitude to rotate it with)."""
        f = np.asarray(accel_frd_m_s2, dtype=float).reshape(-1)
        t = self._now(t_s)
        with self._lock:
            R = self._rotation(t)
            if (f.shape != (3,) or not np.all(np.isfinite(f)) or R is None
                    or float(np.max(np.abs(f))) > self.config.max_accel_m_s2):
                self._n["imu_dropped"] += 1
                return False
            if self._nodes and abs(t - self._nodes[-1].t) > self.config.time_jump_s:
                self._reset_on_time_jump("IMU", t)
            if self._nodes and t < self._nodes[-1].t:
                newest = self._nodes[-1]
                if newest.imu_t is not None and t <= newest.imu_t:
                    self._n["imu_dropped"] += 1  # truly out of order: older than the input held
                    return False
                # Newer than the input held, but older than the newest node: a mocap sample
                # stamped ahead of this clock (the sim clock reaches the companion later than the
                # mocap under load). Held from that node on, instead of dropping every IMU sample
                # until this clock catches up (which read as "no IMU" for up to 0.7 s).
                self._n["imu"] += 1
                self._last_imu_t = t
                self._last_imu = (t, f, R)
                newest.f_frd, newest.R, newest.imu_t = f, R, t
                return True
            self._n["imu"] += 1
            self._last_imu_t = t
            self._last_imu = (t, f, R)
            if not self._nodes:
                return True  # nothing to predict before the first mocap sample
            last = self._nodes[-1]
            x, P = self._predict(last, last.x, last.P, t - last.t)
            self._nodes.append(_Node(t, x, P, f, R, t))
            self._prune(t)
        return True

    def add_mocap(self, sample: MocapSample, *, received_s: float | None = None) -> bool:
        """Fuse a validated mocap sample (see :func:`parse_mocap_payload`). ``received_s`` is its
        arrival time (used when latency compensation is off). Returns False if dropped."""
        t_rx = self._now(received_s)
        with self._lock:
            if self._last_seq is not None and (sample.seq <= self._last_seq
                                               or sample.stamp <= (self._last_stamp or -math.inf)):
                self._n["out_of_order"] += 1
                return False
            t_m = sample.stamp if self.config.compensate_latency else t_rx
            z = np.array(sample.position_ned, dtype=float)
            self._mocap_att = (sample.stamp, quat_to_matrix(sample.quaternion_wxyz))
            if self._nodes and abs(t_m - self._nodes[-1].t) > self.config.time_jump_s:
                self._reset_on_time_jump("mocap", t_m)
            if not self._nodes:
                self._initialise(t_m, z)
            else:
                ok = self._fuse(t_m, z)
                if ok is None:
                    self._n["too_old"] += 1
                    return False
                if not ok:
                    self._n["outliers"] += 1
                    self._outliers_in_row += 1
                    if self._outliers_in_row < self.config.reinit_after_outliers:
                        return False
                    self._n["reinit"] += 1
                    self._emit("estimator_reinit",
                               f"{self._outliers_in_row} mocap outliers in a row: re-initialised on mocap",
                               "warning")
                    self._nodes.clear()
                    self._initialise(t_m, z)
            self._outliers_in_row = 0
            self._last_seq = sample.seq
            self._last_stamp = sample.stamp
            self._n["accepted"] += 1
        return True

    def add_mocap_payload(self, payload: bytes | bytearray | memoryview, *, key: str = "mocap/pose",
                          received_s: float | None = None) -> bool:
        """Decode, validate and fuse a raw ``{ns}/mocap/pose`` payload; malformed ones are
        counted (``mocap_malformed``) and dropped."""
        try:
            sample = parse_mocap_payload(payload, key)
        except PayloadError:
            with self._lock:
                self._n["malformed"] += 1
            return False
        return self.add_mocap(sample, received_s=received_s)

    # ------------------------------------------------------------------ output

    def estimate(self, now_s: float | None = None) -> StateEstimate:
        """The state at ``now_s`` (default: the clock's now), extrapolated from the last filter
        step by at most ``max_extrapolation_s``."""
        now = self._now(now_s)
        cfg = self.config
        with self._lock:
            valid = bool(self._nodes)
            age = math.inf if self._last_stamp is None else max(0.0, now - self._last_stamp)
            imu_ok = self._last_imu_t is not None and now - self._last_imu_t <= cfg.imu_timeout_s
            if valid:
                last = self._nodes[-1]
                dt = min(max(0.0, now - last.t), cfg.max_extrapolation_s)
                x, P = self._predict(last, last.x, last.P, dt, with_noise=True)
            else:
                x, P = np.zeros(9), np.eye(9)
            att = self._attitude
            if att is not None and now - att.t <= cfg.attitude_timeout_s:
                rpy, rates, source = att.rpy, att.rates, "autopilot"
            elif self._mocap_att is not None:
                rpy, rates, source = quat_to_euler_zyx(self._quat(self._mocap_att[1])), (0.0, 0.0, 0.0), "mocap"
            elif att is not None:
                rpy, rates, source = att.rpy, att.rates, "autopilot"
            else:
                rpy, rates, source = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "none"
            degraded = (not valid) or age > cfg.degraded_after_s or not imu_ok or source != "autopilot"
            lost = age > cfg.mocap_timeout_s
            self._transition("degraded", degraded, age, imu_ok, source)
            self._transition("mocap_lost", lost, age, imu_ok, source)
        roll, pitch, yaw = rpy
        euler_rates = _euler_rates(roll, pitch, rates)
        q = euler_zyx_to_quat(roll, pitch, yaw)
        std = np.sqrt(np.clip(np.diag(P)[:3], 0.0, None))
        return StateEstimate(
            time_s=now, valid=valid,
            position_ned=_t3(x[0:3]), velocity_ned=_t3(x[3:6]),
            quaternion_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            roll_rad=float(roll), pitch_rad=float(pitch), yaw_rad=float(yaw),
            roll_rate_rad_s=euler_rates[0], pitch_rate_rad_s=euler_rates[1], yaw_rate_rad_s=euler_rates[2],
            body_rates_frd_rad_s=(float(rates[0]), float(rates[1]), float(rates[2])),
            degraded=degraded, mocap_lost=lost, mocap_age_s=age, imu_ok=imu_ok,
            attitude_source=source, position_std_m=_t3(std), accel_bias_frd_m_s2=_t3(x[6:9]),
        )

    def stats(self) -> EstimatorStats:
        with self._lock:
            n = dict(self._n)
        return EstimatorStats(
            mocap_accepted=n["accepted"], mocap_malformed=n["malformed"],
            mocap_out_of_order=n["out_of_order"], mocap_too_old=n["too_old"],
            mocap_outliers=n["outliers"], reinitialisations=n["reinit"], imu_samples=n["imu"],
            imu_dropped=n["imu_dropped"], attitude_samples=n["attitude"],
        )

    # ------------------------------------------------------------------ filter internals

    def _rotation(self, t: float) -> NDArray[np.float64] | None:
        att = self._attitude
        if att is not None and t - att.t <= self.config.attitude_timeout_s:
            return att.R
        if self._mocap_att is not None:
            return self._mocap_att[1]
        return att.R if att is not None else None

    @staticmethod
    def _quat(R: NDArray[np.float64]) -> NDArray[np.float64]:
        from aerial_interfaces.frames import matrix_to_quat

        return matrix_to_quat(R)

    def _initialise(self, t: float, z: NDArray[np.float64]) -> None:
        cfg = self.config
        x = np.concatenate([z, np.zeros(6)])
        P = np.diag([cfg.mocap_position_std_m**2] * 3 + [cfg.initial_velocity_std_m_s**2] * 3
                    + [cfg.initial_bias_std_m_s2**2] * 3)
        f, R, imu_t = None, None, None
        last = self._last_imu
        if last is not None and abs(t - last[0]) <= cfg.imu_timeout_s:
            imu_t, f, R = last  # the IMU ran before mocap: hold its latest sample from here on
        self._nodes.append(_Node(t, x, P, f, R, imu_t))
        self._emit("estimator_init", f"estimate initialised on mocap at {t:.3f} s", "info")

    def _predict(self, node: _Node, x: NDArray[np.float64], P: NDArray[np.float64], dt: float,
                 with_noise: bool = True) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Propagate (x, P) by ``dt`` with ``node``'s held IMU input (eq.: a = R (f - b) + g)."""
        cfg = self.config
        if dt <= 0.0:
            return x.copy(), P.copy()
        # F, B and Q are assembled from constant block masks (this runs ~300 times per second of
        # flight: every IMU sample, every re-propagation after a late mocap sample, every
        # estimate), then filterpy's predict applies them: x = F x + B u, P = F P F' + Q.
        m = _MASKS
        F = m.eye9 + dt * m.f_pv
        imu_fresh = node.f_frd is not None and node.imu_t is not None and (
            node.t + dt - node.imu_t <= cfg.imu_timeout_s + 1e-9)
        if imu_fresh:
            R = node.R
            F[0:3, 6:9] = (-0.5 * dt * dt) * R
            F[3:6, 6:9] = -dt * R
            u = R @ node.f_frd
            u[2] += cfg.gravity_m_s2
            sigma_a = cfg.accel_noise_m_s2
        else:
            u = np.zeros(3)
            sigma_a = cfg.no_imu_accel_std_m_s2
        B = (0.5 * dt * dt) * m.b_p + dt * m.b_v
        if with_noise:
            qa = sigma_a * sigma_a
            Q = (qa * dt**4 / 4) * m.q_pp + (qa * dt**3 / 2) * m.q_pv + (qa * dt * dt) * m.q_vv \
                + (cfg.bias_walk_m_s2_sqrt_s**2 * dt) * m.q_bb
        else:
            Q = 0.0
        return kf_predict(x, P, F, Q, u, B)

    def _fuse(self, t_m: float, z: NDArray[np.float64]) -> bool | None:
        """Fuse a position measured at ``t_m``: rewind, update, re-propagate. None: older than
        the history; False: rejected as an outlier."""
        nodes = self._nodes
        idx = None
        for i in range(len(nodes) - 1, -1, -1):
            if nodes[i].t <= t_m:
                idx = i
                break
        if idx is None:
            return None
        base = nodes[idx]
        x, P = self._predict(base, base.x, base.P, t_m - base.t)
        kf = self._kf
        kf.x, kf.P = x, P
        y = z - x[0:3]
        S = P[0:3, 0:3] + kf.R
        d2 = float(y @ np.linalg.solve(S, y))
        if d2 > self.config.gate_sigma**2:
            return False
        kf.update(z)
        new = _Node(t_m, kf.x.copy(), kf.P.copy(), base.f_frd, base.R, base.imu_t)
        # re-propagate through the IMU steps after t_m
        later = list(nodes)[idx + 1:]
        prev = new
        for node in later:
            node.x, node.P = self._predict(prev, prev.x, prev.P, node.t - prev.t)
            prev = node
        kept = list(nodes)[: idx + 1]
        nodes.clear()
        nodes.extend(kept)
        nodes.append(new)
        nodes.extend(later)
        self._prune(nodes[-1].t)
        return True

    def _reset_on_time_jump(self, source: str, t: float) -> None:
        """Forget the history (see EstimatorConfig.time_jump_s); the next mocap sample
        re-initialises the filter."""
        last = self._nodes[-1].t
        self._nodes.clear()
        self._n["reinit"] += 1
        self._emit("estimator_reinit",
                   f"{source} time {t:.3f} s is {t - last:+.3f} s from the filter's {last:.3f} s: "
                   "re-initialising on mocap", "warning")

    def _prune(self, t_now: float) -> None:
        horizon = t_now - self.config.history_s
        nodes = self._nodes
        while len(nodes) > 2 and nodes[1].t <= horizon:
            nodes.popleft()

    # ------------------------------------------------------------------ events

    def _emit(self, kind: str, message: str, level: str) -> None:
        if self._on_event is not None:
            try:
                self._on_event(kind, message, level)
            except Exception:
                pass

    def _transition(self, name: str, value: bool, age: float, imu_ok: bool, source: str) -> None:
        if self._flags[name] == value:
            return
        self._flags[name] = value
        if name == "mocap_lost":
            if value:
                self._emit("mocap_lost", f"no mocap for {age:.2f} s (timeout {self.config.mocap_timeout_s:g} s)",
                           "error")
            else:
                self._emit("mocap_regained", "mocap samples are back", "info")
        elif value:
            why = []
            if age > self.config.degraded_after_s:
                why.append(f"mocap age {age:.3f} s")
            if not imu_ok:
                why.append("no IMU")
            if source != "autopilot":
                why.append(f"attitude from {source}")
            self._emit("estimate_degraded", "estimate degraded: " + (", ".join(why) or "not initialised"),
                       "warning")
        else:
            self._emit("estimate_recovered", "estimate no longer degraded", "info")


def _t3(v: Any) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _euler_rates(roll: float, pitch: float, body_rates: Sequence[float]) -> Vec3:
    """ZYX Euler angle rates from body rates (p, q, r): [roll', pitch', yaw'] = W(roll, pitch) w."""
    p, q, r = body_rates
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    cp = cp if abs(cp) > 1e-6 else math.copysign(1e-6, cp)
    tp = math.sin(pitch) / cp
    return (p + (q * sr + r * cr) * tp, q * cr - r * sr, (q * sr + r * cr) / cp)


def attach_to_link(estimator: StateEstimator, connection: Any, clock: _HasNow) -> Callable[[], None]:
    """Feed ``estimator`` from a :class:`companion.link.MavlinkConnection`: ATTITUDE and
    HIGHRES_IMU, stamped with ``clock.now()`` on arrival (the estimator's time base). Returns a
    function that detaches."""

    def on_attitude(msg: Any, _t: float) -> None:
        estimator.add_attitude(msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                               msg.yawspeed, t_s=clock.now())

    def on_imu(msg: Any, _t: float) -> None:
        estimator.add_imu((msg.xacc, msg.yacc, msg.zacc), t_s=clock.now())

    off1 = connection.subscribe("ATTITUDE", on_attitude)
    off2 = connection.subscribe("HIGHRES_IMU", on_imu)

    def detach() -> None:
        off1()
        off2()

    return detach
