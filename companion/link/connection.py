"""A MAVLink 2 connection to one vehicle: a receive thread, our heartbeat, link-loss detection.

:class:`MavlinkConnection` owns a pymavlink ``mavutil`` connection opened from a MAVSDK-style URL
(:mod:`companion.link.url`). Two threads run while it is started:

* the **receive thread** reads every frame, counts it, and dispatches it to the callbacks
  registered with :meth:`MavlinkConnection.subscribe`. A malformed frame (bad CRC, truncated,
  garbage), a decoding exception or an exception in a callback is counted and never stops the
  thread;
* the **heartbeat thread** sends our HEARTBEAT at ``heartbeat_rate_hz`` (1 Hz) as
  ``MAV_TYPE_ONBOARD_CONTROLLER`` and watches the vehicle's: the link is declared lost when no
  vehicle heartbeat has arrived for ``link_timeout_s`` (1.5 s) and regained at the next one. Both
  transitions are reported to the link-state callbacks and as :class:`LinkEvent` to the event
  listeners (the flight log's ``/events``).

Identity: PX4's convention for a companion computer is the vehicle's system id (1) with its own
component id; we use ``MAV_COMP_ID_ONBOARD_COMPUTER`` (191). Both are configurable.

Time: link health is a wall-clock property (a dead simulator stops the sim clock too, which would
hide the loss), so ages use ``time_source`` (default :func:`time.monotonic`). Against a simulator
(``sim_clock``, the sim clock on Zenoh) the vehicle's periodic messages come at their rate in
*sim* time: a simulation running slower than real time (``vehicle-sim --lockstep`` on a loaded
machine) sends its 1 Hz heartbeat less than once per wall second. So the heartbeat's age and the
wait for a mode change to show (:meth:`MavlinkConnection.vehicle_age_s`) are the smaller of the
wall and the sim age, unless the sim clock itself has stopped (no sample for
``SIM_CLOCK_STALL_S`` of wall time: a dead simulator), when the wall age rules again.

Signing (MAVLink 2): pass a :class:`SigningConfig`; it is applied through pymavlink's
``setup_signing`` before any frame is sent. (Key management is issue 7's.)
"""

from __future__ import annotations

import enum
import select
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

from companion.errors import CompanionError
from companion.link._mav import mavlink, mavutil
from companion.link.url import LinkUrl, parse_link_url

__all__ = [
    "DEFAULT_COMPONENT_ID",
    "DEFAULT_SYSTEM_ID",
    "LinkError",
    "LinkEvent",
    "LinkState",
    "LinkStats",
    "LinkTimeout",
    "MavlinkConnection",
    "SIM_CLOCK_STALL_S",
    "SigningConfig",
    "SimClock",
    "VehicleStamp",
]

DEFAULT_SYSTEM_ID = 1
DEFAULT_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

MessageCallback = Callable[[Any, float], None]
EventListener = Callable[["LinkEvent"], None]
LinkStateCallback = Callable[["LinkState", float], None]

#: A sim clock without a sample for this long (wall s) means the simulator stopped: ages go back to
#: the wall clock (MavlinkConnection.vehicle_age_s). A simulation held in lockstep says it is
#: alive (its clock sample again, "held": true, every 50 ms), so a hold is not a stop.
SIM_CLOCK_STALL_S = 0.5


class SimClock(Protocol):
    """What :class:`MavlinkConnection` needs of a simulation clock (:class:`aerial_interfaces.bus.Clock`)."""

    @property
    def is_sim(self) -> bool: ...

    def now(self) -> float: ...

    def sample_wall_age_s(self) -> float: ...


class VehicleStamp(NamedTuple):
    """A moment on the wall clock [s, ``time_source``] and on the sim clock [s] (None without one)."""

    wall_s: float
    sim_s: float | None

# Heartbeats from these types are not a vehicle (ground stations, other companions...).
_NOT_VEHICLE_TYPES = {
    mavlink.MAV_TYPE_GCS,
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    mavlink.MAV_TYPE_GIMBAL,
    mavlink.MAV_TYPE_ADSB,
    mavlink.MAV_TYPE_CAMERA,
}


class LinkError(CompanionError, RuntimeError):
    """The link could not be opened or used; the message says why."""


class LinkTimeout(LinkError):
    """Waited too long for the vehicle (no heartbeat)."""


class LinkState(enum.Enum):
    """CONNECTING until the first vehicle heartbeat, then CONNECTED or LOST."""

    CONNECTING = "connecting"
    CONNECTED = "connected"
    LOST = "lost"


