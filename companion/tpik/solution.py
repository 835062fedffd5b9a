"""The output of one IK step: :class:`Solution` (system velocity, active set) and its per-task
:class:`TaskResult` (value, desired, error, rate)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from companion.tpik.problem import Problem

__all__ = ["TaskResult", "Solution"]


@dataclass(frozen=True)
class TaskResult:
    """Per-task outcome of one step.

    level: 0-based level index; active: equality tasks always, set-based tasks when active;
    value, desired, error: sigma, sigma_d (the safety threshold for an active set task), and the
    tracked error (zero for an inactive set task); rate: sigma_dot = J zeta of the output.
    """

    name: str
    level: int
    set_based: bool
    active: bool
    value: NDArray[np.float64]
    desired: NDArray[np.float64]
    error: NDArray[np.float64]
    rate: NDArray[np.float64]


@dataclass(frozen=True)
class Solution:
    """Output of one IK step.

    zeta: full system velocity (n,): the commanded controlled part and the measured uncontrolled
        part (eq. 4), in the state's units per second.
    zeta_controlled: the controlled part (n_controlled,).
    n_solves: hierarchy solves spent on mode selection this step.
    velocity_scale: the uniform scale applied by max_velocity (1 if none).
    active_mask: which set-based tasks (hierarchy.set_tasks order) are active.
    active / candidates (properties): names of the active set-based tasks, and of those past an
        activation threshold.
    tasks (property): per-task :class:`TaskResult`; read it before the tasks are evaluated again
        (task libraries may reuse their TaskEval buffers).
    """

    zeta: NDArray[np.float64]
    zeta_controlled: NDArray[np.float64]
    n_solves: int
    velocity_scale: float
    active_mask: NDArray[np.bool_]
    problem: Problem = field(repr=False)

    @property
    def active(self) -> tuple[str, ...]:
        names = self.problem.hierarchy._set_names
        return tuple(names[i] for i in np.flatnonzero(self.active_mask))

    @property
    def candidates(self) -> tuple[str, ...]:
        names = self.problem.hierarchy._set_names
        return tuple(names[i] for i in np.flatnonzero(self.problem.set_side))

    @cached_property
    def safety_margins(self) -> dict[str, float]:
        """Signed distance of every set-based task from its nearest safety threshold (negative
        past it), in the task's unit, by task name (hierarchy.set_tasks order)."""
        h = self.problem.hierarchy
        if not h.q:
            return {}
        val = np.asarray(self.problem.set_value, dtype=float)
        margin = np.minimum(val - h._lower_safety, h._upper_safety - val)
        return dict(zip(h._set_names, margin.tolist(), strict=True))

    @cached_property
    def tasks(self) -> dict[str, TaskResult]:
        """Per-task results, by task name (arrays owned by the result: copies, made in a few
        vectorised calls per step; the control loop's logs read them every step)."""
        p = self.problem
        h = p.hierarchy
        rates = p.jacobian @ self.zeta
        efv = p._efv
        evals = p.evals
        if efv is None:
            eq_evals = [evals[i] for i in h._eq_task_pos]
            efv = np.concatenate(
                [ev.error for ev in eq_evals] + [ev.feedforward for ev in eq_evals]
                + [ev.value for ev in eq_evals]
            ) if eq_evals else np.zeros(0)
        if h.q:
            val = np.array(p.set_value, dtype=float)
            side = p._view("side")
            des = np.where(side > 0.0, h._upper_safety, np.where(side < 0.0, h._lower_safety, val))
            err = np.where(self.active_mask, des - val, 0.0)
            act = self.active_mask.tolist()
            # (1,) views of fresh arrays, made by iterating (q, 1) arrays (one C loop each)
            val_k, des_k, err_k = list(val[:, None]), list(des[:, None]), list(err[:, None])
            rate_k = list(rates[h._set_row][:, None])
        out: dict[str, TaskResult] = {}
        v0 = 2 * h._eq_row_idx.size
        e0 = 0
        k = 0
        new, put = object.__new__, object.__setattr__
        for i, (name, level, set_based, r0, r1) in enumerate(h._result_plan):
            res = new(TaskResult)
            if set_based:
                d = {"name": name, "level": level, "set_based": True, "active": act[k],
                     "value": val_k[k], "desired": des_k[k], "error": err_k[k], "rate": rate_k[k]}
                k += 1
            else:
                ev = evals[i]
                mv = ev.value.shape[0]
                d = {"name": name, "level": level, "set_based": False, "active": True,
                     "value": efv[v0 : v0 + mv], "desired": ev.desired.copy(),
                     "error": efv[e0 : e0 + r1 - r0], "rate": rates[r0:r1]}
                v0 += mv
                e0 += r1 - r0
            put(res, "__dict__", d)  # a frozen dataclass, filled without 8 frozen setattrs
            out[name] = res
        return out
