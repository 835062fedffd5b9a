"""One control step's problem: every task of a hierarchy evaluated on one configuration.

:func:`build_problem` evaluates the tasks into a :class:`Problem`: one stacked matrix of all task
rows (equality and set-based) restricted to the weighted controlled columns, and their right-hand
sides with the measured uncontrolled velocities moved over (eq. 5). Evaluations are checked
(shape, finite, cooperation) and a rejection names the task and the field.
:func:`tangent_cone_ok` is the tangent-cone test of the set-based tasks (Fig. 1).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.tpik._kernels import prepare_fused
from companion.tpik.hierarchy import Hierarchy
from companion.tpik.task import TaskError, TaskEval

__all__ = ["Problem", "build_problem", "tangent_cone_ok"]


class Problem:
    """The hierarchy evaluated on one configuration (built by :func:`build_problem`).

    jacobian: all task rows stacked, shape (n_rows, n) (rows: ``hierarchy.rows(name)``).
    jt: controlled, weighted columns J_c W^{-1/2}, shape (n_rows, n_controlled).
    rhs: sigma_dot_d + A sigma_tilde - J_u zeta_u per row (eq. 3, 5); for set-based rows the
        active-mode value gain * (sigma_s - sigma) of their candidate side (0 if not candidate).
    zeta_u: measured uncontrolled velocities, shape (n - n_controlled,).
    set_value: values of the set-based tasks, shape (q,).
    set_side: +1 upper candidate, -1 lower candidate, 0 not a candidate, shape (q,).
    set_rate_u: J_{k,u} zeta_u of each set task (its rate due to the uncontrolled motion).
    set_jacobian_c: controlled columns of the set-based rows (unweighted), shape (q, n_c).
    """

    __slots__ = ("hierarchy", "_evals", "jacobian", "zeta_u", "set_value", "buffer", "_efv")

    def __init__(
        self,
        hierarchy: Hierarchy,
        evals: tuple[TaskEval, ...] | Callable[[], tuple[TaskEval, ...]],
        jacobian: NDArray[np.float64],
        zeta_u: NDArray[np.float64],
        set_value: NDArray[np.float64],
        buffer: NDArray[np.float64],
        efv: NDArray[np.float64] | None = None,
    ) -> None:
        self.hierarchy = hierarchy
        self._efv = efv  # [errors, feedforwards, values] of the equality tasks (fresh per step)
        self._evals = evals  # or a function making them on first use (the compiled step)
        self.jacobian = jacobian
        self.zeta_u = zeta_u
        self.set_value = set_value
        self.buffer = buffer

    @property
    def evals(self) -> tuple[TaskEval, ...]:
        """Every task's evaluation of this step, in hierarchy order."""
        ev = self._evals
        if callable(ev):
            ev = self._evals = ev()
        return ev

    def _view(self, name: str) -> NDArray[np.float64]:
        return self.buffer[self.hierarchy._buf[name]]

    @property
    def jt(self) -> NDArray[np.float64]:
        h = self.hierarchy
        return self._view("jt").reshape(h.n_rows, h.system.n_controlled)

    @property
    def rhs(self) -> NDArray[np.float64]:
        return self._view("rhs")

    @property
    def set_side(self) -> NDArray[np.int8]:
        return self._view("side").astype(np.int8)

    @property
    def set_rate_u(self) -> NDArray[np.float64]:
        return self._view("rate_u")

    @property
    def set_jacobian_c(self) -> NDArray[np.float64]:
        h = self.hierarchy
        return self._view("set_jacobian_c").reshape(h.q, h.system.n_controlled)

    @property
    def candidates(self) -> NDArray[np.intp]:
        """Indices (into hierarchy.set_tasks) of the set-based tasks past an activation threshold."""
        return np.flatnonzero(self._view("side"))


def build_problem(
    hierarchy: Hierarchy, config: Any, zeta_u: ArrayLike | None = None
) -> Problem:
    """Evaluate every task on ``config`` (kinematics already updated) and stack the rows.

    Args:
        hierarchy: the hierarchy.
        config: the configuration object passed to every ``task.evaluate``.
        zeta_u: measured velocities of the uncontrolled variables (eq. 4-5), in the system's
            units per second; required (and only allowed) when the system is under-actuated.

    Raises:
        TaskError: bad evaluation (naming the task and the field) or bad zeta_u.
    """
    h = hierarchy
    evals, jac, efv, set_value, zu = _gather(h, config, zeta_u)
    buf = np.empty(h._buf_size)
    status = prepare_fused(
        jac, efv, set_value, zu, h._gain_eq, h._forbidden, h._static_i, h._static_f, buf
    )
    if status:
        _raise_rejected(h, evals, zu, status)
    return Problem(h, tuple(evals), jac, zu, set_value, buf, efv)


