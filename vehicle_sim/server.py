"""The simulator's main loop: VehicleSim + MAVLink endpoint + Zenoh (clock, mocap, arm states).

One thread does everything that touches the vehicle, in fixed steps of sim time
(``loop_period_s``, 2 ms by default = 2 physics steps at 1 kHz). Each step
(:meth:`SimServer.step_chunk`):

1. handles the MAVLink that has arrived;
2. applies the latest arm joint states received over Zenoh;
3. steps the physics (sensors, estimator, controllers and commander run inside, each at its own
   rate: rate control 500 Hz, attitude 250 Hz, position and commander 50 Hz);
4. streams the telemetry that is due, publishes ``{ns}/clock`` every 10 ms of sim time and the
   motion-capture samples that are due.

Pacing (``speed`` K; None runs as fast as possible): the loop sleeps until a *paced chunk* of
``chunk_loops`` steps is due on the wall clock (real time x K), answering MAVLink while it
sleeps, then runs the chunk's steps back to back. ``chunk_loops`` adapts to the speed so that a
chunk lasts at least :data:`MIN_CHUNK_WALL_S` (1 ms) of wall time: 1 step (2 ms) up to K = 2,
2 steps (4 ms) up to K = 4, 5 steps (10 ms) at K = 10 (``ServerConfig.chunk_loops`` fixes it).
Waking up costs CPU (the sleep, the wake-up, the Python frames around it, cold caches), so fewer,
longer chunks cut the CPU spent per simulated second (benchmarks/sim_cpu.py).

Every message keeps its sim-time schedule whatever the chunk: telemetry, clock and mocap are
decided after each 2 ms step exactly as with 1-step chunks, so their stamps, rates and the mocap
latency are unchanged in sim time, and received MAVLink is still handled before every step. What
changes is wall-clock timing, the trade-off of the longer chunk: its steps run in a burst at the
chunk's start, so the data of the whole chunk is out up to one chunk (~1 ms of wall time) ahead
of the wall clock, and a client's reply to it, which arrives while the loop sleeps, is handled at
once but acts from the next chunk's first step: up to ``chunk_loops - 1`` steps later in sim
time than with 1-step chunks (+2 ms of sim time at 2 < K <= 4, +8 ms at K = 10; nothing up to
K = 2). PX4's position controller and commander sample setpoints at 50 Hz (20 ms).

Arm states arrive in Zenoh ring channels (:data:`ARM_STATE_QUEUE` per side) that each step
drains, decodes and validates: no Python callback thread is woken per sample (that wake-up and
its GIL hand-over cost more CPU than the decoding), and a state still acts from the first step
after it arrives, as with a callback. :class:`SimServer` is usable in-process (the benchmark does
so) and is what the ``vehicle-sim`` command runs.

Hostile or malformed Zenoh input (an arm state, a lockstep ack) is dropped and counted per intake
(``arm_state``, ``clock_ack``) per :class:`aerial_interfaces.bus.DropReason`, never fatal: in
:meth:`SimServer.stats` (``intake_drops.{intake}.{reason}``, the SIGUSR1 ``stats`` line) and on
the queryable ``{ns}/stats/vehicle-sim/intake_drops``. An arm state is judged as the loop drains
it; a state Zenoh's ring channel overwrote before that (more than :data:`ARM_STATE_QUEUE` per
side between two steps) is never judged, so never counted.

Lockstep (``ServerConfig.lockstep``, the turn-based protocol of :mod:`aerial_interfaces.lockstep`): the loop
goes tick by tick, ``clock_period_s`` (10 ms) each, tick k at exactly ``k * period``
(:func:`vehicle_sim.clock.tick_time`); tick 0 is published before any physics step. At tick t:

1. *barrier*: hold until every live peer (liveliness token ``{ns}/lockstep/peer/{peer}`` alive,
   acked at least once, not left behind) has acked t on ``{ns}/clock/ack/{peer}``, the MAVLink
   frame its ack names has been received (at most ``MAVLINK_GRACE_S`` of wall time from the
   ack's arrival; after a miss that sender is not waited for until an ack finds its frame already
   there), and, for the arm emulator, the arm states it names have been drained; before the
   first step, also until every expected peer (``lockstep_peers``) has acked tick 0
   (:class:`LockstepStartTimeout` after ``lockstep_start_timeout_s``). MAVLink is handled as it
   arrives meanwhile (the state is frozen at t, so a frame acts from t either way) and the tick is
   re-published with ``held`` every :data:`LOCKSTEP_KEEPALIVE_S`. A live peer that does not ack
   for ``lockstep_peer_timeout_s`` is left behind (a backstop; a killed peer's token goes at once);
   a peer left behind rejoins with its next ack;
2. the arm states drained are applied; pacing (``speed`` is an upper bound: the schedule is
   re-anchored at t when the barrier made it late), answering MAVLink while it sleeps;
3. the physics from t to t + period in ``loop_period_s`` steps with the telemetry and mocap due
   after each, but no MAVLink nor arm state taken between them;
4. the clock sample of t + period (:func:`aerial_interfaces.lockstep.encode_clock_sample`: the last MAVLink seq
   sent per link, the newest mocap seq, the acks that released the barrier; ``seq`` = k).

Nothing sent then depends on the wall clock: heartbeats follow sim time only, SYSTEM_TIME counts
from :data:`LOCKSTEP_UNIX_EPOCH_S`, SYS_STATUS's load is 0 (MAVLink 2 signing, whose timestamps
are wall time, is the exception). With no live peer the barrier waits for nothing: a client that
never acks (MAVSDK, QGroundControl) sees the simulation run at ``speed``.
"""

