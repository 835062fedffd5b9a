"""Set-based task-priority inverse kinematics (paper, section 2; Moe et al. 2016; Di Lillo 2020).

Build and solve are kept apart:

* :class:`Hierarchy` is built once: tasks grouped into priority levels (Table 1 default from
  ``task.priority``, or an explicit order), the system (agents, controlled split of eq. 4),
  the weights of eq. 33-34 and the numerical settings. Agents are checked here.
* :func:`build_problem` evaluates every task on the configuration of one control step into a
  :class:`Problem`: one stacked matrix of all task rows (equality and set-based) restricted to the
  weighted controlled columns, and their right-hand sides with the measured uncontrolled
  velocities moved over (eq. 5). Evaluations are checked (shape, finite, cooperation).
* :func:`solve_mode` solves the hierarchy for one mode (a set of active set-based tasks) with the
  recursive Siciliano-Slotine form of eq. 6 and exact projectors from the augmented Jacobian
  (eq. 7-8).
* :class:`Solver` does the mode selection of one step (warm-started active-set iteration, never
  the 2^q enumeration) and returns a :class:`Solution`.

Modules: ``hierarchy`` (:class:`Hierarchy`), ``problem`` (:class:`Problem`,
:func:`build_problem`), ``solution`` (:class:`Solution`, :class:`TaskResult`), ``reference``
(the numpy recursion and mode selection), ``_fused`` (one compiled call per step: every library
task's evaluation and the solver together), and this one: the compiled step (``_kernels``) and
the stateful :class:`Solver`. The recursion is described in ``companion.tpik.reference``.

Set-based tasks (Fig. 1)
------------------------
A scalar set-based task with value sigma is a *candidate* once sigma passes an activation
threshold (sigma >= upper_activation: upper side, sigma <= lower_activation: lower side). When
*active* it is an equality task row in its level with target the safety threshold of its side:
rhs = gain * (sigma_s - sigma). A candidate may stay *inactive* when the solution of the mode
without it satisfies the tangent-cone test: its rate sigma_dot = J zeta (with the uncontrolled
velocities) is <= ``cone_tol`` on the upper side and >= -``cone_tol`` on the lower side.

Mode selection is an active-set iteration, warm-started from the previous step's active set:
solve; if some inactive candidates violate the tangent cone, activate the worst violator and
re-solve; once the mode is valid, try to deactivate each active task in turn (it is dropped when
the mode without it is valid, i.e. it would move inward) and stop when none can be dropped. Adds
happen only before the first valid mode and drops only after, so the number of hierarchy solves
is bounded by about (number of candidates)^2. In steady state (the warm start is valid) a step
costs 1 + min(release_checks, active tasks) solves: the tasks active at the previous step are
tested for deactivation ``release_checks`` at a time, in turn.
Deactivation follows the paper (section 2, after Moe et al. 2016): a task is removed when the
solution (6) of the mode without it pushes its value toward the valid set (outward rate <= 0).
Two small hysteresis terms keep it from chattering: a minimum dwell (a task is not tested for
deactivation before it has been active ``release_dwell`` consecutive steps; otherwise a task
between its activation and safety thresholds can toggle at every step: its active mode pulls it
towards the safety threshold, the mode without it pushes it back), which backs off for a task
that chatters all the same (activated again within its dwell of its release: its dwell doubles,
up to ``release_dwell_max``; released for that long, it is back to ``release_dwell``; so a task
that does not chatter has 5 steps of dwell, and one that does switches at most about twice per
``release_dwell_max`` steps) and a rate margin of
``release_fraction`` (default 0.01) * gain * band width (inward at least that; otherwise a task
resting on its threshold with a free rate of about zero toggles every dwell). 0 gives the plain
tangent cone. Activation is never delayed.
The tests compare it with the exhaustive search (modes by increasing number of active tasks, first
valid one) on small q.

Velocity limit: with ``max_velocity`` set, the controlled velocity is scaled uniformly,
zeta_c <- s zeta_c with s = min(1, min_k vmax_k / |zeta_c,k|). Uniform scaling keeps the direction
of the solution, so the priority structure is preserved (every task rate is scaled by the same s),
but task rates are then slower than commanded; the measured zeta_u is not scaled.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.tpik._fused import FusedStep
from companion.tpik._kernels import (
    select_fused,
    select_mode_kernel,
    solve_mode_kernel,
    step_fused,
)
from companion.tpik.hierarchy import Hierarchy
from companion.tpik.problem import Problem, _gather, _raise_rejected, _zeta_u, build_problem
from companion.tpik.solution import Solution
from companion.tpik.system import MultiRobotSystem
from companion.tpik.task import TaskError

__all__ = ["Solver", "solve_mode", "select_mode", "warm_up"]


def solve_mode(problem: Problem, active: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Controlled velocity zeta_c for one mode (``active``: mask over hierarchy.set_tasks).

    Compiled kernel (``_kernels.solve_mode_kernel``) of :func:`solve_mode_numpy`.
    """
    h = problem.hierarchy
    zeta_c: NDArray[np.float64] = solve_mode_kernel(
        problem.jt, problem.rhs, h._eq_start, h._eq_stop, h._set_row64, h._set_level64,
        np.asarray(active, dtype=np.bool_), h._w_isqrt, h.damping_threshold, h.damping, h.rank_tol,
    )
    return zeta_c


