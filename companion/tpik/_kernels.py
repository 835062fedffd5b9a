"""Compiled (numba) kernels of the solver: the recursion of eq. 6-8 for one mode, and the
active-set mode selection. Same algorithm as the numpy reference ``solver.solve_mode_numpy``;
the tests check that the two agree.

Compiled with ``cache=True``: the first import on a fresh machine compiles (several seconds),
later processes load the cache (``__pycache__`` next to this file, or ``NUMBA_CACHE_DIR``).

Layout (see ``Hierarchy``): ``jt`` (R, nc) holds every task row in weighted controlled
coordinates; level ``li`` owns the equality rows ``eq_start[li]:eq_stop[li]`` and the active
set-based rows ``set_row[k]`` with ``set_level[k] == li``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "solve_mode_kernel", "select_mode_kernel", "prepare_fused", "select_fused", "step_fused"
]


@njit(cache=True, nogil=True)
def _level_rows(li, eq_start, eq_stop, set_row, set_level, active, rows):  # pragma: no cover
    m = 0
    for r in range(eq_start[li], eq_stop[li]):
        rows[m] = r
        m += 1
    for k in range(set_row.size):
        if set_level[k] == li and active[k]:
            rows[m] = set_row[k]
            m += 1
    return m


@njit(cache=True, nogil=True)
def _merge_duplicate_rows(mm, res, cnt, m, nc):  # pragma: no cover - compiled
    """Merge the bitwise-identical rows of M = J N_{i-1} (m rows, in place); returns the number
    of distinct rows.

    Duplicated constraints (e.g. two limits on one joint) give equal rows: M = P A with A the
    k distinct rows and P (m, k) the 0/1 map of each row to its class (D = P^T P its counts).
    P D^-1/2 has orthonormal columns, so M and D^1/2 A have the same singular values and right
    singular vectors, and M^+ r = (D^1/2 A)^+ (D^-1/2 P^T r): the damped inversion of eq. 6-8 is
    unchanged (same singular values, same rank, same projector N_i) with row a_j scaled by
    sqrt(c_j) and its residual the sum over the class divided by sqrt(c_j). The level then
    often has full row rank again (the Cholesky path instead of an SVD).
    """
    k = 0
    for i in range(m):
        dup = -1
        for j in range(k):
            same = True
            for c in range(nc):
                if mm[j, c] != mm[i, c]:
                    same = False
                    break
            if same:
                dup = j
                break
        if dup >= 0:
            res[dup] += res[i]
            cnt[dup] += 1.0
        else:
            if k != i:
                for c in range(nc):
                    mm[k, c] = mm[i, c]
                res[k] = res[i]
            cnt[k] = 1.0
            k += 1
    if k < m:
        for j in range(k):
            if cnt[j] > 1.0:
                sc = np.sqrt(cnt[j])
                for c in range(nc):
                    mm[j, c] *= sc
                res[j] /= sc
    return k


@njit(cache=True, nogil=True)
def make_workspace(n_rows, nc):  # pragma: no cover - compiled
    """Scratch arrays of the recursion, allocated once per step."""
    return (np.empty(n_rows, dtype=np.int64), np.empty((n_rows, nc)), np.empty(n_rows),
            np.empty((n_rows, n_rows)), np.empty((n_rows, n_rows)), np.empty((n_rows, n_rows)),
            np.empty((n_rows, nc)), np.empty(n_rows), np.empty(nc), np.empty((nc, nc)))


@njit(cache=True, nogil=True)
def solve_mode_kernel(
    jt, rhs, eq_start, eq_stop, set_row, set_level, active, w_isqrt, thr, lam, rtol
):  # pragma: no cover - compiled; covered through solver.solve_mode
    """zeta_c of one mode (eq. 6-8); see ``solver.solve_mode_numpy`` for the mathematics."""
    ws = make_workspace(jt.shape[0], jt.shape[1])
    return solve_mode_ws(
        jt, rhs, eq_start, eq_stop, set_row, set_level, active, w_isqrt, thr, lam, rtol, ws
    )


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def solve_mode_ws(
    jt, rhs, eq_start, eq_stop, set_row, set_level, active, w_isqrt, thr, lam, rtol, ws
):  # pragma: no cover - compiled; covered through solver.solve_mode
    """:func:`solve_mode_kernel` on preallocated scratch arrays ``ws`` (make_workspace).

    Small dense loops instead of BLAS calls (the matrices are at most a few tens wide, where
    the call overhead dominates); SVD fallback for ill-conditioned levels.
    """
    n_rows, nc = jt.shape
    n_levels = eq_start.size
    rows, mm, res, g, lc, linv, w, t, y, proj = ws
    for j in range(nc):
        y[j] = 0.0
        for k in range(nc):
            proj[j, k] = 1.0 if j == k else 0.0
    first = True
    rank_total = 0
    inv_thr2 = 1.0 / (thr * thr)
    for li in range(n_levels):
        m = _level_rows(li, eq_start, eq_stop, set_row, set_level, active, rows)
        if m == 0:
            continue
        # residual rhs - J y and M = J N_{i-1}
        for i in range(m):
            r = rows[i]
            acc = rhs[r]
            for j in range(nc):
                acc -= jt[r, j] * y[j]
            res[i] = acc
            if first:
                for j in range(nc):
                    mm[i, j] = jt[r, j]
            else:  # N symmetric: (J N)[i, j] = sum_k J[i, k] N[j, k] (contiguous inner loop)
                for j in range(nc):
                    acc = 0.0
                    for k in range(nc):
                        acc += jt[r, k] * proj[j, k]
                    mm[i, j] = acc
        if m > 1:
            m = _merge_duplicate_rows(mm, res, t, m, nc)
        fast = False
        if m + rank_total <= nc:
            for i in range(m):  # G = M M^T
                for j in range(i + 1):
                    acc = 0.0
                    for k in range(nc):
                        acc += mm[i, k] * mm[j, k]
                    g[i, j] = acc
            ok = True  # Cholesky G = L L^T
            for i in range(m):
                for j in range(i + 1):
                    s = g[i, j]
                    for k in range(j):
                        s -= lc[i, k] * lc[j, k]
                    if i == j:
                        if s <= 0.0:
                            ok = False
                            break
                        lc[i, i] = np.sqrt(s)
                    else:
                        lc[i, j] = s / lc[j, j]
                if not ok:
                    break
            if ok:
                # L^-1; trace(G^-1) = ||L^-1||_F^2 >= ||G^-1||_2: the test proves every singular
                # value of M is >= thr (no damping needed, full row rank).
                tr = 0.0
                for i in range(m):
                    linv[i, i] = 1.0 / lc[i, i]
                    tr += linv[i, i] * linv[i, i]
                    for j in range(i):
                        s = 0.0
                        for k in range(j, i):
                            s -= lc[i, k] * linv[k, j]
                        linv[i, j] = s / lc[i, i]
                        tr += linv[i, j] * linv[i, j]
                fast = tr <= inv_thr2
        if fast:
            # W = L^-1 M (orthonormal rows spanning the row space of M); M^+ = W^T L^-1
            for i in range(m):
                acc = 0.0
                for j in range(nc):
                    w[i, j] = 0.0
                for k in range(i + 1):
                    lik = linv[i, k]
                    acc += lik * res[k]
                    for j in range(nc):
                        w[i, j] += lik * mm[k, j]
                t[i] = acc
                for j in range(nc):
                    y[j] += w[i, j] * acc
                for a in range(nc):  # N_i = N_{i-1} - W^T W (exact projector update)
                    wa = w[i, a]
                    for b in range(nc):
                        proj[a, b] -= wa * w[i, b]
            rank = m
        elif m == 1:
            # one row: M = s v^T with s = |M|, v = M / s (the SVD in closed form)
            s2 = 0.0
            for j in range(nc):
                s2 += mm[0, j] * mm[0, j]
            si = np.sqrt(s2)
            rank = 0
            if si > 0.0:
                if si >= thr:
                    inv = 1.0 / si
                else:
                    inv = si / (si * si + lam * lam * (1.0 - (si / thr) ** 2))
                c = inv * res[0] / si
                for j in range(nc):
                    y[j] += c * mm[0, j]
                if si > rtol:
                    rank = 1
                    for a in range(nc):
                        va = mm[0, a] / s2
                        for b in range(nc):
                            proj[a, b] -= va * mm[0, b]
        else:
            u, s, vt = np.linalg.svd(np.ascontiguousarray(mm[:m]), full_matrices=False)
            k = s.size
            coef = u.T @ res[:m]
            rank = 0
            for i in range(k):
                si = s[i]
                if si >= thr:
                    inv = 1.0 / si
                else:
                    inv = si / (si * si + lam * lam * (1.0 - (si / thr) ** 2))
                coef[i] *= inv
                if si > rtol:
                    rank += 1
            y += vt.T @ coef
            vr = np.ascontiguousarray(vt[:rank])
            proj -= vr.T @ vr
        first = False
        rank_total += rank
        if rank_total >= nc:
            break
    return y * w_isqrt


@njit(cache=True, nogil=True)
def select_mode_kernel(
    jt, rhs, eq_start, eq_stop, set_row, set_level, active, w_isqrt, thr, lam, rtol,
    jset, rate_u, side, cone_tol, held, release_upper, release_lower, held_checks, step,
    locked,
):  # pragma: no cover - compiled; covered through solver.select_mode
    """Active-set mode selection (in place on ``active``); returns (zeta_c, solves).

    Deactivation (paper, section 2, after Moe et al. 2016): an active task is dropped when the
    solution (6) of the mode without it is valid; a ``held`` task (active at the previous step)
    also needs an inward rate of at least its release rate (``release_upper`` /
    ``release_lower``; 0 is the paper's rule: an outward rate <= 0). ``held_checks`` >= 0: at
    most that many held tasks are tested for deactivation, taken in turn by ``step``; -1 tests
    them all. ``locked`` tasks (held ones still within their minimum dwell) are not tested for
    deactivation at all; activation is never delayed.
    """
    q = side.size
    ws = make_workspace(jt.shape[0], jt.shape[1])
    n_cand = 0
    for k in range(q):
        if side[k] != 0:
            n_cand += 1
    zc = solve_mode_ws(jt, rhs, eq_start, eq_stop, set_row, set_level, active, w_isqrt, thr, lam, rtol, ws)
    n_solves = 1
    if n_cand == 0:
        return zc, n_solves
    out = np.empty(q)
    # Phase 1: add the worst violator until the mode is valid (at most n_cand adds).
    while True:
        worst = -1
        worst_v = cone_tol
        for k in range(q):
            if side[k] != 0 and not active[k]:
                v = rate_u[k]
                for j in range(zc.size):
                    v += jset[k, j] * zc[j]
                v *= side[k]
                out[k] = v
                if v > worst_v:
                    worst_v = v
                    worst = k
        if worst < 0:
            break
        active[worst] = True
        zc = solve_mode_ws(jt, rhs, eq_start, eq_stop, set_row, set_level, active, w_isqrt, thr, lam, rtol, ws)
        n_solves += 1
    # Phase 2: drop an active task whose removal leaves a valid mode, until none can be.
    testable = np.ones(q, dtype=np.bool_)
    if held_checks >= 0:
        n_held = 0
        for k in range(q):
            if held[k] and active[k]:
                n_held += 1
        if n_held > held_checks:
            pos = 0
            first = (step * max(held_checks, 1)) % n_held
            for k in range(q):
                if held[k] and active[k]:
                    testable[k] = (pos - first) % n_held < held_checks
                    pos += 1
    for k in range(q):  # the minimum dwell
        if locked[k]:
            testable[k] = False
    dropped = True
    while dropped:
        dropped = False
        for k in range(q):
            if not active[k] or not testable[k]:
                continue
            active[k] = False
            zk = solve_mode_ws(jt, rhs, eq_start, eq_stop, set_row, set_level, active, w_isqrt, thr, lam, rtol, ws)
            n_solves += 1
            valid = True
            if held[k]:
                v = rate_u[k]
                for j in range(zk.size):
                    v += jset[k, j] * zk[j]
                release = release_upper[k] if side[k] > 0 else release_lower[k]
                if v * side[k] > -release:
                    valid = False
            for i in range(q):
                if not valid:
                    break
                if side[i] != 0 and not active[i]:
                    v = rate_u[i]
                    for j in range(zk.size):
                        v += jset[i, j] * zk[j]
                    if v * side[i] > cone_tol:
                        valid = False
                        break
            if valid:
                zc = zk
                dropped = True
                break
            active[k] = True
    return zc, n_solves


# Packed constants of a hierarchy (built by ``Hierarchy``), to keep the dispatch cheap:
#   static_i = [n_rows, n, nc, nu, q, n_levels, n_eq, eq_start(L), eq_stop(L), set_row(q),
#               set_level(q), eq_rows(n_eq), ctrl(nc), unc(nu)]
#   static_f = [thr, lam, rtol, cone_tol, zero_tol, has_max_velocity, lower_safety(q),
#               lower_activation(q), upper_activation(q), upper_safety(q), gain(q),
#               release_upper(q), release_lower(q), w_isqrt(nc), inv_max_velocity(nc)]
# and the per-step buffer
#   buf = [jt(n_rows * nc), rhs(n_rows), side(q), rate_u(q), set_jacobian_c(q * nc), zeta(n),
#          zeta_c(nc), velocity_scale(1), mode_switches(1)]


@njit(cache=True, nogil=True)
def _unpack(static_i, static_f, buf):  # pragma: no cover - compiled
    n_rows, n, nc, nu, q, nl, neq = (
        static_i[0], static_i[1], static_i[2], static_i[3], static_i[4], static_i[5], static_i[6]
    )
    o = 7
    eq_start = static_i[o:o + nl]
    o += nl
    eq_stop = static_i[o:o + nl]
    o += nl
    set_row = static_i[o:o + q]
    o += q
    set_level = static_i[o:o + q]
    o += q
    eq_rows = static_i[o:o + neq]
    o += neq
    ctrl = static_i[o:o + nc]
    o += nc
    unc = static_i[o:o + nu]
    f = 6
    ls = static_f[f:f + q]
    la = static_f[f + q:f + 2 * q]
    ua = static_f[f + 2 * q:f + 3 * q]
    us = static_f[f + 3 * q:f + 4 * q]
    gain = static_f[f + 4 * q:f + 5 * q]
    rel_up = static_f[f + 5 * q:f + 6 * q]
    rel_lo = static_f[f + 6 * q:f + 7 * q]
    w_isqrt = static_f[f + 7 * q:f + 7 * q + nc]
    inv_vmax = static_f[f + 7 * q + nc:f + 7 * q + 2 * nc]
    b = 0
    jt = buf[b:b + n_rows * nc].reshape((n_rows, nc))
    b += n_rows * nc
    rhs = buf[b:b + n_rows]
    b += n_rows
    side = buf[b:b + q]
    b += q
    rate_u = buf[b:b + q]
    b += q
    jsetc = buf[b:b + q * nc].reshape((q, nc))
    b += q * nc
    zeta = buf[b:b + n]
    b += n
    zc_out = buf[b:b + nc]
    b += nc
    scale = buf[b:b + 1]
    return (n_rows, n, nc, nu, q, eq_start, eq_stop, set_row, set_level, eq_rows, ctrl, unc,
            ls, la, ua, us, gain, rel_up, rel_lo, w_isqrt, inv_vmax,
            jt, rhs, side, rate_u, jsetc, zeta, zc_out, scale)


@njit(cache=True, nogil=True)
def prepare_fused(
    jac, efv, set_value, zu, gain_eq, forbidden, static_i, static_f, buf
):  # pragma: no cover - compiled; covered through solver.build_problem
    """Right-hand sides and weighted controlled rows of one step (eq. 3, 5, Fig. 1) into buf.

    Returns 0, or 1 a non-finite input, 2 a Jacobian entry off the task's value agents, 3 a
    right-hand side that overflows, 4 a non-finite zeta_u.
    """
    (n_rows, n, nc, nu, q, eq_start, eq_stop, set_row, set_level, eq_rows, ctrl, unc,
     ls, la, ua, us, gain, rel_up, rel_lo, w_isqrt, inv_vmax,
     jt, rhs, side, rate_u, jsetc, zeta, zc_out, scale) = _unpack(static_i, static_f, buf)
    zero_tol = static_f[4]
    n_eq0 = eq_rows.size
    e_eq = efv[:n_eq0]
    f_eq = efv[n_eq0:2 * n_eq0]
    v_eq = efv[2 * n_eq0:]
    for j in range(nu):
        if not np.isfinite(zu[j]):
            return 4
    status = 0
    for i in range(n_rows):
        for j in range(n):
            v = jac[i, j]
            if not np.isfinite(v):
                return 1
            if forbidden[i, j] and abs(v) > zero_tol:
                status = 2
    for i in range(e_eq.size):
        if not (np.isfinite(e_eq[i]) and np.isfinite(f_eq[i])):
            return 1
    for i in range(v_eq.size):
        if not np.isfinite(v_eq[i]):
            return 1
    for k in range(q):
        if not np.isfinite(set_value[k]):
            return 1
    if status != 0:
        return status
    for i in range(n_rows):
        rhs[i] = 0.0
    n_eq = eq_rows.size
    for a in range(n_eq):  # sigma_dot_d + A sigma_tilde (eq. 3), A block-diagonal
        acc = f_eq[a]
        for b in range(n_eq):
            g = gain_eq[a, b]
            if g != 0.0:
                acc += g * e_eq[b]
        if not np.isfinite(acc):
            return 3
        rhs[eq_rows[a]] = acc
    for k in range(q):  # candidate side and gain * (sigma_s - sigma) (Fig. 1)
        s = set_value[k]
        side[k] = 0.0
        if s >= ua[k]:
            side[k] = 1.0
            rhs[set_row[k]] = gain[k] * (us[k] - s)
        elif s <= la[k]:
            side[k] = -1.0
            rhs[set_row[k]] = gain[k] * (ls[k] - s)
    for i in range(n_rows):  # uncontrolled velocities to the right-hand side (eq. 5)
        acc = 0.0
        for j in range(nu):
            acc += jac[i, unc[j]] * zu[j]
        rhs[i] -= acc
        for j in range(nc):
            jt[i, j] = jac[i, ctrl[j]] * w_isqrt[j]
    for k in range(q):
        r = set_row[k]
        acc = 0.0
        for j in range(nu):
            acc += jac[r, unc[j]] * zu[j]
        rate_u[k] = acc
        for j in range(nc):
            jsetc[k, j] = jac[r, ctrl[j]]
    for j in range(nu):
        zeta[unc[j]] = zu[j]
    return 0


@njit(cache=True, nogil=True)
def select_fused(buf, active, held, static_i, static_f, held_checks, step, locked):  # pragma: no cover
    """Mode selection, velocity limit and zeta of one step, in buf; returns the number of
    hierarchy solves, or -1 if the solution is not finite. ``locked``: tasks not tested for
    deactivation (the minimum dwell, see select_mode_kernel)."""
    (n_rows, n, nc, nu, q, eq_start, eq_stop, set_row, set_level, eq_rows, ctrl, unc,
     ls, la, ua, us, gain, rel_up, rel_lo, w_isqrt, inv_vmax,
     jt, rhs, side, rate_u, jsetc, zeta, zc_out, scale) = _unpack(static_i, static_f, buf)
    side_i = np.empty(q, dtype=np.int8)
    for k in range(q):
        side_i[k] = np.int8(side[k])
    zc, n_solves = select_mode_kernel(
        jt, rhs, eq_start, eq_stop, set_row, set_level, active, w_isqrt,
        static_f[0], static_f[1], static_f[2], jsetc, rate_u, side_i, static_f[3], held,
        rel_up, rel_lo, held_checks, step, locked,
    )
    for j in range(nc):
        if not np.isfinite(zc[j]):
            return -1
    s = 1.0
    if static_f[5] > 0.0:
        ratio = 0.0
        for j in range(nc):
            r = abs(zc[j]) * inv_vmax[j]
            if r > ratio:
                ratio = r
        if ratio > 1.0:
            s = 1.0 / ratio
    scale[0] = s
    for j in range(nc):
        zc_out[j] = zc[j] * s
        zeta[ctrl[j]] = zc[j] * s
    return n_solves


@njit(cache=True, nogil=True)
def step_fused(
    jac, efv, set_value, zu, gain_eq, forbidden, static_i, static_f, buf, prev, active,
    held_checks, step, locked,
):  # pragma: no cover - compiled; covered through solver.Solver.step
    """One whole step: prepare, warm start from ``prev`` (candidates only), mode selection,
    velocity limit; ``active`` receives the mode and the last buffer slot the number of mode
    switches against ``prev``. ``locked``: tasks of ``prev`` within their minimum dwell, not
    tested for deactivation. Returns the hierarchy solves, or minus a status (1-4 of
    prepare_fused, 5 a non-finite solution)."""
    status = prepare_fused(jac, efv, set_value, zu, gain_eq, forbidden, static_i, static_f, buf)
    if status != 0:
        return -status
    q = static_i[4]
    n_rows, nc = static_i[0], static_i[2]
    side0 = n_rows * nc + n_rows
    for k in range(q):
        active[k] = prev[k] and buf[side0 + k] != 0.0
    held = active.copy()
    n_solves = select_fused(buf, active, held, static_i, static_f, held_checks, step, locked)
    if n_solves < 0:
        return -5
    switches = 0
    for k in range(q):
        if active[k] != prev[k]:
            switches += 1
    buf[buf.size - 1] = switches
    return n_solves
