"""External vision intake: VISION_POSITION_ESTIMATE and ODOMETRY, fused as PX4's EKF2 does.

As PX4's ``mavlink_receiver.cpp`` (``handle_message_vision_position_estimate``,
``handle_message_odometry``): ODOMETRY of estimator type UNKNOWN, NAIVE, VISION or VIO is
external vision (EKF2 fuses it); MOCAP goes to ``mocap_odometry``, which EKF2 does not fuse
(counted, not fused); other estimator types are refused. Positions in LOCAL_NED / LOCAL_FRD are
taken as they are, LOCAL_ENU / LOCAL_FLU are converted (:mod:`aerial_interfaces.frames`); a
body-frame velocity is rotated into NED by the message's attitude (or the estimate's). A client
timestamp on our sim clock (within 1 s) is kept, any other is replaced by now.

Beyond PX4: a NaN or infinite pose drops the message (counted, a STATUSTEXT at most once a
second); a non-finite or near-zero quaternion or velocity is left out, not fused.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from aerial_interfaces.frames import enu_to_ned, euler_zyx_to_quat, flu_to_frd, quat_to_matrix
from vehicle_sim.mavlink_server.links import Link
from vehicle_sim.mavlink_server.reporting import Reporter

__all__ = ["VisionHandler"]

M = mavlink

#: ODOMETRY estimator types EKF2 fuses as external vision (UNKNOWN kept for legacy, as PX4).
_VISION_ESTIMATORS = frozenset(
    {
        M.MAV_ESTIMATOR_TYPE_UNKNOWN,
        M.MAV_ESTIMATOR_TYPE_NAIVE,
        M.MAV_ESTIMATOR_TYPE_VISION,
        M.MAV_ESTIMATOR_TYPE_VIO,
    }
)
#: How far a client's timestamp may be from our sim time and still be used [s].
_STAMP_TOLERANCE_S = 1.0
#: Vision counts as fresh (SYS_STATUS / estimator flags) this long after the last fused one [s].
VISION_FRESH_S = 0.5


class VisionHandler:
    """Feeds external vision messages to the vehicle's estimator.

    Args:
        vehicle: the simulated vehicle (``feed_external_vision``, its estimate and clock).
        reporter: counters and STATUSTEXTs.

    Attributes:
        last_vision_s: sim time [s] of the last fused message (-inf: none yet).
    """

    def __init__(self, vehicle, reporter: Reporter) -> None:
        self.vehicle = vehicle
        self._reporter = reporter
        self._counters = reporter.counters
        self.last_vision_s = -math.inf

    def is_fresh(self, now_s: float) -> bool:
        """True if a vision message was fused within VISION_FRESH_S of sim time now_s [s]."""
        return (now_s - self.last_vision_s) < VISION_FRESH_S

    def _stamp(self, usec: int) -> float | None:
        """A client's timestamp [us] if it is on our sim clock (within 1 s), else None (now)."""
        if usec <= 0:
            return None
        stamp = usec * 1e-6
        now = float(self.vehicle.time_s)
        return stamp if abs(stamp - now) <= _STAMP_TOLERANCE_S else None

    def on_vision_position_estimate(self, link: Link, msg, addr) -> None:
        what = "VISION_POSITION_ESTIMATE"
        values = (msg.x, msg.y, msg.z, msg.roll, msg.pitch, msg.yaw)
        if not all(math.isfinite(v) for v in values):
            self._reporter.drop_nonfinite(what, "pose")
            return
        q = euler_zyx_to_quat(msg.roll, msg.pitch, msg.yaw)
        self.vehicle.feed_external_vision(
            (float(msg.x), float(msg.y), float(msg.z)),
            quaternion_wxyz=tuple(float(v) for v in q),
            stamp_s=self._stamp(msg.usec),
        )
        self._counters["rx.vision.fused"] += 1
        self.last_vision_s = float(self.vehicle.time_s)

    def on_odometry(self, link: Link, msg, addr) -> None:
        what = "ODOMETRY"
        estimator = msg.estimator_type
        if estimator == M.MAV_ESTIMATOR_TYPE_MOCAP:
            # PX4 routes MOCAP odometry to mocap_odometry, which EKF2 does not fuse.
            self._counters["rx.odometry.mocap_not_fused"] += 1
            return
        if estimator not in _VISION_ESTIMATORS:
            self._counters["rx.odometry.unsupported_estimator"] += 1
            self._reporter.warn_limited(f"odom_est{estimator}",
                               f"ODOMETRY: estimator_type {estimator} unsupported")
            return
        p = [float(msg.x), float(msg.y), float(msg.z)]
        if not all(math.isfinite(v) for v in p):
            self._reporter.drop_nonfinite(what, "position")
            return
        frame = msg.frame_id
        if frame in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_FRD):
            position = tuple(p)
        elif frame == M.MAV_FRAME_LOCAL_ENU:
            position = tuple(float(v) for v in enu_to_ned(p))
        elif frame == M.MAV_FRAME_LOCAL_FLU:
            position = tuple(float(v) for v in flu_to_frd(p))
        else:
            self._counters["rx.odometry.unsupported_frame"] += 1
            self._reporter.warn_limited(f"odom_frame{frame}", f"{what}: frame_id {frame} unsupported")
            return
        q = [float(v) for v in msg.q]
        quaternion = None
        if all(math.isfinite(v) for v in q) and math.sqrt(sum(v * v for v in q)) > 0.5:
            norm = math.sqrt(sum(v * v for v in q))
            quaternion = tuple(v / norm for v in q)
        v = [float(msg.vx), float(msg.vy), float(msg.vz)]
        velocity = None
        if all(math.isfinite(x) for x in v):
            child = msg.child_frame_id
            if child == M.MAV_FRAME_LOCAL_NED:
                velocity = tuple(v)
            elif child in (M.MAV_FRAME_BODY_FRD, M.MAV_FRAME_BODY_NED,
                           M.MAV_FRAME_BODY_OFFSET_NED):
                q_rot = quaternion if quaternion is not None else self.vehicle.estimate().quaternion_wxyz
                velocity = tuple(float(x) for x in quat_to_matrix(q_rot) @ np.array(v))
        self.vehicle.feed_external_vision(
            position, quaternion_wxyz=quaternion, velocity_ned=velocity,
            stamp_s=self._stamp(msg.time_usec),
        )
        self._counters["rx.vision.fused"] += 1
        self.last_vision_s = float(self.vehicle.time_s)
