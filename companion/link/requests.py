"""Commands as requests that a control loop drives tick by tick, never blocking it.

:class:`companion.link.Commands` blocks its caller until the autopilot answers, which suits a
script or a ground-station tool. A control loop must keep commanding the arms and streaming
setpoints while a command is in flight, and in lockstep simulation the vehicle only answers once
the loop has finished its tick. So the loop uses these instead: a request is started, then polled
at every tick with the loop's time; the messages it waits for reach it through
:class:`RequestQueue`, which the connection dispatches to on the loop's own thread
(``MavlinkConnection(threaded=False)``). Same semantics as :class:`Commands`: an ACK timeout of
``timeout_s`` per try, ``tries`` tries, IN_PROGRESS extends the wait, a refusal raises the typed
:class:`CommandError` quoting the vehicle's STATUSTEXTs; a mode change is confirmed by the ACK and
then by a HEARTBEAT showing the mode, re-requested every 300 ms (UAL's rule).

Every time here is the loop's time (sim time in a simulation), so a request behaves the same at
any speed and load.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from aerial_interfaces.px4_modes import custom_mode_of, mode_name, resolve_mode_name
from companion.link._mav import mavlink
from companion.link.commands import (
    _COMMAND_NAMES,
    _ERROR_BY_RESULT,
    NAN,
    CommandError,
    CommandFailed,
    CommandTimeout,
    ModeChangeTimeout,
    ParamError,
)
from companion.link.connection import MavlinkConnection
from companion.link.telemetry import StatusTextAssembler

__all__ = [
    "CommandRequest",
    "ModeRequest",
    "ParamSetRequest",
    "Request",
    "RequestQueue",
    "RequestState",
    "SequenceRequest",
    "land_request",
    "takeoff_request",
]


class RequestState(enum.Enum):
    PENDING = "pending"
    DONE = "done"
    FAILED = "failed"


class Request:
    """The life of one request: ``start(now)``, then ``poll(now)`` every tick until it is not
    PENDING; ``error`` holds the :class:`CommandError` of a FAILED one."""

    name = "request"

    def __init__(self) -> None:
        self.state = RequestState.PENDING
        self.error: CommandError | None = None
        self.queue: RequestQueue | None = None

    @property
    def done(self) -> bool:
        return self.state is not RequestState.PENDING

    def _fail(self, error: CommandError) -> RequestState:
        self.state = RequestState.FAILED
        self.error = error
        return self.state

    def start(self, now: float) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def poll(self, now: float) -> RequestState:  # pragma: no cover - interface
        raise NotImplementedError

    # messages, dispatched by the queue
    def on_ack(self, msg: Any) -> None:
        pass

    def on_param(self, msg: Any) -> None:
        pass

    def on_heartbeat(self, custom_mode: int) -> None:
        pass


class RequestQueue:
    """Dispatches COMMAND_ACK, PARAM_VALUE, HEARTBEAT and STATUSTEXT of one connection to the
    requests in flight; the loop calls :meth:`poll` once per tick. Requests run in parallel
    (a hold request while a land is pending is the loop's choice, not the queue's)."""

    def __init__(self, connection: MavlinkConnection, time_source: Callable[[], float]) -> None:
        self.connection = connection
        self.time_source = time_source
        self.active: list[Request] = []
        self.statustexts: deque[tuple[float, str]] = deque(maxlen=20)
        self._assembler = StatusTextAssembler()
        connection.subscribe("COMMAND_ACK", self._on_ack)
        connection.subscribe("PARAM_VALUE", self._on_param)
        connection.subscribe("HEARTBEAT", self._on_heartbeat)
        connection.subscribe("STATUSTEXT", self._on_statustext)

    def start(self, request: Request) -> Request:
        request.queue = self
        request.start(self.time_source())
        if not request.done:
            self.active.append(request)
        return request

    def poll(self) -> None:
        now = self.time_source()
        for req in list(self.active):
            if req.poll(now) is not RequestState.PENDING:
                self.active.remove(req)

    def cancel(self, request: Request) -> None:
        if request in self.active:
            self.active.remove(request)

    def send_command(self, command: int, params: Sequence[float], confirmation: int) -> None:
        conn = self.connection
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        sys_id, comp_id = conn.vehicle_ids
        conn.send(conn.mav.command_long_encode(sys_id, comp_id, command, confirmation, *p))

    def statustext_since(self, since_s: float) -> str:
        texts = [text for t, text in self.statustexts if t >= since_s - 1e-9]
        return "vehicle says: " + "; ".join(repr(t) for t in texts) if texts else ""

    def _on_ack(self, msg: Any, _t: float) -> None:
        conn = self.connection
        if getattr(msg, "target_system", 0) not in (0, conn.system_id) or getattr(
                msg, "target_component", 0) not in (0, conn.component_id):
            return  # an ACK for someone else's command
        for req in list(self.active):
            req.on_ack(msg)

    def _on_param(self, msg: Any, _t: float) -> None:
        for req in list(self.active):
            req.on_param(msg)

    def _on_heartbeat(self, msg: Any, _t: float) -> None:
        if self.connection.vehicle_ids != (msg.get_srcSystem(), msg.get_srcComponent()):
            return
        for req in list(self.active):
            req.on_heartbeat(int(msg.custom_mode))

    def _on_statustext(self, msg: Any, _t: float) -> None:
        text = self._assembler.feed(msg)
        if text is not None:
            self.statustexts.append((self.time_source(), text))


class CommandRequest(Request):
    """One COMMAND_LONG, answered by its COMMAND_ACK (see the module docstring)."""

    def __init__(self, command: int, params: Sequence[float] = (), *, name: str | None = None,
                 timeout_s: float = 0.5, tries: int = 3, in_progress_timeout_s: float = 5.0) -> None:
        super().__init__()
        if len(params) > 7:
            raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
        self.command = int(command)
        self.params = [float(v) for v in params]
        self.name = name or _COMMAND_NAMES.get(command, f"MAV_CMD {command}")
        self.timeout_s = float(timeout_s)
        self.tries = int(tries)
        self.in_progress_timeout_s = float(in_progress_timeout_s)
        self.attempt = 0
        self._deadline = 0.0
        self._sent_at = 0.0
        self._result: int | None = None

    def _send(self, now: float) -> None:
        assert self.queue is not None
        if self.attempt:
            self.queue.connection.emit_event("command_retry", f"{self.name}: no COMMAND_ACK, retry {self.attempt}",
                                             "warning")
        self.queue.send_command(self.command, self.params, self.attempt)
        self.attempt += 1
        self._deadline = now + self.timeout_s

    def start(self, now: float) -> None:
        self._sent_at = now
        self._send(now)

    def on_ack(self, msg: Any) -> None:
        if int(msg.command) != self.command or self._result is not None:
            return
        if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
            self._deadline = max(self._deadline, self._deadline - self.timeout_s + self.in_progress_timeout_s)
            return
        self._result = int(msg.result)

    def poll(self, now: float) -> RequestState:
        if self.done:
            return self.state
        if self._result is not None:
            if self._result == mavlink.MAV_RESULT_ACCEPTED:
                self.state = RequestState.DONE
                return self.state
            assert self.queue is not None
            cls = _ERROR_BY_RESULT.get(self._result, CommandFailed)
            return self._fail(cls(self.name, self.command, self._result, self.queue.statustext_since(self._sent_at)))
        if now >= self._deadline - 1e-9:
            if self.attempt >= self.tries:
                return self._fail(CommandTimeout(self.name, self.command, None,
                                                 f"no COMMAND_ACK after {self.tries} tries of {self.timeout_s:g} s"))
            self._send(now)
        return self.state


class ModeRequest(Request):
    """DO_SET_MODE, accepted by ACK, then confirmed by a HEARTBEAT showing the mode within
    ``confirm_timeout_s``; re-requested every ``rerequest_period_s`` until then."""

    def __init__(self, mode: str, *, confirm_timeout_s: float = 3.0, rerequest_period_s: float = 0.3,
                 timeout_s: float = 0.5, tries: int = 3) -> None:
        super().__init__()
        self.mode = resolve_mode_name(mode)
        self.name = f"set_mode {self.mode}"
        self._want = custom_mode_of(self.mode)
        main, sub = (self._want >> 16) & 0xFF, (self._want >> 24) & 0xFF
        self._params = [float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)]
        self.confirm_timeout_s = float(confirm_timeout_s)
        self.rerequest_period_s = float(rerequest_period_s)
        self._timeout_s, self._tries = float(timeout_s), int(tries)
        self._cmd: CommandRequest | None = None
        self._accepted_at: float | None = None
        self._next_request = math.inf
        self._shown: int | None = None
        self._confirmed = False

    def _command(self, now: float, tries: int) -> None:
        self._cmd = CommandRequest(mavlink.MAV_CMD_DO_SET_MODE, self._params, name=self.name,
                                   timeout_s=self._timeout_s, tries=tries)
        self._cmd.queue = self.queue
        self._cmd.start(now)

    def start(self, now: float) -> None:
        self._command(now, self._tries)

    def on_ack(self, msg: Any) -> None:
        if self._cmd is not None:
            self._cmd.on_ack(msg)

    def on_heartbeat(self, custom_mode: int) -> None:
        self._shown = custom_mode
        if self._accepted_at is not None and (custom_mode & 0xFFFF0000) == self._want:
            self._confirmed = True

    def poll(self, now: float) -> RequestState:
        if self.done:
            return self.state
        if self._confirmed:
            self.state = RequestState.DONE
            return self.state
        cmd = self._cmd
        if cmd is not None:
            st = cmd.poll(now)
            if st is RequestState.FAILED:
                assert cmd.error is not None
                if self._accepted_at is None or not isinstance(cmd.error, CommandTimeout):
                    return self._fail(cmd.error)  # a refusal raises at once; a lost re-request is not an error
                self._cmd = None
            elif st is RequestState.DONE:
                self._cmd = None
                if self._accepted_at is None:
                    self._accepted_at = now
                self._next_request = now + self.rerequest_period_s
        if self._accepted_at is not None:
            if now - self._accepted_at >= self.confirm_timeout_s - 1e-9:
                shown = "no heartbeat" if self._shown is None else mode_name(self._shown)
                return self._fail(ModeChangeTimeout(
                    self.name, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED,
                    f"accepted, but the heartbeat still shows {shown} after {self.confirm_timeout_s:g} s"))
            if self._cmd is None and now >= self._next_request - 1e-9:
                self._command(now, 1)  # re-request, as UAL does
        return self.state


class ParamSetRequest(Request):
    """PARAM_SET, confirmed by a PARAM_VALUE echoing the value; retried like a command."""

    def __init__(self, param_id: str, value: float, *, param_type: int | None = None,
                 timeout_s: float = 0.5, tries: int = 3) -> None:
        super().__init__()
        if len(param_id) > 16:
            raise ValueError(f"param_id {param_id!r} is longer than 16 characters")
        if not math.isfinite(value):
            raise ValueError(f"parameter {param_id} value must be finite, got {value!r}")
        self.param_id = param_id
        self.value = float(value)
        self.name = f"PARAM_SET {param_id}"
        self.param_type = mavlink.MAV_PARAM_TYPE_REAL32 if param_type is None else param_type
        self.timeout_s, self.tries = float(timeout_s), int(tries)
        self.attempt = 0
        self._deadline = 0.0
        self._echo: float | None = None

    def _send(self, now: float) -> None:
        assert self.queue is not None
        conn = self.queue.connection
        if self.attempt:
            conn.emit_event("command_retry", f"PARAM_SET {self.param_id}: no PARAM_VALUE, retry {self.attempt}",
                            "warning")
        sys_id, comp_id = conn.vehicle_ids
        conn.send(conn.mav.param_set_encode(sys_id, comp_id, self.param_id.encode(), self.value, self.param_type))
        self.attempt += 1
        self._deadline = now + self.timeout_s

    def start(self, now: float) -> None:
        self._send(now)

    def on_param(self, msg: Any) -> None:
        pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        if pid.rstrip("\x00") == self.param_id and self._echo is None:
            self._echo = float(msg.param_value)

    def poll(self, now: float) -> RequestState:
        if self.done:
            return self.state
        if self._echo is not None:
            if math.isclose(self._echo, self.value, rel_tol=1e-6, abs_tol=1e-6):
                self.state = RequestState.DONE
                return self.state
            return self._fail(ParamError(self.param_id, mavlink.MAV_RESULT_DENIED,
                                         f"the vehicle kept {self.param_id} = {self._echo:g}, not {self.value:g}"))
        if now >= self._deadline - 1e-9:
            if self.attempt >= self.tries:
                return self._fail(ParamError(self.param_id, None,
                                             f"no PARAM_VALUE after {self.tries} tries of {self.timeout_s:g} s"))
            self._send(now)
        return self.state


class SequenceRequest(Request):
    """Requests one after the other; fails with the first that fails (unless ``tolerate`` says
    its error is only to be reported: ``errors`` keeps them)."""

    def __init__(self, name: str, parts: Sequence[Request],
                 tolerate: Callable[[Request], bool] | None = None) -> None:
        super().__init__()
        self.name = name
        self.parts = list(parts)
        self.tolerate = tolerate
        self.errors: list[tuple[Request, CommandError]] = []
        self._i = 0

    @property
    def current(self) -> Request | None:
        return self.parts[self._i] if self._i < len(self.parts) else None

    def _begin(self, now: float) -> None:
        while self._i < len(self.parts):
            part = self.parts[self._i]
            part.queue = self.queue
            part.start(now)
            if not part.done:
                return
            if not self._settle(part):
                return
        self.state = RequestState.DONE

    def _settle(self, part: Request) -> bool:
        """A finished part: True to go on with the next one."""
        if part.state is RequestState.FAILED:
            assert part.error is not None
            if self.tolerate is None or not self.tolerate(part):
                self._fail(part.error)
                return False
            self.errors.append((part, part.error))
        self._i += 1
        return True

    def start(self, now: float) -> None:
        self._begin(now)

    def on_ack(self, msg: Any) -> None:
        if (c := self.current) is not None:
            c.on_ack(msg)

    def on_param(self, msg: Any) -> None:
        if (c := self.current) is not None:
            c.on_param(msg)

    def on_heartbeat(self, custom_mode: int) -> None:
        if (c := self.current) is not None:
            c.on_heartbeat(custom_mode)

    def poll(self, now: float) -> RequestState:
        if self.done:
            return self.state
        part = self.current
        if part is None:
            self.state = RequestState.DONE
            return self.state
        if part.poll(now) is RequestState.PENDING:
            return self.state
        if self._settle(part):
            self._begin(now)
        return self.state


def takeoff_request(altitude_m: float | None) -> Request:
    """MAVSDK's take-off: MIS_TAKEOFF_ALT set to ``altitude_m``, then NAV_TAKEOFF with NaN params."""
    takeoff = CommandRequest(mavlink.MAV_CMD_NAV_TAKEOFF, [NAN] * 7, name="takeoff")
    if altitude_m is None:
        return takeoff
    if not math.isfinite(altitude_m) or not 0.0 < altitude_m <= 1000.0:
        raise ValueError(f"takeoff altitude_m must be in (0, 1000] m, got {altitude_m!r}")
    return SequenceRequest("takeoff", [ParamSetRequest("MIS_TAKEOFF_ALT", altitude_m), takeoff])


def land_request() -> Request:
    return CommandRequest(mavlink.MAV_CMD_NAV_LAND, [NAN] * 7, name="land")


def arm_request() -> Request:
    return CommandRequest(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0], name="arm")


def message_interval_request(message_id: int, rate_hz: float) -> Request:
    interval = 1e6 / rate_hz if rate_hz > 0 else (0.0 if rate_hz == 0 else -1.0)
    return CommandRequest(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [float(message_id), interval])
