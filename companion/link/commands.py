"""Commands to the autopilot: COMMAND_LONG answered by COMMAND_ACK, retried, with typed errors.

Every command is sent at most ``tries`` times (default 3), waiting ``timeout_s`` (0.5 s) for its
COMMAND_ACK each time, as MAVSDK does; ``confirmation`` counts the retransmissions. An ACK with
MAV_RESULT_IN_PROGRESS extends the wait without resending. Results other than ACCEPTED raise a
subclass of :class:`CommandError`, whose message names the command and the result (and quotes the
vehicle's latest STATUSTEXT, which is where PX4 says *why*, e.g. "Arming denied: ...").

Mode changes (:meth:`Commands.set_mode`) are confirmed twice, like UAL: by the ACK, then by the
vehicle's HEARTBEAT showing the mode; the request is repeated every 300 ms until it does or
``confirm_timeout_s`` runs out (:class:`ModeChangeTimeout`).

Commands are serialised (one in flight at a time); they are safe to call from any thread except the
connection's receive thread.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Sequence
from typing import Any

from aerial_interfaces.px4_modes import custom_mode_of, mode_name, resolve_mode_name
from companion.errors import CompanionError
from companion.link._mav import mavlink
from companion.link.connection import MavlinkConnection
from companion.link.telemetry import StatusTextAssembler

__all__ = [
    "CommandDenied",
    "CommandError",
    "CommandFailed",
    "CommandTemporarilyRejected",
    "CommandTimeout",
    "CommandUnsupported",
    "Commands",
    "ModeChangeTimeout",
    "ParamError",
    "FORCE_DISARM_MAGIC",
]

FORCE_DISARM_MAGIC = 21196.0
NAN = float("nan")

_RESULT_NAMES = {
    0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
    5: "IN_PROGRESS", 6: "CANCELLED", 7: "COMMAND_LONG_ONLY", 8: "COMMAND_INT_ONLY",
    9: "UNSUPPORTED_MAV_FRAME",
}


class CommandError(CompanionError, RuntimeError):
    """A command did not succeed. ``command_name``, ``command_id``, ``result`` (MAV_RESULT value,
    None on timeout) and ``result_name`` say which and why."""

    def __init__(self, command_name: str, command_id: int, result: int | None, detail: str = "") -> None:
        self.command_name = command_name
        self.command_id = command_id
        self.result = result
        self.result_name = "TIMEOUT" if result is None else _RESULT_NAMES.get(result, str(result))
        msg = f"{command_name} (MAV_CMD {command_id}) failed: MAV_RESULT_{self.result_name}"
        if detail:
            msg += f" ({detail})"
        super().__init__(msg)


class CommandDenied(CommandError):
    """MAV_RESULT_DENIED: the vehicle will not do it in its current state."""


class CommandTemporarilyRejected(CommandError):
    """MAV_RESULT_TEMPORARILY_REJECTED: not now (e.g. PX4's preflight checks); may work later."""


class CommandUnsupported(CommandError):
    """MAV_RESULT_UNSUPPORTED (or a frame/encoding the vehicle does not take)."""


class CommandFailed(CommandError):
    """MAV_RESULT_FAILED or CANCELLED."""


class CommandTimeout(CommandError):
    """No COMMAND_ACK after every try."""


class ModeChangeTimeout(CommandError):
    """The mode change was accepted but the heartbeat never showed the mode."""


class ParamError(CommandError):
    """A PARAM_SET was not confirmed by a matching PARAM_VALUE (``result`` None: no answer)."""

    def __init__(self, param_id: str, result: int | None, detail: str) -> None:
        super().__init__(f"PARAM_SET {param_id}", 0, result, detail)
        self.param_id = param_id
        self.args = (f"PARAM_SET {param_id} failed: {detail}",)

    def __str__(self) -> str:
        return str(self.args[0])


_ERROR_BY_RESULT: dict[int, type[CommandError]] = {
    1: CommandTemporarilyRejected, 2: CommandDenied, 3: CommandUnsupported, 4: CommandFailed,
    6: CommandFailed, 7: CommandUnsupported, 8: CommandUnsupported, 9: CommandUnsupported,
}

_COMMAND_NAMES = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: "arm/disarm",
    mavlink.MAV_CMD_NAV_TAKEOFF: "takeoff",
    mavlink.MAV_CMD_NAV_LAND: "land",
    mavlink.MAV_CMD_DO_SET_MODE: "set_mode",
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: "set_message_interval",
    mavlink.MAV_CMD_REQUEST_MESSAGE: "request_message",
}


