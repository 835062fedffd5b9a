"""The arm bus: joint names, limits (from the URDF), the home pose and the three payloads.

Key expressions come from :class:`aerial_interfaces.bus.Keys` (``{ns}/arms/{side}/command``,
``{ns}/arms/{side}/state``, ``{ns}/arms/info``); this module defines what travels on them. Every
payload is a JSON object (see docs/interfaces.md, section "Arm bus", for every field and its unit):

* :class:`ArmCommand` (companion -> servos): ``seq``, ``stamp`` [s], ``position`` [rad],
  optional ``velocity`` [rad/s] feed-forward;
* :class:`ArmState` (servos -> everyone): ``seq``, ``stamp`` [s], ``position`` [rad],
  ``velocity`` [rad/s], ``load`` [-1..1], ``reference`` [rad], ``status``
  (:class:`ArmStatus`: flags and counters);
* :class:`ArmInfo` (the ``{ns}/arms/info`` queryable): joint names, limits, servo parameters.

Joint order in every list, for both arms: shoulder pitch, shoulder roll, shoulder yaw, elbow pitch
(:data:`JOINT_NAMES`; the URDF joints are ``{side}_{name}``). The limits are read from
``aerial_interfaces/urdf/dual_arm.urdf``, the single source of truth for Table 2 of the paper.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType
from typing import Any

from aerial_interfaces.bus import (
    ARM_SIDES,
    DropReason,
    PayloadError,
    decode_json_object,
    encode_json,
)
from aerial_interfaces.description import UrdfError, dual_arm_urdf_path, urdf_joints

__all__ = [
    "ARM_SIDES",
    "HOME_POSITION_RAD",
    "JOINT_NAMES",
    "N_JOINTS",
    "REJECT_REASONS",
    "STATE_RATE_HZ",
    "WATCHDOG_TIMEOUT_S",
    "ArmCommand",
    "ArmInfo",
    "ArmState",
    "ArmStatus",
    "COUNTER_NAMES",
    "CommandRejected",
    "JointLimit",
    "as_joint_vector",
    "decode_command",
    "decode_info",
    "decode_state",
    "joint_limits",
    "urdf_joint_names",
]

JOINT_NAMES: tuple[str, ...] = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch")
"""Joint order of every position/velocity/load list on the arm bus (same for both arms)."""

N_JOINTS = len(JOINT_NAMES)

STATE_RATE_HZ = 100.0
"""Default publication rate of the joint states [Hz] (sim clock when there is one)."""

WATCHDOG_TIMEOUT_S = 0.2
"""No valid command for this long [s] and the servos hold their position (status.watchdog)."""

HOME_POSITION_RAD: Mapping[str, tuple[float, ...]] = MappingProxyType(
    {
        "left": (0.0, math.pi / 2, 0.0, 0.0),
        "right": (0.0, math.pi / 2, 0.0, 0.0),
    }
)
"""Take-off/landing pose per side [rad], in :data:`JOINT_NAMES` order.

