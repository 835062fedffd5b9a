"""The paper's hierarchies (sections 6.4, 6.5, 7.1, 7.2): task kinds, cooperation classes, Table 1
default priorities, paper levels, gains (Tables 4 and 5), thresholds, and that they evaluate."""

from __future__ import annotations

import numpy as np
import pytest

from companion.models import AerialConfiguration, MovoConfiguration
from companion.models.hierarchies import (
    aerial_case1,
    aerial_case2,
    movo_case1,
    movo_case2,
    task_by_name,
)
from companion.tpik.task import Cooperation, Role, SetBasedTask, table1_priority
from companion.tpik.tasks import (
    BaseConfigurationTask,
    CenterOfMassTask,
    FieldOfViewTask,
    GlobalPoseTask,
    JointLimitTask,
    ManipulabilityTask,
    PositionTask,
    RelativePoseTask,
    VirtualWallTask,
)

S, OP, OPT = Role.SAFETY, Role.OPERATIONAL, Role.OPTIMIZATION
T, L, N = Cooperation.TIGHT, Cooperation.LOOSE, Cooperation.NONE

# (class, count, role, cooperation, paper level, gain diagonal) per the paper's lists.
PAPER = {
    "6.4": [
        (JointLimitTask, 8, S, N, 1, [2.0]),
        (VirtualWallTask, 4, S, N, 2, [2.5]),
        (GlobalPoseTask, 1, OP, T, 3, [35.0] * 3 + [7.0] * 3),
        (FieldOfViewTask, 1, OP, L, 4, [0.6, 0.6]),
        (CenterOfMassTask, 1, OPT, T, 5, [1.0]),
        (ManipulabilityTask, 1, OPT, T, 6, [20.0]),
    ],
    "6.5": [
        (JointLimitTask, 8, S, N, 1, [2.0]),
        (VirtualWallTask, 4, S, N, 2, [2.5]),
        (GlobalPoseTask, 1, OP, T, 3, [35.0] * 3 + [7.0] * 3),
        (PositionTask, 1, OP, N, 4, [35.0] * 3),
        (CenterOfMassTask, 1, OPT, T, 5, [1.0]),
        (ManipulabilityTask, 1, OPT, T, 6, [20.0]),
    ],
    "7.1": [
        (JointLimitTask, 6, S, N, 1, [1.5]),
        (VirtualWallTask, 12, S, N, 2, [1.2]),
        (RelativePoseTask, 1, OP, T, 3, [3.0] * 3 + [4.0] * 3),
        (GlobalPoseTask, 1, OP, T, 4, [0.3] * 3 + [0.7] * 3),
    ],
    "7.2": [
        (JointLimitTask, 6, S, N, 1, [1.5]),
        (VirtualWallTask, 12, S, N, 2, [1.2]),
        (RelativePoseTask, 1, OP, T, 3, [3.0] * 3 + [4.0] * 3),
        (GlobalPoseTask, 1, OP, T, 4, [0.3] * 3 + [0.7] * 3),
        (BaseConfigurationTask, 1, OPT, L, 5, [0.8] * 3),
    ],
}
FACTORIES = {"6.4": aerial_case1, "6.5": aerial_case2, "7.1": movo_case1, "7.2": movo_case2}


def _config(case):
    return AerialConfiguration() if case.startswith("6") else MovoConfiguration()


@pytest.mark.parametrize("case", list(PAPER))
def test_hierarchy_matches_the_paper(case):
    config = _config(case)
    tasks = FACTORIES[case](config)
    expected = [row for row in PAPER[case] for _ in range(row[1])]
    assert [type(t) for t in tasks] == [row[0] for row in expected]
    for task, (_, _, role, coop, level, gain) in zip(tasks, expected, strict=True):
        assert task.role == role, task.name
        assert task.cooperation == coop, task.name
        assert task.priority == level, task.name
        np.testing.assert_allclose(np.diag(task.gain), gain, err_msg=task.name)
        assert task.is_set_based == (role == S)
    # Explicit levels agree with Table 1's order.
    defaults = [table1_priority(t.role, t.cooperation) for t in tasks]
    assert defaults == sorted(defaults)
    assert sum(t.is_set_based for t in tasks) == {"6.4": 12, "6.5": 12, "7.1": 18, "7.2": 18}[case]
    names = [t.name for t in tasks]
    assert len(set(names)) == len(names)


