"""The offboard keep-alive: SET_POSITION_TARGET_LOCAL_NED streamed at a fixed rate.

PX4 enters OFFBOARD only while setpoints arrive (more than 2 Hz) and leaves it, to its failsafe,
when they stop for COM_OF_LOSS_T (1 s). :class:`OffboardStream` therefore re-sends the latest
setpoint from its own thread at ``rate_hz`` (50 Hz), whatever the control loop does: start it
before requesting OFFBOARD (:meth:`companion.link.VehicleLink.start_offboard` does it in that
order) and never stop it while the companion is in control.

Setpoints are in LOCAL_NED (frame 1): ``position_ned`` [m], ``velocity_ned`` [m/s] feed-forward
and ``yaw_rad`` (heading from north, clockwise seen from above). The type_mask ignores
acceleration and yaw rate (:data:`TYPE_MASK_POSITION_VELOCITY_YAW` = 0x9C0); without a velocity
the mask also ignores velocity (:data:`TYPE_MASK_POSITION_YAW` = 0x9F8, MAVSDK's position-only).

A setpoint with NaN or infinity (or the wrong shape) is refused: the stream keeps sending the last
valid one, counts the refusal and reports it as a ``setpoint_refused`` event. Nothing non-finite is
ever sent.

Latency: the thread sends at its own ticks; a control loop that wants its setpoint on the wire at
once passes ``send_immediately=True`` (the stream keeps running as the keep-alive, and skips a tick
when such a setpoint went out less than a period ago: the vehicle always gets at least
``rate_hz``, without the stream's duplicates on top of a faster loop).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from companion.errors import CompanionError
from companion.link._mav import mavlink
from companion.link.connection import MavlinkConnection

__all__ = [
    "OffboardStream",
    "PositionSetpoint",
    "TYPE_MASK_POSITION_VELOCITY_YAW",
    "TYPE_MASK_POSITION_YAW",
]

_IGNORE_VX, _IGNORE_VY, _IGNORE_VZ = 8, 16, 32
_IGNORE_AX, _IGNORE_AY, _IGNORE_AZ = 64, 128, 256
_IGNORE_YAW_RATE = 2048
#: position + velocity feed-forward + yaw: accelerations and yaw rate ignored (2496).
TYPE_MASK_POSITION_VELOCITY_YAW = _IGNORE_AX | _IGNORE_AY | _IGNORE_AZ | _IGNORE_YAW_RATE
#: position + yaw (2552).
TYPE_MASK_POSITION_YAW = TYPE_MASK_POSITION_VELOCITY_YAW | _IGNORE_VX | _IGNORE_VY | _IGNORE_VZ


@dataclass(frozen=True)
class PositionSetpoint:
    """A vehicle setpoint in LOCAL_NED: position [m], velocity feed-forward [m/s] (None: not
    used), yaw [rad]."""

    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float] | None
    yaw_rad: float

    @property
    def type_mask(self) -> int:
        return TYPE_MASK_POSITION_YAW if self.velocity_ned is None else TYPE_MASK_POSITION_VELOCITY_YAW


class SetpointRejected(CompanionError, ValueError):
    """Why a setpoint was refused (kept in :attr:`OffboardStream.last_refusal`)."""


def _vec3(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise SetpointRejected(f"{name} must be 3 numbers, got {value!r}") from exc
    if len(vals) != 3:
        raise SetpointRejected(f"{name} must be 3 numbers, got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise SetpointRejected(f"{name} must be finite, got {vals}")
    return vals  # type: ignore[return-value]


class OffboardStream:
    """Streams the latest valid :class:`PositionSetpoint` at ``rate_hz`` (see module docstring)."""

    def __init__(self, connection: MavlinkConnection, *, rate_hz: float = 50.0,
                 time_source: Callable[[], float] = time.monotonic) -> None:
        if not 2.0 < rate_hz <= 500.0:
            raise ValueError(f"offboard rate_hz must be in (2, 500] (PX4 needs > 2 Hz), got {rate_hz}")
        self.connection = connection
        self.rate_hz = float(rate_hz)
        #: the clock of pauses and of :meth:`keep_alive` (the control loop's, sim time in a
        #: simulation; the stream thread runs on the wall clock)
        self.time_source = time_source
        self._lock = threading.Lock()
        self._setpoint: PositionSetpoint | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sent_count = 0
        self.refused_count = 0
        self.last_refusal: str | None = None
        self._last_sent_s: float | None = None
        #: (monotonic s when it ended, length s) of the pauses of more than 50 ms between two
        #: setpoints sent (the newest 64): a pause longer than PX4's COM_OF_LOSS_T explains its
        #: offboard-loss failsafe (see :meth:`longest_pause_since`)
        self.pauses: deque[tuple[float, float]] = deque(maxlen=64)
        #: the same on the wall clock (monotonic s): a stopped process (SIGSTOP, a stall) pauses
        #: the stream in wall time, which a free-running simulator's sim time follows while the
        #: loop's own clock may not show it yet when the loop runs again
        self.wall_pauses: deque[tuple[float, float]] = deque(maxlen=64)
        self._last_sent_wall: float | None = None
        self._last_report_s = -math.inf

    # ------------------------------------------------------------------ setpoints

    def set_setpoint(
        self,
        position_ned: Sequence[float],
        yaw_rad: float,
        velocity_ned: Sequence[float] | None = None,
        *,
        send_immediately: bool = False,
    ) -> bool:
        """Replace the streamed setpoint. Returns False (and keeps the previous one) if any value
        is not finite or has the wrong shape; the refusal is counted and reported.

        ``send_immediately`` also sends it now, from the caller's thread, instead of at the
        stream's next tick (up to 1/rate_hz later): the low-latency path for a control loop."""
        try:
            pos = _vec3("position_ned", position_ned)
            vel = None if velocity_ned is None else _vec3("velocity_ned", velocity_ned)
            try:
                yaw = float(yaw_rad)
            except (TypeError, ValueError) as exc:
                raise SetpointRejected(f"yaw_rad must be a number, got {yaw_rad!r}") from exc
            if not math.isfinite(yaw):
                raise SetpointRejected(f"yaw_rad must be finite, got {yaw}")
        except SetpointRejected as exc:
            self._refuse(str(exc))
            return False
        with self._lock:
            self._setpoint = PositionSetpoint(pos, vel, yaw)
        if send_immediately:
            self.send_now()
        return True

    @property
    def setpoint(self) -> PositionSetpoint | None:
        """The setpoint being streamed (None before the first valid one)."""
        return self._setpoint

    def _refuse(self, reason: str) -> None:
        self.refused_count += 1
        self.last_refusal = reason
        now = self.time_source()
        if now - self._last_report_s >= 1.0:  # report at most once a second, with the count
            self._last_report_s = now
            held = "holding the last valid setpoint" if self._setpoint else "no valid setpoint yet"
            self.connection.emit_event(
                "setpoint_refused",
                f"offboard setpoint refused ({reason}); {held}; {self.refused_count} refused so far",
                "warning",
            )

    # ------------------------------------------------------------------ stream

    def start(self) -> None:
        """Start the stream thread (idempotent). Nothing is sent until a setpoint is set."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="offboard-stream", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop streaming (PX4 leaves OFFBOARD COM_OF_LOSS_T later)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread = None

    @property
    def is_streaming(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def last_sent_age_s(self) -> float | None:
        """Seconds since the last setpoint went out (None: never)."""
        t = self._last_sent_s
        return None if t is None else self.time_source() - t

    def send_now(self) -> bool:
        """Send the current setpoint immediately (also done by the thread at every period)."""
        with self._lock:
            sp = self._setpoint
        if sp is None:
            return False
        conn = self.connection
        vel = sp.velocity_ned if sp.velocity_ned is not None else (0.0, 0.0, 0.0)
        sys_id, comp_id = conn.vehicle_ids
        msg = conn.mav.set_position_target_local_ned_encode(
            conn.time_boot_ms(), sys_id, comp_id, mavlink.MAV_FRAME_LOCAL_NED, sp.type_mask,
            sp.position_ned[0], sp.position_ned[1], sp.position_ned[2],
            vel[0], vel[1], vel[2], 0.0, 0.0, 0.0, sp.yaw_rad, 0.0,
        )
        ok = conn.send(msg)
        if ok:
            self.sent_count += 1
            now = self.time_source()
            last = self._last_sent_s
            if last is not None and now - last > 0.05:
                self.pauses.append((now, now - last))
            self._last_sent_s = now
            wall = time.monotonic()
            last_wall = self._last_sent_wall
            if last_wall is not None and wall - last_wall > 0.05:
                self.wall_pauses.append((wall, wall - last_wall))
            self._last_sent_wall = wall
        return ok

    def keep_alive(self) -> bool:
        """From the control loop (instead of the stream thread): send the setpoint again if none
        went out for ``1/rate_hz`` of :attr:`time_source`, so PX4's offboard watchdog stays fed
        at the stream rate in the loop's time. Returns True if it sent."""
        last = self._last_sent_s
        if self._setpoint is None:
            return False
        if last is not None and self.time_source() - last < 0.9 / self.rate_hz:
            return False
        return self.send_now()

    def longest_pause_since(self, since_s: float) -> float:
        """The longest pause between two setpoints sent that ended after time ``since_s`` of
        :attr:`time_source` (0 if none over 50 ms)."""
        return max((gap for end, gap in list(self.pauses) if end >= since_s), default=0.0)

    def longest_wall_pause_since(self, since_wall_s: float) -> float:
        """The longest pause between two setpoints sent, in wall seconds, that ended after the
        monotonic time ``since_wall_s``, or the one still going on (0 if none over 50 ms)."""
        done = max((gap for end, gap in list(self.wall_pauses) if end >= since_wall_s), default=0.0)
        last = self._last_sent_wall
        return max(done, 0.0 if last is None else time.monotonic() - last)

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                # A setpoint the control loop sent itself (send_immediately) within this period
                # already keeps PX4's offboard watchdog fed: the stream sends only when none did,
                # so the vehicle sees at least rate_hz setpoints, not rate_hz on top of the loop's.
                last = self._last_sent_s
                if last is None or self.time_source() - last >= 0.9 * period:
                    self.send_now()
            except Exception as exc:  # never let the keep-alive die silently
                self.connection.emit_event("offboard_error", f"offboard stream send failed: {exc!r}", "error")
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell far behind (loaded machine): do not burst
                next_t = time.monotonic()
                delay = 0.0
            self._stop.wait(max(0.0, delay))
