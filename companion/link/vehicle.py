"""`VehicleLink`: the connection, telemetry, commands, offboard stream and vision forwarder of one
vehicle, wired together. This is what the control loop uses.

Typical use::

    from companion.link import VehicleLink

    with VehicleLink("udpin://0.0.0.0:14540", on_event=log_event) as link:
        link.wait_vehicle(timeout_s=10)
        link.commands.arm()
        link.commands.takeoff(altitude_m=2.0)
        link.offboard.set_setpoint(position_ned=(0, 0, -2), yaw_rad=0.0, velocity_ned=(0, 0, 0))
        link.start_offboard()              # stream first, then OFFBOARD (ACK + heartbeat)
        while flying:
            link.offboard.set_setpoint(...)  # from the control loop; streamed at 50 Hz
            link.vision.forward_mocap(...)   # the mocap sample, rate-limited to 30 Hz
            tm = link.telemetry.snapshot()
        link.commands.land()
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

from companion.link._mav import mavlink as _mavlink
from companion.link.commands import CommandError, Commands
from companion.link.connection import (
    DEFAULT_COMPONENT_ID,
    DEFAULT_SYSTEM_ID,
    LinkError,
    LinkEvent,
    LinkState,
    MavlinkConnection,
    SigningConfig,
    SimClock,
)
from companion.link.offboard import OffboardStream
from companion.link.telemetry import Telemetry
from companion.link.url import LinkUrl
from companion.link.vision import VisionForwarder

__all__ = ["CONTROL_STREAMS_HZ", "VehicleLink"]

#: The telemetry the control loop uses, at the rates it wants [Hz] (0: the autopilot's default
#: rate, negative: off), requested with SET_MESSAGE_INTERVAL once the vehicle is heard.
#: PX4's ``onboard`` mode (the offboard link, udp 14540) streams ~425 messages/s; the companion
#: parses every one of them in Python, so what it does not read is switched off: the quaternion
#: attitude, odometry, global position and altitude duplicate what it gets elsewhere, and the
#: setpoint echoes are only for GCS-side debugging (the companion logs its own setpoints).
CONTROL_STREAMS_HZ: dict[str, float] = {
    "ATTITUDE": 100.0,  # roll, pitch and their rates: the uncontrolled variables of eq. 5
    "HIGHRES_IMU": 50.0,  # the estimator's prediction input
    "EXTENDED_SYS_STATE": 5.0,  # landed state
    "LOCAL_POSITION_NED": 10.0,  # only for the status line and `companion status`
    "ATTITUDE_QUATERNION": -1.0,
    "ODOMETRY": -1.0,
    "GLOBAL_POSITION_INT": -1.0,
    "ALTITUDE": -1.0,
    "POSITION_TARGET_LOCAL_NED": -1.0,
    "ATTITUDE_TARGET": -1.0,
}


class VehicleLink:
    """Everything the companion says to and hears from one autopilot.

    Attributes: ``connection`` (:class:`MavlinkConnection`), ``telemetry`` (:class:`Telemetry`),
    ``commands`` (:class:`Commands`), ``offboard`` (:class:`OffboardStream`), ``vision``
    (:class:`VisionForwarder`).

    Args:
        url: MAVSDK-style URL (see :mod:`companion.link.url`).
        link_timeout_s: heartbeat silence that declares the link lost [s] (1.5).
        setpoint_rate_hz: offboard stream rate [Hz] (50).
        vision_rate_hz: vision (VISION_POSITION_ESTIMATE) rate limit [Hz] (30).
        on_event: called with every :class:`LinkEvent`.
        on_link_state: called with (LinkState, time_s) on link loss and recovery.
        sim_clock: the simulation clock against a simulator (heartbeat ages and mode-change
            waits then allow for a simulation slower than real time; see
            :meth:`MavlinkConnection.vehicle_age_s`), or None.
    """

    def __init__(
        self,
        url: str | LinkUrl,
        *,
        system_id: int = DEFAULT_SYSTEM_ID,
        component_id: int = DEFAULT_COMPONENT_ID,
        vehicle_system_id: int | None = None,
        link_timeout_s: float = 1.5,
        setpoint_rate_hz: float = 50.0,
        vision_rate_hz: float = 30.0,
        command_timeout_s: float = 0.5,
        command_tries: int = 3,
        signing: SigningConfig | None = None,
        on_event: Callable[[LinkEvent], None] | None = None,
        on_link_state: Callable[[LinkState, float], None] | None = None,
        sim_clock: SimClock | None = None,
        time_source: Callable[[], float] | None = None,
    ) -> None:
        # time_source (the control loop's tick clock) makes the link *pumped*: no threads, the
        # loop reads, dispatches and sends on its own ticks (MavlinkConnection.pump/service), and
        # every age and rate limit counts in the loop's time
        pumped = time_source is not None
        extra = {"time_source": time_source} if pumped else {}
        self.connection = MavlinkConnection(
            url, system_id=system_id, component_id=component_id,
            vehicle_system_id=vehicle_system_id, link_timeout_s=link_timeout_s, signing=signing,
            sim_clock=None if pumped else sim_clock, threaded=not pumped, **extra,
        )
        if on_event is not None:
            self.connection.add_event_listener(on_event)
        if on_link_state is not None:
            self.connection.add_link_state_callback(on_link_state)
        self.telemetry = Telemetry(self.connection)
        self.commands = Commands(self.connection, timeout_s=command_timeout_s, tries=command_tries)
        self.offboard = OffboardStream(self.connection, rate_hz=setpoint_rate_hz, **extra)
        self.vision = VisionForwarder(self.connection, rate_hz=vision_rate_hz, **extra)

    def start(self) -> VehicleLink:
        """Open the link and start its threads (raises LinkError if the port cannot open)."""
        self.connection.start()
        return self

    def close(self) -> None:
        """Stop the offboard stream and the link."""
        self.offboard.stop()
        self.connection.close()

    def __enter__(self) -> VehicleLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def request_streams(self, rates_hz: Mapping[str, float] = CONTROL_STREAMS_HZ) -> dict[str, str]:
        """Ask the vehicle for each message of ``rates_hz`` at its rate [Hz] (0: default rate,
        negative: off) with SET_MESSAGE_INTERVAL. A refusal is not fatal (an autopilot may not
        stream a message at all): it is reported as a ``stream_refused`` event and returned as
        ``{message: reason}``; the messages that were accepted are absent from the result."""
        refused: dict[str, str] = {}
        for name, rate in rates_hz.items():
            msg_id = getattr(_mavlink, f"MAVLINK_MSG_ID_{name}", None)
            if msg_id is None:
                raise ValueError(f"request_streams: unknown MAVLink message {name!r}")
            try:
                self.commands.set_message_interval(int(msg_id), float(rate))
            except CommandError as exc:
                refused[name] = str(exc)
                self.connection.emit_event("stream_refused", f"{name} at {rate:g} Hz: {exc}", "warning")
        return refused

    def wait_vehicle(self, timeout_s: float = 10.0) -> tuple[int, int]:
        """Block until the vehicle's heartbeat is heard; returns (system id, component id)."""
        return self.connection.wait_vehicle(timeout_s)

    @property
    def link_ok(self) -> bool:
        return self.connection.state is LinkState.CONNECTED

    def start_offboard(self, *, confirm_timeout_s: float = 3.0, min_setpoints: int = 5) -> None:
        """Enter OFFBOARD the way PX4 wants: the setpoint stream runs first (at least
        ``min_setpoints`` sent, the last one fresh), then the mode is requested and confirmed by
        ACK and heartbeat. Needs a valid setpoint (``offboard.set_setpoint``) beforehand."""
        if self.offboard.setpoint is None:
            raise LinkError("start_offboard: set a valid setpoint first (offboard.set_setpoint)")
        self.offboard.start()
        start = self.offboard.sent_count
        deadline = time.monotonic() + 2.0
        while self.offboard.sent_count - start < min_setpoints:
            if time.monotonic() > deadline:
                raise LinkError("start_offboard: the setpoint stream is not sending")
            time.sleep(0.5 / self.offboard.rate_hz)
        self.commands.set_mode("OFFBOARD", confirm_timeout_s=confirm_timeout_s)
