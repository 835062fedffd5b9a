"""Multi-robot systems: agents, stacked state and velocity, controlled/uncontrolled split.

A multi-robot system is N agents, each with its own block of the system velocity (eq. 9-11):
``zeta = [zeta_1; ...; zeta_N]`` with ``n = sum(dof_i)``. For under-actuated systems the velocity
is split into controlled and uncontrolled variables (eq. 4): for the hexarotor of section 6.4
x, y, z and yaw are controlled, roll and pitch are not.

The system also checks what tasks declare and give: at hierarchy construction that every agent a
task names exists (:meth:`MultiRobotSystem.check_task`), and at each evaluation that a
:class:`~companion.tpik.task.TaskEval` has the right shapes, is finite, and has zero Jacobian
columns on the agents outside the task's ``value_agents`` (:meth:`MultiRobotSystem.check_eval`),
which catches a mis-declared cooperation class.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.tpik.errors import SystemConfigError, TaskError
from companion.tpik.task import Task, TaskEval

__all__ = ["Agent", "MultiRobotSystem", "SystemConfigError"]


@dataclass(frozen=True)
class Agent:
    """One subsystem: its name and the size of its velocity block (eq. 9)."""

    name: str
    dof: int

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise SystemConfigError(f"agent: field 'name' must be a non-empty string, got {self.name!r}")
        if isinstance(self.dof, bool) or not isinstance(self.dof, (int, np.integer)) or self.dof < 1:
            raise SystemConfigError(
                f"agent {self.name!r}: field 'dof' must be a positive integer, got {self.dof!r}"
            )


class MultiRobotSystem:
    """N agents stacked into one system (eq. 9-11), with the controlled split of eq. 4.

    Args:
        agents: the agents, in the order of their blocks in zeta.
        controlled: which of the n velocity variables are controlled: a sequence of indices, or
            a boolean mask of length n. Default: all of them (fully actuated).
        zero_column_tol: tolerance of the check that a task's Jacobian is zero on the agents
            outside its ``value_agents`` (absolute, in the Jacobian's units).
    """

    def __init__(
        self,
        agents: Sequence[Agent],
        *,
        controlled: ArrayLike | None = None,
        zero_column_tol: float = 1e-9,
    ) -> None:
        agents = tuple(agents)
        if not agents:
            raise SystemConfigError("system: field 'agents' must hold at least one agent")
        names = [a.name for a in agents]
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise SystemConfigError(f"system: field 'agents' has duplicate names {dup}")
        self.agents: tuple[Agent, ...] = agents
        self._slices: dict[str, slice] = {}
        start = 0
        for a in agents:
            self._slices[a.name] = slice(start, start + int(a.dof))
            start += int(a.dof)
        self.n: int = start
        self.controlled_idx, self.uncontrolled_idx = self._parse_controlled(controlled)
        if not (zero_column_tol >= 0.0 and np.isfinite(zero_column_tol)):
            raise SystemConfigError(
                f"system: field 'zero_column_tol' must be a finite number >= 0, got {zero_column_tol}"
            )
        self.zero_column_tol = float(zero_column_tol)
        self._outside_cache: dict[frozenset[str], NDArray[np.intp]] = {}

    # -- layout -----------------------------------------------------------------------------

    def _parse_controlled(
        self, controlled: ArrayLike | None
    ) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        n = self.n
        if controlled is None:
            return np.arange(n), np.arange(0)
        c = np.asarray(controlled)
        if c.dtype == bool:
            if c.shape != (n,):
                raise SystemConfigError(
                    f"system: field 'controlled' as a mask must have shape ({n},), got {c.shape}"
                )
            idx = np.flatnonzero(c)
        else:
            if c.ndim != 1 or (c.size and not np.issubdtype(c.dtype, np.integer)):
                raise SystemConfigError(
                    "system: field 'controlled' must be a boolean mask or a list of integer "
                    f"indices, got {np.asarray(controlled).tolist()!r}"
                )
            idx = c.astype(np.intp)
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise SystemConfigError(
                    f"system: field 'controlled' has indices outside [0, {n}), got {idx.tolist()}"
                )
            if np.unique(idx).size != idx.size:
                raise SystemConfigError(f"system: field 'controlled' repeats indices {idx.tolist()}")
            idx = np.sort(idx)
        if idx.size == 0:
            raise SystemConfigError("system: field 'controlled' selects no variable")
        mask = np.zeros(n, dtype=bool)
        mask[idx] = True
        return idx, np.flatnonzero(~mask)

    @property
    def agent_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.agents)

    @property
    def n_controlled(self) -> int:
        return int(self.controlled_idx.size)

    @property
    def is_underactuated(self) -> bool:
        return self.uncontrolled_idx.size > 0

    def slice(self, agent: str) -> slice:
        """The block of ``agent`` in zeta (eq. 11)."""
        try:
            return self._slices[agent]
        except KeyError:
            raise SystemConfigError(
                f"system: unknown agent {agent!r}; valid agents: {list(self.agent_names)}"
            ) from None

    def columns(self, agents: Iterable[str]) -> NDArray[np.intp]:
        """Indices of zeta belonging to ``agents`` (sorted)."""
        cols = [np.arange(self.n)[self.slice(a)] for a in agents]
        return np.sort(np.concatenate(cols)) if cols else np.arange(0)

    def stack(self, blocks: dict[str, ArrayLike]) -> NDArray[np.float64]:
        """Stack per-agent velocity blocks into zeta (eq. 11); missing agents are zero."""
        unknown = sorted(set(blocks) - set(self._slices))
        if unknown:
            raise SystemConfigError(
                f"system: unknown agents {unknown}; valid agents: {list(self.agent_names)}"
            )
        z = np.zeros(self.n)
        for name, v in blocks.items():
            sl = self._slices[name]
            arr = np.asarray(v, dtype=float).reshape(-1)
            if arr.size != sl.stop - sl.start:
                raise SystemConfigError(
                    f"system: block of agent {name!r} has {arr.size} entries, expected "
                    f"{sl.stop - sl.start}"
                )
            z[sl] = arr
        return z

    # -- checks -------------------------------------------------------------------------------

    def check_task(self, task: Task) -> None:
        """Check that the agents a task names exist (at hierarchy construction)."""
        for field in ("value_agents", "target_agents"):
            unknown = sorted(set(getattr(task, field)) - set(self._slices))
            if unknown:
                raise TaskError(
                    f"task {task.name!r}: field {field!r} names unknown agent(s) {unknown}; "
                    f"valid agents: {list(self.agent_names)}"
                )

    def _outside(self, value_agents: frozenset[str]) -> NDArray[np.intp]:
        cols = self._outside_cache.get(value_agents)
        if cols is None:
            others = [a for a in self.agent_names if a not in value_agents]
            cols = self.columns(others)
            self._outside_cache[value_agents] = cols
        return cols

    def check_eval(self, task: Task, ev: TaskEval) -> None:
        """Check one evaluation: shapes (m,) and (m, n), finite, zero columns off value_agents.

        Raises:
            TaskError: naming the task and the field.
        """
        m = task.dim
        name = task.name
        if not isinstance(ev, TaskEval):
            raise TaskError(f"task {name!r}: evaluate() must return a TaskEval, got {type(ev).__name__}")
        jac = ev.jacobian
        if not isinstance(jac, np.ndarray) or jac.shape != (m, self.n):
            shape = getattr(jac, "shape", None)
            raise TaskError(
                f"task {name!r}: field 'jacobian' has shape {shape}, expected ({m}, {self.n})"
            )
        fields = ("value", "error", "feedforward") if not task.is_set_based else ("value",)
        for field in fields:
            arr = getattr(ev, field)
            if not isinstance(arr, np.ndarray) or arr.ndim != 1:
                raise TaskError(
                    f"task {name!r}: field {field!r} must be a 1-D array, got "
                    f"{type(arr).__name__} of shape {getattr(arr, 'shape', None)}"
                )
            if field != "value" and arr.shape != (m,):
                raise TaskError(
                    f"task {name!r}: field {field!r} has shape {arr.shape}, expected ({m},)"
                )
            if task.is_set_based and arr.shape != (1,):
                raise TaskError(
                    f"task {name!r}: field 'value' of a set-based task has shape {arr.shape}, "
                    "expected (1,)"
                )
            if not np.isfinite(arr).all():
                raise TaskError(f"task {name!r}: field {field!r} is not finite: {arr.tolist()}")
        if not np.isfinite(jac).all():
            bad = np.argwhere(~np.isfinite(jac))[0].tolist()
            raise TaskError(f"task {name!r}: field 'jacobian' is not finite (first at {bad})")
        cols = self._outside(task.value_agents)
        if cols.size:
            off = np.abs(jac[:, cols]).max()
            if off > self.zero_column_tol:
                raise TaskError(
                    f"task {name!r}: field 'jacobian' has non-zero columns (max |J| = {off:.3g}) "
                    f"on agents outside value_agents {sorted(task.value_agents)}; declare every "
                    "agent the value depends on"
                )

    def __repr__(self) -> str:
        blocks = ", ".join(f"{a.name}({a.dof})" for a in self.agents)
        return f"MultiRobotSystem([{blocks}], n={self.n}, controlled={self.n_controlled})"
