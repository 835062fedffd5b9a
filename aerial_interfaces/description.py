"""The dual-arm description (paper, Table 2): the URDF file and its one parser.

Every reader of the arm's joints goes through :func:`urdf_joints`: the mission validator (ranges
of ``joint_limit`` tasks), the arm bus (servo limits), the companion's Pinocchio model and the
simulator's MuJoCo model load the same file from :func:`dual_arm_urdf_path`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

from aerial_interfaces.errors import InterfaceError

__all__ = ["DUAL_ARM_URDF", "UrdfError", "UrdfJoint", "dual_arm_urdf_path", "urdf_joints"]

_MOVABLE = ("revolute", "prismatic", "continuous")


class UrdfError(InterfaceError, ValueError):
    """A URDF that cannot be read, or whose joint is malformed; the message names file and joint."""


@dataclass(frozen=True)
class UrdfJoint:
    """A movable joint of a URDF, its ``<limit>`` as written (inf where absent or continuous).

    ``lower_rad``/``upper_rad`` are in rad (m for a prismatic joint), ``velocity_rad_s`` in rad/s,
    ``effort_nm`` in N m; ``side`` is ``left``/``right`` from the name's prefix, else None.
    """

    name: str
    kind: str
    lower_rad: float
    upper_rad: float
    velocity_rad_s: float
    effort_nm: float
    side: str | None
    has_limit: bool


def dual_arm_urdf_path() -> Path:
    """Path of the dual-arm URDF shipped with this package (paper, Table 2)."""
    return Path(str(resources.files("aerial_interfaces") / "urdf" / "dual_arm.urdf"))


DUAL_ARM_URDF = dual_arm_urdf_path()


def _float(joint: str, path: str, limit: ET.Element, attr: str, default: float) -> float:
    text = limit.get(attr)
    if text is None:
        return default
    try:
        return float(text)
    except ValueError:
        raise UrdfError(f"{path}: joint {joint!r} has a non-numeric limit {attr}={text!r}") from None


@lru_cache(maxsize=16)
def _parse(path: str) -> tuple[UrdfJoint, ...]:
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise UrdfError(f"{path}: cannot read the URDF ({exc})") from None
    out: list[UrdfJoint] = []
    for j in root.iter("joint"):
        kind = j.get("type", "")
        if kind not in _MOVABLE:
            continue
        name = j.get("name", "")
        lim = j.find("limit")
        lo = hi = vel = eff = math.inf
        lo = -math.inf
        if lim is not None:
            vel = _float(name, path, lim, "velocity", math.inf)
            eff = _float(name, path, lim, "effort", math.inf)
            if kind != "continuous":
                lo = _float(name, path, lim, "lower", -math.inf)
                hi = _float(name, path, lim, "upper", math.inf)
        side = "left" if name.startswith("left_") else "right" if name.startswith("right_") else None
        out.append(UrdfJoint(name, kind, lo, hi, vel, eff, side, lim is not None))
    return tuple(out)


def urdf_joints(path: str | Path | None = None) -> tuple[UrdfJoint, ...]:
    """The movable joints of the URDF at ``path`` (default: the dual arm), in file order."""
    return _parse(str(path) if path is not None else str(dual_arm_urdf_path()))
