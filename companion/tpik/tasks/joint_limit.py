"""Joint limit (eq. 20-22): a set-based safety task on one arm joint, non-cooperative."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from companion.tpik.configuration import ModelError, RobotConfiguration
from companion.tpik.task import Role, SetBasedTask, SetBounds, TaskError, TaskEval

from ._common import check_config, make_eval

__all__ = ["JointLimitTask"]


class JointLimitTask(SetBasedTask):
    """sigma = q_i (eq. 20), J = e_i^T (eq. 21-22, a constant row), kept in a set.

    Args:
        config: the robot configuration the task reads.
        joint: state variable name (e.g. "left_shoulder_pitch", "right_joint_2").
        bounds: explicit thresholds (rad); default: from the joint's physical limits, the safety
            thresholds ``safety_margin_rad`` inside them and the activation thresholds
            ``activation_margin_rad`` further inside.
        gain: gain used while active (1/s).
    """

    def __init__(
        self,
        config: RobotConfiguration,
        joint: str,
        *,
        bounds: SetBounds | None = None,
        safety_margin_rad: float = math.radians(5.0),
        activation_margin_rad: float = math.radians(5.0),
        gain: ArrayLike = 1.0,
        name: str | None = None,
        priority: int | None = None,
    ) -> None:
        task_name = name or f"joint_limit_{joint}"
        try:
            index = config.state_index(joint)
            agent = config.agent_of_index(index)
        except ModelError as exc:
            raise TaskError(f"task {task_name!r}: field 'joint': {exc}") from None
        if bounds is None:
            lo, hi = float(config.state_lower[index]), float(config.state_upper[index])
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise TaskError(
                    f"task {task_name!r}: joint {joint!r} has no position limits (continuous); "
                    "pass 'bounds' explicitly"
                )
            ls = lo + safety_margin_rad
            us = hi - safety_margin_rad
            bounds = SetBounds(ls, ls + activation_margin_rad, us - activation_margin_rad, us)
        self.dim = 1
        super().__init__(
            task_name,
            bounds=bounds,
            role=Role.SAFETY,
            value_agents=[agent],
            gain=gain,
            priority=priority,
        )
        self._config = config
        self.joint = joint
        self.index = index
        self._eval = make_eval(1, 1, config.n)
        self._eval.jacobian[0, index] = 1.0
        self._x = config.x

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        if config is not self._config:
            check_config(self, config)
        self._eval.value[0] = self._x[self.index]
        return self._eval

    @classmethod
    def _batch(cls, tasks: list[JointLimitTask]) -> _JointLimitBatch | None:
        """One vectorised evaluation of several joint limits on one configuration (the solver
        groups the set-based rows of a kind; see ``solver.Hierarchy``)."""
        if len({id(t._config) for t in tasks}) != 1:
            return None
        return _JointLimitBatch(tasks)


class _JointLimitBatch:
    """Joint limits evaluated together: sigma = x[indices] in one call, constant Jacobian rows.

    Owns one TaskEval per task (views of its arrays), distinct from the tasks' own buffers."""

    def __init__(self, tasks: list[JointLimitTask]) -> None:
        self.tasks = tasks
        self._first = tasks[0]
        self._config = tasks[0]._config
        k, n = len(tasks), self._config.n
        self._index = np.asarray([t.index for t in tasks], dtype=np.intp)
        self.values = np.zeros(k)
        self.jacobian = np.zeros((k, n))
        self.jacobian[np.arange(k), self._index] = 1.0
        self.evals = [
            TaskEval(self.values[i : i + 1], self.jacobian[i : i + 1], np.zeros(1), np.zeros(1),
                     self.values[i : i + 1])
            for i in range(k)
        ]
        self._x = self._config.x

    def evaluate(self, config: RobotConfiguration) -> None:
        if config is not self._config:
            check_config(self._first, config)
        np.take(self._x, self._index, out=self.values)
