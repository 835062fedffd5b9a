"""PX4's multicopter control cascade, in plain floats (no numpy in the loop: a 3-vector np.cross
costs ~16 us, this whole cascade ~30 us a rate tick).

position P -> velocity PID -> acceleration -> thrust vector and attitude (tilt limit,
MPC_THR_HOVER) -> quaternion attitude P with yaw weight -> body-rate PID -> control allocation for
the hexa x with PX4's sequential desaturation.

The structure follows PX4's PositionControl, ControlMath::thrustToAttitude, AttitudeControl,
RateControl and ControlAllocationSequentialDesaturation (mixAirmodeDisabled); the code is written
from their documented behaviour. Conventions: NED world, FRD body, quaternions (w, x, y, z) of FRD
in NED; NaN in a setpoint component means "not controlled", as in PX4's uORB setpoints.

Tuning for the 9 kg hexarotor (defaults in :mod:`vehicle_sim.params`; PX4's in brackets):

* torques are normalized as in PX4: a roll command of 1 is the mix that changes each rotor by its
  unit lever arm, so 1 = 3 * L * T_max = 40.5 N m on roll and pitch and 6 * KM * T_max = 3.6 N m on
  yaw. With Ixx ~ 0.5 kg m^2 (body 0.30 + the sideways arms), PX4's MC_ROLLRATE_P = 0.15 already
  gives a rate-loop crossover near 12 rad/s, below the 20 rad/s of the 0.05 s motor lag, so P and D
  are kept. The arms move the centre of mass by up to ~3 cm (a 2-3 N m torque), so the rate
  integrators MC_ROLLRATE_I / MC_PITCHRATE_I are raised to 0.8 [0.2] and the attitude gains
  MC_ROLL_P / MC_PITCH_P to 6.0 [4.0]. 60 s hover at 10 m with the arms sweeping (the test in
  tests/vehicle_sim/test_hover.py), maximum / RMS horizontal error: PX4's values 0.17 / 0.10 m in
  phase and 0.21 / 0.14 m in opposite phase; these 0.05 / 0.025 m and 0.05 / 0.031 m.
* yaw has only drag torque (3.6 N m per unit on Izz ~ 0.75 kg m^2): PX4's MC_YAWRATE_P = 0.2 gives
  ~1 rad/s of bandwidth, slower than the yaw attitude loop, and 90 deg yaw steps swung +-20 deg;
  MC_YAWRATE_P = 0.8 [0.2], MC_YAWRATE_I = 0.3 [0.1] settle them without overshoot.
* outer loops keep PX4's defaults (MPC_*, MC_YAW_P, MC_YAW_WEIGHT) except MPC_THR_HOVER = 0.49
  [0.5], the hover thrust of 9 kg on six 30 N rotors, so the thrust trim is right from take-off.
"""

from __future__ import annotations

import math

import numpy as np

from aerial_interfaces.frames import matrix_to_quat
from vehicle_sim import control_kernels as _k
from vehicle_sim.model import ROTOR_DIRECTIONS_FRD, ROTOR_SPIN
from vehicle_sim.params import ParamStore

__all__ = [
    "ONE_G",
    "PositionControl",
    "AttitudeControl",
    "RateControl",
    "ControlAllocator",
    "thrust_to_attitude",
    "quat_mul",
    "quat_conj",
    "quat_from_yaw",
    "yaw_of",
]

ONE_G = 9.80665
_NAN = float("nan")


def _isnan(x: float) -> bool:
    return x != x


def quat_mul(a: tuple, b: tuple) -> tuple[float, float, float, float]:
    """Hamilton product a * b of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conj(q: tuple) -> tuple[float, float, float, float]:
    """Inverse of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_from_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    """Rotation about NED down by yaw_rad."""
    return (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))


