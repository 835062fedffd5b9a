"""The task library of section 5: one class per task kind, over the contract of
``companion.tpik.task``. Every task is built against a robot configuration
(:class:`companion.tpik.configuration.RobotConfiguration`, which the robots of
``companion.models`` subclass), reads it in ``evaluate`` and never recomputes kinematics.

Time-varying references: equality tasks expose ``set_reference(desired, rate=None)``, with
``desired`` shaped like the task value and ``rate`` like its error (see each class); the mission
code calls it once per control step, before the solver evaluates the tasks. Tasks whose target
depends on the state (field of view, base configuration with the end-effector mid-point)
recompute it in ``evaluate``.

Buffers: ``evaluate`` returns the task's own TaskEval, refilled in place at every call; copy what
must outlive the step.
"""

from .arm_pose import ArmPoseTask
from .base_configuration import BaseConfigurationTask
from .center_of_mass import CenterOfMassTask
from .field_of_view import FieldOfViewTask
from .global_pose import GlobalPoseTask
from .joint_limit import JointLimitTask
from .manipulability import ManipulabilityTask
from .position import PositionTask
from .relative_pose import RelativePoseTask
from .virtual_wall import VirtualWallTask

__all__ = [
    "ArmPoseTask",
    "BaseConfigurationTask",
    "CenterOfMassTask",
    "FieldOfViewTask",
    "GlobalPoseTask",
    "JointLimitTask",
    "ManipulabilityTask",
    "PositionTask",
    "RelativePoseTask",
    "VirtualWallTask",
]
