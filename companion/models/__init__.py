"""Robot models of the paper: the aerial dual-arm manipulator (section 6) and the Kinova Movo
(section 7), each a subclass of the robot-agnostic ``companion.tpik.configuration.RobotConfiguration``
(the per-step kinematics over a Pinocchio model that the tasks read), and the paper's task
hierarchies built on them (``companion.models.hierarchies``)."""

from companion.tpik.configuration import ArmInfo, ModelError, RobotConfiguration

from .aerial import AerialConfiguration
from .movo import MovoConfiguration

__all__ = [
    "AerialConfiguration",
    "ArmInfo",
    "ModelError",
    "MovoConfiguration",
    "RobotConfiguration",
]
