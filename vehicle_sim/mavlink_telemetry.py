"""Telemetry messages the simulated PX4 streams, built from :class:`VehicleSim` state.

:class:`TelemetryBuilder` turns the vehicle's estimate, truth, IMU, battery and commander state
into pymavlink message objects (encode only; the links pack and send them). Every time field is
simulation time (``time_boot_ms`` is sim milliseconds), so a client sees the sim clock at any
``--speed``.

Default stream rates per link follow PX4's ``mavlink`` module: the onboard (API) link uses PX4's
``onboard`` mode rates (PX4-NOTES.md), the GCS link approximately PX4's ``normal`` mode.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from vehicle_sim.commander import MAIN_MODE_OFFBOARD, AttitudeSetpoint, OffboardSetpoint
from vehicle_sim.sensors import world_to_body

M = mavlink

#: Earth radius PX4's map projection uses [m].
EARTH_RADIUS_M = 6371000.0
GRAVITY_M_S2 = 9.80665
#: PX4 SITL's default home (Zurich): latitude [deg], longitude [deg], altitude AMSL [m].
PX4_SITL_ORIGIN = (47.397742, 8.545594, 488.0)
#: Battery capacity [mAh] (Table 3: 6S 7000 mAh) for BATTERY_STATUS current_consumed.
BATTERY_CAPACITY_MAH = 7000.0
#: PX4 v1.15.0 release, encoded as PX4 does (major << 24 | minor << 16 | patch << 8 | 255).
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)

# SYS_STATUS sensor bits.
_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_AHRS
)
_CONTROLLERS = (
    M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)

# Message ids used as stream keys.
HEARTBEAT = M.MAVLINK_MSG_ID_HEARTBEAT
SYS_STATUS = M.MAVLINK_MSG_ID_SYS_STATUS
SYSTEM_TIME = M.MAVLINK_MSG_ID_SYSTEM_TIME
ATTITUDE = M.MAVLINK_MSG_ID_ATTITUDE
ATTITUDE_QUATERNION = M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
LOCAL_POSITION_NED = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
GLOBAL_POSITION_INT = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
ATTITUDE_TARGET = M.MAVLINK_MSG_ID_ATTITUDE_TARGET
POSITION_TARGET_LOCAL_NED = M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
VFR_HUD = M.MAVLINK_MSG_ID_VFR_HUD
HIGHRES_IMU = M.MAVLINK_MSG_ID_HIGHRES_IMU
TIMESYNC = M.MAVLINK_MSG_ID_TIMESYNC
HIL_STATE_QUATERNION = M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
ALTITUDE = M.MAVLINK_MSG_ID_ALTITUDE
BATTERY_STATUS = M.MAVLINK_MSG_ID_BATTERY_STATUS
AUTOPILOT_VERSION = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
ESTIMATOR_STATUS = M.MAVLINK_MSG_ID_ESTIMATOR_STATUS
HOME_POSITION = M.MAVLINK_MSG_ID_HOME_POSITION
EXTENDED_SYS_STATE = M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
ODOMETRY = M.MAVLINK_MSG_ID_ODOMETRY

#: PX4 ``onboard`` mode default rates [Hz] (the API/offboard link, udp 14540).
ONBOARD_RATES_HZ: dict[int, float] = {
    HEARTBEAT: 1.0,
    TIMESYNC: 10.0,
    HIGHRES_IMU: 50.0,
    LOCAL_POSITION_NED: 30.0,
    ATTITUDE: 100.0,
    ATTITUDE_QUATERNION: 50.0,
    ODOMETRY: 30.0,
    ALTITUDE: 10.0,
    GLOBAL_POSITION_INT: 50.0,
    HOME_POSITION: 0.5,
    EXTENDED_SYS_STATE: 5.0,
    SYS_STATUS: 5.0,
    BATTERY_STATUS: 0.5,
    SYSTEM_TIME: 1.0,
    POSITION_TARGET_LOCAL_NED: 10.0,
    ATTITUDE_TARGET: 10.0,
    ESTIMATOR_STATUS: 1.0,
    HIL_STATE_QUATERNION: 10.0,  # not streamed by PX4; the simulator's ground truth
}

#: Approximately PX4 ``normal`` mode default rates [Hz] (the GCS link, udp 14550).
GCS_RATES_HZ: dict[int, float] = {
    HEARTBEAT: 1.0,
    SYS_STATUS: 1.0,
    EXTENDED_SYS_STATE: 1.0,
    ATTITUDE: 15.0,
    GLOBAL_POSITION_INT: 5.0,
    LOCAL_POSITION_NED: 1.0,
    HOME_POSITION: 0.5,
    BATTERY_STATUS: 0.5,
    SYSTEM_TIME: 1.0,
    ALTITUDE: 1.0,
    VFR_HUD: 4.0,
    POSITION_TARGET_LOCAL_NED: 1.5,
    ATTITUDE_TARGET: 2.0,
    ESTIMATOR_STATUS: 0.5,
}

#: Messages that can be streamed (SET_MESSAGE_INTERVAL) or requested (REQUEST_MESSAGE).
STREAMABLE = frozenset(ONBOARD_RATES_HZ) | frozenset(GCS_RATES_HZ) | {VFR_HUD}
REQUEST_ONLY = frozenset({AUTOPILOT_VERSION})


def ned_to_global(
    origin: tuple[float, float, float], position_ned: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Local NED [m] -> (latitude_deg, longitude_deg, altitude_amsl_m), azimuthal equidistant
    projection about ``origin`` (lat_deg, lon_deg, alt_m), the projection PX4's MapProjection uses.
    """
    lat0 = math.radians(origin[0])
    lon0 = math.radians(origin[1])
    x_rad = position_ned[0] / EARTH_RADIUS_M
    y_rad = position_ned[1] / EARTH_RADIUS_M
    c = math.hypot(x_rad, y_rad)
    if c > 0.0:
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x_rad * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(
            y_rad * sin_c, c * math.cos(lat0) * cos_c - x_rad * math.sin(lat0) * sin_c
        )
    else:
        lat, lon = lat0, lon0
    return math.degrees(lat), math.degrees(lon), origin[2] - position_ned[2]


