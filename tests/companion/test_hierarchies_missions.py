"""The paper's hierarchies in code (companion.models.hierarchies) and in data (missions/*.yaml)
state the same task hierarchies (sections 6.4, 6.5, 7.1, 7.2): the same tasks, of the same types,
in the same order and levels, with the same gains, thresholds, frames and wall planes.

The mission side is what the stack flies: the tasks that ``companion.control.ik.MissionIk``
builds from the loaded mission. The two name some tasks differently (the mission names are the
log's); :data:`MISSION_NAMES` is the correspondence, and every task must be in it, both ways.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.control.ik import MissionIk
from companion.missions.loader import load_mission
from companion.models import hierarchies as H
from companion.tpik import Task
from companion.tpik import tasks as T

MISSIONS = Path(__file__).resolve().parents[2] / "missions"

_AERIAL_JOINTS = [f"{s}_{j}" for s in ("left", "right") for j in H.AERIAL_ARM_JOINTS]
_MOVO_JOINTS = [f"{s}_joint_{i}" for s in ("left", "right") for i in (2, 4, 6)]
_AERIAL_WALLS = ["wall_between_arms_left", "wall_between_arms_right", "wall_vehicle_left",
                 "wall_vehicle_right"]
_MOVO_WALLS = [f"wall_{s}_{a}_{e}" for s in ("left", "right") for a in "xyz" for e in ("min", "max")]


def _same(*names: str) -> dict[str, str]:
    return {n: n for n in names}


#: hierarchy task name -> mission task name, per case (hierarchy function, mission file)
MISSION_NAMES: dict[str, dict[str, str]] = {
    "aerial_case1": {
        **{f"joint_limit_{j}": f"{j}_limit" for j in _AERIAL_JOINTS},
        **_same(*_AERIAL_WALLS, "center_of_mass", "manipulability"),
        "global_pose_left_ee": "left_ee_global_pose",
        "field_of_view": "right_camera_fov",
    },
    "aerial_case2": {
        **{f"joint_limit_{j}": f"{j}_limit" for j in _AERIAL_JOINTS},
        **_same(*_AERIAL_WALLS, "center_of_mass", "manipulability"),
        "global_pose_left_ee": "left_ee_global_pose",
        "position_right_ee": "right_ee_position",
    },
    "movo_case1": {
        **{f"joint_limit_{j}": f"{j}_limit" for j in _MOVO_JOINTS},
        **_same(*_MOVO_WALLS, "relative_pose"),
        "global_pose_left_ee": "global_pose",
    },
    "movo_case2": {
        **{f"joint_limit_{j}": f"{j}_limit" for j in _MOVO_JOINTS},
        **_same(*_MOVO_WALLS, "relative_pose"),
        "global_pose_left_ee": "global_pose",
        "base_configuration": "base_optimization",
    },
}

#: the mission files round the joint thresholds to 1e-4 rad (their comments give the degrees)
THRESHOLD_TOL = 1e-4


@pytest.fixture(scope="module", params=sorted(MISSION_NAMES))
def case(request: pytest.FixtureRequest) -> tuple[str, list[Task], MissionIk]:
    name = request.param
    ik = MissionIk(load_mission(MISSIONS / f"{name}.yaml"))
    # the same robot class, a configuration of its own (tasks are bound to one configuration)
    tasks = getattr(H, name)(type(ik.config)())
    return name, tasks, ik


def test_same_tasks_same_types_same_order(case: tuple[str, list[Task], MissionIk]) -> None:
    name, code, ik = case
    names = MISSION_NAMES[name]
    assert sorted(t.name for t in code) == sorted(names), "the correspondence lists every task"
    assert sorted(names.values()) == sorted(t.name for t in ik.mission.tasks)
    assert [names[t.name] for t in code] == [t.name for t in ik.mission.tasks], "the same order"
    for t in code:
        flown = ik.tasks[names[t.name]]
        assert type(flown) is type(t), t.name
        assert flown.role == t.role and flown.cooperation == t.cooperation, t.name
        assert flown.value_agents == t.value_agents and flown.target_agents == t.target_agents


def test_same_levels_and_gains(case: tuple[str, list[Task], MissionIk]) -> None:
    name, code, ik = case
    names = MISSION_NAMES[name]
    for t in code:
        spec = ik.specs[names[t.name]]
        assert spec.priority == t.priority, t.name  # the paper's level, stated by both
        np.testing.assert_allclose(ik.tasks[names[t.name]].gain, t.gain, rtol=0, atol=1e-12)
    level = {t.name: t.priority for t in code}
    order = sorted(code, key=lambda t: level[t.name])
    flown_order = [ik.hierarchy.task_names.index(names[t.name]) for t in order]
    assert flown_order == sorted(flown_order), "the flown hierarchy stacks the levels alike"


def test_same_thresholds_frames_and_planes(case: tuple[str, list[Task], MissionIk]) -> None:
    name, code, ik = case
    names = MISSION_NAMES[name]
    for t in code:
        flown = ik.tasks[names[t.name]]
        if t.is_set_based:
            mine, theirs = t.bounds, flown.bounds
            for f in ("lower_safety", "lower_activation", "upper_activation", "upper_safety"):
                a, b = getattr(mine, f), getattr(theirs, f)
                assert a == b or abs(a - b) <= THRESHOLD_TOL, (t.name, f, a, b)
        if isinstance(t, T.JointLimitTask):
            assert flown.joint == t.joint
        if isinstance(t, (T.VirtualWallTask, T.GlobalPoseTask, T.PositionTask)):
            assert flown.frame == t.frame, t.name
        if isinstance(t, T.VirtualWallTask):
            np.testing.assert_allclose(flown.points, t.points, atol=1e-12)
            np.testing.assert_allclose(flown.normal, t.normal, atol=1e-12)
        if isinstance(t, T.PositionTask):
            assert flown.expressed_in == t.expressed_in
        if isinstance(t, T.BaseConfigurationTask):
            np.testing.assert_array_equal(flown.position_selection, t.position_selection)
            np.testing.assert_array_equal(flown.orientation_selection, t.orientation_selection)
            np.testing.assert_allclose(flown._eval.desired, t._eval.desired, atol=1e-12)
