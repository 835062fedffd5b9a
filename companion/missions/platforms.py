"""The robot models a mission is checked against: each platform's movable joints and ranges.

    model = platform_model("aerial_dual_arm")          # from aerial_interfaces/urdf/dual_arm.urdf
    model.joints["left_joint_2"].upper                 # rad (m for a prismatic joint)
    model.arm_joints("right")                          # the right arm's joint names, in URDF order
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from aerial_interfaces.description import dual_arm_urdf_path, urdf_joints

__all__ = ["JointInfo", "PlatformModel", "platform_model"]


@dataclass(frozen=True)
class JointInfo:
    """A movable joint of the URDF: its range (rad or m) and which block it belongs to."""

    name: str
    lower: float
    upper: float
    side: str | None  # "left", "right", or None (base / torso)


@dataclass(frozen=True)
class PlatformModel:
    """What the validator needs from a platform's URDF."""

    platform: str
    urdf_path: Path
    joints: dict[str, JointInfo]

    def arm_joints(self, side: str) -> list[str]:
        return [j.name for j in self.joints.values() if j.side == side]


def _parse_urdf(platform: str, path: Path) -> PlatformModel:
    joints = {j.name: JointInfo(j.name, j.lower_rad, j.upper_rad, j.side) for j in urdf_joints(path)}
    return PlatformModel(platform, path, joints)


def _movo_model() -> PlatformModel:
    """The Movo's joints from companion.models.movo (its kinematics are built from a DH table,
    with no URDF): left_joint_1..7 and right_joint_1..7, limits in rad (continuous: infinite)."""
    from companion.models import movo

    joints: dict[str, JointInfo] = {}
    for side in ("left", "right"):
        for i, lim in enumerate(movo.JACO2_LIMITS_DEG, start=1):
            lo, hi = (-math.inf, math.inf) if lim is None else (math.radians(lim[0]), math.radians(lim[1]))
            joints[f"{side}_joint_{i}"] = JointInfo(f"{side}_joint_{i}", lo, hi, side)
    return PlatformModel("movo", Path(movo.__file__), joints)


def platform_model(platform: str, urdf_path: str | Path | None = None) -> PlatformModel:
    """The joints of ``platform``: the aerial dual arm from aerial_interfaces/urdf/dual_arm.urdf, the Movo from
    companion.models.movo; or from the URDF at ``urdf_path`` when given."""
    if urdf_path is not None:
        return _parse_urdf(platform, Path(urdf_path))
    if platform == "aerial_dual_arm":
        return _parse_urdf(platform, dual_arm_urdf_path())
    return _movo_model()