@pytest.mark.parametrize("case", list(PAPER))
def test_table1_defaults_without_paper_levels(case):
    config = _config(case)
    tasks = FACTORIES[case](config, paper_levels=False)
    for task in tasks:
        assert task.priority == table1_priority(task.role, task.cooperation)
    by_kind = {type(t).__name__: t.priority for t in tasks}
    table = {
        "JointLimitTask": 3,
        "VirtualWallTask": 3,
        "GlobalPoseTask": 4,
        "RelativePoseTask": 4,
        "FieldOfViewTask": 5,
        "PositionTask": 6,
        "CenterOfMassTask": 7,
        "ManipulabilityTask": 7,
        "BaseConfigurationTask": 8,
    }
    for kind, prio in by_kind.items():
        assert prio == table[kind], kind


@pytest.mark.parametrize("case", list(PAPER))
def test_hierarchy_starts_inside_all_sets_and_evaluates(case):
    """At the nominal/initial state every set-based task is inside its activation band, held
    references give zero errors, every evaluation is finite, and Jacobian columns outside a task's
    value_agents are zero (what the solver checks to catch a mis-declared cooperation)."""
    config = _config(case)
    tasks = FACTORIES[case](config)
    for task in tasks:
        ev = task.evaluate(config)
        for arr in (ev.value, ev.jacobian, ev.error, ev.feedforward, ev.desired):
            assert np.all(np.isfinite(arr)), task.name
        for agent, cols in config.agent_slices.items():
            if agent not in task.value_agents:
                np.testing.assert_array_equal(ev.jacobian[:, cols], 0.0, err_msg=task.name)
        if isinstance(task, SetBasedTask):
            b = task.bounds
            assert b.lower_activation < ev.value[0] < b.upper_activation, (task.name, ev.value)
        elif isinstance(task, (GlobalPoseTask, RelativePoseTask, PositionTask)):
            np.testing.assert_allclose(ev.error, 0.0, atol=1e-9, err_msg=task.name)


def test_aerial_thresholds_inside_table2():
    config = AerialConfiguration()
    tasks = aerial_case1(config)
    for task in tasks:
        if isinstance(task, JointLimitTask):
            lo, hi = config.state_lower[task.index], config.state_upper[task.index]
            b = task.bounds
            assert lo < b.lower_safety < b.lower_activation < b.upper_activation < b.upper_safety < hi
            np.testing.assert_allclose([b.lower_safety - lo, hi - b.upper_safety], np.radians(5.0))
    # The wall between the arms is the vehicle's x-z mid-plane: its value is |y_V| of the hand.
    config.update(config.nominal_state())
    wall = task_by_name(tasks, "wall_between_arms_left")
    y_v = config.frame_position_in_vehicle(config.frame_slot("left_ee"))[1]
    np.testing.assert_allclose(wall.evaluate(config).value[0], y_v, atol=1e-12)
    wall_r = task_by_name(tasks, "wall_between_arms_right")
    y_r = config.frame_position_in_vehicle(config.frame_slot("right_ee"))[1]
    np.testing.assert_allclose(wall_r.evaluate(config).value[0], -y_r, atol=1e-12)
    below = task_by_name(tasks, "wall_vehicle_left")
    z_v = config.frame_position_in_vehicle(config.frame_slot("left_ee"))[2]
    np.testing.assert_allclose(below.evaluate(config).value[0], -0.10 - z_v, atol=1e-12)


def test_movo_tray_relative_pose_and_base_target():
    config = MovoConfiguration()
    tasks = movo_case2(config)
    rel = task_by_name(tasks, "relative_pose")
    ev = rel.evaluate(config)
    # Right hand 0.40 m to the right of the left one (world -y), in the left arm base frame.
    _, r_lb = config.rigid_frame_in_vehicle("left_arm_base")
    np.testing.assert_allclose(ev.value[0:3], r_lb.T @ [0.0, -0.4, 0.0], atol=1e-6)
    np.testing.assert_allclose(abs(ev.value[3]), 1.0, atol=1e-4)  # same orientation
    base = task_by_name(tasks, "base_configuration")
    ev = base.evaluate(config)
    np.testing.assert_allclose(ev.desired, [-0.7, 0.0, 0.0])
    # Mid-point of the hands at (0.66, -0.05) with F_A facing +x: the platform is at -0.66, +0.05.
    np.testing.assert_allclose(ev.value, [-0.66, 0.05, 0.0], atol=1e-5)


def test_factories_with_the_solver():
    """The hierarchies build and solve with the project's solver (its checks enabled)."""
    from companion.tpik import Hierarchy, Solver

    for case, factory in FACTORIES.items():
        config = _config(case)
        tasks = factory(config)
        hierarchy = Hierarchy(config.make_system(), tasks)
        solution = Solver(hierarchy).step(config, np.zeros(config.uncontrolled_indices.size))
        zeta = np.asarray(solution.zeta)
        assert zeta.shape == (config.n,)
        assert np.all(np.isfinite(zeta)), case