Paper, section 6.2: "in the take-off and landing the arms rotate +-90 deg around the shoulder roll
joint". In the URDF positive shoulder roll is outward for both arms (the right roll axis is -x), so
+90 deg on both sides lifts each arm sideways, horizontal, clear of the landing gear and the
ground. The emulator's servos start here and hold it until commanded; the simulator uses it when no
emulator runs.
"""

REJECT_REASONS: tuple[str, ...] = ("malformed", "non_finite", "wrong_joint_count", "stale_seq")
"""Why a command is dropped; each has a counter in :class:`ArmStatus` (``counters``)."""


# --------------------------------------------------------------------------------------------
# Joint names and limits (URDF)
# --------------------------------------------------------------------------------------------


def urdf_joint_names(side: str) -> tuple[str, ...]:
    """URDF joint names of one arm, in bus order, e.g. ``left_shoulder_pitch``."""
    _check_side(side)
    return tuple(f"{side}_{name}" for name in JOINT_NAMES)


@dataclass(frozen=True)
class JointLimit:
    """Mechanical range and ratings of one joint, from the URDF ``<limit>`` element."""

    name: str
    """URDF joint name, e.g. ``left_elbow_pitch``."""
    lower_rad: float
    upper_rad: float
    velocity_rad_s: float
    """Maximum joint speed [rad/s]."""
    effort_nm: float
    """Maximum torque [N m]."""

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "lower_rad": self.lower_rad,
            "upper_rad": self.upper_rad,
            "velocity_rad_s": self.velocity_rad_s,
            "effort_nm": self.effort_nm,
        }


def _check_side(side: str) -> None:
    if side not in ARM_SIDES:
        raise ValueError(f"arm side {side!r} is not valid: use one of {', '.join(ARM_SIDES)}")


@lru_cache(maxsize=8)
def _limits_from_urdf(path: str) -> dict[str, tuple[JointLimit, ...]]:
    try:
        joints = {j.name: j for j in urdf_joints(path)}
    except UrdfError as exc:
        raise ValueError(str(exc)) from None
    out: dict[str, tuple[JointLimit, ...]] = {}
    for side in ARM_SIDES:
        limits = []
        for name in urdf_joint_names(side):
            joint = joints.get(name)
            if joint is None:
                raise ValueError(f"{path}: no joint named {name!r} (expected {urdf_joint_names(side)})")
            if not joint.has_limit:
                raise ValueError(f"{path}: joint {name!r} has no <limit> element")
            values = [joint.lower_rad, joint.upper_rad, joint.velocity_rad_s, joint.effort_nm]
            if not all(math.isfinite(v) for v in values) or values[0] >= values[1]:
                raise ValueError(f"{path}: joint {name!r} needs finite lower < upper, velocity, effort")
            limits.append(JointLimit(name, *values))
        out[side] = tuple(limits)
    return out


def joint_limits(side: str, urdf_path: str | Path | None = None) -> tuple[JointLimit, ...]:
    """Limits of the four joints of one arm, in bus order, parsed from the URDF (Table 2)."""
    _check_side(side)
    path = str(urdf_path) if urdf_path is not None else str(dual_arm_urdf_path())
    return _limits_from_urdf(path)[side]


# --------------------------------------------------------------------------------------------
# Command
# --------------------------------------------------------------------------------------------


class CommandRejected(PayloadError):
    """A command payload was dropped; ``reason`` is one of :data:`REJECT_REASONS` (the servos'
    ``status.counters``), ``drop_reason`` the :class:`aerial_interfaces.bus.DropReason` of the
    intake's drop counters (``stale_seq`` is not a payload fault: its ``drop_reason`` is
    ``bad_value``)."""

    def __init__(self, reason: str, message: str,
                 drop_reason: DropReason | str = DropReason.BAD_VALUE) -> None:
        super().__init__(message, drop_reason)
        self.reason = reason


def _finite_list(obj: dict[str, Any], name: str, key: str, length: int) -> tuple[float, ...]:
    value = obj.get(name)
    # the common case in one pass: a list of `length` floats or integers (no bool), all finite
    # (their sum is finite only then, or when it overflows: that case goes the long way too)
    if type(value) is list and len(value) == length and all(type(v) is float or type(v) is int for v in value):
        values = tuple(map(float, value))
        if math.isfinite(sum(values)):
            return values
    if not isinstance(value, list):
        raise CommandRejected("malformed", f"{key}: field {name!r} must be a list of {length} numbers, got {value!r}",
                              DropReason.WRONG_TYPE if name in obj else DropReason.MISSING_FIELD)
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise CommandRejected("malformed", f"{key}: field {name!r}[{i}] must be a number, got {v!r}",
                                  DropReason.WRONG_TYPE)
    values = tuple(float(v) for v in value)
    bad = [i for i, v in enumerate(values) if not math.isfinite(v)]
    if bad:
        raise CommandRejected("non_finite", f"{key}: field {name!r}[{bad[0]}] must be finite, got {values[bad[0]]!r}",
                              DropReason.NON_FINITE)
    if len(values) != length:
        raise CommandRejected(
            "wrong_joint_count",
            f"{key}: field {name!r} has {len(values)} values, expected {length} ({', '.join(JOINT_NAMES)})",
            DropReason.BAD_VALUE,
        )
    return values


def _refuse(rejected: bool, servo_reason: str, msg: str, drop_reason: DropReason) -> PayloadError:
    """The error to raise: a :class:`CommandRejected` (a command) or a :class:`PayloadError`."""
    return CommandRejected(servo_reason, msg, drop_reason) if rejected else PayloadError(msg, drop_reason)


def _seq(obj: dict[str, Any], key: str, rejected: bool) -> int:
    seq = obj.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
        msg = f"{key}: field 'seq' must be a non-negative integer, got {seq!r}"
        drop = (DropReason.MISSING_FIELD if "seq" not in obj
                else DropReason.BAD_VALUE if isinstance(seq, int) and not isinstance(seq, bool)
                else DropReason.WRONG_TYPE)
        raise _refuse(rejected, "malformed", msg, drop)
    return seq


def _stamp(obj: dict[str, Any], key: str, rejected: bool) -> float:
    value = obj.get("stamp")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        msg = f"{key}: field 'stamp' must be a number of seconds, got {value!r}"
        drop = DropReason.MISSING_FIELD if "stamp" not in obj else DropReason.WRONG_TYPE
        raise _refuse(rejected, "malformed", msg, drop)
    value = float(value)
    if not math.isfinite(value):
        msg = f"{key}: field 'stamp' must be finite, got {value!r}"
        raise _refuse(rejected, "non_finite", msg, DropReason.NON_FINITE)
    return value


@dataclass(frozen=True)
class ArmCommand:
    """Joint references for one arm (companion -> servos).

    ``position_rad`` and ``velocity_rad_s`` are in :data:`JOINT_NAMES` order; the velocity is an
    optional feed-forward (``None``: zero). ``seq`` must increase from one command to the next;
    ``stamp_s`` is the sender's clock time [s] (sim time when a sim clock runs).
    """

    seq: int
    stamp_s: float
    position_rad: tuple[float, ...]
    velocity_rad_s: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.seq, bool) or not isinstance(self.seq, int) or self.seq < 0:
            raise ValueError(f"ArmCommand.seq must be a non-negative integer, got {self.seq!r}")
        if not math.isfinite(self.stamp_s):
            raise ValueError(f"ArmCommand.stamp_s must be finite, got {self.stamp_s!r}")
        for name, vec in (("position_rad", self.position_rad), ("velocity_rad_s", self.velocity_rad_s)):
            if vec is None:
                continue
            if len(vec) != N_JOINTS:
                raise ValueError(f"ArmCommand.{name} must have {N_JOINTS} values ({', '.join(JOINT_NAMES)}), got {len(vec)}")
            if not all(math.isfinite(float(v)) for v in vec):
                raise ValueError(f"ArmCommand.{name} must be finite, got {tuple(vec)!r}")
        object.__setattr__(self, "position_rad", tuple(float(v) for v in self.position_rad))
        if self.velocity_rad_s is not None:
            object.__setattr__(self, "velocity_rad_s", tuple(float(v) for v in self.velocity_rad_s))

    def to_json(self) -> dict[str, Any]:
        obj: dict[str, Any] = {"seq": self.seq, "stamp": self.stamp_s, "position": list(self.position_rad)}
        if self.velocity_rad_s is not None:
            obj["velocity"] = list(self.velocity_rad_s)
        return obj

    def encode(self) -> bytes:
        return encode_json(self.to_json())


def decode_command(payload: bytes | bytearray | memoryview, key: str = "command") -> ArmCommand:
    """Decode and validate a command, or raise :class:`CommandRejected` with its reason.

    NaN and Infinity literals (anywhere in the payload) are ``non_finite``; a list
    of the wrong length is ``wrong_joint_count``; anything else that is not a valid command is
    ``malformed``. Sequence staleness is the receiver's business (it knows the last ``seq``).
    """
    try:
        obj = decode_json_object(payload, key)
    except PayloadError as exc:
        # a NaN or Infinity literal is the servos' non_finite; every other payload fault malformed
        servo_reason = "non_finite" if exc.drop_reason is DropReason.NON_FINITE else "malformed"
        raise CommandRejected(servo_reason, str(exc), exc.drop_reason) from exc
    seq = _seq(obj, key, rejected=True)
    stamp = _stamp(obj, key, rejected=True)
    position = _finite_list(obj, "position", key, N_JOINTS)
    velocity = None
    if obj.get("velocity") is not None:
        velocity = _finite_list(obj, "velocity", key, N_JOINTS)
    return ArmCommand(seq, stamp, position, velocity)


# --------------------------------------------------------------------------------------------
# State
# --------------------------------------------------------------------------------------------

COUNTER_NAMES: tuple[str, ...] = ("accepted", *REJECT_REASONS, "clamped")
"""Counters of ``status.counters``: commands accepted, dropped per reason, clamped at a stop."""


@dataclass(frozen=True)
class ArmStatus:
    """The ``status`` object of a state: what the servos are doing and what they dropped."""

    mode: str
    """``"track"`` (following commands) or ``"hold"`` (holding position: watchdog or never commanded)."""
    watchdog: bool
    """True when no valid command arrived for :data:`WATCHDOG_TIMEOUT_S`: the servos hold."""
    clamped: tuple[bool, ...]
    """Per joint: the command being applied was outside the stops (or speed) and was clamped."""
    at_stop: tuple[bool, ...]
    """Per joint: the joint rests on a mechanical stop."""
    counters: Mapping[str, int]
    """Cumulative counts, keys :data:`COUNTER_NAMES`."""
    clock: str = "wall"
    """``"sim"`` when stepping on the simulator's ``{ns}/clock``, else ``"wall"``."""
    last_command_seq: int | None = None
    """``seq`` of the command being applied (after the transport latency), None before the first."""
    command_age_s: float | None = None
    """Time since the last valid command was received [s], None before the first."""
    last_error: str | None = None
    """Message of the last dropped command (names the field), None if none was dropped."""

    def to_json(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "watchdog": self.watchdog,
            "clamped": list(self.clamped),
            "at_stop": list(self.at_stop),
            "counters": dict(self.counters),
            "clock": self.clock,
            "last_command_seq": self.last_command_seq,
            "command_age_s": self.command_age_s,
            "last_error": self.last_error,
        }


