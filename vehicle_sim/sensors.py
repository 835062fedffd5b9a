"""Sensors (IMU, magnetometer, barometer) with noise and bias, and a simple stand-in for EKF2.

Noise figures are those of a typical flight-controller IMU (ICM-42688 class with frame
vibration): gyro white noise 3e-3 rad/s per sample, turn-on bias N(0, 2e-3 rad/s) drifting as a
random walk of 1e-4 rad/s/sqrt(s); accelerometer white noise 0.05 m/s^2, bias N(0, 0.05 m/s^2)
with a 1e-3 m/s^2/sqrt(s) random walk; magnetometer 5 mgauss; barometer 0.012 hPa (~0.1 m).
Every draw comes from one seeded numpy Generator.

The estimator is a deliberate simplification of EKF2, documented here because the companion
sees its output:

* attitude = truth rotated by a small random error plus a heading offset that is zero unless
  external vision with yaw aiding (EKF2_EV_CTRL bit 8) pulls it towards the vision yaw. The
  error is a first-order Gauss-Markov process per axis (stationary sigma 0.2 deg, time constant
  20 s), as an EKF's attitude error is: the gyro integration keeps it smooth, the slow
  accelerometer and magnetometer corrections bound it. (Before issue 13 it was white, a fresh
  0.2 deg per axis at every 500 Hz sample: a jitter no EKF outputs, which the attitude loop and
  the companion's IK both chased.) Body rates = truth + gyro white noise (bias assumed
  estimated).
* position/velocity = truth + an error. Without external vision the error is a slow first-order
  Gauss-Markov drift (time constant 60 s, stationary sigma 0.03 m horizontal, 0.05 m vertical:
  a GNSS/baro-aided EKF on a quiet day) plus 5 mm / 1 cm/s white noise. When external vision
  arrives and EKF2_EV_CTRL enables it (bit 1 horizontal, bit 2 vertical, bit 4 velocity), each
  sample, delayed by EKF2_EV_DELAY, corrects the error towards vision's error with a gain set by
  EKF2_EVP_NOISE (time constant 2 x noise seconds), so the estimate follows the vision frame, as
  EKF2 does. Vision older than 0.5 s stops being fused and the drift model takes over again.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from vehicle_sim.control import quat_from_yaw, quat_mul, yaw_of
from vehicle_sim.params import ParamStore

__all__ = ["NoiseSource", "Imu", "ImuReading", "Estimator", "EARTH_MAG_NED_GAUSS",
           "ORIGIN_ALT_AMSL_M", "pressure_hpa_at"]

#: Earth field at the local origin [gauss] NED (inclination ~ 63 deg, 0.48 gauss), PX4 SITL-like.
EARTH_MAG_NED_GAUSS = (0.21, 0.015, 0.43)
#: Altitude of the local origin above mean sea level [m] (PX4 SITL's default home, 488 m).
ORIGIN_ALT_AMSL_M = 488.0
_G = 9.80665


def pressure_hpa_at(alt_amsl_m: float) -> float:
    """ISA static pressure [hPa] at an altitude [m] AMSL."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


class NoiseSource:
    """Standard normal draws from a seeded Generator, served from a pre-drawn block (fast)."""

    def __init__(self, rng: np.random.Generator, block: int = 65536) -> None:
        self._rng = rng
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def normal(self) -> float:
        """One N(0, 1) draw."""
        if self._i >= len(self._buf):
            self._buf = self._rng.standard_normal(self._block).tolist()
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return v


@dataclass(frozen=True)
class ImuReading:
    """One sample: accel_frd [m/s^2] specific force, gyro_frd [rad/s], mag_frd [gauss],
    abs_pressure_hpa [hPa], temperature_c [degC], pressure_alt_m [m AMSL]."""

    accel_frd: tuple[float, float, float]
    gyro_frd: tuple[float, float, float]
    mag_frd: tuple[float, float, float]
    abs_pressure_hpa: float
    temperature_c: float
    pressure_alt_m: float


def world_to_body(q: tuple, v: tuple) -> tuple[float, float, float]:
    """R(q)^T v: a world (NED) vector in the body (FRD) frame, q unit (w, x, y, z); the
    operations of ``aerial_interfaces.frames.quat_to_matrix(q).T @ v`` in plain floats."""
    w, x, y, z = q
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    return (r00 * v[0] + r10 * v[1] + r20 * v[2],
            r01 * v[0] + r11 * v[1] + r21 * v[2],
            r02 * v[0] + r12 * v[1] + r22 * v[2])


