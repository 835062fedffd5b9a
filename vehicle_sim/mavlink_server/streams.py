"""The transmit path: telemetry streams sent when due, as PX4's ``mavlink`` module streams them.

Each link keeps a schedule (message id -> sim time it is due, :attr:`Link.next_due`) at its
stream rates (PX4's defaults, changed by SET_MESSAGE_INTERVAL). A message due is built from the
vehicle's state by :class:`vehicle_sim.mavlink_telemetry.TelemetryBuilder` and sent to the link's
peers; its next due time is one period later (or one period from now, if it fell behind).
"""

from __future__ import annotations

import math

from vehicle_sim import mavlink_telemetry as tm
from vehicle_sim.mavlink_server.links import Link

__all__ = ["send_due_streams"]


def send_due_streams(link: Link, telemetry: tm.TelemetryBuilder, now_s: float,
                     heartbeat_by_wall: bool) -> bool:
    """Send every stream of link due at sim time now_s [s]; True if a HEARTBEAT went out.

    heartbeat_by_wall: the HEARTBEAT is due whatever the sim time (a second of wall clock passed
    without one).
    """
    if now_s < link.next_any and not heartbeat_by_wall:
        return False  # nothing due on this link (the common case between stream ticks)
    sent_heartbeat = False
    due = link.next_due
    for msg_id, t_due in list(due.items()):
        if now_s < t_due and not (msg_id == tm.HEARTBEAT and heartbeat_by_wall):
            continue
        rate = link.rates.get(msg_id, 0.0)
        if rate <= 0:
            due.pop(msg_id, None)
            continue
        period = 1.0 / rate
        nxt = t_due + period
        due[msg_id] = nxt if nxt > now_s else now_s + period
        msg = telemetry.build(msg_id)
        if msg is not None:
            link.send(msg)
            if msg_id == tm.HEARTBEAT:
                sent_heartbeat = True
    link.next_any = min(due.values(), default=math.inf)
    return sent_heartbeat
