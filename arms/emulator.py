"""The dual-arm servo emulator: two :class:`arms.servo.ServoChain` behind the Zenoh arm bus.

What it does, per arm (keys from :class:`aerial_interfaces.bus.Keys`):

* subscribes to ``{ns}/arms/{side}/command``; every payload reaches the servos after the bus
  latency (``ServoParams.latency_s`` plus ``--added-latency-s``), where it is validated
  (:func:`aerial_interfaces.arm_protocol.decode_command`) and its ``seq`` checked: malformed payloads, NaN or
  infinite values, wrong joint counts and stale sequence numbers (``seq`` not above the last
  accepted one) are dropped, counted and reported in ``status``; out-of-range positions and
  speeds are clamped at the stops and flagged. After a watchdog hold, a command with any ``seq``
  starts a new stream (the companion may have restarted);
* watchdog: no valid command for :data:`aerial_interfaces.arm_protocol.WATCHDOG_TIMEOUT_S` and the servos hold
  where they stop, ``status.watchdog`` true and ``status.mode`` ``"hold"``;
* publishes ``{ns}/arms/{side}/state`` at ``rate_hz`` on the emulator's clock: the simulator's
  ``{ns}/clock`` when it is published (the model is stepped on sim time, so it keeps up at any
  ``--speed``), else the host's monotonic clock;
* answers the ``{ns}/arms/info`` queryable with joint names, limits, servo parameters, faults;
* hostile or malformed input on its intakes (``arm_command``: ``{ns}/arms/*/command``,
  ``clock``: ``{ns}/clock``) is dropped and counted per intake per
  :class:`aerial_interfaces.bus.DropReason`, judged as it arrives (a command is still handed to
  the servos, which drop it at delivery and count it in ``status.counters`` as before): in
  ``stats()["intake_drops"]`` (the exit ``stats`` line) and on the queryable
  ``{ns}/stats/arms-emulator/intake_drops``.

Faults (seeded with ``seed``): stuck joints (from ``stuck_after_s`` on), a fraction of command and
state messages dropped in transport, added command latency.

Lockstep (:mod:`aerial_interfaces.lockstep`): while the clock samples say ``"lockstep": true`` the loop is
driven by the simulator's ticks instead of a timer. For each new tick ``t`` (a held sample with a
new ``t`` is a tick; a repeated ``t`` is not) it

1. waits until its command intake has seen, per side, the command ``seq`` the companion's ack in
   the tick announces (received counts, whatever becomes of the command: accepted, refused, or
   lost to ``drop_fraction``), at most :data:`LOCKSTEP_COMMAND_WAIT_S` of wall time
   (``stats()["lockstep_command_waits_expired"]``: a companion killed mid-tick);
2. takes, in the loop thread and per side in arrival order, the commands up to the announced one
   and schedules each at its ``stamp`` + latency (sim time; at the model's current time if that
   is already past, at ``t`` + latency at the latest), not at its arrival;
3. steps both arms to ``t``, publishes the states due on the ``rate_hz`` grid of sim time (one per
   side per 10 ms tick at 100 Hz) stamped exactly ``t``, and acknowledges ``t`` on
   ``{ns}/clock/ack/arms-emulator`` naming the last state ``seq`` published per side.

Drops are then drawn from per-side generators of their own (commands, states) seeded by ``seed``,
in an order that depends only on the sim-time inputs, so a run is reproducible byte for byte. The
liveliness token ``{ns}/lockstep/peer/arms-emulator`` is declared for the emulator's lifetime.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from aerial_interfaces.arm_protocol import (
    COUNTER_NAMES,
    HOME_POSITION_RAD,
    JOINT_NAMES,
    N_JOINTS,
    STATE_RATE_HZ,
    WATCHDOG_TIMEOUT_S,
    ArmInfo,
    ArmState,
    ArmStatus,
    CommandRejected,
    decode_command,
    joint_limits,
    urdf_joint_names,
)
from aerial_interfaces.bus import (
    ARM_SIDES,
    DEFAULT_NAMESPACE,
    Clock,
    IntakeDrops,
    Keys,
    PayloadError,
    declare_intake_drops_queryable,
    decode_json_object,
    validate_namespace,
)
from aerial_interfaces.lockstep import (
    ARMS_EMULATOR_PEER,
    COMPANION_PEER,
    ClockTick,
    TurnAck,
    decode_clock_tick,
    encode_turn_ack,
    liveliness_key,
)
from arms.servo import ServoChain, ServoParams

__all__ = ["LOCKSTEP_COMMAND_WAIT_S", "ArmEmulator", "EmulatorConfig", "StuckJoint", "parse_stuck_joint"]

_JSON_KEYS = {name: f"{json.dumps(name)}:" for name in COUNTER_NAMES}

_CLOCK_JUMP_S = 60.0
"""A clock step larger than this [s] (or backwards, or a wall/sim switch) rebases the model;
smaller steps (a stalled loop) are integrated, so the model catches up."""


_MAX_WAIT_S = 0.1
"""Longest the loop sleeps [s of wall time] without a due tick (a safety net: it is woken when a
clock sample makes the next tick due earlier, or on stop())."""


LOCKSTEP_COMMAND_WAIT_S = 1.0
"""Longest a lockstep tick waits [s of wall time] for the arm commands its clock sample announces
(a backstop: a companion killed mid-tick must not freeze the emulator)."""

_GRID_EPS = 1e-6
"""Tolerance [periods] of the lockstep state grid: tick ``t`` is on grid point ``floor(t * rate + eps)``."""


class _LoopClock(Clock):
    """:class:`aerial_interfaces.bus.Clock` that also tells the loop how long to sleep until a time is reached."""

    @property
    def sample_time_s(self) -> float | None:
        """Sim time of the last clock sample taken [s], None on the wall clock."""
        return self._sim_time_s

    def wall_delay_s(self, t: float) -> float:
        """Wall seconds until ``now()`` reaches ``t`` without a new sample; inf if only a new sample can."""
        if self._sim_time_s is None:
            return t - time.monotonic()
        ahead_s = t - self._sim_time_s
        if ahead_s > self._max_extrapolation_s:
            return math.inf  # now() stops extrapolating before t: wait for the next clock sample
        return self._wall_at_sample + ahead_s / self._speed - time.monotonic()


@dataclass(frozen=True)
class StuckJoint:
    side: str
    index: int

    def __str__(self) -> str:
        return f"{self.side}:{self.index}"


def parse_stuck_joint(text: str) -> StuckJoint:
    """Parse ``SIDE:INDEX`` (e.g. ``right:3``, the right elbow), or raise ValueError saying what is allowed."""
    side, sep, index = text.partition(":")
    if not sep or side not in ARM_SIDES or not index.isdigit() or not 0 <= int(index) < N_JOINTS:
        raise ValueError(
            f"--stuck-joint {text!r} is not valid: expected SIDE:INDEX with SIDE in {{{', '.join(ARM_SIDES)}}} "
            f"and INDEX in 0..{N_JOINTS - 1} (0 shoulder_pitch, 1 shoulder_roll, 2 shoulder_yaw, 3 elbow_pitch)"
        )
    return StuckJoint(side, int(index))


@dataclass(frozen=True)
class EmulatorConfig:
    """Everything the emulator needs besides its Zenoh session."""

    namespace: str = DEFAULT_NAMESPACE
    rate_hz: float = STATE_RATE_HZ
    """State publication rate [Hz] on the emulator's clock."""
    servo: ServoParams = field(default_factory=ServoParams)
    watchdog_timeout_s: float = WATCHDOG_TIMEOUT_S
    stuck_joints: tuple[StuckJoint, ...] = ()
    stuck_after_s: float = 0.0
    """Clock time after start-up [s] at which the stuck joints jam."""
    drop_fraction: float = 0.0
    """Fraction of command and state messages lost in transport (0..1)."""
    added_latency_s: float = 0.0
    """Extra delay [s] before a command reaches the servos."""
    seed: int = 0
    lockstep: bool = False
    """Wait for the simulator's clock: no state is published on the wall clock, the model starts
    with the first clock sample, and commands received before it wait in the lockstep intake
    (``--lockstep``; a lockstep run's state ``seq`` then start at 0 at its first tick, so the run
    is reproducible byte for byte). Without it the emulator runs on the wall clock until a clock
    comes, and still follows a lockstep clock when one does."""

    def __post_init__(self) -> None:
        validate_namespace(self.namespace)
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 2000.0):
            raise ValueError(f"--rate-hz must be between 1 and 2000, got {self.rate_hz!r}")
        if not (math.isfinite(self.watchdog_timeout_s) and self.watchdog_timeout_s > 0):
            raise ValueError(f"watchdog timeout must be a positive number of seconds, got {self.watchdog_timeout_s!r}")
        if not (math.isfinite(self.drop_fraction) and 0.0 <= self.drop_fraction < 1.0):
            raise ValueError(f"--drop-fraction must be in [0, 1), got {self.drop_fraction!r}")
        if not (math.isfinite(self.added_latency_s) and 0.0 <= self.added_latency_s <= 10.0):
            raise ValueError(f"--added-latency-s must be between 0 and 10 s, got {self.added_latency_s!r}")
        if not (math.isfinite(self.stuck_after_s) and self.stuck_after_s >= 0.0):
            raise ValueError(f"--stuck-after-s must be a non-negative number of seconds, got {self.stuck_after_s!r}")

    def faults_json(self) -> dict[str, Any]:
        return {
            "stuck_joints": [str(s) for s in self.stuck_joints],
            "stuck_after_s": self.stuck_after_s,
            "drop_fraction": self.drop_fraction,
            "added_latency_s": self.added_latency_s,
            "seed": self.seed,
        }