def yaw_of(q: tuple) -> float:
    """ZYX yaw [rad] of an FRD-in-NED quaternion."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _dcm_z(q: tuple) -> tuple[float, float, float]:
    """Third column of the rotation matrix of q (body z in world)."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def _quat_from_two_vectors(u: tuple, v: tuple) -> tuple[float, float, float, float]:
    """Shortest rotation taking unit vector u onto unit vector v."""
    cx = u[1] * v[2] - u[2] * v[1]
    cy = u[2] * v[0] - u[0] * v[2]
    cz = u[0] * v[1] - u[1] * v[0]
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    w = 1.0 + d
    if w < 1e-9:  # antiparallel: any perpendicular axis
        if abs(u[0]) > abs(u[2]):
            cx, cy, cz = -u[1], u[0], 0.0
        else:
            cx, cy, cz = 0.0, -u[2], u[1]
        w = 0.0
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def thrust_to_attitude(thr_x: float, thr_y: float, thr_z: float, yaw_rad: float
                       ) -> tuple[tuple[float, float, float, float], float]:
    """Attitude setpoint (FRD in NED) and collective thrust [0..1] of a NED thrust vector.

    As PX4's ControlMath::thrustToAttitude/bodyzToAttitude: body z is opposite the thrust vector,
    body x is the yaw direction projected into the plane normal to body z. The quaternion has
    w >= 0 (q and -q are the same attitude; :class:`AttitudeControl` is indifferent to the sign).
    """
    bx, by, bz = -thr_x, -thr_y, -thr_z
    n = math.sqrt(bx * bx + by * by + bz * bz)
    if n < 1e-9:
        bx, by, bz, n = 0.0, 0.0, 1.0, 1.0
    bx, by, bz = bx / n, by / n, bz / n
    # y_C = (-sin yaw, cos yaw, 0); body_x = y_C x body_z
    yx, yy = -math.sin(yaw_rad), math.cos(yaw_rad)
    xx = yy * bz
    xy = -yx * bz
    xz = yx * by - yy * bx
    if bz < 0.0:
        xx, xy, xz = -xx, -xy, -xz
    if abs(bz) < 1e-6:
        xx, xy, xz = 0.0, 0.0, 1.0
    m = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / m, xy / m, xz / m
    # body_y = body_z x body_x
    yx_ = by * xz - bz * xy
    yy_ = bz * xx - bx * xz
    yz_ = bx * xy - by * xx
    # columns: body x, y, z in NED; the one rotation -> quaternion of the tree (w >= 0)
    try:
        q = _rotation_to_quat(xx, yx_, bx, xy, yy_, by, xz, yz_, bz)
    except ZeroDivisionError:  # a degenerate matrix: numpy's inf/NaN semantics
        qa = matrix_to_quat(np.array([[xx, yx_, bx], [xy, yy_, by], [xz, yz_, bz]]))
        q = (float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3]))
    return q, n


