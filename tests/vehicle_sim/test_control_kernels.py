"""The compiled rate PID and allocator (vehicle_sim.control_kernels) against the plain-float
reference they replace (the pre-numba RateControl.update / ControlAllocator.allocate, kept here
verbatim): bit-identical over seeded random inputs, saturating ones included."""

from __future__ import annotations

import math

import numpy as np

from vehicle_sim.control import ControlAllocator, RateControl
from vehicle_sim.control_kernels import rate_pid_allocate
from vehicle_sim.model import ROTOR_DIRECTIONS_FRD, ROTOR_SPIN
from vehicle_sim.params import ParamStore


class _RefRate:
    def __init__(self, gains: tuple) -> None:
        self.gains = gains
        self.rate_int = [0.0, 0.0, 0.0]

    def update(self, dt_s, rate, rate_sp, ang_acc, landed, sat_pos, sat_neg):
        out = [0.0, 0.0, 0.0]
        ri = self.rate_int
        for i, (kp, ki, kd, lim) in enumerate(self.gains):
            e = rate_sp[i] - rate[i]
            out[i] = kp * e + ri[i] - kd * ang_acc[i]
            if not landed:
                if sat_pos[i]:
                    e = min(e, 0.0)
                if sat_neg[i]:
                    e = max(e, 0.0)
                f = e / math.radians(400.0)
                f = max(0.0, 1.0 - f * f)
                v = ri[i] + f * ki * e * dt_s
                if math.isfinite(v):
                    ri[i] = min(max(v, -lim), lim)
        return (out[0], out[1], out[2])


class _RefAlloc:
    def __init__(self) -> None:
        self.m_roll = tuple(-d[1] for d in ROTOR_DIRECTIONS_FRD)
        self.m_pitch = tuple(d[0] for d in ROTOR_DIRECTIONS_FRD)
        self.m_yaw = tuple(float(s) for s in ROTOR_SPIN)
        self._nr = sum(v * v for v in self.m_roll)
        self._np = sum(v * v for v in self.m_pitch)
        self._ny = sum(v * v for v in self.m_yaw)
        self.sat_pos = (False, False, False)
        self.sat_neg = (False, False, False)
        self.achieved = (0.0, 0.0, 0.0)

    @staticmethod
    def _gain(vec, u, lo, hi):
        k_min = 0.0
        k_max = 0.0
        for i in range(6):
            d = vec[i]
            if abs(d) < 1e-7:
                continue
            if u[i] < lo:
                k = (lo - u[i]) / d
                k_min = min(k_min, k)
                k_max = max(k_max, k)
            if u[i] > hi:
                k = (hi - u[i]) / d
                k_min = min(k_min, k)
                k_max = max(k_max, k)
        return k_min + k_max

    def _desat(self, u, vec, lo, hi, increase_only=False):
        k = self._gain(vec, u, lo, hi)
        if increase_only and k < 0.0:
            return
        for i in range(6):
            u[i] += k * vec[i]
        k = 0.5 * self._gain(vec, u, lo, hi)
        for i in range(6):
            u[i] += k * vec[i]

    def allocate(self, roll, pitch, yaw, thrust):
        mr, mp, my = self.m_roll, self.m_pitch, self.m_yaw
        u = [thrust + roll * mr[i] + pitch * mp[i] for i in range(6)]
        down = (-1.0,) * 6
        if min(u) < 0.0 or max(u) > 1.0:
            self._desat(u, down, 0.0, 1.0, increase_only=True)
            self._desat(u, mr, 0.0, 1.0)
            self._desat(u, mp, 0.0, 1.0)
        u = [u[i] + yaw * my[i] for i in range(6)]
        if min(u) < 0.0 or max(u) > 1.15:
            self._desat(u, my, 0.0, 1.15)
        if max(u) > 1.0:
            self._desat(u, down, 0.0, 1.0, increase_only=True)
        u = [0.0 if v < 0.0 else (1.0 if v > 1.0 else v) for v in u]
        ar = sum(u[i] * mr[i] for i in range(6)) / self._nr
        ap = sum(u[i] * mp[i] for i in range(6)) / self._np
        ay = sum(u[i] * my[i] for i in range(6)) / self._ny
        self.achieved = (ar, ap, ay)
        eps = 1e-4
        self.sat_pos = (ar < roll - eps, ap < pitch - eps, ay < yaw - eps)
        self.sat_neg = (ar > roll + eps, ap > pitch + eps, ay > yaw + eps)
        return u


