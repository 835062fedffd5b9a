"""Numpy reference of the compiled solver: one mode (eq. 6-8) and the mode selection.

The compiled kernels (``companion.tpik._kernels``, called by ``companion.tpik.solver``) follow
these functions line by line; the tests compare the two.

The recursion (eq. 6-8) in weighted controlled coordinates
--------------------------------------------------------
With W = diag(w) > 0 over the controlled variables (eq. 34) put ``y = W^{1/2} zeta_c`` and
``Jt_i = J_{i,c} W^{-1/2}``; the Moore-Penrose pseudo-inverse in ``y`` is the weighted
pseudo-inverse of eq. 33 in ``zeta_c`` (``J_W^+ = W^{-1/2} Jt^+``), and its null-space projector
is ``N_W = W^{-1/2} (I - Jt^+ Jt) W^{1/2}`` with ``J N_W = 0``. The whole recursion runs in ``y``,
so the weighting is consistent level after level. With M_i = Jt_i N_{i-1} (N_0 = I):

    y_i = y_{i-1} + M_i^+damped (sigma_dot_{i,d} + A_i sigma_tilde_i - J_{i,u} zeta_u - Jt_i y_{i-1})
    N_i = N_{i-1} - P_i,   P_i = orthogonal projector onto the row space of M_i

(since M_i = Jt_i N_{i-1} and N_{i-1} is an orthogonal projector, N_i is exactly the projector
onto the null space of the augmented Jacobian [Jt_1; ...; Jt_i], eq. 7-8). P_i comes from the
rank-thresholded decomposition of M_i (singular values below ``rank_tol`` count as zero), so the
projector is exact and only the inversion is damped. A damped projector would let the lower
levels leak into the higher ones by O(damping) (see shared/TPIK-NOTES.md).

Fast path: with G = M M^T = L L^T (Cholesky), trace(G^-1) = ||L^-1||_F^2 >= ||G^-1||_2, so
trace(G^-1) <= 1 / threshold^2 proves every singular value of M is at least the damping threshold:
then M^+ = M^T G^-1 needs no damping and P = W^T W with W = L^-1 M (orthonormal rows). Otherwise
(rank-deficient or ill-conditioned level, e.g. a wall row inside the pose rows) a thresholded SVD.

Singularity-robust inversion: each singular value s of J_i Z is inverted as 1/s when
s >= ``damping_threshold`` and as s / (s^2 + lambda^2 (1 - (s / threshold)^2)) below it, with
lambda = ``damping`` (continuous at the threshold, bounded by about 1 / (2 lambda)). Directions with
s < ``rank_tol`` are neither inverted nor removed from the null space.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from companion.tpik.problem import Problem

__all__ = ["damped_inverse_singular_values", "solve_mode_numpy", "select_mode_numpy"]


def damped_inverse_singular_values(
    s: NDArray[np.float64], threshold: float, damping: float
) -> NDArray[np.float64]:
    """Singularity-robust inverse of singular values (see module docstring)."""
    inv = np.empty_like(s)
    big = s >= threshold
    inv[big] = 1.0 / s[big]
    small = ~big
    if small.any():
        ss = s[small]
        lam2 = damping * damping * (1.0 - (ss / threshold) ** 2)
        inv[small] = ss / (ss * ss + lam2)
    return inv


def solve_mode_numpy(problem: Problem, active: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Controlled velocity zeta_c for one mode (numpy reference of the compiled kernel).

    Recursive Siciliano-Slotine form of eq. 6 with exact projectors (eq. 7-8), in the weighted
    controlled coordinates (eq. 5, 33-34); see the module docstring.

    Each level inverts M = J_i N_{i-1} (J_i in weighted controlled coordinates). Fast path: with
    G = M M^T, if ||G^-1||_F <= 1 / threshold^4 then every singular value of M is at least the
    damping threshold (||G^-1||_2 <= ||G^-1||_F), so the undamped M^+ = M^T G^-1 is the
    singularity-robust inverse and M has full row rank; N_i = N_{i-1} - M^+ M is then exact.
    Otherwise (rank-deficient or ill-conditioned level) a thresholded SVD gives the damped inverse
    and the exact projector.
    """
    h = problem.hierarchy
    jt = problem.jt
    rhs = problem.rhs
    nc = jt.shape[1]
    y = np.zeros(nc)
    proj: NDArray[np.float64] | None = None  # N^A_{i-1} in weighted coordinates; None = I
    thr = h.damping_threshold
    fro_max = thr ** -4
    rank_total = 0
    for li in range(len(h.levels)):
        rows = h._eq_rows[li]
        sidx = h._set_index_by_level[li]
        if sidx.size:
            act = sidx[active[sidx]]
            if act.size:
                rows = np.concatenate((rows, h._set_row[act])) if rows.size else h._set_row[act]
        m = rows.size
        if m == 0:
            continue
        a = jt[rows]
        if proj is None:
            mm = a
            res = rhs[rows]
        else:
            mm = a @ proj
            res = rhs[rows] - a @ y
        g = mm @ mm.T
        pinv = None
        if m + rank_total <= nc:
            if m == 1:
                g00 = float(g[0, 0])
                if g00 >= thr * thr:
                    pinv = mm.T / g00
            else:
                try:
                    gi = np.linalg.inv(g)
                except np.linalg.LinAlgError:
                    gi = None
                if gi is not None:
                    fro = float(np.vdot(gi, gi))
                    if fro <= fro_max:  # also False for NaN
                        pinv = mm.T @ gi
        if pinv is not None:
            y = y + pinv @ res
            rank = m
            step = pinv @ mm
        else:
            u, s, vt = np.linalg.svd(mm, full_matrices=False)
            inv = damped_inverse_singular_values(s, thr, h.damping)
            y = y + vt.T @ (inv * (u.T @ res))
            rank = int(np.count_nonzero(s > h.rank_tol))
            vr = vt[:rank]
            step = vr.T @ vr
        rank_total += rank
        if rank_total >= nc:
            break
        proj = (np.eye(nc) - step) if proj is None else proj - step
    return y * h._w_isqrt