@dataclass(frozen=True)
class ArmState:
    """Measured joint state of one arm (servos -> companion and simulator).

    ``stamp_s`` is the measurement time on the emulator's clock (sim time when a sim clock runs,
    else the host's monotonic clock) [s]; ``position_rad`` is the encoder reading (quantized);
    ``velocity_rad_s`` the servo's speed reading; ``load`` the signed fraction of the maximum
    torque the servo is applying (-1..1); ``reference_rad`` the position reference being
    tracked (the clamped command, or the hold position).
    """

    seq: int
    stamp_s: float
    position_rad: tuple[float, ...]
    velocity_rad_s: tuple[float, ...]
    load: tuple[float, ...]
    reference_rad: tuple[float, ...]
    status: ArmStatus
    side: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "seq": self.seq,
            "stamp": self.stamp_s,
            "side": self.side,
            "joint_names": list(JOINT_NAMES),
            "position": list(self.position_rad),
            "velocity": list(self.velocity_rad_s),
            "load": list(self.load),
            "reference": list(self.reference_rad),
            "status": self.status.to_json(),
        }

    def encode(self) -> bytes:
        return encode_json(self.to_json())


def _vector(obj: dict[str, Any], name: str, key: str) -> tuple[float, ...]:
    try:
        return _finite_list(obj, name, key, N_JOINTS)
    except CommandRejected as exc:
        raise PayloadError(str(exc), exc.drop_reason) from None