def _rotation_to_quat(m00: float, m01: float, m02: float, m10: float, m11: float, m12: float,
                      m20: float, m21: float, m22: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w >= 0) of a rotation matrix (row-major entries), Shepperd's method: the
    operations of aerial_interfaces.frames.matrix_to_quat in plain floats (bit-identical, a
    fraction of the cost of the numpy version)."""
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    if not w >= 0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


class PositionControl:
    """PX4's PositionControl: position P, velocity PID with anti-windup, acceleration -> thrust.

    Gains and limits are read from the ParamStore at each update (PARAM_SET acts live).
    """

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Zero the velocity integrator (at arming and on take-off, as PX4)."""
        self.vel_int = [0.0, 0.0, 0.0]
        self.vel_sp = (0.0, 0.0, 0.0)
        self.acc_sp = (0.0, 0.0, 0.0)
        self.thr_sp = (0.0, 0.0, 0.0)

    def update(
        self,
        dt_s: float,
        pos: tuple, vel: tuple, vel_dot: tuple,
        pos_sp: tuple, vel_sp_ff: tuple, acc_sp_ff: tuple,
        vel_max_xy: float | None = None,
        vel_max_up: float | None = None,
        vel_max_dn: float | None = None,
    ) -> tuple[float, float, float]:
        """One update; returns the normalized thrust vector in NED (|thr| ~ collective thrust).

        pos_sp, vel_sp_ff, acc_sp_ff: NED 3-tuples, NaN for an uncontrolled component.
        """
        p = self.params
        xy_p = p.get("MPC_XY_P")
        z_p = p.get("MPC_Z_P")
        vmax_xy = p.get("MPC_XY_VEL_MAX") if vel_max_xy is None else vel_max_xy
        vmax_up = p.get("MPC_Z_VEL_MAX_UP") if vel_max_up is None else vel_max_up
        vmax_dn = p.get("MPC_Z_VEL_MAX_DN") if vel_max_dn is None else vel_max_dn
        # --- position control: P + velocity feed-forward (NaN-aware) ---
        vs = [0.0, 0.0, 0.0]
        for i, gain in ((0, xy_p), (1, xy_p), (2, z_p)):
            e = pos_sp[i] - pos[i]
            ff = vel_sp_ff[i]
            if _isnan(e):
                vs[i] = ff
            elif _isnan(ff):
                vs[i] = e * gain
            else:
                vs[i] = e * gain + ff
        # Horizontal saturation (PX4 keeps the feed-forward's direction priority; a plain norm
        # limit is equivalent when the feed-forward alone is within the limit).
        if not (_isnan(vs[0]) or _isnan(vs[1])):
            nxy = math.hypot(vs[0], vs[1])
            if nxy > vmax_xy > 0.0:
                vs[0] *= vmax_xy / nxy
                vs[1] *= vmax_xy / nxy
        if not _isnan(vs[2]):
            vs[2] = min(max(vs[2], -vmax_up), vmax_dn)
        self.vel_sp = (vs[0], vs[1], vs[2])

        # --- velocity PID -> acceleration ---
        gp = (p.get("MPC_XY_VEL_P_ACC"), p.get("MPC_XY_VEL_P_ACC"), p.get("MPC_Z_VEL_P_ACC"))
        gi = (p.get("MPC_XY_VEL_I_ACC"), p.get("MPC_XY_VEL_I_ACC"), p.get("MPC_Z_VEL_I_ACC"))
        gd = (p.get("MPC_XY_VEL_D_ACC"), p.get("MPC_XY_VEL_D_ACC"), p.get("MPC_Z_VEL_D_ACC"))
        acc = [0.0, 0.0, 0.0]
        verr = [0.0, 0.0, 0.0]
        vi = self.vel_int
        for i in range(3):
            e = vs[i] - vel[i]
            verr[i] = e
            a_vel = e * gp[i] + vi[i] - vel_dot[i] * gd[i]
            a_ff = acc_sp_ff[i]
            if _isnan(a_vel):
                acc[i] = 0.0 if _isnan(a_ff) else a_ff
            else:
                acc[i] = a_vel if _isnan(a_ff) else a_vel + a_ff
        self.acc_sp = (acc[0], acc[1], acc[2])

        # --- acceleration -> thrust vector (PX4 _accelerationControl) ---
        hover = p.get("MPC_THR_HOVER")
        thr_min = p.get("MPC_THR_MIN")
        thr_max = p.get("MPC_THR_MAX")
        tilt_max = math.radians(p.get("MPC_TILTMAX_AIR"))
        z_sf = -ONE_G + acc[2]
        bx, by, bz = -acc[0], -acc[1], -z_sf
        n = math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / n, by / n, bz / n
        # limit tilt of body_z (here "up" = (0, 0, 1) in the body_z convention: thrust opposite)
        cos_t = bz
        if cos_t < math.cos(tilt_max):
            nxy = math.hypot(bx, by)
            if nxy < 1e-9:
                bx, by, bz = 0.0, 0.0, 1.0
            else:
                s = math.sin(tilt_max)
                bx, by, bz = bx / nxy * s, by / nxy * s, math.cos(tilt_max)
        thrust_ned_z = acc[2] * (hover / ONE_G) - hover
        cos_nb = bz
        collective = min(thrust_ned_z / cos_nb, -thr_min)
        tx, ty, tz = bx * collective, by * collective, bz * collective

        # --- saturation, vertical priority with a horizontal margin; anti-windup ---
        if (tz >= -thr_min and verr[2] >= 0.0) or (tz <= -thr_max and verr[2] <= 0.0):
            verr[2] = 0.0
        txy = math.hypot(tx, ty)
        margin = p.get("MPC_THR_XY_MARG")
        alloc_h = min(txy, margin)
        tz_max_sq = thr_max * thr_max - alloc_h * alloc_h
        tz = max(tz, -math.sqrt(max(tz_max_sq, 0.0)))
        txy_max_sq = thr_max * thr_max - tz * tz
        txy_max = math.sqrt(txy_max_sq) if txy_max_sq > 0.0 else 0.0
        if txy > txy_max:
            tx, ty = tx / txy * txy_max, ty / txy * txy_max
        # tracking anti-windup for the horizontal integrator (Rundqwist 1990, as PX4)
        k = ONE_G / hover
        ax_prod, ay_prod = tx * k, ty * k
        if acc[0] * acc[0] + acc[1] * acc[1] > ax_prod * ax_prod + ay_prod * ay_prod:
            lim_x, lim_y = ax_prod, ay_prod
        else:
            lim_x, lim_y = acc[0], acc[1]
        arw = 2.0 / gp[0] if gp[0] > 0.0 else 0.0
        verr[0] -= arw * (acc[0] - lim_x)
        verr[1] -= arw * (acc[1] - lim_y)
        for i in range(3):
            e = verr[i]
            if not _isnan(e):
                vi[i] += e * gi[i] * dt_s
        # Keep the vertical integrator within what thrust can produce (PX4 constrains it too).
        vi[2] = min(max(vi[2], -ONE_G), ONE_G)
        self.thr_sp = (tx, ty, tz)
        return self.thr_sp


