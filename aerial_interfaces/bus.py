"""Zenoh plumbing shared by the three processes: session options, key expressions, sim clock.

Every process (``companion``, ``vehicle-sim``, ``arms-emulator``) opens its session through
:func:`open_session` so the command-line options mean the same everywhere:

* ``--zenoh-listen ENDPOINT`` (repeatable): endpoints this process listens on;
* ``--zenoh-connect ENDPOINT`` (repeatable): endpoints it connects to (retried until reachable);
* ``--zenoh-config FILE``: a Zenoh JSON5 configuration file (TLS, access control, a router...);
  listen/connect options are applied on top of it;
* ``--namespace NAME``: the vehicle namespace that prefixes every key (default ``uav1``).

Multicast scouting is off unless the config file turns it on, so nothing leaves loopback by default.

Key expressions (all payloads are JSON objects; see docs/interfaces.md):

* ``{ns}/arms/{left,right}/command`` and ``.../state``: the arm bus, defined in :mod:`aerial_interfaces.arm_protocol`;
* ``{ns}/arms/info``: queryable with joint names, limits and servo parameters;
* ``{ns}/mocap/pose``: motion-capture samples published by the simulator's VICON emulator;
* ``{ns}/clock``: simulation time published by the simulator (absent on a real vehicle);
* ``{ns}/stats/{process}/intake_drops``: queryable of the payloads a process dropped, per intake
  and :class:`DropReason` (hostile or malformed input is dropped and counted, never fatal).
"""

from __future__ import annotations

import enum
import json
import math
import re
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import orjson
import zenoh

from aerial_interfaces.errors import InterfaceError

DEFAULT_NAMESPACE = "uav1"
DEFAULT_ARMS_ENDPOINT = "tcp/127.0.0.1:7447"
ARM_SIDES = ("left", "right")

_NAMESPACE_RE = re.compile(r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$")
_ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|unixsock-stream|ws)/.+")


class BusConfigError(InterfaceError, ValueError):
    """A Zenoh option (endpoint, namespace, config file) is invalid; the message says which."""


def validate_namespace(namespace: str) -> str:
    """Return ``namespace`` if it is a valid key prefix, else raise :class:`BusConfigError`."""
    if not _NAMESPACE_RE.match(namespace):
        raise BusConfigError(
            f"--namespace {namespace!r} is not valid: use letters, digits, '_' or '-', "
            "optionally separated by '/', e.g. 'uav1'"
        )
    return namespace


def validate_endpoint(endpoint: str, option: str) -> str:
    """Check a Zenoh endpoint such as ``tcp/127.0.0.1:7447``."""
    if not _ENDPOINT_RE.match(endpoint):
        raise BusConfigError(
            f"{option} {endpoint!r} is not a Zenoh endpoint: expected PROTO/ADDRESS, "
            "e.g. tcp/127.0.0.1:7447 (protocols: tcp, udp, tls, quic, ws, unixsock-stream)"
        )
    proto, address = endpoint.split("/", 1)
    if proto != "unixsock-stream":
        # HOST:PORT (HOST may be [IPv6]); Zenoh's ?metadata and #config suffixes are allowed.
        address = re.split(r"[?#]", address, maxsplit=1)[0]
        host, sep, port = address.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise BusConfigError(
                f"{option} {endpoint!r} is not a Zenoh endpoint: {proto}/ needs HOST:PORT with a "
                f"port 0..65535 (0: any free port), e.g. {proto}/127.0.0.1:7447"
            )
    return endpoint


@dataclass(frozen=True)
class Keys:
    """Every key expression of one vehicle namespace."""

    namespace: str = DEFAULT_NAMESPACE

    def arm_command(self, side: str) -> str:
        return f"{self.namespace}/arms/{side}/command"

    def arm_state(self, side: str) -> str:
        return f"{self.namespace}/arms/{side}/state"

    @property
    def arms_info(self) -> str:
        return f"{self.namespace}/arms/info"

    @property
    def mocap_pose(self) -> str:
        return f"{self.namespace}/mocap/pose"

    @property
    def clock(self) -> str:
        return f"{self.namespace}/clock"

    def clock_ack(self, peer: str) -> str:
        """Where a peer says how far it has processed the sim clock (lockstep, see :class:`Clock`)."""
        return f"{self.namespace}/clock/ack/{peer}"

    def intake_drops(self, process: str) -> str:
        """Queryable of a process's intake drop counters (:func:`declare_intake_drops_queryable`)."""
        return f"{self.namespace}/stats/{process}/intake_drops"


