"""The mission file: its schema (pydantic v2), documented field by field.

A mission is one YAML file. It names the platform, its connection defaults and loop rates, the
weights of the weighted pseudo-inverse (eq. 33-34), the task hierarchy (section 5 and Table 1),
the named reference trajectories, the phases of the flight, and optional success criteria. See
docs/missions.md for a walk-through; ``companion mission schema`` prints the JSON Schema.

This module checks the structure (types, ranges, unknown keys). The checks that need the whole
mission or the robot model (threshold order, joint names against the URDF, phase order,
references to trajectories) live in :mod:`companion.missions.semantics`; :mod:`companion.missions.loader`
runs both and reports every error with the file, the line and the field.

Units: metres, seconds, radians unless the name says otherwise (``_deg``, ``_hz``, ``_m_s``).
Frames: ``world_ned`` (local NED, the autopilot's frame), ``world_nwu`` (its z-up twin used by the
kinematic models; the Movo's inertial frame), ``left_arm_base`` / ``right_arm_base`` (the arm base
frames of the URDF, x forward, y left, z up).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, model_validator

from aerial_interfaces.frames import euler_zyx_to_quat
from companion.tpik.task import Cooperation, Role, table1_priority

__all__ = [
    "Platform",
    "Side",
    "Frame",
    "Mission",
    "TaskSpec",
    "TASK_TYPES",
    "SET_BASED_TYPES",
    "DEFAULT_ROLE",
    "Thresholds",
    "Orientation",
    "ConstantReference",
    "WaypointsTrajectorySpec",
    "CircleTrajectorySpec",
    "PhaseSpec",
    "task_cooperation",
    "task_role",
    "task_priority",
    "task_frame",
]

Platform = Literal["aerial_dual_arm", "movo"]
Side = Literal["left", "right"]
Frame = Literal["world_ned", "world_nwu", "left_arm_base", "right_arm_base"]
WORLD_FRAMES = ("world_ned", "world_nwu")

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _gain_kind(v: Any) -> str:
    return "per_axis" if isinstance(v, list | tuple) else "scalar"


#: A positive gain: one number for every component, or one per component (diagonal of A, eq. 3).
Gain = Annotated[
    Annotated[Positive, Tag("scalar")]
    | Annotated[list[Positive], Field(min_length=1, max_length=6), Tag("per_axis")],
    Discriminator(_gain_kind),
]


# --------------------------------------------------------------------------- orientation
class Orientation(_Model):
    """An orientation: exactly one of ``quaternion_wxyz`` (normalised on load) or ``rpy_deg``
    (roll, pitch, yaw in degrees, R = Rz(yaw) Ry(pitch) Rx(roll))."""

    quaternion_wxyz: Annotated[list[Finite], Field(min_length=4, max_length=4)] | None = None
    rpy_deg: Vec3 | None = None

    @model_validator(mode="after")
    def _one_of(self) -> Orientation:
        if (self.quaternion_wxyz is None) == (self.rpy_deg is None):
            raise ValueError("give exactly one of quaternion_wxyz or rpy_deg")
        if self.quaternion_wxyz is not None and math.hypot(*self.quaternion_wxyz) < 1e-9:
            raise ValueError("quaternion_wxyz must not be zero")
        return self

    def as_quaternion_wxyz(self) -> list[float]:
        """The orientation as a unit quaternion (w, x, y, z)."""
        if self.quaternion_wxyz is not None:
            n = math.hypot(*self.quaternion_wxyz)
            return [c / n for c in self.quaternion_wxyz]
        r, p, y = (math.radians(a) for a in self.rpy_deg or (0.0, 0.0, 0.0))
        return [float(c) for c in euler_zyx_to_quat(r, p, y)]


# --------------------------------------------------------------------------- references
class ConstantReference(_Model):
    """A constant reference (a set point) for a task, in ``frame``."""

    position: Vec3 = Field(description="m, in `frame`")
    orientation: Orientation | None = Field(None, description="required by pose tasks")
    frame: Frame = "world_ned"


def _reference_kind(v: Any) -> str:
    return "name" if isinstance(v, str) else "constant"


#: A task reference: the name of a trajectory, the keyword ``initial`` (hold the value the task has
#: when the execute phase starts) or a constant set point.
Reference = Annotated[
    Annotated[str, Tag("name")] | Annotated[ConstantReference, Tag("constant")],
    Discriminator(_reference_kind),
]


# --------------------------------------------------------------------------- tasks
class Thresholds(_Model):
    """Thresholds of a set-based task (Fig. 1), in the task's unit (rad for joints, m for walls).

    Order: lower_safety < lower_activation <= upper_activation < upper_safety. A side may be left
    open by omitting both of its thresholds.
    """

    lower_safety: Finite | None = None
    lower_activation: Finite | None = None
    upper_activation: Finite | None = None
    upper_safety: Finite | None = None


class PoseGains(_Model):
    """Gains of a pose task: position (1/s) and orientation (1/s), scalar or per axis (3)."""

    position: Gain = 1.0
    orientation: Gain = 1.0


class _TaskBase(_Model):
    name: str = Field(min_length=1, description="unique in the mission; used in logs and errors")
    role: Literal["safety", "operational", "optimization"] | None = Field(
        None, description="functional role (section 3); default by type"
    )
    priority: Annotated[int, Field(ge=1)] | None = Field(
        None, description="explicit priority (1 highest); default Table 1 (role x cooperation)"
    )
    description: str = ""


class JointLimitTask(_TaskBase):
    """Joint limit (eq. 20-22): keep one arm joint inside its thresholds (rad)."""

    type: Literal["joint_limit"]
    joint: str = Field(description="joint name in the platform's URDF")
    thresholds: Thresholds
    gain: Positive = 1.0


class VirtualWallTask(_TaskBase):
    """Virtual wall (eq. 23-26): signed distance (m) of an end effector from the plane through
    p1, p2, p3 (in the arm base frame), along the normal (p2 - p1) x (p3 - p1)."""

    type: Literal["virtual_wall"]
    arm: Side
    p1: Vec3
    p2: Vec3
    p3: Vec3
    thresholds: Thresholds
    gain: Positive = 1.0


class GlobalPoseTask(_TaskBase):
    """Global pose of an end effector (eq. 27-31) in a world frame: tight cooperation."""

    type: Literal["global_pose"]
    ee: Side = "left"
    reference: Reference
    gains: PoseGains = PoseGains()


class ArmPoseTask(_TaskBase):
    """Pose of an end effector in its own arm base frame (eq. 32): non-cooperative."""

    type: Literal["arm_pose"]
    ee: Side = "left"
    reference: Reference
    gains: PoseGains = PoseGains()


class EePositionTask(_TaskBase):
    """Position of an end effector; tight cooperation in a world frame, none in its arm base frame
    (the right end effector of section 6.5)."""

    type: Literal["ee_position"]
    ee: Side = "right"
    reference: Reference
    gain: Gain = 1.0


class RelativePoseTask(_TaskBase):
    """Relative pose of the end effectors (eq. 35-38): position of the right one from the left one
    in the left arm base frame and orientation of the left one in the right one. ``initial`` keeps
    the relative pose of the start of execution (section 7)."""

    type: Literal["relative_pose"]
    reference: Reference = "initial"
    gains: PoseGains = PoseGains()


class FieldOfViewTask(_TaskBase):
    """Field of view (eq. 39-42): the camera axis of one end effector points at the other one."""

    type: Literal["field_of_view"]
    camera: Side = "right"
    target: Side = "left"
    axis: Vec3 = Field([0.0, 0.0, 1.0], description="camera axis in the end-effector frame (e3)")
    gain: Gain = 1.0


class ManipulabilityTask(_TaskBase):
    """Manipulability (eq. 43-45), maximised as a low-priority task."""

    type: Literal["manipulability"]
    gain: Positive = 1.0


class CenterOfMassTask(_TaskBase):
    """Centre of mass of the arms (eq. 49-52): horizontal distance (m) from the vehicle CoM, to 0."""

    type: Literal["center_of_mass"]
    gain: Positive = 1.0


class BaseOptimizationTask(_TaskBase):
    """Mobile base configuration (eq. 46-48): selected position and orientation components of the
    base in an auxiliary frame at the midpoint of the end effectors (section 7.2, eq. 54)."""

    type: Literal["base_optimization"]
    auxiliary_frame: Literal["ee_midpoint"] = "ee_midpoint"
    select_position: list[Literal["x", "y", "z"]] = Field(["x", "y"], max_length=3)
    select_orientation: list[Literal["roll", "pitch", "yaw"]] = Field(["yaw"], max_length=3)
    desired_position_m: list[Finite] = Field(description="one per select_position entry")
    desired_orientation_deg: list[Finite] = Field(description="one per select_orientation entry")
    gain: Gain = 1.0


TaskSpec = Annotated[
    JointLimitTask
    | VirtualWallTask
    | GlobalPoseTask
    | ArmPoseTask
    | EePositionTask
    | RelativePoseTask
    | FieldOfViewTask
    | ManipulabilityTask
    | CenterOfMassTask
    | BaseOptimizationTask,
    Field(discriminator="type"),
]

TASK_TYPES: tuple[str, ...] = (
    "joint_limit",
    "virtual_wall",
    "global_pose",
    "arm_pose",
    "ee_position",
    "relative_pose",
    "field_of_view",
    "manipulability",
    "center_of_mass",
    "base_optimization",
)
SET_BASED_TYPES: frozenset[str] = frozenset({"joint_limit", "virtual_wall"})

#: Default functional role of each task type (section 5).
DEFAULT_ROLE: dict[str, Role] = {
    "joint_limit": Role.SAFETY,
    "virtual_wall": Role.SAFETY,
    "global_pose": Role.OPERATIONAL,
    "arm_pose": Role.OPERATIONAL,
    "ee_position": Role.OPERATIONAL,
    "relative_pose": Role.OPERATIONAL,
    "field_of_view": Role.OPERATIONAL,
    "manipulability": Role.OPTIMIZATION,
    "center_of_mass": Role.OPTIMIZATION,
    "base_optimization": Role.OPTIMIZATION,
}


def task_frame(task: Any, trajectories: dict[str, Any] | None = None) -> str | None:
    """Frame of a task's reference: the constant's frame or the trajectory's; None if ``initial``
    or the task has no reference."""
    ref = getattr(task, "reference", None)
    if ref is None:
        return None
    if isinstance(ref, ConstantReference):
        return ref.frame
    if trajectories and ref in trajectories:
        return trajectories[ref].frame
    return None


def task_cooperation(task: Any, trajectories: dict[str, Any] | None = None) -> Cooperation:
    """Cooperation class of a task (eq. 12-16), as section 5 derives it for each type."""
    t = task.type
    if t in ("joint_limit", "virtual_wall", "arm_pose"):
        return Cooperation.NONE
    if t in ("field_of_view", "base_optimization"):
        return Cooperation.LOOSE
    if t == "ee_position":
        frame = task_frame(task, trajectories)
        return Cooperation.NONE if frame in ("left_arm_base", "right_arm_base") else Cooperation.TIGHT
    return Cooperation.TIGHT  # global_pose, relative_pose, manipulability, center_of_mass


def task_role(task: Any) -> Role:
    """The task's role: the one given, else the default of its type."""
    return Role[task.role.upper()] if task.role else DEFAULT_ROLE[task.type]