class Solver:
    """Stateful set-based TPIK solver: keeps the previous active set for warm starts.

    Args:
        hierarchy: the hierarchy to solve.
        fused: step hierarchies of library tasks with one compiled call (``_fused``); False
            evaluates every task through its ``evaluate`` (the same numbers; for the tests).

    Attributes:
        mode_switches: total number of set-based task activations plus deactivations between
            consecutive steps since construction or :meth:`reset`.
        steps: number of steps since construction or reset.
    """

    def __init__(self, hierarchy: Hierarchy, *, fused: bool = True) -> None:
        self.hierarchy = hierarchy
        self._fused: FusedStep | None = None
        self._try_fused = bool(fused)  # False: every step through the tasks' evaluate
        self._prev = np.zeros(hierarchy.q, dtype=bool)
        self._age = np.zeros(hierarchy.q, dtype=np.int64)  # consecutive steps active
        self._off = np.full(hierarchy.q, np.iinfo(np.int64).max // 2, dtype=np.int64)  # ... inactive
        self._dwell = np.full(hierarchy.q, hierarchy.release_dwell, dtype=np.int64)
        self.mode_switches = 0
        self.steps = 0

    def reset(self) -> None:
        self._prev[:] = False
        self._age[:] = 0
        self._off[:] = np.iinfo(np.int64).max // 2
        self._dwell[:] = self.hierarchy.release_dwell
        self.mode_switches = 0
        self.steps = 0

    @property
    def release_dwell_steps(self) -> NDArray[np.int64]:
        """Each set-based task's current dwell [steps] (``release_dwell``, doubled by chattering)."""
        return self._dwell.copy()

    def _locked(self, prev: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Held tasks still within their dwell: not tested for deactivation."""
        locked: NDArray[np.bool_] = prev & (self._age < self._dwell)
        return locked

    def _advance(self, active: NDArray[np.bool_]) -> None:
        """Count the consecutive steps each task has been active (the dwell) and inactive, and
        back the dwell off: activated again within its dwell of its release, a task's dwell
        doubles (up to ``release_dwell_max``); released for ``release_dwell_max`` steps, it is
        ``release_dwell`` again. Activation itself is never delayed."""
        h = self.hierarchy
        came_back = active & ~self._prev & (self._off < self._dwell)
        if came_back.any():
            self._dwell = np.where(came_back, np.minimum(2 * self._dwell, h.release_dwell_max), self._dwell)
        self._off = np.where(active, 0, self._off + 1)
        rested = self._off >= h.release_dwell_max
        if rested.any():
            self._dwell = np.where(rested, h.release_dwell, self._dwell)
        self._age = np.where(active, self._age + 1, 0)

    @property
    def active_mask(self) -> NDArray[np.bool_]:
        return self._prev.copy()

    def step(self, config: Any, zeta_u: ArrayLike | None = None) -> Solution:
        """One IK step on ``config`` (kinematics already updated): build, select mode, solve.

        When every task is of a kind ``companion.tpik._fused`` covers, the evaluation of every
        task and the solver are one compiled call; otherwise (or for a step that needs a numpy
        fallback) each task's ``evaluate``, then the compiled solver. Same results.
        """
        h = self.hierarchy
        fs = self._fused
        if self._try_fused and (fs is None or fs.stale(config)):
            built = FusedStep.build(h, config)
            if built is not None:
                fs = self._fused = built
            elif fs is None:
                self._try_fused = False  # some task is not covered: always the generic path
            else:
                fs = None  # not the plan's configuration: the generic path (and its errors)
        active = np.empty(h.q, dtype=np.bool_)
        locked = self._locked(self._prev)
        res = None
        if fs is not None and self._try_fused:
            zu = _zeta_u(h, zeta_u)
            res = fs.run(zu, self._prev, active, h.release_checks, self.steps, locked)
        if res is not None and fs is not None:
            n_solves, out = res
            jac = out[fs._sl_jac].reshape(fs._jac_shape)
            efv, set_value, buf = out[fs._sl_efv], out[fs._sl_set], out[fs._buf0 :]
            evals: Any = partial(fs.evals, jac, set_value)
        else:
            evals, jac, efv, set_value, zu = _gather(h, config, zeta_u)
            buf = np.empty(h._buf_size)
            n_solves = step_fused(
                jac, efv, set_value, zu, h._gain_eq, h._forbidden, h._static_i, h._static_f,
                buf, self._prev, active, h.release_checks, self.steps, locked,
            )
        if n_solves < 0:
            _raise_rejected(h, evals, zu, -n_solves)
        self.mode_switches += int(buf[-1])
        self.steps += 1
        self._advance(active)
        self._prev = active
        problem = Problem(h, evals if callable(evals) else tuple(evals), jac, zu, set_value, buf, efv)
        sol = object.__new__(Solution)  # the frozen dataclass, without 6 frozen setattrs
        object.__setattr__(sol, "__dict__", {
            "zeta": buf[h._sl_zeta], "zeta_controlled": buf[h._sl_zc], "n_solves": n_solves,
            "velocity_scale": float(buf[h._i_scale]), "active_mask": active, "problem": problem,
        })  # fmt: skip
        return sol

    def solve(self, problem: Problem, warm: NDArray[np.bool_] | None = None) -> Solution:
        """Mode selection and solution of a built problem.

        Args:
            warm: initial active set (mask over the set-based tasks); default the previous step's
                (then its tasks within their minimum dwell are not tested for deactivation; a
                given ``warm`` has no dwell).
        """
        h = self.hierarchy
        if problem.hierarchy is not h:
            raise TaskError("solver: the problem was built for another hierarchy")
        start = self._prev if warm is None else np.asarray(warm, dtype=bool)
        buf = problem.buffer
        active = start & (buf[h._buf["side"]] != 0.0)
        locked = self._locked(start) if warm is None else np.zeros(h.q, dtype=np.bool_)
        n_solves = select_fused(
            buf, active, active.copy(), h._static_i, h._static_f, h.release_checks, self.steps,
            locked & active,
        )
        if n_solves < 0:  # e.g. rates that overflow; never return NaN
            raise TaskError("solver: the solution is not finite (ill-conditioned hierarchy)")
        if h.q:
            self.mode_switches += int(np.count_nonzero(active != self._prev))
        self.steps += 1
        self._advance(active)
        self._prev = active
        return Solution(
            buf[h._buf["zeta"]], buf[h._buf["zeta_c"]], int(n_solves),
            float(buf[h._buf["scale"]][0]), active, problem,
        )


def select_mode(
    problem: Problem, active: NDArray[np.bool_], held: NDArray[np.bool_] | None = None,
    locked: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.float64], int]:
    """Active-set mode selection, in place on ``active``; returns (zeta_c, hierarchy solves).

    ``held``: tasks active at the previous step; deactivating one of them needs an inward rate of
    at least its release rate (hysteresis, see the module docstring). Default none.
    ``locked``: tasks never tested for deactivation (held ones within their minimum dwell,
    ``release_dwell``). Default none.

    Compiled kernel (``_kernels.select_mode_kernel``) of :func:`select_mode_numpy`.
    """
    h = problem.hierarchy
    zc, n_solves = select_mode_kernel(
        problem.jt, problem.rhs, h._eq_start, h._eq_stop, h._set_row64, h._set_level64,
        active, h._w_isqrt, h.damping_threshold, h.damping, h.rank_tol,
        problem.set_jacobian_c, problem.set_rate_u, problem.set_side, h.cone_tol,
        np.zeros_like(active) if held is None else held, h._release_upper, h._release_lower,
        -1, 0, np.zeros_like(active) if locked is None else np.asarray(locked, dtype=np.bool_),
    )
    return zc, int(n_solves)


def warm_up() -> float:
    """Compile (or load from the cache) the numba kernels on a tiny hierarchy, so that the first
    step of a control loop does not pay for it. Returns the seconds it took (about 10 s on a
    cold cache, well under 1 s from the cache)."""
    import time

    from companion.tpik._synthetic import LinearSetTask, LinearTask
    from companion.tpik.system import Agent
    from companion.tpik.task import SetBounds

    start = time.perf_counter()
    system = MultiRobotSystem([Agent("a", 3)], controlled=[0, 1])
    lim = LinearSetTask(
        "lim", [1.0, 0.0, 0.0], bounds=SetBounds(-1.0, -0.9, 0.9, 1.0), value_agents=["a"]
    )
    goal = LinearTask("goal", [[1.0, 1.0, 0.0]], desired=[5.0], value_agents=["a"])
    hierarchy = Hierarchy(system, [lim, goal], max_velocity=1.0)
    solver = Solver(hierarchy)
    solver.step(np.array([0.95, 0.0, 0.0]), np.zeros(1))
    problem = build_problem(hierarchy, np.array([0.95, 0.0, 0.0]), np.zeros(1))
    solver.solve(problem)
    select_mode(problem, np.zeros(1, dtype=bool))
    solve_mode(problem, np.zeros(1, dtype=bool))
    return time.perf_counter() - start
