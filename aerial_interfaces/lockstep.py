"""Deterministic lockstep: the turn-based protocol between the simulator and its peers.

The simulator (``vehicle-sim --lockstep``) is the clock of the whole stack. Time advances in
*ticks* of ``clock_period_s`` (10 ms of sim time). At every tick ``t``:

1. the simulator steps its physics up to ``t``, sends the telemetry and motion capture due up to
   ``t``, then publishes the clock sample ``t`` (:func:`encode_clock_sample`). The sample says
   what it produced before it: the sequence number of the last MAVLink frame it sent on each link
   (``mavlink_seq``), the newest motion-capture ``seq`` (``mocap_seq``), and the acks that let it
   pass the previous tick (``acks``: the companion's arm-command seqs, the arm emulator's
   arm-state seqs);
2. every peer takes the tick only once it holds *everything* the sample announces (a consumer
   knows it has everything because the sample names the last item), runs its step for ``t``,
   sends its commands, then acknowledges on ``{ns}/clock/ack/{peer}``
   (:func:`encode_turn_ack`) naming what it sent (its last MAVLink frame, its last arm command or
   arm state);
3. the simulator passes ``t`` only when every live peer has acknowledged ``t`` *and* what the
   acks name has reached it (the MAVLink frame, the arm states).

So every process sees the same inputs at the same sim times on every run, whatever the machine's
load: the same mission and seed give the same bytes. The peers of one tick run in parallel: the
companion's step for ``t`` uses the arm states the emulator published for the previous tick (the
seqs in ``acks``), and the emulator's states for ``t`` follow the commands the companion sent up
to the previous tick.

Liveness: a peer declares the Zenoh liveliness token ``{ns}/lockstep/peer/{peer}`` for as long as
its session lives; the simulator waits only for peers whose token is alive (a killed peer's token
disappears when its session drops, so the simulation goes on at once), and for the peers it was
told to expect (``--lockstep-peers``) before it starts: sim time 0 is when the stack is ready.

A MAVLink frame is a UDP datagram and may be lost (a lossy radio, a test relay): a wait for one
is bounded by :data:`MAVLINK_GRACE_S` of wall time; after a miss the waiting side stops waiting
for that sender's frames until a tick finds the announced frame already there (back in sync).
Zenoh data (clock, acks, mocap, arm bus) is reliable and is waited for without a grace.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from aerial_interfaces.bus import DropReason, PayloadError, decode_json_object, encode_json_fast

__all__ = [
    "ARMS_EMULATOR_PEER",
    "COMPANION_PEER",
    "MAVLINK_GRACE_S",
    "ClockTick",
    "TurnAck",
    "decode_clock_tick",
    "decode_turn_ack",
    "encode_clock_sample",
    "encode_turn_ack",
    "liveliness_key",
    "liveliness_pattern",
    "seq8_reached",
]

#: The peer names of the stack (``{ns}/clock/ack/{peer}``, ``{ns}/lockstep/peer/{peer}``).
COMPANION_PEER = "companion"
ARMS_EMULATOR_PEER = "arms-emulator"

#: Wall seconds a lockstep side waits for an announced MAVLink frame before it counts the frame
#: lost (a UDP datagram, unlike Zenoh data, can be dropped on the way).
MAVLINK_GRACE_S = 0.05


def liveliness_key(namespace: str, peer: str) -> str:
    """The liveliness token a lockstep peer declares for as long as it runs."""
    return f"{namespace}/lockstep/peer/{peer}"


def liveliness_pattern(namespace: str) -> str:
    return f"{namespace}/lockstep/peer/*"


def seq8_reached(received: int | None, wanted: int) -> bool:
    """Whether the 8-bit MAVLink sequence ``received`` (the last one seen) is ``wanted`` or past
    it, within half the sequence space (a tick carries far fewer than 128 frames)."""
    if received is None:
        return False
    return (received - wanted) % 256 < 128


def _int_kind(value: Any) -> DropReason:
    """The drop reason of a refused integer field: an integer out of range, or another type."""
    return DropReason.BAD_VALUE if isinstance(value, int) and not isinstance(value, bool) else DropReason.WRONG_TYPE


def _sim_time_s(obj: Mapping[str, Any], key: str) -> float:
    """The required finite ``sim_time_s`` [s] of a clock sample or an ack."""
    t = obj.get("sim_time_s")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(float(t)):
        reason = (DropReason.MISSING_FIELD if "sim_time_s" not in obj
                  else DropReason.NON_FINITE if isinstance(t, float) else DropReason.WRONG_TYPE)
        raise PayloadError(f"{key}: field 'sim_time_s' must be a finite number, got {t!r}", reason)
    return float(t)


def _seq_map(obj: Mapping[str, Any], name: str, key: str) -> dict[str, int]:
    value = obj.get(name)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise PayloadError(f"{key}: field {name!r} must be an object, got {value!r}", DropReason.WRONG_TYPE)
    out = {}
    for k, v in value.items():
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise PayloadError(f"{key}: field {name}.{k} must be an integer >= 0, got {v!r}",
                               _int_kind(v))
        out[str(k)] = v
    return out


@dataclass(frozen=True)
class TurnAck:
    """A peer's acknowledgement of tick ``sim_time_s``: it has finished its step for that tick and
    sent what the other fields name.

    ``mavlink``: (system id, component id, seq) of the last MAVLink frame it sent, or None (it has
    sent none yet); ``arm_command_seq``: the companion's last arm command ``seq`` per side;
    ``arm_state_seq``: the arm emulator's last published state ``seq`` per side.
    """

    sim_time_s: float
    mavlink: tuple[int, int, int] | None = None
    arm_command_seq: dict[str, int] = field(default_factory=dict)
    arm_state_seq: dict[str, int] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"sim_time_s": round(float(self.sim_time_s), 9)}
        if self.mavlink is not None:
            s, c, q = self.mavlink
            out["mavlink"] = {"system_id": int(s), "component_id": int(c), "seq": int(q) & 0xFF}
        if self.arm_command_seq:
            out["arm_command_seq"] = {k: int(v) for k, v in sorted(self.arm_command_seq.items())}
        if self.arm_state_seq:
            out["arm_state_seq"] = {k: int(v) for k, v in sorted(self.arm_state_seq.items())}
        return out


def encode_turn_ack(ack: TurnAck) -> bytes:
    return encode_json_fast(ack.to_json())


def decode_turn_ack(payload: bytes | bytearray | memoryview, key: str = "clock/ack") -> TurnAck:
    """Parse an ack (raises :class:`aerial_interfaces.bus.PayloadError` naming the field)."""
    obj = decode_json_object(payload, key)
    return turn_ack_from_json(obj, key)


def turn_ack_from_json(obj: Mapping[str, Any], key: str) -> TurnAck:
    t = _sim_time_s(obj, key)
    mav = obj.get("mavlink")
    mavlink: tuple[int, int, int] | None = None
    if mav is not None:
        if not isinstance(mav, dict):
            raise PayloadError(f"{key}: field 'mavlink' must be an object, got {mav!r}", DropReason.WRONG_TYPE)
        vals = []
        for name, hi in (("system_id", 255), ("component_id", 255), ("seq", 255)):
            v = mav.get(name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
                raise PayloadError(f"{key}: field mavlink.{name} must be an integer 0..{hi}, got {v!r}",
                                   DropReason.MISSING_FIELD if name not in mav else _int_kind(v))
            vals.append(v)
        mavlink = (vals[0], vals[1], vals[2])
    return TurnAck(t, mavlink, _seq_map(obj, "arm_command_seq", key),
                   _seq_map(obj, "arm_state_seq", key))


@dataclass(frozen=True)
class ClockTick:
    """A lockstep clock sample as its consumers read it (see the module docstring)."""

    sim_time_s: float
    seq: int
    speed: float
    held: bool = False
    mavlink_seq: dict[str, int] = field(default_factory=dict)
    mocap_seq: int | None = None
    acks: dict[str, TurnAck] = field(default_factory=dict)


def encode_clock_sample(
    sim_time_s: float,
    *,
    seq: int,
    speed: float,
    mavlink_seq: Mapping[str, int | None],
    mocap_seq: int | None,
    acks: Mapping[str, TurnAck],
    held: bool = False,
) -> dict[str, Any]:
    """The ``{ns}/clock`` payload of a lockstep tick (a dict for ``aerial_interfaces.bus.encode_json``)."""
    out: dict[str, Any] = {"sim_time_s": round(float(sim_time_s), 9), "speed": float(speed),
                           "seq": int(seq), "lockstep": True}
    if held:
        out["held"] = True
    out["mavlink_seq"] = {k: (None if v is None else int(v) & 0xFF) for k, v in sorted(mavlink_seq.items())}
    out["mocap_seq"] = None if mocap_seq is None else int(mocap_seq)
    out["acks"] = {peer: ack.to_json() for peer, ack in sorted(acks.items())}
    return out


def decode_clock_tick(obj: Mapping[str, Any], key: str = "clock") -> ClockTick | None:
    """The lockstep fields of a decoded clock sample; None when it is not a lockstep sample."""
    if obj.get("lockstep") is not True:
        return None
    t = _sim_time_s(obj, key)
    seq = obj.get("seq", 0)
    speed = obj.get("speed", 1.0)
    mocap = obj.get("mocap_seq")
    if mocap is not None and (isinstance(mocap, bool) or not isinstance(mocap, int)):
        raise PayloadError(f"{key}: field 'mocap_seq' must be an integer or null, got {mocap!r}",
                           DropReason.WRONG_TYPE)
    acks_obj = obj.get("acks") or {}
    if not isinstance(acks_obj, dict):
        raise PayloadError(f"{key}: field 'acks' must be an object, got {acks_obj!r}", DropReason.WRONG_TYPE)
    acks = {}
    for peer, a in acks_obj.items():
        if not isinstance(a, dict):
            raise PayloadError(f"{key}: field acks.{peer} must be an object, got {a!r}", DropReason.WRONG_TYPE)
        acks[str(peer)] = turn_ack_from_json(a, f"{key}: acks.{peer}")
    return ClockTick(
        sim_time_s=t, seq=int(seq) if isinstance(seq, int) else 0,
        speed=float(speed) if isinstance(speed, (int, float)) and not isinstance(speed, bool) else 1.0,
        held=obj.get("held") is True,
        mavlink_seq=_seq_map(obj, "mavlink_seq", key),
        mocap_seq=mocap,
        acks=acks,
    )