def _bool_list(obj: dict[str, Any], name: str, key: str) -> tuple[bool, ...]:
    value = obj.get(name)
    if not isinstance(value, list) or len(value) != N_JOINTS or not all(isinstance(v, bool) for v in value):
        raise PayloadError(f"{key}: field 'status.{name}' must be a list of {N_JOINTS} booleans, got {value!r}",
                           _kind(obj, name, list, value))
    return tuple(value)


def _kind(obj: Mapping[str, Any], name: str, types: type | tuple[type, ...], value: Any) -> DropReason:
    """The drop reason of field ``name`` whose ``value`` was refused: missing, of a type other than
    ``types`` (bool is no number), or a value of the right type that the field does not allow."""
    if name not in obj:
        return DropReason.MISSING_FIELD
    if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        return DropReason.WRONG_TYPE
    return DropReason.BAD_VALUE if isinstance(value, types) else DropReason.WRONG_TYPE


def _decode_status(obj: Any, key: str) -> ArmStatus:
    if not isinstance(obj, dict):
        raise PayloadError(f"{key}: field 'status' must be an object, got {obj!r}",
                           DropReason.MISSING_FIELD if obj is None else DropReason.WRONG_TYPE)
    mode = obj.get("mode")
    if mode not in ("track", "hold"):
        raise PayloadError(f"{key}: field 'status.mode' must be 'track' or 'hold', got {mode!r}",
                           _kind(obj, "mode", str, mode))
    watchdog = obj.get("watchdog")
    if not isinstance(watchdog, bool):
        raise PayloadError(f"{key}: field 'status.watchdog' must be a boolean, got {watchdog!r}",
                           _kind(obj, "watchdog", bool, watchdog))
    counters = obj.get("counters")
    if not isinstance(counters, dict) or not all(
        isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in counters.values()
    ):
        raise PayloadError(f"{key}: field 'status.counters' must map names to non-negative integers, got {counters!r}",
                           DropReason.MISSING_FIELD if "counters" not in obj
                           else DropReason.WRONG_TYPE if not isinstance(counters, dict)
                           or not all(isinstance(v, int) and not isinstance(v, bool) for v in counters.values())
                           else DropReason.BAD_VALUE)
    clock = obj.get("clock", "wall")
    if clock not in ("sim", "wall"):
        raise PayloadError(f"{key}: field 'status.clock' must be 'sim' or 'wall', got {clock!r}",
                           _kind(obj, "clock", str, clock))
    last_seq = obj.get("last_command_seq")
    if last_seq is not None and (isinstance(last_seq, bool) or not isinstance(last_seq, int)):
        raise PayloadError(f"{key}: field 'status.last_command_seq' must be an integer or null, got {last_seq!r}",
                           DropReason.WRONG_TYPE)
    age = obj.get("command_age_s")
    if age is not None and (isinstance(age, bool) or not isinstance(age, (int, float)) or not math.isfinite(age)):
        raise PayloadError(f"{key}: field 'status.command_age_s' must be a number or null, got {age!r}",
                           DropReason.NON_FINITE if isinstance(age, float) else DropReason.WRONG_TYPE)
    last_error = obj.get("last_error")
    if last_error is not None and not isinstance(last_error, str):
        raise PayloadError(f"{key}: field 'status.last_error' must be a string or null, got {last_error!r}",
                           DropReason.WRONG_TYPE)
    return ArmStatus(
        mode=mode,
        watchdog=watchdog,
        clamped=_bool_list(obj, "clamped", key),
        at_stop=_bool_list(obj, "at_stop", key),
        counters=MappingProxyType(dict(counters)),
        clock=clock,
        last_command_seq=last_seq,
        command_age_s=None if age is None else float(age),
        last_error=last_error,
    )


