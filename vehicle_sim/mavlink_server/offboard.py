"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET.

As PX4's ``mavlink_receiver.cpp`` (``handle_message_set_position_target_local_ned``,
``handle_message_set_attitude_target``): ignored fields (type_mask bits) become "not
controlled" and the control mode is inferred from what remains; frames LOCAL_NED and BODY_NED
(velocity rotated by yaw only, acceleration by the attitude, position ignored); anything else
"coordinate frame N unsupported". The setpoint goes to the commander
(:meth:`vehicle_sim.commander.Commander.offboard_setpoint`), which is also OFFBOARD's proof of
life.

Beyond PX4 (the simulator is stricter): a NaN or infinite value in any *used* field drops the
message (counted, and a STATUSTEXT at most once a second), so no non-finite number ever reaches
the controllers; an attitude quaternion of norm below 0.5, or a thrust outside [0, 1], is refused.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from aerial_interfaces.frames import quat_to_euler_zyx, quat_to_matrix
from vehicle_sim import mavlink_telemetry as tm
from vehicle_sim.commander import AttitudeSetpoint, MavResult, OffboardSetpoint
from vehicle_sim.mavlink_server.links import Link, addressed_to_us
from vehicle_sim.mavlink_server.reporting import Reporter

__all__ = ["OffboardHandler"]

M = mavlink

# SET_POSITION_TARGET_LOCAL_NED type_mask bits.
_X, _Y, _Z = 1, 2, 4
_VX, _VY, _VZ = 8, 16, 32
_AX, _AY, _AZ = 64, 128, 256
_FORCE = 512
_YAW, _YAW_RATE = 1024, 2048
# SET_ATTITUDE_TARGET type_mask bits.
_ROLL_RATE_IGN, _PITCH_RATE_IGN, _YAW_RATE_IGN = 1, 2, 4
_THRUST_BODY_SET, _THROTTLE_IGN, _ATTITUDE_IGN = 32, 64, 128