class AttitudeControl:
    """PX4's quaternion attitude P controller with yaw weight and rate limits."""

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self._version = -1
        self._gains: tuple = ()

    def _current_gains(self) -> tuple:
        """(yaw weight, [kp roll, pitch, yaw / yaw weight], rate limits [rad/s]), re-read after
        any PARAM_SET (the ParamStore version changes)."""
        p = self.params
        if p.version != self._version:
            yaw_w = min(max(p.get("MC_YAW_WEIGHT"), 0.0), 1.0)
            kp = [p.get("MC_ROLL_P"), p.get("MC_PITCH_P"), p.get("MC_YAW_P")]
            if yaw_w > 1e-4:
                kp[2] /= yaw_w
            lim = (math.radians(p.get("MC_ROLLRATE_MAX")), math.radians(p.get("MC_PITCHRATE_MAX")),
                   math.radians(p.get("MC_YAWRATE_MAX")))
            self._gains = (yaw_w, tuple(kp), lim)
            self._version = p.version
        return self._gains

    def update(self, q: tuple, qd: tuple, yawspeed_ff: float = _NAN) -> tuple[float, float, float]:
        """Body-rate setpoint [rad/s] FRD from attitude q and setpoint qd (FRD in NED)."""
        yaw_w, kp, lim = self._current_gains()
        ez = _dcm_z(q)
        ezd = _dcm_z(qd)
        qd_red = _quat_from_two_vectors(ez, ezd)
        if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
            qd_red = qd
        else:
            qd_red = quat_mul(qd_red, q)
        q_mix = quat_mul(quat_conj(qd_red), qd)
        if q_mix[0] < 0.0:
            q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
        w0 = min(max(q_mix[0], -1.0), 1.0)
        w3 = min(max(q_mix[3], -1.0), 1.0)
        qd = quat_mul(qd_red, (math.cos(yaw_w * math.acos(w0)), 0.0, 0.0,
                               math.sin(yaw_w * math.asin(w3))))
        qe = quat_mul(quat_conj(q), qd)
        s = 2.0 if qe[0] >= 0.0 else -2.0
        rates = [s * qe[1] * kp[0], s * qe[2] * kp[1], s * qe[3] * kp[2]]
        if not _isnan(yawspeed_ff):
            # q^-1 * dcm_z of the world z: world down expressed in the body
            w, x, y, z = q
            rates[0] += 2.0 * (x * z - w * y) * yawspeed_ff
            rates[1] += 2.0 * (y * z + w * x) * yawspeed_ff
            rates[2] += (1.0 - 2.0 * (x * x + y * y)) * yawspeed_ff
        return (min(max(rates[0], -lim[0]), lim[0]), min(max(rates[1], -lim[1]), lim[1]),
                min(max(rates[2], -lim[2]), lim[2]))