def build_config(
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """Build a Zenoh config: the file (if any), then the listen/connect endpoints, scouting off."""
    for ep in listen:
        validate_endpoint(ep, "--zenoh-listen")
    for ep in connect:
        validate_endpoint(ep, "--zenoh-connect")
    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise BusConfigError(f"--zenoh-config {str(path)!r}: no such file")
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own error type with a useful message
            raise BusConfigError(f"--zenoh-config {str(path)!r}: {exc}") from exc
        user_scouting = "scouting" in path.read_text()
    else:
        config = zenoh.Config()
        user_scouting = False
    config.insert_json5("mode", json.dumps("peer"))
    if not user_scouting:
        config.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    elif config_file is None or "listen" not in Path(config_file).read_text():
        # Zenoh's peer default listens on every interface (tcp/[::]:0): keep it on loopback.
        config.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
        # Keep retrying until the peer is there (e.g. the simulator started before the arms).
        config.insert_json5("connect/timeout_ms", "-1")
        config.insert_json5("connect/exit_on_failure", "false")
        if config_file is None or "retry" not in Path(config_file).read_text():
            # Reconnect to a peer that died and came back within 0.5 s (Zenoh's default backs
            # off to 4 s): issue 7, a Zenoh peer disappears and returns.
            config.insert_json5("connect/retry", json.dumps(
                {"period_init_ms": 250, "period_max_ms": 500, "period_increase_factor": 2}))
    return config


def open_session(
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | Path | None = None,
) -> zenoh.Session:
    """Open a Zenoh session with the project's options (see the module docstring)."""
    return zenoh.open(build_config(listen=listen, connect=connect, config_file=config_file))


# --------------------------------------------------------------------------------------------
# JSON payload helpers shared by every subscriber: a malformed payload is an exception with a
# message, never a crash of the subscriber thread.
# --------------------------------------------------------------------------------------------


class DropReason(enum.StrEnum):
    """Why a subscriber dropped a payload: one counter per intake per reason (:class:`IntakeDrops`).

    The payload-level reasons are judged by :func:`decode_json_object` before any field is read:
    ``too_large`` (over the byte cap, checked before anything else), ``empty``, ``not_utf8``,
    ``too_deep`` (arrays/objects nested beyond the parser's recursion limit, e.g. 5,000 deep),
    ``huge_number`` (an integer of more than 308 digits, or a number literal that overflows a
    double: 1e400, 400 digits with a fraction), ``non_finite`` (a ``NaN``, ``Infinity`` or
    ``-Infinity`` literal anywhere: JSON has none and no process sends one), ``not_json``
    (anything else the parser refuses: truncated, garbage) and ``not_object`` (valid JSON, not an
    object). The field-level reasons are judged by the payload's decoder: ``missing_field`` (a
    required field is absent), ``wrong_type`` (a field of the wrong JSON type: a string for a
    number, an object for a list) and ``bad_value`` (the right type, a value the field does not
    allow: a negative ``seq``, a list of the wrong length, an unknown mode).
    """

    TOO_LARGE = "too_large"
    EMPTY = "empty"
    NOT_UTF8 = "not_utf8"
    TOO_DEEP = "too_deep"
    HUGE_NUMBER = "huge_number"
    NON_FINITE = "non_finite"
    NOT_JSON = "not_json"
    NOT_OBJECT = "not_object"
    MISSING_FIELD = "missing_field"
    WRONG_TYPE = "wrong_type"
    BAD_VALUE = "bad_value"


#: Every drop reason, in :class:`DropReason` order (the keys of :meth:`IntakeDrops.snapshot`).
DROP_REASONS: tuple[str, ...] = tuple(r.value for r in DropReason)


class PayloadError(InterfaceError, ValueError):
    """A payload on the bus is malformed; the message names the key and the field,
    ``drop_reason`` (a :class:`DropReason`) the counter it is dropped under."""

    def __init__(self, message: str, drop_reason: DropReason | str = DropReason.BAD_VALUE) -> None:
        super().__init__(message)
        self.drop_reason = DropReason(drop_reason)


class IntakeDrops:
    """Payloads dropped per intake per reason, for one process (thread-safe).

    An *intake* is one subscription (or query) of a process, named without the namespace
    (``"arm_command"``, ``"clock"``, ``"mocap_pose"``...). The companion's intakes (its mocap
    and arm clients, its lockstep ticks) count in :data:`PROCESS_INTAKE_DROPS` unless given
    another; the arm emulator and the simulator server own one each. Each process reports its
    counts: ``arms-emulator`` on its exit ``stats`` line, ``vehicle-sim`` on its SIGUSR1 and
    exit ``stats`` lines, and all three on the queryable ``{ns}/stats/{process}/intake_drops``
    (:func:`declare_intake_drops_queryable`).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, dict[str, int]] = {}

    def count(self, intake: str, reason: DropReason | str) -> None:
        name = DropReason(reason).value
        with self._lock:
            per = self._counts.setdefault(intake, {})
            per[name] = per.get(name, 0) + 1

    def drop(self, intake: str, exc: Exception) -> None:
        """Count ``exc`` (a :class:`PayloadError`; anything else is ``bad_value``) for ``intake``."""
        self.count(intake, getattr(exc, "drop_reason", DropReason.BAD_VALUE))

    def snapshot(self) -> dict[str, dict[str, int]]:
        """``{intake: {reason: count}}``: the intakes that dropped something, with their non-zero
        reasons in :data:`DROP_REASONS` order."""
        with self._lock:
            return {intake: {r: per[r] for r in DROP_REASONS if per.get(r)}
                    for intake, per in sorted(self._counts.items())}

    def total(self) -> int:
        with self._lock:
            return sum(sum(per.values()) for per in self._counts.values())


#: The intake drop counters of this process, the companion's by default (see :class:`IntakeDrops`).
PROCESS_INTAKE_DROPS = IntakeDrops()


def encode_intake_drops(process: str, drops: IntakeDrops) -> bytes:
    """The answer of ``{ns}/stats/{process}/intake_drops``:
    ``{"process": NAME, "reasons": [every reason], "dropped": {intake: {reason: n}}}``."""
    return encode_json({"process": process, "reasons": list(DROP_REASONS), "dropped": drops.snapshot()})


def declare_intake_drops_queryable(session: zenoh.Session, keys: Keys, process: str,
                                   drops: IntakeDrops) -> Any:
    """Answer ``{ns}/stats/{process}/intake_drops`` with ``drops``; returns the queryable (its
    owner undeclares it). A reply that fails (the querier went away) is ignored."""

    def on_query(query: zenoh.Query) -> None:
        try:
            query.reply(query.key_expr, encode_intake_drops(process, drops))
        except Exception:  # noqa: BLE001 - never raise on Zenoh's thread
            pass

    return session.declare_queryable(keys.intake_drops(process), on_query)


def _decode_refused_json(data: bytes, key: str) -> Any:
    """What orjson refused, parsed by Python's json (which also reads integers over 64 bits, up
    to 308 digits) or refused with its :class:`DropReason` (see :func:`decode_json_object`)."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PayloadError(f"{key}: payload is not valid UTF-8 ({exc})", DropReason.NOT_UTF8) from exc

    def parse_int(digits: str) -> int:
        n = len(digits) - digits.startswith("-")
        if n > 308:  # float() of it could overflow; int() refuses over 4300 digits
            raise PayloadError(f"{key}: payload has an integer too large for a number ({n} digits)",
                               DropReason.HUGE_NUMBER)
        return int(digits)

    def parse_float(literal: str) -> float:
        value = float(literal)
        if not math.isfinite(value):  # 1e400, or 400 digits and a fraction: overflows a double
            raise PayloadError(f"{key}: payload has a number too large for a double "
                               f"({len(literal)} characters)", DropReason.HUGE_NUMBER)
        return value

    non_finite: list[str] = []

    def parse_constant(name: str) -> float:
        non_finite.append(name)
        return float(name)

    try:
        obj = json.loads(text, parse_int=parse_int, parse_float=parse_float,
                         parse_constant=parse_constant)
    except RecursionError:
        raise PayloadError(
            f"{key}: payload is nested too deeply (arrays/objects beyond the parser's "
            "recursion limit)", DropReason.TOO_DEEP) from None
    except json.JSONDecodeError as exc:
        raise PayloadError(f"{key}: payload is not JSON ({exc})", DropReason.NOT_JSON) from exc
    if non_finite:
        path, value = _first_non_finite(obj)
        where = f"field {path}" if path else "payload"
        raise PayloadError(f"{key}: {where} must be finite, got {value!r} (a {non_finite[0]} literal: "
                           "JSON has none)", DropReason.NON_FINITE)
    return obj


