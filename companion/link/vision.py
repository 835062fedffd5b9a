"""Mocap forwarding: the motion-capture sample to the autopilot, as PX4's EKF2 fuses it.

What the companion forwards is the *sensor's* sample, never its own fused estimate: that
estimate is built from PX4's ATTITUDE and HIGHRES_IMU, so forwarding it would make EKF2 fuse
its own attitude back as vision. UAL and MAVROS (``vision_pose``) forward the raw pose the same
way. :meth:`VisionForwarder.forward_mocap` sends each new sample as VISION_POSITION_ESTIMATE
(PX4 ``mavlink_receiver.cpp``, ``handle_message_vision_position_estimate``: position in
LOCAL_NED, attitude as roll/pitch/yaw, ``usec`` the capture time), at most ``rate_hz`` a second.

:meth:`VisionForwarder.send_pose` (ODOMETRY, with velocity) is kept for a source that measures
velocity too (a VIO camera); the control loop does not use it.

EKF2 fuses ODOMETRY only with ``estimator_type`` MAV_ESTIMATOR_TYPE_VISION (2) (MOCAP is not
fused), the pose in ``frame_id`` MAV_FRAME_LOCAL_NED (1) and the velocity in ``child_frame_id``
MAV_FRAME_BODY_FRD (12), at 30 to 50 Hz. :class:`VisionForwarder` builds that message and limits
the rate: call :meth:`VisionForwarder.send_pose` as often as you like (every control step), it
sends at most ``rate_hz`` (30 Hz) messages a second.

``time_usec`` is the pose's own time (the mocap capture time on the sim clock, in µs), so EKF2 can
place the sample on its delayed horizon (EKF2_EV_DELAY).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

from aerial_interfaces.frames import quat_to_euler_zyx, quat_to_matrix
from companion.link._mav import mavlink
from companion.link.connection import MavlinkConnection

__all__ = ["VisionForwarder", "pose_covariance_upper_triangle"]


def pose_covariance_upper_triangle(position_var_m2: float, angle_var_rad2: float) -> list[float]:
    """The 21-element upper-right triangle of a 6x6 diagonal covariance (x, y, z, roll, pitch,
    yaw), row-major, as ODOMETRY carries it: diagonal indices 0, 6, 11, 15, 18, 20."""
    cov = [0.0] * 21
    for i in (0, 6, 11):
        cov[i] = float(position_var_m2)
    for i in (15, 18, 20):
        cov[i] = float(angle_var_rad2)
    return cov


class VisionForwarder:
    """Rate-limited ODOMETRY sender (see the module docstring).

    Args:
        rate_hz: maximum send rate [Hz] (30; EKF2 wants 30 to 50).
        position_std_m, velocity_std_m_s, angle_std_rad: 1-sigma uncertainties sent in the
            covariances (EKF2 uses them when EKF2_EV_NOISE_MD is 0).
    """

    def __init__(
        self,
        connection: MavlinkConnection,
        *,
        rate_hz: float = 30.0,
        position_std_m: float = 0.01,
        velocity_std_m_s: float = 0.05,
        angle_std_rad: float = 0.02,
        time_source: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 1.0 <= rate_hz <= 100.0:
            raise ValueError(f"vision rate_hz must be in [1, 100] Hz (EKF2 wants 30-50), got {rate_hz}")
        for name, v in (("position_std_m", position_std_m), ("velocity_std_m_s", velocity_std_m_s),
                        ("angle_std_rad", angle_std_rad)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v}")
        self.connection = connection
        self.rate_hz = float(rate_hz)
        self.time_source = time_source  # the rate limit's clock (the loop's: sim time in a simulation)
        self._pose_cov = pose_covariance_upper_triangle(position_std_m**2, angle_std_rad**2)
        vv = velocity_std_m_s**2
        self._vel_cov = pose_covariance_upper_triangle(vv, angle_std_rad**2)
        self._lock = threading.Lock()
        self._last_send_wall: float | None = None
        self.sent_count = 0
        self.skipped_count = 0
        self.refused_count = 0
        self.reset_counter = 0
        #: ``seq`` of the newest mocap sample forwarded (:meth:`forward_mocap`), None before one
        self.last_forwarded_seq: int | None = None

    def mark_reset(self) -> None:
        """Tell EKF2 the pose jumped (re-initialised estimate): increments ``reset_counter``."""
        self.reset_counter = (self.reset_counter + 1) % 256

    def _rate_allows(self) -> bool:
        now = self.time_source()
        with self._lock:
            if self._last_send_wall is not None and now - self._last_send_wall < 1.0 / self.rate_hz:
                self.skipped_count += 1
                return False
            self._last_send_wall = now
        return True

    def forward_mocap(
        self,
        seq: int,
        stamp_s: float,
        position_ned: Sequence[float],
        quaternion_wxyz: Sequence[float],
    ) -> bool:
        """Forward one motion-capture sample as VISION_POSITION_ESTIMATE unless it is not newer
        than the last one forwarded, or one went out less than 1/rate_hz ago. Returns True if sent.

        Args:
            seq: the sample's ``seq`` on ``{ns}/mocap/pose`` (only a newer one is forwarded).
            stamp_s: its capture time [s, sim clock], sent as ``usec``.
            position_ned: body origin in LOCAL_NED [m], as captured.
            quaternion_wxyz: attitude of body FRD in NED, as captured (sent as Z-Y-X Euler angles).
        """
        if self.last_forwarded_seq is not None and seq <= self.last_forwarded_seq:
            return False
        p = np.asarray(position_ned, dtype=float).reshape(-1)
        q = np.asarray(quaternion_wxyz, dtype=float).reshape(-1)
        if (p.shape != (3,) or q.shape != (4,) or not math.isfinite(stamp_s) or stamp_s < 0
                or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)))
                or not 0.5 < np.linalg.norm(q) < 1.5):
            self.refused_count += 1
            return False
        if not self._rate_allows():
            return False
        self.last_forwarded_seq = int(seq)
        roll_rad, pitch_rad, yaw_rad = quat_to_euler_zyx(q / np.linalg.norm(q))
        conn = self.connection
        msg = conn.mav.vision_position_estimate_encode(
            int(round(stamp_s * 1e6)),
            float(p[0]), float(p[1]), float(p[2]),
            float(roll_rad), float(pitch_rad), float(yaw_rad),
            self._pose_cov,
            self.reset_counter,
        )
        if conn.send(msg):
            self.sent_count += 1
            return True
        return False

    def send_pose(
        self,
        time_s: float,
        position_ned: Sequence[float],
        quaternion_wxyz: Sequence[float],
        velocity_ned: Sequence[float],
        angular_velocity_frd_rad_s: Sequence[float],
        *,
        quality_percent: int = 100,
    ) -> bool:
        """Send ODOMETRY now unless one went out less than 1/rate_hz ago. Returns True if sent.

        Args:
            time_s: time of the pose [s] (sim clock), sent as ``time_usec``.
            position_ned: body origin in LOCAL_NED [m].
            quaternion_wxyz: attitude of body FRD in NED.
            velocity_ned: velocity in NED [m/s]; rotated into body FRD for ``child_frame_id``.
            angular_velocity_frd_rad_s: body rates [rad/s].
            quality_percent: 0..100 (ODOMETRY.quality; 0 unknown).
        """
        p = np.asarray(position_ned, dtype=float).reshape(-1)
        q = np.asarray(quaternion_wxyz, dtype=float).reshape(-1)
        v = np.asarray(velocity_ned, dtype=float).reshape(-1)
        w = np.asarray(angular_velocity_frd_rad_s, dtype=float).reshape(-1)
        if (p.shape != (3,) or q.shape != (4,) or v.shape != (3,) or w.shape != (3,)
                or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and np.all(np.isfinite(v))
                        and np.all(np.isfinite(w)) and math.isfinite(time_s))
                or not 0.5 < np.linalg.norm(q) < 1.5):
            self.refused_count += 1
            return False
        if not self._rate_allows():
            return False
        q = q / np.linalg.norm(q)
        v_body = quat_to_matrix(q).T @ v
        conn = self.connection
        msg = conn.mav.odometry_encode(
            max(0, int(round(time_s * 1e6))),
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_BODY_FRD,
            float(p[0]), float(p[1]), float(p[2]),
            [float(x) for x in q],
            float(v_body[0]), float(v_body[1]), float(v_body[2]),
            float(w[0]), float(w[1]), float(w[2]),
            self._pose_cov, self._vel_cov,
            self.reset_counter,
            mavlink.MAV_ESTIMATOR_TYPE_VISION,
            int(max(0, min(100, quality_percent))),
        )
        if conn.send(msg):
            self.sent_count += 1
            return True
        return False
