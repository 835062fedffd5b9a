"""Tasks of the set-based task-priority framework (paper, sections 2 and 3).

This module is the contract between the solver (``companion.tpik.solver``) and the task library
(``companion.tpik.tasks``): a task evaluates itself on one configuration object per control step
and returns a :class:`TaskEval`; the solver never looks inside a task.

* A task's value may depend on a subset of the system's agents, and its target on another subset
  (eq. 10-16). From these the task derives its cooperation class, and with its functional role its
  default priority from Table 1. An explicit priority overrides it.
* Equality tasks (eq. 3) have a desired value and rate and a positive-definite gain matrix.
* Set-based tasks (Fig. 1) are scalar, with a valid set bounded on each side by a safety threshold
  and, inside it, an activation threshold. When active they are tracked as equality tasks whose
  target is the safety threshold of the side they are on.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.tpik.errors import TaskError

__all__ = [
    "Role",
    "Cooperation",
    "table1_priority",
    "TaskEval",
    "TaskError",
    "Task",
    "EqualityTask",
    "SetBounds",
    "SetBasedTask",
]


class Role(IntEnum):
    """Functional role of a task (section 3)."""

    SAFETY = 0
    OPERATIONAL = 1
    OPTIMIZATION = 2


class Cooperation(IntEnum):
    """Level of cooperation a task requires (eq. 12-16), ordered as in Table 1."""

    TIGHT = 0
    LOOSE = 1
    NONE = 2


def table1_priority(role: Role, cooperation: Cooperation) -> int:
    """Default priority of Table 1: 1 (safety, tight) ... 9 (optimization, none). Lower is higher."""
    return 3 * int(role) + int(cooperation) + 1


def derive_cooperation(value_agents: frozenset[str], target_agents: frozenset[str]) -> Cooperation:
    """Cooperation class from the agents the value and the target depend on.

    * tight (eq. 15-16): the value depends on two or more agents;
    * loose (eq. 13-14): the value depends on one agent and the target on another;
    * none (eq. 12): value and target depend on one agent only.
    """
    if len(value_agents) > 1:
        return Cooperation.TIGHT
    if target_agents - value_agents:
        return Cooperation.LOOSE
    return Cooperation.NONE


@dataclass(frozen=True)
class TaskEval:
    """What a task gives the solver at one configuration.

    value: sigma, shape (m,).
    jacobian: d sigma / d zeta, shape (m, n), in the system velocity coordinates (eq. 11, 19).
    error: sigma_tilde = f_e(sigma_d, sigma), shape (m,) (eq. 3); for quaternion tasks the
        vector part of the quaternion error, so ``m`` counts error components.
    feedforward: sigma_dot_d, shape (m,) (eq. 3).
    desired: sigma_d, shape (m,), for logs (same shape as value; NaN-free).
    """

    value: NDArray[np.float64]
    jacobian: NDArray[np.float64]
    error: NDArray[np.float64]
    feedforward: NDArray[np.float64]
    desired: NDArray[np.float64]


def _as_gain(name: str, gain: ArrayLike, dim: int) -> NDArray[np.float64]:
    g = np.asarray(gain, dtype=float)
    if g.ndim == 0:
        g = float(g) * np.eye(dim)
    elif g.ndim == 1:
        if g.shape != (dim,):
            raise TaskError(f"task {name!r}: field 'gain' has {g.shape[0]} entries, expected {dim}")
        g = np.diag(g)
    if g.shape != (dim, dim):
        raise TaskError(f"task {name!r}: field 'gain' has shape {g.shape}, expected ({dim}, {dim})")
    if not np.all(np.isfinite(g)):
        raise TaskError(f"task {name!r}: field 'gain' must be finite, got {g.tolist()}")
    sym = 0.5 * (g + g.T)
    if np.min(np.linalg.eigvalsh(sym)) <= 0.0:
        raise TaskError(f"task {name!r}: field 'gain' must be positive definite, got {g.tolist()}")
    return g


class Task(ABC):
    """Base of every task. Subclasses implement :meth:`evaluate` and set :attr:`dim`.

    Args:
        name: unique name in a hierarchy (used in logs and errors).
        role: functional role (safety, operational, optimization).
        value_agents: agents the task value depends on (names of the system's agents).
        target_agents: agents the target value depends on (loose cooperation), default none.
        gain: scalar, diagonal (m,) or full (m, m) positive-definite gain matrix A (eq. 3).
        priority: explicit priority (lower is higher); default from Table 1.
    """

    dim: int

    def __init__(
        self,
        name: str,
        *,
        role: Role,
        value_agents: Iterable[str],
        target_agents: Iterable[str] = (),
        gain: ArrayLike = 1.0,
        priority: int | None = None,
    ) -> None:
        if not name:
            raise TaskError("task: field 'name' must be a non-empty string")
        self.name = name
        self.role = Role(role)
        self.value_agents = frozenset(value_agents)
        self.target_agents = frozenset(target_agents)
        if not self.value_agents:
            raise TaskError(f"task {name!r}: field 'value_agents' must name at least one agent")
        self.cooperation = derive_cooperation(self.value_agents, self.target_agents)
        self.gain = _as_gain(name, gain, self.dim)
        if priority is not None and (not isinstance(priority, int) or isinstance(priority, bool)):
            raise TaskError(f"task {name!r}: field 'priority' must be an integer, got {priority!r}")
        self.priority = table1_priority(self.role, self.cooperation) if priority is None else priority

    @property
    def agents(self) -> frozenset[str]:
        return self.value_agents | self.target_agents

    @abstractmethod
    def evaluate(self, config: Any) -> TaskEval:
        """Evaluate on the configuration of this control step (kinematics already updated)."""

    @property
    def is_set_based(self) -> bool:
        return False

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.name!r}, role={self.role.name.lower()}, "
            f"cooperation={self.cooperation.name.lower()}, priority={self.priority})"
        )


class EqualityTask(Task):
    """A task with a desired value (eq. 3). Subclasses implement :meth:`evaluate`."""


@dataclass(frozen=True)
class SetBounds:
    """Thresholds of a scalar set-based task (Fig. 1).

    Valid set [lower_safety, upper_safety]; the task becomes a candidate for activation when its
    value passes lower_activation or upper_activation. Either side may be open (``-inf``/``inf``
    for both thresholds of that side). Order: lower_safety < lower_activation <=
    upper_activation < upper_safety.
    """

    lower_safety: float = -math.inf
    lower_activation: float = -math.inf
    upper_activation: float = math.inf
    upper_safety: float = math.inf

    def validate(self, task_name: str) -> SetBounds:
        fields = ("lower_safety", "lower_activation", "upper_activation", "upper_safety")
        vals = [getattr(self, f) for f in fields]
        for f, v in zip(fields, vals, strict=True):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                raise TaskError(f"task {task_name!r}: field {f!r} must be a number, got {v!r}")
        ls, la, ua, us = vals
        if math.isinf(ls) != math.isinf(la):
            raise TaskError(
                f"task {task_name!r}: lower side must set both lower_safety and lower_activation "
                f"or neither, got {ls} and {la}"
            )
        if math.isinf(us) != math.isinf(ua):
            raise TaskError(
                f"task {task_name!r}: upper side must set both upper_activation and upper_safety "
                f"or neither, got {ua} and {us}"
            )
        if math.isinf(ls) and math.isinf(us):
            raise TaskError(f"task {task_name!r}: a set-based task needs at least one bounded side")
        if not math.isinf(ls) and not ls < la:
            raise TaskError(
                f"task {task_name!r}: thresholds out of order: lower_safety ({ls}) must be below "
                f"lower_activation ({la})"
            )
        if not math.isinf(us) and not ua < us:
            raise TaskError(
                f"task {task_name!r}: thresholds out of order: upper_activation ({ua}) must be "
                f"below upper_safety ({us})"
            )
        if not la <= ua:
            raise TaskError(
                f"task {task_name!r}: thresholds out of order: lower_activation ({la}) must not "
                f"exceed upper_activation ({ua})"
            )
        return self


class SetBasedTask(Task):
    """A scalar task to be kept inside a set (Fig. 1). Subclasses implement :meth:`evaluate`,
    returning the value and Jacobian; ``error``, ``feedforward`` and ``desired`` of their
    TaskEval are ignored: the solver sets the target to the safety threshold of the active side.
    """

    dim = 1

    def __init__(self, name: str, *, bounds: SetBounds, **kwargs: Any) -> None:
        kwargs.setdefault("role", Role.SAFETY)
        super().__init__(name, **kwargs)
        self.bounds = bounds.validate(name)

    @property
    def is_set_based(self) -> bool:
        return True