class RateControl:
    """PX4's body-rate PID with saturation-aware integration (normalized torque out).

    The arithmetic is :func:`vehicle_sim.control_kernels.rate_pid` (numba, bit-identical to the
    plain-float form); ``rate_int`` is a numpy [3] array the kernel integrates in place.
    """

    _NAMES = (("MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D", "MC_RR_INT_LIM"),
              ("MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D", "MC_PR_INT_LIM"),
              ("MC_YAWRATE_P", "MC_YAWRATE_I", "MC_YAWRATE_D", "MC_YR_INT_LIM"))

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self._version = -1
        self._gains = np.zeros((3, 4))
        self.rate_int = np.zeros(3)

    def reset(self) -> None:
        """Zero the integrators."""
        self.rate_int.fill(0.0)

    def current_gains(self) -> np.ndarray:
        """[3, 4]: (P, I, D, integrator limit) of roll, pitch, yaw; re-read after a PARAM_SET."""
        p = self.params
        if p.version != self._version:  # re-read after any PARAM_SET (cheap check per call)
            g = p.get
            self._gains = np.array([[float(g(n)) for n in names] for names in self._NAMES])
            self._version = p.version
        return self._gains

    def update(self, dt_s: float, rate: tuple, rate_sp: tuple, ang_acc: tuple, landed: bool,
               sat_pos: tuple, sat_neg: tuple) -> tuple[float, float, float]:
        """Normalized torque (roll, pitch, yaw) FRD; sat_pos/sat_neg: allocator saturation flags
        of the previous step (no further integration into a saturated direction)."""
        sat = 0
        for i in range(3):
            if sat_pos[i]:
                sat |= 1 << i
            if sat_neg[i]:
                sat |= 1 << (3 + i)
        return _k.rate_pid(float(dt_s), float(rate[0]), float(rate[1]), float(rate[2]),
                           float(rate_sp[0]), float(rate_sp[1]), float(rate_sp[2]),
                           float(ang_acc[0]), float(ang_acc[1]), float(ang_acc[2]),
                           bool(landed), self.current_gains(), self.rate_int, sat)


class ControlAllocator:
    """Hexa x allocation: normalized torque and collective thrust -> six motor commands [0..1].

    Mix columns (SIH numbering, see vehicle_sim.model): roll -y_i, pitch x_i, yaw spin_i, thrust 1,
    with (x_i, y_i) the unit arm directions (FRD). The columns are orthogonal, so the achieved
    torque is a projection. Saturation as PX4's mixAirmodeDisabled: reduce thrust only, then
    reduce roll, then pitch, then add yaw in the remaining room (15 % headroom), and finally
    reduce thrust only again. The arithmetic is :func:`vehicle_sim.control_kernels.allocate_hexa`
    (numba, bit-identical to the plain-float form).
    """

    def __init__(self) -> None:
        self.m_roll = tuple(-d[1] for d in ROTOR_DIRECTIONS_FRD)
        self.m_pitch = tuple(d[0] for d in ROTOR_DIRECTIONS_FRD)
        self.m_yaw = tuple(float(s) for s in ROTOR_SPIN)
        self.mix = np.array([self.m_roll, self.m_pitch, self.m_yaw], dtype=float)
        self.mix_norm_sq = np.array([sum(v * v for v in col)
                                     for col in (self.m_roll, self.m_pitch, self.m_yaw)])
        #: saturation bits of the last allocation: bit i axis i (roll, pitch, yaw) saturated
        #: positive, bit 3 + i negative
        self.sat_bits = 0
        self.u = np.zeros(6)
        self._achieved = np.zeros(3)

    @property
    def sat_pos(self) -> tuple[bool, bool, bool]:
        """Per axis (roll, pitch, yaw): the achieved torque fell short of a larger command."""
        b = self.sat_bits
        return (bool(b & 1), bool(b & 2), bool(b & 4))

    @property
    def sat_neg(self) -> tuple[bool, bool, bool]:
        """Per axis: the achieved torque exceeded a smaller (more negative) command."""
        b = self.sat_bits
        return (bool(b & 8), bool(b & 16), bool(b & 32))

    @property
    def achieved(self) -> tuple[float, float, float]:
        """Torque (roll, pitch, yaw) the last motor commands produce (projection on the mix)."""
        a = self._achieved
        return (float(a[0]), float(a[1]), float(a[2]))

    def allocate(self, roll: float, pitch: float, yaw: float, thrust: float) -> list[float]:
        """Motor commands for normalized torque (roll, pitch, yaw) and collective thrust 0..1."""
        self.sat_bits = _k.allocate_hexa(float(roll), float(pitch), float(yaw), float(thrust),
                                         self.mix, self.mix_norm_sq, self.u, self._achieved)
        return self.u.tolist()
