"""The MAVLink link to the autopilot (pymavlink, MAVLink 2).

* :mod:`~companion.link.url`: MAVSDK-style connection URLs;
* :mod:`~companion.link.connection`: the connection, its receive thread, our heartbeat and
  link-loss detection;
* :mod:`~companion.link.telemetry`: decoded telemetry snapshots;
* :mod:`~companion.link.commands`: COMMAND_LONG/ACK with retries and typed errors, modes;
* :mod:`~aerial_interfaces.px4_modes`: PX4 custom_mode <-> names;
* :mod:`~companion.link.offboard`: the SET_POSITION_TARGET_LOCAL_NED keep-alive stream;
* :mod:`~companion.link.vision`: the motion-capture sample to EKF2 (VISION_POSITION_ESTIMATE);
* :mod:`~companion.link.vehicle`: :class:`VehicleLink`, all of the above together.
"""

from aerial_interfaces.px4_modes import UnknownModeError, custom_mode_of, mode_name
from companion.link.commands import (
    CommandDenied,
    CommandError,
    CommandFailed,
    Commands,
    CommandTemporarilyRejected,
    CommandTimeout,
    CommandUnsupported,
    ModeChangeTimeout,
    ParamError,
)
from companion.link.connection import (
    SIM_CLOCK_STALL_S,
    LinkError,
    LinkEvent,
    LinkState,
    LinkStats,
    LinkTimeout,
    MavlinkConnection,
    SigningConfig,
    SimClock,
    VehicleStamp,
)
from companion.link.offboard import (
    TYPE_MASK_POSITION_VELOCITY_YAW,
    TYPE_MASK_POSITION_YAW,
    OffboardStream,
    PositionSetpoint,
)
from companion.link.telemetry import Telemetry, TelemetrySnapshot
from companion.link.url import LinkUrl, LinkUrlError, parse_link_url
from companion.link.vehicle import VehicleLink
from companion.link.vision import VisionForwarder

__all__ = [
    "SIM_CLOCK_STALL_S",
    "SimClock",
    "VehicleStamp",
    "CommandDenied",
    "CommandError",
    "CommandFailed",
    "CommandTemporarilyRejected",
    "CommandTimeout",
    "CommandUnsupported",
    "Commands",
    "LinkError",
    "LinkEvent",
    "LinkState",
    "LinkStats",
    "LinkTimeout",
    "LinkUrl",
    "LinkUrlError",
    "MavlinkConnection",
    "ModeChangeTimeout",
    "OffboardStream",
    "ParamError",
    "PositionSetpoint",
    "SigningConfig",
    "TYPE_MASK_POSITION_VELOCITY_YAW",
    "TYPE_MASK_POSITION_YAW",
    "Telemetry",
    "TelemetrySnapshot",
    "UnknownModeError",
    "VehicleLink",
    "VisionForwarder",
    "custom_mode_of",
    "mode_name",
    "parse_link_url",
]