def int32_as_float(value: int) -> float:
    """PX4's bytewise parameter encoding: the int32 bits reinterpreted as the float field."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def float_as_int32(value: float) -> int:
    """Inverse of :func:`int32_as_float`."""
    return struct.unpack("<i", struct.pack("<f", float(value)))[0]


def _unit_quat(q: tuple) -> tuple[float, float, float, float]:
    """q / |q| in plain floats (NaN for a zero quaternion, as numpy's 0/0)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z) or math.nan
    return w / n, x / n, y / n, z / n


def _euler_zyx(q: tuple) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] ZYX of q (FRD in NED), as PX4's ATTITUDE: the operations of
    aerial_interfaces.frames.quat_to_euler_zyx in plain floats (bit-identical, no numpy)."""
    w, x, y, z = _unit_quat(q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _world_to_body(q: tuple, v: tuple) -> tuple[float, float, float]:
    """R(q)^T v for a quaternion that may be off unit length: :func:`sensors.world_to_body` of
    the normalised quaternion."""
    return world_to_body(_unit_quat(q), (float(v[0]), float(v[1]), float(v[2])))


# ODOMETRY covariances (upper triangles, row-major): pose 1e-4 m^2 / 1e-5 rad^2, velocity
# 1e-3 (m/s)^2 / 1e-4 (rad/s)^2 on the diagonal entries 0, 6, 11, 15, 18, 20
_POSE_COV = [0.0] * 21
_VEL_COV = [0.0] * 21
for _i in (0, 6, 11):
    _POSE_COV[_i] = 1e-4
    _VEL_COV[_i] = 1e-3
for _i in (15, 18, 20):
    _POSE_COV[_i] = 1e-5
    _VEL_COV[_i] = 1e-4
del _i


def _clamp_int(v: float, lo: int, hi: int) -> int:
    if not math.isfinite(v):
        return lo
    return int(max(lo, min(hi, round(v))))


@dataclass
class LastSetpoints:
    """The latest accepted offboard setpoints, echoed as POSITION_TARGET_LOCAL_NED /
    ATTITUDE_TARGET (with the type_mask they arrived with)."""

    position: OffboardSetpoint | None = None
    position_type_mask: int = 0
    attitude: AttitudeSetpoint | None = None
    attitude_type_mask: int = 0


class TelemetryBuilder:
    """Builds the telemetry messages of one simulated vehicle.

    Args:
        vehicle: the :class:`vehicle_sim.vehicle.VehicleSim`.
        origin: (latitude_deg, longitude_deg, altitude_amsl_m) of the local NED origin.
        unix_epoch_at_start_s: wall-clock UNIX time [s] that sim time 0 maps to (SYSTEM_TIME).
        uid: AUTOPILOT_VERSION uid.
    """

    def __init__(
        self,
        vehicle,  # VehicleSim (not imported for typing to keep this module light)
        *,
        origin: tuple[float, float, float] = PX4_SITL_ORIGIN,
        unix_epoch_at_start_s: float = 0.0,
        uid: int = 1,
    ) -> None:
        self.vehicle = vehicle
        self.origin = origin
        self.unix_epoch_at_start_s = unix_epoch_at_start_s
        self.uid = uid
        self.setpoints = LastSetpoints()
        self.load_permille = 0
        self.vision_fresh = False
        self.build_errors = 0
        self._builders = {
            HEARTBEAT: self.heartbeat,
            SYS_STATUS: self.sys_status,
            SYSTEM_TIME: self.system_time,
            ATTITUDE: self.attitude,
            ATTITUDE_QUATERNION: self.attitude_quaternion,
            LOCAL_POSITION_NED: self.local_position_ned,
            GLOBAL_POSITION_INT: self.global_position_int,
            ATTITUDE_TARGET: self.attitude_target,
            POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
            VFR_HUD: self.vfr_hud,
            HIGHRES_IMU: self.highres_imu,
            TIMESYNC: self.timesync_request,
            HIL_STATE_QUATERNION: self.hil_state_quaternion,
            ALTITUDE: self.altitude,
            BATTERY_STATUS: self.battery_status,
            AUTOPILOT_VERSION: self.autopilot_version,
            ESTIMATOR_STATUS: self.estimator_status,
            HOME_POSITION: self.home_position,
            EXTENDED_SYS_STATE: self.extended_sys_state,
            ODOMETRY: self.odometry,
        }

    def can_build(self, msg_id: int) -> bool:
        return msg_id in self._builders

    def build(self, msg_id: int) -> mavlink.MAVLink_message | None:
        """The message ``msg_id`` for the current state, or None if there is nothing to send."""
        builder = self._builders.get(msg_id)
        if builder is None:
            return None
        try:
            return builder()
        except Exception:  # a malformed state value must not stop the telemetry loop
            self.build_errors += 1
            return None

    # ---------------------------------------------------------------- helpers
    @property
    def _t(self) -> float:
        return float(self.vehicle.time_s)

    def _boot_ms(self) -> int:
        return int(self._t * 1000.0) & 0xFFFFFFFF

    def _usec(self) -> int:
        return int(self._t * 1e6)

    # ---------------------------------------------------------------- messages
    def heartbeat(self) -> mavlink.MAVLink_message:
        c = self.vehicle.commander
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_HEXAROTOR,
            M.MAV_AUTOPILOT_PX4,
            int(c.base_mode) & 0xFF,
            int(c.custom_mode) & 0xFFFFFFFF,
            int(c.system_status) & 0xFF,
            3,
        )

    def sys_status(self) -> mavlink.MAVLink_message:
        c = self.vehicle.commander
        bat = self.vehicle.battery
        params = self.vehicle.params
        present = _SENSORS | _CONTROLLERS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
        enabled = _SENSORS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
        health = _SENSORS | _CONTROLLERS
        if self.vision_fresh:
            present |= M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
            enabled |= M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
            health |= M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        if c.armed:
            enabled |= _CONTROLLERS
        if bat.remaining > float(params.get("BAT_LOW_THR")):
            health |= M.MAV_SYS_STATUS_SENSOR_BATTERY
        # PX4 sets the pre-arm bit healthy when the arming checks (incl. the mode's) pass.
        if not c.preflight_failures():
            health |= M.MAV_SYS_STATUS_PREARM_CHECK
        return M.MAVLink_sys_status_message(
            present,
            enabled,
            health,
            _clamp_int(self.load_permille, 0, 1000),
            _clamp_int(bat.voltage_v * 1000.0, 0, 65535),
            _clamp_int(bat.current_a * 100.0, -1, 32767),
            _clamp_int(bat.remaining * 100.0, 0, 100),
            0, 0, 0, 0, 0, 0, 0, 0, 0,
        )

    def system_time(self) -> mavlink.MAVLink_message:
        unix_us = int((self.unix_epoch_at_start_s + self._t) * 1e6)
        return M.MAVLink_system_time_message(unix_us, self._boot_ms())

    def attitude(self) -> mavlink.MAVLink_message:
        est = self.vehicle.estimate()
        roll, pitch, yaw = _euler_zyx(est.quaternion_wxyz)
        p, q, r = est.angular_velocity_frd
        return M.MAVLink_attitude_message(self._boot_ms(), roll, pitch, yaw, p, q, r)

    def attitude_quaternion(self) -> mavlink.MAVLink_message:
        est = self.vehicle.estimate()
        w, x, y, z = est.quaternion_wxyz
        p, q, r = est.angular_velocity_frd
        return M.MAVLink_attitude_quaternion_message(
            self._boot_ms(), w, x, y, z, p, q, r, [0.0, 0.0, 0.0, 0.0]
        )

    def local_position_ned(self) -> mavlink.MAVLink_message:
        est = self.vehicle.estimate()
        x, y, z = est.position_ned
        vx, vy, vz = est.velocity_ned
        return M.MAVLink_local_position_ned_message(self._boot_ms(), x, y, z, vx, vy, vz)

    def global_position_int(self) -> mavlink.MAVLink_message:
        est = self.vehicle.estimate()
        lat, lon, alt = ned_to_global(self.origin, est.position_ned)
        home_z = self.vehicle.home_position_ned[2]
        vx, vy, vz = est.velocity_ned
        _, _, yaw = _euler_zyx(est.quaternion_wxyz)
        hdg = _clamp_int(math.degrees(yaw) % 360.0 * 100.0, 0, 35999)
        return M.MAVLink_global_position_int_message(
            self._boot_ms(),
            _clamp_int(lat * 1e7, -900000000, 900000000),
            _clamp_int(lon * 1e7, -1800000000, 1800000000),
            _clamp_int(alt * 1000.0, -(2**31), 2**31 - 1),
            _clamp_int((home_z - est.position_ned[2]) * 1000.0, -(2**31), 2**31 - 1),
            _clamp_int(vx * 100.0, -32768, 32767),
            _clamp_int(vy * 100.0, -32768, 32767),
            _clamp_int(vz * 100.0, -32768, 32767),
            hdg,
        )

    def home_position(self) -> mavlink.MAVLink_message:
        home = tuple(float(v) for v in self.vehicle.home_position_ned)
        lat, lon, alt = ned_to_global(self.origin, home)
        return M.MAVLink_home_position_message(
            _clamp_int(lat * 1e7, -900000000, 900000000),
            _clamp_int(lon * 1e7, -1800000000, 1800000000),
            _clamp_int(alt * 1000.0, -(2**31), 2**31 - 1),
            home[0], home[1], home[2],
            [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0,
            self._usec(),
        )

    def highres_imu(self) -> mavlink.MAVLink_message:
        imu = self.vehicle.imu()
        ax, ay, az = imu.accel_frd
        gx, gy, gz = imu.gyro_frd
        mx, my, mz = imu.mag_frd
        return M.MAVLink_highres_imu_message(
            self._usec(), ax, ay, az, gx, gy, gz, mx, my, mz,
            imu.abs_pressure_hpa, 0.0, imu.pressure_alt_m, imu.temperature_c, 0x1FFF, 0,
        )

    def odometry(self) -> mavlink.MAVLink_message:
        est = self.vehicle.estimate()
        q = est.quaternion_wxyz
        v_body = _world_to_body(q, est.velocity_ned)
        p, qq, r = est.angular_velocity_frd
        return M.MAVLink_odometry_message(
            self._usec(),
            M.MAV_FRAME_LOCAL_NED,
            M.MAV_FRAME_BODY_FRD,
            *est.position_ned,
            list(q),
            float(v_body[0]), float(v_body[1]), float(v_body[2]),
            p, qq, r,
            list(_POSE_COV),
            list(_VEL_COV),
            0,
            M.MAV_ESTIMATOR_TYPE_AUTOPILOT,
            100,
        )

    def altitude(self) -> mavlink.MAVLink_message:
        est = self.vehicle.estimate()
        imu = self.vehicle.imu()
        local = -float(est.position_ned[2])
        relative = float(self.vehicle.home_position_ned[2]) - float(est.position_ned[2])
        return M.MAVLink_altitude_message(
            self._usec(), imu.pressure_alt_m, self.origin[2] + local, local, relative, local, local
        )

    def battery_status(self) -> mavlink.MAVLink_message:
        bat = self.vehicle.battery
        params = self.vehicle.params
        if bat.remaining <= float(params.get("BAT_CRIT_THR")):
            charge = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif bat.remaining <= float(params.get("BAT_LOW_THR")):
            charge = M.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            charge = M.MAV_BATTERY_CHARGE_STATE_OK
        voltages = [_clamp_int(bat.voltage_v * 1000.0, 0, 65534)] + [65535] * 9
        return M.MAVLink_battery_status_message(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            32767,
            voltages,
            _clamp_int(bat.current_a * 100.0, -1, 32767),
            _clamp_int((1.0 - bat.remaining) * BATTERY_CAPACITY_MAH, 0, 2**31 - 1),
            -1,
            _clamp_int(bat.remaining * 100.0, 0, 100),
            0,
            charge,
            [0, 0, 0, 0],
            0,
            0,
        )

    def extended_sys_state(self) -> mavlink.MAVLink_message:
        return M.MAVLink_extended_sys_state_message(
            M.MAV_VTOL_STATE_UNDEFINED, int(self.vehicle.commander.landed_state) & 0xFF
        )

    def estimator_status(self) -> mavlink.MAVLink_message:
        flags = (
            M.ESTIMATOR_ATTITUDE
            | M.ESTIMATOR_VELOCITY_HORIZ
            | M.ESTIMATOR_VELOCITY_VERT
            | M.ESTIMATOR_POS_HORIZ_REL
            | M.ESTIMATOR_POS_HORIZ_ABS
            | M.ESTIMATOR_POS_VERT_ABS
            | M.ESTIMATOR_PRED_POS_HORIZ_REL
            | M.ESTIMATOR_PRED_POS_HORIZ_ABS
        )
        return M.MAVLink_estimator_status_message(
            self._usec(), flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.05, 0.05
        )

    def timesync_request(self) -> mavlink.MAVLink_message:
        return M.MAVLink_timesync_message(0, int(self._t * 1e9))

    def hil_state_quaternion(self) -> mavlink.MAVLink_message:
        tr = self.vehicle.truth()
        lat, lon, alt = ned_to_global(self.origin, tr.position_ned)
        # Specific force in body FRD (what an ideal accelerometer reads) [mG].
        a = tr.acceleration_ned
        f_body = _world_to_body(tr.quaternion_wxyz,
                                (a[0] - 0.0, a[1] - 0.0, a[2] - GRAVITY_M_S2))
        mg = [f / GRAVITY_M_S2 * 1000.0 for f in f_body]
        vx, vy, vz = tr.velocity_ned
        speed_cm_s = _clamp_int(math.sqrt(vx * vx + vy * vy + vz * vz) * 100.0, 0, 65535)
        p, q, r = tr.angular_velocity_frd
        return M.MAVLink_hil_state_quaternion_message(
            self._usec(),
            list(tr.quaternion_wxyz),
            p, q, r,
            _clamp_int(lat * 1e7, -900000000, 900000000),
            _clamp_int(lon * 1e7, -1800000000, 1800000000),
            _clamp_int(alt * 1000.0, -(2**31), 2**31 - 1),
            _clamp_int(vx * 100.0, -32768, 32767),
            _clamp_int(vy * 100.0, -32768, 32767),
            _clamp_int(vz * 100.0, -32768, 32767),
            speed_cm_s,
            speed_cm_s,
            _clamp_int(mg[0], -32768, 32767),
            _clamp_int(mg[1], -32768, 32767),
            _clamp_int(mg[2], -32768, 32767),
        )

    def vfr_hud(self) -> mavlink.MAVLink_message:
        est = self.vehicle.estimate()
        vx, vy, vz = est.velocity_ned
        ground = math.hypot(vx, vy)
        _, _, yaw = _euler_zyx(est.quaternion_wxyz)
        motors = self.vehicle.motor_outputs
        throttle = _clamp_int(100.0 * sum(motors) / max(1, len(motors)), 0, 100)
        alt = self.origin[2] - float(est.position_ned[2])
        return M.MAVLink_vfr_hud_message(
            ground, ground, _clamp_int(math.degrees(yaw) % 360.0, 0, 359), throttle, alt, -vz
        )

    def position_target_local_ned(self) -> mavlink.MAVLink_message | None:
        sp = self.setpoints.position
        if sp is None or self.vehicle.commander.main_mode != MAIN_MODE_OFFBOARD:
            return None  # the echo of the offboard setpoint being flown

        def axis(v: tuple | None, i: int) -> float:
            if v is None or v[i] is None:
                return 0.0
            return float(v[i])

        p, v, a = sp.position_ned, sp.velocity_ned, sp.acceleration_ned
        return M.MAVLink_position_target_local_ned_message(
            self._boot_ms(),
            M.MAV_FRAME_LOCAL_NED,
            self.setpoints.position_type_mask & 0xFFFF,
            axis(p, 0), axis(p, 1), axis(p, 2),
            axis(v, 0), axis(v, 1), axis(v, 2),
            axis(a, 0), axis(a, 1), axis(a, 2),
            0.0 if sp.yaw_rad is None else float(sp.yaw_rad),
            0.0 if sp.yaw_rate_rad_s is None else float(sp.yaw_rate_rad_s),
        )

    def attitude_target(self) -> mavlink.MAVLink_message | None:
        sp = self.setpoints.attitude
        if sp is None or self.vehicle.commander.main_mode != MAIN_MODE_OFFBOARD:
            return None
        q = list(sp.quaternion_wxyz) if sp.quaternion_wxyz is not None else [1.0, 0.0, 0.0, 0.0]
        rates = [0.0 if (sp.body_rates_frd is None or r is None) else float(r)
                 for r in (sp.body_rates_frd or (None, None, None))]
        return M.MAVLink_attitude_target_message(
            self._boot_ms(), self.setpoints.attitude_type_mask & 0xFF, q,
            rates[0], rates[1], rates[2], float(sp.thrust),
        )

    def autopilot_version(self) -> mavlink.MAVLink_message:
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES,
            FLIGHT_SW_VERSION,
            FLIGHT_SW_VERSION,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            self.uid,
            [0] * 18,
        )