def _first_non_finite(obj: Any) -> tuple[str, float]:
    """Where the first NaN or infinity of a parsed payload is, in document order, as the field
    readers name it (``'velocity'[1]``, ``'status'.'command_age_s'``), and its value."""
    stack: list[tuple[str, Any]] = [("", obj)]
    while stack:
        path, value = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            return path, value
        if isinstance(value, dict):
            sep = "." if path else ""
            stack.extend(reversed([(f"{path}{sep}{k!r}", v) for k, v in value.items()]))
        elif isinstance(value, list):
            stack.extend(reversed([(f"{path}[{i}]", v) for i, v in enumerate(value)]))
    raise AssertionError("a non-finite literal was parsed but not found")  # pragma: no cover


def decode_json_object(
    payload: bytes | bytearray | memoryview, key: str, *, max_bytes: int = 1 << 20
) -> dict[str, Any]:
    """Decode a JSON object payload, or raise :class:`PayloadError` (never anything else).

    Hostile payloads are refused with a message naming the problem and its :class:`DropReason`:
    over ``max_bytes`` (1 MiB, checked before parsing), empty, not UTF-8, nested too deeply for
    the parser (a RecursionError caught), a number too large for a double (an integer of more
    than 308 digits, a literal such as 1e400: the field readers turn numbers into floats), a
    NaN or Infinity literal anywhere, not JSON, or not an object.
    """
    size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    if size > max_bytes:
        raise PayloadError(
            f"{key}: payload is too large ({size} bytes, over the cap of {max_bytes} bytes"
            f"{' = 1 MiB' if max_bytes == 1 << 20 else ''})", DropReason.TOO_LARGE)
    if size == 0:
        raise PayloadError(f"{key}: payload is empty (not JSON)", DropReason.EMPTY)
    data = bytes(payload)
    try:
        obj = orjson.loads(data)  # strict RFC 8259, several times faster than json
    except orjson.JSONDecodeError:
        obj = _decode_refused_json(data, key)
    if not isinstance(obj, dict):
        raise PayloadError(f"{key}: payload must be a JSON object, got {type(obj).__name__}",
                           DropReason.NOT_OBJECT)
    return obj