class _Arm:
    """Bus-side state of one arm: its servos, the in-flight commands, the counters."""

    def __init__(self, side: str, config: EmulatorConfig, t0: float) -> None:
        self.side = side
        self.chain = ServoChain(joint_limits(side), config.servo, HOME_POSITION_RAD[side])
        self.t = t0
        self.in_flight: deque[tuple[float, bytes]] = deque()
        self.counters = dict.fromkeys(COUNTER_NAMES, 0)
        self.last_seq: int | None = None
        self.last_valid_t: float | None = None
        self.watchdog = True
        self.last_error: str | None = None
        self.state_seq = 0
        self.stuck_pending = [s.index for s in config.stuck_joints if s.side == side]
        # constant part of every state payload, and the last error message JSON-encoded
        self.json_side = f'"side":{json.dumps(side)},"joint_names":{json.dumps(list(JOINT_NAMES), separators=(",", ":"))},'
        self.json_error: tuple[str | None, str] = (None, "null")
        self.last_published_seq: int | None = None
        self.last_free_stamp = -math.inf  # stamp of the last state published in free-running mode
        self.last_free_payload: bytes | None = None  # the last command received in free-running mode
        # lockstep intake: raw payloads in arrival order (Zenoh callback), then parsed into
        # (seq or None, stamp or None, payload) by the loop thread, which alone takes them
        self.rx: deque[bytes] = deque()
        self.intake: deque[tuple[int | None, float | None, bytes]] = deque()
        self.taken_seq: int | None = None  # seq of the last command taken by a lockstep tick
        self.given_up_seq: int | None = None  # an announced seq that never came (backstop expired)
        index = ARM_SIDES.index(side)
        self.command_rng = np.random.default_rng([config.seed, 1, index])
        self.state_rng = np.random.default_rng([config.seed, 2, index])


