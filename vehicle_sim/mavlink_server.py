"""The MAVLink 2 endpoint of the simulator, served as PX4 SITL serves it.

Two UDP links, like PX4 SITL: the API/offboard link sends to 127.0.0.1:14540 from local port
14580, the GCS link sends to 127.0.0.1:14550 from 18570; each receives on the port it sends from
and also answers whoever last sent to it (PX4 replies to the sender's address). The vehicle sends
first (HEARTBEAT at 1 Hz), so a client listening with ``udpin://0.0.0.0:14540`` learns it.

Receive path (see :mod:`vehicle_sim.mavlink_frames`): datagram -> candidate frames -> gate
(MAVLink 2 signing slots in here) -> CRC check and decode -> target check -> handler. Every
malformed, foreign or non-finite input is dropped and counted in :attr:`MavlinkServer.stats`,
or refused with a COMMAND_ACK / STATUSTEXT in PX4's words; no handler exception escapes.

PX4 behaviour reproduced (PX4-Autopilot ``src/modules/mavlink/mavlink_receiver.cpp``,
``mavlink_parameters.cpp``, ``commander``):

* commands are accepted when ``target_system`` is ours and ``target_component`` is ours or 0
  (REQUEST_AUTOPILOT_CAPABILITIES / REQUEST_PROTOCOL_VERSION also for target_system 0); other
  targets are ignored without an ACK;
* NAV_RETURN_TO_LAUNCH (20) -> AUTO.RTL as well;
* SET_MESSAGE_INTERVAL: interval 0 -> default rate, < 0 -> off, HEARTBEAT or an unknown
  message -> FAILED; REQUEST_MESSAGE of a message it cannot send -> DENIED; unknown commands
  -> UNSUPPORTED;
* INT32 parameters travel bytewise in the float field with MAV_PARAM_TYPE_INT32 (a PARAM_SET
  that declares REAL32 for an INT32 parameter is read as a float value, where PX4 would copy the
  bits); PARAM_REQUEST_LIST sends the parameters only, not PX4's leading ``_HASH_CHECK``;
* SET_POSITION_TARGET_LOCAL_NED: ignored fields become "not controlled", the control mode is
  inferred from what remains; frames LOCAL_NED and BODY_NED (velocity rotated by yaw only,
  acceleration by the attitude, position ignored); anything else "coordinate frame N
  unsupported".

Beyond PX4 (the simulator is stricter): a NaN or infinite value in any *used* field of a setpoint,
odometry or vision message drops the message (counted, and a STATUSTEXT at most once a second),
so no non-finite number ever reaches the controllers.
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from aerial_interfaces.frames import (
    enu_to_ned,
    euler_zyx_to_quat,
    flu_to_frd,
    quat_to_euler_zyx,
    quat_to_matrix,
)
from vehicle_sim import mavlink_telemetry as tm
from vehicle_sim.commander import AttitudeSetpoint, MavResult, OffboardSetpoint, Reply
from vehicle_sim.mavlink_frames import FrameDecoder, FrameGate
from vehicle_sim.params import ParamError

M = mavlink

SYSTEM_ID = 1
COMPONENT_ID = 1
FORCE_MAGIC = 21196
MAX_STREAM_RATE_HZ = 1000.0
INT32_MAX = 2**31 - 1

_SEV_INFO = M.MAV_SEVERITY_INFO
_SEV_CRITICAL = M.MAV_SEVERITY_CRITICAL

# SET_POSITION_TARGET_LOCAL_NED type_mask bits.
_X, _Y, _Z = 1, 2, 4
_VX, _VY, _VZ = 8, 16, 32
_AX, _AY, _AZ = 64, 128, 256
_FORCE = 512
_YAW, _YAW_RATE = 1024, 2048
# SET_ATTITUDE_TARGET type_mask bits.
_ROLL_RATE_IGN, _PITCH_RATE_IGN, _YAW_RATE_IGN = 1, 2, 4
_THRUST_BODY_SET, _THROTTLE_IGN, _ATTITUDE_IGN = 32, 64, 128

#: ODOMETRY estimator types EKF2 fuses as external vision (UNKNOWN kept for legacy, as PX4).
_VISION_ESTIMATORS = frozenset(
    {
        M.MAV_ESTIMATOR_TYPE_UNKNOWN,
        M.MAV_ESTIMATOR_TYPE_NAIVE,
        M.MAV_ESTIMATOR_TYPE_VISION,
        M.MAV_ESTIMATOR_TYPE_VIO,
    }
)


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


class _Link:
    """A UDP socket with its encoder, decoder, peers and stream schedule."""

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
        if self.last_sender is None or self.last_sender == self.remote:
            return [self.remote]
        return [self.remote, self.last_sender]

    def pack(self, msg: mavlink.MAVLink_message) -> bytes | None:
        if self.signer is not None:
            self.signer.prepare_outgoing(self.mav)
        try:
            buf = msg.pack(self.mav)
        except Exception:  # struct.error on an out-of-range field: never kill the loop
            self.tx_errors += 1
            return None
        self.last_seq = self.mav.seq
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, msg: mavlink.MAVLink_message, to: tuple[str, int] | None = None) -> None:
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
        self.rates[msg_id] = rate_hz
        if rate_hz > 0:
            self.next_due[msg_id] = now_s
            self.next_any = min(self.next_any, now_s)
        else:
            self.next_due.pop(msg_id, None)

    def close(self) -> None:
        self.sock.close()


class MavlinkServer:
    """Serves one :class:`vehicle_sim.vehicle.VehicleSim` over MAVLink 2 / UDP.

    Call :meth:`poll` to receive and handle everything pending, :meth:`update` after each physics
    chunk to stream telemetry and forward the commander's STATUSTEXTs.

    Args:
        vehicle: the simulated vehicle.
        links: the UDP links (see :func:`default_links`).
        origin: (latitude_deg, longitude_deg, altitude_amsl_m) of the local NED origin.
        gate: the frame gate of every link (None: accept all; issue 7 plugs signing in here).
        signer: signs every frame sent (a :class:`vehicle_sim.mavlink_signing.SigningGate`, the
            n-th link with link id n); None sends unsigned frames.
        wall_clock: monotonic wall clock [s] (heartbeats never pause longer than 1 s of it).
        heartbeat_by_wall: False: heartbeats follow sim time only (lockstep: what is sent must not
            depend on the wall clock).
        unix_epoch_at_start_s: the UNIX time [s] sim time 0 maps to in SYSTEM_TIME (None: the
            wall clock at start-up).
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
        self._links: list[_Link] = []
        try:
            for link_id, cfg in enumerate(links):
                self._links.append(_Link(cfg, gate, signer, link_id))
        except OSError:
            self.close()
            raise
        self._socks = [link.sock for link in self._links]
        self._signer = signer
        if unix_epoch_at_start_s is None:
            unix_epoch_at_start_s = time.time() - float(vehicle.time_s)
        self.telemetry = tm.TelemetryBuilder(
            vehicle, origin=origin, unix_epoch_at_start_s=unix_epoch_at_start_s
        )
        #: Counters of everything dropped or refused (name -> count).
        self.counters: Counter[str] = Counter()
        self._last_warning_s: dict[str, float] = {}
        self._last_heartbeat_wall = -math.inf
        self._last_vision_s = -math.inf
        #: (srcSystem, srcComponent) -> MAVLink header seq of the last frame decoded from it (on
        #: any link, before its handler; lockstep waits for the frames a peer's ack names)
        self.rx_seq: dict[tuple[int, int], int] = {}
        self._handlers = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            M.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            M.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            M.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_set_position_target_local_ned,
            M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_set_attitude_target,
            M.MAVLINK_MSG_ID_ODOMETRY: self._on_odometry,
            M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE: self._on_vision_position_estimate,
            M.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            M.MAVLINK_MSG_ID_PING: self._on_ping,
        }
        now = float(vehicle.time_s)
        for link in self._links:
            for msg_id, rate in link.rates.items():
                if rate > 0:
                    link.next_due[msg_id] = now

    # ------------------------------------------------------------------ public API
    @property
    def links(self) -> list[_Link]:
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
                    data, addr = link.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # ICMP errors of earlier sends surface here on Linux
                    self.counters["rx.socket_errors"] += 1
                    continue
                count += 1
                self._handle_datagram(link, data, addr)
        return count

    def update(self) -> None:
        """Stream the telemetry that is due at the vehicle's sim time; forward STATUSTEXTs."""
        now = float(self.vehicle.time_s)
        wall = self._wall()
        self.telemetry.vision_fresh = (now - self._last_vision_s) < 0.5
        for text in self.vehicle.commander.drain_statustexts():
            self.send_statustext(*text)
        heartbeat_by_wall = self._heartbeat_by_wall and wall - self._last_heartbeat_wall >= 1.0
        sent_heartbeat = False
        for link in self._links:
            if link.param_queue:
                self._send_queued_params(link)
            if now < link.next_any and not heartbeat_by_wall:
                continue  # nothing due on this link (the common case between stream ticks)
            due = link.next_due
            for msg_id, t_due in list(due.items()):
                if now < t_due and not (msg_id == tm.HEARTBEAT and heartbeat_by_wall):
                    continue
                rate = link.rates.get(msg_id, 0.0)
                if rate <= 0:
                    due.pop(msg_id, None)
                    continue
                period = 1.0 / rate
                nxt = t_due + period
                due[msg_id] = nxt if nxt > now else now + period
                msg = self.telemetry.build(msg_id)
                if msg is not None:
                    link.send(msg)
                    if msg_id == tm.HEARTBEAT:
                        sent_heartbeat = True
            link.next_any = min(due.values(), default=math.inf)
        if sent_heartbeat:
            self._last_heartbeat_wall = wall

    def send_statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link; long texts are chunked (MAVLink 2 id/chunk_seq)."""
        raw = text.encode("ascii", errors="replace")
        if len(raw) <= 50:
            chunks = [raw]
            chunk_id = 0
        else:
            chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
            if len(chunks[-1]) == 50:
                chunks.append(b"")
            self.counters["tx.statustext_chunked"] += 1
            chunk_id = 1 + self.counters["tx.statustext_chunked"] % 65535
        for seq, chunk in enumerate(chunks):
            msg = M.MAVLink_statustext_message(int(severity) & 0xFF, chunk, chunk_id, seq)
            for link in self._links:
                link.send(msg)

    def close(self) -> None:
        for link in self._links:
            link.close()

    # ------------------------------------------------------------------ receive path
    def _handle_datagram(self, link: _Link, data: bytes, addr: tuple[str, int]) -> None:
        messages = link.decoder.decode_datagram(data)
        if messages:
            link.last_sender = addr  # PX4 answers whoever talks to it
        rx_seq = self.rx_seq
        for msg in messages:
            rx_seq[(msg.get_srcSystem(), msg.get_srcComponent())] = msg.get_seq()
            if msg.get_srcSystem() == SYSTEM_ID and msg.get_srcComponent() == COMPONENT_ID:
                self.counters["rx.own_id_ignored"] += 1
                continue
            handler = self._handlers.get(msg.get_msgId())
            if handler is None:
                self.counters["rx.unhandled"] += 1
                continue
            try:
                handler(link, msg, addr)
            except Exception as exc:  # a handler bug must never stop the simulator
                self.counters["rx.handler_errors"] += 1
                self._warn_limited(
                    "handler", f"{msg.get_type()}: internal error {type(exc).__name__}"
                )

    def _warn_limited(self, key: str, text: str, severity: int = _SEV_CRITICAL) -> None:
        """A STATUSTEXT at most once per sim second per key (input-rejection reports)."""
        now = float(self.vehicle.time_s)
        if now - self._last_warning_s.get(key, -math.inf) >= 1.0:
            self._last_warning_s[key] = now
            self.send_statustext(severity, text)

    @staticmethod
    def _for_us(target_system: int, target_component: int) -> bool:
        return target_system in (0, SYSTEM_ID) and target_component in (0, COMPONENT_ID)

    def _reply(self, link: _Link, addr, reply: Reply, command: int, msg) -> None:
        for severity, text in reply.statustexts:
            self.send_statustext(severity, text)
        self._ack(link, addr, command, int(reply.result), msg)

    def _ack(self, link: _Link, addr, command: int, result: int, msg) -> None:
        ack = M.MAVLink_command_ack_message(
            command & 0xFFFF, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        link.send(ack, to=addr)
        self.counters[f"tx.ack.{MavResult(result).name}"] += 1

    # ------------------------------------------------------------------ handlers
    def _on_heartbeat(self, link: _Link, msg, addr) -> None:
        self.counters["rx.heartbeat"] += 1

    def _on_timesync(self, link: _Link, msg, addr) -> None:
        if msg.tc1 == 0:  # a request: answer with our (sim) time in ns, as PX4's MavlinkTimesync
            reply = M.MAVLink_timesync_message(int(float(self.vehicle.time_s) * 1e9), msg.ts1)
            link.send(reply, to=addr)

    def _on_ping(self, link: _Link, msg, addr) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            reply = M.MAVLink_ping_message(
                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
            )
            link.send(reply, to=addr)

    def _on_set_mode(self, link: _Link, msg, addr) -> None:
        # PX4 turns SET_MODE into DO_SET_MODE; the commander's ACK names command 176.
        if msg.target_system != SYSTEM_ID:
            self.counters["rx.other_target"] += 1
            return
        self._do_set_mode(
            link, addr, msg, float(msg.base_mode), float((msg.custom_mode >> 16) & 0xFF),
            float((msg.custom_mode >> 24) & 0xFF),
        )

    def _on_command_long(self, link: _Link, msg, addr) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7]
        before = float(np.nextafter(np.float32(INT32_MAX), np.float32(0)))
        after = float(np.nextafter(np.float32(INT32_MAX), np.float32(np.inf)))
        if self._command_target_ok(msg) and before <= msg.param5 <= after and before <= msg.param6 <= after:
            # INT32_MAX sent in a COMMAND_LONG instead of a COMMAND_INT (PX4 denies it).
            self._ack(link, addr, msg.command, MavResult.DENIED, msg)
            return
        self._handle_command(link, addr, msg, msg.command, params)

    def _on_command_int(self, link: _Link, msg, addr) -> None:
        if self._command_target_ok(msg) and msg.x == 0x7FF80000 and msg.y == 0x7FF80000:
            self._ack(link, addr, msg.command, MavResult.DENIED, msg)  # NaN sent as int (PX4)
            return
        if msg.x == INT32_MAX and msg.y == INT32_MAX:
            p5, p6 = math.nan, math.nan
        else:
            p5, p6 = msg.x / 1e7, msg.y / 1e7
        params = [msg.param1, msg.param2, msg.param3, msg.param4, p5, p6, msg.z]
        self._handle_command(link, addr, msg, msg.command, params)

    @staticmethod
    def _command_target_ok(msg) -> bool:
        if msg.command in (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                           M.MAV_CMD_REQUEST_PROTOCOL_VERSION):
            return msg.target_system in (0, SYSTEM_ID)
        return msg.target_system == SYSTEM_ID and msg.target_component in (0, COMPONENT_ID)

    def _handle_command(self, link: _Link, addr, msg, command: int, p: list[float]) -> None:
        if not self._command_target_ok(msg):
            self.counters["rx.other_target"] += 1  # PX4: "Ignore command", no ACK
            return
        self.counters[f"rx.command.{command}"] += 1
        c = self.vehicle.commander
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or round(p[0]) not in (0, 1):
                self.send_statustext(_SEV_CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
                self._ack(link, addr, command, MavResult.DENIED, msg)
                return
            forced = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
            reply = c.arm(force=forced) if round(p[0]) == 1 else c.disarm(force=forced)
            self._reply(link, addr, reply, command, msg)
        elif command == M.MAV_CMD_DO_SET_MODE:
            self._do_set_mode(link, addr, msg, p[0], p[1], p[2])
        elif command == M.MAV_CMD_NAV_TAKEOFF:
            altitude_m = None
            if math.isfinite(p[6]):  # param7 is AMSL on PX4; the commander wants above home
                home_amsl = self.telemetry.origin[2] - float(self.vehicle.home_position_ned[2])
                altitude_m = float(p[6]) - home_amsl
            self._reply(link, addr, c.takeoff(altitude_m), command, msg)
        elif command == M.MAV_CMD_NAV_LAND:
            self._reply(link, addr, c.land(), command, msg)
        elif command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._reply(link, addr, c.return_to_launch(), command, msg)
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(link, addr, command, self._set_message_interval(link, p[0], p[1]), msg)
        elif command == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(round(p[0])) if math.isfinite(p[0]) else -1
            self._ack(link, addr, command, self._request_message(link, msg_id), msg)
        elif command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(link, addr, command, self._request_message(link, tm.AUTOPILOT_VERSION), msg)
        elif command == M.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            # PROTOCOL_VERSION is not in the common dialect: PX4 answers DENIED when it cannot
            # send a requested message.
            self._ack(link, addr, command, MavResult.DENIED, msg)
        elif command == M.MAV_CMD_GET_HOME_POSITION:
            self._ack(link, addr, command, self._request_message(link, tm.HOME_POSITION), msg)
        else:
            self._ack(link, addr, command, MavResult.UNSUPPORTED, msg)

    def _do_set_mode(self, link: _Link, addr, msg, base: float, main: float, sub: float) -> None:
        command = M.MAV_CMD_DO_SET_MODE
        c = self.vehicle.commander
        if not all(math.isfinite(v) for v in (base, main, sub)):
            self.send_statustext(_SEV_CRITICAL, "DO_SET_MODE: non-finite parameter rejected")
            self._ack(link, addr, command, MavResult.DENIED, msg)
            return
        base_mode = int(base)
        if base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            reply = c.set_mode(int(main), int(sub))
        elif base_mode & M.MAV_MODE_FLAG_AUTO_ENABLED:
            reply = c.set_mode(4, 4)  # PX4: the AUTO flag alone means AUTO.MISSION
        else:
            reply = Reply(MavResult.DENIED, [(_SEV_CRITICAL, "Unsupported base mode")])
        self._reply(link, addr, reply, command, msg)

    def _set_message_interval(self, link: _Link, msg_id_f: float, interval_us: float) -> MavResult:
        if not (math.isfinite(msg_id_f) and math.isfinite(interval_us)):
            return MavResult.FAILED
        msg_id = int(msg_id_f + 0.5)
        if msg_id == tm.HEARTBEAT or msg_id not in tm.STREAMABLE:
            return MavResult.FAILED
        now = float(self.vehicle.time_s)
        if interval_us < -1e-5:
            rate = 0.0
        elif interval_us > 1e-5:
            rate = min(MAX_STREAM_RATE_HZ, 1e6 / interval_us)
        else:
            rate = link.default_rates.get(msg_id, 0.0)
        link.set_rate(msg_id, rate, now)
        return MavResult.ACCEPTED

    def _request_message(self, link: _Link, msg_id: int) -> MavResult:
        if msg_id < 0 or not (msg_id in tm.STREAMABLE or msg_id in tm.REQUEST_ONLY):
            return MavResult.DENIED
        msg = self.telemetry.build(msg_id)
        if msg is None:
            return MavResult.DENIED
        link.send(msg)
        return MavResult.ACCEPTED

    # ------------------------------------------------------------------ parameters
    def _param_value(self, name: str) -> mavlink.MAVLink_message:
        params = self.vehicle.params
        value = params.get(name)
        if params.is_int(name):
            ptype, fval = M.MAV_PARAM_TYPE_INT32, tm.int32_as_float(int(value))
        else:
            ptype, fval = M.MAV_PARAM_TYPE_REAL32, float(value)
        return M.MAVLink_param_value_message(
            name.encode("ascii"), fval, ptype, len(params), params.index(name)
        )

    def _on_param_request_list(self, link: _Link, msg, addr) -> None:
        if msg.target_system != SYSTEM_ID or msg.target_component not in (0, COMPONENT_ID):
            self.counters["rx.other_target"] += 1
            return
        link.param_queue.clear()
        link.param_queue.extend(range(len(self.vehicle.params)))

    def _send_queued_params(self, link: _Link, budget: int = 10) -> None:
        names = None
        while link.param_queue and budget > 0:
            if names is None:
                names = self.vehicle.params.names()
            index = link.param_queue.popleft()
            if index < len(names):
                link.send(self._param_value(names[index]))
            budget -= 1

    def _on_param_request_read(self, link: _Link, msg, addr) -> None:
        if msg.target_system != SYSTEM_ID or msg.target_component not in (0, COMPONENT_ID):
            self.counters["rx.other_target"] += 1
            return
        params = self.vehicle.params
        if msg.param_index >= 0:
            names = params.names()
            if msg.param_index >= len(names):
                self.send_statustext(_SEV_INFO, f"[pm] unknown param ID: {msg.param_index}")
                self.counters["rx.param_unknown"] += 1
                return
            link.send(self._param_value(names[msg.param_index]), to=addr)
            return
        name = str(msg.param_id)
        if name not in params:
            self.counters["rx.param_unknown"] += 1  # PX4 stays silent for an unknown name
            return
        link.send(self._param_value(name), to=addr)

    def _on_param_set(self, link: _Link, msg, addr) -> None:
        if msg.target_system != SYSTEM_ID or msg.target_component not in (0, COMPONENT_ID):
            self.counters["rx.other_target"] += 1
            return
        params = self.vehicle.params
        name = str(msg.param_id)
        if name not in params:
            self.send_statustext(_SEV_INFO, f"[pm] unknown param: {name}")
            self.counters["rx.param_unknown"] += 1
            return
        integer_types = (
            M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT16,
            M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT32,
        )
        if msg.param_type in integer_types:
            value: float = float(tm.float_as_int32(msg.param_value))  # bytewise, as PX4
        else:
            value = float(msg.param_value)
        try:
            params.set(name, value)
        except ParamError as exc:
            self.counters["rx.param_rejected"] += 1
            self.send_statustext(_SEV_CRITICAL, f"[pm] {exc}")
        # PX4 answers every PARAM_SET with the (new or unchanged) value, on every link.
        reply = self._param_value(name)
        for each in self._links:
            each.send(reply)

    # ------------------------------------------------------------------ offboard
    def _drop_nonfinite(self, what: str, field_name: str) -> None:
        self.counters[f"rx.nonfinite.{what}"] += 1
        self._warn_limited(f"nonfinite.{what}.{field_name}",
                           f"{what}: non-finite {field_name}, dropped")

    def _on_set_position_target_local_ned(self, link: _Link, msg, addr) -> None:
        what = "SET_POSITION_TARGET_LOCAL_NED"
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["rx.other_target"] += 1
            return
        mask = msg.type_mask
        values = {
            "x": (msg.x, _X), "y": (msg.y, _Y), "z": (msg.z, _Z),
            "vx": (msg.vx, _VX), "vy": (msg.vy, _VY), "vz": (msg.vz, _VZ),
            "afx": (msg.afx, _AX), "afy": (msg.afy, _AY), "afz": (msg.afz, _AZ),
            "yaw": (msg.yaw, _YAW), "yaw_rate": (msg.yaw_rate, _YAW_RATE),
        }
        frame = msg.coordinate_frame
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED):
            self.counters["rx.setpoint_rejected.frame"] += 1
            self._warn_limited(f"frame{frame}", f"{what} coordinate frame {frame} unsupported")
            return

        def used(*names: str) -> list[str]:
            return [n for n in names if not (mask & values[n][1])]

        check = used("vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")
        if frame == M.MAV_FRAME_LOCAL_NED:
            check += used("x", "y", "z")
        for n in check:
            if not math.isfinite(values[n][0]):
                self._drop_nonfinite(what, n)
                return

        def vec(names: tuple[str, str, str]) -> tuple | None:
            items = tuple(None if mask & values[n][1] else float(values[n][0]) for n in names)
            return None if all(v is None for v in items) else items

        position = vec(("x", "y", "z")) if frame == M.MAV_FRAME_LOCAL_NED else None
        velocity = vec(("vx", "vy", "vz"))
        acceleration = vec(("afx", "afy", "afz"))
        if frame == M.MAV_FRAME_BODY_NED:
            q = self.vehicle.estimate().quaternion_wxyz
            if velocity is not None and not (mask & (_VX | _VY | _VZ)):
                _, _, yaw = quat_to_euler_zyx(q)
                bx, by, bz = velocity
                cy, sy = math.cos(yaw), math.sin(yaw)
                velocity = (cy * bx - sy * by, sy * bx + cy * by, bz)
            elif velocity is not None:
                velocity = None  # PX4: a partly ignored body velocity is ignored entirely
            if acceleration is not None and not (mask & (_AX | _AY | _AZ)):
                acceleration = tuple(float(v) for v in quat_to_matrix(q) @ np.array(acceleration))
            elif acceleration is not None:
                acceleration = None
        if acceleration is not None and mask & _FORCE:
            self.counters["rx.setpoint_rejected.force"] += 1
            self._warn_limited("force", f"{what} force not supported")
            return
        if position is None and velocity is None and acceleration is None:
            self.counters["rx.setpoint_rejected.invalid"] += 1
            self._warn_limited("invalid", f"{what} invalid")
            return
        sp = OffboardSetpoint(
            position_ned=position,
            velocity_ned=velocity,
            acceleration_ned=acceleration,
            yaw_rad=None if mask & _YAW else float(msg.yaw),
            yaw_rate_rad_s=None if mask & _YAW_RATE else float(msg.yaw_rate),
        )
        reply = self.vehicle.commander.offboard_setpoint(sp)
        if reply.result != MavResult.ACCEPTED:
            self.counters["rx.setpoint_rejected.commander"] += 1
            for severity, text in reply.statustexts:
                self._warn_limited(f"commander:{text}", text, severity)
            return
        self.counters["rx.setpoints.position"] += 1
        self.telemetry.setpoints.position = sp
        self.telemetry.setpoints.position_type_mask = mask
        self.telemetry.setpoints.attitude = None  # the commander flies the latest kind only

    def _on_set_attitude_target(self, link: _Link, msg, addr) -> None:
        what = "SET_ATTITUDE_TARGET"
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["rx.other_target"] += 1
            return
        mask = msg.type_mask
        use_attitude = not (mask & _ATTITUDE_IGN)
        use_rates = not (mask & _ROLL_RATE_IGN) and not (mask & _PITCH_RATE_IGN)
        if not (use_attitude or use_rates):
            self.counters["rx.setpoint_rejected.invalid"] += 1  # PX4 ignores it silently
            return
        quaternion = None
        if use_attitude:
            q = [float(v) for v in msg.q]
            if not all(math.isfinite(v) for v in q):
                self._drop_nonfinite(what, "q")
                return
            norm = math.sqrt(sum(v * v for v in q))
            if norm < 0.5:
                self.counters["rx.setpoint_rejected.quaternion"] += 1
                self._warn_limited("attq", f"{what}: quaternion norm {norm:.3f} invalid")
                return
            quaternion = tuple(v / norm for v in q)
        rates = None
        if use_rates:
            r = [msg.body_roll_rate, msg.body_pitch_rate,
                 0.0 if mask & _YAW_RATE_IGN else msg.body_yaw_rate]
            if not all(math.isfinite(v) for v in r):
                self._drop_nonfinite(what, "body rates")
                return
            rates = tuple(float(v) for v in r)
        thrust_body = getattr(msg, "thrust_body", None)  # not in every dialect version
        if mask & _THRUST_BODY_SET and thrust_body is not None:
            tb = [float(v) for v in thrust_body]
            if not all(math.isfinite(v) for v in tb):
                self._drop_nonfinite(what, "thrust_body")
                return
            thrust = -tb[2]  # multicopter: thrust along -z body
        elif mask & _THROTTLE_IGN:
            thrust = 0.0
        else:
            thrust = float(msg.thrust)
            if not math.isfinite(thrust):
                self._drop_nonfinite(what, "thrust")
                return
        if not 0.0 <= thrust <= 1.0:
            self.counters["rx.setpoint_rejected.thrust"] += 1
            self._warn_limited("thrust", f"{what}: thrust {thrust:.3f} outside [0, 1]")
            return
        sp = AttitudeSetpoint(quaternion_wxyz=quaternion, body_rates_frd=rates, thrust=thrust)
        reply = self.vehicle.commander.offboard_setpoint(sp)
        if reply.result != MavResult.ACCEPTED:
            self.counters["rx.setpoint_rejected.commander"] += 1
            for severity, text in reply.statustexts:
                self._warn_limited(f"commander:{text}", text, severity)
            return
        self.counters["rx.setpoints.attitude"] += 1
        self.telemetry.setpoints.attitude = sp
        self.telemetry.setpoints.attitude_type_mask = mask
        self.telemetry.setpoints.position = None

    # ------------------------------------------------------------------ external vision
    def _vision_stamp(self, usec: int) -> float | None:
        """A client's timestamp [us] if it is on our sim clock (within 1 s), else None (now)."""
        if usec <= 0:
            return None
        stamp = usec * 1e-6
        now = float(self.vehicle.time_s)
        return stamp if abs(stamp - now) <= 1.0 else None

    def _on_vision_position_estimate(self, link: _Link, msg, addr) -> None:
        what = "VISION_POSITION_ESTIMATE"
        values = (msg.x, msg.y, msg.z, msg.roll, msg.pitch, msg.yaw)
        if not all(math.isfinite(v) for v in values):
            self._drop_nonfinite(what, "pose")
            return
        q = euler_zyx_to_quat(msg.roll, msg.pitch, msg.yaw)
        self.vehicle.feed_external_vision(
            (float(msg.x), float(msg.y), float(msg.z)),
            quaternion_wxyz=tuple(float(v) for v in q),
            stamp_s=self._vision_stamp(msg.usec),
        )
        self.counters["rx.vision.fused"] += 1
        self._last_vision_s = float(self.vehicle.time_s)

    def _on_odometry(self, link: _Link, msg, addr) -> None:
        what = "ODOMETRY"
        estimator = msg.estimator_type
        if estimator == M.MAV_ESTIMATOR_TYPE_MOCAP:
            # PX4 routes MOCAP odometry to mocap_odometry, which EKF2 does not fuse.
            self.counters["rx.odometry.mocap_not_fused"] += 1
            return
        if estimator not in _VISION_ESTIMATORS:
            self.counters["rx.odometry.unsupported_estimator"] += 1
            self._warn_limited(f"odom_est{estimator}",
                               f"ODOMETRY: estimator_type {estimator} unsupported")
            return
        p = [float(msg.x), float(msg.y), float(msg.z)]
        if not all(math.isfinite(v) for v in p):
            self._drop_nonfinite(what, "position")
            return
        frame = msg.frame_id
        if frame in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_FRD):
            position = tuple(p)
        elif frame == M.MAV_FRAME_LOCAL_ENU:
            position = tuple(float(v) for v in enu_to_ned(p))
        elif frame == M.MAV_FRAME_LOCAL_FLU:
            position = tuple(float(v) for v in flu_to_frd(p))
        else:
            self.counters["rx.odometry.unsupported_frame"] += 1
            self._warn_limited(f"odom_frame{frame}", f"{what}: frame_id {frame} unsupported")
            return
        q = [float(v) for v in msg.q]
        quaternion = None
        if all(math.isfinite(v) for v in q) and math.sqrt(sum(v * v for v in q)) > 0.5:
            norm = math.sqrt(sum(v * v for v in q))
            quaternion = tuple(v / norm for v in q)
        v = [float(msg.vx), float(msg.vy), float(msg.vz)]
        velocity = None
        if all(math.isfinite(x) for x in v):
            child = msg.child_frame_id
            if child == M.MAV_FRAME_LOCAL_NED:
                velocity = tuple(v)
            elif child in (M.MAV_FRAME_BODY_FRD, M.MAV_FRAME_BODY_NED,
                           M.MAV_FRAME_BODY_OFFSET_NED):
                q_rot = quaternion if quaternion is not None else self.vehicle.estimate().quaternion_wxyz
                velocity = tuple(float(x) for x in quat_to_matrix(q_rot) @ np.array(v))
        self.vehicle.feed_external_vision(
            position, quaternion_wxyz=quaternion, velocity_ned=velocity,
            stamp_s=self._vision_stamp(msg.time_usec),
        )
        self.counters["rx.vision.fused"] += 1
        self._last_vision_s = float(self.vehicle.time_s)


def param_value_to_python(msg) -> float | int:
    """Decode a PARAM_VALUE as PX4 encodes it (INT32 bytewise); for clients and tests."""
    if msg.param_type == M.MAV_PARAM_TYPE_INT32:
        return tm.float_as_int32(msg.param_value)
    return float(msg.param_value)


def encode_param_set_value(value: float | int, is_int: bool) -> tuple[float, int]:
    """(param_value, param_type) for a PARAM_SET as PX4 expects it (INT32 bytewise)."""
    if is_int:
        return tm.int32_as_float(int(value)), M.MAV_PARAM_TYPE_INT32
    return float(value), M.MAV_PARAM_TYPE_REAL32

