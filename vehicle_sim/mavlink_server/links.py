"""The UDP links (endpoints) of the simulator's MAVLink server, as PX4 SITL opens them.

Two UDP links, like PX4 SITL: the API/offboard link sends to 127.0.0.1:14540 from local port
14580, the GCS link sends to 127.0.0.1:14550 from 18570; each receives on the port it sends from
and also answers whoever last sent to it (PX4 replies to the sender's address). The vehicle sends
first (HEARTBEAT at 1 Hz), so a client listening with ``udpin://0.0.0.0:14540`` learns it.

A :class:`Link` is one socket with its MAVLink encoder (and signer), its frame decoder, its peers
and its stream schedule; what arrives on it goes to :mod:`vehicle_sim.mavlink_server.receiver`.
"""

from __future__ import annotations

import math
import socket
from collections import deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from vehicle_sim import mavlink_telemetry as tm
from vehicle_sim.mavlink_frames import FrameDecoder, FrameGate
from vehicle_sim.mavlink_pack import fast_packable, pack_unsigned

__all__ = ["COMPONENT_ID", "SYSTEM_ID", "Link", "LinkConfig", "addressed_to_us", "default_links"]

M = mavlink

#: The vehicle's MAVLink system and component id (PX4 SITL instance 0: MAV_SYS_ID 1, autopilot).
SYSTEM_ID = 1
COMPONENT_ID = 1


def addressed_to_us(target_system: int, target_component: int) -> bool:
    """True for a message to our system and component, either of them 0 meaning broadcast."""
    return target_system in (0, SYSTEM_ID) and target_component in (0, COMPONENT_ID)


@dataclass(frozen=True)
class LinkConfig:
    """One UDP link.

    name: "api" or "gcs" (for logs and stats); bind_host/bind_port: the local socket (it sends
    from and receives on it); remote_host/remote_port: where it sends before anyone talks to it;
    rates_hz: default stream rates [Hz] by message id.
    """

    name: str
    bind_host: str
    bind_port: int
    remote_host: str
    remote_port: int
    rates_hz: dict[int, float] = field(default_factory=dict)


def default_links(
    *,
    bind_host: str = "127.0.0.1",
    api_local_port: int = 14580,
    api_remote_host: str = "127.0.0.1",
    api_remote_port: int = 14540,
    gcs_local_port: int | None = 18570,
    gcs_remote_host: str = "127.0.0.1",
    gcs_remote_port: int = 14550,
) -> list[LinkConfig]:
    """PX4 SITL's two links (gcs_local_port None: API link only)."""
    links = [
        LinkConfig("api", bind_host, api_local_port, api_remote_host, api_remote_port,
                   dict(tm.ONBOARD_RATES_HZ)),
    ]
    if gcs_local_port is not None:
        links.append(
            LinkConfig("gcs", bind_host, gcs_local_port, gcs_remote_host, gcs_remote_port,
                       dict(tm.GCS_RATES_HZ))
        )
    return links


class Link:
    """A UDP socket with its encoder, decoder, peers and stream schedule.

    Args:
        config: the link's addresses and default rates.
        gate: the frame gate of its decoder (None: accept all; signing plugs in here).
        signer: a :class:`vehicle_sim.mavlink_signing.SigningGate` that signs what it sends, or
            None (unsigned).
        link_id: the MAVLink 2 signing link id of this link.
    """

    def __init__(self, config: LinkConfig, gate: FrameGate | None, signer=None,
                 link_id: int = 0) -> None:
        self.config = config
        self.name = config.name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((config.bind_host, config.bind_port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.remote: tuple[str, int] = (config.remote_host, config.remote_port)
        self.last_sender: tuple[str, int] | None = None
        self.decoder = FrameDecoder(config.name, gate)
        self.mav = M.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
        self.signer = signer  # vehicle_sim.mavlink_signing.SigningGate: sign what we send
        if signer is not None:
            signer.configure_outgoing(self.mav, link_id)
        self.default_rates: dict[int, float] = dict(config.rates_hz)
        self.rates: dict[int, float] = dict(config.rates_hz)
        self.next_due: dict[int, float] = {}
        self.next_any = -math.inf  # earliest entry of next_due
        self.param_queue: deque[int] = deque()
        #: MAVLink header seq of the last frame packed for sending (None: none yet), announced in
        #: the lockstep clock sample (``mavlink_seq``)
        self.last_seq: int | None = None
        self.tx_packets = 0
        self.tx_errors = 0

    def peers(self) -> list[tuple[str, int]]:
        """Where a frame for everyone goes: the configured remote and the last sender."""
        if self.last_sender is None or self.last_sender == self.remote:
            return [self.remote]
        return [self.remote, self.last_sender]

    def pack(self, msg: mavlink.MAVLink_message) -> bytes | None:
        """The frame of msg (signed if the link signs), or None if a field is out of range."""
        mav = self.mav
        if self.signer is not None:
            self.signer.prepare_outgoing(mav)
        try:
            if not mav.signing.sign_outgoing and fast_packable(msg):
                # the same bytes as msg.pack(mav), several times cheaper (vehicle_sim.mavlink_pack)
                buf = pack_unsigned(msg, mav.seq, mav.srcSystem, mav.srcComponent)
            else:
                buf = msg.pack(mav)
        except Exception:  # struct.error on an out-of-range field: never kill the loop
            self.tx_errors += 1
            return None
        self.last_seq = self.mav.seq
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, msg: mavlink.MAVLink_message, to: tuple[str, int] | None = None) -> None:
        """Send msg to one address, or to every peer."""
        buf = self.pack(msg)
        if buf is None:
            return
        for addr in [to] if to is not None else self.peers():
            try:
                self.sock.sendto(buf, addr)
                self.tx_packets += 1
            except OSError:  # nobody listening (ICMP port unreachable), buffer full...
                self.tx_errors += 1

    def set_rate(self, msg_id: int, rate_hz: float, now_s: float) -> None:
        """Stream msg_id at rate_hz [Hz] from sim time now_s [s] on (0: stop it)."""
        self.rates[msg_id] = rate_hz
        if rate_hz > 0:
            self.next_due[msg_id] = now_s
            self.next_any = min(self.next_any, now_s)
        else:
            self.next_due.pop(msg_id, None)

    def close(self) -> None:
        self.sock.close()
