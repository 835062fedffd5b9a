"""Non-cooperative pose of an end effector in its own arm base frame (eq. 32)."""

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

__all__ = ["ArmPoseTask"]


class ArmPoseTask(ReferencedTask):
    """sigma = [p_E^B (3) m, Q_E^B (4) wxyz] in the arm base frame F_{*,B}, m = 6.

    Jacobian (eq. 32): [J_pos^B; J_ori^B] on the arm's columns, zero on the vehicle and the other
    arm, so the task is non-cooperative. Error: [p_d - p, eps_e] as for the global pose, with
    the angular velocity expressed in F_{*,B}. ``set_reference(desired, rate)``: desired
    [p (3), Q (4) wxyz] and rate [v (3), omega (3)] in the arm base frame; default: hold the pose
    of the first evaluation.
    """

    def __init__(
        self,
        config: RobotConfiguration,
        frame: str = "left_ee",
        *,
        gain: ArrayLike = 1.0,
        name: str | None = None,
        priority: int | None = None,
    ) -> None:
        task_name = name or f"arm_pose_{frame}"
        slot = resolve_frame(task_name, config, frame)
        try:
            arm = config.frame_arm(slot)
        except ValueError as exc:
            raise TaskError(f"task {task_name!r}: field 'frame': {exc}") from None
        self.dim = 6
        super().__init__(
            task_name, role=Role.OPERATIONAL, value_agents=[arm.name], gain=gain, priority=priority
        )
        self._config = config
        self.frame = frame
        self._slot = slot
        self._cols = arm.columns
        p_b, r_b = config.rigid_frame_in_vehicle(arm.base_frame)
        self._p_b = p_b
        self._r_bt = r_b.T.copy()
        self._bd = np.zeros((6, 6))
        self._bd[0:3, 0:3] = self._r_bt
        self._bd[3:6, 3:6] = self._r_bt
        self._eval = make_eval(7, 6, config.n)
        self._desired_set = False

    def pose_in_base(self) -> tuple[np.ndarray, tuple[float, float, float, float]]:
        """(p^B m, Q^B wxyz) of the frame at the last update."""
        cfg = self._config
        p_v, _ = cfg.vehicle_relative(self._slot)
        p = self._r_bt @ (p_v - self._p_b)
        r = self._r_bt @ cfg.vehicle_rotation_of(self._slot)
        return p, quaternion_wxyz(r)

    def current_reference(self) -> NDArray[np.float64]:
        """[p^B (3) m, Q^B (4) wxyz] of the frame in its arm base frame at the last update."""
        p, q = self.pose_in_base()
        return np.concatenate([p, q])

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        p, q = self.pose_in_base()
        if not self._desired_set:
            self.hold_current()
        _, j_v = config.vehicle_relative(self._slot)
        ev.value[0:3] = p
        ev.value[3:7] = q
        ev.jacobian[:, self._cols] = self._bd @ j_v
        d = ev.desired
        ev.error[0:3] = d[0:3] - p
        _, ex, ey, ez = quaternion_error(d[3:7], q)
        ev.error[3:6] = (ex, ey, ez)
        return ev
