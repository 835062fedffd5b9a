"""YAML missions: the schema, the validating loader and the reference trajectories.

Public API (what the control loop uses)::

    from companion.missions import load_mission, MissionError, build_reference
    mission = load_mission("missions/takeoff_arms_land.yaml")   # MissionError lists every issue
    for task in mission.hierarchy():                             # sorted by priority (Table 1)
        ref = build_reference(mission, task)                     # Trajectory or None ("initial")
        sample = ref.evaluate(t_s) if ref else None              # position, velocity, orientation...

One concept per module: :mod:`~companion.missions.schema` (the file format),
:mod:`~companion.missions.yaml_lines` (YAML with line numbers), :mod:`~companion.missions.translate`
(pydantic errors as issues), :mod:`~companion.missions.semantics` (checks against the robot model of
:mod:`~companion.missions.platforms`), :mod:`~companion.missions.loader` (the three steps),
:mod:`~companion.missions.references` and :mod:`~companion.missions.trajectories` (the references),
:mod:`~companion.missions.summary` and :mod:`~companion.missions.issues` (what is reported).

The names are loaded on first use (PEP 562), so importing ``companion.missions.cli`` for the
command line does not import pydantic and the IK package.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Mission": "companion.missions.schema",
    "task_role": "companion.missions.schema",
    "task_cooperation": "companion.missions.schema",
    "task_priority": "companion.missions.schema",
    "MissionError": "companion.missions.issues",
    "MissionIssue": "companion.missions.issues",
    "load_mission": "companion.missions.loader",
    "load_mission_text": "companion.missions.loader",
    "check_mission_text": "companion.missions.loader",
    "platform_model": "companion.missions.platforms",
    "build_reference": "companion.missions.references",
    "build_trajectory": "companion.missions.references",
    "summarize": "companion.missions.summary",
    "Trajectory": "companion.missions.trajectories",
    "TrajectorySample": "companion.missions.trajectories",
    "TrajectoryError": "companion.missions.trajectories",
    "WaypointTrajectory": "companion.missions.trajectories",
    "CircleTrajectory": "companion.missions.trajectories",
    "ConstantPose": "companion.missions.trajectories",
    "AnchoredTrajectory": "companion.missions.trajectories",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'companion.missions' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
