"""Mathematics of the set-based TPIK solver on small synthetic (linear) tasks.

Strict priority, under-actuation (eq. 4-5), weighted pseudo-inverse (eq. 33-34), singularities,
equality with a lexicographic least-squares cascade, the active-set mode selection against the
exhaustive search, and the error messages for bad input.
"""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest
import qpsolvers

from companion.tpik import (
    Agent,
    Cooperation,
    Hierarchy,
    MultiRobotSystem,
    Role,
    SetBounds,
    Solver,
    SystemConfigError,
    TaskError,
    TaskEval,
    build_problem,
    solve_mode,
    tangent_cone_ok,
)
from companion.tpik._synthetic import LinearSetTask, LinearTask, random_unit_rows
from companion.tpik.solver import select_mode
from companion.tpik.task import EqualityTask

BOUNDS = SetBounds(lower_safety=-1.0, lower_activation=-0.8, upper_activation=0.8, upper_safety=1.0)


def two_agent_system(controlled=None) -> MultiRobotSystem:
    return MultiRobotSystem([Agent("base", 6), Agent("arm", 4)], controlled=controlled)


def random_levels(rng, n, dims, agents=("base", "arm"), gains=None):
    """Equality tasks with random rows, one per level (explicit order), random targets."""
    tasks = []
    for i, m in enumerate(dims):
        tasks.append(
            LinearTask(
                f"t{i}",
                rng.standard_normal((m, n)),
                desired=rng.standard_normal(m),
                desired_rate=rng.standard_normal(m),
                value_agents=agents,
                gain=1.0 if gains is None else gains[i],
            )
        )
    return tasks


def solve_equality(system, tasks, x, zeta_u=None, **kw):
    h = Hierarchy(system, tasks, levels=[t.name for t in tasks], **kw)
    p = build_problem(h, x, zeta_u)
    zc = solve_mode(p, np.zeros(h.q, dtype=bool))
    z = np.empty(system.n)
    z[system.controlled_idx] = zc
    z[system.uncontrolled_idx] = p.zeta_u
    return z


def commanded(task, x):
    ev = task.evaluate(x)
    return ev.feedforward + task.gain @ ev.error


# ---------------------------------------------------------------------------------------------
# Strict priority
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(8))
def test_lower_tasks_never_change_higher_task_rates(seed):
    rng = np.random.default_rng(seed)
    controlled = [0, 1, 2, 5, 6, 7, 8, 9]  # roll, pitch uncontrolled (eq. 4)
    system = two_agent_system(controlled)
    n = system.n
    x = rng.standard_normal(n)
    zu = rng.standard_normal(2)
    weights = rng.uniform(0.2, 5.0, n)
    # 2 + 3 + 2 rows on 8 controlled columns: the last levels conflict with the first ones.
    high = random_levels(rng, n, [2, 3, 2])
    z_ref = solve_equality(system, high, x, zu, weights=weights)
    for trial in range(4):
        lower = random_levels(rng, n, [int(rng.integers(1, 6)) for _ in range(trial + 1)])
        for i, t in enumerate(lower):
            t.name = f"low{i}"
        # a lower task that repeats a higher one with a conflicting target
        clone = LinearTask(
            "clone", high[0].matrix, desired=high[0].desired + 3.0, value_agents=("base", "arm")
        )
        z = solve_equality(system, high + lower + [clone], x, zu, weights=weights)
        for t in high:
            np.testing.assert_allclose(t.matrix @ z, t.matrix @ z_ref, rtol=1e-10, atol=1e-10)


def test_lower_tasks_do_not_leak_through_a_singular_higher_level():
    """The pitfall of damped projectors: a rank-deficient higher level must still block."""
    rng = np.random.default_rng(3)
    system = MultiRobotSystem([Agent("a", 6)])
    row = rng.standard_normal(6)
    eps = 1e-4  # nearly parallel rows: a singular value of order eps, inside the damping band
    near = np.vstack([row, row + eps * rng.standard_normal(6)])
    high = LinearTask("high", near, desired=[0.3, 0.31], value_agents=["a"])
    x = np.zeros(6)
    z_ref = solve_equality(system, [high], x)
    low = LinearTask("low", rng.standard_normal((4, 6)), desired=5 * rng.standard_normal(4), value_agents=["a"])
    z = solve_equality(system, [high, low], x)
    np.testing.assert_allclose(near @ z, near @ z_ref, rtol=0, atol=1e-10)


# ---------------------------------------------------------------------------------------------
# Under-actuation (eq. 4-5)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_underactuated_solution_tracks_commanded_rates_when_feasible(seed):
    rng = np.random.default_rng(100 + seed)
    controlled = np.ones(10, dtype=bool)
    controlled[[3, 4]] = False
    system = two_agent_system(controlled)
    x = rng.standard_normal(10)
    zu = 2.0 * rng.standard_normal(2)
    tasks = random_levels(rng, 10, [3, 2, 2], gains=[2.0, np.diag([1.0, 3.0]), 0.5])  # 7 <= 8
    z = solve_equality(system, tasks, x, zu, weights=rng.uniform(0.5, 2.0, 10))
    np.testing.assert_array_equal(z[[3, 4]], zu)
    jc_idx, ju_idx = system.controlled_idx, system.uncontrolled_idx
    for t in tasks:
        j = t.matrix
        np.testing.assert_allclose(
            j[:, jc_idx] @ z[jc_idx] + j[:, ju_idx] @ z[ju_idx], commanded(t, x), atol=1e-10
        )