def finite_float(obj: dict[str, Any], field: str, key: str) -> float:
    """Read a finite number field (bool is not a number here)."""
    value = obj.get(field)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PayloadError(f"{key}: field {field!r} must be a number, got {value!r}",
                           DropReason.WRONG_TYPE if field in obj else DropReason.MISSING_FIELD)
    value = float(value)
    if not math.isfinite(value):
        raise PayloadError(f"{key}: field {field!r} must be finite, got {value!r}", DropReason.NON_FINITE)
    return value


def finite_vector(obj: dict[str, Any], field: str, key: str, length: int) -> list[float]:
    """Read a list of ``length`` finite numbers."""
    value = obj.get(field)
    if not isinstance(value, list) or len(value) != length:
        raise PayloadError(f"{key}: field {field!r} must be a list of {length} numbers, got {value!r}",
                           DropReason.MISSING_FIELD if field not in obj
                           else DropReason.BAD_VALUE if isinstance(value, list) else DropReason.WRONG_TYPE)
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise PayloadError(f"{key}: field {field!r}[{i}] must be a finite number, got {v!r}",
                               DropReason.WRONG_TYPE)
        if not math.isfinite(float(v)):
            raise PayloadError(f"{key}: field {field!r}[{i}] must be a finite number, got {v!r}",
                               DropReason.NON_FINITE)
        out.append(float(v))
    return out


#: ``"of"`` of a clock ack from a consumer of the simulator's own motion capture (see
#: :func:`encode_clock_ack`).
ACK_OF_MOCAP = "mocap"
#: The arm emulator's name on ``{ns}/clock/ack/{peer}``: its acks are the stamps of the states it
#: published, so a consumer of them acks ``of`` it.
ARMS_EMULATOR_PEER = "arms-emulator"


def encode_clock_ack(sim_time_s: float, of: str | None = None) -> bytes:
    """``{"sim_time_s": t}``: the peer has processed everything up to sim time ``t`` [s].

    ``of``: the peer only consumes what a producer publishes, so it can never be further than
    that producer's newest sample: another peer's name (whose own acks are the stamps it
    published, e.g. ``"arms-emulator"``) or :data:`ACK_OF_MOCAP` (the simulator's mocap). The
    simulator then waits for it up to that producer's newest stamp only, so a mocap blackout, a
    low capture rate or a long latency does not hold the simulation."""
    if of is None:
        return b'{"sim_time_s":%r}' % float(sim_time_s)
    return b'{"sim_time_s":%r,"of":%s}' % (float(sim_time_s), json.dumps(str(of)).encode())


