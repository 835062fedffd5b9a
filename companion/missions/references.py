"""References: the evaluable trajectory of a trajectory spec, and the reference of a task.

    traj = build_trajectory(mission.trajectories["left_path"])   # WaypointTrajectory / CircleTrajectory
    ref = build_reference(mission, task)                        # Trajectory, ConstantPose, or None
    sample = ref.evaluate(t_s) if ref else None                 # None: hold the value at the start
"""

from __future__ import annotations

import math
from typing import Any

from companion.missions import schema as S
from companion.missions.trajectories import (
    CircleTrajectory,
    ConstantPose,
    Trajectory,
    WaypointTrajectory,
)

__all__ = ["build_reference", "build_trajectory"]


def build_trajectory(spec: S.WaypointsTrajectorySpec | S.CircleTrajectorySpec) -> Trajectory:
    """The evaluable trajectory of a spec (times from the start of execution, in ``spec.frame``).

    For ``relative: true`` wrap the result in :class:`~companion.missions.trajectories.AnchoredTrajectory`
    with the task's value when execution starts.
    """
    if isinstance(spec, S.WaypointsTrajectorySpec):
        quats = None
        if spec.waypoints[0].orientation is not None:
            quats = [w.orientation.as_quaternion_wxyz() for w in spec.waypoints if w.orientation]
        return WaypointTrajectory(
            [w.t_s for w in spec.waypoints],
            [w.position for w in spec.waypoints],
            quats,
            interpolation=spec.interpolation,
            blend_s=spec.blend_s,
            frame=spec.frame,
        )
    return CircleTrajectory(
        spec.center,
        spec.radius_m,
        spec.period_s,
        start_angle_rad=math.radians(spec.start_angle_deg),
        plane=spec.plane,
        axis=spec.axis,
        start_s=spec.start_s,
        ramp_s=spec.ramp_s,
        quaternion_wxyz=None if spec.orientation is None else spec.orientation.as_quaternion_wxyz(),
        frame=spec.frame,
    )


def build_reference(mission: S.Mission, task: Any) -> Trajectory | None:
    """The reference trajectory of a task: a trajectory, a constant, or None for ``initial``
    (the loop then holds the task's value at the start of execution) and for tasks without one."""
    ref = getattr(task, "reference", None)
    if ref is None or ref == "initial":
        return None
    if isinstance(ref, S.ConstantReference):
        q = None if ref.orientation is None else ref.orientation.as_quaternion_wxyz()
        return ConstantPose(ref.position, q, frame=ref.frame)
    return build_trajectory(mission.trajectories[ref])