def test_uncontrolled_motion_is_compensated_not_ignored():
    rng = np.random.default_rng(7)
    system = two_agent_system([0, 1, 2, 5, 6, 7, 8, 9])
    x = rng.standard_normal(10)
    task = LinearTask("t", rng.standard_normal((3, 10)), desired=np.zeros(3), value_agents=("base", "arm"))
    z0 = solve_equality(system, [task], x, np.zeros(2))
    z1 = solve_equality(system, [task], x, np.array([0.5, -0.2]))
    # the controlled part changes by exactly -J_c^+ J_u zeta_u (eq. 5)
    jc = task.matrix[:, system.controlled_idx]
    ju = task.matrix[:, system.uncontrolled_idx]
    np.testing.assert_allclose(
        z1[system.controlled_idx] - z0[system.controlled_idx],
        -np.linalg.pinv(jc) @ ju @ np.array([0.5, -0.2]),
        atol=1e-12,
    )


def test_zeta_u_is_checked():
    system = two_agent_system([0, 1, 2, 5, 6, 7, 8, 9])
    task = LinearTask("t", np.ones((1, 10)), desired=[0.0], value_agents=("base", "arm"))
    h = Hierarchy(system, [task])
    with pytest.raises(TaskError, match=re.escape("solver: field 'zeta_u' has 3 entries, expected 2")):
        build_problem(h, np.zeros(10), np.zeros(3))
    with pytest.raises(TaskError, match=re.escape("solver: field 'zeta_u' is not finite: [nan, 0.0]")):
        build_problem(h, np.zeros(10), np.array([np.nan, 0.0]))


# ---------------------------------------------------------------------------------------------
# Weighted pseudo-inverse (eq. 33-34)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_weighted_pseudo_inverse_identities(seed):
    rng = np.random.default_rng(200 + seed)
    system = two_agent_system()
    n = system.n
    w = rng.uniform(0.1, 10.0, n)
    winv = np.diag(1.0 / w)
    j = rng.standard_normal((4, n))
    r = rng.standard_normal(4)
    task = LinearTask("t", j, desired=r, value_agents=("base", "arm"))
    z = solve_equality(system, [task], np.zeros(n), weights=w)
    jw = winv @ j.T @ np.linalg.inv(j @ winv @ j.T)  # eq. 33
    np.testing.assert_allclose(z, jw @ r, atol=1e-12)
    np.testing.assert_allclose(j @ jw, np.eye(4), atol=1e-12)
    nw = np.eye(n) - jw @ j
    np.testing.assert_allclose(j @ nw, np.zeros((4, n)), atol=1e-12)
    # weighted minimum norm: every other exact solution has a larger zeta^T W zeta
    for _ in range(20):
        other = z + nw @ rng.standard_normal(n)
        np.testing.assert_allclose(j @ other, r, atol=1e-10)
        assert other @ (w * other) >= z @ (w * z) - 1e-12
    # weights by agent (eq. 34 blocks) equal the same diagonal
    wmap = {"base": w[:6], "arm": w[6:]}
    np.testing.assert_allclose(solve_equality(system, [task], np.zeros(n), weights=wmap), z, atol=1e-14)


def test_heavy_base_weight_moves_the_arm_instead():
    system = two_agent_system()
    j = np.hstack([np.eye(3), np.zeros((3, 3)), np.eye(3), np.zeros((3, 1))])  # base xyz + 3 arm joints
    task = LinearTask("reach", j, desired=[0.1, 0.2, 0.3], value_agents=("base", "arm"))
    z1 = solve_equality(system, [task], np.zeros(10))
    z100 = solve_equality(system, [task], np.zeros(10), weights={"base": 100.0})
    np.testing.assert_allclose(z1[:3], z1[6:9], atol=1e-12)  # equal split
    np.testing.assert_allclose(z100[6:9] / z100[:3], 100.0, rtol=1e-10)  # W^-1 ratio


def test_weights_must_be_positive_definite_diagonal():
    system = two_agent_system()
    task = LinearTask("t", np.ones((1, 10)), desired=[0.0], value_agents=("base", "arm"))
    w = np.ones(10)
    w[3] = 0.0
    with pytest.raises(TaskError, match=re.escape("hierarchy: field 'weights' must be finite and > 0")):
        Hierarchy(system, [task], weights=w)
    with pytest.raises(TaskError, match=re.escape("hierarchy: field 'weights' names unknown agent 'leg'; valid agents: ['base', 'arm']")):
        Hierarchy(system, [task], weights={"leg": 2.0})


# ---------------------------------------------------------------------------------------------
# Singularities
# ---------------------------------------------------------------------------------------------


def test_bounded_velocity_at_and_near_singular_configurations():
    rng = np.random.default_rng(11)
    system = MultiRobotSystem([Agent("a", 5)])
    row = rng.standard_normal(5)
    row /= np.linalg.norm(row)
    perp = rng.standard_normal(5)
    perp -= (perp @ row) * row
    perp /= np.linalg.norm(perp)
    norms = []
    for eps in [1e-1, 1e-2, 1e-3, 1e-5, 1e-8, 1e-12, 0.0]:
        j = np.vstack([row, row + eps * perp])  # smallest singular value ~ eps / sqrt(2)
        task = LinearTask("two_rows", j, desired=[0.0, 1.0], value_agents=["a"])  # inconsistent at eps=0
        z = solve_equality(system, [task], np.zeros(5))
        assert np.isfinite(z).all()
        norms.append(np.linalg.norm(z))
    # undamped it would grow like 1/eps; damped it stays below 1/(2 lambda) * |rhs| * sqrt(2)
    lam = Hierarchy(system, [task]).damping
    assert max(norms) <= np.sqrt(2.0) / (2.0 * lam) * np.sqrt(2.0)
    np.testing.assert_allclose(norms[-1], norms[-2], rtol=1e-6)  # continuous through the singularity


