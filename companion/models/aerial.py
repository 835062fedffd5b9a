"""The aerial dual-arm manipulator of section 6: a hexarotor carrying the dual arm of Table 2.

The Pinocchio model is built from ``aerial_interfaces/urdf/dual_arm.urdf`` (the file the simulator loads) with
a free-flyer root: ``base_link`` is the vehicle body frame F_V (FLU, at the vehicle's centre of
mass), the world frame is NWU (``aerial_interfaces.frames``).

State (eq. 17), n = 14::

    x = [p_V (x, y, z) m, phi_V (roll, pitch, yaw) rad (ZYX: R_V = Rz(yaw) Ry(pitch) Rx(roll)),
         q_L (shoulder pitch, roll, yaw, elbow pitch) rad, q_R (same) rad]

Velocity (eq. 18): zeta = dx/dt = [v_V world m/s, Euler-angle rates rad/s, q_dot_L, q_dot_R].
Pinocchio's free-flyer velocity is the body twist; the configuration converts every Jacobian
once per update with v_body = R_V^T v_V and omega_body = R_V^T T(phi_V) phi_dot_V (eq. 31), so
the base columns of every Jacobian are in zeta coordinates.

Agents: "base" (6), "left_arm" (4), "right_arm" (4). Controlled variables (section 6.4): x, y, z,
yaw and the arm joints; uncontrolled: roll and pitch (the attitude is the position controller's
intermediate input), see ``controlled_indices`` / ``uncontrolled_indices``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from aerial_interfaces.description import dual_arm_urdf_path
from aerial_interfaces.frames import quat_to_euler_zyx
from companion.tpik.configuration import ArmInfo, ModelError, RobotConfiguration

__all__ = ["AerialConfiguration", "AERIAL_ARM_JOINTS", "euler_rate_matrix"]

#: Joint names of one arm, in state order; prefix "left_" or "right_".
AERIAL_ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch")


def euler_rate_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> NDArray[np.float64]:
    """T(phi) with omega_world = T(phi) phi_dot for ZYX Euler angles (Siciliano et al. 2009)."""
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


class AerialConfiguration(RobotConfiguration):
    """Kinematics of the aerial dual-arm manipulator at one state (one object per controller).

    Args:
        urdf_path: the dual-arm URDF; default ``arms.dual_arm_urdf_path()``.
    """

    vehicle_orientation_columns = (3, 4, 5)

    def __init__(self, urdf_path: str | None = None) -> None:
        path = str(dual_arm_urdf_path() if urdf_path is None else urdf_path)
        self.model = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
        self.n = 14
        self.agent_names = ("base", "left_arm", "right_arm")
        self.agent_sizes = (6, 4, 4)
        left = tuple(f"left_{j}" for j in AERIAL_ARM_JOINTS)
        right = tuple(f"right_{j}" for j in AERIAL_ARM_JOINTS)
        self.state_names = ("x", "y", "z", "roll", "pitch", "yaw", *left, *right)
        self.controlled_indices = np.array([0, 1, 2, 5, *range(6, 14)], dtype=np.intp)
        self.uncontrolled_indices = np.array([3, 4], dtype=np.intp)
        self.vehicle_frame = "base_link"
        self.arms = {
            "left_arm": ArmInfo("left_arm", "left_arm_base", "left_ee", slice(6, 10), left),
            "right_arm": ArmInfo("right_arm", "right_arm_base", "right_ee", slice(10, 14), right),
        }
        # The pinocchio layout must match the state layout (checked, not assumed).
        lower = np.full(self.n, -np.inf)
        upper = np.full(self.n, np.inf)
        for i, name in enumerate((*left, *right)):
            if not self.model.existJointName(name):
                raise ModelError(f"URDF {path}: joint {name!r} missing")
            jid = self.model.getJointId(name)
            if self.model.idx_vs[jid] != 6 + i or self.model.idx_qs[jid] != 7 + i:
                raise ModelError(f"URDF {path}: joint {name!r} is not at state index {6 + i}")
            lower[6 + i] = self.model.lowerPositionLimit[7 + i]
            upper[6 + i] = self.model.upperPositionLimit[7 + i]
        self.state_lower = lower
        self.state_upper = upper
        self._e = np.eye(3)
        self._finish_init()
        # Read-only views of the current state (x is updated in place).
        self.vehicle_position = self._x_view[0:3]
        self.vehicle_euler = self._x_view[3:6]
        self._vehicle_jacobian[0:3, 0:3] = np.eye(3)
        self.update(self.nominal_state())  # never expose an un-updated configuration

    def _to_pinocchio(self, x: NDArray[np.float64]) -> None:
        roll, pitch, yaw = x[3:6].tolist()
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        rot = np.array(
            (
                cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
                sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
                -sp, cp * sr, cp * cr,
            )
        ).reshape(3, 3)  # fmt: skip
        self.vehicle_rotation = rot
        # Quaternion of Rz Ry Rx, pinocchio order (x, y, z, w).
        # The free flyer stays at the identity (kinematics in F_V); only the arms move.
        self._q_vehicle[7:] = x[6:]
        # E = R^T T(phi): body angular velocity per Euler rate (omega_world = T phi_dot).
        e = np.array(((1.0, 0.0, -sp), (0.0, cr, sr * cp), (0.0, -sr, cr * cp)))
        self._e = e
        self.vehicle_angular_map = e

    def pinocchio_configuration(self) -> NDArray[np.float64]:
        px, py, pz, roll, pitch, yaw = self._x[:6].tolist()
        c1, s1 = math.cos(0.5 * roll), math.sin(0.5 * roll)
        c2, s2 = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
        c3, s3 = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        q = self._q_vehicle.copy()
        q[0:7] = (
            px,
            py,
            pz,
            s1 * c2 * c3 - c1 * s2 * s3,
            c1 * s2 * c3 + s1 * c2 * s3,
            c1 * c2 * s3 - s1 * s2 * c3,
            c1 * c2 * c3 + s1 * s2 * s3,
        )
        return q

    _dmap_idx = np.array([3, 4], dtype=np.int64)  # E depends on roll and pitch

    def _angular_map_derivatives(self, out: NDArray[np.float64]) -> None:
        roll, pitch, _ = self.vehicle_euler.tolist()
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        # dE / droll (row 0 stays zero)
        out[0, 1, 1] = -sr
        out[0, 1, 2] = cr * cp
        out[0, 2, 1] = -cr
        out[0, 2, 2] = -sr * cp
        # dE / dpitch (only the third column)
        out[1, 0, 2] = -cp
        out[1, 1, 2] = -sr * sp
        out[1, 2, 2] = -cr * sp

    def _fill_zeta_map(self, c: NDArray[np.float64]) -> None:
        c[0:3, 0:3] = self.vehicle_rotation.T
        c[3:6, 3:6] = self._e

    def _vehicle_block(self) -> None:
        self._vehicle_jacobian[3:6, 3:6] = self.vehicle_rotation @ self._e

    @property
    def euler_rate_matrix(self) -> NDArray[np.float64]:
        """T(phi_V) at the current state (omega_world = T phi_dot)."""
        return self.vehicle_rotation @ self._e

    @staticmethod
    def state_from_pose(
        position_nwu: ArrayLike,
        quaternion_wxyz: ArrayLike,
        q_left_rad: ArrayLike,
        q_right_rad: ArrayLike,
    ) -> NDArray[np.float64]:
        """The state x (eq. 17) from a vehicle pose (NWU/FLU) and the two arms' joint angles."""
        p = np.asarray(position_nwu, dtype=float).reshape(-1)
        qw = np.asarray(quaternion_wxyz, dtype=float).reshape(-1)
        ql = np.asarray(q_left_rad, dtype=float).reshape(-1)
        qr = np.asarray(q_right_rad, dtype=float).reshape(-1)
        for field, arr, size in (
            ("position_nwu", p, 3),
            ("quaternion_wxyz", qw, 4),
            ("q_left_rad", ql, 4),
            ("q_right_rad", qr, 4),
        ):
            if arr.shape != (size,) or not np.all(np.isfinite(arr)):
                raise ModelError(f"state_from_pose: field {field!r} must be {size} finite numbers")
        norm = float(np.linalg.norm(qw))
        if not 0.5 < norm < 1.5:
            raise ModelError(f"state_from_pose: field 'quaternion_wxyz' is not unit (norm {norm})")
        roll, pitch, yaw = quat_to_euler_zyx(qw / norm)
        return np.concatenate([p, [roll, pitch, yaw], ql, qr])

    @staticmethod
    def nominal_state(
        position_nwu: ArrayLike = (0.0, 0.0, 1.5), yaw_rad: float = 0.0
    ) -> NDArray[np.float64]:
        """A nominal operating state: level vehicle, both elbows bent forward, forearms turned
        slightly inward (section 6.2); away from the singularities of eq. 43."""
        left = [-0.3, 0.15, 0.3, -1.2]
        right = [-0.3, 0.15, -0.3, -1.2]
        return np.array([*np.asarray(position_nwu, dtype=float), 0.0, 0.0, yaw_rad, *left, *right])
