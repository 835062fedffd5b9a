"""The vehicle's telemetry, decoded into typed, thread-safe snapshots with receive time stamps.

:class:`Telemetry` subscribes to a :class:`~companion.link.connection.MavlinkConnection` and keeps
the latest of each message below; :meth:`Telemetry.snapshot` returns all of them at once (frozen
dataclasses, safe to hand to another thread). Every record has ``received_s``, the connection's
``time_source`` time when the frame arrived.

* HEARTBEAT -> :class:`Heartbeat` (custom_mode, base_mode, PX4 mode name, armed, system_status);
* ATTITUDE -> :class:`Attitude` (roll, pitch, yaw [rad] and their rates [rad/s], ZYX Euler, NED/FRD);
* HIGHRES_IMU -> :class:`Imu` (specific force [m/s^2] and angular rate [rad/s] in body FRD);
* LOCAL_POSITION_NED -> :class:`LocalPosition` (position [m] and velocity [m/s] in NED);
* EXTENDED_SYS_STATE -> :class:`ExtendedSysState` (landed state by name);
* HIL_STATE_QUATERNION -> :class:`GroundTruth` (the simulator's truth: position_ned [m] relative to
  the local origin, velocity_ned [m/s], quaternion_wxyz). Position needs the geodetic origin of the
  local frame: GPS_GLOBAL_ORIGIN if the vehicle sends it, else HOME_POSITION (its lat/lon/alt and
  local x/y/z), else one given with :meth:`Telemetry.set_global_origin`;
* SYS_STATUS -> :class:`SysStatus` (sensor health bits; ``prearm_ok`` is MAVSDK's ``is_armable``:
  the MAV_SYS_STATUS_PREARM_CHECK health bit);
* SYSTEM_TIME -> :class:`SystemTime`; STATUSTEXT -> :class:`StatusText` (the last 200 kept).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from aerial_interfaces.px4_modes import mode_name
from companion.link._mav import mavlink
from companion.link.connection import MavlinkConnection

__all__ = [
    "Attitude",
    "ExtendedSysState",
    "GroundTruth",
    "Heartbeat",
    "Imu",
    "LocalPosition",
    "StatusText",
    "SysStatus",
    "SystemTime",
    "Telemetry",
    "TelemetrySnapshot",
    "StatusTextAssembler",
    "global_to_local_ned",
]

Vec3 = tuple[float, float, float]
EARTH_RADIUS_M = 6371000.0  # the sphere PX4's map projection uses

_LANDED_STATES = {
    0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING",
}
_SYSTEM_STATUS = {
    0: "UNINIT", 1: "BOOT", 2: "CALIBRATING", 3: "STANDBY", 4: "ACTIVE", 5: "CRITICAL",
    6: "EMERGENCY", 7: "POWEROFF", 8: "FLIGHT_TERMINATION",
}
_SEVERITIES = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")


@dataclass(frozen=True)
class Heartbeat:
    custom_mode: int
    base_mode: int
    mode: str  #: PX4's name of custom_mode (px4_modes)
    armed: bool
    system_status: int
    system_status_name: str
    received_s: float


@dataclass(frozen=True)
class Attitude:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rollspeed_rad_s: float
    pitchspeed_rad_s: float
    yawspeed_rad_s: float
    time_boot_ms: int
    received_s: float


@dataclass(frozen=True)
class Imu:
    accel_frd_m_s2: Vec3  #: specific force (gravity included: about (0, 0, -9.81) at rest)
    gyro_frd_rad_s: Vec3
    time_usec: int
    received_s: float


@dataclass(frozen=True)
class LocalPosition:
    position_ned: Vec3
    velocity_ned: Vec3
    time_boot_ms: int
    received_s: float


@dataclass(frozen=True)
class ExtendedSysState:
    landed_state: str  #: UNDEFINED, ON_GROUND, IN_AIR, TAKEOFF, LANDING
    received_s: float


@dataclass(frozen=True)
class GroundTruth:
    position_ned: Vec3 | None  #: None until the local frame's geodetic origin is known
    velocity_ned: Vec3
    quaternion_wxyz: tuple[float, float, float, float]
    angular_velocity_frd_rad_s: Vec3
    lat_deg: float
    lon_deg: float
    alt_m: float
    time_usec: int
    received_s: float


@dataclass(frozen=True)
class SysStatus:
    sensors_present: int
    sensors_enabled: int
    sensors_health: int
    prearm_ok: bool  #: the vehicle's preflight checks pass (it would arm)
    battery_voltage_v: float | None
    battery_remaining_percent: int | None
    received_s: float


@dataclass(frozen=True)
class SystemTime:
    time_unix_usec: int
    time_boot_ms: int
    received_s: float


@dataclass(frozen=True)
class StatusText:
    severity: int
    severity_name: str
    text: str
    received_s: float


@dataclass(frozen=True)
class TelemetrySnapshot:
    """The latest of everything; a field is None until its message has been received."""

    heartbeat: Heartbeat | None
    attitude: Attitude | None
    imu: Imu | None
    local_position: LocalPosition | None
    extended_sys_state: ExtendedSysState | None
    ground_truth: GroundTruth | None
    system_time: SystemTime | None
    sys_status: SysStatus | None
    statustexts: tuple[StatusText, ...]


def global_to_local_ned(
    lat_deg: float, lon_deg: float, alt_m: float, origin: tuple[float, float, float]
) -> Vec3:
    """Geodetic (lat [deg], lon [deg], alt [m] AMSL) -> local NED [m] around ``origin``
    (lat, lon, alt), with the azimuthal equidistant projection PX4's map projection uses."""
    lat0, lon0 = math.radians(origin[0]), math.radians(origin[1])
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    d_lon = lon - lon0
    arg = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(d_lon)
    c = math.acos(max(-1.0, min(1.0, arg)))
    k = 1.0 if abs(c) < 1e-12 else c / math.sin(c)
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(d_lon))
    east = k * math.cos(lat) * math.sin(d_lon)
    return (north * EARTH_RADIUS_M, east * EARTH_RADIUS_M, -(alt_m - origin[2]))