class ArmEmulator:
    """Both arms on one Zenoh session. ``run()`` blocks until ``stop()``; thread-safe."""

    def __init__(self, session: zenoh.Session, config: EmulatorConfig,
                 drops: IntakeDrops | None = None) -> None:
        self.config = config
        self.keys = Keys(config.namespace)
        #: payloads dropped per intake ("arm_command", "clock") per DropReason
        self.drops = IntakeDrops() if drops is None else drops
        self._session = session
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = False
        self._clock = _LoopClock()
        self._rng = np.random.default_rng(config.seed)
        self._was_sim = False
        self._t_last = self._clock.now()
        self._t_start = self._t_last
        self._arms = {side: _Arm(side, config, self._t_last) for side in ARM_SIDES}
        self.clock_errors = 0
        self.overruns = 0
        self.reply_errors = 0
        self.last_reply_error = ""
        # lockstep (see the module docstring); the counters are in stats()
        self._lockstep = False  # the last clock sample said "lockstep": true
        self._in_lockstep = False  # the model runs on lockstep ticks (since the last rebase)
        self._ticks: deque[ClockTick] = deque()  # ticks taken by the clock callback, not yet run
        self._last_tick_t: float | None = None
        self._last_state_k: int | None = None  # grid point of the last lockstep states
        self._no_state_until = -math.inf  # entering lockstep behind a free-running sim state's stamp
        self._cmd_waiting = False
        self.lockstep_ticks = 0
        self.lockstep_repeated_ticks = 0
        self.lockstep_rebases = 0
        self.lockstep_command_waits = 0
        self.lockstep_command_waits_expired = 0
        self.lockstep_command_wait_s = 0.0
        self.ack_errors = 0
        # what run() is sleeping for (read by the clock callback to decide whether to wake it)
        self._loop_waiting = False
        self._loop_next_tick = 0.0
        self._loop_was_sim = False
        self._loop_wake_wall = math.inf
        self._loop_period = 1.0 / config.rate_hz
        self._publishers = {
            side: session.declare_publisher(self.keys.arm_state(side), express=True,
                                            congestion_control=zenoh.CongestionControl.BLOCK)
            for side in ARM_SIDES
        }
        # one subscriber for both arms' commands: Zenoh runs each subscriber's callbacks on a Python
        # thread of its own, and the companion sends both arms' commands back to back, so one
        # thread wakes once for the pair instead of two threads waking once each
        self._subscribers = [
            session.declare_subscriber(self.keys.arm_command("*"), self._command_callback())
        ]
        self._subscribers.append(session.declare_subscriber(self.keys.clock, self._on_clock))
        self._queryable = session.declare_queryable(self.keys.arms_info, self._on_info_query)
        self._drops_queryable = declare_intake_drops_queryable(session, self.keys, ARMS_EMULATOR_PEER, self.drops)
        # BLOCK, not Zenoh's default DROP: a lockstep ack or state dropped under a burst would hold
        # the simulator until its peer timeout (seen: 10 s stalls at --speed max)
        self._ack_pub = session.declare_publisher(self.keys.clock_ack(ARMS_EMULATOR_PEER), express=True,
                                                  congestion_control=zenoh.CongestionControl.BLOCK)
        self._last_ack: tuple[float, bytes] | None = None  # re-sent when the tick is held
        # last: a peer that sees the token also knows every declaration above
        self._token = session.liveliness().declare_token(liveliness_key(config.namespace, ARMS_EMULATOR_PEER))

    # ------------------------------------------------------------------ Zenoh callbacks
    def _command_callback(self):
        latency = self.config.servo.latency_s + self.config.added_latency_s
        arm_by_key = {self.keys.arm_command(side): arm for side, arm in self._arms.items()}

        def on_command(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            arm = arm_by_key.get(key)
            if arm is None:
                return  # {ns}/arms/SIDE/command for a side that does not exist
            payload = sample.payload.to_bytes()
            try:  # judged on arrival for the intake counters; the servos judge it again at delivery
                decode_command(payload, key)
            except CommandRejected as exc:
                self.drops.drop("arm_command", exc)
            with self._lock:
                if self._lockstep or (self.config.lockstep and not self._clock.is_sim):
                    # the loop takes it at the tick that announces it (with --lockstep, also one
                    # that overtook the simulator's first tick)
                    arm.rx.append(payload)
                    if self._cmd_waiting:
                        self._wake.notify_all()
                    return
                arm.last_free_payload = payload
                if self.config.drop_fraction > 0 and self._rng.random() < self.config.drop_fraction:
                    return  # lost in transport: the servos never see it
                arm.in_flight.append((self._now_locked() + latency, payload))

        return on_command

    def _on_clock(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        with self._lock:
            try:
                tick = None
                if b"lockstep" in payload:
                    tick = decode_clock_tick(decode_json_object(payload, self.keys.clock), self.keys.clock)
                self._clock.on_clock_sample(payload, self.keys.clock)
            except PayloadError as exc:
                self.clock_errors += 1
                self.drops.drop("clock", exc)
                return
            if tick is not None:
                self._lockstep = True
                self._take_tick_locked(tick)
                return
            if self._lockstep:  # a free-running clock again: wake the loop waiting for a tick
                self._lockstep = False
                self._wake.notify_all()
            if self._loop_waiting and self._sample_needs_loop():
                self._wake.notify_all()

    def _take_tick_locked(self, tick: ClockTick) -> None:
        """Queue a lockstep tick for the loop if its time is new (lock held)."""
        t = tick.sim_time_s
        last = self._last_tick_t
        if last is not None and t <= last:
            if t >= last - self._clock.restart_jump_s:
                self.lockstep_repeated_ticks += 1  # a held sample, or a stale one
                if tick.held and self._last_ack is not None and abs(self._last_ack[0] - t) < 1e-9:
                    # the simulator still holds the tick we acked: say it again (an ack can be
                    # lost on the way; the simulator takes a repeated ack as the same ack)
                    try:
                        self._ack_pub.put(self._last_ack[1])
                    except Exception:  # noqa: BLE001 - the session closing
                        self.ack_errors += 1
                return
            self._ticks.clear()  # the simulator restarted from an earlier time
        self._last_tick_t = t
        self._ticks.append(tick)
        self._wake.notify_all()

    def _sample_needs_loop(self) -> bool:
        """Whether the clock sample just taken makes the sleeping loop's plans wrong (lock held).

        The loop sleeps until its next tick is due on the clock as it was; a sample that moves that
        moment earlier by more than 5 % of a period, switches the clock to sim time, or restarts the
        schedule (a clock jump back) wakes it. Otherwise its timer stands and no wake-up is spent.
        """
        if self._clock.is_sim != self._loop_was_sim:
            return True
        period = self._loop_period
        sample_s = self._clock.sample_time_s
        if sample_s is not None and sample_s < self._loop_next_tick - 2 * period:
            return True
        wake_wall = time.monotonic() + self._clock.wall_delay_s(self._loop_next_tick)
        return wake_wall < self._loop_wake_wall - 0.05 * period / self._clock.speed

    def info(self) -> ArmInfo:
        with self._lock:
            is_sim = self._clock.is_sim
            stuck_at_s = self._t_start + self.config.stuck_after_s  # clock time the stuck joints jam
        servo = self.config.servo.to_json()
        servo["position_control"] = (
            "v_demand = clip(sign(e) min(kp |e|, sqrt(2 a_max |e|)) + v_ff, +-v_max), e = q_ref - q - (v - v_ff) tau; "
            "v_demand also within +-sqrt(2 a_max room to the stop); "
            "dv/dt = clip((v_demand - v) / tau, +-a_max); hard stops at the URDF limits"
        )
        return ArmInfo(
            namespace=self.config.namespace,
            joint_names={side: urdf_joint_names(side) for side in ARM_SIDES},
            limits={side: joint_limits(side) for side in ARM_SIDES},
            servo=servo,
            rate_hz=self.config.rate_hz,
            watchdog_timeout_s=self.config.watchdog_timeout_s,
            home_position_rad=dict(HOME_POSITION_RAD),
            clock="sim" if is_sim else "wall",
            faults={**self.config.faults_json(), "stuck_at_s": stuck_at_s},
        )

    def _on_info_query(self, query: zenoh.Query) -> None:
        try:
            query.reply(query.key_expr, self.info().encode())
        except Exception as exc:  # the querier went away: nothing to answer
            self.reply_errors += 1
            self.last_reply_error = str(exc)

    # ------------------------------------------------------------------ time
    def _now_locked(self) -> float:
        """Clock time [s]; shifts every stored time when the clock jumps or changes source."""
        t = self._clock.now()
        is_sim = self._clock.is_sim
        if is_sim != self._was_sim or t < self._t_last - 1e-9 or t > self._t_last + _CLOCK_JUMP_S:
            self._shift_locked(t - self._t_last)
            self._was_sim = is_sim
        self._t_last = t
        return t

    def _shift_locked(self, delta: float) -> None:
        """Move every stored clock time by ``delta`` [s] (a rebase: the model does not move)."""
        self._t_start += delta
        for arm in self._arms.values():
            arm.t += delta
            if arm.last_valid_t is not None:
                arm.last_valid_t += delta
            arm.in_flight = deque((ta + delta, p) for ta, p in arm.in_flight)

    # ------------------------------------------------------------------ servo side
    def _deliver(self, arm: _Arm, payload: bytes) -> None:
        """A command payload reaches the servos at ``arm.t``: validate, count, apply."""
        key = self.keys.arm_command(arm.side)
        try:
            cmd = decode_command(payload, key)
            if arm.last_seq is not None and not arm.watchdog and cmd.seq <= arm.last_seq:
                raise CommandRejected("stale_seq", f"{key}: seq {cmd.seq} is not above the last accepted seq {arm.last_seq}")
        except CommandRejected as exc:
            arm.counters[exc.reason] += 1
            arm.last_error = str(exc)
            return
        clamped = arm.chain.set_reference(cmd.position_rad, cmd.velocity_rad_s)
        arm.counters["accepted"] += 1
        if any(clamped):
            arm.counters["clamped"] += 1
        arm.last_seq = cmd.seq
        arm.last_valid_t = arm.t
        arm.watchdog = False

    def _advance(self, arm: _Arm, t: float) -> None:
        """Step one arm's model to clock time ``t``, handling deliveries, watchdog and faults in order."""
        stuck_t = self._t_start + self.config.stuck_after_s
        while True:
            t_cmd = arm.in_flight[0][0] if arm.in_flight else math.inf
            t_wd = (
                arm.last_valid_t + self.config.watchdog_timeout_s
                if not arm.watchdog and arm.last_valid_t is not None
                else math.inf
            )
            t_stuck = stuck_t if arm.stuck_pending else math.inf
            t_event, kind = min((t_stuck, "stuck"), (t_cmd, "command"), (t_wd, "watchdog"))
            if t_event > t:
                break
            t_event = max(t_event, arm.t)
            arm.chain.step(t_event - arm.t)
            arm.t = t_event
            if kind == "stuck":
                for index in arm.stuck_pending:
                    arm.chain.set_stuck(index)
                arm.stuck_pending = []
            elif kind == "command":
                self._deliver(arm, arm.in_flight.popleft()[1])
            else:
                arm.watchdog = True
                arm.chain.hold()
        if t > arm.t:
            arm.chain.step(t - arm.t)
            arm.t = t

    def _state(self, arm: _Arm) -> ArmState:
        chain = arm.chain
        status = ArmStatus(
            mode="hold" if arm.watchdog else "track",
            watchdog=arm.watchdog,
            clamped=chain.clamped,
            at_stop=chain.at_stop,
            counters=dict(arm.counters),
            clock="sim" if self._clock.is_sim else "wall",
            last_command_seq=arm.last_seq,
            command_age_s=None if arm.last_valid_t is None else round(arm.t - arm.last_valid_t, 6),
            last_error=arm.last_error,
        )
        state = ArmState(
            seq=arm.state_seq,
            stamp_s=arm.t,
            position_rad=chain.measured_position_rad(),
            velocity_rad_s=chain.measured_velocity_rad_s(),
            load=chain.load(),
            reference_rad=chain.reference_rad,
            status=status,
            side=arm.side,
        )
        arm.state_seq += 1
        return state

    def _encode_state(self, arm: _Arm) -> bytes:
        """``self._state(arm).encode()``, byte for byte, without the dataclasses and the generic encoder.

        The payload is written with the formatting ``aerial_interfaces.bus.encode_json`` uses (``json.dumps``
        with separators ``","`` and ``":"``, ASCII only): floats by ``repr``, the constant fields
        pre-encoded, the last error message re-encoded only when it changes. A non-finite number
        (which the model never produces) goes through the reference path, which refuses it.
        """
        chain = arm.chain
        pos = chain.measured_position_rad()
        vel = chain.measured_velocity_rad_s()
        load = chain.load()
        ref = chain.reference_rad
        stamp = arm.t
        age = None if arm.last_valid_t is None else round(arm.t - arm.last_valid_t, 6)
        if not math.isfinite(sum(pos) + sum(vel) + sum(load) + sum(ref) + stamp + (age or 0.0)):
            return self._state(arm).encode()
        if arm.json_error[0] != arm.last_error:
            arm.json_error = (arm.last_error, "null" if arm.last_error is None else json.dumps(arm.last_error))
        c = arm.counters
        payload = (
            f'{{"seq":{arm.state_seq},"stamp":{stamp!r},{arm.json_side}'
            f'"position":[{",".join(map(repr, pos))}],"velocity":[{",".join(map(repr, vel))}],'
            f'"load":[{",".join(map(repr, load))}],"reference":[{",".join(map(repr, ref))}],'
            f'"status":{{"mode":"{"hold" if arm.watchdog else "track"}","watchdog":{"true" if arm.watchdog else "false"},'
            f'"clamped":[{",".join(["true" if b else "false" for b in chain.clamped])}],'
            f'"at_stop":[{",".join(["true" if b else "false" for b in chain.at_stop])}],'
            f'"counters":{{{",".join([f"{_JSON_KEYS[k]}{v!r}" for k, v in c.items()])}}},'
            f'"clock":"{"sim" if self._clock.is_sim else "wall"}",'
            f'"last_command_seq":{"null" if arm.last_seq is None else repr(arm.last_seq)},'
            f'"command_age_s":{"null" if age is None else repr(age)},"last_error":{arm.json_error[1]}}}}}'
        )
        arm.state_seq += 1
        return payload.encode("ascii")

    def step_and_publish(self) -> float | None:
        """Advance both arms to now and publish their states; returns the clock time [s].

        Free-running mode only: in lockstep (or with a lockstep tick just in) it does nothing and
        returns None, the ticks drive the model."""
        with self._lock:
            if self._lockstep or self._ticks:
                return None
            t = self._now_locked()
            payloads = []
            for side, arm in self._arms.items():
                self._advance(arm, t)
                payload = self._encode_state(arm)
                if self.config.drop_fraction > 0 and self._rng.random() < self.config.drop_fraction:
                    continue
                payloads.append((side, payload))
                arm.last_published_seq = arm.state_seq - 1
                arm.last_free_stamp = t
        for side, payload in payloads:
            self._publishers[side].put(payload)
        return t

    # ------------------------------------------------------------------ lockstep
    def _enter_lockstep_locked(self, t: float) -> None:
        """Put the model on the lockstep timeline at tick ``t``: a rebase, the arms do not move.

        The stuck joints that have not jammed yet jam ``stuck_after_s`` after this first tick (the
        free-running time before it depends on the machine, the tick does not)."""
        arm0 = self._arms[ARM_SIDES[0]]
        if self._clock.is_sim and self._was_sim and t <= arm0.last_free_stamp < t + self._clock.restart_jump_s:
            self._no_state_until = arm0.last_free_stamp  # never a stamp twice, nor backwards
        else:
            self._no_state_until = -math.inf
        self._shift_locked(t - arm0.t)
        if any(arm.stuck_pending for arm in self._arms.values()):
            self._t_start = t
        for arm in self._arms.values():
            arm.t = t  # the same for both arms (they are always stepped together), to the bit
            arm.given_up_seq = None
            if not self._in_lockstep and arm.last_free_payload is not None:
                # a command received just before the first tick was taken already
                arm.taken_seq = self._parse_command(arm.last_free_payload)[0]
                arm.last_free_payload = None
        self._t_last = t
        self._was_sim = True
        self._last_state_k = None
        self._in_lockstep = True
        self.lockstep_rebases += 1

    def _leave_lockstep_locked(self) -> float:
        """Back to free-running: what the intake still holds is scheduled; returns the model time."""
        self._flush_intake_locked()
        self._in_lockstep = False
        return self._arms[ARM_SIDES[0]].t

    def _flush_intake_locked(self) -> None:
        """Schedule everything the lockstep intake holds (the clock is not, or no longer, lockstep)."""
        self._drain_rx_locked()
        for arm in self._arms.values():
            self._take_commands_locked(arm, len(arm.intake), arm.t)

    @staticmethod
    def _parse_command(payload: bytes) -> tuple[int | None, float | None]:
        """``seq`` and ``stamp`` of a command payload, None for what is missing or invalid (the
        servos judge the payload itself when it reaches them)."""
        try:
            obj = decode_json_object(payload, "command")
        except PayloadError:
            return None, None
        seq, stamp = obj.get("seq"), obj.get("stamp")
        if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
            seq = None
        if isinstance(stamp, bool) or not isinstance(stamp, (int, float)) or not math.isfinite(float(stamp)):
            stamp = None
        return seq, None if stamp is None else float(stamp)

    def _drain_rx_locked(self) -> None:
        for arm in self._arms.values():
            while arm.rx:
                payload = arm.rx.popleft()
                arm.intake.append((*self._parse_command(payload), payload))

    @staticmethod
    def _seen(arm: _Arm, seq: int) -> bool:
        """Whether the intake has received command ``seq`` (taken already, or waiting to be)."""
        return arm.taken_seq == seq or arm.given_up_seq == seq or any(e[0] == seq for e in arm.intake)

    def _take_commands_locked(self, arm: _Arm, n: int, t: float) -> None:
        """Take the first ``n`` commands of the intake, in order, for the step to tick ``t``: each
        is lost to the transport fault or scheduled at its stamp + latency (at the model's current
        time if that is past, at ``t`` + latency at the latest: a stamp ahead of the tick is not
        on this clock)."""
        latency = self.config.servo.latency_s + self.config.added_latency_s
        drop = self.config.drop_fraction
        queue = arm.in_flight
        for _ in range(n):
            seq, stamp, payload = arm.intake.popleft()
            if seq is not None:
                arm.taken_seq = seq
            if drop > 0 and arm.command_rng.random() < drop:
                continue  # lost in transport: the servos never see it
            t_due = arm.t if stamp is None else min(max(stamp + latency, arm.t), t + latency)
            if not queue or queue[-1][0] <= t_due:
                queue.append((t_due, payload))
            else:  # keep the queue in delivery order (equal times: arrival order)
                i = len(queue)
                while i > 0 and queue[i - 1][0] > t_due:
                    i -= 1
                queue.insert(i, (t_due, payload))

    def _lockstep_tick(self, tick: ClockTick) -> None:
        """Run tick ``tick.sim_time_s``: commands, step, states, ack (see the module docstring)."""
        t = tick.sim_time_s
        rate = self.config.rate_hz
        with self._lock:
            arm0 = self._arms[ARM_SIDES[0]]
            if not self._in_lockstep or t <= arm0.t or t > arm0.t + _CLOCK_JUMP_S:
                self._enter_lockstep_locked(t)
            companion = tick.acks.get(COMPANION_PEER)
            announced = {} if companion is None else {
                side: seq for side, seq in companion.arm_command_seq.items() if side in self._arms
            }
            deadline = None
            while True:
                self._drain_rx_locked()
                missing = [side for side, seq in announced.items() if not self._seen(self._arms[side], seq)]
                if not missing:
                    break
                if self._stop:
                    return
                now = time.monotonic()
                if deadline is None:
                    deadline = now + LOCKSTEP_COMMAND_WAIT_S
                    self.lockstep_command_waits += 1
                if now >= deadline:
                    self.lockstep_command_waits_expired += 1
                    for side in missing:  # not waited for again
                        self._arms[side].given_up_seq = announced[side]
                    break
                self._cmd_waiting = True
                self._wake.wait(deadline - now)
                self._cmd_waiting = False
                self.lockstep_command_wait_s += time.monotonic() - now
            for side, arm in self._arms.items():
                if companion is None:
                    n = len(arm.intake)  # no lockstep companion: whatever came
                elif side not in announced:
                    n = 0  # the companion has sent this arm nothing yet
                else:
                    n = 0  # up to the last one at or before the announced seq
                    for i, entry in enumerate(arm.intake):
                        if entry[0] is not None and entry[0] <= announced[side]:
                            n = i + 1
                self._take_commands_locked(arm, n, t)
                self._advance(arm, t)
            k = math.floor(t * rate + _GRID_EPS)
            due = (self._last_state_k is None or k > self._last_state_k) and t > self._no_state_until
            payloads = []
            if due:
                self._last_state_k = k
                drop = self.config.drop_fraction
                for side, arm in self._arms.items():
                    payload = self._encode_state(arm)
                    if drop > 0 and arm.state_rng.random() < drop:
                        continue
                    arm.last_published_seq = arm.state_seq - 1
                    payloads.append((side, payload))
            ack = encode_turn_ack(TurnAck(t, arm_state_seq={
                side: arm.last_published_seq for side, arm in self._arms.items() if arm.last_published_seq is not None
            }))
            self._t_last = t
            self.lockstep_ticks += 1
        for side, payload in payloads:
            self._publishers[side].put(payload)
        with self._lock:
            self._last_ack = (t, ack)
        try:
            self._ack_pub.put(ack)  # after the states: the simulator waits for what it names
        except Exception:  # noqa: BLE001 - the session closing; never stop the loop for it
            with self._lock:
                self.ack_errors += 1

    def stats(self) -> dict[str, Any]:
        """The emulator's own counters (the servos' are in each state's ``status.counters``);
        ``intake_drops``: ``{intake: {reason: count}}`` (see :class:`aerial_interfaces.bus.IntakeDrops`)."""
        with self._lock:
            return {
                "intake_drops": self.drops.snapshot(),
                "clock_errors": self.clock_errors,
                "overruns": self.overruns,
                "reply_errors": self.reply_errors,
                "ack_errors": self.ack_errors,
                "lockstep_ticks": self.lockstep_ticks,
                "lockstep_repeated_ticks": self.lockstep_repeated_ticks,
                "lockstep_rebases": self.lockstep_rebases,
                "lockstep_command_waits": self.lockstep_command_waits,
                "lockstep_command_waits_expired": self.lockstep_command_waits_expired,
                "lockstep_command_wait_s": round(self.lockstep_command_wait_s, 6),
            }

    # ------------------------------------------------------------------ loop
    def run(self) -> None:
        """Publish at ``rate_hz`` on the emulator's clock until :meth:`stop`; in lockstep, at the
        simulator's ticks (see the module docstring)."""
        period = 1.0 / self.config.rate_hz
        with self._lock:
            next_tick = self._now_locked()
            was_sim = self._clock.is_sim
        while True:
            tick = None
            with self._lock:
                while not self._stop:
                    if self._ticks:
                        tick = self._ticks.popleft()
                        break
                    if self._lockstep:
                        # lockstep: nothing happens until the simulator's next tick (a stopped
                        # clock just leaves the loop waiting; stop() and every tick wake it)
                        self._wake.wait(_MAX_WAIT_S)
                        continue
                    if self._in_lockstep:  # a free-running clock again
                        t_end = self._leave_lockstep_locked()
                        was_sim = self._clock.is_sim
                        next_tick = t_end + period  # after the last lockstep state's stamp
                        continue
                    if self.config.lockstep and not self._clock.is_sim:
                        # --lockstep: no state on the wall clock; the first clock sample wakes us
                        self._loop_waiting = True
                        self._loop_was_sim = False
                        self._wake.wait(_MAX_WAIT_S)
                        self._loop_waiting = False
                        continue
                    if self.config.lockstep and any(arm.rx for arm in self._arms.values()):
                        self._flush_intake_locked()  # --lockstep, but the clock came free-running
                    now = self._now_locked()
                    if self._clock.is_sim != was_sim or now < next_tick - 2 * period:
                        was_sim = self._clock.is_sim
                        next_tick = now  # the clock changed source or jumped: restart the schedule
                    if next_tick - now <= 0:
                        break
                    # sleep until the tick is due (one wake-up per state; the clock callback wakes
                    # the loop early only when a sample changes that moment, see _sample_needs_loop)
                    delay = min(max(self._clock.wall_delay_s(next_tick), 0.0) + 1e-5, _MAX_WAIT_S)
                    self._loop_waiting = True
                    self._loop_next_tick = next_tick
                    self._loop_was_sim = was_sim
                    self._loop_wake_wall = time.monotonic() + delay
                    self._wake.wait(delay)
                    self._loop_waiting = False
                if self._stop:
                    return
            if tick is not None:
                self._lockstep_tick(tick)
                continue
            t = self.step_and_publish()
            if t is None:
                continue  # a lockstep tick came in meanwhile
            next_tick += period
            if next_tick <= t - period:
                self.overruns += 1
                next_tick = t + period
            # never two states with one stamp: catching up (next_tick <= t) on a clock that stands
            # still (the sim clock's extrapolation capped, its samples late) waits for it to move
            next_tick = max(next_tick, t + 1e-6)

    def stop(self) -> None:
        with self._lock:
            self._stop = True
            self._wake.notify_all()

    def close(self) -> None:
        """Undeclare everything (the session stays open: its owner closes it)."""
        for sub in self._subscribers:
            sub.undeclare()
        self._queryable.undeclare()
        self._drops_queryable.undeclare()
        for pub in [*self._publishers.values(), self._ack_pub]:
            pub.undeclare()
        self._token.undeclare()


def default_listen(listen: Sequence[str], connect: Sequence[str], config_file: str | None) -> list[str]:
    """With no Zenoh option at all, listen on tcp/127.0.0.1:7447 (where the other processes connect)."""
    from aerial_interfaces.bus import DEFAULT_ARMS_ENDPOINT

    if not listen and not connect and config_file is None:
        return [DEFAULT_ARMS_ENDPOINT]
    return list(listen)

