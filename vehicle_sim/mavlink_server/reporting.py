"""What the MAVLink server tells about itself: its counters and its STATUSTEXTs.

Every dropped or refused input is counted by reason in :attr:`Reporter.counters` (the names end
up in :attr:`vehicle_sim.mavlink_server.MavlinkServer.stats`); input rejections are also reported
as a STATUSTEXT, at most once per sim second per reason, in PX4's words where PX4 has them.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import common as mavlink

from vehicle_sim.mavlink_server.links import Link

__all__ = ["SEV_CRITICAL", "SEV_INFO", "Reporter"]

M = mavlink

SEV_INFO = M.MAV_SEVERITY_INFO
SEV_CRITICAL = M.MAV_SEVERITY_CRITICAL

_STATUSTEXT_CHUNK = 50  # bytes of text in one STATUSTEXT


class Reporter:
    """Counters and STATUSTEXTs of the MAVLink server.

    Args:
        links: the links a STATUSTEXT goes out on (all of them).
        time_fn: the vehicle's sim time [s] (rate limit of the rejection reports).
    """

    def __init__(self, links: Sequence[Link], time_fn: Callable[[], float]) -> None:
        self._links = links
        self._time = time_fn
        #: Counters of everything dropped or refused (name -> count).
        self.counters: Counter[str] = Counter()
        self._last_warning_s: dict[str, float] = {}

    def send_statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link; long texts are chunked (MAVLink 2 id/chunk_seq)."""
        raw = text.encode("ascii", errors="replace")
        n = _STATUSTEXT_CHUNK
        if len(raw) <= n:
            chunks = [raw]
            chunk_id = 0
        else:
            chunks = [raw[i : i + n] for i in range(0, len(raw), n)]
            if len(chunks[-1]) == n:
                chunks.append(b"")
            self.counters["tx.statustext_chunked"] += 1
            chunk_id = 1 + self.counters["tx.statustext_chunked"] % 65535
        for seq, chunk in enumerate(chunks):
            msg = M.MAVLink_statustext_message(int(severity) & 0xFF, chunk, chunk_id, seq)
            for link in self._links:
                link.send(msg)

    def warn_limited(self, key: str, text: str, severity: int = SEV_CRITICAL) -> None:
        """A STATUSTEXT at most once per sim second per key (input-rejection reports)."""
        now = float(self._time())
        if now - self._last_warning_s.get(key, -math.inf) >= 1.0:
            self._last_warning_s[key] = now
            self.send_statustext(severity, text)

    def drop_nonfinite(self, what: str, field_name: str) -> None:
        """Count a message dropped for a NaN/inf in a used field, and say so (rate-limited)."""
        self.counters[f"rx.nonfinite.{what}"] += 1
        self.warn_limited(f"nonfinite.{what}.{field_name}",
                          f"{what}: non-finite {field_name}, dropped")
