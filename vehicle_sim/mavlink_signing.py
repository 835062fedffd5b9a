"""MAVLink 2 message signing for the simulator: a :class:`SigningGate` that accepts only correctly
signed frames, and signs everything the simulator sends.

The gate implements the receive rules of the MAVLink signing specification
(https://mavlink.io/en/guide/message_signing.html), in the order of the reference C library
(``mavlink_signature_check`` in ``mavlink_helpers.h``, which PX4 uses):

1. a frame without a signature block (MAVLink 1, or MAVLink 2 without the ``SIGNED``
   incompatibility flag) is rejected: ``unsigned``;
2. the 48-bit signature must equal the first 6 bytes of
   ``SHA-256(secret_key + header + payload + CRC + link_id + timestamp)``: else ``bad_signature``;
3. a *stream* is (link, link id, system id, component id). On a known stream the timestamp must
   grow strictly: else ``replayed``. A new stream is accepted only if its timestamp is at most one
   minute (6,000,000 x 10 us) behind our own timestamp: else ``too_old``; at most
   ``max_streams`` streams per link are tracked: else ``too_many_streams``;
4. an accepted frame's timestamp becomes its stream's, and raises ours if it is ahead.

Our timestamp is in units of 10 us since 2015-01-01 00:00 UTC and never falls behind the wall
clock (the simulator has one); the signature is checked *before* any stream state changes, so a
forged frame cannot move a stream's timestamp.

Why not pymavlink's ``MAVLink.check_signature``: it records a stream's timestamp *before*
comparing the signature, so one forged frame with a far-future timestamp on a stream makes every
later genuine frame of that stream look replayed (a denial of service by anyone on the link).
Outgoing frames use pymavlink's signing (``MAVLink.signing``: ``secret_key``, ``link_id``,
``sign_outgoing``); :meth:`SigningGate.prepare_outgoing` only keeps its timestamp at least the wall
clock (pymavlink adds 1 per frame from the time signing was set up, which falls behind real time
and would make a receiver that starts later refuse our stream as too old).
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections import Counter
from collections.abc import Callable

from aerial_interfaces.signing_key import NEW_STREAM_WINDOW
from vehicle_sim.mavlink_frames import SIGNATURE_LEN, CandidateFrame

__all__ = [
    "MAX_STREAMS",
    "NEW_STREAM_WINDOW",
    "REJECT_REASONS",
    "SigningGate",
    "signing_timestamp",
]

#: Seconds from the Unix epoch to 2015-01-01 00:00 UTC, MAVLink signing's epoch.
EPOCH_2015_S = 1420070400
#: Streams tracked per link (MAVLINK_MAX_SIGNING_STREAMS of the C library).
MAX_STREAMS = 16
REJECT_REASONS = ("unsigned", "bad_signature", "replayed", "too_old", "too_many_streams")


def signing_timestamp(unix_time_s: float) -> int:
    """A MAVLink signing timestamp [10 us since 2015-01-01 UTC] of a Unix time [s]."""
    return int(max(0.0, unix_time_s - EPOCH_2015_S) * 100_000)


class SigningGate:
    """The FrameGate of a simulator with signing on (see the module docstring).

    Args:
        secret_key: the 32-byte shared secret.
        wall_clock: Unix time [s] (our timestamp never falls behind it).
        max_streams: streams tracked per link.

    Counters (:meth:`stats`): ``{link}.rx.signing.accepted`` and
    ``{link}.rx.signing.rejected.{reason}`` for each reason of :data:`REJECT_REASONS`, plus
    ``signing.rejected`` (all links, all reasons).
    """

    def __init__(self, secret_key: bytes, *, wall_clock: Callable[[], float] = time.time,
                 max_streams: int = MAX_STREAMS) -> None:
        if len(secret_key) != 32:
            raise ValueError(f"secret_key must be 32 bytes, got {len(secret_key)}")
        if max_streams < 1:
            raise ValueError(f"max_streams must be >= 1, got {max_streams}")
        self._key = bytes(secret_key)
        self._wall = wall_clock
        self.max_streams = int(max_streams)
        self._timestamp = signing_timestamp(wall_clock())
        self._streams: dict[str, dict[tuple[int, int, int], int]] = {}
        self.counts: Counter[str] = Counter()

    def __repr__(self) -> str:  # the key stays hidden
        return f"SigningGate(streams={sum(len(s) for s in self._streams.values())})"

    @property
    def timestamp(self) -> int:
        """Our current timestamp [10 us since 2015-01-01 UTC]."""
        self._timestamp = max(self._timestamp, signing_timestamp(self._wall()))
        return self._timestamp

    def signature(self, signed_part: bytes) -> bytes:
        """The 6-byte signature of everything of a frame before the signature itself."""
        return hashlib.sha256(self._key + signed_part).digest()[:6]

    # ------------------------------------------------------------------ receive
    def check(self, frame: CandidateFrame, link_name: str) -> str | None:
        """None if ``frame`` is correctly signed and fresh, else the reason it is refused.

        Accepting a frame updates its stream's timestamp (so the same frame twice is a replay).
        """
        raw = frame.raw
        if frame.version != 2 or not frame.signed or len(raw) < 10 + 2 + SIGNATURE_LEN:
            return "unsigned"
        if not hmac.compare_digest(self.signature(raw[:-6]), raw[-6:]):
            return "bad_signature"
        link_id = raw[-SIGNATURE_LEN]
        stamp = int.from_bytes(raw[-12:-6], "little")
        key = (link_id, raw[5], raw[6])  # link id, system id, component id
        streams = self._streams.setdefault(link_name, {})
        last = streams.get(key)
        if last is not None:
            if stamp <= last:
                return "replayed"
        else:
            if stamp + NEW_STREAM_WINDOW < self.timestamp:
                return "too_old"
            if len(streams) >= self.max_streams:
                return "too_many_streams"
        streams[key] = stamp
        if stamp > self._timestamp:
            self._timestamp = stamp
        return None

    def accept(self, frame: CandidateFrame, link_name: str) -> bool:
        """The FrameGate interface: count and answer :meth:`check`."""
        reason = self.check(frame, link_name)
        if reason is None:
            self.counts[f"{link_name}.rx.signing.accepted"] += 1
            return True
        self.counts[f"{link_name}.rx.signing.rejected.{reason}"] += 1
        self.counts["signing.rejected"] += 1
        return False

    # ------------------------------------------------------------------ transmit
    def configure_outgoing(self, mav, link_id: int) -> None:
        """Make a pymavlink ``MAVLink`` encoder sign every frame it packs with our key."""
        if not 0 <= link_id <= 255:
            raise ValueError(f"link_id must be 0..255, got {link_id}")
        mav.signing.secret_key = self._key
        mav.signing.link_id = int(link_id)
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = self.timestamp

    def prepare_outgoing(self, mav) -> None:
        """Before packing a frame: its timestamp is at least ours (the wall clock)."""
        now = self.timestamp
        if mav.signing.timestamp < now:
            mav.signing.timestamp = now

    def stats(self) -> dict[str, int]:
        """The counters (see the class docstring); every reason is present, zeros included."""
        out: dict[str, int] = {"signing.rejected": 0}
        for link_name in self._streams:
            out[f"{link_name}.rx.signing.accepted"] = 0
            for reason in REJECT_REASONS:
                out[f"{link_name}.rx.signing.rejected.{reason}"] = 0
        out.update(self.counts)
        return out
