"""COMMAND_LONG, COMMAND_INT and SET_MODE, handled as PX4 handles them.

PX4 behaviour reproduced (PX4-Autopilot ``src/modules/mavlink/mavlink_receiver.cpp``
``handle_message_command_long/int``, ``commander/Commander.cpp`` ``handle_command``):

* commands are accepted when ``target_system`` is ours and ``target_component`` is ours or 0
  (REQUEST_AUTOPILOT_CAPABILITIES / REQUEST_PROTOCOL_VERSION also for target_system 0); other
  targets are ignored without an ACK;
* INT32_MAX in param5/param6 of a COMMAND_LONG, and NaN sent as an int in x/y of a COMMAND_INT,
  are DENIED (they belong in the other message);
* ARM_DISARM (param2 21196 forces), DO_SET_MODE (and SET_MODE, which PX4 turns into it),
  NAV_TAKEOFF (param7 AMSL), NAV_LAND and NAV_RETURN_TO_LAUNCH go to the commander, whose
  :class:`vehicle_sim.commander.Reply` becomes the COMMAND_ACK and its STATUSTEXTs;
* SET_MESSAGE_INTERVAL: interval 0 -> default rate, < 0 -> off, HEARTBEAT or an unknown
  message -> FAILED; REQUEST_MESSAGE of a message it cannot send -> DENIED; unknown commands
  -> UNSUPPORTED.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from vehicle_sim import mavlink_telemetry as tm
from vehicle_sim.commander import MAIN_MODE_AUTO, SUB_MODE_AUTO_MISSION, MavResult, Reply
from vehicle_sim.mavlink_server.links import COMPONENT_ID, SYSTEM_ID, Link
from vehicle_sim.mavlink_server.reporting import SEV_CRITICAL, Reporter

__all__ = ["FORCE_MAGIC", "INT32_MAX", "MAX_STREAM_RATE_HZ", "CommandHandler"]

M = mavlink

#: ARM_DISARM param2 that forces the (dis)arming (PX4).
FORCE_MAGIC = 21196
#: Highest stream rate SET_MESSAGE_INTERVAL can set [Hz].
MAX_STREAM_RATE_HZ = 1000.0
INT32_MAX = 2**31 - 1


class CommandHandler:
    """Handles COMMAND_LONG, COMMAND_INT and SET_MODE for one vehicle.

    Args:
        vehicle: the simulated vehicle (its commander takes the flight commands).
        telemetry: the telemetry builder (REQUEST_MESSAGE, the origin of NAV_TAKEOFF's AMSL).
        reporter: counters and STATUSTEXTs.
    """

    def __init__(self, vehicle, telemetry: tm.TelemetryBuilder, reporter: Reporter) -> None:
        self.vehicle = vehicle
        self.telemetry = telemetry
        self._reporter = reporter
        self._counters = reporter.counters

    # ------------------------------------------------------------------ messages
    def on_set_mode(self, link: Link, msg, addr) -> None:
        # PX4 turns SET_MODE into DO_SET_MODE; the commander's ACK names command 176.
        if msg.target_system != SYSTEM_ID:
            self._counters["rx.other_target"] += 1
            return
        self._do_set_mode(
            link, addr, msg, float(msg.base_mode), float((msg.custom_mode >> 16) & 0xFF),
            float((msg.custom_mode >> 24) & 0xFF),
        )

    def on_command_long(self, link: Link, msg, addr) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7]
        before = float(np.nextafter(np.float32(INT32_MAX), np.float32(0)))
        after = float(np.nextafter(np.float32(INT32_MAX), np.float32(np.inf)))
        if self._target_ok(msg) and before <= msg.param5 <= after and before <= msg.param6 <= after:
            # INT32_MAX sent in a COMMAND_LONG instead of a COMMAND_INT (PX4 denies it).
            self._ack(link, addr, msg.command, MavResult.DENIED, msg)
            return
        self._handle_command(link, addr, msg, msg.command, params)

    def on_command_int(self, link: Link, msg, addr) -> None:
        if self._target_ok(msg) and msg.x == 0x7FF80000 and msg.y == 0x7FF80000:
            self._ack(link, addr, msg.command, MavResult.DENIED, msg)  # NaN sent as int (PX4)
            return
        if msg.x == INT32_MAX and msg.y == INT32_MAX:
            p5, p6 = math.nan, math.nan
        else:
            p5, p6 = msg.x / 1e7, msg.y / 1e7
        params = [msg.param1, msg.param2, msg.param3, msg.param4, p5, p6, msg.z]
        self._handle_command(link, addr, msg, msg.command, params)

    # ------------------------------------------------------------------ answers
    def _reply(self, link: Link, addr, reply: Reply, command: int, msg) -> None:
        for severity, text in reply.statustexts:
            self._reporter.send_statustext(severity, text)
        self._ack(link, addr, command, int(reply.result), msg)

    def _ack(self, link: Link, addr, command: int, result: int, msg) -> None:
        ack = M.MAVLink_command_ack_message(
            command & 0xFFFF, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        link.send(ack, to=addr)
        self._counters[f"tx.ack.{MavResult(result).name}"] += 1

    # ------------------------------------------------------------------ commands
    @staticmethod
    def _target_ok(msg) -> bool:
        if msg.command in (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                           M.MAV_CMD_REQUEST_PROTOCOL_VERSION):
            return msg.target_system in (0, SYSTEM_ID)
        return msg.target_system == SYSTEM_ID and msg.target_component in (0, COMPONENT_ID)

    def _handle_command(self, link: Link, addr, msg, command: int, p: list[float]) -> None:
        if not self._target_ok(msg):
            self._counters["rx.other_target"] += 1  # PX4: "Ignore command", no ACK
            return
        self._counters[f"rx.command.{command}"] += 1
        c = self.vehicle.commander
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or round(p[0]) not in (0, 1):
                self._reporter.send_statustext(
                    SEV_CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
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

    def _do_set_mode(self, link: Link, addr, msg, base: float, main: float, sub: float) -> None:
        command = M.MAV_CMD_DO_SET_MODE
        c = self.vehicle.commander
        if not all(math.isfinite(v) for v in (base, main, sub)):
            self._reporter.send_statustext(
                SEV_CRITICAL, "DO_SET_MODE: non-finite parameter rejected")
            self._ack(link, addr, command, MavResult.DENIED, msg)
            return
        base_mode = int(base)
        if base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            reply = c.set_mode(int(main), int(sub))
        elif base_mode & M.MAV_MODE_FLAG_AUTO_ENABLED:
            # PX4: the AUTO flag alone means AUTO.MISSION
            reply = c.set_mode(MAIN_MODE_AUTO, SUB_MODE_AUTO_MISSION)
        else:
            reply = Reply(MavResult.DENIED, [(SEV_CRITICAL, "Unsupported base mode")])
        self._reply(link, addr, reply, command, msg)

    def _set_message_interval(self, link: Link, msg_id_f: float, interval_us: float) -> MavResult:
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

    def _request_message(self, link: Link, msg_id: int) -> MavResult:
        if msg_id < 0 or not (msg_id in tm.STREAMABLE or msg_id in tm.REQUEST_ONLY):
            return MavResult.DENIED
        msg = self.telemetry.build(msg_id)
        if msg is None:
            return MavResult.DENIED
        link.send(msg)
        return MavResult.ACCEPTED
