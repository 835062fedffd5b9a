"""Relative pose of the two end effectors (eq. 35-38): operational, tight cooperation of the arms."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.tpik.configuration import RobotConfiguration
from companion.tpik.task import Role, TaskError, TaskEval

from ._common import (
    ReferencedTask,
    check_config,
    make_eval,
    quaternion_error,
    quaternion_wxyz,
    resolve_frame,
)

__all__ = ["RelativePoseTask"]


class RelativePoseTask(ReferencedTask):
    """sigma = [p_R^{L,B} - p_L^{L,B} (3) m, Q_{L,E}^{R,E} (4) wxyz] (eq. 35), m = 6.

    Position rows: the right end effector relative to the left, in the left arm base frame.
    Orientation: the left end effector relative to the right, R_rel = R_RE^T R_LE; its rows are
    the relative angular velocity R_RE^T (omega_L - omega_R) expressed in F_{R,E}, the frame in
    which R_rel is the parent-frame rotation, so the quaternion error of eq. 3 applies unchanged.
    J = [O (vehicle), J_rel,fixed (arms)] (eq. 36-38): the vehicle block is exactly zero because
    both arms ride on F_V (the Jamisola-Roberts relative Jacobian, written here through the
    vehicle-frame Jacobians of both arms). ``set_reference(desired (7), rate (6))``; default:
    hold the relative pose of the first evaluation (the tray of section 7).
    """

    def __init__(
        self,
        config: RobotConfiguration,
        left_frame: str = "left_ee",
        right_frame: str = "right_ee",
        *,
        gain: ArrayLike = 1.0,
        name: str | None = None,
        priority: int | None = None,
    ) -> None:
        task_name = name or "relative_pose"
        ls = resolve_frame(task_name, config, left_frame)
        rs = resolve_frame(task_name, config, right_frame)
        try:
            larm, rarm = config.frame_arm(ls), config.frame_arm(rs)
        except ValueError as exc:
            raise TaskError(f"task {task_name!r}: field 'frame': {exc}") from None
        if larm is rarm:
            raise TaskError(f"task {task_name!r}: the two frames must be on different arms")
        self.dim = 6
        super().__init__(
            task_name,
            role=Role.OPERATIONAL,
            value_agents=[larm.name, rarm.name],
            gain=gain,
            priority=priority,
        )
        self._config = config
        self._ls, self._rs = ls, rs
        self._lcols, self._rcols = larm.columns, rarm.columns
        self._a0 = config.n_vehicle
        if {larm.name, rarm.name} != set(config.arms) or min(
            larm.columns.start, rarm.columns.start
        ) != self._a0:
            raise TaskError(f"task {task_name!r}: the frames must be on the robot's two arms")
        _, r_lb = config.rigid_frame_in_vehicle(larm.base_frame)
        self._r_lbt = r_lb.T.copy()
        self._eval = make_eval(7, 6, config.n)
        self._desired_set = False

    def current(self) -> tuple[np.ndarray, tuple[float, float, float, float], np.ndarray]:
        """(relative position (3) m in F_{L,B}, Q_{L,E}^{R,E} wxyz, R_{R,E}^V) at the last update."""
        cfg = self._config
        pl, _ = cfg.vehicle_relative(self._ls)
        pr, _ = cfg.vehicle_relative(self._rs)
        dp = self._r_lbt @ (pr - pl)
        r_re_v = cfg.vehicle_rotation_of(self._rs)
        r_rel = r_re_v.T @ cfg.vehicle_rotation_of(self._ls)
        return dp, quaternion_wxyz(r_rel), r_re_v

    def current_reference(self) -> NDArray[np.float64]:
        """[dp (3) m in F_{L,B}, Q_{L,E}^{R,E} (4) wxyz] at the last update (rate: [dv (3),
        domega (3) in F_{R,E}])."""
        dp, q, _ = self.current()
        return np.concatenate([dp, q])

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        dp, q, r_re_v = self.current()
        if not self._desired_set:
            self.hold_current()
        # Arm columns of J^V_R - J^V_L: -J_L on the left arm, +J_R on the right (both arms ride
        # on F_V, so the vehicle block is zero).
        a0 = self._a0
        v_jac = config.frame_jacobians_in_vehicle
        diff = v_jac[self._rs][:, a0:] - v_jac[self._ls][:, a0:]
        jac = ev.jacobian
        jac[0:3, a0:] = self._r_lbt @ diff[0:3]
        # Orientation rows in F_{R,E}: R_RE^T (omega_L - omega_R) = -(R_RE^V)^T (diff omega).
        jac[3:6, a0:] = r_re_v.T @ diff[3:6]
        np.negative(jac[3:6, a0:], out=jac[3:6, a0:])
        ev.value[0:3] = dp
        ev.value[3:7] = q
        d = ev.desired
        ev.error[0:3] = d[0:3] - dp
        _, ex, ey, ez = quaternion_error(d[3:7], q)
        ev.error[3:6] = (ex, ey, ez)
        return ev