def _all_finite(record: Any) -> bool:
    """True when every float of a telemetry record (and of its tuples) is finite."""
    for v in vars(record).values():
        if isinstance(v, float) and not math.isfinite(v):
            return False
        if isinstance(v, tuple) and any(isinstance(x, float) and not math.isfinite(x) for x in v):
            return False
    return True


class StatusTextAssembler:
    """Reassembles MAVLink 2 chunked STATUSTEXT: chunks share a non-zero ``id`` and count up in
    ``chunk_seq``; the text ends with the first chunk shorter than 50 characters. ``feed``
    returns the complete text, or None while chunks are missing."""

    def __init__(self) -> None:
        self._pending: dict[int, list[str]] = {}

    @staticmethod
    def _text(msg: Any) -> str:
        raw = msg.text
        text = raw if isinstance(raw, str) else bytes(raw).decode("utf-8", "replace")
        return text.split("\x00", 1)[0]

    def feed(self, msg: Any) -> str | None:
        text = self._text(msg)
        chunk_id = int(getattr(msg, "id", 0) or 0)
        if chunk_id == 0:
            return text
        seq = int(getattr(msg, "chunk_seq", 0) or 0)
        parts = self._pending.setdefault(chunk_id, [])
        if seq != len(parts):  # a chunk was lost: give what we have, marked
            parts.append("...")
        parts.append(text)
        if len(text) < 50:
            del self._pending[chunk_id]
            return "".join(parts)
        if len(self._pending) > 16:  # never grow without bound on lost final chunks
            self._pending.pop(next(iter(self._pending)))
        return None