def decode_state(payload: bytes | bytearray | memoryview, key: str = "state") -> ArmState:
    """Decode and validate a joint state, or raise :class:`aerial_interfaces.bus.PayloadError` naming the field."""
    obj = decode_json_object(payload, key)
    seq = _seq(obj, key, rejected=False)
    stamp = _stamp(obj, key, rejected=False)
    side = obj.get("side", "")
    if not isinstance(side, str):
        raise PayloadError(f"{key}: field 'side' must be a string, got {side!r}", DropReason.WRONG_TYPE)
    position = _vector(obj, "position", key)
    velocity = _vector(obj, "velocity", key)
    load = _vector(obj, "load", key)
    reference = _vector(obj, "reference", key) if "reference" in obj else position
    status = _decode_status(obj.get("status"), key)
    return ArmState(seq, stamp, position, velocity, load, reference, status, side)


# --------------------------------------------------------------------------------------------
# Info (queryable)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ArmInfo:
    """Answer of the ``{ns}/arms/info`` queryable."""

    namespace: str
    joint_names: Mapping[str, tuple[str, ...]]
    """URDF joint names per side, in bus order."""
    limits: Mapping[str, tuple[JointLimit, ...]]
    servo: Mapping[str, Any]
    """Servo model parameters (see :class:`arms.servo.ServoParams`), with their units in the keys."""
    rate_hz: float
    watchdog_timeout_s: float
    home_position_rad: Mapping[str, tuple[float, ...]]
    clock: str = "wall"
    faults: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "namespace": self.namespace,
            "joint_order": list(JOINT_NAMES),
            "joint_names": {s: list(v) for s, v in self.joint_names.items()},
            "limits": {s: [lim.to_json() for lim in v] for s, v in self.limits.items()},
            "servo": dict(self.servo),
            "rate_hz": self.rate_hz,
            "watchdog_timeout_s": self.watchdog_timeout_s,
            "home_position_rad": {s: list(v) for s, v in self.home_position_rad.items()},
            "clock": self.clock,
            "faults": dict(self.faults),
        }

    def encode(self) -> bytes:
        return encode_json(self.to_json())