def task_priority(task: Any, trajectories: dict[str, Any] | None = None) -> int:
    """The given priority, else Table 1's for the role and cooperation."""
    if task.priority is not None:
        return int(task.priority)
    return table1_priority(task_role(task), task_cooperation(task, trajectories))


# --------------------------------------------------------------------------- trajectories
class Waypoint(_Model):
    """A timed waypoint: time (s from the start of execution), position (m), optional orientation."""

    t_s: NonNegative
    position: Vec3
    orientation: Orientation | None = None


class WaypointsTrajectorySpec(_Model):
    """A path through timed waypoints (see companion.missions.trajectories)."""

    type: Literal["waypoints"]
    frame: Frame = "world_ned"
    relative: bool = Field(
        False,
        description="waypoints are offsets from the task's value at the start of execution "
        "(positions added, orientations applied to the initial one)",
    )
    interpolation: Literal["min_jerk", "linear_blend"] = "min_jerk"
    blend_s: Positive | None = Field(None, description="linear_blend only; default 1/4 of the shortest segment")
    waypoints: list[Waypoint] = Field(min_length=2)


class CircleTrajectorySpec(_Model):
    """A circle: centre (m), radius (m), plane or axis, period (s; negative runs backwards), start
    angle (deg), start time and ramp-up time (s), optional constant orientation."""

    type: Literal["circle"]
    frame: Frame = "world_ned"
    relative: bool = False
    center: Vec3
    radius_m: Positive
    plane: Literal["xy", "yz", "zx", "xz"] | None = None
    axis: Vec3 | None = None
    period_s: Finite
    start_angle_deg: Finite = 0.0
    start_s: NonNegative = 0.0
    ramp_s: NonNegative = 0.0
    orientation: Orientation | None = None