class Telemetry:
    """Latest telemetry of one vehicle (see the module docstring)."""

    def __init__(self, connection: MavlinkConnection, *, statustext_history: int = 200) -> None:
        self._lock = threading.Lock()
        self._latest: dict[str, Any] = {}
        self._non_finite: dict[str, int] = {}
        self._statustexts: deque[StatusText] = deque(maxlen=statustext_history)
        self._origin: tuple[float, float, float] | None = None
        self._origin_source = ""
        self._home_local_ned: Vec3 = (0.0, 0.0, 0.0)
        self._statustext_listeners: list[Callable[[StatusText], None]] = []
        self._assembler = StatusTextAssembler()
        self._connection = connection
        handlers = {
            "HEARTBEAT": self._on_heartbeat,
            "ATTITUDE": self._on_attitude,
            "HIGHRES_IMU": self._on_imu,
            "LOCAL_POSITION_NED": self._on_local_position,
            "EXTENDED_SYS_STATE": self._on_ext_state,
            "HIL_STATE_QUATERNION": self._on_hil_state,
            "SYSTEM_TIME": self._on_system_time,
            "SYS_STATUS": self._on_sys_status,
            "STATUSTEXT": self._on_statustext,
            "GPS_GLOBAL_ORIGIN": self._on_global_origin,
            "HOME_POSITION": self._on_home_position,
        }
        for name, handler in handlers.items():
            connection.subscribe(name, handler)

    # ------------------------------------------------------------------ API

    def snapshot(self) -> TelemetrySnapshot:
        with self._lock:
            g = self._latest.get
            return TelemetrySnapshot(
                heartbeat=g("HEARTBEAT"), attitude=g("ATTITUDE"), imu=g("HIGHRES_IMU"),
                local_position=g("LOCAL_POSITION_NED"), extended_sys_state=g("EXTENDED_SYS_STATE"),
                ground_truth=g("HIL_STATE_QUATERNION"), system_time=g("SYSTEM_TIME"),
                sys_status=g("SYS_STATUS"),
                statustexts=tuple(self._statustexts),
            )

    @property
    def heartbeat(self) -> Heartbeat | None:
        return self._latest.get("HEARTBEAT")

    @property
    def attitude(self) -> Attitude | None:
        return self._latest.get("ATTITUDE")

    @property
    def imu(self) -> Imu | None:
        return self._latest.get("HIGHRES_IMU")

    @property
    def local_position(self) -> LocalPosition | None:
        return self._latest.get("LOCAL_POSITION_NED")

    @property
    def sys_status(self) -> SysStatus | None:
        return self._latest.get("SYS_STATUS")

    @property
    def ground_truth(self) -> GroundTruth | None:
        return self._latest.get("HIL_STATE_QUATERNION")

    def statustexts(self) -> tuple[StatusText, ...]:
        with self._lock:
            return tuple(self._statustexts)

    def add_statustext_listener(self, listener: Callable[[StatusText], None]) -> None:
        """Called on the receive thread for every STATUSTEXT."""
        self._statustext_listeners.append(listener)

    def set_global_origin(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """Fix the geodetic origin of the local NED frame (for ground-truth positions)."""
        with self._lock:
            self._origin = (float(lat_deg), float(lon_deg), float(alt_m))
            self._origin_source = "user"
            self._home_local_ned = (0.0, 0.0, 0.0)

    @property
    def global_origin(self) -> tuple[float, float, float] | None:
        return self._origin

    # ------------------------------------------------------------------ handlers

    def _put(self, key: str, value: Any) -> None:
        if not _all_finite(value):
            # NaN or infinity in a measurement: dropped and counted, the last good record stays
            # (with its older received_s, so age checks see the gap). Issue 7, "Bad input".
            with self._lock:
                self._non_finite[key] = self._non_finite.get(key, 0) + 1
            return
        with self._lock:
            self._latest[key] = value

    def non_finite_dropped(self) -> dict[str, int]:
        """Messages dropped because a field was NaN or infinite, by message name."""
        with self._lock:
            return dict(self._non_finite)

    def _on_heartbeat(self, msg: Any, t: float) -> None:
        if self._connection.vehicle_ids != (msg.get_srcSystem(), msg.get_srcComponent()):
            return  # another component's heartbeat (camera, another companion...)
        self._put("HEARTBEAT", Heartbeat(
            custom_mode=int(msg.custom_mode), base_mode=int(msg.base_mode),
            mode=mode_name(msg.custom_mode),
            armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
            system_status=int(msg.system_status),
            system_status_name=_SYSTEM_STATUS.get(int(msg.system_status), str(msg.system_status)),
            received_s=t,
        ))

    def _on_attitude(self, msg: Any, t: float) -> None:
        self._put("ATTITUDE", Attitude(
            roll_rad=float(msg.roll), pitch_rad=float(msg.pitch), yaw_rad=float(msg.yaw),
            rollspeed_rad_s=float(msg.rollspeed), pitchspeed_rad_s=float(msg.pitchspeed),
            yawspeed_rad_s=float(msg.yawspeed), time_boot_ms=int(msg.time_boot_ms), received_s=t,
        ))

    def _on_imu(self, msg: Any, t: float) -> None:
        self._put("HIGHRES_IMU", Imu(
            accel_frd_m_s2=(float(msg.xacc), float(msg.yacc), float(msg.zacc)),
            gyro_frd_rad_s=(float(msg.xgyro), float(msg.ygyro), float(msg.zgyro)),
            time_usec=int(msg.time_usec), received_s=t,
        ))

    def _on_local_position(self, msg: Any, t: float) -> None:
        self._put("LOCAL_POSITION_NED", LocalPosition(
            position_ned=(float(msg.x), float(msg.y), float(msg.z)),
            velocity_ned=(float(msg.vx), float(msg.vy), float(msg.vz)),
            time_boot_ms=int(msg.time_boot_ms), received_s=t,
        ))

    def _on_ext_state(self, msg: Any, t: float) -> None:
        self._put("EXTENDED_SYS_STATE", ExtendedSysState(
            landed_state=_LANDED_STATES.get(int(msg.landed_state), str(msg.landed_state)), received_s=t,
        ))

    def _on_hil_state(self, msg: Any, t: float) -> None:
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        with self._lock:
            origin, home = self._origin, self._home_local_ned
        position = None
        if origin is not None:
            n, e, d = global_to_local_ned(lat, lon, alt, origin)
            position = (n + home[0], e + home[1], d + home[2])
        q = tuple(float(v) for v in msg.attitude_quaternion)
        self._put("HIL_STATE_QUATERNION", GroundTruth(
            position_ned=position,
            velocity_ned=(msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01),
            quaternion_wxyz=q,  # type: ignore[arg-type]
            angular_velocity_frd_rad_s=(float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed)),
            lat_deg=lat, lon_deg=lon, alt_m=alt, time_usec=int(msg.time_usec), received_s=t,
        ))

    def _on_system_time(self, msg: Any, t: float) -> None:
        self._put("SYSTEM_TIME", SystemTime(
            time_unix_usec=int(msg.time_unix_usec), time_boot_ms=int(msg.time_boot_ms), received_s=t,
        ))

    def _on_sys_status(self, msg: Any, t: float) -> None:
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        self._put("SYS_STATUS", SysStatus(
            sensors_present=int(msg.onboard_control_sensors_present),
            sensors_enabled=int(msg.onboard_control_sensors_enabled),
            sensors_health=int(msg.onboard_control_sensors_health),
            prearm_ok=bool(msg.onboard_control_sensors_health & prearm),
            battery_voltage_v=None if msg.voltage_battery == 0xFFFF else msg.voltage_battery / 1000.0,
            battery_remaining_percent=None if msg.battery_remaining < 0 else int(msg.battery_remaining),
            received_s=t,
        ))

    def _on_statustext(self, msg: Any, t: float) -> None:
        text = self._assembler.feed(msg)
        if text is None:
            return
        sev = int(msg.severity)
        st = StatusText(
            severity=sev, severity_name=_SEVERITIES[sev] if 0 <= sev < 8 else str(sev),
            text=text, received_s=t,
        )
        with self._lock:
            self._statustexts.append(st)
        for listener in list(self._statustext_listeners):
            listener(st)

    def _on_global_origin(self, msg: Any, t: float) -> None:
        with self._lock:
            if self._origin_source == "user":
                return
            self._origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            self._origin_source = "GPS_GLOBAL_ORIGIN"
            self._home_local_ned = (0.0, 0.0, 0.0)

    def _on_home_position(self, msg: Any, t: float) -> None:
        with self._lock:
            if self._origin_source in ("user", "GPS_GLOBAL_ORIGIN"):
                return
            self._origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            self._origin_source = "HOME_POSITION"
            self._home_local_ned = (float(msg.x), float(msg.y), float(msg.z))