class Imu:
    """IMU, magnetometer and barometer model, sampled on demand (biases integrate over time)."""

    GYRO_NOISE = 3e-3
    GYRO_BIAS0 = 2e-3
    GYRO_BIAS_RW = 1e-4
    ACCEL_NOISE = 0.05
    ACCEL_BIAS0 = 0.05
    ACCEL_BIAS_RW = 1e-3
    MAG_NOISE = 0.005
    BARO_NOISE_HPA = 0.012

    def __init__(self, noise: NoiseSource) -> None:
        self._n = noise
        n = noise.normal
        self.gyro_bias = [self.GYRO_BIAS0 * n() for _ in range(3)]
        self.accel_bias = [self.ACCEL_BIAS0 * n() for _ in range(3)]
        self._last_t: float | None = None

    def sample(self, t_s: float, q: tuple, omega_frd: tuple, acc_ned: tuple, pos_ned: tuple
               ) -> ImuReading:
        """A reading at sim time t_s for the given true state (FRD in NED)."""
        n = self._n.normal
        dt = 0.0 if self._last_t is None else max(0.0, t_s - self._last_t)
        self._last_t = t_s
        sd = math.sqrt(dt)
        for i in range(3):
            self.gyro_bias[i] += self.GYRO_BIAS_RW * sd * n()
            self.accel_bias[i] += self.ACCEL_BIAS_RW * sd * n()
        f = world_to_body(q, (acc_ned[0], acc_ned[1], acc_ned[2] - _G))
        accel = tuple(f[i] + self.accel_bias[i] + self.ACCEL_NOISE * n() for i in range(3))
        gyro = tuple(omega_frd[i] + self.gyro_bias[i] + self.GYRO_NOISE * n() for i in range(3))
        m = world_to_body(q, EARTH_MAG_NED_GAUSS)
        mag = tuple(m[i] + self.MAG_NOISE * n() for i in range(3))
        alt = ORIGIN_ALT_AMSL_M - pos_ned[2]
        p = pressure_hpa_at(alt) + self.BARO_NOISE_HPA * n()
        temp = 15.0 - 0.0065 * alt + 10.0  # ISA plus a warm board
        # pressure altitude from the noisy pressure (what PX4 reports)
        palt = (1.0 - (p / 1013.25) ** (1.0 / 5.25588)) / 2.25577e-5
        return ImuReading(accel, gyro, mag, p, temp, palt)  # type: ignore[arg-type]