def publish_clock_ack(publisher: Any, sim_time_s: float, of: str | None = None) -> None:
    """Put one clock ack on ``publisher``; a failure is swallowed (an ack lost only makes the
    simulator wait for the next one, and must never stop the thread that sends it)."""
    try:
        publisher.put(encode_clock_ack(sim_time_s, of))
    except Exception:  # noqa: BLE001
        pass


def encode_json(obj: dict[str, Any]) -> bytes:
    """Encode a payload; refuses NaN and infinity (JSON has neither)."""
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode("utf-8")


def encode_json_fast(obj: dict[str, Any]) -> bytes:
    """:func:`encode_json`'s contract (NaN and infinity refused with ``ValueError``) through
    orjson, 3-5x faster on the per-tick payloads (clock samples, acks, arm commands, mocap). The
    values are the same; the bytes may not be (orjson writes 1e-05 as 1e-5), so it is for
    payloads that are parsed, never compared as bytes. orjson writes a non-finite float as
    ``null``: any ``null`` in its output, and anything orjson does not encode (a numpy scalar,
    an integer over 64 bits), sends the payload down :func:`encode_json`, which refuses the
    non-finite value (and writes a legitimate ``None`` as ``null``)."""
    try:
        data = orjson.dumps(obj)
    except TypeError:
        return encode_json(obj)
    if b"null" in data:
        return encode_json(obj)
    return data


# --------------------------------------------------------------------------------------------
# Simulation clock: the simulator publishes {"sim_time_s": t, "speed": K} on {ns}/clock.
# --------------------------------------------------------------------------------------------


class Clock:
    """Wall clock, or the simulation clock when one is published on ``{ns}/clock``.

    ``now()`` returns seconds. With a sim clock attached, it returns the last published sim time
    plus the wall time elapsed since, times the announced speed (so it is smooth between samples),
    but never runs more than one publication period ahead of the last sample, and never goes
    backwards (log times and control periods rely on that). A sample more than
    ``restart_jump_s`` behind the last one means the simulator restarted: the clock follows it.
    """

    restart_jump_s = 1.0

    def __init__(self) -> None:
        self._sim_time_s: float | None = None
        self._speed = 1.0
        self._wall_at_sample = 0.0
        self._max_extrapolation_s = 0.02
        self._last_now = -math.inf
        self._lockstep = False

    @property
    def is_sim(self) -> bool:
        return self._sim_time_s is not None

    @property
    def speed(self) -> float:
        """Real-time factor of the clock (1.0 on the wall clock): sim seconds per wall second."""
        return self._speed if self._sim_time_s is not None else 1.0

    def on_clock_sample(self, payload: bytes, key: str = "clock") -> None:
        obj = decode_json_object(payload, key)
        t = finite_float(obj, "sim_time_s", key)
        speed = finite_float(obj, "speed", key) if "speed" in obj else 1.0
        if speed <= 0:
            raise PayloadError(f"{key}: field 'speed' must be positive, got {speed}", DropReason.BAD_VALUE)
        if self._sim_time_s is not None and t < self._sim_time_s:
            if t >= self._sim_time_s - self.restart_jump_s:
                return  # stale or reordered sample
            self._last_now = -math.inf  # the simulator restarted from an earlier time
        self._sim_time_s = t
        self._speed = speed
        self._lockstep = obj.get("lockstep") is True
        self._wall_at_sample = time.monotonic()

    @property
    def lockstep(self) -> bool:
        """The simulator runs in lockstep (``"lockstep": true`` in its clock samples): it does
        not run more than its lead ahead of the peers that acknowledge the sim time they have
        processed on ``{ns}/clock/ack/{peer}`` (``encode_clock_ack``), so a slow peer slows the
        simulation down instead of seeing its data go stale (PX4 SITL's lockstep idea)."""
        return self._lockstep and self._sim_time_s is not None

    def sample_wall_age_s(self) -> float:
        """Wall seconds since the last clock sample (infinite before the first one): a stopped
        simulator shows here while :meth:`now` stands still."""
        if self._sim_time_s is None:
            return math.inf
        return time.monotonic() - self._wall_at_sample

    def now(self) -> float:
        if self._sim_time_s is None:
            return time.monotonic()
        dt = (time.monotonic() - self._wall_at_sample) * self._speed
        t = self._sim_time_s + min(dt, self._max_extrapolation_s)
        if t < self._last_now:
            return self._last_now
        self._last_now = t
        return t

    def sleep_until(self, t: float) -> None:
        """Sleep until ``now() >= t`` (wall time scaled by the sim speed)."""
        while True:
            remaining = t - self.now()
            if remaining <= 0:
                return
            time.sleep(min(remaining / self._speed, 0.005))