TrajectorySpec = Annotated[
    WaypointsTrajectorySpec | CircleTrajectorySpec, Field(discriminator="type")
]


# --------------------------------------------------------------------------- phases
class TakeoffPhase(_Model):
    """Arm, take off and climb to ``altitude_m`` above the take-off point (aerial only)."""

    type: Literal["takeoff"]
    altitude_m: Positive


class MoveToStartPhase(_Model):
    """Fly to the start pose in local NED (aerial only), at most ``max_speed_m_s``."""

    type: Literal["move_to_start"]
    position_ned: Vec3
    yaw_deg: Finite = 0.0
    max_speed_m_s: Positive = 0.5


class ExecutePhase(_Model):
    """Run the task hierarchy for ``duration_s``; trajectory time starts at 0 here."""

    type: Literal["execute"]
    duration_s: Positive


class HoldPhase(_Model):
    """Hold the vehicle and the arms where they are for ``duration_s``."""

    type: Literal["hold"]
    duration_s: Positive


class LandPhase(_Model):
    """Land and disarm (aerial only)."""

    type: Literal["land"]


PhaseSpec = Annotated[
    TakeoffPhase | MoveToStartPhase | ExecutePhase | HoldPhase | LandPhase,
    Field(discriminator="type"),
]


# --------------------------------------------------------------------------- the rest
class Connection(_Model):
    """Where the companion connects by default (the command line may override each)."""

    mavlink_url: str = Field("udpin://0.0.0.0:14540", description="MAVSDK-style URL")
    zenoh_connect: str | None = Field(None, description="Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    namespace: str = "uav1"


class Rates(_Model):
    control_hz: Positive = Field(100.0, le=1000.0, description="IK and control loop rate")
    setpoint_hz: Positive = Field(50.0, description="offboard setpoint stream rate (PX4 needs > 2)")


#: A weight: one for every DOF of the block, or one per DOF.
Weight = Annotated[
    Annotated[Positive, Tag("scalar")] | Annotated[list[Positive], Field(min_length=1), Tag("per_axis")],
    Discriminator(_gain_kind),
]


class Weights(_Model):
    """Diagonal of W (eq. 33-34). ``base`` covers the controlled base DOFs (aerial: x, y, z, yaw;
    Movo: x, y, torso z, theta); the arms one weight per joint. Larger weights penalise motion."""

    base: Weight = 1.0
    left_arm: Weight = 1.0
    right_arm: Weight = 1.0


class IkOptions(_Model):
    """How the IK closes its loop on the vehicle (aerial platform)."""

    vehicle_pose: Literal["measured", "reference"] = Field(
        "measured",
        description=(
            "the vehicle pose the tasks are evaluated at. 'measured': the estimate (position, yaw, and "
            "roll and pitch with their rates as eq. 5's uncontrolled variables): the arms compensate "
            "the vehicle's tracking error and tilt, and where they cannot (a safety task holds them) "
            "the task loops close through the vehicle's own lag. 'reference': the vehicle as its "
            "references have it, as the arm joints always are (position and yaw the integrated "
            "setpoints, level): the CLIK of eq. 3-5 on its own state, with no loop through the "
            "vehicle's dynamics; the vehicle's tracking error is left to its autopilot and is not "
            "compensated by the arms"
        ),
    )


class BasePose(_Model):
    """Initial pose of a ground base (Movo): position (x, y, torso z) in world_nwu and yaw."""

    position_m: Vec3
    yaw_deg: Finite = 0.0


class Initial(_Model):
    """Initial conditions: joint positions (rad) by URDF joint name and, for the Movo, the base."""

    joints: dict[str, Finite] = Field(default_factory=dict)
    base: BasePose | None = None


class TrackingCriterion(_Model):
    """The norm of a task's error stays below ``max_error_norm`` from ``after_s`` of execution on."""

    task: str
    max_error_norm: Positive
    after_s: NonNegative = 0.0


class Success(_Model):
    tracking: list[TrackingCriterion] = Field(default_factory=list)
    safety_thresholds_respected: bool = Field(
        True, description="no set-based task ever past a safety threshold"
    )


class Mission(_Model):
    """A mission file."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    source: str = Field("", description="where the numbers come from (paper section, table, eq.)")
    platform: Platform
    connection: Connection = Connection()
    rates: Rates = Rates()
    weights: Weights = Weights()
    initial: Initial = Initial()
    ik: IkOptions = IkOptions()
    tasks: list[TaskSpec] = Field(min_length=1)
    trajectories: dict[str, TrajectorySpec] = Field(default_factory=dict)
    phases: list[PhaseSpec] = Field(min_length=1)
    success: Success = Success()

    # ------------------------------------------------------------------ helpers for the loop
    def hierarchy(self) -> list[Any]:
        """Tasks sorted by priority (Table 1 unless given), file order within a priority."""
        order = sorted(
            range(len(self.tasks)), key=lambda i: (task_priority(self.tasks[i], self.trajectories), i)
        )
        return [self.tasks[i] for i in order]

    def task(self, name: str) -> Any:
        """The task named ``name`` (KeyError lists the names)."""
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(f"no task {name!r}; tasks: {', '.join(t.name for t in self.tasks)}")

    def execute_duration_s(self) -> float:
        """Total duration (s) of the execute phases."""
        return float(sum(p.duration_s for p in self.phases if p.type == "execute"))