class Estimator:
    """The EKF2 stand-in (see the module docstring)."""

    ATT_NOISE_RAD = math.radians(0.2)  # stationary sigma of the attitude error, per axis
    ATT_ERR_TAU_S = 20.0  # its correlation time
    RATE_NOISE = 3e-3
    DRIFT_TAU_S = 60.0
    DRIFT_SIGMA = (0.03, 0.03, 0.05)
    POS_NOISE = 0.005
    VEL_NOISE = 0.01
    EV_TIMEOUT_S = 0.5

    def __init__(self, params: ParamStore, noise: NoiseSource) -> None:
        self.params = params
        self._n = noise
        self.pos_err = [0.0, 0.0, 0.0]
        self.vel_err = [0.0, 0.0, 0.0]
        self.yaw_offset = 0.0
        self._t_prev: float | None = None
        self._history: deque[tuple[float, tuple, tuple, tuple]] = deque(maxlen=200)
        self.last_ev_time_s = -math.inf
        self.position_ned = (0.0, 0.0, 0.0)
        self.velocity_ned = (0.0, 0.0, 0.0)
        self.quaternion_wxyz = (1.0, 0.0, 0.0, 0.0)
        self.angular_velocity_frd = (0.0, 0.0, 0.0)
        self.att_err: list[float] | None = None  # rad per axis (body), drawn at the first update

    def vision_active(self, t_s: float) -> bool:
        """True while external vision is being fused (a sample within the last 0.5 s)."""
        return (t_s - self.last_ev_time_s) <= self.EV_TIMEOUT_S and self.params.get(
            "EKF2_EV_CTRL") != 0

    def update_attitude(self, q_true: tuple, omega_true: tuple, dt_s: float) -> None:
        """Attitude and rates estimate from truth (called at the rate-loop rate, every ``dt_s``)."""
        n = self._n.normal
        a = self.ATT_NOISE_RAD
        e = self.att_err
        if e is None:  # the first sample: from the stationary distribution
            e = self.att_err = [a * n(), a * n(), a * n()]
        else:
            phi = math.exp(-dt_s / self.ATT_ERR_TAU_S)
            k = a * math.sqrt(1.0 - phi * phi)
            e[0] = phi * e[0] + k * n()
            e[1] = phi * e[1] + k * n()
            e[2] = phi * e[2] + k * n()
        ex, ey, ez = e
        dq = (1.0, 0.5 * ex, 0.5 * ey, 0.5 * ez)
        q = quat_mul(q_true, dq)
        if self.yaw_offset != 0.0:
            q = quat_mul(quat_from_yaw(self.yaw_offset), q)
        s = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        if q[0] < 0.0:
            s = -s
        self.quaternion_wxyz = (q[0] * s, q[1] * s, q[2] * s, q[3] * s)
        r = self.RATE_NOISE
        self.angular_velocity_frd = (omega_true[0] + r * n(), omega_true[1] + r * n(),
                                     omega_true[2] + r * n())

    def update_position(self, t_s: float, pos_true: tuple, vel_true: tuple, q_true: tuple
                        ) -> None:
        """Position and velocity estimate (called at the position-loop rate)."""
        n = self._n.normal
        dt = 0.0 if self._t_prev is None else max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        self._history.append((t_s, pos_true, vel_true, q_true))
        ev_ctrl = int(self.params.get("EKF2_EV_CTRL"))
        active = self.vision_active(t_s)
        phi = math.exp(-dt / self.DRIFT_TAU_S)
        for i in range(3):
            fused = active and ((i < 2 and ev_ctrl & 1) or (i == 2 and ev_ctrl & 2))
            if not fused:
                sig = self.DRIFT_SIGMA[i]
                self.pos_err[i] = phi * self.pos_err[i] + sig * math.sqrt(1.0 - phi * phi) * n()
            if not (active and ev_ctrl & 4):
                self.vel_err[i] = 0.0
        self.position_ned = tuple(pos_true[i] + self.pos_err[i] + self.POS_NOISE * n()
                                  for i in range(3))  # type: ignore[assignment]
        self.velocity_ned = tuple(vel_true[i] + self.vel_err[i] + self.VEL_NOISE * n()
                                  for i in range(3))  # type: ignore[assignment]

    def _truth_at(self, stamp_s: float) -> tuple | None:
        if not self._history:
            return None
        best = None
        for entry in reversed(self._history):
            best = entry
            if entry[0] <= stamp_s:
                break
        return best

    def fuse_vision(self, t_s: float, position_ned: tuple, quaternion_wxyz: tuple | None,
                    velocity_ned: tuple | None, stamp_s: float | None) -> None:
        """Fuse one external-vision sample (finite values assumed, checked by the caller)."""
        ev_ctrl = int(self.params.get("EKF2_EV_CTRL"))
        if ev_ctrl == 0:
            return
        delay = self.params.get("EKF2_EV_DELAY") * 1e-3
        stamp = (t_s - delay) if stamp_s is None else min(stamp_s, t_s)
        ref = self._truth_at(stamp)
        if ref is None:
            return
        _, p_true, v_true, q_true = ref
        last = self.last_ev_time_s
        dt = min(max(t_s - last, 0.0), 0.2) if math.isfinite(last) else 0.02
        self.last_ev_time_s = t_s
        tau = 2.0 * self.params.get("EKF2_EVP_NOISE")
        k = 1.0 - math.exp(-dt / tau)
        for i in range(3):
            if (i < 2 and ev_ctrl & 1) or (i == 2 and ev_ctrl & 2):
                ev_err = position_ned[i] - p_true[i]
                self.pos_err[i] += k * (ev_err - self.pos_err[i])
        if velocity_ned is not None and ev_ctrl & 4:
            kv = 1.0 - math.exp(-dt / (2.0 * self.params.get("EKF2_EVV_NOISE")))
            for i in range(3):
                self.vel_err[i] += kv * ((velocity_ned[i] - v_true[i]) - self.vel_err[i])
        if quaternion_wxyz is not None and ev_ctrl & 8:
            ka = 1.0 - math.exp(-dt / (2.0 * self.params.get("EKF2_EVA_NOISE")))
            d = yaw_of(quaternion_wxyz) - yaw_of(q_true)
            d = (d + math.pi) % (2.0 * math.pi) - math.pi
            e = (d - self.yaw_offset + math.pi) % (2.0 * math.pi) - math.pi
            self.yaw_offset += ka * e