from __future__ import annotations

import math
import re
import select
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from aerial_interfaces.arm_protocol import decode_state
from aerial_interfaces.bus import (
    ARM_SIDES,
    DEFAULT_ARMS_ENDPOINT,
    DEFAULT_NAMESPACE,
    IntakeDrops,
    Keys,
    declare_intake_drops_queryable,
    decode_json_object,
    encode_json_fast,
    open_session,
    validate_namespace,
)
from aerial_interfaces.lockstep import (
    ARMS_EMULATOR_PEER,
    MAVLINK_GRACE_S,
    TurnAck,
    decode_turn_ack,
    encode_clock_sample,
    liveliness_pattern,
    seq8_reached,
)
from vehicle_sim import mavlink_telemetry as tm
from vehicle_sim.clock import ClockPublisher, Pacer, tick_time
from vehicle_sim.errors import VehicleSimError
from vehicle_sim.mavlink_frames import FrameGate
from vehicle_sim.mavlink_server import LinkConfig, MavlinkServer, default_links
from vehicle_sim.mavlink_signing import SigningGate
from vehicle_sim.mocap import MocapConfig, MocapEmulator

#: The simulator's name on ``{ns}/stats/{process}/intake_drops``.
SIM_PROCESS_NAME = "vehicle-sim"
#: Arm states Zenoh queues per side between two loop steps (the oldest are dropped beyond).
ARM_STATE_QUEUE = 64
#: Lockstep: while held for the peers, the clock sample is re-published this often [wall s].
LOCKSTEP_KEEPALIVE_S = 0.05

#: A paced chunk lasts at least this much wall time [s] (see the module docstring).
MIN_CHUNK_WALL_S = 0.001


def chunk_loops_for(speed: float | None, loop_period_s: float) -> int:
    """Steps of ``loop_period_s`` per paced chunk at ``speed``: the fewest whose chunk lasts at
    least :data:`MIN_CHUNK_WALL_S` of wall time (1 when unpaced)."""
    if speed is None:
        return 1
    return max(1, math.ceil(speed * MIN_CHUNK_WALL_S / loop_period_s - 1e-9))


def decode_arm_state(payload: bytes, key: str) -> list[float]:
    """Joint positions [rad] of an arm state payload, validated by ``aerial_interfaces.arm_protocol.decode_state``
    (the arm bus's own decoder: every field checked, PayloadError naming the field)."""
    state = decode_state(payload, key)
    return [float(v) for v in state.position_rad]


_PEER_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")

#: Lockstep: the UNIX time sim time 0 maps to in SYSTEM_TIME (2025-01-01T00:00:00Z): fixed, so
#: that nothing the simulator sends depends on the wall clock.
LOCKSTEP_UNIX_EPOCH_S = 1735689600.0


def validate_peer_name(name: str) -> str:
    """A lockstep peer name (the last segment of ``{ns}/clock/ack/{peer}``): letters, digits,
    '-' and '_' (ValueError naming ``--lockstep-peers`` otherwise)."""
    if not isinstance(name, str) or not _PEER_NAME_RE.match(name):
        raise ValueError(f"--lockstep-peers {name!r} is invalid: expected names of letters, "
                         "digits, '-' or '_', separated by commas")
    return name


class LockstepStartTimeout(VehicleSimError, RuntimeError):
    """Lockstep: a peer the simulator was told to expect (``lockstep_peers``) did not acknowledge
    sim time 0 within ``lockstep_start_timeout_s`` of wall time; :meth:`SimServer.run` raises it
    (the ``vehicle-sim`` command prints it and exits 1)."""

    def __init__(self, missing: list[str], timeout_s: float, namespace: str) -> None:
        self.missing = list(missing)
        self.timeout_s = timeout_s
        super().__init__(
            f"--lockstep-peers: no acknowledgement of sim time 0 within {timeout_s:g} s of wall "
            f"time from {', '.join(self.missing)} (on {namespace}/clock/ack/<peer>); is it "
            "running, on the same --namespace and Zenoh endpoint? (--lockstep-start-timeout-s)"
        )


