"""The MAVLink 2 endpoint of the simulator: :class:`MavlinkServer` wires the pieces together.

It opens the links (:mod:`.links`), builds the handler table the receive path dispatches on
(:mod:`.receiver`), and streams telemetry (:mod:`.streams`); what each message does is in
:mod:`.commands`, :mod:`.parameters`, :mod:`.offboard` and :mod:`.vision`.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Sequence

from pymavlink.dialects.v20 import common as mavlink

from vehicle_sim import mavlink_telemetry as tm
from vehicle_sim.mavlink_frames import FrameGate
from vehicle_sim.mavlink_server.commands import CommandHandler
from vehicle_sim.mavlink_server.links import Link, LinkConfig
from vehicle_sim.mavlink_server.offboard import OffboardHandler
from vehicle_sim.mavlink_server.parameters import ParameterProtocol
from vehicle_sim.mavlink_server.receiver import Handler, LinkServices, MavlinkReceiver
from vehicle_sim.mavlink_server.reporting import Reporter
from vehicle_sim.mavlink_server.streams import send_due_streams
from vehicle_sim.mavlink_server.vision import VisionHandler

__all__ = ["MavlinkServer"]

M = mavlink


class MavlinkServer:
    """Serves one :class:`vehicle_sim.vehicle.VehicleSim` over MAVLink 2 / UDP.

    Call :meth:`poll` to receive and handle everything pending, :meth:`update` after each physics
    chunk to stream telemetry and forward the commander's STATUSTEXTs.

    Args:
        vehicle: the simulated vehicle.
        links: the UDP links (see :func:`vehicle_sim.mavlink_server.default_links`).
        origin: (latitude_deg, longitude_deg, altitude_amsl_m) of the local NED origin.
        gate: the frame gate of every link (None: accept all; issue 7 plugs signing in here).
        signer: signs every frame sent (a :class:`vehicle_sim.mavlink_signing.SigningGate`, the
            n-th link with link id n); None sends unsigned frames.
        wall_clock: monotonic wall clock [s] (heartbeats never pause longer than 1 s of it).
        heartbeat_by_wall: False: heartbeats follow sim time only (lockstep: what is sent must not
            depend on the wall clock).
        unix_epoch_at_start_s: the UNIX time [s] sim time 0 maps to in SYSTEM_TIME (None: the
            wall clock at start-up).

    Attributes:
        counters: everything dropped or refused (name -> count); rx_seq: (srcSystem,
            srcComponent) -> seq of the last frame received from it; telemetry: the builder.
    """

    def __init__(
        self,
        vehicle,
        links: Sequence[LinkConfig],
        *,
        origin: tuple[float, float, float] = tm.PX4_SITL_ORIGIN,
        gate: FrameGate | None = None,
        signer=None,
        wall_clock=time.monotonic,
        heartbeat_by_wall: bool = True,
        unix_epoch_at_start_s: float | None = None,
    ) -> None:
        self.vehicle = vehicle
        self._wall = wall_clock
        self._heartbeat_by_wall = heartbeat_by_wall
        self._links: list[Link] = []
        try:
            for link_id, cfg in enumerate(links):
                self._links.append(Link(cfg, gate, signer, link_id))
        except OSError:
            self.close()
            raise
        self._signer = signer
        if unix_epoch_at_start_s is None:
            unix_epoch_at_start_s = time.time() - float(vehicle.time_s)
        self.telemetry = tm.TelemetryBuilder(
            vehicle, origin=origin, unix_epoch_at_start_s=unix_epoch_at_start_s
        )
        self._reporter = Reporter(self._links, lambda: vehicle.time_s)
        self.counters = self._reporter.counters
        self._last_heartbeat_wall = -math.inf
        services = LinkServices(lambda: vehicle.time_s, self._reporter)
        commands = CommandHandler(vehicle, self.telemetry, self._reporter)
        self._params = ParameterProtocol(vehicle, self._links, self._reporter)
        offboard = OffboardHandler(vehicle, self.telemetry, self._reporter)
        self._vision = VisionHandler(vehicle, self._reporter)
        handlers: dict[int, Handler] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: services.on_heartbeat,
            M.MAVLINK_MSG_ID_COMMAND_LONG: commands.on_command_long,
            M.MAVLINK_MSG_ID_COMMAND_INT: commands.on_command_int,
            M.MAVLINK_MSG_ID_SET_MODE: commands.on_set_mode,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._params.on_param_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._params.on_param_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: self._params.on_param_set,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                offboard.on_set_position_target_local_ned,
            M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: offboard.on_set_attitude_target,
            M.MAVLINK_MSG_ID_ODOMETRY: self._vision.on_odometry,
            M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE: self._vision.on_vision_position_estimate,
            M.MAVLINK_MSG_ID_TIMESYNC: services.on_timesync,
            M.MAVLINK_MSG_ID_PING: services.on_ping,
        }
        self._receiver = MavlinkReceiver(self._links, handlers, self._reporter)
        #: (srcSystem, srcComponent) -> MAVLink header seq of the last frame decoded from it (on
        #: any link, before its handler; lockstep waits for the frames a peer's ack names)
        self.rx_seq = self._receiver.rx_seq
        now = float(vehicle.time_s)
        for link in self._links:
            for msg_id, rate in link.rates.items():
                if rate > 0:
                    link.next_due[msg_id] = now

    # ------------------------------------------------------------------ public API
    @property
    def links(self) -> list[Link]:
        return list(self._links)

    def sockets(self) -> list[socket.socket]:
        """The link sockets (for select() in the main loop)."""
        return [link.sock for link in self._links]

    def local_ports(self) -> dict[str, int]:
        """Bound local port of each link (useful with port 0)."""
        return {link.name: link.sock.getsockname()[1] for link in self._links}

    @property
    def stats(self) -> dict[str, int]:
        """Every counter: receive path per link, drops and refusals, transmit."""
        out: dict[str, int] = dict(self.counters)
        out["tx.build_errors"] = self.telemetry.build_errors
        for link in self._links:
            for k, v in link.decoder.stats.as_dict().items():
                out[f"{link.name}.rx.{k}"] = v
            out[f"{link.name}.tx.packets"] = link.tx_packets
            out[f"{link.name}.tx.errors"] = link.tx_errors
        if self._signer is not None:
            out.update(self._signer.stats())
        return out

    def last_sent_seq(self) -> dict[str, int | None]:
        """Link name -> MAVLink seq of the last frame it sent (None: none yet)."""
        return {link.name: link.last_seq for link in self._links}

    def poll(self) -> int:
        """Receive and handle every pending datagram on every link; returns the number read."""
        return self._receiver.poll()

    def update(self) -> None:
        """Stream the telemetry that is due at the vehicle's sim time; forward STATUSTEXTs."""
        now = float(self.vehicle.time_s)
        wall = self._wall()
        self.telemetry.vision_fresh = self._vision.is_fresh(now)
        for text in self.vehicle.commander.drain_statustexts():
            self.send_statustext(*text)
        heartbeat_by_wall = self._heartbeat_by_wall and wall - self._last_heartbeat_wall >= 1.0
        sent_heartbeat = False
        for link in self._links:
            if link.param_queue:
                self._params.send_queued(link)
            if send_due_streams(link, self.telemetry, now, heartbeat_by_wall):
                sent_heartbeat = True
        if sent_heartbeat:
            self._last_heartbeat_wall = wall

    def send_statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link; long texts are chunked (MAVLink 2 id/chunk_seq)."""
        self._reporter.send_statustext(severity, text)

    def close(self) -> None:
        for link in self._links:
            link.close()
