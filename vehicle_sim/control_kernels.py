"""The 500 Hz inner loop compiled with numba: PX4's body-rate PID and the hexa-x allocator.

These are the same floating-point operations, in the same order, as the plain-Python reference
(PX4's RateControl::update and ControlAllocationSequentialDesaturation::mixAirmodeDisabled, see
:mod:`vehicle_sim.control`), so the results are bit-identical: numba compiles without fast-math,
so LLVM neither reassociates nor contracts a*b+c into an FMA. Python's ``min(a, b)`` /
``max(a, b)`` (keep ``a`` unless ``b < a`` / ``b > a``, which fixes what NaN and signed zeros
give) are spelled out as :func:`_pymin` / :func:`_pymax`.

State lives in small numpy arrays owned by the Python objects (``rate_int`` [3], the motor
commands [6], the achieved torque [3]); the allocator's saturation flags travel as one int,
bit i = axis i (roll, pitch, yaw) saturated positive, bit 3 + i = saturated negative.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["rate_pid", "allocate_hexa", "rate_pid_allocate", "warm_up", "RATE_INT_ERROR_SCALE"]

#: PX4 RateControl: the integrator gain fades out with (e / 400 deg/s)^2 [rad/s]
RATE_INT_ERROR_SCALE = math.radians(400.0)
_SAT_EPS = 1e-4


@numba.njit(cache=True, inline="always")
def _pymin(a: float, b: float) -> float:
    return b if b < a else a


@numba.njit(cache=True, inline="always")
def _pymax(a: float, b: float) -> float:
    return b if b > a else a


@numba.njit(cache=True)
def rate_pid(dt_s, w0, w1, w2, sp0, sp1, sp2, aa0, aa1, aa2, landed, gains, rate_int, sat):
    """Normalized torque (roll, pitch, yaw) FRD of PX4's rate PID; integrates ``rate_int`` in
    place. gains: [3, 4] rows (P, I, D, integrator limit); sat: the allocator's flag bits of the
    previous step (no integration further into a saturated direction)."""
    rate = (w0, w1, w2)
    rate_sp = (sp0, sp1, sp2)
    ang_acc = (aa0, aa1, aa2)
    o = np.empty(3)
    for i in range(3):
        kp = gains[i, 0]
        ki = gains[i, 1]
        kd = gains[i, 2]
        lim = gains[i, 3]
        e = rate_sp[i] - rate[i]
        o[i] = kp * e + rate_int[i] - kd * ang_acc[i]
        if not landed:
            if (sat >> i) & 1:
                e = _pymin(e, 0.0)
            if (sat >> (3 + i)) & 1:
                e = _pymax(e, 0.0)
            f = e / RATE_INT_ERROR_SCALE
            f = _pymax(0.0, 1.0 - f * f)
            v = rate_int[i] + f * ki * e * dt_s
            if math.isfinite(v):
                rate_int[i] = _pymin(_pymax(v, -lim), lim)
    return o[0], o[1], o[2]


@numba.njit(cache=True, inline="always")
def _gain(vec, u, lo, hi):
    k_min = 0.0
    k_max = 0.0
    for i in range(6):
        d = vec[i]
        if abs(d) < 1e-7:
            continue
        if u[i] < lo:
            k = (lo - u[i]) / d
            k_min = _pymin(k_min, k)
            k_max = _pymax(k_max, k)
        if u[i] > hi:
            k = (hi - u[i]) / d
            k_min = _pymin(k_min, k)
            k_max = _pymax(k_max, k)
    return k_min + k_max


@numba.njit(cache=True, inline="always")
def _desat(u, vec, lo, hi, increase_only):
    k = _gain(vec, u, lo, hi)
    if increase_only and k < 0.0:
        return
    for i in range(6):
        u[i] += k * vec[i]
    k = 0.5 * _gain(vec, u, lo, hi)
    for i in range(6):
        u[i] += k * vec[i]


@numba.njit(cache=True, inline="always")
def _list_min(u):
    m = u[0]
    for i in range(1, u.shape[0]):
        if u[i] < m:
            m = u[i]
    return m


@numba.njit(cache=True, inline="always")
def _list_max(u):
    m = u[0]
    for i in range(1, u.shape[0]):
        if u[i] > m:
            m = u[i]
    return m


@numba.njit(cache=True)
def allocate_hexa(roll, pitch, yaw, thrust, mix, mix_norm_sq, u, achieved):
    """Six motor commands [0..1] into ``u`` for normalized torque and collective thrust, with
    PX4's sequential desaturation (thrust down, roll, pitch, yaw in 15 % headroom, thrust down);
    the achieved torque into ``achieved``; returns the saturation flag bits.

    mix: [3, 6] columns roll, pitch, yaw; mix_norm_sq: their squared norms."""
    mr = mix[0]
    mp = mix[1]
    my = mix[2]
    down = np.full(6, -1.0)  # "increase" along this vector lowers the thrust
    for i in range(6):
        u[i] = thrust + roll * mr[i] + pitch * mp[i]
    if _list_min(u) < 0.0 or _list_max(u) > 1.0:
        _desat(u, down, 0.0, 1.0, True)
        _desat(u, mr, 0.0, 1.0, False)
        _desat(u, mp, 0.0, 1.0, False)
    for i in range(6):
        u[i] = u[i] + yaw * my[i]
    if _list_min(u) < 0.0 or _list_max(u) > 1.15:
        _desat(u, my, 0.0, 1.15, False)
    if _list_max(u) > 1.0:
        _desat(u, down, 0.0, 1.0, True)
    for i in range(6):
        v = u[i]
        u[i] = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
    sr = 0.0
    sp = 0.0
    sy = 0.0
    for i in range(6):
        sr += u[i] * mr[i]
    for i in range(6):
        sp += u[i] * mp[i]
    for i in range(6):
        sy += u[i] * my[i]
    ar = sr / mix_norm_sq[0]
    ap = sp / mix_norm_sq[1]
    ay = sy / mix_norm_sq[2]
    achieved[0] = ar
    achieved[1] = ap
    achieved[2] = ay
    sat = 0
    if ar < roll - _SAT_EPS:
        sat |= 1
    if ap < pitch - _SAT_EPS:
        sat |= 2
    if ay < yaw - _SAT_EPS:
        sat |= 4
    if ar > roll + _SAT_EPS:
        sat |= 8
    if ap > pitch + _SAT_EPS:
        sat |= 16
    if ay > yaw + _SAT_EPS:
        sat |= 32
    return sat


@numba.njit(cache=True)
def rate_pid_allocate(dt_s, w0, w1, w2, sp0, sp1, sp2, aa0, aa1, aa2, landed, gains, rate_int,
                      sat, thrust, mix, mix_norm_sq, u, achieved):
    """:func:`rate_pid` then :func:`allocate_hexa` in one call (one Python round trip per
    500 Hz tick); returns the new saturation flag bits."""
    r, p, y = rate_pid(dt_s, w0, w1, w2, sp0, sp1, sp2, aa0, aa1, aa2, landed, gains, rate_int,
                       sat)
    return allocate_hexa(r, p, y, thrust, mix, mix_norm_sq, u, achieved)


def warm_up() -> None:
    """Load (from numba's on-disk cache, or compile) the kernels now, with the argument types
    VehicleSim passes, so the first armed 500 Hz tick does not stall for it (a fresh process
    would otherwise pause ~1 s at arming while MAVLink streams stop). Cheap once loaded."""
    gains = np.zeros((3, 4))
    mix = np.zeros((3, 6))
    norms = np.ones(3)
    rate_pid_allocate(0.002, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, True, gains,
                      np.zeros(3), 0, 0.0, mix, norms, np.zeros(6), np.zeros(3))
    rate_pid(0.002, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, True, gains, np.zeros(3), 0)
    allocate_hexa(0.0, 0.0, 0.0, 0.0, mix, norms, np.zeros(6), np.zeros(3))
