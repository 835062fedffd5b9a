"""What the control loop logs each step: task records (``/tasks``) and frames (``/tf``)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import pinocchio as pin

from aerial_interfaces.frames import matrix_to_quat
from companion.flightlog import Transform
from companion.tpik import Solution, Task
from companion.tpik.configuration import RobotConfiguration

__all__ = ["task_rows", "task_statics", "TaskStatics", "safety_margins", "frame_transforms", "SAFETY_TOLERANCE"]

#: How far past a safety threshold a set-based task may be measured before the loop fails safe,
#: in the task's unit (rad or m). The discrete loop can overshoot by about dt * sigma_dot_max
#: (1.5 rad/s * 0.01 s = 0.015 rad at 100 Hz); more than that is a real violation.
SAFETY_TOLERANCE = 0.02


#: What a task's ``/tasks`` row says that does not change from step to step: name, type, role,
#: cooperation, priority (the hierarchy is built once per mission).
TaskStatics = tuple[tuple[str, str, str, str, int], ...]


def task_statics(tasks: Iterable[Task], types: dict[str, str]) -> TaskStatics:
    """The unchanging part of every task's ``/tasks`` row (see :func:`task_rows`)."""
    return tuple((t.name, types.get(t.name, type(t).__name__), t.role.name.lower(),
                  t.cooperation.name.lower(), int(t.priority)) for t in tasks)


def task_rows(solution: Solution, statics: TaskStatics) -> list[dict[str, object]]:
    """The ``/tasks`` rows of a step (the fields of :class:`companion.flightlog.TaskRecord`, as
    dicts), the unchanging fields taken from ``statics``: no record object and no enum lookup per
    task per step."""
    results = solution.tasks
    out = []
    for name, type_, role, coop, prio in statics:
        r = results[name]
        out.append({"name": name, "type": type_, "role": role, "cooperation": coop, "priority": prio,
                    "value": r.value.tolist(), "desired": r.desired.tolist(), "error": r.error.tolist(),
                    "active": bool(r.active)})
    return out


def safety_margins(solution: Solution, tasks: Iterable[Task]) -> dict[str, float]:
    """Signed distance of every set-based task from its nearest safety threshold (negative when
    past it), in the task's unit."""
    if tasks is solution.problem.hierarchy.tasks:
        return dict(solution.safety_margins)  # vectorised, the control loop's case
    results = solution.tasks
    out: dict[str, float] = {}
    for t in tasks:
        if not t.is_set_based:
            continue
        b = t.bounds  # type: ignore[attr-defined]
        v = float(results[t.name].value[0])
        margin = math.inf
        if math.isfinite(b.lower_safety):
            margin = min(margin, v - b.lower_safety)
        if math.isfinite(b.upper_safety):
            margin = min(margin, b.upper_safety - v)
        out[t.name] = margin
    return out


def frame_transforms(config: RobotConfiguration, world: str = "world") -> list[Transform]:
    """The kinematic tree of the robot at its current configuration (after ``update``) as
    parent -> child transforms, for Foxglove's 3D panel. The world is NWU (z up)."""
    model, data = config.model, config.data
    pin.updateFramePlacements(model, data)
    out: list[Transform] = []
    for fid, frame in enumerate(model.frames):
        if frame.name == "universe" or frame.type == pin.FrameType.JOINT:
            continue
        child = data.oMf[fid]
        parent_id = frame.parentFrame
        parent_name = model.frames[parent_id].name if parent_id > 0 else world
        if parent_name == "universe" or parent_name == frame.name:
            parent_name = world
        if model.frames[parent_id].type == pin.FrameType.JOINT and parent_id > 0:
            # joint frames are not in the tree we publish: attach to the joint's parent body
            pp = model.frames[parent_id].parentFrame
            parent_id = pp
            parent_name = model.frames[pp].name if pp > 0 else world
        rel = child if parent_name == world else data.oMf[parent_id].actInv(child)
        out.append(
            Transform(
                parent=parent_name,
                child=frame.name,
                translation=[float(v) for v in rel.translation],
                quaternion_wxyz=[float(v) for v in matrix_to_quat(np.asarray(rel.rotation))],
            )
        )
    return out
