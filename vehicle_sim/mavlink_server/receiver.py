"""The MAVLink receive path: socket -> frames -> handler (PX4 ``mavlink_receiver.cpp``).

Everything the simulator receives over MAVLink goes through :class:`MavlinkReceiver`:

1. :meth:`MavlinkReceiver.poll` reads every pending datagram of every link (non-blocking);
2. the link's :class:`vehicle_sim.mavlink_frames.FrameDecoder` splits the datagram into
   candidate frames, passes each through the gate (MAVLink 2 signing slots in here), checks its
   CRC and decodes it (every malformed or unsigned frame is dropped and counted there);
3. :meth:`MavlinkReceiver.handle_datagram` records the sender (PX4 answers whoever talks to it)
   and each frame's seq (lockstep waits on it), ignores frames carrying our own id, and
   dispatches by message id to the handler table the server builds (:mod:`.commands`,
   :mod:`.parameters`, :mod:`.offboard`, :mod:`.vision` and the link services below);
   a message without a handler is counted, and no handler exception escapes.

Each handler checks the message's target itself (PX4 ignores a message for another system
without an answer) and refuses what it cannot use with a COMMAND_ACK or a STATUSTEXT.
"""

from __future__ import annotations

import select
from collections.abc import Callable, Mapping, Sequence

from pymavlink.dialects.v20 import common as mavlink

from vehicle_sim.mavlink_server.links import COMPONENT_ID, SYSTEM_ID, Link
from vehicle_sim.mavlink_server.reporting import Reporter

__all__ = ["Handler", "LinkServices", "MavlinkReceiver"]

M = mavlink

#: A message handler: (link it came on, decoded message, sender address) -> None.
Handler = Callable[[Link, mavlink.MAVLink_message, tuple[str, int]], None]

_MAX_DATAGRAM = 65535


class MavlinkReceiver:
    """Reads, decodes and dispatches what arrives on the links.

    Args:
        links: the links to read.
        handlers: message id -> handler.
        reporter: counters and STATUSTEXTs (``rx.*`` drops are counted there).
    """

    def __init__(self, links: Sequence[Link], handlers: Mapping[int, Handler],
                 reporter: Reporter) -> None:
        self._links = links
        self._socks = [link.sock for link in links]
        self._handlers = dict(handlers)
        self._reporter = reporter
        self._counters = reporter.counters
        #: (srcSystem, srcComponent) -> MAVLink header seq of the last frame decoded from it (on
        #: any link, before its handler; lockstep waits for the frames a peer's ack names)
        self.rx_seq: dict[tuple[int, int], int] = {}

    def poll(self) -> int:
        """Receive and handle every pending datagram on every link; returns the number read."""
        count = 0
        try:
            ready, _, _ = select.select(self._socks, [], [], 0.0)
        except (OSError, ValueError):  # closed sockets
            return 0
        if not ready:
            return 0
        for link in self._links:
            if link.sock not in ready:
                continue
            while True:
                try:
                    data, addr = link.sock.recvfrom(_MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # ICMP errors of earlier sends surface here on Linux
                    self._counters["rx.socket_errors"] += 1
                    continue
                count += 1
                self.handle_datagram(link, data, addr)
        return count

    def handle_datagram(self, link: Link, data: bytes, addr: tuple[str, int]) -> None:
        """Decode one datagram received on link from addr and dispatch its messages."""
        messages = link.decoder.decode_datagram(data)
        if messages:
            link.last_sender = addr  # PX4 answers whoever talks to it
        rx_seq = self.rx_seq
        for msg in messages:
            rx_seq[(msg.get_srcSystem(), msg.get_srcComponent())] = msg.get_seq()
            if msg.get_srcSystem() == SYSTEM_ID and msg.get_srcComponent() == COMPONENT_ID:
                self._counters["rx.own_id_ignored"] += 1
                continue
            handler = self._handlers.get(msg.get_msgId())
            if handler is None:
                self._counters["rx.unhandled"] += 1
                continue
            try:
                handler(link, msg, addr)
            except Exception as exc:  # a handler bug must never stop the simulator
                self._counters["rx.handler_errors"] += 1
                self._reporter.warn_limited(
                    "handler", f"{msg.get_type()}: internal error {type(exc).__name__}"
                )


class LinkServices:
    """HEARTBEAT, TIMESYNC and PING: what a link answers by itself.

    Args:
        time_fn: the vehicle's sim time [s] (TIMESYNC answers with it, as PX4's MavlinkTimesync).
        reporter: counters.
    """

    def __init__(self, time_fn: Callable[[], float], reporter: Reporter) -> None:
        self._time = time_fn
        self._counters = reporter.counters

    def on_heartbeat(self, link: Link, msg, addr) -> None:
        self._counters["rx.heartbeat"] += 1

    def on_timesync(self, link: Link, msg, addr) -> None:
        if msg.tc1 == 0:  # a request: answer with our (sim) time in ns, as PX4's MavlinkTimesync
            reply = M.MAVLink_timesync_message(int(float(self._time()) * 1e9), msg.ts1)
            link.send(reply, to=addr)

    def on_ping(self, link: Link, msg, addr) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            reply = M.MAVLink_ping_message(
                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
            )
            link.send(reply, to=addr)