def decode_info(payload: bytes | bytearray | memoryview, key: str = "info") -> ArmInfo:
    """Decode the info answer, or raise :class:`aerial_interfaces.bus.PayloadError`."""
    obj = decode_json_object(payload, key)
    try:
        limits = {
            side: tuple(
                JointLimit(
                    str(d["name"]), float(d["lower_rad"]), float(d["upper_rad"]),
                    float(d["velocity_rad_s"]), float(d["effort_nm"]),
                )
                for d in obj["limits"][side]
            )
            for side in ARM_SIDES
        }
        return ArmInfo(
            namespace=str(obj["namespace"]),
            joint_names={side: tuple(obj["joint_names"][side]) for side in ARM_SIDES},
            limits=limits,
            servo=dict(obj["servo"]),
            rate_hz=float(obj["rate_hz"]),
            watchdog_timeout_s=float(obj["watchdog_timeout_s"]),
            home_position_rad={side: tuple(float(v) for v in obj["home_position_rad"][side]) for side in ARM_SIDES},
            clock=str(obj.get("clock", "wall")),
            faults=dict(obj.get("faults", {})),
        )
    except KeyError as exc:
        raise PayloadError(f"{key}: info payload is missing a field ({exc!r})", DropReason.MISSING_FIELD) from exc
    except TypeError as exc:
        raise PayloadError(f"{key}: info payload has a field of the wrong type ({exc!r})",
                           DropReason.WRONG_TYPE) from exc
    except ValueError as exc:
        raise PayloadError(f"{key}: info payload has a bad field ({exc!r})", DropReason.BAD_VALUE) from exc


def as_joint_vector(values: Sequence[float], name: str) -> tuple[float, ...]:
    """Check a 4-vector of finite floats (raises ValueError naming ``name``)."""
    if len(values) != N_JOINTS:
        raise ValueError(f"{name} must have {N_JOINTS} values ({', '.join(JOINT_NAMES)}), got {len(values)}")
    out = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be finite, got {out!r}")
    return out