def test_rank_deficient_level_with_a_wall_inside_the_pose_rows():
    """A set-based row in the span of the equality rows of the same level stays bounded."""
    rng = np.random.default_rng(12)
    system = MultiRobotSystem([Agent("a", 8)])
    pose = random_unit_rows(rng, 6, 8)
    wall_row = pose[:2].sum(axis=0) * 0.5
    wall = LinearSetTask("wall", wall_row, bounds=BOUNDS, value_agents=["a"], offset=1.5, priority=1)
    pose_task = LinearTask("pose", pose, desired=rng.standard_normal(6), value_agents=["a"], priority=1)
    h = Hierarchy(system, [wall, pose_task])
    p = build_problem(h, np.zeros(8))
    z = solve_mode(p, np.array([True]))
    assert np.isfinite(z).all()
    assert np.linalg.norm(z) < 50.0


# ---------------------------------------------------------------------------------------------
# Equality with a lexicographic least-squares cascade (one problem per level)
# ---------------------------------------------------------------------------------------------


def lexicographic_cascade(levels, rhs, n, weights=None):
    """min ||J_i z - r_i|| for i = 1..h, each among the minimizers of the levels above, then
    min ||z||: equality-constrained least squares solved via the KKT system and, for the last
    (strictly convex) problem, a QP with daqp."""
    a_eq = np.zeros((0, n))
    b_eq = np.zeros(0)
    for j, r in zip(levels, rhs, strict=True):
        k = a_eq.shape[0]
        kkt = np.block([[j.T @ j, a_eq.T], [a_eq, np.zeros((k, k))]])
        sol = np.linalg.lstsq(kkt, np.concatenate([j.T @ r, b_eq]), rcond=None)[0]
        a_eq = np.vstack([a_eq, j])
        b_eq = np.concatenate([b_eq, j @ sol[:n]])
    # drop dependent constraint rows before handing the last problem to the QP solver
    u, s, vt = np.linalg.svd(a_eq, full_matrices=False)
    keep = s > 1e-9 * s[0]
    a_red = np.diag(s[keep]) @ vt[keep]
    b_red = u[:, keep].T @ b_eq
    p_mat = np.eye(n) if weights is None else np.diag(weights)  # min z^T W z (eq. 33-34)
    z = qpsolvers.solve_qp(p_mat, np.zeros(n), A=a_red, b=b_red, solver="daqp")
    assert z is not None
    return z


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("compatible", [True, False])
def test_recursion_equals_lexicographic_cascade(seed, compatible):
    rng = np.random.default_rng(300 + seed)
    system = MultiRobotSystem([Agent("base", 4), Agent("arm", 5)])
    dims = [2, 3, 2] if compatible else [3, 3, 4]  # 7 <= 9 or 10 > 9 rows
    tasks = random_levels(rng, 9, dims)
    x = rng.standard_normal(9)
    z = solve_equality(system, tasks, x, damping=1e-3, damping_threshold=1e-3)
    ref = lexicographic_cascade([t.matrix for t in tasks], [commanded(t, x) for t in tasks], 9)
    np.testing.assert_allclose(z, ref, atol=1e-8)
    if compatible:
        for t in tasks:
            np.testing.assert_allclose(t.matrix @ z, commanded(t, x), atol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_weighted_underactuated_recursion_equals_the_cascade(seed):
    """Weights (eq. 33-34) and under-actuation (eq. 5) through the whole recursion: the same as
    the cascade on the controlled columns with J_u zeta_u moved to the right-hand side and the
    weighted minimum norm at the end."""
    rng = np.random.default_rng(350 + seed)
    controlled = [0, 1, 2, 5, 6, 7, 8, 9]
    system = two_agent_system(controlled)
    tasks = random_levels(rng, 10, [2, 3, 4])  # 9 rows > 8 controlled columns: conflicts
    x = rng.standard_normal(10)
    zu = rng.standard_normal(2)
    w = rng.uniform(0.3, 5.0, 10)
    z = solve_equality(system, tasks, x, zu, weights=w, damping=1e-3, damping_threshold=1e-3)
    unc = system.uncontrolled_idx
    levels = [t.matrix[:, controlled] for t in tasks]
    rhs = [commanded(t, x) - t.matrix[:, unc] @ zu for t in tasks]
    ref = lexicographic_cascade(levels, rhs, 8, weights=w[controlled])
    np.testing.assert_allclose(z[controlled], ref, atol=1e-8)
    np.testing.assert_array_equal(z[unc], zu)


def test_nsb_form_would_fail_where_the_recursion_succeeds():
    """The old null-space-based form (J1+ x1 + N1 J2+ x2) does not reach the lexicographic
    optimum on compatible tasks; the recursion does (shared/TPIK-NOTES.md)."""
    rng = np.random.default_rng(5)
    system = MultiRobotSystem([Agent("a", 6)])
    tasks = random_levels(rng, 6, [3, 3], agents=["a"])
    x = np.zeros(6)
    z = solve_equality(system, tasks, x)
    j1, j2 = tasks[0].matrix, tasks[1].matrix
    r1, r2 = commanded(tasks[0], x), commanded(tasks[1], x)
    nsb = np.linalg.pinv(j1) @ r1 + (np.eye(6) - np.linalg.pinv(j1) @ j1) @ np.linalg.pinv(j2) @ r2
    np.testing.assert_allclose(j2 @ z, r2, atol=1e-10)
    assert np.linalg.norm(j2 @ nsb - r2) > 1e-3


# ---------------------------------------------------------------------------------------------
# Set-based tasks: mode selection
# ---------------------------------------------------------------------------------------------


def random_set_instance(rng, family, q, n=8, at_safety=False):
    system = MultiRobotSystem([Agent("a", n)])
    tasks = []
    joints = rng.permutation(n)
    for i in range(q):
        row = np.eye(n)[joints[i]] if family == "box" else random_unit_rows(rng, 1, n)[0]
        tasks.append(LinearSetTask(f"s{i}", row, bounds=BOUNDS, gain=float(rng.uniform(0.5, 3)), value_agents=["a"]))
    tasks.append(
        LinearTask("eq", random_unit_rows(rng, 3, n), desired=3 * rng.standard_normal(3), value_agents=["a"])
    )
    x = rng.standard_normal(n)
    for t in tasks[:q]:
        mag = 1.0 if at_safety else rng.uniform(0.75, 1.05)  # some inside the band, some past it
        t.offset = float(rng.choice([-1.0, 1.0]) * mag - (t.row @ x)[0])
    h = Hierarchy(system, tasks)
    return h, build_problem(h, x)


def is_valid_mode(problem, active):
    zc = solve_mode(problem, active)
    cand = problem.set_side != 0
    ok = tangent_cone_ok(problem, zc)
    return bool(ok[cand & ~active].all()), zc


def exhaustive_modes(problem):
    """Moe / Di Lillo: modes by increasing number of active candidates; all valid modes of the
    smallest size (the first of them, in combination order, is the exhaustive answer)."""
    cand = np.flatnonzero(problem.set_side)
    for k in range(cand.size + 1):
        found = []
        for comb in itertools.combinations(cand, k):
            active = np.zeros(problem.hierarchy.q, dtype=bool)
            active[list(comb)] = True
            ok, zc = is_valid_mode(problem, active)
            if ok:
                found.append((active, zc))
        if found:
            return found
    raise AssertionError("the all-active mode is always valid")


@pytest.mark.parametrize("family", ["box", "generic"])
@pytest.mark.parametrize("at_safety", [False, True])
def test_active_set_matches_exhaustive_search(family, at_safety):
    """Seeded instances with q <= 6 set tasks (joint-limit-like unit rows, or random rows) past
    or near their thresholds, against the exhaustive search (modes by increasing size):

    * the active-set mode is always valid (every inactive candidate passes the tangent cone);
    * when it has the exhaustive search's size it is one of its minimal valid modes (the same
      mode and velocity when that mode is unique);
    * when it is larger, every minimal mode of the exhaustive search holds a task that does not
      violate the cone in the all-inactive solution (the exhaustive search may activate a task
      that would have moved inward; the active set only activates violators), and that is rare.
    """
    larger = 0
    for seed in range(100):
        rng = np.random.default_rng(1000 + seed)
        h, p = random_set_instance(rng, family, int(rng.integers(1, 7)), at_safety=at_safety)
        found = exhaustive_modes(p)
        active = np.zeros(h.q, dtype=bool)
        zc, n_solves = select_mode(p, active)
        assert is_valid_mode(p, active)[0], seed
        assert n_solves <= 2 + h.q * (h.q + 2), seed
        if active.sum() == found[0][0].sum():
            matches = [z for a, z in found if np.array_equal(a, active)]
            assert len(matches) == 1, seed
            np.testing.assert_allclose(zc, matches[0], atol=1e-10)
        else:
            larger += 1
            _, z0 = is_valid_mode(p, np.zeros(h.q, dtype=bool))
            violating0 = (p.set_side * (p.jacobian[h._set_row] @ z0) > h.cone_tol) & (p.set_side != 0)
            for a, _ in found:
                assert (a & ~violating0).any(), seed
    assert larger <= 6, larger


def test_warm_start_from_any_active_set_gives_a_valid_mode():
    rng = np.random.default_rng(77)
    for _ in range(40):
        h, p = random_set_instance(rng, "generic", 6)
        warm = rng.random(h.q) < 0.5
        solver = Solver(h)
        sol = solver.solve(p, warm=warm)
        assert is_valid_mode(p, sol.active_mask)[0]
        assert set(sol.active) <= set(sol.candidates)


def test_mode_selection_cost_follows_active_tasks_not_2_to_the_q():
    """q = 40 candidates on a box: never anything like 2^40 solves."""
    rng = np.random.default_rng(9)
    n = 48
    system = MultiRobotSystem([Agent("a", n)])
    tasks = [
        LinearSetTask(f"lim{i}", np.eye(n)[i], bounds=BOUNDS, offset=0.9, value_agents=["a"]) for i in range(40)
    ]
    tasks.append(LinearTask("eq", random_unit_rows(rng, 6, n), desired=rng.standard_normal(6), value_agents=["a"]))
    h = Hierarchy(system, tasks)
    sol = Solver(h).step(np.zeros(n))
    assert len(sol.candidates) == 40
    assert is_valid_mode(sol.problem, sol.active_mask)[0]
    assert sol.n_solves <= 2 + 2 * len(sol.active) + 40


def test_inside_activation_band_equals_plain_equality_tpik():
    rng = np.random.default_rng(21)
    system = two_agent_system([0, 1, 2, 5, 6, 7, 8, 9])
    x = np.zeros(10)
    eq = random_levels(rng, 10, [3, 2, 4])
    sets = [
        LinearSetTask(f"s{i}", r, bounds=BOUNDS, offset=float(rng.uniform(-0.7, 0.7)), value_agents=("base", "arm"))
        for i, r in enumerate(random_unit_rows(rng, 6, 10))
    ]
    zu = rng.standard_normal(2)
    plain = solve_equality(system, eq, x, zu)
    h = Hierarchy(system, sets + eq, levels=[[s.name for s in sets]] + [t.name for t in eq])
    sol = Solver(h).step(x, zu)
    assert sol.candidates == () and sol.active == ()
    assert sol.n_solves == 1
    np.testing.assert_allclose(sol.zeta, plain, rtol=0, atol=1e-13)


def test_active_task_is_tracked_to_its_safety_threshold():
    system = MultiRobotSystem([Agent("a", 3)])
    lim = LinearSetTask("lim", [1.0, 0.0, 0.0], bounds=BOUNDS, gain=2.0, value_agents=["a"])
    push = LinearTask("push", [[1.0, 1.0, 0.0]], desired=[10.0], value_agents=["a"])
    sol = Solver(Hierarchy(system, [lim, push])).step(np.array([0.9, 0.0, 0.0]))
    assert sol.active == ("lim",)
    r = sol.tasks["lim"]
    np.testing.assert_allclose(r.desired, [1.0])
    np.testing.assert_allclose(r.error, [0.1], atol=1e-15)
    np.testing.assert_allclose(r.rate, [2.0 * 0.1], atol=1e-12)  # gain * (sigma_s - sigma)
    # the same configuration pulled inward: the limit stays inactive (tangent cone)
    pull = LinearTask("push", [[1.0, 1.0, 0.0]], desired=[-10.0], value_agents=["a"])
    sol = Solver(Hierarchy(system, [lim, pull])).step(np.array([0.9, 0.0, 0.0]))
    assert sol.candidates == ("lim",) and sol.active == ()
    assert sol.tasks["lim"].rate[0] < 0


def test_velocity_limit_scales_uniformly():
    system = MultiRobotSystem([Agent("a", 3)])
    task = LinearTask("t", np.eye(3), desired=[3.0, -1.0, 0.5], value_agents=["a"])
    z_free = Solver(Hierarchy(system, [task])).step(np.zeros(3)).zeta
    sol = Solver(Hierarchy(system, [task], max_velocity=[1.0, 2.0, 2.0])).step(np.zeros(3))
    np.testing.assert_allclose(sol.velocity_scale, 1.0 / 3.0)
    np.testing.assert_allclose(sol.zeta, z_free / 3.0)


# ---------------------------------------------------------------------------------------------
# Hierarchy construction, Table 1, system
# ---------------------------------------------------------------------------------------------


def test_table1_levels_and_explicit_order():
    system = two_agent_system()
    j = np.zeros((1, 10))
    j[0, 7] = 1.0
    lim = LinearSetTask("limit", j[0], bounds=BOUNDS, value_agents=["arm"])  # safety, none: 3
    pose = LinearTask("pose", np.ones((2, 10)), desired=[0, 0], value_agents=("base", "arm"))  # op. tight: 4
    fov = LinearTask("fov", j, desired=[0], value_agents=["arm"], target_agents=["base"])  # op. loose: 5
    com = LinearTask("com", np.ones((1, 10)), desired=[0], value_agents=("base", "arm"), role=Role.OPTIMIZATION)
    assert fov.cooperation is Cooperation.LOOSE
    h = Hierarchy(system, [com, fov, pose, lim])
    assert [[t.name for t in lv] for lv in h.levels] == [["limit"], ["pose"], ["fov"], ["com"]]
    h2 = Hierarchy(system, [com, fov, pose, lim], levels=[["pose", "limit"], "com", "fov"])
    assert [[t.name for t in lv] for lv in h2.levels] == [["pose", "limit"], ["com"], ["fov"]]
    with pytest.raises(TaskError, match=re.escape("hierarchy: field 'levels' misses tasks ['fov']")):
        Hierarchy(system, [fov, pose], levels=["pose"])
    with pytest.raises(TaskError, match=re.escape("hierarchy: field 'levels' names unknown task 'x'; valid tasks: ['fov', 'pose']")):
        Hierarchy(system, [fov, pose], levels=["pose", "fov", "x"])


def test_system_layout_and_controlled_split():
    system = MultiRobotSystem(
        [Agent("base", 6), Agent("left_arm", 4), Agent("right_arm", 4)],
        controlled=[0, 1, 2, 5] + list(range(6, 14)),
    )
    assert system.n == 14 and system.n_controlled == 12
    np.testing.assert_array_equal(system.uncontrolled_idx, [3, 4])
    assert system.slice("left_arm") == slice(6, 10)
    mask = np.ones(14, dtype=bool)
    mask[[3, 4]] = False
    np.testing.assert_array_equal(MultiRobotSystem(system.agents, controlled=mask).controlled_idx, system.controlled_idx)
    z = system.stack({"right_arm": [1, 2, 3, 4]})
    np.testing.assert_array_equal(z[10:], [1, 2, 3, 4])
    assert not z[:10].any()
    with pytest.raises(SystemConfigError, match=re.escape("system: unknown agent 'leg'; valid agents: ['base', 'left_arm', 'right_arm']")):
        system.slice("leg")
    with pytest.raises(SystemConfigError, match=re.escape("system: field 'controlled' has indices outside [0, 14), got [0, 14]")):
        MultiRobotSystem(system.agents, controlled=[0, 14])
    with pytest.raises(SystemConfigError, match=re.escape("agent 'arm': field 'dof' must be a positive integer, got 0")):
        Agent("arm", 0)
    with pytest.raises(SystemConfigError, match=re.escape("system: field 'agents' has duplicate names ['a']")):
        MultiRobotSystem([Agent("a", 1), Agent("a", 2)])


# ---------------------------------------------------------------------------------------------
# Bad input: clear errors naming the task and the field
# ---------------------------------------------------------------------------------------------


class RawTask(EqualityTask):
    """Returns whatever it is given (for bad-input tests)."""

    def __init__(self, name, ev, dim=1, **kw):
        self.dim = dim
        self._ev = ev
        super().__init__(name, role=Role.OPERATIONAL, value_agents=kw.pop("value_agents", ["a"]), **kw)

    def evaluate(self, config):
        return self._ev


def raw_eval(value=(0.0,), jac=None, n=3):
    v = np.asarray(value, dtype=float)
    j = np.ones((v.size, n)) if jac is None else jac
    return TaskEval(value=v, jacobian=j, error=np.zeros(v.size), feedforward=np.zeros(v.size), desired=v)


def step_one(task, system=None):
    system = system or MultiRobotSystem([Agent("a", 3)])
    return Solver(Hierarchy(system, [task])).step(np.zeros(system.n))


@pytest.mark.parametrize(
    ("ev", "message"),
    [
        (raw_eval(value=[np.nan]), "task 'bad': field 'value' is not finite: [nan]"),
        (raw_eval(value=[np.inf]), "task 'bad': field 'value' is not finite: [inf]"),
        (raw_eval(jac=np.array([[0.0, np.inf, 0.0]])), "task 'bad': field 'jacobian' is not finite (first at [0, 1])"),
        (raw_eval(jac=np.ones((1, 4))), "task 'bad': field 'jacobian' has shape (1, 4), expected (1, 3)"),
        (raw_eval(jac=np.ones(3)), "task 'bad': field 'jacobian' has shape (3,), expected (1, 3)"),
        (
            TaskEval(np.zeros(2), np.ones((1, 3)), np.zeros(2), np.zeros(1), np.zeros(2)),
            "task 'bad': field 'error' has shape (2,), expected (1,)",
        ),
    ],
)
def test_bad_evaluations_are_named(ev, message):
    with pytest.raises(TaskError, match="^" + re.escape(message) + "$"):
        step_one(RawTask("bad", ev))


def test_nan_error_and_feedforward_are_named():
    ev = raw_eval()
    bad = TaskEval(ev.value, ev.jacobian, np.array([np.nan]), ev.feedforward, ev.desired)
    with pytest.raises(TaskError, match="^" + re.escape("task 'bad': field 'error' is not finite: [nan]") + "$"):
        step_one(RawTask("bad", bad))
    bad = TaskEval(ev.value, ev.jacobian, ev.error, np.array([-np.inf]), ev.desired)
    with pytest.raises(TaskError, match="^" + re.escape("task 'bad': field 'feedforward' is not finite: [-inf]") + "$"):
        step_one(RawTask("bad", bad))


def test_nan_set_based_value_is_named():
    system = MultiRobotSystem([Agent("a", 3)])
    lim = LinearSetTask("lim", [1.0, 0.0, 0.0], bounds=BOUNDS, value_agents=["a"])
    solver = Solver(Hierarchy(system, [lim]))
    with pytest.raises(TaskError, match="^" + re.escape("task 'lim': field 'value' is not finite: [nan]") + "$"):
        solver.step(np.array([np.nan, 0.0, 0.0]))


def test_overflowing_rates_raise_instead_of_returning_nan():
    system = MultiRobotSystem([Agent("a", 2)])
    task = LinearTask("huge", [[1.0, 0.0], [1e-300, 1.0]], desired=[1e308, 1e308], gain=1e10, value_agents=["a"])
    msg = "task 'huge': the commanded rate feedforward + gain @ error overflows: [inf, inf]"
    with pytest.raises(TaskError, match="^" + re.escape(msg) + "$"):
        Solver(Hierarchy(system, [task])).step(np.zeros(2))


def test_thresholds_in_the_wrong_order():
    msg = "task 'lim': thresholds out of order: lower_safety (-0.5) must be below lower_activation (-0.8)"
    with pytest.raises(TaskError, match="^" + re.escape(msg) + "$"):
        LinearSetTask("lim", [1.0], bounds=SetBounds(-0.5, -0.8, 0.8, 1.0), value_agents=["a"])
    msg = "task 'lim': thresholds out of order: upper_activation (1.2) must be below upper_safety (1.0)"
    with pytest.raises(TaskError, match="^" + re.escape(msg) + "$"):
        LinearSetTask("lim", [1.0], bounds=SetBounds(-1.0, -0.8, 1.2, 1.0), value_agents=["a"])


def test_gain_not_positive_definite():
    msg = "task 'pose': field 'gain' must be positive definite, got [[1.0, 0.0], [0.0, -1.0]]"
    with pytest.raises(TaskError, match="^" + re.escape(msg) + "$"):
        LinearTask("pose", np.eye(2), desired=[0, 0], gain=[[1.0, 0.0], [0.0, -1.0]], value_agents=["a"])
    with pytest.raises(TaskError, match=re.escape("task 'lim': field 'gain' must be positive definite, got [[0.0]]")):
        LinearSetTask("lim", [1.0], bounds=BOUNDS, gain=0.0, value_agents=["a"])


def test_unknown_agent():
    system = two_agent_system()
    task = LinearTask("pose", np.ones((1, 10)), desired=[0], value_agents=["base", "left_arm"])
    msg = "task 'pose': field 'value_agents' names unknown agent(s) ['left_arm']; valid agents: ['base', 'arm']"
    with pytest.raises(TaskError, match="^" + re.escape(msg) + "$"):
        Hierarchy(system, [task])
    task = LinearTask("fov", np.ones((1, 10)), desired=[0], value_agents=["arm"], target_agents=["camera"])
    msg = "task 'fov': field 'target_agents' names unknown agent(s) ['camera']; valid agents: ['base', 'arm']"
    with pytest.raises(TaskError, match="^" + re.escape(msg) + "$"):
        Hierarchy(system, [task])


def test_misdeclared_cooperation_is_caught():
    system = two_agent_system()
    j = np.zeros((1, 10))
    j[0, 8] = 1.0
    j[0, 0] = 0.25  # depends on the base too, but declares only the arm
    task = LinearTask("ee", j, desired=[0], value_agents=["arm"])
    msg = (
        "task 'ee': field 'jacobian' has non-zero columns (max |J| = 0.25) on agents outside "
        "value_agents ['arm']; declare every agent the value depends on"
    )
    with pytest.raises(TaskError, match="^" + re.escape(msg) + "$"):
        Solver(Hierarchy(system, [task])).step(np.zeros(10))


# ---------------------------------------------------------------------------------------------
# The compiled kernels equal the numpy reference
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_compiled_kernels_equal_the_numpy_reference(seed):
    from companion.tpik.reference import select_mode_numpy, solve_mode_numpy

    rng = np.random.default_rng(4000 + seed)
    for family in ("box", "generic"):
        for _ in range(30):
            h, p = random_set_instance(rng, family, int(rng.integers(0, 7)))
            active = rng.random(h.q) < 0.5
            np.testing.assert_allclose(solve_mode(p, active), solve_mode_numpy(p, active), atol=1e-11)
            a1 = np.zeros(h.q, dtype=bool)
            a2 = np.zeros(h.q, dtype=bool)
            z1, n1 = select_mode(p, a1)
            z2, n2 = select_mode_numpy(p, a2)
            np.testing.assert_array_equal(a1, a2)
            assert n1 == n2
            np.testing.assert_allclose(z1, z2, atol=1e-11)
            # with deactivation hysteresis on a random set of previously active tasks
            held = (rng.random(h.q) < 0.5) & (p.set_side != 0)
            a1, a2 = held.copy(), held.copy()
            z1, n1 = select_mode(p, a1, held)
            z2, n2 = select_mode_numpy(p, a2, held)
            np.testing.assert_array_equal(a1, a2)
            assert n1 == n2
            np.testing.assert_allclose(z1, z2, atol=1e-11)
            assert is_valid_mode(p, a1)[0]
            # and a minimum dwell: locked held tasks are never tested for deactivation
            locked = held & (rng.random(h.q) < 0.5)
            a1, a2 = held.copy(), held.copy()
            z1, n1 = select_mode(p, a1, held, locked)
            z2, n2 = select_mode_numpy(p, a2, held, locked)
            np.testing.assert_array_equal(a1, a2)
            assert n1 == n2
            np.testing.assert_allclose(z1, z2, atol=1e-11)
            assert a1[locked].all() and is_valid_mode(p, a1)[0]
    # singular and rank-deficient levels (the SVD path) and the fast path side by side
    system = MultiRobotSystem([Agent("a", 6)])
    row = rng.standard_normal(6)
    for eps in (0.5, 1e-3, 1e-9, 0.0):
        tasks = [
            LinearTask("near", np.vstack([row, row + eps * rng.standard_normal(6)]), desired=[0.2, -0.1], value_agents=["a"]),
            LinearTask("full", rng.standard_normal((3, 6)), desired=rng.standard_normal(3), value_agents=["a"]),
            LinearTask("tiny", eps * 0.1 * rng.standard_normal((1, 6)), desired=[0.3], value_agents=["a"]),
            LinearTask("over", rng.standard_normal((4, 6)), desired=rng.standard_normal(4), value_agents=["a"]),
        ]
        h = Hierarchy(system, tasks, levels=["near", "tiny", "full", "over"], weights=rng.uniform(0.5, 2, 6))
        p = build_problem(h, rng.standard_normal(6))
        none = np.zeros(0, dtype=bool)
        np.testing.assert_allclose(solve_mode(p, none), solve_mode_numpy(p, none), atol=1e-10)


def test_bad_solver_settings_are_named():
    system = MultiRobotSystem([Agent("a", 2)])
    task = LinearTask("t", np.eye(2), desired=[0, 0], value_agents=["a"])
    cases = [
        ({"release_checks": 0}, "hierarchy: field 'release_checks' must be a positive integer or None, got 0"),
        ({"release_dwell": 0}, "hierarchy: field 'release_dwell' must be a positive integer, got 0"),
        ({"release_fraction": -0.1}, "hierarchy: field 'release_fraction' must be a finite number >= 0, got -0.1"),
        ({"damping": -1.0}, "hierarchy: field 'damping' must be a finite number >= 0, got -1.0"),
        ({"damping_threshold": 1e-9}, "hierarchy: field 'damping_threshold' (1e-09) must exceed 'rank_tol' (1e-08)"),
        ({"max_velocity": [1.0, -1.0]}, "hierarchy: field 'max_velocity' must be finite and > 0 for each of the 2 controlled variables, got [1.0, -1.0]"),
        ({"weights": [1.0, np.inf]}, "hierarchy: field 'weights' must be finite and > 0 (W positive-definite diagonal, eq. 34), got [1.0, inf]"),
    ]
    for kwargs, msg in cases:
        with pytest.raises(TaskError, match="^" + re.escape(msg) + "$"):
            Hierarchy(system, [task], **kwargs)


def test_release_checks_trade_solves_for_a_later_release():
    """With every held task tested each step the mode is locally minimal at every step; with one
    test per step (default) a task may stay active a few steps longer, never shorter, and the
    output is a valid mode either way."""
    rng = np.random.default_rng(31)
    n = 8
    system = MultiRobotSystem([Agent("a", n)])
    lims = [LinearSetTask(f"l{i}", np.eye(n)[i], bounds=BOUNDS, gain=2.0, value_agents=["a"]) for i in range(6)]
    goal = LinearTask("goal", random_unit_rows(rng, 3, n), desired=[2.0, -1.5, 1.0], gain=3.0, value_agents=["a"])
    results = {}
    for checks in (None, 1):
        solver = Solver(Hierarchy(system, [*lims, goal], release_checks=checks))
        x = np.full(n, 0.85)
        solves = []
        for k in range(300):
            desired = np.array([2.0, -1.5, 1.0]) * np.cos(0.02 * k)  # the goal swings back and forth
            goal.desired = desired
            sol = solver.step(x)
            assert is_valid_mode(sol.problem, sol.active_mask)[0]
            solves.append(sol.n_solves)
            x = x + 0.01 * sol.zeta
        results[checks] = (np.mean(solves), solver.mode_switches)
    assert results[1][0] < results[None][0]
    assert results[1][1] <= results[None][1] + 2


def _release_step(fraction, dwell, inward_rate):
    """The step at which a limit activated at step 0 (pushed outward) is released once the goal
    turns to pull it inward at ``inward_rate`` (its free rate in the mode without it), or None."""
    system = MultiRobotSystem([Agent("a", 3)])
    lim = LinearSetTask("lim", [1.0, 0.0, 0.0], bounds=BOUNDS, gain=2.0, value_agents=["a"])
    goal = LinearTask("goal", [[1.0, 1.0, 0.0]], desired=[10.0], value_agents=["a"])
    solver = Solver(Hierarchy(system, [lim, goal], release_fraction=fraction, release_dwell=dwell))
    x = np.array([0.9, 0.0, 0.0])
    assert solver.step(x).active == ("lim",)
    # minimum-norm solution of [1 1 0] zeta = goal rate: the limit's free rate is half of it
    goal.desired = np.array([0.9 - 2.0 * inward_rate])
    for k in range(1, 20):
        if solver.step(x).active == ():
            assert solver.mode_switches == 2
            return k
    return None


def test_the_paper_release_rule_with_a_minimum_dwell():
    """Paper, section 2 (after Moe et al. 2016): a held task is released as soon as the solution
    (6) without it moves it toward the valid set, here after ``release_dwell`` consecutive
    active steps; release_fraction adds a margin of fraction * gain * band width on that rate."""
    assert _release_step(0.0, 5, 0.5) == 5  # active at steps 0-4, tested and released at 5
    assert _release_step(0.0, 1, 0.5) == 1  # no dwell: released at the first step it may be
    assert _release_step(0.01, 5, 0.5) == 5  # the default margin, 0.01 * 2 * 0.2 = 0.004
    # a free rate of -0.002: inward, released by the plain rule, held inside the 0.004 margin
    assert _release_step(0.0, 5, 0.002) == 5
    assert _release_step(0.01, 5, 0.002) is None
    assert _release_step(0.5, 1, 0.1) is None  # the former default: 0.5 * 2 * 0.2 = 0.2
    h = Hierarchy(MultiRobotSystem([Agent("a", 1)]), [LinearTask("t", [[1.0]], desired=[0], value_agents=["a"])])
    assert (h.release_fraction, h.release_dwell) == (0.01, 5)


def test_a_locked_task_that_leaves_the_candidates_is_released_at_once():
    """The dwell only delays the release test of a candidate; a task whose value is back inside
    its activation threshold is no longer a candidate and is inactive at that step."""
    system = MultiRobotSystem([Agent("a", 3)])
    lim = LinearSetTask("lim", [1.0, 0.0, 0.0], bounds=BOUNDS, gain=2.0, value_agents=["a"])
    goal = LinearTask("goal", [[1.0, 1.0, 0.0]], desired=[10.0], value_agents=["a"])
    solver = Solver(Hierarchy(system, [lim, goal], release_dwell=50))
    assert solver.step(np.array([0.9, 0.0, 0.0])).active == ("lim",)
    sol = solver.step(np.array([0.5, 0.0, 0.0]))
    assert sol.candidates == () and sol.active == ()
    # and the fused-free path (solve on a built problem) keeps the same dwell
    solver.reset()
    solver.step(np.array([0.9, 0.0, 0.0]))
    goal.desired = np.array([-10.0])
    assert solver.solve(build_problem(solver.hierarchy, np.array([0.9, 0.0, 0.0]))).active == ("lim",)
    assert solver.solve(build_problem(solver.hierarchy, np.array([0.9, 0.0, 0.0])), warm=np.ones(1, bool)).active == ()
