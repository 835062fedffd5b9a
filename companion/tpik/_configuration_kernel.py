"""Compiled (numba) kernel of the models: world quantities of a tracked frame in one call.

Compiled with ``cache=True`` (see ``companion.tpik._kernels``); the numpy form is
``RobotConfiguration._compose_world_numpy`` (``companion.tpik.configuration``) (the tests compare the two).
"""

from __future__ import annotations

from numba import njit

__all__ = ["compose_world_kernel"]


@njit(cache=True, nogil=True)
def compose_world_kernel(
    v_pos, v_rot, v_jac, zeta_map, rv, p_vehicle, w_pos, w_rot, w_jac
):  # pragma: no cover - compiled; covered through RobotConfiguration.positions/jacobians
    """p = p_V + R_V p^V, R = R_V R^V, J = blockdiag(R_V, R_V) J^V C (eq. 29-31), in place.

    v_jac (6, nv) is Pinocchio's Jacobian with F_V at the origin, zeta_map C (nv, n) maps zeta
    to Pinocchio's velocity (identity off its vehicle block, whose non-zero entries it skips).
    """
    for i in range(3):
        acc = p_vehicle[i]
        for k in range(3):
            acc += rv[i, k] * v_pos[k]
        w_pos[i] = acc
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += rv[i, k] * v_rot[k, j]
            w_rot[i, j] = acc
    nv, n = zeta_map.shape
    for blk in range(2):
        r0 = 3 * blk
        for j in range(n):
            # t = (J^V C)[r0:r0+3, j]
            t0 = 0.0
            t1 = 0.0
            t2 = 0.0
            for k in range(nv):
                c = zeta_map[k, j]
                if c != 0.0:
                    t0 += v_jac[r0, k] * c
                    t1 += v_jac[r0 + 1, k] * c
                    t2 += v_jac[r0 + 2, k] * c
            for i in range(3):
                w_jac[r0 + i, j] = rv[i, 0] * t0 + rv[i, 1] * t1 + rv[i, 2] * t2
