"""Field of view (eq. 39-42): point the outgoing axis (z) of a camera on the right end effector at
the left end effector; operational, loose cooperation (the target depends on the other arm)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from companion.tpik.configuration import RobotConfiguration
from companion.tpik.task import EqualityTask, Role, TaskError, TaskEval

from ._common import check_config, make_eval, resolve_frame
from ._fov_kernel import fov_kernel

__all__ = ["FieldOfViewTask"]


class FieldOfViewTask(EqualityTask):
    """Keep the target frame on the camera's optical axis.

    value: sigma_FOV = R_C e3 (3,), the outgoing unit vector in the world (eq. 39).
    desired: sigma_FOV,d = (p_T - p_C) / |p_T - p_C| (3,), world (eq. 41), recomputed from the
    current state at every evaluation (loose cooperation: it depends on the target's arm).

    Dimension m = 2 (as section 6.4 lists it). Eq. 39-40 define a 3-vector, but a unit vector
    has two degrees of freedom: the rate -S(sigma) J_ori has rank 2 at most (sigma^T S(sigma) = 0),
    so a 3-row task would hand the solver a permanently rank-deficient level. This class uses the
    two rows of eq. 40 that carry information, the components of sigma_dot along the camera's x
    and y axes b1, b2 (which span the plane orthogonal to sigma):
    J = [b1^T; b2^T] (-S(sigma) J_ori) = [b2^T; -b1^T] J_ori, and the error is the geodesic
    misalignment angle along the same axes, e = angle * (B^T sigma_d) / |B^T sigma_d|.
    J_ori keeps only the camera arm's columns (eq. 42): the error is invariant to the vehicle
    motion (sigma and sigma_d rotate together), so the zero vehicle block is exact.
    No feed-forward (the target's rate depends on this step's solution).
    """

    def __init__(
        self,
        config: RobotConfiguration,
        camera_frame: str = "right_camera",
        target_frame: str = "left_ee",
        *,
        gain: ArrayLike = 1.0,
        name: str | None = None,
        priority: int | None = None,
    ) -> None:
        task_name = name or "field_of_view"
        cs = resolve_frame(task_name, config, camera_frame)
        ts = resolve_frame(task_name, config, target_frame)
        try:
            carm = config.frame_arm(cs)
        except ValueError as exc:
            raise TaskError(f"task {task_name!r}: field 'camera_frame': {exc}") from None
        tarm = config.carrying_arm(ts)
        target_agents = [tarm.name] if tarm is not None else ["base"]
        self.dim = 2
        super().__init__(
            task_name,
            role=Role.OPERATIONAL,
            value_agents=[carm.name],
            target_agents=target_agents,
            gain=gain,
            priority=priority,
        )
        self._config = config
        self._cs, self._ts = cs, ts
        self._cols = carm.columns
        self._c0, self._c1 = carm.columns.start, carm.columns.stop
        self._eval = make_eval(3, 2, config.n)
        self._b = np.zeros((2, 3))
        self._jrows = self._eval.jacobian[:, self._cols]  # a view: the arm block of the rows

    def misalignment_rad(self) -> float:
        """Angle between the camera axis and the direction to the target, rad (last update)."""
        ev = self._eval
        c = float(np.clip(ev.value @ ev.desired, -1.0, 1.0))
        return math.acos(c)

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        """Value, desired, error and Jacobian (compiled kernel; see :meth:`evaluate_numpy`)."""
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        cs = self._cs
        v_pos = config.frame_positions_in_vehicle
        if not fov_kernel(
            config.frame_rotations_in_vehicle[cs], v_pos[self._ts], v_pos[cs],
            config.vehicle_rotation, config.frame_jacobians_in_vehicle[cs], self._c0, self._c1,
            ev.value, ev.desired, ev.error, ev.jacobian,
        ):  # fmt: skip
            self._coincident()
        return ev

    def _coincident(self) -> None:
        raise TaskError(
            f"task {self.name!r}: the target frame coincides with the camera; the direction "
            "of eq. 41 is undefined"
        )

    def evaluate_numpy(self, config: RobotConfiguration) -> TaskEval:
        """The same as :meth:`evaluate` in plain floats and numpy (the kernel's reference)."""
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        # Everything in F_V (the error is invariant to the vehicle pose); world only for logs.
        rot = config.vehicle_rotation_of(self._cs)
        tx, ty, tz = config.frame_positions_in_vehicle[self._ts].tolist()
        cx, cy, cz = config.frame_positions_in_vehicle[self._cs].tolist()
        dx, dy, dz = tx - cx, ty - cy, tz - cz
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        if norm < 1e-9:
            raise TaskError(
                f"task {self.name!r}: the target frame coincides with the camera; the direction "
                "of eq. 41 is undefined"
            )
        dx, dy, dz = dx / norm, dy / norm, dz / norm
        (b1x, b2x, b3x), (b1y, b2y, b3y), (b1z, b2z, b3z) = rot.tolist()
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = config.vehicle_rotation.tolist()
        ev.value[:] = (
            r00 * b3x + r01 * b3y + r02 * b3z,
            r10 * b3x + r11 * b3y + r12 * b3z,
            r20 * b3x + r21 * b3y + r22 * b3z,
        )
        ev.desired[:] = (
            r00 * dx + r01 * dy + r02 * dz,
            r10 * dx + r11 * dy + r12 * dz,
            r20 * dx + r21 * dy + r22 * dz,
        )
        u1 = b1x * dx + b1y * dy + b1z * dz
        u2 = b2x * dx + b2y * dy + b2z * dz
        c = b3x * dx + b3y * dy + b3z * dz
        s = math.sqrt(u1 * u1 + u2 * u2)
        angle = math.atan2(s, c)
        if s > 1e-12:
            ev.error[:] = (angle * u1 / s, angle * u2 / s)
        elif c < 0.0:
            ev.error[:] = (angle, 0.0)  # antipodal: any direction; turn about the camera's y
        else:
            ev.error[:] = (0.0, 0.0)
        b = self._b
        b[:] = ((b2x, b2y, b2z), (-b1x, -b1y, -b1z))
        # J^V_ori of the camera's arm columns (config.vehicle_relative), straight into the rows
        np.matmul(b, config.frame_jacobians_in_vehicle[self._cs][3:6, self._cols], out=self._jrows)
        return ev