class Commands:
    """Send commands to the vehicle of ``connection`` (see the module docstring).

    Args:
        timeout_s: wait for each COMMAND_ACK [s] (0.5).
        tries: transmissions per command (3).
        in_progress_timeout_s: extra wait after an IN_PROGRESS ACK [s] (5).
    """

    def __init__(
        self,
        connection: MavlinkConnection,
        *,
        timeout_s: float = 0.5,
        tries: int = 3,
        in_progress_timeout_s: float = 5.0,
    ) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        if tries < 1:
            raise ValueError(f"tries must be at least 1, got {tries}")
        self.connection = connection
        self.timeout_s = float(timeout_s)
        self.tries = int(tries)
        self.in_progress_timeout_s = float(in_progress_timeout_s)
        self._serial = threading.Lock()
        self._cv = threading.Condition()
        self._acks: list[Any] = []
        self._params: list[Any] = []
        self._heartbeat_count = 0
        self._custom_mode: int | None = None
        self._statustexts: deque[tuple[float, str]] = deque(maxlen=20)
        self._assembler = StatusTextAssembler()
        self.sent_count = 0
        self.retry_count = 0
        connection.subscribe("COMMAND_ACK", self._on_ack)
        connection.subscribe("PARAM_VALUE", self._on_param)
        connection.subscribe("HEARTBEAT", self._on_heartbeat)
        connection.subscribe("STATUSTEXT", self._on_statustext)

    # ------------------------------------------------------------------ generic

    def command_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        name: str | None = None,
        tries: int | None = None,
        timeout_s: float | None = None,
    ) -> None:
        """Send COMMAND_LONG ``command`` with up to 7 params (missing ones are 0) and wait for
        its ACCEPTED ACK; raise a :class:`CommandError` subclass otherwise."""
        if len(params) > 7:
            raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        name = name or _COMMAND_NAMES.get(command, f"MAV_CMD {command}")
        tries = self.tries if tries is None else tries
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        conn = self.connection
        with self._serial:
            for attempt in range(tries):
                with self._cv:
                    self._acks.clear()
                    sent_at = conn.time_source()
                sys_id, comp_id = conn.vehicle_ids
                if attempt:
                    self.retry_count += 1
                    conn.emit_event("command_retry", f"{name}: no COMMAND_ACK, retry {attempt}", "warning")
                conn.send(conn.mav.command_long_encode(sys_id, comp_id, command, attempt, *p))
                self.sent_count += 1
                result = self._wait_ack(command, timeout_s)
                if result is None:
                    continue
                if result == mavlink.MAV_RESULT_ACCEPTED:
                    return
                raise _ERROR_BY_RESULT.get(result, CommandFailed)(
                    name, command, result, self._recent_statustext(sent_at)
                )
        raise CommandTimeout(name, command, None, f"no COMMAND_ACK after {tries} tries of {timeout_s:g} s")

    def _wait_ack(self, command: int, timeout_s: float) -> int | None:
        clock = self.connection.time_source
        deadline = clock() + timeout_s
        with self._cv:
            while True:
                for ack in self._acks:
                    if ack.command != command:
                        continue
                    self._acks.remove(ack)
                    if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                        deadline = max(deadline, clock() + self.in_progress_timeout_s)
                        break
                    return int(ack.result)
                remaining = deadline - clock()
                if remaining <= 0:
                    return None
                self._cv.wait(remaining)

    # ------------------------------------------------------------------ vehicle commands

    def arm(self) -> None:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM, param1 1)."""
        self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0], name="arm")

    def disarm(self, *, force: bool = False) -> None:
        """Disarm; ``force`` (param2 21196) disarms in the air too."""
        p2 = FORCE_DISARM_MAGIC if force else 0.0
        self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.0, p2],
                          name="force disarm" if force else "disarm")

    def takeoff(self, altitude_m: float | None = None) -> None:
        """Take off to ``altitude_m`` above home [m], as MAVSDK does it: the altitude goes to PX4's
        MIS_TAKEOFF_ALT parameter, then NAV_TAKEOFF is sent with every param NaN ("use the
        default"). With ``altitude_m`` None the vehicle's current MIS_TAKEOFF_ALT is used."""
        if altitude_m is not None:
            if not math.isfinite(altitude_m) or not 0.0 < altitude_m <= 1000.0:
                raise ValueError(f"takeoff altitude_m must be in (0, 1000] m, got {altitude_m!r}")
            self.set_param("MIS_TAKEOFF_ALT", altitude_m)
        self.command_long(mavlink.MAV_CMD_NAV_TAKEOFF, [NAN] * 7, name="takeoff")

    def land(self) -> None:
        """Land where it is (NAV_LAND, params NaN)."""
        self.command_long(mavlink.MAV_CMD_NAV_LAND, [NAN] * 7, name="land")

    def set_message_interval(self, message_id: int, rate_hz: float) -> None:
        """Ask for ``message_id`` at ``rate_hz`` (0: the default rate, negative: off)."""
        if rate_hz > 0:
            interval = 1e6 / rate_hz
        else:
            interval = 0.0 if rate_hz == 0 else -1.0
        self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [float(message_id), interval])

    def set_mode(
        self, mode: str, *, confirm_timeout_s: float = 3.0, rerequest_period_s: float = 0.3
    ) -> None:
        """Switch to PX4 mode ``mode`` (``"OFFBOARD"``, ``"AUTO.LOITER"``, ``"POSCTL"``...;
        see :mod:`aerial_interfaces.px4_modes`) and return once a HEARTBEAT shows it.

        DO_SET_MODE carries base_mode CUSTOM_MODE_ENABLED, main mode and sub mode. A refusal
        raises at once (e.g. :class:`CommandTemporarilyRejected` for OFFBOARD without setpoints);
        an accepted change the heartbeat never shows raises :class:`ModeChangeTimeout`.
        """
        canonical = resolve_mode_name(mode)
        want = custom_mode_of(canonical)
        main, sub = (want >> 16) & 0xFF, (want >> 24) & 0xFF
        params = [float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)]
        clock = self.connection.time_source
        name = f"set_mode {canonical}"
        with self._cv:
            seen = self._heartbeat_count
        self.command_long(mavlink.MAV_CMD_DO_SET_MODE, params, name=name)
        # confirmed within confirm_timeout_s of the vehicle's time (a heartbeat is 1 s of sim time
        # against a simulation slower than real time: MavlinkConnection.vehicle_age_s)
        conn = self.connection
        start = conn.vehicle_stamp()
        while True:
            next_request = clock() + rerequest_period_s
            with self._cv:
                while True:
                    if self._heartbeat_count > seen and self._custom_mode is not None and (
                        self._custom_mode & 0xFFFF0000) == want:
                        return
                    remaining = min(next_request - clock(), confirm_timeout_s - conn.vehicle_age_s(start))
                    if remaining <= 0:
                        break
                    self._cv.wait(remaining)
                current = self._custom_mode
            if conn.vehicle_age_s(start) >= confirm_timeout_s:
                shown = "no heartbeat" if current is None else mode_name(current)
                raise ModeChangeTimeout(
                    name, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED,
                    f"accepted, but the heartbeat still shows {shown} after {confirm_timeout_s:g} s",
                )
            try:  # re-request, as UAL does; a lost ACK here is not an error, a refusal is
                self.command_long(mavlink.MAV_CMD_DO_SET_MODE, params, name=name, tries=1)
            except CommandTimeout:
                pass

    # ------------------------------------------------------------------ parameters

    def set_param(self, param_id: str, value: float, *, param_type: int | None = None) -> None:
        """PARAM_SET, confirmed by a PARAM_VALUE echoing the value; retried like a command."""
        if len(param_id) > 16:
            raise ValueError(f"param_id {param_id!r} is longer than 16 characters")
        if not math.isfinite(value):
            raise ValueError(f"parameter {param_id} value must be finite, got {value!r}")
        ptype = mavlink.MAV_PARAM_TYPE_REAL32 if param_type is None else param_type
        conn = self.connection
        with self._serial:
            for attempt in range(self.tries):
                with self._cv:
                    self._params.clear()
                if attempt:
                    self.retry_count += 1
                    conn.emit_event("command_retry", f"PARAM_SET {param_id}: no PARAM_VALUE, retry {attempt}", "warning")
                sys_id, comp_id = conn.vehicle_ids
                conn.send(conn.mav.param_set_encode(sys_id, comp_id, param_id.encode(), float(value), ptype))
                self.sent_count += 1
                deadline = conn.time_source() + self.timeout_s
                with self._cv:
                    while True:
                        for pv in self._params:
                            pid = pv.param_id if isinstance(pv.param_id, str) else pv.param_id.decode()
                            if pid.rstrip("\x00") == param_id:
                                if math.isclose(pv.param_value, value, rel_tol=1e-6, abs_tol=1e-6):
                                    return
                                raise ParamError(
                                    param_id, mavlink.MAV_RESULT_DENIED,
                                    f"the vehicle kept {param_id} = {pv.param_value:g}, not {value:g}",
                                )
                        remaining = deadline - conn.time_source()
                        if remaining <= 0:
                            break
                        self._cv.wait(remaining)
        raise ParamError(param_id, None,
                         f"no PARAM_VALUE after {self.tries} tries of {self.timeout_s:g} s")

    # ------------------------------------------------------------------ receive side

    def _recent_statustext(self, since_s: float) -> str:
        """The STATUSTEXTs the vehicle sent since the command went out (PX4 explains refusals
        there), waiting a moment for them: they may trail the ACK."""
        deadline = self.connection.time_source() + 0.05
        with self._cv:
            while True:
                texts = [text for t, text in self._statustexts if t >= since_s - 0.05]
                remaining = deadline - self.connection.time_source()
                if texts or remaining <= 0:
                    break
                self._cv.wait(remaining)
        return "vehicle says: " + "; ".join(repr(t) for t in texts) if texts else ""

    def _on_ack(self, msg: Any, t: float) -> None:
        conn = self.connection
        target_sys = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        if target_sys not in (0, conn.system_id) or target_comp not in (0, conn.component_id):
            return  # an ACK for someone else's command
        with self._cv:
            self._acks.append(msg)
            self._cv.notify_all()

    def _on_param(self, msg: Any, t: float) -> None:
        with self._cv:
            self._params.append(msg)
            self._cv.notify_all()

    def _on_heartbeat(self, msg: Any, t: float) -> None:
        if self.connection.vehicle_ids != (msg.get_srcSystem(), msg.get_srcComponent()):
            return
        with self._cv:
            self._heartbeat_count += 1
            self._custom_mode = int(msg.custom_mode)
            self._cv.notify_all()

    def _on_statustext(self, msg: Any, t: float) -> None:
        text = self._assembler.feed(msg)
        if text is not None:
            with self._cv:
                self._statustexts.append((t, text))
                self._cv.notify_all()
