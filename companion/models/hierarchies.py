"""The paper's task hierarchies, built with their gains (Tables 4 and 5) and thresholds.

* :func:`aerial_case1` - section 6.4: 8 joint limits, 4 virtual walls, global pose of the left end
  effector, field of view of the right camera, centre of mass, manipulability.
* :func:`aerial_case2` - section 6.5: as 6.4 with the right end-effector position (in its arm
  base frame, non-cooperative) instead of the field of view.
* :func:`movo_case1` - section 7.1: limits on joints 2, 4, 6 of both arms, 12 virtual walls (a box
  around each arm base), relative pose, global pose.
* :func:`movo_case2` - section 7.2: 7.1 plus the base configuration optimization (eq. 54).

They live beside the robot models, not in ``companion.tpik`` (which knows no robot); the
missions (``companion/missions/*.yaml``) state the same hierarchies as data, and
tests/companion/test_hierarchies_missions.py checks that the two agree.

Each returns the tasks in the paper's order. Every task's cooperation class and Table 1 default
priority follow from its declared agents; with ``paper_levels=True`` (default) each task also gets
an explicit priority equal to the paper's level number, because Table 1 ties tasks the paper
orders (joint limits before walls; relative before global pose; centre of mass before
manipulability) and the solver stacks tasks of equal priority into one level. These explicit
levels never contradict Table 1 (they are non-decreasing in the Table 1 priority).

Thresholds chosen here (the paper gives none), all inside Table 2's ranges:

* joint limits: safety thresholds 5 deg inside the mechanical limits (Table 2 for the dual arm,
  Kinova's for the Jaco2), activation thresholds 5 deg further inside;
* aerial virtual walls: "between the arms" is the vehicle's x-z mid-plane (y_V = 0), each end
  effector kept at least 3 cm on its own side (activation at 6 cm); "arms - vehicle" is the plane
  z_V = -0.10 m (the bottom of the vehicle body, 5 cm above the shoulders), each end effector kept
  at least 3 cm below it (activation at 6 cm);
* Movo virtual walls: a box around each arm base, in the arm base frame, x in [-0.30, 0.70],
  y in [-0.45, 0.45], z in [-0.25, 0.55] m; safety 3 cm inside each face, activation 6 cm.

References: the equality tasks hold the pose of ``x0`` (default the robot's nominal/initial
state) until the mission calls ``set_reference``; the manipulability target is w_d = 0.1 for the
aerial robot (above the values reached on the joint ranges, about 0.08 at most), so the task keeps
increasing w; the centre-of-mass target is 0. Section 7.2's base target: L_p p_V^A = [-0.7, 0] m,
theta^A = 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from companion.models.aerial import AERIAL_ARM_JOINTS, AerialConfiguration
from companion.models.movo import MovoConfiguration
from companion.tpik.task import SetBounds, Task, TaskError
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

__all__ = [
    "JOINT_SAFETY_MARGIN_RAD",
    "JOINT_ACTIVATION_MARGIN_RAD",
    "WALL_SAFETY_M",
    "WALL_ACTIVATION_M",
    "MOVO_WALL_BOX_M",
    "MOVO_WEIGHTS",
    "aerial_case1",
    "aerial_case2",
    "movo_case1",
    "movo_case2",
    "task_by_name",
    "aerial_walls",
    "movo_walls",
]

JOINT_SAFETY_MARGIN_RAD = math.radians(5.0)
JOINT_ACTIVATION_MARGIN_RAD = math.radians(5.0)
WALL_SAFETY_M = 0.03
WALL_ACTIVATION_M = 0.06
#: Box around each Movo arm base, in the arm base frame: ((x_min, x_max), (y_min, y_max), (z_min, z_max)).
MOVO_WALL_BOX_M = ((-0.30, 0.70), (-0.45, 0.45), (-0.25, 0.55))
#: Weights of eq. 33-34 penalizing the Movo base against the arms (section 5.2, heuristic).
MOVO_WEIGHTS = {"base": 10.0, "left_arm": 1.0, "right_arm": 1.0}
_AERIAL_MANIPULABILITY_TARGET = 0.1


def task_by_name(tasks: Sequence[Task], name: str) -> Task:
    """The task called ``name``; TaskError listing the names otherwise."""
    for t in tasks:
        if t.name == name:
            return t
    raise TaskError(f"no task named {name!r}; tasks: {', '.join(t.name for t in tasks)}")


def _wall_bounds() -> SetBounds:
    return SetBounds(lower_safety=WALL_SAFETY_M, lower_activation=WALL_ACTIVATION_M)


def _level(paper_levels: bool, level: int) -> int | None:
    return level if paper_levels else None


def _joint_limits(config, joints: Sequence[str], gain: float, level: int | None) -> list[Task]:
    return [
        JointLimitTask(
            config,
            j,
            safety_margin_rad=JOINT_SAFETY_MARGIN_RAD,
            activation_margin_rad=JOINT_ACTIVATION_MARGIN_RAD,
            gain=gain,
            priority=level,
        )
        for j in joints
    ]


def aerial_walls(
    config: AerialConfiguration, gain: float = 2.5, priority: int | None = None
) -> list[Task]:
    """The four walls of section 6.4: between the arms (2) and between arms and vehicle (2)."""
    tasks: list[Task] = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        p_b, _ = config.rigid_frame_in_vehicle(f"{side}_arm_base")
        y0 = -float(p_b[1])  # the plane y_V = 0 in the arm base frame
        z0 = -0.10 - float(p_b[2])  # the plane z_V = -0.10 m
        if sign > 0:  # normal +y: (p2 - p1) = e_z, (p3 - p1) = e_x
            mid = [[0.0, y0, 0.0], [0.0, y0, 0.1], [0.1, y0, 0.0]]
        else:  # normal -y
            mid = [[0.0, y0, 0.0], [0.1, y0, 0.0], [0.0, y0, 0.1]]
        below = [[0.0, 0.0, z0], [0.0, 0.1, z0], [0.1, 0.0, z0]]  # normal -z: e_y x e_x
        tasks.append(
            VirtualWallTask(
                config,
                f"{side}_ee",
                mid,
                bounds=_wall_bounds(),
                gain=gain,
                name=f"wall_between_arms_{side}",
                priority=priority,
            )
        )
        tasks.append(
            VirtualWallTask(
                config,
                f"{side}_ee",
                below,
                bounds=_wall_bounds(),
                gain=gain,
                name=f"wall_vehicle_{side}",
                priority=priority,
            )
        )
    # Order: the two walls between the arms, then the two towards the vehicle.
    return [tasks[0], tasks[2], tasks[1], tasks[3]]


def _prepare(config, x0: ArrayLike | None, default: np.ndarray) -> None:
    config.update(default if x0 is None else x0)


def _aerial_common_head(config: AerialConfiguration, paper_levels: bool) -> list[Task]:
    joints = [f"{s}_{j}" for s in ("left", "right") for j in AERIAL_ARM_JOINTS]
    tasks = _joint_limits(config, joints, 2.0, _level(paper_levels, 1))
    tasks += aerial_walls(config, 2.5, _level(paper_levels, 2))
    pose = GlobalPoseTask(
        config, "left_ee", gain=[35.0] * 3 + [7.0] * 3, priority=_level(paper_levels, 3)
    )
    pose.hold_current()
    tasks.append(pose)
    return tasks


def _aerial_common_tail(config: AerialConfiguration, paper_levels: bool) -> list[Task]:
    manip = ManipulabilityTask(
        config,
        desired=_AERIAL_MANIPULABILITY_TARGET,
        gain=20.0,
        priority=_level(paper_levels, 6),
    )
    return [CenterOfMassTask(config, gain=1.0, priority=_level(paper_levels, 5)), manip]


def aerial_case1(
    config: AerialConfiguration, x0: ArrayLike | None = None, *, paper_levels: bool = True
) -> list[Task]:
    """Section 6.4 with Table 4 (first case study) gains. Updates ``config`` at ``x0``."""
    _prepare(config, x0, config.nominal_state())
    tasks = _aerial_common_head(config, paper_levels)
    tasks.append(
        FieldOfViewTask(
            config, "right_camera", "left_ee", gain=0.6, priority=_level(paper_levels, 4)
        )
    )
    return tasks + _aerial_common_tail(config, paper_levels)


def aerial_case2(
    config: AerialConfiguration, x0: ArrayLike | None = None, *, paper_levels: bool = True
) -> list[Task]:
    """Section 6.5 with Table 4 (second case study) gains. Updates ``config`` at ``x0``."""
    _prepare(config, x0, config.nominal_state())
    tasks = _aerial_common_head(config, paper_levels)
    right = PositionTask(
        config, "right_ee", expressed_in="arm_base", gain=35.0, priority=_level(paper_levels, 4)
    )
    right.hold_current()
    tasks.append(right)
    return tasks + _aerial_common_tail(config, paper_levels)


def movo_walls(
    config: MovoConfiguration, gain: float = 1.2, priority: int | None = None
) -> list[Task]:
    """Six walls per arm: the faces of :data:`MOVO_WALL_BOX_M` around each arm base (inward normals)."""
    tasks: list[Task] = []
    for side in ("left", "right"):
        for axis, name in enumerate("xyz"):
            lo, hi = MOVO_WALL_BOX_M[axis]
            a, b = (axis + 1) % 3, (axis + 2) % 3
            for face, value in (("min", lo), ("max", hi)):
                p1 = np.zeros(3)
                p1[axis] = value
                pa, pb = p1.copy(), p1.copy()
                pa[a] += 0.1
                pb[b] += 0.1
                # e_a x e_b = +e_axis (cyclic): inward normal +e_axis at the min face.
                pts = [p1, pa, pb] if face == "min" else [p1, pb, pa]
                tasks.append(
                    VirtualWallTask(
                        config,
                        f"{side}_ee",
                        pts,
                        bounds=_wall_bounds(),
                        gain=gain,
                        name=f"wall_{side}_{name}_{face}",
                        priority=priority,
                    )
                )
    return tasks


def movo_case1(
    config: MovoConfiguration, x0: ArrayLike | None = None, *, paper_levels: bool = True
) -> list[Task]:
    """Section 7.1 with Table 5 (first case study) gains. Updates ``config`` at ``x0``."""
    _prepare(config, x0, config.initial_state())
    joints = [f"{s}_joint_{i}" for s in ("left", "right") for i in (2, 4, 6)]
    tasks = _joint_limits(config, joints, 1.5, _level(paper_levels, 1))
    tasks += movo_walls(config, 1.2, _level(paper_levels, 2))
    rel = RelativePoseTask(config, gain=[3.0] * 3 + [4.0] * 3, priority=_level(paper_levels, 3))
    rel.hold_current()
    pose = GlobalPoseTask(
        config, "left_ee", gain=[0.3] * 3 + [0.7] * 3, priority=_level(paper_levels, 4)
    )
    pose.hold_current()
    return tasks + [rel, pose]


def movo_case2(
    config: MovoConfiguration, x0: ArrayLike | None = None, *, paper_levels: bool = True
) -> list[Task]:
    """Section 7.2: 7.1 plus the base configuration optimization of eq. 54 (gain 0.8)."""
    tasks = movo_case1(config, x0, paper_levels=paper_levels)
    base = BaseConfigurationTask(
        config,
        position_selection=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        orientation_selection=((0.0, 0.0, 1.0),),
        auxiliary="ee_midpoint",
        gain=0.8,
        priority=_level(paper_levels, 5),
    )
    base.set_reference([-0.7, 0.0, 0.0])
    return tasks + [base]
