"""One compiled call per IK step: every task's evaluation and the solver together.

After :meth:`RobotConfiguration.update` (Pinocchio's kinematics, one call batch), a hierarchy
whose tasks are all of the library kinds below, on one configuration, is stepped by a single
numba call, :func:`fused_step_kernel`: it evaluates every task (the same compiled kernels the
tasks' ``evaluate`` calls: eq. 20-22 joint limits, eq. 23-26 virtual walls, eq. 27-31 global
pose, eq. 39-42 field of view, eq. 43-45 manipulability, eq. 49-52 centre of mass) into the
tasks' own :class:`TaskEval` buffers and the stacked arrays of the step, then runs
``_kernels.step_fused`` (eq. 3, 5, 6-8, the mode selection and the velocity limit).

The step is the same computation as ``Solver.step`` through ``problem._gather`` (each task's
``evaluate``, then ``step_fused``); the tests compare the two step by step. Any other task kind,
a subclass of a library task, or a kernel that needs a numpy fallback (a manipulability
Cholesky failure, a field of view whose target meets the camera) sends the step, or the whole
hierarchy, to that generic path, which gives the same numbers or raises the same errors.

Dispatch: numba's cost per call grows with the number of array arguments, so the arrays that
live across steps (task buffers, the configuration's stacked frame arrays, the hierarchy's
packed constants) go in four typed lists built once (``L1`` 1-D, ``L2`` 2-D, ``L3`` 3-D float
arrays, ``LI`` 1-D int64 arrays), and a plan ``plan_i`` / ``plan_f`` (one row per task) says
where each task's inputs and outputs are.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, typed
from numpy.typing import NDArray

from companion.tpik._configuration_kernel import compose_world_kernel
from companion.tpik._kernels import step_fused
from companion.tpik.tasks._com_kernel import com_kernel
from companion.tpik.tasks._fov_kernel import fov_kernel
from companion.tpik.tasks._manip_kernel import manipulability_kernel2
from companion.tpik.tasks._pose_kernel import global_pose_kernel

__all__ = ["FusedStep", "fused_step_kernel"]

# Task kinds of plan_i[t, 0].
JOINT_LIMIT, WALL, GLOBAL_POSE, FIELD_OF_VIEW, CENTER_OF_MASS, MANIPULABILITY = 1, 2, 3, 4, 5, 6
# plan_i columns: 0 kind, 1 row0, 2 dim, 3 jacobian, 4 value, 5 error, 6 feedforward,
# 7 desired (indices into L; equality tasks only), 8 set index or -1, 9 error offset,
# 10 feedforward offset, 11 value offset, 12 value size (in efv), 13-19 the kind's parameters.
_NI = 20
_NF = 4
# Fixed slots of L (every entry a 2-D C array; 1-D arrays as (1, m) views, 3-D as 2-D views).
_X, _PVEH, _COM, _STATIC_F, _ZETA, _COMJ, _GAIN, _VPOS, _WPOS = 0, 1, 2, 3, 4, 5, 6, 7, 8
_VROT, _VJAC, _DOMEGA, _WROT, _WJAC = 9, 10, 11, 12, 13
# ints = [n_frames, nv, n_o, n_dmap, n_efv, static_i offset, d_idx offset, static_i...,
#         d_idx..., manipulability column bounds...]
FALLBACK = -100
"""Kernel status: this step needs the generic path (the solver's state was not touched)."""


@njit(cache=True, nogil=True)
def fused_step_kernel(
    L: Any, ints: Any, plan_i: Any, plan_f: Any, forbidden: Any, rv: Any, omega: Any, zu: Any,
    out: Any, prev: Any, active: Any, held_checks: Any, step: Any, locked: Any,
) -> Any:  # numba types the arguments from the call site  # pragma: no cover - compiled; covered through Solver.step (tests/tpik/test_fused.py)
    """Evaluate every task of the plan and solve the step (``_kernels.step_fused``).

    ``out`` (fresh per step) receives [jacobian (n_rows * n), efv, set_value (q), buf]. Returns
    the hierarchy solves, or :data:`FALLBACK` (a task needs its numpy path, or the evaluation
    is rejected: the generic path then raises the error naming the task). ``locked``: the tasks
    of ``prev`` within their minimum dwell, not tested for deactivation (paper, section 2).
    """
    n_frames, nv, n_o, n_dmap, n_efv = ints[0], ints[1], ints[2], ints[3], ints[4]
    static_i = ints[ints[5] : ints[6]]
    d_idx = ints[ints[6] : ints[6] + n_dmap]
    static_f = L[_STATIC_F][0]
    x = L[_X][0]
    p_vehicle = L[_PVEH][0]
    zeta_map = L[_ZETA]
    v_pos = L[_VPOS]
    w_pos = L[_WPOS]
    n_rows, n, q = static_i[0], static_i[1], static_i[4]
    v_rot = L[_VROT].reshape((n_frames, 3, 3))
    v_jac = L[_VJAC].reshape((n_frames, 6, nv))
    w_rot = L[_WROT].reshape((n_frames, 3, 3))
    w_jac = L[_WJAC].reshape((n_frames, 6, n))
    jac = out[: n_rows * n].reshape((n_rows, n))
    efv = out[n_rows * n : n_rows * n + n_efv]
    set_value = out[n_rows * n + n_efv : n_rows * n + n_efv + q]
    buf = out[n_rows * n + n_efv + q :]
    composed = np.zeros(n_frames, dtype=np.bool_)
    for t in range(plan_i.shape[0]):
        p = plan_i[t]
        kind = p[0]
        r0, dim = p[1], p[2]
        if kind == JOINT_LIMIT:  # sigma = q_i, J = e_i^T (eq. 20-22)
            for j in range(n):
                jac[r0, j] = 0.0
            jac[r0, p[13]] = 1.0
            set_value[p[8]] = x[p[13]]
            continue
        if kind == WALL:  # sigma = n_V . p^V - offset, J_arm = n_V^T J_pos (eq. 23-26)
            slot, c0, c1 = p[13], p[14], p[15]
            nx, ny, nz = plan_f[t, 0], plan_f[t, 1], plan_f[t, 2]
            pv = v_pos[slot]
            set_value[p[8]] = nx * pv[0] + ny * pv[1] + nz * pv[2] - plan_f[t, 3]
            jv = v_jac[slot]
            for j in range(n):
                jac[r0, j] = 0.0
            for j in range(c0, c1):
                jac[r0, j] = nx * jv[0, j] + ny * jv[1, j] + nz * jv[2, j]
            continue
        jt = L[p[3]]
        value = L[p[4]][0]
        error = L[p[5]][0]
        desired = L[p[7]][0]
        if kind == GLOBAL_POSE:
            slot = p[13]
            if not composed[slot]:
                compose_world_kernel(
                    v_pos[slot], v_rot[slot], v_jac[slot], zeta_map, rv, p_vehicle, w_pos[slot],
                    w_rot[slot], w_jac[slot],
                )
                composed[slot] = True
            global_pose_kernel(w_pos[slot], w_rot[slot], w_jac[slot], desired, value, error, jt)
        elif kind == FIELD_OF_VIEW:
            cs, ts = p[13], p[14]
            if not fov_kernel(
                v_rot[cs], v_pos[ts], v_pos[cs], rv, v_jac[cs], p[15], p[16], value, desired,
                error, jt,
            ):
                return FALLBACK
        elif kind == CENTER_OF_MASS:
            com_kernel(L[_COM][0], L[_COMJ], p[13], plan_f[t, 0], desired, value, error, jt[0])
        elif kind == MANIPULABILITY:
            s0, s1, cb = p[13], p[14], p[19]
            d_omega = L[_DOMEGA].reshape((n_dmap, 3, n_o))
            w, ok = manipulability_kernel2(
                L[p[15]], L[p[16]], p[17], omega, L[p[18]], plan_f[t, 0], ints[cb : cb + 2],
                ints[cb + 2 : cb + 4], d_idx, d_omega, jt[0], v_pos[s0], v_jac[s0], v_pos[s1],
                v_jac[s1],
            )
            if not ok:
                return FALLBACK
            value[0] = w
            error[0] = desired[0] - w
        # stack the rows, the error, the feedforward and the value
        ff = L[p[6]][0]
        for i in range(dim):
            for j in range(n):
                jac[r0 + i, j] = jt[i, j]
            efv[p[9] + i] = error[i]
            efv[p[10] + i] = ff[i]
        for i in range(p[12]):
            efv[p[11] + i] = value[i]
    n_solves = step_fused(
        jac, efv, set_value, zu, L[_GAIN], forbidden, static_i, static_f, buf, prev, active,
        held_checks, step, locked,
    )
    return FALLBACK if n_solves < 0 else n_solves


def _as2d(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """A 2-D C-contiguous float64 view of ``a`` (same memory), or _NotFusable."""
    if a.dtype != np.float64 or not a.flags.c_contiguous or not a.flags.writeable:
        raise _NotFusable
    v = a.reshape(1, -1) if a.ndim == 1 else a.reshape(-1, a.shape[-1]) if a.ndim == 3 else a
    if v.ndim != 2 or (v.size and v.ctypes.data != a.ctypes.data):
        raise _NotFusable
    return v


class _NotFusable(Exception):
    """A task or configuration the compiled step does not cover (use the generic path)."""


class FusedStep:
    """The plan of the compiled step of one hierarchy on one configuration (see the module).

    Built by :meth:`build`, which returns None when some task is not of a covered kind;
    :meth:`run` does one step or returns None to ask for the generic path.
    """

    def __init__(self, hierarchy: Any, config: Any) -> None:
        self.hierarchy = hierarchy
        self.config = config
        self._frames_version = config._frames_version
        self._build()

    @classmethod
    def build(cls, hierarchy: Any, config: Any) -> FusedStep | None:
        from companion.tpik.configuration import RobotConfiguration

        if not isinstance(config, RobotConfiguration):
            return None
        try:
            return cls(hierarchy, config)
        except _NotFusable:
            return None

    def _build(self) -> None:
        from companion.tpik.tasks.center_of_mass import CenterOfMassTask
        from companion.tpik.tasks.field_of_view import FieldOfViewTask
        from companion.tpik.tasks.global_pose import GlobalPoseTask
        from companion.tpik.tasks.joint_limit import JointLimitTask
        from companion.tpik.tasks.manipulability import ManipulabilityTask
        from companion.tpik.tasks.virtual_wall import VirtualWallTask

        h, config = self.hierarchy, self.config
        n, nv = config.n, config.model.nv
        if h.system.n != n or config._zeta_map.shape != (nv, n):
            raise _NotFusable
        d_idx, d_omega = config.vehicle_angular_map_derivatives
        if d_omega is not config._dmap or d_omega.ndim != 3:
            raise _NotFusable
        # writable views of the same memory (a typed list holds writable arrays)
        p_vehicle = config._x[0:3]
        if config.vehicle_position.ctypes.data != p_vehicle.ctypes.data:
            raise _NotFusable
        n_frames = config._v_pos_all.shape[0]
        self._w_pos = np.zeros((n_frames, 3))
        self._w_rot = np.zeros((n_frames, 3, 3))
        self._w_jac = np.zeros((n_frames, 6, n))
        fixed = [config._x, p_vehicle, config._com_view, h._static_f, config._zeta_map,
                 config._com_jacobian_vehicle, h._gain_eq, config._v_pos_all, self._w_pos,
                 config._v_rot_all, config._v_jac_all, d_omega, self._w_rot, self._w_jac]
        L: list[NDArray[np.float64]] = [_as2d(a) for a in fixed]

        def add(a: NDArray[np.float64]) -> int:
            L.append(_as2d(a))
            return len(L) - 1

        static_i = h._static_i
        ints = [n_frames, nv, d_omega.shape[2], d_omega.shape[0], 0, 7, 7 + static_i.size,
                *static_i.tolist(), *np.asarray(d_idx, dtype=np.int64).tolist()]
        tasks = h.tasks
        plan_i = np.zeros((len(tasks), _NI), dtype=np.int64)
        plan_f = np.zeros((len(tasks), _NF))
        n_eq_rows = h._eq_row_idx.size
        e_off, v_off = 0, 2 * n_eq_rows
        set_index = {t.name: k for k, t in enumerate(h.set_tasks)}
        self.referenced: list[Any] = []
        self.needs_world = self.needs_com = self.needs_dmap = False
        self._eq_evals: dict[int, Any] = {}
        for i, t in enumerate(tasks):
            if id(getattr(t, "_config", None)) != id(config):  # (no narrowing of config)
                raise _NotFusable
            p = plan_i[i]
            r = h._rows[t.name]
            p[1], p[2] = r.start, r.stop - r.start
            kind = type(t)
            if t.is_set_based:
                p[8] = set_index[t.name]
                if isinstance(t, JointLimitTask) and kind is JointLimitTask:
                    if t._x is not config._x_view:
                        raise _NotFusable
                    p[0], p[13] = JOINT_LIMIT, t.index
                elif kind is VirtualWallTask:
                    p[0], p[13], p[14], p[15] = WALL, t._slot, t._cols.start, t._cols.stop
                    plan_f[i, :4] = (t._nx, t._ny, t._nz, t._offset)
                else:
                    raise _NotFusable
                continue
            ev = t._eval
            if ev.jacobian.shape != (t.dim, n) or ev.error.shape != (t.dim,):
                raise _NotFusable
            self._eq_evals[i] = ev
            p[3], p[4], p[5] = add(ev.jacobian), add(ev.value), add(ev.error)
            p[6], p[7] = add(ev.feedforward), add(ev.desired)
            if kind is GlobalPoseTask:
                p[0], p[13] = GLOBAL_POSE, t._slot
                self.referenced.append(t)
                self.needs_world = True
            elif kind is FieldOfViewTask:
                p[0], p[13], p[14], p[15], p[16] = FIELD_OF_VIEW, t._cs, t._ts, t._c0, t._c1
            elif kind is CenterOfMassTask:
                p[0], p[13] = CENTER_OF_MASS, t._first
                plan_f[i, 0] = t.guard_m
                self.needs_com = True
            elif kind is ManipulabilityTask and len(t._slots) == 2:
                p[0], p[13], p[14] = MANIPULABILITY, t._slots[0], t._slots[1]
                p[15], p[16], p[17], p[18] = add(t._jm), add(t._r), t._ori_start, add(t._wg)
                p[19] = len(ints)
                ints.extend([*t._col_start.tolist(), *t._col_stop.tolist()])
                plan_f[i, 0] = t.singular_w
                self.needs_dmap = True
            else:
                raise _NotFusable
            p[8] = -1
            p[9], p[10], p[11], p[12] = e_off, n_eq_rows + e_off, v_off, ev.value.shape[0]
            e_off += t.dim
            v_off += ev.value.shape[0]
        self.n_efv = v_off if n_eq_rows else 0
        ints[4] = self.n_efv
        self.plan_i, self.plan_f = plan_i, plan_f
        self._ints = np.asarray(ints, dtype=np.int64)
        self._list = typed.List(L)
        self._forbidden = np.ascontiguousarray(h._forbidden)
        n_jac = h.n_rows * n
        self._sl_jac = slice(0, n_jac)
        self._sl_efv = slice(n_jac, n_jac + self.n_efv)
        self._sl_set = slice(n_jac + self.n_efv, n_jac + self.n_efv + h.q)
        self._buf0 = n_jac + self.n_efv + h.q
        self._out_size = self._buf0 + h._buf_size
        self._jac_shape = (h.n_rows, n)

    def evals(self, jac: NDArray[np.float64], set_value: NDArray[np.float64]) -> tuple[Any, ...]:
        """The step's TaskEval of every task (hierarchy order): the equality tasks' own, and
        for the set-based ones views of the step's stacked rows and values (as the batches of
        the generic path)."""
        from companion.tpik.task import TaskEval

        h = self.hierarchy
        out: list[Any] = []
        k = 0
        for i, t in enumerate(h.tasks):
            if i in self._eq_evals:
                out.append(self._eq_evals[i])
                continue
            r = h._rows[t.name].start
            v = set_value[k : k + 1]
            out.append(TaskEval(v, jac[r : r + 1], np.zeros(1), np.zeros(1), v))
            k += 1
        return tuple(out)

    def stale(self, config: Any) -> bool:
        """True when ``config`` is not this plan's, or gained tracked frames since the build."""
        return config is not self.config or config._frames_version != self._frames_version

    def run(
        self, zu: NDArray[np.float64], prev: NDArray[np.bool_], active: NDArray[np.bool_],
        held_checks: int, step: int, locked: NDArray[np.bool_],
    ) -> tuple[int, NDArray[np.float64]] | None:
        """One step (kinematics already updated); (solves or -status, out), or None: generic.
        ``locked``: tasks of ``prev`` not tested for deactivation (the minimum dwell)."""
        config = self.config
        cstep = config._step
        for t in self.referenced:
            if not t._desired_set:
                t.hold_current()
        if self.needs_world and config._bd_step != cstep:
            config._fill_zeta_map(config._zeta_map)
            config._bd_step = cstep
        if self.needs_com and config._com_step != cstep:
            config._update_com()
        if self.needs_dmap and config._dmap_step != cstep:
            config._angular_map_derivatives(config._dmap)
            config._dmap_step = cstep
        out = np.empty(self._out_size)
        status = fused_step_kernel(
            self._list, self._ints, self.plan_i, self.plan_f, self._forbidden,
            config.vehicle_rotation, config.vehicle_angular_map, zu, out, prev, active,
            held_checks, step, locked,
        )
        if status == FALLBACK:
            return None
        return int(status), out