def _gather(
    h: Hierarchy, config: Any, zeta_u: ArrayLike | None
) -> tuple[list[TaskEval], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Evaluate every task and stack what the kernels read (structure checked here)."""
    zu = _zeta_u(h, zeta_u)
    tasks = h.tasks
    if h._batches:
        evals = h._eval_template.copy()
        for i, t in h._plain:
            evals[i] = t.evaluate(config)
        for batch in h._batches:
            batch.evaluate(config)
    else:
        evals = [t.evaluate(config) for t in tasks]
    cache = h._gather_cache
    if cache is not None and all(map(operator.is_, evals, cache[0])):
        # The same TaskEval objects as the last checked step (task libraries refill theirs in
        # place; TaskEval is frozen, so its arrays are the same objects): stack the same
        # arrays without re-listing them; the stacked shapes are checked again below.
        jac = np.concatenate(cache[1])
        efv = np.concatenate(cache[2]) if cache[2] else np.zeros(0)
        set_value = np.concatenate(cache[3]) if cache[3] else np.zeros(0)
        if jac.shape == h._jac_shape and efv.shape == cache[4] and set_value.shape == h._q_shape:
            return evals, jac, efv, set_value, zu
    try:
        if [ev.jacobian.shape for ev in evals] != h._jac_shapes:
            raise ValueError
        jac = np.concatenate([ev.jacobian for ev in evals])
        eq_evals = [evals[i] for i in h._eq_task_pos]
        if [(ev.error.shape, ev.feedforward.shape, ev.value.ndim) for ev in eq_evals] != h._eq_shapes:
            raise ValueError
        if eq_evals:
            efv = np.concatenate(
                [ev.error for ev in eq_evals] + [ev.feedforward for ev in eq_evals]
                + [ev.value for ev in eq_evals]
            )
        else:
            efv = np.zeros(0)
        if h.q:
            set_value = np.concatenate([evals[i].value for i in h._set_task_pos])
            if set_value.shape != (h.q,):
                raise ValueError
        else:
            set_value = np.zeros(0)
    except (ValueError, AttributeError, IndexError, TypeError):
        h._gather_cache = None
        for t, ev in zip(tasks, evals, strict=True):
            h.system.check_eval(t, ev)  # names the offending task and field
        raise TaskError("solver: a task evaluation has the wrong structure") from None
    h._gather_cache = (
        evals,
        [ev.jacobian for ev in evals],
        [ev.error for ev in eq_evals] + [ev.feedforward for ev in eq_evals]
        + [ev.value for ev in eq_evals],
        [evals[i].value for i in h._set_task_pos],
        efv.shape,
    )
    return evals, jac, efv, set_value, zu


def _zeta_u(h: Hierarchy, zeta_u: ArrayLike | None) -> NDArray[np.float64]:
    """The measured uncontrolled velocities as a fresh float vector of the right size."""
    nu = h.system.uncontrolled_idx.size
    if zeta_u is None:
        return h._zero_u
    if type(zeta_u) is np.ndarray and zeta_u.shape == (nu,) and zeta_u.dtype == np.float64:
        return zeta_u.copy()
    zu = np.array(zeta_u, dtype=float).reshape(-1)
    if zu.shape != (nu,):
        raise TaskError(
            f"solver: field 'zeta_u' has {zu.size} entries, expected {nu} (uncontrolled "
            "variables)"
        )
    return zu


def _raise_rejected(h: Hierarchy, evals: Sequence[TaskEval], zu: NDArray[np.float64], status: int) -> None:
    """Turn a kernel status into an error naming the task and the field."""
    if status == 4:
        raise TaskError(f"solver: field 'zeta_u' is not finite: {zu.tolist()}")
    if status == 5:
        raise TaskError("solver: the solution is not finite (ill-conditioned hierarchy)")
    for t, ev in zip(h.tasks, evals, strict=True):
        h.system.check_eval(t, ev)  # names the offending task and field (status 1, 2)
        if not t.is_set_based:
            with np.errstate(over="ignore", invalid="ignore"):
                rr = ev.feedforward + t.gain @ ev.error
            if not np.isfinite(rr).all():
                raise TaskError(
                    f"task {t.name!r}: the commanded rate feedforward + gain @ error "
                    f"overflows: {rr.tolist()}"
                )
    raise TaskError(f"solver: evaluation rejected (status {status})")  # pragma: no cover


def tangent_cone_ok(problem: Problem, zeta_c: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Tangent-cone test of every set-based task for the controlled velocity ``zeta_c``.

    True where the task's rate sigma_dot = J_c zeta_c + J_u zeta_u does not point out of the set
    on its candidate side (within cone_tol), or where the task is not a candidate.
    """
    h = problem.hierarchy
    rate = problem.jacobian[h._set_row][:, h.system.controlled_idx] @ zeta_c + problem.set_rate_u
    return problem.set_side * rate <= h.cone_tol