@dataclass(frozen=True)
class ServerConfig:
    """Everything the simulator process is configured with (the CLI fills it).

    speed: real-time factor (None: as fast as possible); loop_period_s: sim time per loop
    step [s]; chunk_loops: steps per paced chunk (None: :func:`chunk_loops_for` the speed);
    duration_s: stop after this much sim time (None: run until stopped);
    zenoh_enabled: False runs without Zenoh (no clock, mocap or arm coupling), for benchmarks.
    signing_key: 32-byte MAVLink 2 signing key (None: signing off); with it the simulator signs
    what it sends and accepts only correctly signed frames (:mod:`vehicle_sim.mavlink_signing`).
    lockstep: the turn-based lockstep of :mod:`aerial_interfaces.lockstep` (the module docstring above);
    lockstep_peers: the peers to wait for before stepping past sim time 0 (their ack of tick 0),
    at most lockstep_start_timeout_s of wall time (then :class:`LockstepStartTimeout`).
    """

    namespace: str = DEFAULT_NAMESPACE
    speed: float | None = 1.0
    seed: int = 0
    physics_rate_hz: float = 1000.0
    loop_period_s: float = 0.002
    chunk_loops: int | None = None
    links: tuple[LinkConfig, ...] = field(default_factory=lambda: tuple(default_links()))
    origin: tuple[float, float, float] = tm.PX4_SITL_ORIGIN
    mocap: MocapConfig = field(default_factory=MocapConfig)
    zenoh_enabled: bool = True
    zenoh_listen: tuple[str, ...] = ()
    zenoh_connect: tuple[str, ...] = (DEFAULT_ARMS_ENDPOINT,)
    zenoh_config: str | None = None
    clock_period_s: float = 0.01
    duration_s: float | None = None
    lockstep: bool = False
    lockstep_peers: tuple[str, ...] = ()
    lockstep_start_timeout_s: float = 60.0
    lockstep_peer_timeout_s: float = 10.0
    """A live peer that has not acknowledged the tick the simulation waits at for this long
    [wall s] is left behind until it acknowledges again: a backstop for a peer that hangs with
    its session (and so its liveliness token) alive; a killed peer is left behind at once."""
    signing_key: bytes | None = field(default=None, repr=False)
    estimator_ready_s: float = 1.0
    """Sim time before the estimator is ready [s]: until then arming is refused ("Preflight
    Fail: ekf2 not ready") and SYS_STATUS reports the pre-arm check failing, as a PX4 just booted
    whose EKF2 is still aligning."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.estimator_ready_s) and 0 <= self.estimator_ready_s <= 600):
            raise ValueError(f"--estimator-ready-s {self.estimator_ready_s!r} is invalid: expected 0..600 s")
        validate_namespace(self.namespace)
        if self.speed is not None and not (math.isfinite(self.speed) and 0 < self.speed <= 1000):
            raise ValueError(f"--speed {self.speed!r} is invalid: expected max or 0 < K <= 1000")
        if not (math.isfinite(self.loop_period_s) and self.loop_period_s > 0):
            raise ValueError(f"loop period {self.loop_period_s!r} must be positive")
        steps = self.loop_period_s * self.physics_rate_hz
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise ValueError(
                f"loop period {self.loop_period_s} s must be a whole number of physics steps "
                f"at {self.physics_rate_hz} Hz"
            )
        if self.chunk_loops is not None and (not isinstance(self.chunk_loops, int)
                                             or self.chunk_loops < 1):
            raise ValueError(f"chunk_loops {self.chunk_loops!r} must be a positive integer")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError(f"the signing key must be 32 bytes, got {len(self.signing_key)}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"--duration-s {self.duration_s!r} is invalid: expected > 0")
        if self.lockstep:
            loops = self.clock_period_s / self.loop_period_s
            if abs(loops - round(loops)) > 1e-6 or round(loops) < 1:
                raise ValueError(f"lockstep: the clock period {self.clock_period_s} s must be a "
                                 f"whole number of loop periods ({self.loop_period_s} s)")
        for name in self.lockstep_peers:
            validate_peer_name(name)
        if not (math.isfinite(self.lockstep_peer_timeout_s) and self.lockstep_peer_timeout_s > 0):
            raise ValueError(f"--lockstep-peer-timeout-s {self.lockstep_peer_timeout_s!r} is "
                             "invalid: expected > 0")
        if not (math.isfinite(self.lockstep_start_timeout_s) and self.lockstep_start_timeout_s > 0):
            raise ValueError(f"--lockstep-start-timeout-s {self.lockstep_start_timeout_s!r} is "
                             "invalid: expected > 0")


@dataclass
class _Peer:
    """What the simulator knows of one lockstep peer (under ``SimServer._acks_lock``)."""

    ack: TurnAck | None = None
    ack_wall: float = -math.inf  # wall time [s] the last valid ack arrived
    acks: int = 0  # valid acks received
    token: bool = False  # its liveliness token is alive
    left_at: int | None = None  # ``acks`` when it was left behind (it rejoins with a new ack)

    def live(self) -> bool:
        return (self.token and self.acks > 0
                and (self.left_at is None or self.acks > self.left_at))


class SimServer:
    """Runs one simulated vehicle behind MAVLink and Zenoh (see the module docstring).

    Args:
        config: the settings.
        vehicle: an existing VehicleSim (None: build one from the config).
        gate: MAVLink frame gate; None accepts every frame, or only correctly signed ones when
            ``config.signing_key`` is set (a :class:`SigningGate`, which also signs what is sent).
    """

    def __init__(self, config: ServerConfig, vehicle=None, gate: FrameGate | None = None) -> None:
        self.config = config
        if vehicle is None:
            from vehicle_sim.vehicle import VehicleSim

            vehicle = VehicleSim(seed=config.seed, physics_rate_hz=config.physics_rate_hz,
                                 estimator_ready_s=config.estimator_ready_s)
        self.vehicle = vehicle
        self.keys = Keys(config.namespace)
        self._steps_per_loop = int(round(config.loop_period_s * config.physics_rate_hz))
        self.chunk_loops = (config.chunk_loops if config.chunk_loops is not None
                            else chunk_loops_for(config.speed, config.loop_period_s))
        self._stop = threading.Event()
        self._arm_lock = threading.Lock()
        self._arm_targets: dict[str, list[float]] = {}
        self.counters: dict[str, int] = {
            "arm_states_applied": 0, "arm_states_dropped": 0, "clock_published": 0,
            "mocap_published": 0, "zenoh_put_errors": 0,
        }
        #: Zenoh payloads dropped per intake ("arm_state", "clock_ack") per DropReason: in
        #: stats() as intake_drops.{intake}.{reason}, and on {ns}/stats/vehicle-sim/intake_drops
        self.drops = IntakeDrops()
        self.pacer = Pacer(config.speed)
        self.clock = ClockPublisher(config.speed, config.clock_period_s)
        # ---- lockstep (aerial_interfaces.lockstep); the peers are written by Zenoh callback threads
        self._acks_lock = threading.Lock()
        self._peers: dict[str, _Peer] = {}
        self._loops_per_tick = max(1, int(round(config.clock_period_s / config.loop_period_s)))
        self._tick_k: int | None = None  # the last tick published
        self._tick_args: dict[str, Any] = {}  # its encode_clock_sample arguments
        self._released_acks: dict[str, TurnAck] = {}  # the acks that released the last barrier
        self._lockstep_started = False  # the start barrier (expected peers) has passed
        self._mocap_seq: int | None = None  # seq of the newest mocap sample published
        self._arm_seq: dict[str, int] = {}  # side -> newest arm-state seq drained
        # senders not waited for since a wait for their frame expired -> the seq given up on
        self._mav_out_of_sync: dict[tuple[int, int], int] = {}
        self.lockstep_wait_s = 0.0  # wall time spent held at barriers by a peer [s]
        self.lockstep_longest_wait_s = 0.0  # the longest single barrier wait [s]
        self.lockstep_longest_wait_peer = ""  # the peer it waited for last then
        self.lockstep_counters: dict[str, int] = {
            "ticks": 0, "mavlink_grace_expired": 0, "acks_malformed": 0, "peers_left_behind": 0,
            "held_published": 0,
        }
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._run_wall0: float | None = None
        self._run_wall_end: float | None = None
        self._run_sim0 = float(vehicle.time_s)
        rng = np.random.default_rng([config.seed, 0x6D6F636170])  # "mocap"
        self.mocap = MocapEmulator(config.mocap, rng)
        signer = None
        if gate is None and config.signing_key is not None:
            gate = signer = SigningGate(config.signing_key)
        self.mavlink = MavlinkServer(
            vehicle, config.links, origin=config.origin, gate=gate, signer=signer,
            heartbeat_by_wall=not config.lockstep,
            unix_epoch_at_start_s=(LOCKSTEP_UNIX_EPOCH_S - float(vehicle.time_s)
                                   if config.lockstep else None),
        )
        self._session = None
        self._clock_pub = None
        self._mocap_pub = None
        self._subscribers: list[Any] = []
        self._arm_channels: list[tuple[str, str, Any]] = []
        self._busy_s = 0.0
        self._load_window_start = time.monotonic()
        try:
            if config.zenoh_enabled:
                self._open_zenoh()
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ Zenoh
    def _open_zenoh(self) -> None:
        cfg = self.config
        self._session = open_session(
            listen=cfg.zenoh_listen, connect=cfg.zenoh_connect, config_file=cfg.zenoh_config
        )
        # lockstep: the clock and mocap are never dropped under congestion (a peer waits for
        # what a tick announces; a dropped sample would hold it until the peer timeout)
        pub_opts = {"congestion_control": zenoh.CongestionControl.BLOCK} if cfg.lockstep else {}
        self._clock_pub = self._session.declare_publisher(self.keys.clock, **pub_opts)
        if cfg.lockstep:
            self._subscribers.append(
                self._session.declare_subscriber(self.keys.clock_ack("*"), self._on_clock_ack))
            self._subscribers.append(self._session.liveliness().declare_subscriber(
                liveliness_pattern(cfg.namespace), self._on_liveliness, history=True))
        self._mocap_pub = self._session.declare_publisher(self.keys.mocap_pose, **pub_opts)
        for side in ARM_SIDES:
            key = self.keys.arm_state(side)
            sub = self._session.declare_subscriber(key, zenoh.handlers.RingChannel(ARM_STATE_QUEUE))
            self._subscribers.append(sub)
            self._arm_channels.append((side, key, sub))
        self._subscribers.append(declare_intake_drops_queryable(
            self._session, self.keys, SIM_PROCESS_NAME, self.drops))

    def _receive_arm_states(self) -> None:
        """Decode every arm state queued by Zenoh since the last step (the latest valid one of
        each side is applied; a malformed one is counted and dropped)."""
        for side, key, sub in self._arm_channels:
            while True:
                try:
                    sample = sub.try_recv()
                except Exception:  # the session is closing
                    break
                if sample is None:
                    break
                self._accept_arm_payload(side, key, sample.payload.to_bytes())

    def _accept_arm_payload(self, side: str, key: str, payload: bytes) -> None:
        # one JSON parse per valid state (the state's own seq); only a refused payload is parsed
        # again, for the seq it may still name
        try:
            state = decode_state(payload, key)
        except Exception as exc:  # PayloadError, or anything else: a bad sample never stops the loop
            if self.config.lockstep:
                self._note_arm_seq(side, self._payload_seq(payload, key))
            self.drops.drop("arm_state", exc)
            with self._arm_lock:
                self.counters["arm_states_dropped"] += 1
            return
        if self.config.lockstep:  # the newest seq drained, valid or not (the barrier waits for it)
            self._note_arm_seq(side, state.seq)
        positions = [float(v) for v in state.position_rad]
        with self._arm_lock:
            self._arm_targets[side] = positions

    @staticmethod
    def _payload_seq(payload: bytes, key: str) -> int | None:
        """The ``seq`` a refused arm-state payload names, None when it names none."""
        try:
            seq = decode_json_object(payload, key).get("seq")
        except Exception:  # PayloadError (a hostile payload names no seq)
            return None
        return seq if isinstance(seq, int) and not isinstance(seq, bool) else None

    def _note_arm_seq(self, side: str, seq: int | None) -> None:
        if seq is not None:
            self._arm_seq[side] = max(seq, self._arm_seq.get(side, seq))

    def _apply_arm_targets(self) -> None:
        with self._arm_lock:
            targets, self._arm_targets = self._arm_targets, {}
        for side, positions in targets.items():
            self.vehicle.set_arm_joint_targets(side, positions)
            self.counters["arm_states_applied"] += 1

    def _put(self, publisher, payload: dict[str, Any], counter: str) -> None:
        """Publish ``payload`` and count it in ``counter`` (errors in ``zenoh_put_errors``)."""
        try:
            publisher.put(encode_json_fast(payload))
        except Exception:
            self.counters["zenoh_put_errors"] += 1
            return
        self.counters[counter] += 1

    # ------------------------------------------------------------------ loop
    def request_stop(self) -> None:
        """Ask :meth:`run` to return after the current chunk (thread- and signal-safe)."""
        self._stop.set()
        self._wake()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def step_chunk(self) -> None:
        """One step of ``loop_period_s`` without pacing: receive, arms, physics, telemetry,
        Zenoh (free-running; lockstep steps in :meth:`_lockstep_step`)."""
        work_start = time.monotonic()
        self.mavlink.poll()
        if self._arm_channels:
            self._receive_arm_states()
        self._apply_arm_targets()
        self.vehicle.step(self._steps_per_loop)
        self.mavlink.update()
        t = float(self.vehicle.time_s)
        if self._clock_pub is not None and self.clock.due(t):
            self._put(self._clock_pub, self.clock.sample(t), "clock_published")
        self._publish_mocap(t)
        now = time.monotonic()
        self._busy_s += now - work_start
        if now - self._load_window_start >= 1.0:
            load = self._busy_s / (now - self._load_window_start)
            self.mavlink.telemetry.load_permille = int(min(1000, 1000 * load))
            self._busy_s = 0.0
            self._load_window_start = now

    def _publish_mocap(self, t: float) -> None:
        if self._mocap_pub is None:
            return
        if self.mocap.capture_due(t):
            truth = self.vehicle.truth()
            self.mocap.capture(t, truth.position_ned, truth.quaternion_wxyz)
        for sample in self.mocap.pop_ready(t):
            self._put(self._mocap_pub, sample, "mocap_published")
            self._mocap_seq = int(sample["seq"])

    def wait_until_due(self, t: float) -> None:
        """Block until sim time ``t`` is due on the wall clock, answering MAVLink meanwhile."""
        socks = self.mavlink.sockets()
        wait = self.pacer.wait_time(t)
        while wait > 0 and not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], min(wait, 0.05))
            if ready:
                self.mavlink.poll()  # answer commands without waiting for the chunk
            wait = self.pacer.wait_time(t)

    _wait_until_due = wait_until_due  # the name benchmarks/sim_speed.py uses

    def run(self, duration_s: float | None = None) -> None:
        """Run until :meth:`request_stop` (or ``duration_s`` / config.duration_s of sim time).

        Lockstep: raises :class:`LockstepStartTimeout` when an expected peer
        (``config.lockstep_peers``) does not acknowledge sim time 0 in time."""
        limit = duration_s if duration_s is not None else self.config.duration_s
        t_end = None if limit is None else float(self.vehicle.time_s) + limit
        if self._run_wall0 is None:
            self._run_wall0 = time.monotonic()
            self._run_sim0 = float(self.vehicle.time_s)
        self._run_wall_end = None
        self.pacer.start(float(self.vehicle.time_s))
        try:
            if self.config.lockstep:
                self._run_lockstep(t_end)
            else:
                self._run_free(t_end)
        finally:
            self._run_wall_end = time.monotonic()

    def _run_free(self, t_end: float | None) -> None:
        loops = self.chunk_loops if self.pacer.speed is not None else 1
        stop = self._stop
        while not stop.is_set():
            t = float(self.vehicle.time_s)
            if t_end is not None and t >= t_end - 1e-9:
                break
            if self.pacer.speed is not None:
                self.wait_until_due(t)
                if stop.is_set():
                    break
                self.pacer.record_start(t)
            self.step_chunk()
            for _ in range(loops - 1):
                if stop.is_set() or (t_end is not None
                                     and float(self.vehicle.time_s) >= t_end - 1e-9):
                    break
                self.step_chunk()

    # ------------------------------------------------------------------ lockstep
    def _run_lockstep(self, t_end: float | None) -> None:
        """Tick after tick (aerial_interfaces.lockstep): barrier at tick t (acks, the frames and arm states
        they name), pacing, the physics from t to t + period in ``loop_period_s`` steps (no input
        is taken between them), then the tick t + period is published."""
        period = self.config.clock_period_s
        stop = self._stop
        if self._tick_k is None:
            t0 = float(self.vehicle.time_s)
            k0 = int(round(t0 / period))
            if abs(t0 - tick_time(k0, period)) > 1e-6:
                raise ValueError(f"lockstep: the vehicle's time {t0} s is not on a tick of {period} s")
            self.mavlink.update()  # the telemetry due at the first tick, before it
            self._publish_tick(k0)
        while not stop.is_set():
            k = self._tick_k
            assert k is not None
            t = tick_time(k, period)
            if t_end is not None and t >= t_end - 1e-9:
                break
            self._barrier(k, t)
            if stop.is_set():
                break
            if self.pacer.speed is not None:
                if self.pacer.wait_time(t) < 0:
                    self.pacer.start(t)  # late (held by a peer): --speed is an upper bound
                self.wait_until_due(t)
                if stop.is_set():
                    break
                self.pacer.record_start(t)
            for _ in range(self._loops_per_tick):
                self._lockstep_step()
            self._publish_tick(k + 1)

    def _lockstep_step(self) -> None:
        """One ``loop_period_s`` of physics, the telemetry and mocap due (no MAVLink or arm
        state taken: they act from the tick barriers only, whatever their arrival timing)."""
        self.vehicle.step(self._steps_per_loop)
        self.mavlink.update()
        self._publish_mocap(float(self.vehicle.time_s))

    def _publish_tick(self, k: int) -> None:
        """Publish the clock sample of tick ``k`` (after everything due up to it)."""
        self._tick_k = k
        self._tick_args = {
            "seq": k, "speed": self.clock.speed, "mavlink_seq": self.mavlink.last_sent_seq(),
            "mocap_seq": self._mocap_seq, "acks": dict(self._released_acks),
        }
        self.lockstep_counters["ticks"] += 1
        if self._clock_pub is not None:
            t = tick_time(k, self.config.clock_period_s)
            self._put(self._clock_pub, encode_clock_sample(t, **self._tick_args), "clock_published")

    def _publish_held(self, t: float) -> None:
        if self._clock_pub is not None:
            self._put(self._clock_pub, encode_clock_sample(t, held=True, **self._tick_args),
                      "clock_published")
            self.lockstep_counters["held_published"] += 1

    def _wake(self) -> None:
        try:
            self._wake_w.send(b"\0")
        except OSError:  # full (the loop will wake anyway) or closed
            pass

    def _on_clock_ack(self, sample) -> None:
        peer = str(sample.key_expr).rsplit("/", 1)[-1]
        try:
            ack = decode_turn_ack(sample.payload.to_bytes(), str(sample.key_expr))
        except Exception as exc:  # PayloadError, or anything else: never kill Zenoh's thread
            self.drops.drop("clock_ack", exc)
            with self._acks_lock:
                self.lockstep_counters["acks_malformed"] += 1
            return
        with self._acks_lock:
            p = self._peers.setdefault(peer, _Peer())
            p.ack, p.ack_wall, p.acks = ack, time.monotonic(), p.acks + 1
        self._wake()

    def _on_liveliness(self, sample) -> None:
        peer = str(sample.key_expr).rsplit("/", 1)[-1]
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._acks_lock:
            p = self._peers.setdefault(peer, _Peer())
            if not alive and p.token and p.live():
                self.lockstep_counters["peers_left_behind"] += 1
            if not alive:
                p.left_at = p.acks  # left behind at once; rejoins with its next ack
            p.token = alive
        self._wake()

    def live_peers(self) -> dict[str, float]:
        """The lockstep peers waited for now (liveliness token alive, acked, not left behind):
        name -> the sim time of their last ack."""
        with self._acks_lock:
            return {n: p.ack.sim_time_s for n, p in self._peers.items()
                    if p.live() and p.ack is not None}

    def _barrier(self, k: int, t: float) -> None:
        """Hold at tick ``t`` until every live peer has acknowledged it and what the acks name
        has arrived (the MAVLink frame, within MAVLINK_GRACE_S; the arm states), and, before the
        first step, until every expected peer has acknowledged tick 0; answer MAVLink and
        re-publish the tick (``held``) every LOCKSTEP_KEEPALIVE_S meanwhile. Then apply the arm
        states drained."""
        cfg = self.config
        w0 = time.monotonic()
        next_keepalive = w0 + LOCKSTEP_KEEPALIVE_S
        start = not self._lockstep_started and bool(cfg.lockstep_peers)
        start_deadline = w0 + cfg.lockstep_start_timeout_s if start else math.inf
        examined: dict[str, tuple[int, str]] = {}  # peer -> (its acks count, "ok"|"wait"|"skip")
        socks = [*self.mavlink.sockets(), self._wake_r]
        waited_for = ""
        while not self._stop.is_set():
            self.mavlink.poll()
            if self._arm_channels:
                self._receive_arm_states()
            now = time.monotonic()
            blocker, wake_at, poll_soon, acks = self._barrier_check(t, w0, now, examined)
            if start:
                missing = self._missing_start_peers()
                if missing:
                    if now >= start_deadline:
                        raise LockstepStartTimeout(missing, cfg.lockstep_start_timeout_s,
                                                   cfg.namespace)
                    blocker = blocker or missing[0]
                    wake_at = min(wake_at, start_deadline)
            if blocker is None:
                break
            waited_for = blocker
            if now >= next_keepalive:
                self._publish_held(t)  # held: the simulator is alive (same tick, "held")
                next_keepalive = now + LOCKSTEP_KEEPALIVE_S
            timeout = min(wake_at, next_keepalive) - now
            timeout = min(max(timeout, 0.0), 0.001 if poll_soon else 0.05)
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):  # closing
                return
            if self._wake_r in ready:
                try:
                    while self._wake_r.recv(4096):
                        pass
                except (BlockingIOError, InterruptedError, OSError):
                    pass
        else:
            return
        self._lockstep_started = True
        self._released_acks = acks
        if waited_for:
            w = time.monotonic() - w0
            self.lockstep_wait_s += w
            if w > self.lockstep_longest_wait_s:
                self.lockstep_longest_wait_s, self.lockstep_longest_wait_peer = w, waited_for
        self._apply_arm_targets()

    def _missing_start_peers(self) -> list[str]:
        with self._acks_lock:
            return [n for n in self.config.lockstep_peers
                    if (p := self._peers.get(n)) is None or p.ack is None
                    or p.ack.sim_time_s < -1e-9]

    def _barrier_check(self, t: float, w0: float, now: float,
                       examined: dict[str, tuple[int, str]]
                       ) -> tuple[str | None, float, bool, dict[str, TurnAck]]:
        """(a peer that holds tick ``t`` or None, the wall time to look again at the latest,
        whether to poll soon (an arm state is awaited), the acks of the live peers)."""
        timeout = self.config.lockstep_peer_timeout_s
        blocker: str | None = None
        wake_at = math.inf
        poll_soon = False
        acks: dict[str, TurnAck] = {}
        with self._acks_lock:
            live = [(n, p) for n, p in sorted(self._peers.items()) if p.live()]
            for name, p in live:
                if p.left_at is not None:
                    p.left_at = None  # acked again since it was left behind: it rejoins
                ack = p.ack
                assert ack is not None
                overdue_at = max(p.ack_wall, w0) + timeout
                if ack.sim_time_s < t - 1e-9 or not self._arm_states_in(name, ack):
                    if now >= overdue_at:  # the backstop: a hung peer is left behind
                        p.left_at = p.acks
                        self.lockstep_counters["peers_left_behind"] += 1
                        continue
                    if blocker is None:
                        blocker = name
                    wake_at = min(wake_at, overdue_at)
                    poll_soon = poll_soon or ack.sim_time_s >= t - 1e-9  # an arm state awaited
                    continue
                acks[name] = ack
                if ack.mavlink is None:
                    continue
                sender, seq = (ack.mavlink[0], ack.mavlink[1]), ack.mavlink[2]
                reached = seq8_reached(self.mavlink.rx_seq.get(sender), seq)
                seen = examined.get(name)
                if seen is None or seen[0] != p.acks:  # the moment this ack is examined
                    gave_up = self._mav_out_of_sync.get(sender)
                    if gave_up is not None and (reached or seq8_reached(self.mavlink.rx_seq.get(sender), gave_up)):
                        # back in sync: the frame given up on has come or been passed (it was
                        # late, or lost with the link flowing again); only a sender still
                        # silent is not waited for
                        del self._mav_out_of_sync[sender]
                        gave_up = None
                    if gave_up is not None:
                        mode = "ok" if reached else "skip"
                    else:
                        mode = "ok" if reached else "wait"
                    examined[name] = (p.acks, mode)
                else:
                    mode = seen[1]
                if mode != "wait" or reached:
                    continue
                grace_end = p.ack_wall + MAVLINK_GRACE_S
                if now >= grace_end:  # the frame was lost: stop waiting for this sender
                    self.lockstep_counters["mavlink_grace_expired"] += 1
                    self._mav_out_of_sync[sender] = seq
                    examined[name] = (p.acks, "skip")
                    continue
                if blocker is None:
                    blocker = name
                wake_at = min(wake_at, grace_end)
        return blocker, wake_at, poll_soon, acks

    def _arm_states_in(self, peer: str, ack: TurnAck) -> bool:
        """The arm emulator's ack: every state it names has been drained."""
        if peer != ARMS_EMULATOR_PEER:
            return True
        return all(self._arm_seq.get(side, -1) >= n for side, n in ack.arm_state_seq.items())

    # ------------------------------------------------------------------ stats
    def stats(self) -> dict[str, Any]:
        """Counters of the whole process (MAVLink receive/transmit, arms, mocap, pacing)."""
        out: dict[str, Any] = dict(self.mavlink.stats)
        with self._arm_lock:
            out.update({f"server.{k}": v for k, v in self.counters.items()})
        out["mocap.captured"] = self.mocap.captured
        out["mocap.dropped"] = self.mocap.dropped
        out["mocap.blacked_out"] = self.mocap.blacked_out
        out["pacer.reanchors"] = self.pacer.reanchors
        for intake, per in self.drops.snapshot().items():
            out.update({f"intake_drops.{intake}.{reason}": n for reason, n in per.items()})
        sim_t = float(self.vehicle.time_s)
        wall = 0.0
        if self._run_wall0 is not None:
            end = self._run_wall_end if self._run_wall_end is not None else time.monotonic()
            wall = end - self._run_wall0
        out["sim_time_s"] = round(sim_t, 6)
        out["wall_time_s"] = round(wall, 3)
        out["achieved_speed"] = round((sim_t - self._run_sim0) / wall, 3) if wall > 0 else 0.0
        if self.config.lockstep:
            out["lockstep.wait_s"] = round(self.lockstep_wait_s, 3)
            out["lockstep.longest_wait_s"] = round(self.lockstep_longest_wait_s, 3)
            out["lockstep.longest_wait_peer"] = self.lockstep_longest_wait_peer
            with self._acks_lock:
                out.update({f"lockstep.{k}": v for k, v in self.lockstep_counters.items()})
        return out

    def close(self) -> None:
        """Release sockets and the Zenoh session (idempotent)."""
        self._stop.set()
        if hasattr(self, "mavlink"):
            self.mavlink.close()
        for sub in self._subscribers:
            try:
                sub.undeclare()
            except Exception:
                pass
        self._subscribers = []
        self._arm_channels = []
        if self._session is not None:
            try:
                self._session.close()
            except Exception:
                pass
            self._session = None
        for sock in (getattr(self, "_wake_r", None), getattr(self, "_wake_w", None)):
            if sock is not None:
                sock.close()
