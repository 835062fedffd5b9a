"""Manipulability (eq. 43-45): Yoshikawa's measure of the stacked end-effector Jacobians, with its
analytic gradient; optimization, tight cooperation (vehicle and both arms)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from companion.tpik.configuration import RobotConfiguration
from companion.tpik.task import EqualityTask, Role, TaskError, TaskEval

from ._common import as_vector, check_config, make_eval, resolve_frame
from ._manip_kernel import gradient_kernel, manipulability_kernel, manipulability_kernel2

__all__ = ["ManipulabilityTask", "manipulability_jacobian"]


def _cross_cols(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Column-wise cross products of two (3, k) arrays (no np.cross: fewer numpy calls)."""
    out = np.empty_like(u)
    out[0] = u[1] * v[2] - u[2] * v[1]
    out[1] = u[2] * v[0] - u[0] * v[2]
    out[2] = u[0] * v[1] - u[1] * v[0]
    return out


class ManipulabilityTask(EqualityTask):
    """sigma = w(x) = sqrt(det(J_m J_m^T)) (eq. 44), J_m = [J_inertial,L; J_inertial,R] (eq. 43).

    w is invariant to orthogonal changes of the rows' and columns' coordinates, so it is
    evaluated on J_m written in the vehicle frame with the vehicle-position columns replaced
    by the identity: per end effector e, [[I, -S(r_e) Omega, A_e], [O, Omega, A_e']] where
    r_e = p_e^V, Omega maps the orientation rates to the vehicle's body angular velocity
    (aerial: R_V^T T(phi_V), which depends on roll and pitch; Movo: e_z) and A_e is the arm
    Jacobian in F_V. w therefore depends on the arm joints and (aerial) on roll and pitch.

    Gradient (eq. 45), analytic: dw/dx_k = w <G, dJ_m/dx_k> with G = (J_m J_m^T)^-1 J_m. For a
    serial chain of revolute joints with axes z_i and linear columns l_i (both in F_V),
    dl_i/dq_j = z_min(i,j) x l_max(i,j) and dz_i/dq_j = z_j x z_i (j < i), so each contraction
    reduces to prefix and suffix sums: O(n) per arm in a handful of numpy calls, no finite
    differences. Near a singularity (Cholesky failure or w below ``singular_w``) it switches to
    the SVD form G w = sum_i (prod_{j != i} s_j) u_i v_i^T, which stays bounded.

    ``set_reference(desired, rate)``: the target w_d (the paper maximizes w at the lowest
    priority: pick w_d above the reachable values); error w_d - w.
    """

    def __init__(
        self,
        config: RobotConfiguration,
        frames: tuple[str, str] = ("left_ee", "right_ee"),
        *,
        desired: float = 1.0,
        gain: ArrayLike = 1.0,
        singular_w: float = 1e-9,
        name: str | None = None,
        priority: int | None = None,
    ) -> None:
        task_name = name or "manipulability"
        slots = [resolve_frame(task_name, config, f) for f in frames]
        try:
            arms = [config.frame_arm(s) for s in slots]
        except ValueError as exc:
            raise TaskError(f"task {task_name!r}: field 'frames': {exc}") from None
        agents = ["base", *dict.fromkeys(a.name for a in arms)]
        self.dim = 1
        super().__init__(
            task_name, role=Role.OPTIMIZATION, value_agents=agents, gain=gain, priority=priority
        )
        self._config = config
        self._slots = slots
        self._arms = arms
        self.singular_w = float(singular_w)
        n = config.n
        k = len(slots)
        self._jm = np.zeros((6 * k, n))
        self._pos_cols = [i for i in range(3) if config.state_names[i] in ("x", "y", "z", "z_torso")]
        self._ori_cols = list(config.vehicle_orientation_columns)
        if self._ori_cols != list(range(self._ori_cols[0], self._ori_cols[0] + len(self._ori_cols))):
            raise TaskError(f"task {task_name!r}: vehicle orientation columns must be contiguous")
        self._ori_start = self._ori_cols[0]
        self._r = np.zeros((k, 3))
        self._wg = np.zeros((6 * k, n))
        self._col_start = np.array([a.columns.start for a in arms], dtype=np.int64)
        self._col_stop = np.array([a.columns.stop for a in arms], dtype=np.int64)
        for e in range(k):
            for r, c in enumerate(self._pos_cols):
                self._jm[6 * e + r, c] = 1.0
        self._eval = make_eval(1, 1, n)
        self._grad = self._eval.jacobian[0]
        self.set_reference(desired)

    def set_reference(self, desired: ArrayLike, rate: ArrayLike | None = None) -> None:
        """Target manipulability w_d (unitless) and its rate."""
        self._eval.desired[:] = as_vector(self.name, "desired", desired, 1)
        self._eval.feedforward[:] = 0.0 if rate is None else as_vector(self.name, "rate", rate, 1)
        self._desired_w = float(self._eval.desired[0])

    def _fill(self, config: RobotConfiguration) -> list[tuple[np.ndarray, np.ndarray]]:
        jm = self._jm
        omega = config.vehicle_angular_map
        oc = self._ori_cols
        rel = []
        for e, (slot, arm) in enumerate(zip(self._slots, self._arms, strict=True)):
            r, a = config.vehicle_relative(slot)
            rel.append((r, a))
            rx, ry, rz = r.tolist()
            # -S(r) Omega = Omega x r, column-wise.
            o0, o1, o2 = omega[0], omega[1], omega[2]
            row = 6 * e
            jm[row, oc] = o1 * rz - o2 * ry
            jm[row + 1, oc] = o2 * rx - o0 * rz
            jm[row + 2, oc] = o0 * ry - o1 * rx
            jm[row + 3 : row + 6, oc] = omega
            jm[row : row + 6, arm.columns] = a
        return rel

    def value(self, config: RobotConfiguration) -> float:
        """w at the configuration's last update."""
        self._fill(config)
        return float(np.sqrt(max(np.linalg.det(self._jm @ self._jm.T), 0.0)))

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        """Value and analytic gradient (compiled kernel; see :meth:`evaluate_numpy`)."""
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        jm, r = self._jm, self._r
        omega = config.vehicle_angular_map
        d_idx, d_omega = config.vehicle_angular_map_derivatives
        grad = self._grad
        if len(self._slots) == 2:  # the copies of r and J_m's arm blocks inside the kernel
            s0, s1 = self._slots
            v_pos, v_jac = config.frame_positions_in_vehicle, config.frame_jacobians_in_vehicle
            w, ok = manipulability_kernel2(
                jm, r, self._ori_start, omega, self._wg, self.singular_w, self._col_start,
                self._col_stop, d_idx, d_omega, grad, v_pos[s0], v_jac[s0], v_pos[s1], v_jac[s1],
            )  # fmt: skip
        else:
            for e, (slot, arm) in enumerate(zip(self._slots, self._arms, strict=True)):
                p_v, a = config.vehicle_relative(slot)
                r[e] = p_v
                jm[6 * e : 6 * e + 6, arm.columns] = a
            w, ok = manipulability_kernel(
                jm, r, self._ori_start, omega, self._wg, self.singular_w, self._col_start,
                self._col_stop, d_idx, d_omega, grad,
            )  # fmt: skip
        if not ok:  # near a singularity: the bounded SVD form of w G
            w, wg = manipulability_jacobian(jm, self.singular_w)
            self._wg[:] = wg
            gradient_kernel(
                jm, self._wg, r, self._col_start, self._col_stop, self._ori_start, omega, d_idx,
                d_omega, grad,
            )  # fmt: skip
        ev.value[0] = w
        ev.error[0] = self._desired_w - w
        return ev

    def evaluate_numpy(self, config: RobotConfiguration) -> TaskEval:
        """The same as :meth:`evaluate` in plain numpy (the reference the kernel is tested on)."""
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        rel = self._fill(config)
        w, wg = manipulability_jacobian(self._jm, self.singular_w)
        ev.value[0] = w
        grad = ev.jacobian[0]
        grad[:] = 0.0
        oc = self._ori_cols
        d_idx, d_omegas = config.vehicle_angular_map_derivatives
        m_acc = np.zeros((3, len(oc)))
        for e, arm in enumerate(self._arms):
            r, a = rel[e]
            row = 6 * e
            g_lin = wg[row : row + 3]
            g_ang = wg[row + 3 : row + 6]
            cols = arm.columns
            gl, ga = g_lin[:, cols], g_ang[:, cols]
            lin, z = a[0:3], a[3:6]
            nz = lin.shape[1]
            crosses = _cross_cols(
                np.concatenate([lin, gl, z], axis=1), np.concatenate([gl, z, ga], axis=1)
            )
            ca = crosses[:, :nz]  # l_i x g_i
            cb = crosses[:, nz : 2 * nz]  # g_i x z_i
            cc = crosses[:, 2 * nz :]  # z_i x ga_i
            suffix_a = np.cumsum(ca[:, ::-1], axis=1)[:, ::-1]
            suffix_c = np.cumsum(cc[:, ::-1], axis=1)[:, ::-1] - cc
            prefix_b = np.cumsum(cb, axis=1) - cb
            # Vehicle block of the same rows: -S(r) Omega depends on the arm through r.
            g_lo = g_lin[:, oc]
            u = _cross_cols(config.vehicle_angular_map, g_lo).sum(axis=1)
            prefix_b -= u[:, None]
            grad[cols] += np.einsum("ij,ij->j", z, suffix_a + suffix_c) + np.einsum(
                "ij,ij->j", lin, prefix_b
            )
            if d_idx.size:
                rx, ry, rz = r.tolist()
                s_r = np.array(((0.0, -rz, ry), (rz, 0.0, -rx), (-ry, rx, 0.0)))
                m_acc += s_r @ g_lo + g_ang[:, oc]
        for k, d_omega in zip(d_idx.tolist(), d_omegas, strict=True):
            grad[k] += float(np.vdot(m_acc, d_omega))
        ev.error[0] = ev.desired[0] - w
        return ev


def manipulability_jacobian(jm: np.ndarray, singular_w: float = 1e-9) -> tuple[float, np.ndarray]:
    """(w, w G) for a wide matrix J_m: w = sqrt(det(J J^T)), G = (J J^T)^-1 J; bounded near
    singularities (SVD form)."""
    a = jm @ jm.T
    try:
        chol = np.linalg.cholesky(a)
        w = float(np.prod(np.diagonal(chol)))
        if w > singular_w and math.isfinite(w):
            return w, w * np.linalg.solve(a, jm)
    except np.linalg.LinAlgError:
        pass
    u, s, vt = np.linalg.svd(jm, full_matrices=False)
    w = float(np.prod(s))
    k = s.size
    coef = np.empty(k)
    for i in range(k):
        coef[i] = float(np.prod(np.delete(s, i)))
    return w, (u * coef) @ vt