@dataclass(frozen=True)
class LinkEvent:
    """Something worth a line in the flight log. ``level`` is ``info``, ``warning`` or ``error``;
    ``time_s`` is on the connection's ``time_source``."""

    kind: str
    message: str
    level: str
    time_s: float


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 signing: a 32-byte secret key, our link id, and whether unsigned frames are
    accepted (``allow_unsigned``: False rejects them)."""

    secret_key: bytes = field(repr=False)  # never in a log or a traceback
    link_id: int = 0
    sign_outgoing: bool = True
    allow_unsigned: bool = False

    def __post_init__(self) -> None:
        if len(self.secret_key) != 32:
            raise ValueError(f"SigningConfig.secret_key must be 32 bytes, got {len(self.secret_key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"SigningConfig.link_id must be 0..255, got {self.link_id}")


@dataclass(frozen=True)
class LinkStats:
    """Counters since start. ``bad_frames``: frames pymavlink could not decode (CRC, length,
    garbage); ``receive_errors``: exceptions while reading; ``callback_errors``: exceptions raised
    by subscribers; ``send_errors``: writes that failed (e.g. the peer is not there)."""

    messages_received: int
    messages_sent: int
    bad_frames: int
    receive_errors: int
    callback_errors: int
    send_errors: int
    link_losses: int
    by_type: dict[str, int]
    foreign_frames: int = 0
    """Valid frames from another system than the vehicle's (dropped, issue 7)."""
    signing_rejected: int = 0
    """With signing on: frames refused for a missing, wrong or replayed signature (also counted
    in ``bad_frames``)."""