def select_mode_numpy(
    problem: Problem, active: NDArray[np.bool_], held: NDArray[np.bool_] | None = None,
    locked: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.float64], int]:
    """Active-set mode selection, numpy reference of the compiled kernel (same contract).

    Deactivation is the paper's (section 2, after Moe et al. 2016): an active task is dropped
    when the solution (6) of the mode without it is valid; a ``held`` one (active at the
    previous step) also needs an inward rate of at least its release rate (0 with
    ``release_fraction`` = 0: an outward rate <= 0). ``locked``: tasks never tested for
    deactivation (held ones within their minimum dwell, ``release_dwell``).
    """
    if held is None:
        held = np.zeros_like(active)
    if locked is None:
        locked = np.zeros_like(active)
    h = problem.hierarchy
    cand = problem.set_side != 0
    n_cand = int(np.count_nonzero(cand))
    if n_cand == 0:
        return solve_mode_numpy(problem, active), 1
    # Rate of each set task per unit controlled velocity, and the uncontrolled offset.
    jset = problem.jacobian[h._set_row][:, h.system.controlled_idx]
    side = problem.set_side.astype(float)
    tol = h.cone_tol

    def outward(zc: NDArray[np.float64]) -> NDArray[np.float64]:
        return side * (jset @ zc + problem.set_rate_u)

    n_solves = 0
    # Phase 1 (at most n_cand adds): add the worst violator until the mode is valid.
    while True:
        zc = solve_mode_numpy(problem, active)
        n_solves += 1
        out = outward(zc)
        viol = cand & ~active & (out > tol)
        if not viol.any():
            break
        active[int(np.argmax(np.where(viol, out, -np.inf)))] = True  # the worst violator
    # Phase 2 (each drop shrinks the set): drop an active task whose removal leaves a valid mode
    # (it would move inward), until none can be dropped.
    dropped = True
    while dropped:
        dropped = False
        for k in np.flatnonzero(active & ~locked):
            active[k] = False
            zk = solve_mode_numpy(problem, active)
            n_solves += 1
            outk = outward(zk)
            release = h._release_upper[k] if side[k] > 0 else h._release_lower[k]
            if not (cand & ~active & (outk > tol)).any() and not (held[k] and outk[k] > -release):
                zc = zk
                dropped = True
                break
            active[k] = True
    return zc, n_solves
