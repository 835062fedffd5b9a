"""Where the aerial manipulator really was: the simulator's ``/truth`` (vehicle pose and servo
joints) through the aerial model's kinematics (Pinocchio, :class:`companion.models.aerial
.AerialConfiguration`).

The tasks in ``/tasks`` are the IK's view, evaluated at the state the IK is given (the estimate,
or with a mission's ``ik.vehicle_pose: reference`` the references). This is the other view, for
plots and checks: the end effectors where the simulated robot put them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aerial_interfaces import frames
from aerial_interfaces.arm_protocol import JOINT_NAMES, urdf_joint_names
from companion.flightlog.reader import FlightLog

__all__ = ["TruthEndEffector", "truth_end_effector", "truth_with_both_arms"]


@dataclass(frozen=True)
class TruthEndEffector:
    """One end effector over the ``/truth`` samples that carry both arms' joints.

    t_s (n,); position_world_nwu (n, 3); rotation_world_nwu (n, 3, 3); position_base (n, 3): in
    its own arm base frame (what non-cooperative tasks such as ``ee_position`` track).
    """

    t_s: NDArray[np.float64]
    position_world_nwu: NDArray[np.float64]
    rotation_world_nwu: NDArray[np.float64]
    position_base: NDArray[np.float64]


@lru_cache(maxsize=1)
def _model() -> Any:
    from companion.models.aerial import AerialConfiguration

    return AerialConfiguration()


def truth_with_both_arms(log: FlightLog) -> list[dict[str, Any]]:
    """The ``/truth`` samples that carry both arms' joints (in the arm protocol's
    ``JOINT_NAMES`` order)."""
    return [m for m in log.topic("/truth").messages
            if all(len(m["joints"][s]["position"]) == len(JOINT_NAMES) for s in ("left", "right"))]


def truth_end_effector(log: FlightLog, side: str) -> TruthEndEffector:
    """The end effector of ``side`` ("left" or "right") from ``/truth`` (empty arrays when the
    log has none, e.g. a Movo's or a real flight's)."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    truth = [m for m in truth_with_both_arms(log) if m.get("position_ned") and m.get("quaternion_wxyz")]
    n = len(truth)
    t = np.array([m["t"] for m in truth], dtype=float)
    pw, rw, pb = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3))
    if n:
        cfg = _model()
        slot = cfg.frame_slot(f"{side}_ee")
        x = np.asarray(type(cfg).nominal_state(), dtype=float).copy()
        cols = {s: [cfg.state_index(j) for j in urdf_joint_names(s)] for s in ("left", "right")}
        for k, m in enumerate(truth):
            x[0:3] = frames.ned_to_nwu(m["position_ned"])
            x[3:6] = frames.euler_ned_frd_to_nwu_flu(*frames.quat_to_euler_zyx(m["quaternion_wxyz"]))
            for s in ("left", "right"):
                x[cols[s]] = m["joints"][s]["position"]
            cfg.update(x)
            pw[k], rw[k] = cfg.frame_world_pose(slot)
            p_b, r_b = cfg.base_frame_pose(f"{side}_arm_base")
            pb[k] = r_b.T @ (pw[k] - p_b)
    return TruthEndEffector(t, pw, rw, pb)