class MavlinkConnection:
    """A MAVLink 2 link to one vehicle (see the module docstring).

    Args:
        url: a MAVSDK-style URL (``udpin://0.0.0.0:14540``...), or a parsed :class:`LinkUrl`.
        system_id: our MAVLink system id (default 1, the vehicle's, as PX4 companions do).
        component_id: our component id (default 191, MAV_COMP_ID_ONBOARD_COMPUTER).
        vehicle_system_id: only accept this vehicle (default: the first autopilot heard).
        link_timeout_s: vehicle heartbeat silence after which the link is lost [s] (1.5).
        heartbeat_rate_hz: rate of our own HEARTBEAT [Hz] (1).
        signing: MAVLink 2 signing, or None.
        time_source: monotonic clock for ages and receive stamps [s].
        sim_clock: the simulation clock (:class:`aerial_interfaces.bus.Clock`) when the vehicle is simulated,
            or None; see :meth:`vehicle_age_s`.
        mav_type: MAV_TYPE of our heartbeat (ONBOARD_CONTROLLER; a monitoring tool uses GCS).
    """

    def __init__(
        self,
        url: str | LinkUrl,
        *,
        system_id: int = DEFAULT_SYSTEM_ID,
        component_id: int = DEFAULT_COMPONENT_ID,
        vehicle_system_id: int | None = None,
        link_timeout_s: float = 1.5,
        heartbeat_rate_hz: float = 1.0,
        signing: SigningConfig | None = None,
        time_source: Callable[[], float] = time.monotonic,
        sim_clock: SimClock | None = None,
        mav_type: int = mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        threaded: bool = True,
    ) -> None:
        self.url = url if isinstance(url, LinkUrl) else parse_link_url(url)
        if not 1 <= system_id <= 255:
            raise ValueError(f"system_id must be 1..255, got {system_id}")
        if not 1 <= component_id <= 255:
            raise ValueError(f"component_id must be 1..255, got {component_id}")
        if vehicle_system_id is not None and not 1 <= vehicle_system_id <= 255:
            raise ValueError(f"vehicle_system_id must be 1..255, got {vehicle_system_id}")
        if not link_timeout_s > 0:
            raise ValueError(f"link_timeout_s must be positive, got {link_timeout_s}")
        if not 0 < heartbeat_rate_hz <= 50:
            raise ValueError(f"heartbeat_rate_hz must be in (0, 50], got {heartbeat_rate_hz}")
        self.system_id = system_id
        self.component_id = component_id
        self.link_timeout_s = float(link_timeout_s)
        self.heartbeat_rate_hz = float(heartbeat_rate_hz)
        self.time_source = time_source
        self.sim_clock = sim_clock
        self.mav_type = int(mav_type)
        self._signing = signing
        self._wanted_vehicle_sysid = vehicle_system_id
        self._vehicle: tuple[int, int] | None = None
        self._conn: Any = None
        self._send_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._subs_lock = threading.Lock()
        self._subscribers: dict[str, list[MessageCallback]] = {}
        self._event_listeners: list[EventListener] = []
        self._state_callbacks: list[LinkStateCallback] = []
        self._state = LinkState.CONNECTING
        self._last_vehicle_heartbeat_s: float | None = None
        self._last_vehicle_heartbeat: VehicleStamp | None = None
        self._lost_since_s: float | None = None
        self._vehicle_seen = threading.Event()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._started_s = time.monotonic()
        self._counts: Counter[str] = Counter()
        self._recent: dict[str, deque[float]] = {}
        self._n_received = 0
        self._n_sent = 0
        self._n_bad = 0
        self._n_recv_errors = 0
        self._n_cb_errors = 0
        self._n_send_errors = 0
        self._n_losses = 0
        self._n_foreign = 0
        self._n_signing_rejected = 0
        #: False: no threads; the owner calls :meth:`pump` and :meth:`service` from its own loop
        #: (the companion's control loop, so that what it hears and sends falls on its ticks)
        self.threaded = bool(threaded)
        self._last_seq_from: dict[tuple[int, int], int] = {}
        self._in_sync = True
        self._gave_up_seq: int | None = None  # the announced frame last waited for in vain
        self.sync_grace_expired = 0
        self._next_heartbeat_s: float | None = None

    # ---------------------------------------------------------------- life cycle

    def start(self) -> MavlinkConnection:
        """Open the port and start the threads. Raises :class:`LinkError` if it cannot open."""
        if self._conn is not None:
            return self
        u = self.url
        try:
            if u.is_serial:
                conn = mavutil.mavlink_connection(
                    u.device, baud=u.baud, source_system=self.system_id,
                    source_component=self.component_id, autoreconnect=True,
                )
            else:
                conn = mavutil.mavlink_connection(
                    u.mavutil_device, source_system=self.system_id,
                    source_component=self.component_id, retries=3,
                )
        except Exception as exc:  # socket, serial and pymavlink errors alike
            raise LinkError(f"cannot open MAVLink link {u}: {exc}") from exc
        if getattr(conn, "WIRE_PROTOCOL_VERSION", "2.0") != "2.0" or not hasattr(conn.mav, "signing"):
            # mavutil was switched to MAVLink 1 elsewhere in this process: use our v2 codec.
            conn.mav = mavlink.MAVLink(conn, srcSystem=self.system_id, srcComponent=self.component_id)
            conn.WIRE_PROTOCOL_VERSION = "2.0"
        if self._signing is not None:  # signature checked before any stream state (issue 7)
            from companion.link.signing import VerifyingMAVLink

            conn.mav = VerifyingMAVLink(conn, srcSystem=self.system_id, srcComponent=self.component_id)
        conn.mav.robust_parsing = True
        if self._signing is not None:
            s = self._signing
            conn.setup_signing(
                s.secret_key, sign_outgoing=s.sign_outgoing,
                allow_unsigned_callback=(lambda _mav, _msgid: True) if s.allow_unsigned else None,
                link_id=s.link_id,
            )
        self._conn = conn
        self._stop.clear()
        if not self.threaded:
            return self
        self._threads = [
            threading.Thread(target=self._receive_loop, name=f"mavlink-rx {u}", daemon=True),
            threading.Thread(target=self._heartbeat_loop, name=f"mavlink-hb {u}", daemon=True),
        ]
        for t in self._threads:
            t.start()
        return self

    def close(self) -> None:
        """Stop the threads and close the port (idempotent)."""
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        self._threads = []
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:
                pass
            self._conn = None

    def __enter__(self) -> MavlinkConnection:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- API

    @property
    def mav(self) -> Any:
        """The pymavlink encoder (``*_encode`` methods build messages for :meth:`send`)."""
        if self._conn is None:
            raise LinkError("the MAVLink connection is not started")
        return self._conn.mav

    @property
    def state(self) -> LinkState:
        with self._state_lock:
            return self._state

    @property
    def vehicle_ids(self) -> tuple[int, int]:
        """(system id, component id) of the vehicle; (wanted or 1, 1) before it is heard."""
        v = self._vehicle
        return v if v is not None else (self._wanted_vehicle_sysid or 1, mavlink.MAV_COMP_ID_AUTOPILOT1)

    def heartbeat_age_s(self) -> float | None:
        """Seconds since the vehicle's last heartbeat (:meth:`vehicle_age_s`); None if none yet."""
        last = self._last_vehicle_heartbeat
        return None if last is None else self.vehicle_age_s(last)

    def vehicle_stamp(self, wall_s: float | None = None) -> VehicleStamp:
        """Now (or wall time ``wall_s``, taken just before), on the wall clock and (if there is
        one) the sim clock: for :meth:`vehicle_age_s`."""
        sim = self.sim_clock
        return VehicleStamp(self.time_source() if wall_s is None else wall_s,
                            sim.now() if sim is not None and sim.is_sim else None)

    def vehicle_age_s(self, since: VehicleStamp) -> float:
        """Seconds since ``since`` as the vehicle lives them: the wall age, or the sim age if that is
        smaller (a simulation slower than real time), unless the sim clock has had no sample for
        ``SIM_CLOCK_STALL_S`` of wall time (a stopped simulator: the wall age rules)."""
        wall = self.time_source() - since.wall_s
        sim = self.sim_clock
        if since.sim_s is None or sim is None or not sim.is_sim or sim.sample_wall_age_s() > SIM_CLOCK_STALL_S:
            return wall
        sim_age = sim.now() - since.sim_s
        if sim_age < 0.0:  # the simulator restarted from an earlier time: its age means nothing
            return wall
        return min(wall, sim_age)

    def time_boot_ms(self) -> int:
        """Our ``time_boot_ms``: milliseconds since this connection object was created, or the
        time of ``time_source`` when the connection is pumped (the loop's clock: sim time in a
        simulation, so that what is sent does not depend on the wall clock)."""
        if not self.threaded:
            return int(max(0.0, self.time_source()) * 1000.0) & 0xFFFFFFFF
        return int((time.monotonic() - self._started_s) * 1000.0) & 0xFFFFFFFF

    @property
    def last_sent_seq(self) -> int | None:
        """MAVLink header sequence of the last frame we sent (None before the first)."""
        if self._conn is None or self._n_sent == 0:
            return None
        return (int(self._conn.mav.seq) - 1) % 256

    def last_seq_from(self, system_id: int, component_id: int) -> int | None:
        """Header sequence of the last frame received from (system, component), or None."""
        return self._last_seq_from.get((system_id, component_id))

    # ---------------------------------------------------------------- pumped mode

    def pump(self, until_seq: int | None = None, *, grace_s: float = 0.05) -> int:
        """Read and dispatch, on the caller's thread, every frame that has arrived (pumped mode:
        ``threaded=False``). With ``until_seq`` (the vehicle's last frame of a lockstep tick, its
        8-bit header sequence) it also waits for that frame, at most ``grace_s`` of wall time:
        a UDP datagram can be lost (counted in :attr:`sync_grace_expired`; after a miss it does
        not wait again until a tick finds its frame already there). Returns the frames read."""
        from aerial_interfaces.lockstep import seq8_reached

        conn = self._conn
        if conn is None:
            raise LinkError("the MAVLink connection is not started")
        n = self._drain(conn)
        if until_seq is None:
            return n
        vehicle = self.vehicle_ids
        last = self._last_seq_from.get(vehicle)
        if seq8_reached(last, until_seq):
            self._in_sync = True
            return n
        if not self._in_sync:
            # out of sync since a wait expired: in sync again once the frame given up on has come
            # (or been passed), i.e. it was late rather than lost and the link is flowing; then
            # this tick's frame is waited for again. Only a link still silent is not waited for
            # (the old rule, "in sync when a tick finds its frame already there", never came back
            # through a relay slower than the grace: every later frame was late too)
            if self._gave_up_seq is None or not seq8_reached(last, self._gave_up_seq):
                return n
            self._in_sync = True
        deadline = time.monotonic() + grace_s
        fd = getattr(conn, "fd", None)
        while not seq8_reached(self._last_seq_from.get(vehicle), until_seq):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._in_sync = False
                self._gave_up_seq = until_seq
                self.sync_grace_expired += 1
                break
            if fd is not None:
                select.select([fd], [], [], remaining)
            else:
                time.sleep(min(remaining, 0.001))
            n += self._drain(conn)
        return n

    def _drain(self, conn: Any) -> int:
        n = 0
        while True:
            try:
                msg = conn.recv_msg()
            except (OSError, ValueError) as exc:
                self._n_recv_errors += 1
                if self._n_recv_errors in (1, 10, 100, 1000):
                    self.emit_event("receive_error", f"MAVLink receive error on {self.url}: {exc}", "warning")
                return n
            except Exception as exc:  # a pymavlink decoding bug must not stop the loop
                self._n_recv_errors += 1
                if self._n_recv_errors in (1, 10, 100, 1000):
                    self.emit_event("receive_error", f"MAVLink decode error on {self.url}: {exc!r}", "warning")
                continue
            if msg is None:
                return n
            n += 1
            self._handle(msg)

    def service(self) -> None:
        """Pumped mode: send our HEARTBEAT when due and check the vehicle's, on ``time_source``
        (the loop calls it once per tick)."""
        now = self.time_source()
        period = 1.0 / self.heartbeat_rate_hz
        if self._next_heartbeat_s is None or now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + period if self._next_heartbeat_s is None else max(
                self._next_heartbeat_s + period, now)
            if self._conn is not None:
                self.send(self._conn.mav.heartbeat_encode(
                    self.mav_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))
        self._check_link()

    def wait_vehicle(self, timeout_s: float = 10.0) -> tuple[int, int]:
        """Block until a vehicle heartbeat arrives; return its (system id, component id)."""
        if not self._vehicle_seen.wait(timeout_s):
            raise LinkTimeout(f"no vehicle heartbeat on {self.url} within {timeout_s:g} s")
        return self.vehicle_ids

    def send(self, msg: Any) -> bool:
        """Send one message (thread-safe). Returns False (and counts) if the write failed."""
        conn = self._conn
        if conn is None:
            raise LinkError("the MAVLink connection is not started")
        with self._send_lock:
            if self._signing is not None:
                # pymavlink adds 1 per frame from setup time; keep up with the wall clock, or a
                # vehicle that starts later refuses our stream as more than a minute old.
                now_stamp = int(max(0.0, time.time() - 1420070400) * 100_000)
                conn.mav.signing.timestamp = max(conn.mav.signing.timestamp, now_stamp)
            try:
                conn.mav.send(msg)
            except Exception:
                self._n_send_errors += 1
                return False
            self._n_sent += 1
        return True

    def subscribe(self, msg_type: str, callback: MessageCallback) -> Callable[[], None]:
        """Call ``callback(msg, received_s)`` for every message of ``msg_type`` (``"*"``: all)
        from the vehicle's system, on the receive thread; keep it short. Returns an unsubscribe
        function."""
        with self._subs_lock:
            self._subscribers.setdefault(msg_type, []).append(callback)

        def unsubscribe() -> None:
            with self._subs_lock:
                lst = self._subscribers.get(msg_type, [])
                if callback in lst:
                    lst.remove(callback)

        return unsubscribe

    def add_event_listener(self, listener: EventListener) -> None:
        """Receive every :class:`LinkEvent` (link lost/regained, refused setpoints, retries...)."""
        self._event_listeners.append(listener)

    def add_link_state_callback(self, callback: LinkStateCallback) -> None:
        """``callback(state, time_s)`` on every CONNECTED/LOST transition."""
        self._state_callbacks.append(callback)

    def emit_event(self, kind: str, message: str, level: str = "info") -> None:
        """Report an event to the listeners (used by the other link modules too)."""
        ev = LinkEvent(kind=kind, message=message, level=level, time_s=self.time_source())
        for listener in list(self._event_listeners):
            try:
                listener(ev)
            except Exception:
                self._n_cb_errors += 1

    def stats(self) -> LinkStats:
        return LinkStats(
            messages_received=self._n_received,
            messages_sent=self._n_sent,
            bad_frames=self._n_bad,
            receive_errors=self._n_recv_errors,
            callback_errors=self._n_cb_errors,
            send_errors=self._n_send_errors,
            link_losses=self._n_losses,
            by_type=dict(self._counts),
            foreign_frames=self._n_foreign,
            signing_rejected=self._n_signing_rejected,
        )

    def message_rates_hz(self, window_s: float = 2.0) -> dict[str, float]:
        """Receive rate of each message type over the last ``window_s`` seconds [Hz]."""
        now = self.time_source()
        out = {}
        for name, times in list(self._recent.items()):
            recent = [t for t in list(times) if now - t <= window_s]
            if recent:
                out[name] = len(recent) / window_s
        return out

    # ---------------------------------------------------------------- threads

    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            conn = self._conn
            if conn is None:
                return
            try:
                fd = conn.fd
                if fd is not None:
                    select.select([fd], [], [], 0.05)
                else:
                    time.sleep(0.002)
                while not self._stop.is_set():
                    msg = conn.recv_msg()
                    if msg is None:
                        break
                    self._handle(msg)
            except (OSError, ValueError) as exc:
                self._n_recv_errors += 1
                if self._stop.is_set():
                    return
                if self._n_recv_errors in (1, 10, 100, 1000):
                    self.emit_event("receive_error", f"MAVLink receive error on {self.url}: {exc}", "warning")
                time.sleep(0.01)
            except Exception as exc:  # a pymavlink decoding bug must not kill the thread
                self._n_recv_errors += 1
                if self._n_recv_errors in (1, 10, 100, 1000):
                    self.emit_event("receive_error", f"MAVLink decode error on {self.url}: {exc!r}", "warning")

    def _handle(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN_"):
            self._n_bad += 1
            if getattr(msg, "reason", "") == "Invalid signature":  # pymavlink's signing refusal
                self._n_signing_rejected += 1
            return
        now = self.time_source()
        src_sys = msg.get_srcSystem()
        src_comp = msg.get_srcComponent()
        if src_sys == self.system_id and src_comp == self.component_id:
            return  # our own frame echoed back (broadcast setups)
        wanted = self._wanted_vehicle_sysid
        if wanted is None and self._vehicle is not None:
            wanted = self._vehicle[0]  # once the vehicle is known, other systems are not it
        if wanted is not None and src_sys != wanted:
            self._n_foreign += 1
            return
        self._last_seq_from[(src_sys, src_comp)] = msg.get_seq()
        self._n_received += 1
        self._counts[mtype] += 1
        dq = self._recent.get(mtype)
        if dq is None:
            dq = self._recent[mtype] = deque(maxlen=2000)
        dq.append(now)
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, src_sys, src_comp, now)
        with self._subs_lock:
            callbacks = list(self._subscribers.get(mtype, ())) + list(self._subscribers.get("*", ()))
        for cb in callbacks:
            try:
                cb(msg, now)
            except Exception as exc:
                self._n_cb_errors += 1
                if self._n_cb_errors in (1, 10, 100, 1000):
                    self.emit_event("callback_error", f"{mtype} subscriber raised {exc!r}", "error")

    def _on_heartbeat(self, msg: Any, src_sys: int, src_comp: int, now: float) -> None:
        if msg.type in _NOT_VEHICLE_TYPES or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return
        if self._vehicle is None:
            self._vehicle = (src_sys, src_comp)
            self.emit_event("vehicle_found", f"vehicle system {src_sys} component {src_comp} on {self.url}")
        elif (src_sys, src_comp) != self._vehicle:
            return
        regained = None
        stamp = self.vehicle_stamp(now)
        with self._state_lock:
            self._last_vehicle_heartbeat_s = now
            self._last_vehicle_heartbeat = stamp
            if self._state is LinkState.LOST:
                regained = now - (self._lost_since_s or now)
            changed = self._state is not LinkState.CONNECTED
            self._state = LinkState.CONNECTED
        self._vehicle_seen.set()
        if changed:
            if regained is not None:
                self.emit_event("link_regained", f"vehicle heartbeat back after {regained:.2f} s of loss")
            self._notify_state(LinkState.CONNECTED, now)

    def _check_link(self) -> None:
        now = self.time_source()
        with self._state_lock:
            last = self._last_vehicle_heartbeat_s
            stamp = self._last_vehicle_heartbeat
            if self._state is not LinkState.CONNECTED or last is None or stamp is None:
                return
            age = self.vehicle_age_s(stamp)
            if age <= self.link_timeout_s:
                return
            self._state = LinkState.LOST
            self._lost_since_s = last
            self._n_losses += 1
        self.emit_event(
            "link_lost",
            f"no vehicle heartbeat for {age:.2f} s (timeout {self.link_timeout_s:g} s)",
            "error",
        )
        self._notify_state(LinkState.LOST, now)

    def _notify_state(self, state: LinkState, now: float) -> None:
        for cb in list(self._state_callbacks):
            try:
                cb(state, now)
            except Exception:
                self._n_cb_errors += 1

    def _heartbeat_loop(self) -> None:
        period = 1.0 / self.heartbeat_rate_hz
        next_hb = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = max(next_hb + period, now)
                if self._conn is not None:
                    self.send(self._conn.mav.heartbeat_encode(
                        self.mav_type, mavlink.MAV_AUTOPILOT_INVALID,
                        0, 0, mavlink.MAV_STATE_ACTIVE,
                    ))
            self._check_link()
            self._stop.wait(min(0.02, max(0.0, next_hb - time.monotonic())))
