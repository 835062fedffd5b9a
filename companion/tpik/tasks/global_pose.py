"""Global pose of an end effector (eq. 27-31): position and unit quaternion in the world frame;
operational, tight cooperation between the vehicle and the arm carrying the frame."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.tpik.configuration import RobotConfiguration
from companion.tpik.task import Role, TaskEval

from ._common import (
    ReferencedTask,
    check_config,
    make_eval,
    quaternion_error,
    quaternion_wxyz,
    resolve_frame,
)
from ._pose_kernel import global_pose_kernel

__all__ = ["GlobalPoseTask"]


class GlobalPoseTask(ReferencedTask):
    """sigma = [p_E (3) m, Q_E (4) wxyz] of ``frame`` in the world (eq. 27), m = 6.

    Jacobian (eq. 30-31): the frame's world Jacobian in zeta coordinates, [I, -S(R_V p^V) T,
    R_B J_pos^B; 0, T, R_B J_ori^B] for the aerial robot (zero on the other arm). Error (eq. 3):
    [p_d - p, eps_e] with eps_e the vector part of Q_d * Q^-1 (shortest rotation).

    References: ``set_reference(desired, rate)`` with desired = [p_d (3), Q_d (4, wxyz)] and
    rate = [v_d (3) m/s, omega_d (3) rad/s] in the world frame; the mission calls it every step
    from its trajectory. Until then the desired pose is the pose at the first evaluation
    (``hold_current``), so a task built without a reference holds still.

    Args:
        config: the robot configuration.
        frame: the end-effector frame, e.g. "left_ee".
        gain: (6,) or scalar or (6, 6); Table 4 uses [35]*3 + [7]*3.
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
        task_name = name or f"global_pose_{frame}"
        slot = resolve_frame(task_name, config, frame)
        arm = config.carrying_arm(slot)
        agents = ["base"] + ([arm.name] if arm is not None else [])
        self.dim = 6
        super().__init__(
            task_name, role=Role.OPERATIONAL, value_agents=agents, gain=gain, priority=priority
        )
        self._config = config
        self.frame = frame
        self._slot = slot
        self._eval = make_eval(7, 6, config.n)
        self._desired_set = False

    def current_reference(self) -> NDArray[np.float64]:
        """The world pose [p (3) m, Q (4) wxyz] of the frame at the last update."""
        p = self._config.positions[self._slot]
        q = quaternion_wxyz(self._config.rotations[self._slot])
        return np.concatenate([p, q])

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        """Value, error and Jacobian (compiled kernel; see :meth:`evaluate_numpy`)."""
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        slot = self._slot
        p = config.positions[slot]
        if not self._desired_set:
            self.hold_current()
        global_pose_kernel(
            p, config.rotations[slot], config.jacobians[slot], ev.desired, ev.value, ev.error,
            ev.jacobian,
        )  # fmt: skip
        return ev

    def evaluate_numpy(self, config: RobotConfiguration) -> TaskEval:
        """The same as :meth:`evaluate` in plain floats and numpy (the kernel's reference)."""
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        slot = self._slot
        px, py, pz = config.positions[slot].tolist()
        q = quaternion_wxyz(config.rotations[slot])
        if not self._desired_set:
            self.hold_current()
        ev.value[:] = (px, py, pz, *q)
        ev.jacobian[:] = config.jacobians[slot]
        d = self._desired_floats  # ev.desired as floats (plain-float maths: fewer numpy calls)
        _, ex, ey, ez = quaternion_error(d[3:7], q)
        ev.error[:] = (d[0] - px, d[1] - py, d[2] - pz, ex, ey, ez)
        return ev