class OffboardHandler:
    """Turns offboard setpoint messages into commander setpoints.

    Args:
        vehicle: the simulated vehicle (its commander and estimate).
        telemetry: the telemetry builder (the accepted setpoint is echoed in
            POSITION_TARGET_LOCAL_NED / ATTITUDE_TARGET).
        reporter: counters and STATUSTEXTs.
    """

    def __init__(self, vehicle, telemetry: tm.TelemetryBuilder, reporter: Reporter) -> None:
        self.vehicle = vehicle
        self.telemetry = telemetry
        self._reporter = reporter
        self._counters = reporter.counters

    def _to_commander(self, sp: OffboardSetpoint | AttitudeSetpoint) -> bool:
        """Hand sp to the commander; False (counted, its words reported) if it refuses."""
        reply = self.vehicle.commander.offboard_setpoint(sp)
        if reply.result != MavResult.ACCEPTED:
            self._counters["rx.setpoint_rejected.commander"] += 1
            for severity, text in reply.statustexts:
                self._reporter.warn_limited(f"commander:{text}", text, severity)
            return False
        return True

    def on_set_position_target_local_ned(self, link: Link, msg, addr) -> None:
        what = "SET_POSITION_TARGET_LOCAL_NED"
        if not addressed_to_us(msg.target_system, msg.target_component):
            self._counters["rx.other_target"] += 1
            return
        mask = msg.type_mask
        values = {
            "x": (msg.x, _X), "y": (msg.y, _Y), "z": (msg.z, _Z),
            "vx": (msg.vx, _VX), "vy": (msg.vy, _VY), "vz": (msg.vz, _VZ),
            "afx": (msg.afx, _AX), "afy": (msg.afy, _AY), "afz": (msg.afz, _AZ),
            "yaw": (msg.yaw, _YAW), "yaw_rate": (msg.yaw_rate, _YAW_RATE),
        }
        frame = msg.coordinate_frame
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED):
            self._counters["rx.setpoint_rejected.frame"] += 1
            self._reporter.warn_limited(f"frame{frame}", f"{what} coordinate frame {frame} unsupported")
            return

        def used(*names: str) -> list[str]:
            return [n for n in names if not (mask & values[n][1])]

        check = used("vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")
        if frame == M.MAV_FRAME_LOCAL_NED:
            check += used("x", "y", "z")
        for n in check:
            if not math.isfinite(values[n][0]):
                self._reporter.drop_nonfinite(what, n)
                return

        def vec(names: tuple[str, str, str]) -> tuple | None:
            items = tuple(None if mask & values[n][1] else float(values[n][0]) for n in names)
            return None if all(v is None for v in items) else items

        position = vec(("x", "y", "z")) if frame == M.MAV_FRAME_LOCAL_NED else None
        velocity = vec(("vx", "vy", "vz"))
        acceleration = vec(("afx", "afy", "afz"))
        if frame == M.MAV_FRAME_BODY_NED:
            q = self.vehicle.estimate().quaternion_wxyz
            if velocity is not None and not (mask & (_VX | _VY | _VZ)):
                _, _, yaw = quat_to_euler_zyx(q)
                bx, by, bz = velocity
                cy, sy = math.cos(yaw), math.sin(yaw)
                velocity = (cy * bx - sy * by, sy * bx + cy * by, bz)
            elif velocity is not None:
                velocity = None  # PX4: a partly ignored body velocity is ignored entirely
            if acceleration is not None and not (mask & (_AX | _AY | _AZ)):
                acceleration = tuple(float(v) for v in quat_to_matrix(q) @ np.array(acceleration))
            elif acceleration is not None:
                acceleration = None
        if acceleration is not None and mask & _FORCE:
            self._counters["rx.setpoint_rejected.force"] += 1
            self._reporter.warn_limited("force", f"{what} force not supported")
            return
        if position is None and velocity is None and acceleration is None:
            self._counters["rx.setpoint_rejected.invalid"] += 1
            self._reporter.warn_limited("invalid", f"{what} invalid")
            return
        sp = OffboardSetpoint(
            position_ned=position,
            velocity_ned=velocity,
            acceleration_ned=acceleration,
            yaw_rad=None if mask & _YAW else float(msg.yaw),
            yaw_rate_rad_s=None if mask & _YAW_RATE else float(msg.yaw_rate),
        )
        if not self._to_commander(sp):
            return
        self._counters["rx.setpoints.position"] += 1
        self.telemetry.setpoints.position = sp
        self.telemetry.setpoints.position_type_mask = mask
        self.telemetry.setpoints.attitude = None  # the commander flies the latest kind only

    def on_set_attitude_target(self, link: Link, msg, addr) -> None:
        what = "SET_ATTITUDE_TARGET"
        if not addressed_to_us(msg.target_system, msg.target_component):
            self._counters["rx.other_target"] += 1
            return
        mask = msg.type_mask
        use_attitude = not (mask & _ATTITUDE_IGN)
        use_rates = not (mask & _ROLL_RATE_IGN) and not (mask & _PITCH_RATE_IGN)
        if not (use_attitude or use_rates):
            self._counters["rx.setpoint_rejected.invalid"] += 1  # PX4 ignores it silently
            return
        quaternion = None
        if use_attitude:
            q = [float(v) for v in msg.q]
            if not all(math.isfinite(v) for v in q):
                self._reporter.drop_nonfinite(what, "q")
                return
            norm = math.sqrt(sum(v * v for v in q))
            if norm < 0.5:
                self._counters["rx.setpoint_rejected.quaternion"] += 1
                self._reporter.warn_limited("attq", f"{what}: quaternion norm {norm:.3f} invalid")
                return
            quaternion = tuple(v / norm for v in q)
        rates = None
        if use_rates:
            r = [msg.body_roll_rate, msg.body_pitch_rate,
                 0.0 if mask & _YAW_RATE_IGN else msg.body_yaw_rate]
            if not all(math.isfinite(v) for v in r):
                self._reporter.drop_nonfinite(what, "body rates")
                return
            rates = tuple(float(v) for v in r)
        thrust_body = getattr(msg, "thrust_body", None)  # not in every dialect version
        if mask & _THRUST_BODY_SET and thrust_body is not None:
            tb = [float(v) for v in thrust_body]
            if not all(math.isfinite(v) for v in tb):
                self._reporter.drop_nonfinite(what, "thrust_body")
                return
            thrust = -tb[2]  # multicopter: thrust along -z body
        elif mask & _THROTTLE_IGN:
            thrust = 0.0
        else:
            thrust = float(msg.thrust)
            if not math.isfinite(thrust):
                self._reporter.drop_nonfinite(what, "thrust")
                return
        if not 0.0 <= thrust <= 1.0:
            self._counters["rx.setpoint_rejected.thrust"] += 1
            self._reporter.warn_limited("thrust", f"{what}: thrust {thrust:.3f} outside [0, 1]")
            return
        sp = AttitudeSetpoint(quaternion_wxyz=quaternion, body_rates_frd=rates, thrust=thrust)
        if not self._to_commander(sp):
            return
        self._counters["rx.setpoints.attitude"] += 1
        self.telemetry.setpoints.attitude = sp
        self.telemetry.setpoints.attitude_type_mask = mask
        self.telemetry.setpoints.position = None
