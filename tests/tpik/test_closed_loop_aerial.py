"""Closed loop on the aerial dual-arm manipulator with the section 6.4 hierarchy (8 joint limits,
4 virtual walls, global pose of the left end effector, field of view, centre of mass,
manipulability), under-actuated: roll and pitch move by themselves (measured zeta_u) and the
solver compensates them (eq. 5). Kinematic integration at the 100 Hz loop rate."""

from __future__ import annotations

import numpy as np
import pytest

from companion.models import AerialConfiguration
from companion.models.hierarchies import aerial_case1
from companion.tpik import Agent, Hierarchy, MultiRobotSystem, Solver

DT_S = 0.01


def aerial_solver(config: AerialConfiguration, x0: np.ndarray) -> tuple[Solver, list]:
    tasks = aerial_case1(config, x0)
    agents = [Agent(n, s) for n, s in zip(config.agent_names, config.agent_sizes, strict=True)]
    system = MultiRobotSystem(agents, controlled=config.controlled_indices)
    hierarchy = Hierarchy(system, tasks, weights={"base": 4.0}, max_velocity=1.5)
    assert hierarchy.q == 12
    assert [len(lv) for lv in hierarchy.levels] == [8, 4, 1, 1, 1, 1]
    return Solver(hierarchy), tasks


@pytest.mark.parametrize("seed", range(3))
def test_aerial_pose_converges_and_set_tasks_hold(seed):
    rng = np.random.default_rng(seed)
    config = AerialConfiguration()
    x = config.nominal_state()
    x[6:] += rng.uniform(-0.3, 0.3, 8)  # a random arm configuration inside the limits
    x[5] = rng.uniform(-np.pi, np.pi)
    solver, tasks = aerial_solver(config, x)
    h = solver.hierarchy
    pose = next(t for t in tasks if t.name.startswith("global_pose"))
    slot = config.frame_slot("left_ee")
    goal_m = config.positions[slot] + rng.uniform(-0.15, 0.15, 3)
    quat = pose.evaluate(config).desired[3:7].copy()
    pose.set_reference(np.concatenate([goal_m, quat]))
    set_rows = h._set_row
    bounds = [t.bounds for t in h.set_tasks]
    lo = np.array([b.lower_safety for b in bounds])
    hi = np.array([b.upper_safety for b in bounds])
    overshoot = 0.0
    max_rate = 0.0
    amp = rng.uniform(0.02, 0.1, 2)
    for k in range(400):
        t = k * DT_S
        zu = amp * np.array([np.sin(2.0 * t), np.cos(1.3 * t)])
        config.update(x)
        sol = solver.step(config, zu)
        assert np.isfinite(sol.zeta).all()
        np.testing.assert_array_equal(sol.zeta[[3, 4]], zu)
        rates = sol.problem.jacobian[set_rows] @ sol.zeta
        max_rate = max(max_rate, float(np.abs(rates).max()))
        x = x + DT_S * sol.zeta
        config.update(x)
        values = np.array([t.evaluate(config).value[0] for t in h.set_tasks])
        overshoot = max(overshoot, float(np.max(lo - values)), float(np.max(values - hi)))
    # no set-based task left its safety set by more than one step of its fastest rate
    assert overshoot <= DT_S * max_rate + 1e-9, (overshoot, max_rate)
    # the reachable left end-effector goal is reached (base and arm share the motion)
    np.testing.assert_allclose(config.positions[slot], goal_m, atol=2e-3)
    # no chattering: a few switches in 4 s
    assert solver.mode_switches <= 2 * h.q, solver.mode_switches


def test_aerial_limit_settles_on_its_safety_threshold():
    """A goal that needs a joint past its limit: the limit task activates and holds the joint at
    its safety threshold while the rest of the system keeps tracking."""
    config = AerialConfiguration()
    x = config.nominal_state()
    solver, tasks = aerial_solver(config, x)
    h = solver.hierarchy
    name = "joint_limit_left_elbow_pitch"
    lim = next(t for t in h.set_tasks if t.name == name)
    idx = config.state_index("left_elbow_pitch")
    x[idx] = lim.bounds.upper_activation - 0.02  # just inside the band
    config.update(x)
    pose = next(t for t in tasks if t.name.startswith("global_pose"))
    # pull the left end effector so that the elbow is pushed to its upper side: a goal reached
    # by the elbow alone at +0.5 rad, with the base pinned by a heavy weight
    x_goal = x.copy()
    x_goal[idx] += 0.5
    config.update(x_goal)
    slot = config.frame_slot("left_ee")
    goal = np.concatenate([config.positions[slot], pose.evaluate(config).desired[3:7]])
    from companion.tpik.tasks._common import quaternion_wxyz

    goal[3:7] = quaternion_wxyz(config.rotations[slot])
    config.update(x)
    pose.set_reference(goal)
    agents = [Agent(n, s) for n, s in zip(config.agent_names, config.agent_sizes, strict=True)]
    system = MultiRobotSystem(agents, controlled=config.controlled_indices)
    solver = Solver(Hierarchy(system, tasks, weights={"base": 1e4}))
    active_steps = 0
    max_rate = 0.0
    worst = -np.inf
    for _ in range(300):
        config.update(x)
        sol = solver.step(config, np.zeros(2))
        active_steps += name in sol.active
        max_rate = max(max_rate, abs(float(sol.zeta[idx])))
        x = x + DT_S * sol.zeta
        worst = max(worst, float(x[idx]))
    config.update(x)
    assert active_steps > 100
    np.testing.assert_allclose(x[idx], lim.bounds.upper_safety, atol=1e-3)
    assert worst <= lim.bounds.upper_safety + DT_S * max_rate
