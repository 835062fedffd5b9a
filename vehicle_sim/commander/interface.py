"""What the commander takes and gives: setpoints in, replies and flight setpoints out.

PX4 passes these as uORB messages (``vehicle_command_ack``, ``offboard_control_mode`` +
``trajectory_setpoint`` / ``vehicle_attitude_setpoint``, ``vehicle_local_position``); here they
are plain dataclasses. MAV_RESULT and MAV_SEVERITY carry MAVLink's numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

from vehicle_sim.errors import VehicleSimError

__all__ = [
    "MavResult",
    "Reply",
    "OffboardSetpoint",
    "AttitudeSetpoint",
    "FlightSetpoint",
    "VehicleState",
    "SetpointError",
    "SEVERITY_CRITICAL",
    "SEVERITY_ERROR",
    "SEVERITY_WARNING",
    "SEVERITY_INFO",
]

# MAV_SEVERITY of a STATUSTEXT.
SEVERITY_CRITICAL = 2
SEVERITY_ERROR = 3
SEVERITY_WARNING = 4
SEVERITY_INFO = 6

NAN = float("nan")


class MavResult(IntEnum):
    """MAV_RESULT of a COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


class SetpointError(VehicleSimError, ValueError):
    """An offboard setpoint the commander refuses; the message names the field."""


@dataclass
class Reply:
    """The answer to a command: its MAV_RESULT and the STATUSTEXTs PX4 would send with it.

    statustexts: (MAV_SEVERITY, text) pairs, text in PX4's words.
    """

    result: MavResult
    statustexts: list[tuple[int, str]] = field(default_factory=list)


@dataclass
class OffboardSetpoint:
    """A SET_POSITION_TARGET_LOCAL_NED setpoint in LOCAL_NED, with PX4's semantics.

    Each of position_ned [m], velocity_ned [m/s], acceleration_ned [m/s^2] is None (ignored) or a
    3-tuple whose items are floats or None (that axis ignored, as a type_mask bit). yaw_rad and
    yaw_rate_rad_s are None when ignored (both None: hold the current heading). Position with
    velocity and/or acceleration: those are feed-forwards. Non-finite numbers are refused.
    """

    position_ned: tuple | None = None
    velocity_ned: tuple | None = None
    acceleration_ned: tuple | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None


@dataclass
class AttitudeSetpoint:
    """A SET_ATTITUDE_TARGET setpoint.

    quaternion_wxyz: attitude of body FRD in NED, or None (ignored). body_rates_frd: (p, q, r)
    [rad/s] or None; an item may be None (that rate ignored). thrust: collective thrust 0..1.
    """

    quaternion_wxyz: tuple | None = None
    body_rates_frd: tuple | None = None
    thrust: float = 0.0


@dataclass
class FlightSetpoint:
    """What the commander asks of the controllers (internal to the simulator).

    kind: 'off' (motors stopped), 'idle' (armed on the ground, motors at idle), 'position'
    (pos/vel/acc NED with NaN = uncontrolled, yaw/yawspeed NaN = uncontrolled, velocity limits),
    'attitude' (q_d or None, rates with NaN items or None, thrust).
    """

    kind: str = "off"
    pos: tuple = (NAN, NAN, NAN)
    vel: tuple = (NAN, NAN, NAN)
    acc: tuple = (NAN, NAN, NAN)
    yaw: float = NAN
    yawspeed: float = NAN
    vel_max_xy: float | None = None
    vel_max_up: float | None = None
    vel_max_dn: float | None = None
    q_d: tuple | None = None
    rates: tuple | None = None
    thrust: float = 0.0


@dataclass
class VehicleState:
    """What the commander sees of the vehicle at each update (estimate, not truth)."""

    time_s: float
    position_ned: tuple
    velocity_ned: tuple
    yaw_rad: float
    thrust: float  # collective thrust setpoint of the last control step [0..1]
    battery_remaining: float


def finite_vec(name: str, v: tuple | None, n: int, allow_none_items: bool = True) -> tuple:
    """Validate an optional vector; returns a tuple with NaN for ignored items.

    Raises SetpointError naming the field (and item) for a wrong length, a non-number or a
    non-finite value.
    """
    if v is None:
        return (NAN,) * n
    try:
        items = list(v)
    except TypeError:
        raise SetpointError(f"{name}: expected {n} numbers, got {v!r}") from None
    if len(items) != n:
        raise SetpointError(f"{name}: expected {n} numbers, got {len(items)}")
    out = []
    for i, x in enumerate(items):
        if x is None and allow_none_items:
            out.append(NAN)
            continue
        try:
            f = float(x)
        except (TypeError, ValueError):
            raise SetpointError(f"{name}[{i}]: not a number ({x!r})") from None
        if not math.isfinite(f):
            raise SetpointError(f"{name}[{i}]: non-finite value {x!r}")
        out.append(f)
    return tuple(out)


def finite_scalar(name: str, x: float | None) -> float:
    """Validate an optional number (None -> NaN, ignored); SetpointError if not finite."""
    if x is None:
        return NAN
    try:
        f = float(x)
    except (TypeError, ValueError):
        raise SetpointError(f"{name}: not a number ({x!r})") from None
    if not math.isfinite(f):
        raise SetpointError(f"{name}: non-finite value {x!r}")
    return f
