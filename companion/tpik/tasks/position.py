"""End-effector position only (m = 3), in the world (tight with the vehicle) or in the arm base
frame (non-cooperative, as the right end effector of section 6.5)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.tpik.configuration import RobotConfiguration
from companion.tpik.task import Role, TaskError, TaskEval

from ._common import ReferencedTask, check_config, make_eval, resolve_frame

__all__ = ["PositionTask"]


class PositionTask(ReferencedTask):
    """sigma = p_E (3) m of ``frame``, expressed in ``expressed_in``: "world" or "arm_base".

    "world": value_agents = vehicle + arm (tight), J = rows 0-2 of the world Jacobian (eq. 31).
    "arm_base": value_agents = the arm (none), J = J_pos^B on the arm columns (eq. 32, rows 0-2).
    ``set_reference(desired (3) m, rate (3) m/s)`` in the same frame; default: hold the first
    evaluated position.
    """

    def __init__(
        self,
        config: RobotConfiguration,
        frame: str = "right_ee",
        *,
        expressed_in: str = "arm_base",
        gain: ArrayLike = 1.0,
        name: str | None = None,
        priority: int | None = None,
    ) -> None:
        task_name = name or f"position_{frame}"
        if expressed_in not in ("world", "arm_base"):
            raise TaskError(
                f"task {task_name!r}: field 'expressed_in' must be 'world' or 'arm_base', "
                f"got {expressed_in!r}"
            )
        slot = resolve_frame(task_name, config, frame)
        arm = config.carrying_arm(slot)
        if expressed_in == "arm_base" and arm is None:
            raise TaskError(f"task {task_name!r}: frame {frame!r} is not on an arm")
        agents = [arm.name] if arm is not None else []
        if expressed_in == "world":
            agents = ["base", *agents]
        self.dim = 3
        super().__init__(
            task_name, role=Role.OPERATIONAL, value_agents=agents, gain=gain, priority=priority
        )
        self._config = config
        self.frame = frame
        self.expressed_in = expressed_in
        self._slot = slot
        self._world = expressed_in == "world"
        if arm is not None and not self._world:  # (arm_base without an arm was rejected above)
            p_b, r_b = config.rigid_frame_in_vehicle(arm.base_frame)
            self._p_b = p_b
            self._r_bt = r_b.T.copy()
            self._cols = arm.columns
        self._eval = make_eval(3, 3, config.n)
        self._desired_set = False

    def current(self) -> np.ndarray:
        """Position (3,) m at the last update, in ``expressed_in``."""
        cfg = self._config
        if self._world:
            return cfg.positions[self._slot].copy()
        p_v, _ = cfg.vehicle_relative(self._slot)
        return self._r_bt @ (p_v - self._p_b)

    def current_reference(self) -> NDArray[np.float64]:
        """The position (3,) m at the last update, in ``expressed_in`` (rate: m/s, same frame)."""
        return self.current()

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        p = self.current()
        if not self._desired_set:
            self.hold_current()
        ev.value[:] = p
        if self._world:
            ev.jacobian[:] = config.jacobians[self._slot][0:3]
        else:
            _, j_v = config.vehicle_relative(self._slot)
            ev.jacobian[:, self._cols] = self._r_bt @ j_v[0:3]
        np.subtract(ev.desired, p, out=ev.error)
        return ev
