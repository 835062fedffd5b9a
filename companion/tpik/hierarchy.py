"""The task hierarchy of the set-based TPIK (paper, section 2), built once.

:class:`Hierarchy` groups the tasks into priority levels (Table 1 default from ``task.priority``,
or an explicit order), checks them against the system (agents, controlled split of eq. 4), and
holds the weights of eq. 33-34, the numerical settings and the packed constants and buffer layout
that the compiled kernels (``companion.tpik._kernels``) read. The rest of the solver:
``problem`` (one step's evaluated tasks), ``reference`` (the numpy recursion of eq. 6-8 and mode
selection), ``solver`` (the compiled step and :class:`~companion.tpik.solver.Solver`),
``solution`` (its output).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.tpik.system import MultiRobotSystem
from companion.tpik.task import SetBasedTask, Task, TaskError

__all__ = ["Hierarchy"]


class Hierarchy:
    """Tasks grouped into priority levels, with the system and the solver settings.

    Args:
        system: the multi-robot system (agents, controlled split).
        tasks: the tasks; names must be unique.
        levels: explicit priority order overriding Table 1: a sequence of levels, highest first,
            each a task name or a sequence of task names (tasks in one level are stacked). Must
            name every task exactly once. Default: levels by ``task.priority`` (Table 1 unless
            the task was given an explicit priority), in the order the tasks were given.
        weights: positive weights of eq. 33-34, as a scalar, an array of length n (entries of
            uncontrolled variables are ignored), or a mapping agent name -> scalar or array of
            the agent's dof. Default 1 (Moore-Penrose pseudo-inverse).
        rank_tol: singular values of J_i N_{i-1} below this are treated as zero (exact
            projectors). Default 1e-8.
        damping: lambda of the singularity-robust inversion. Default 0.1 (singular values are
            in task units per weighted state unit: m/rad or m/m for the arms and the base).
        damping_threshold: singular values below this are damped; above it the inversion is
            exact. Default 0.1.
        cone_tol: tolerance of the tangent-cone test, in task units per second. Default 1e-9.
        release_fraction: extra deactivation hysteresis across steps. A task active at the
            previous step is deactivated only if, without it, it moves inward at least at
            release_fraction * gain * (width of its activation band). 0 is the paper's rule
            (section 2, after Moe et al. 2016): released as soon as the solution (6) without it
            pushes its value toward the valid set (outward rate <= 0). Default 0.01, a margin of
            1 % of the task's own rate at the activation threshold: with 0 a task resting on its
            safety threshold with a free rate of about zero (a degenerate equilibrium) toggled
            every dwell (a movo_case1 variant: 89 switches of one wall in 35 s; with 0.01 one).
            (Before issue 13 the default was 0.5, half the rate of the task's own active mode.)
        release_dwell: minimum dwell against chattering, in steps: a task is not tested for
            deactivation before it has been active this many consecutive steps (it is
            activated whenever the tangent cone requires it, and released at once when it is no
            longer a candidate). Default 5 (50 ms at 100 Hz); 1 tests it from the next step.
        release_dwell_max: the dwell's bound when it backs off (see ``Solver``): a task that is
            activated again within its dwell of being released has its dwell doubled, up to
            this many steps; one that stays released that long gets ``release_dwell`` back.
            Default 160 (1.6 s at 100 Hz); equal to ``release_dwell`` turns the back-off off.
        release_checks: how many of the tasks active at the previous step are tested for
            deactivation per step, in turn (each test is one hierarchy solve); None tests all
            of them every step. Keeping a task active a few steps longer is always safe; tasks
            activated within a step are always tested. Default 1.
        max_velocity: optional bound on |zeta_c| per controlled variable (scalar or array of
            length n_controlled), in the state's units per second (uniform scaling).
    """

    def __init__(
        self,
        system: MultiRobotSystem,
        tasks: Sequence[Task],
        *,
        levels: Sequence[str | Sequence[str]] | None = None,
        weights: float | ArrayLike | Mapping[str, float | ArrayLike] | None = None,
        rank_tol: float = 1e-8,
        damping: float = 0.1,
        damping_threshold: float = 0.1,
        cone_tol: float = 1e-9,
        max_velocity: float | ArrayLike | None = None,
        release_fraction: float = 0.01,
        release_checks: int | None = 1,
        release_dwell: int = 5,
        release_dwell_max: int = 160,
    ) -> None:
        self.system = system
        tasks = tuple(tasks)
        if not tasks:
            raise TaskError("hierarchy: field 'tasks' must hold at least one task")
        names = [t.name for t in tasks]
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise TaskError(f"hierarchy: field 'tasks' has duplicate task names {dup}")
        for t in tasks:
            if not isinstance(t, Task):
                raise TaskError(f"hierarchy: field 'tasks' holds a {type(t).__name__}, not a Task")
            system.check_task(t)
        by_name = {t.name: t for t in tasks}
        if levels is None:
            prios = sorted({t.priority for t in tasks})
            grouped = [[t for t in tasks if t.priority == p] for p in prios]
        else:
            grouped = []
            seen: list[str] = []
            for lv in levels:
                lv_names = [lv] if isinstance(lv, str) else list(lv)
                if not lv_names:
                    raise TaskError("hierarchy: field 'levels' has an empty level")
                for nm in lv_names:
                    if nm not in by_name:
                        raise TaskError(
                            f"hierarchy: field 'levels' names unknown task {nm!r}; valid tasks: "
                            f"{names}"
                        )
                    if nm in seen:
                        raise TaskError(f"hierarchy: field 'levels' names task {nm!r} twice")
                    seen.append(nm)
                grouped.append([by_name[nm] for nm in lv_names])
            missing = [nm for nm in names if nm not in seen]
            if missing:
                raise TaskError(f"hierarchy: field 'levels' misses tasks {missing}")
        # within a level: the equality tasks first, then the set-based ones (row layout)
        self.levels: tuple[tuple[Task, ...], ...] = tuple(
            tuple(sorted(g, key=lambda task: task.is_set_based)) for g in grouped
        )
        self.tasks: tuple[Task, ...] = tuple(t for g in self.levels for t in g)
        self.task_names: tuple[str, ...] = tuple(t.name for t in self.tasks)

        # Row layout: every task's rows, in level order.
        row0 = 0
        self._rows: dict[str, slice] = {}
        self._level_of: dict[str, int] = {}
        eq_rows: list[list[int]] = []
        set_rows: list[list[int]] = []
        set_tasks: list[SetBasedTask] = []
        set_level: list[int] = []
        for li, g in enumerate(self.levels):
            eq_rows.append([])
            set_rows.append([])
            for t in g:  # the equality rows first (one contiguous block), then the set rows
                self._rows[t.name] = slice(row0, row0 + t.dim)
                self._level_of[t.name] = li
                if t.is_set_based:
                    if t.dim != 1 or not isinstance(t, SetBasedTask):
                        raise TaskError(f"task {t.name!r}: a set-based task must be a scalar SetBasedTask")
                    set_rows[li].append(row0)
                    set_tasks.append(t)
                    set_level.append(li)
                else:
                    eq_rows[li].extend(range(row0, row0 + t.dim))
                row0 += t.dim
        self.n_rows = row0
        self._row_slices = tuple(self._rows[t.name] for t in self.tasks)
        self._dims = tuple(t.dim for t in self.tasks)
        gains = np.zeros((row0, row0))
        forbidden = np.zeros((row0, system.n), dtype=bool)
        for t in self.tasks:
            r = self._rows[t.name]
            if not t.is_set_based:
                gains[r, r] = t.gain
            others = [a for a in system.agent_names if a not in t.value_agents]
            if others:
                forbidden[r, system.columns(others)] = True
        self._gain_blocks = gains
        self._forbidden = forbidden
        self._eq_rows = [np.asarray(r, dtype=np.intp) for r in eq_rows]
        self._eq_slice = [slice(r[0], r[-1] + 1) if r else slice(0, 0) for r in eq_rows]
        self._eq_start = np.asarray([sl.start for sl in self._eq_slice], dtype=np.int64)
        self._eq_stop = np.asarray([sl.stop for sl in self._eq_slice], dtype=np.int64)
        self._set_rows_by_level = [np.asarray(r, dtype=np.intp) for r in set_rows]
        self.set_tasks: tuple[SetBasedTask, ...] = tuple(set_tasks)
        self.q = len(set_tasks)
        self._set_names = tuple(t.name for t in set_tasks)
        self._set_row = np.asarray([self._rows[t.name].start for t in set_tasks], dtype=np.intp)
        self._set_level = np.asarray(set_level, dtype=np.intp)
        self._set_row64 = self._set_row.astype(np.int64)
        self._set_row_ix = self._set_row[:, None]
        eq_row_list = [r for rows in eq_rows for r in rows]
        self._eq_row_idx = np.asarray(eq_row_list, dtype=np.int64)
        self._gain_eq = np.ascontiguousarray(gains[np.ix_(eq_row_list, eq_row_list)])
        self._eq_task_pos = tuple(i for i, t in enumerate(self.tasks) if not t.is_set_based)
        self._set_task_pos = tuple(i for i, t in enumerate(self.tasks) if t.is_set_based)
        self._jac_shapes = [(t.dim, system.n) for t in self.tasks]
        self._eq_shapes = [((t.dim,), (t.dim,), 1) for t in self.tasks if not t.is_set_based]
        self._make_batches()
        self._gather_cache: tuple | None = None  # the last checked evaluations (see _gather)
        self._jac_shape = (self.n_rows, system.n)
        self._q_shape = (self.q,)
        self._result_plan = tuple(
            (t.name, self._level_of[t.name], t.is_set_based, self._rows[t.name].start,
             self._rows[t.name].stop)
            for t in self.tasks
        )
        self._ctrl64 = system.controlled_idx.astype(np.int64)
        self._unc64 = system.uncontrolled_idx.astype(np.int64)
        self._set_level64 = self._set_level.astype(np.int64)
        b = [t.bounds for t in set_tasks]
        self._lower_safety = np.asarray([x.lower_safety for x in b], dtype=float)
        self._lower_activation = np.asarray([x.lower_activation for x in b], dtype=float)
        self._upper_activation = np.asarray([x.upper_activation for x in b], dtype=float)
        self._upper_safety = np.asarray([x.upper_safety for x in b], dtype=float)
        self._set_gain = np.asarray([float(t.gain[0, 0]) for t in set_tasks], dtype=float)
        # position of each set task inside the list of set tasks of its level
        self._set_index_by_level = [
            np.flatnonzero(self._set_level == li) for li in range(len(self.levels))
        ]

        # Weights (eq. 33-34) over the controlled variables.
        w = self._parse_weights(weights)
        self.weights = w
        wc = w[system.controlled_idx]
        self._w_isqrt = 1.0 / np.sqrt(wc)

        for fname, val in (
            ("release_fraction", release_fraction),
            ("rank_tol", rank_tol),
            ("damping", damping),
            ("damping_threshold", damping_threshold),
            ("cone_tol", cone_tol),
        ):
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not np.isfinite(val) or val < 0:
                raise TaskError(f"hierarchy: field {fname!r} must be a finite number >= 0, got {val!r}")
        if damping_threshold <= rank_tol:
            raise TaskError(
                f"hierarchy: field 'damping_threshold' ({damping_threshold}) must exceed "
                f"'rank_tol' ({rank_tol})"
            )
        self.rank_tol = float(rank_tol)
        self.damping = float(damping)
        self.damping_threshold = float(damping_threshold)
        self.cone_tol = float(cone_tol)
        self.release_fraction = float(release_fraction)
        if release_checks is None:
            self.release_checks = -1
        elif isinstance(release_checks, bool) or not isinstance(release_checks, int) or release_checks < 1:
            raise TaskError(
                f"hierarchy: field 'release_checks' must be a positive integer or None, got "
                f"{release_checks!r}"
            )
        else:
            self.release_checks = int(release_checks)
        if isinstance(release_dwell, bool) or not isinstance(release_dwell, int) or release_dwell < 1:
            raise TaskError(
                f"hierarchy: field 'release_dwell' must be a positive integer, got {release_dwell!r}"
            )
        self.release_dwell = int(release_dwell)
        if (isinstance(release_dwell_max, bool) or not isinstance(release_dwell_max, int)
                or release_dwell_max < self.release_dwell):
            raise TaskError(
                "hierarchy: field 'release_dwell_max' must be an integer >= release_dwell "
                f"({self.release_dwell}), got {release_dwell_max!r}"
            )
        self.release_dwell_max = int(release_dwell_max)
        with np.errstate(invalid="ignore"):
            up_band = np.nan_to_num(self._upper_safety - self._upper_activation, posinf=0.0)
            lo_band = np.nan_to_num(self._lower_activation - self._lower_safety, posinf=0.0)
        self._release_upper = self.release_fraction * self._set_gain * up_band
        self._release_lower = self.release_fraction * self._set_gain * lo_band
        self._inv_max_velocity = np.zeros(system.n_controlled)
        if max_velocity is None:
            self.max_velocity: NDArray[np.float64] | None = None
        else:
            mv = np.broadcast_to(np.asarray(max_velocity, dtype=float), (system.n_controlled,))
            if not (np.isfinite(mv).all() and (mv > 0).all()):
                raise TaskError(
                    "hierarchy: field 'max_velocity' must be finite and > 0 for each of the "
                    f"{system.n_controlled} controlled variables, got {np.asarray(max_velocity).tolist()}"
                )
            self.max_velocity = mv.copy()
            self._inv_max_velocity = 1.0 / self.max_velocity
        self._pack()

    def _make_batches(self) -> None:
        """Group the set-based tasks of one kind whose class evaluates several at once
        (``cls._batch(tasks)``, e.g. joint limits and virtual walls: one vectorised evaluation
        for all their rows); the other tasks are evaluated one by one."""
        groups: dict[type, list[int]] = {}
        for i, t in enumerate(self.tasks):
            if t.is_set_based and callable(getattr(type(t), "_batch", None)):
                groups.setdefault(type(t), []).append(i)
        self._batches: list[Any] = []
        template: list[Any] = [None] * len(self.tasks)
        batched: set[int] = set()
        for cls, idx in groups.items():
            if len(idx) < 2:
                continue
            batch = getattr(cls, "_batch")([self.tasks[i] for i in idx])  # noqa: B009
            if batch is None:
                continue
            self._batches.append(batch)
            for i, ev in zip(idx, batch.evals, strict=True):
                template[i] = ev
                batched.add(i)
        self._eval_template = template
        self._plain = tuple((i, t) for i, t in enumerate(self.tasks) if i not in batched)

    def _pack(self) -> None:
        """Packed constants and buffer layout of the compiled kernels (see ``_kernels``)."""
        sysm = self.system
        nc, nu, q = sysm.n_controlled, sysm.uncontrolled_idx.size, self.q
        head = [self.n_rows, sysm.n, nc, nu, q, len(self.levels), self._eq_row_idx.size]
        self._static_i = np.concatenate(
            [np.asarray(head, dtype=np.int64), self._eq_start, self._eq_stop, self._set_row64,
             self._set_level64, self._eq_row_idx, self._ctrl64, self._unc64]
        ).astype(np.int64)
        has_vmax = self.max_velocity is not None
        inv_vmax = self._inv_max_velocity if has_vmax else np.zeros(nc)
        head_f = [self.damping_threshold, self.damping, self.rank_tol, self.cone_tol,
                  sysm.zero_column_tol, 1.0 if has_vmax else 0.0]
        self._static_f = np.concatenate(
            [np.asarray(head_f), self._lower_safety, self._lower_activation,
             self._upper_activation, self._upper_safety, self._set_gain, self._release_upper,
             self._release_lower, self._w_isqrt, inv_vmax]
        ).astype(np.float64)
        sizes = [("jt", self.n_rows * nc), ("rhs", self.n_rows), ("side", q), ("rate_u", q),
                 ("set_jacobian_c", q * nc), ("zeta", sysm.n), ("zeta_c", nc), ("scale", 1),
                 ("switches", 1)]
        self._buf: dict[str, slice] = {}
        start = 0
        for name, size in sizes:
            self._buf[name] = slice(start, start + size)
            start += size
        self._buf_size = start
        self._sl_zeta = self._buf["zeta"]
        self._sl_zc = self._buf["zeta_c"]
        self._i_scale = self._buf["scale"].start
        self._zero_u = np.zeros(nu)
        self._zero_u.flags.writeable = False

    def _parse_weights(self, weights: Any) -> NDArray[np.float64]:
        n = self.system.n
        if weights is None:
            return np.ones(n)
        if isinstance(weights, Mapping):
            w = np.ones(n)
            for agent, val in weights.items():
                sl = self.system.slice(agent) if agent in self.system.agent_names else None
                if sl is None:
                    raise TaskError(
                        f"hierarchy: field 'weights' names unknown agent {agent!r}; valid agents: "
                        f"{list(self.system.agent_names)}"
                    )
                arr = np.asarray(val, dtype=float)
                size = sl.stop - sl.start
                if arr.ndim == 0:
                    arr = np.full(size, float(arr))
                if arr.shape != (size,):
                    raise TaskError(
                        f"hierarchy: field 'weights' of agent {agent!r} has shape {arr.shape}, "
                        f"expected ({size},)"
                    )
                w[sl] = arr
        else:
            arr = np.asarray(weights, dtype=float)
            if arr.ndim == 0:
                w = np.full(n, float(arr))
            elif arr.shape == (n,):
                w = arr.copy()
            else:
                raise TaskError(
                    f"hierarchy: field 'weights' must be a scalar, an array of shape ({n},) or a "
                    f"mapping agent -> weights, got shape {arr.shape}"
                )
        if not (np.isfinite(w).all() and (w > 0).all()):
            raise TaskError(
                "hierarchy: field 'weights' must be finite and > 0 (W positive-definite diagonal, "
                f"eq. 34), got {w.tolist()}"
            )
        return w

    def level_of(self, task_name: str) -> int:
        """Index of the level of a task (0 = highest priority)."""
        try:
            return self._level_of[task_name]
        except KeyError:
            raise TaskError(
                f"hierarchy: unknown task {task_name!r}; valid tasks: {list(self.task_names)}"
            ) from None

    def rows(self, task_name: str) -> slice:
        """Rows of a task in the stacked task matrix of a :class:`Problem`."""
        self.level_of(task_name)
        return self._rows[task_name]

    def __repr__(self) -> str:
        lv = " > ".join("[" + ", ".join(t.name for t in g) + "]" for g in self.levels)
        return f"Hierarchy({lv})"
