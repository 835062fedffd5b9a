"""Frame and unit conversions, in one place for the whole project.

Conventions:

* MAVLink/PX4 use a local world frame NED (x north, y east, z down) and a body frame FRD
  (x forward, y right, z down).
* The kinematic models (URDF, Pinocchio, MuJoCo) use a z-up world frame NWU (x north, y west,
  z up) and the body frame FLU (x forward, y left, z up), as ROS does for bodies.

  NWU is the z-up twin of NED obtained by flipping y and z, so x stays north in both and a yaw
  of zero points the nose north in both: p_nwu = diag(1, -1, -1) p_ned, and the same flip maps
  FRD <-> FLU. (ROS's ENU is also provided, for users who exchange data with ROS tools.)

Quaternions are (w, x, y, z) everywhere (``quaternion_wxyz``), Hamilton convention,
active rotation from the child frame to the parent frame.

The vehicle simulator imports this module too (the dependency goes sim -> companion only).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FLIP",
    "ned_to_nwu",
    "nwu_to_ned",
    "frd_to_flu",
    "flu_to_frd",
    "quat_ned_frd_to_nwu_flu",
    "quat_nwu_flu_to_ned_frd",
    "quat_to_matrix",
    "matrix_to_quat",
    "quat_multiply",
    "quat_to_euler_zyx",
    "euler_zyx_to_quat",
    "yaw_ned_to_nwu",
    "yaw_nwu_to_ned",
    "wrap_pi",
    "ned_to_enu",
    "enu_to_ned",
]

#: The rotation diag(1, -1, -1): a rotation of pi about x, which maps NED <-> z-up and FRD <-> FLU.
FLIP = np.diag([1.0, -1.0, -1.0])
# The same rotation as a quaternion (w, x, y, z).
_FLIP_Q = np.array([0.0, 1.0, 0.0, 0.0])


def ned_to_nwu(v_ned: ArrayLike) -> NDArray[np.float64]:
    """A position or velocity from NED to NWU (the z-up world frame of the models)."""
    v = np.asarray(v_ned, dtype=float)
    return v * np.array([1.0, -1.0, -1.0])


nwu_to_ned = ned_to_nwu  # the flip is its own inverse
frd_to_flu = ned_to_nwu
flu_to_frd = ned_to_nwu


def quat_multiply(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product a * b of two (w, x, y, z) quaternions."""
    aw, ax, ay, az = np.asarray(a, dtype=float)
    bw, bx, by, bz = np.asarray(b, dtype=float)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_ned_frd_to_nwu_flu(q_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Attitude of body FRD in NED -> attitude of body FLU in NWU: F q F (F the flip)."""
    q = quat_multiply(quat_multiply(_FLIP_Q, q_wxyz), _FLIP_Q)
    # F*q*F with F = (0,1,0,0) equals -(w, x, -y, -z); keep w >= 0 for readability.
    q = q if q[0] >= 0 else -q
    return q / np.linalg.norm(q)


quat_nwu_flu_to_ned_frd = quat_ned_frd_to_nwu_flu


def quat_to_matrix(q_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    # in Python floats: numpy scalar arithmetic is several times slower, and this runs a few
    # hundred times per second of flight (estimator, logs)
    w, x, y, z = (float(v) for v in np.asarray(q_wxyz, dtype=float).reshape(4))
    n = math.sqrt(w * w + x * x + y * y + z * z) or math.nan
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    qa = np.array(q)
    qa = qa if qa[0] >= 0 else -qa
    return qa / np.linalg.norm(qa)


def quat_to_euler_zyx(q_wxyz: ArrayLike) -> tuple[float, float, float]:
    """(roll_rad, pitch_rad, yaw_rad), ZYX (yaw-pitch-roll) convention, as PX4's ATTITUDE."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float) / np.linalg.norm(q_wxyz)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def euler_zyx_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> NDArray[np.float64]:
    """Quaternion (w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


def yaw_ned_to_nwu(yaw_ned_rad: float) -> float:
    """Heading about NED's down axis -> heading about NWU's up axis (the sign flips)."""
    return wrap_pi(-yaw_ned_rad)


yaw_nwu_to_ned = yaw_ned_to_nwu


def ned_to_enu(v_ned: ArrayLike) -> NDArray[np.float64]:
    """A position or velocity from NED to ROS's ENU (x east, y north, z up)."""
    v = np.asarray(v_ned, dtype=float)
    return np.array([v[1], v[0], -v[2]])


enu_to_ned = ned_to_enu  # swapping x/y and negating z is its own inverse


def world_quat_ned_to_nwu(q_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Orientation of a frame (not the body: e.g. an end effector) in NED -> in NWU: F * q.

    Only the world frame changes, so the rotation is pre-multiplied by the flip
    (R_nwu = F R_ned); contrast :func:`quat_ned_frd_to_nwu_flu`, where the body frame flips too.
    """
    q = quat_multiply(_FLIP_Q, q_wxyz)
    q = q if q[0] >= 0 else -q
    return q / np.linalg.norm(q)


world_quat_nwu_to_ned = world_quat_ned_to_nwu  # F is its own inverse


def euler_ned_frd_to_nwu_flu(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float]:
    """ZYX Euler angles (or their rates) of FRD-in-NED -> of FLU-in-NWU.

    F Rz(y) Ry(p) Rx(r) F = Rz(-y) Ry(-p) Rx(r): roll keeps its sign, pitch and yaw flip.
    """
    return roll_rad, -pitch_rad, -yaw_rad


euler_nwu_flu_to_ned_frd = euler_ned_frd_to_nwu_flu