def _bits(x: float) -> int:
    return int(np.float64(x).view(np.int64))


def test_allocator_is_bit_identical_to_the_reference() -> None:
    rng = np.random.default_rng(20261222)
    ref, fast = _RefAlloc(), ControlAllocator()
    for _ in range(20000):
        scale = rng.choice([0.01, 0.2, 1.0, 3.0])  # unsaturated to deeply saturated
        roll, pitch, yaw = (float(v) for v in rng.normal(0.0, scale, 3))
        thrust = float(rng.uniform(-0.2, 1.2))
        u_ref = ref.allocate(roll, pitch, yaw, thrust)
        u = fast.allocate(roll, pitch, yaw, thrust)
        assert [_bits(v) for v in u] == [_bits(v) for v in u_ref]
        assert [_bits(v) for v in fast.achieved] == [_bits(v) for v in ref.achieved]
        assert fast.sat_pos == ref.sat_pos and fast.sat_neg == ref.sat_neg


def test_rate_pid_and_allocation_are_bit_identical_to_the_reference() -> None:
    """The fused call VehicleSim's 500 Hz tick makes, over 20,000 chained ticks."""
    rng = np.random.default_rng(11)
    params = ParamStore()
    rc, al = RateControl(params), ControlAllocator()
    ref_rc, ref_al = _RefRate(tuple(tuple(row) for row in rc.current_gains().tolist())), _RefAlloc()
    for k in range(20000):
        scale = rng.choice([0.05, 1.0, 8.0])
        w = tuple(float(v) for v in rng.normal(0.0, scale, 3))
        sp = tuple(float(v) for v in rng.normal(0.0, scale, 3))
        aa = tuple(float(v) for v in rng.normal(0.0, 10.0 * scale, 3))
        landed = bool(k % 97 == 0)
        thrust = float(rng.uniform(0.0, 1.0))
        torque = ref_rc.update(0.002, w, sp, aa, landed, ref_al.sat_pos, ref_al.sat_neg)
        u_ref = ref_al.allocate(*torque, thrust)
        al.sat_bits = rate_pid_allocate(0.002, *w, *sp, *aa, landed, rc.current_gains(),
                                        rc.rate_int, al.sat_bits, thrust, al.mix,
                                        al.mix_norm_sq, al.u, al._achieved)
        assert [_bits(v) for v in al.u.tolist()] == [_bits(v) for v in u_ref]
        assert [_bits(v) for v in rc.rate_int] == [_bits(v) for v in ref_rc.rate_int]
        assert al.sat_pos == ref_al.sat_pos and al.sat_neg == ref_al.sat_neg


def test_rate_pid_matches_the_reference_with_saturation_flags() -> None:
    rng = np.random.default_rng(5)
    params = ParamStore()
    rc = RateControl(params)
    ref = _RefRate(tuple(tuple(row) for row in rc.current_gains().tolist()))
    for _ in range(5000):
        w = tuple(float(v) for v in rng.normal(0.0, 2.0, 3))
        sp = tuple(float(v) for v in rng.normal(0.0, 2.0, 3))
        aa = tuple(float(v) for v in rng.normal(0.0, 20.0, 3))
        sat_pos = tuple(bool(b) for b in rng.integers(0, 2, 3))
        sat_neg = tuple(bool(b) for b in rng.integers(0, 2, 3))
        out = rc.update(0.002, w, sp, aa, False, sat_pos, sat_neg)
        out_ref = ref.update(0.002, w, sp, aa, False, sat_pos, sat_neg)
        assert [_bits(v) for v in out] == [_bits(v) for v in out_ref]
        assert [_bits(v) for v in rc.rate_int] == [_bits(v) for v in ref.rate_int]


def test_plain_float_rotation_to_quat_is_bit_identical_to_matrix_to_quat() -> None:
    """thrust_to_attitude's Shepperd conversion against aerial_interfaces.frames.matrix_to_quat,
    over random rotations (every branch) and random thrust vectors / yaws."""
    from aerial_interfaces.frames import matrix_to_quat, quat_to_matrix
    from vehicle_sim.control import _rotation_to_quat

    rng = np.random.default_rng(3)
    for _ in range(20000):
        q = rng.normal(size=4)
        m = quat_to_matrix(q / np.linalg.norm(q))
        ref = matrix_to_quat(m)
        got = _rotation_to_quat(*(float(v) for v in m.reshape(9)))
        assert [_bits(v) for v in got] == [_bits(float(v)) for v in ref]
