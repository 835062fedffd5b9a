"""`MiniPx4`: a small PX4-like MAVLink endpoint on a real UDP socket, for fault-injection tests.

It is *not* the simulator (``vehicle-sim`` is): it has no physics. It behaves like PX4 on the
wire where the link code depends on it (heartbeat with PX4 custom modes and base_mode flags,
COMMAND_ACK, PARAM_SET/PARAM_VALUE, OFFBOARD refused without fresh setpoints and left after
COM_OF_LOSS_T without them, STATUSTEXT on refusals) and can be told to misbehave in ways a real
vehicle does: drop the first N commands, answer with a given MAV_RESULT, go silent, send garbage.
Every message it receives is recorded, so tests can check what went out on the wire.

A test fake, so it lives with the tests (it was ``companion.link.peer``, inside the installed
package, which nothing there used). PX4 behaviour it imitates: ``COM_OF_LOSS_T`` and the
OFFBOARD entry check (PX4 ``src/modules/commander/Commander.cpp``), the 21196 force-disarm magic
number of MAV_CMD_COMPONENT_ARM_DISARM, ``MIS_TAKEOFF_ALT`` (``src/modules/navigator/``).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from aerial_interfaces.px4_modes import custom_mode_of, mode_name
from companion.link._mav import mavlink, mavutil

__all__ = ["MiniPx4", "Received"]


@dataclass
class Received:
    msg: Any
    time_s: float


@dataclass
class _Faults:
    drop_commands: int = 0  # ignore this many COMMAND_LONG (no ACK)
    results: dict[int, int] = field(default_factory=dict)  # command -> forced MAV_RESULT
    silent: bool = False  # send nothing at all
    ignore_mode_changes: bool = False  # ACK set_mode but never change mode


class MiniPx4:
    """A PX4-like peer sending to ``udpout://127.0.0.1:port`` (the companion listens there).

    Args:
        port: the companion's UDP port.
        heartbeat_hz: heartbeat rate (PX4: 1 Hz; tests may go faster).
        telemetry_hz: rate of ATTITUDE, HIGHRES_IMU, LOCAL_POSITION_NED, EXTENDED_SYS_STATE.
        offboard_loss_s: COM_OF_LOSS_T, setpoint silence after which OFFBOARD falls to hold.
    """

    def __init__(self, port: int, *, heartbeat_hz: float = 1.0, telemetry_hz: float = 20.0,
                 offboard_loss_s: float = 1.0) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                               source_component=1)
        self.heartbeat_hz = heartbeat_hz
        self.telemetry_hz = telemetry_hz
        self.offboard_loss_s = offboard_loss_s
        self.faults = _Faults()
        self.received: list[Received] = []
        self.custom_mode = custom_mode_of("AUTO.LOITER")
        self.armed = False
        self.in_air = False
        self.params: dict[str, float] = {"MIS_TAKEOFF_ALT": 2.5}
        self.position_ned = [0.0, 0.0, 0.0]
        self.last_setpoint_s: float | None = None
        self.commands_seen = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._rx, daemon=True),
                         threading.Thread(target=self._tx, daemon=True)]

    # ------------------------------------------------------------------ control

    def start(self) -> MiniPx4:
        for t in self._threads:
            t.start()
        return self

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self.conn.close()

    def __enter__(self) -> MiniPx4:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def mode(self) -> str:
        return mode_name(self.custom_mode)

    def messages(self, msg_type: str) -> list[Received]:
        with self._lock:
            return [r for r in self.received if r.msg.get_type() == msg_type]

    def send_raw(self, data: bytes) -> None:
        """Put raw bytes on the wire (garbage, truncated frames...)."""
        self.conn.write(data)

    def send(self, msg: Any) -> None:
        with self._lock:
            self.conn.mav.send(msg)

    def statustext(self, text: str, severity: int = 4) -> None:
        self.send(self.conn.mav.statustext_encode(severity, text.encode()[:50]))

    # ------------------------------------------------------------------ threads

    def _base_mode(self) -> int:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        main = (self.custom_mode >> 16) & 0xFF
        if main == 6:
            base |= 16 | 8
        elif main == 4:
            base |= 16 | 8 | 4
        return base

    def _tx(self) -> None:
        next_hb = next_tm = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if self.faults.silent:
                self._stop.wait(0.01)
                continue
            if now >= next_hb:
                next_hb += 1.0 / self.heartbeat_hz
                self.send(self.conn.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_PX4, self._base_mode(),
                    self.custom_mode, 4 if self.armed else 3))
            if now >= next_tm:
                next_tm += 1.0 / self.telemetry_hz
                self._offboard_watchdog(now)
                ms = int(now * 1000) & 0xFFFFFFFF
                self.send(self.conn.mav.attitude_encode(ms, 0.01, -0.02, 0.5, 0.1, 0.2, 0.3))
                self.send(self.conn.mav.highres_imu_encode(
                    int(now * 1e6), 0.1, 0.2, -9.81, 0.01, 0.02, 0.03, 0, 0, 0, 1013.0, 0, 0, 20.0, 0x3F))
                p = self.position_ned
                self.send(self.conn.mav.local_position_ned_encode(ms, p[0], p[1], p[2], 0.0, 0.0, 0.0))
                self.send(self.conn.mav.extended_sys_state_encode(0, 2 if self.in_air else 1))
            self._stop.wait(0.005)

    def _offboard_watchdog(self, now: float) -> None:
        if (self.custom_mode == custom_mode_of("OFFBOARD") and self.last_setpoint_s is not None
                and now - self.last_setpoint_s > self.offboard_loss_s):
            self.custom_mode = custom_mode_of("AUTO.LOITER")
            self.statustext("Failsafe: offboard signal lost, holding")

    def _rx(self) -> None:
        while not self._stop.is_set():
            self.conn.select(0.02)
            while True:
                try:
                    msg = self.conn.recv_msg()
                except Exception:
                    break
                if msg is None:
                    break
                if msg.get_type() == "BAD_DATA":
                    continue
                now = time.monotonic()
                with self._lock:
                    self.received.append(Received(msg, now))
                self._handle(msg, now)

    def _ack(self, command: int, result: int, msg: Any) -> None:
        self.send(self.conn.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                                   msg.get_srcComponent()))

    def _handle(self, msg: Any, now: float) -> None:
        mtype = msg.get_type()
        if mtype == "SET_POSITION_TARGET_LOCAL_NED":
            self.last_setpoint_s = now
            if self.custom_mode == custom_mode_of("OFFBOARD"):
                self.position_ned = [msg.x, msg.y, msg.z]
        elif mtype == "PARAM_SET":
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            pid = pid.rstrip("\x00")
            if self.faults.drop_commands > 0:
                self.faults.drop_commands -= 1
                return
            self.params[pid] = float(msg.param_value)
            self.send(self.conn.mav.param_value_encode(pid.encode(), float(msg.param_value),
                                                       msg.param_type, len(self.params), 0))
        elif mtype == "COMMAND_LONG":
            self.commands_seen += 1
            if self.faults.drop_commands > 0:
                self.faults.drop_commands -= 1
                return
            cmd = msg.command
            if cmd in self.faults.results:
                self._ack(cmd, self.faults.results[cmd], msg)
                return
            self._ack(cmd, self._execute(cmd, msg, now), msg)

    def _execute(self, cmd: int, msg: Any, now: float) -> int:
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1.0:
                self.armed = True
            elif self.in_air and msg.param2 != 21196.0:
                self.statustext("Disarming denied: not landed")
                return mavlink.MAV_RESULT_DENIED
            else:
                self.armed = False
                self.in_air = False
            return mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                self.statustext("Takeoff denied: disarmed")
                return mavlink.MAV_RESULT_DENIED
            self.custom_mode = custom_mode_of("AUTO.TAKEOFF")
            self.in_air = True
            self.position_ned = [0.0, 0.0, -self.params["MIS_TAKEOFF_ALT"]]
            return mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            self.custom_mode = custom_mode_of("AUTO.LAND")
            return mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            main, sub = int(msg.param2), int(msg.param3)
            want = (main << 16) | (sub << 24)
            if main == 6 and (self.last_setpoint_s is None or now - self.last_setpoint_s > 0.5):
                self.statustext("Switching to Offboard is currently not available")
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            if not self.faults.ignore_mode_changes:
                self.custom_mode = want
            return mavlink.MAV_RESULT_ACCEPTED
        if cmd in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE):
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_UNSUPPORTED
