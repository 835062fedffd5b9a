"""The companion's side of the arm bus: joint references out, joint states in, health checks.

:class:`ArmClient` publishes :class:`aerial_interfaces.arm_protocol.ArmCommand` on ``{ns}/arms/{side}/command``
(an increasing ``seq`` per side, ``stamp`` on the clock), subscribes to
``{ns}/arms/{side}/state``, and tells for each arm:

* **stale**: no valid state for ``stale_timeout_s`` (default 200 ms, issue 5's failsafe);
* **diverging**: a joint measured farther than ``divergence_threshold_rad`` from its commanded
  position (clamped at the URDF stops, as the servos do) for longer than ``divergence_time_s``
  without closing in by ``progress_rad`` meanwhile, while commands are being sent (a stuck or
  overloaded servo; a servo still travelling towards a far step is not diverging);
* the latest joint positions [rad] and velocities [rad/s], read thread-safely;
* how many state payloads were malformed (dropped; the message of the last one is kept), and
  per :class:`aerial_interfaces.bus.DropReason` in the process's intake counters (``drops``:
  intakes ``arm_state``, ``arm_info``, and ``clock`` when the client feeds its own clock).

Times are on the given :class:`aerial_interfaces.bus.Clock` (sim time when the simulator publishes one), so
the 200 ms mean 200 ms of sim time at any ``--speed``.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import zenoh

from aerial_interfaces.arm_protocol import (
    N_JOINTS,
    WATCHDOG_TIMEOUT_S,
    ArmCommand,
    ArmInfo,
    ArmState,
    as_joint_vector,
    decode_info,
    decode_state,
    joint_limits,
)
from aerial_interfaces.bus import (
    ARM_SIDES,
    DEFAULT_NAMESPACE,
    PROCESS_INTAKE_DROPS,
    Clock,
    IntakeDrops,
    Keys,
    PayloadError,
    encode_json_fast,
)

__all__ = ["ArmClient", "ArmHealth"]

_REORDER_WINDOW = 100


@dataclass(frozen=True)
class ArmHealth:
    """Health of one arm at ``now_s`` (clock time [s])."""

    side: str
    now_s: float
    stale: bool
    """No valid state for ``stale_timeout_s`` (or none ever)."""
    state_age_s: float | None
    """Time since the last valid state was received [s], None if none ever."""
    diverging: bool
    diverging_joints: tuple[int, ...]
    """Indices (bus order) of the joints far from their command for too long."""
    max_error_rad: float
    """Largest |measured - commanded| in the last state [rad] (0 when nothing was commanded)."""
    malformed_states: int
    servo_watchdog: bool
    """The servos report they are holding for lack of commands (``status.watchdog``)."""

    @property
    def ok(self) -> bool:
        return not (self.stale or self.diverging)


class _Side:
    def __init__(self, side: str) -> None:
        self.side = side
        self.seq = 0
        self.state: ArmState | None = None
        self.rx_time_s: float | None = None
        self.command: np.ndarray | None = None
        self.command_time_s: float | None = None
        self.exceed_since: list[float | None] = [None] * N_JOINTS
        self.best_error = [0.0] * N_JOINTS
        self.max_error_rad = 0.0
        self.malformed = 0
        self.last_error: str | None = None
        lim = joint_limits(side)
        self.lower = np.array([x.lower_rad for x in lim])
        self.upper = np.array([x.upper_rad for x in lim])


class ArmClient:
    """Publish joint references and watch the joint states of both arms over one Zenoh session.

    ``clock``: the companion's clock; if None, the client makes one and subscribes it to
    ``{ns}/clock`` itself. ``drops``: where dropped payloads are counted (the process's
    :data:`aerial_interfaces.bus.PROCESS_INTAKE_DROPS` by default). All public methods are
    thread-safe.
    """

    def __init__(
        self,
        session: zenoh.Session,
        namespace: str = DEFAULT_NAMESPACE,
        *,
        clock: Clock | None = None,
        stale_timeout_s: float = WATCHDOG_TIMEOUT_S,
        divergence_threshold_rad: float = 0.15,
        divergence_time_s: float = 0.2,
        progress_rad: float = 0.02,
        pumped: bool = False,
        drops: IntakeDrops | None = None,
    ) -> None:
        self.drops = PROCESS_INTAKE_DROPS if drops is None else drops
        for name, value in (
            ("stale_timeout_s", stale_timeout_s),
            ("divergence_threshold_rad", divergence_threshold_rad),
            ("divergence_time_s", divergence_time_s),
            ("progress_rad", progress_rad),
        ):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"ArmClient {name} must be a positive number, got {value!r}")
        self.keys = Keys(namespace)
        self.stale_timeout_s = float(stale_timeout_s)
        self.divergence_threshold_rad = float(divergence_threshold_rad)
        self.divergence_time_s = float(divergence_time_s)
        self.progress_rad = float(progress_rad)
        self._session = session
        self._lock = threading.Lock()
        self._sides = {side: _Side(side) for side in ARM_SIDES}
        self._declared: list = []
        if clock is None:
            clock = Clock()
            self._declared.append(session.declare_subscriber(self.keys.clock, self._on_clock))
        self.clock = clock
        self._publishers = {
            # BLOCK, not Zenoh's default DROP: in lockstep the emulator waits for every command
            side: session.declare_publisher(self.keys.arm_command(side), express=True,
                                            congestion_control=zenoh.CongestionControl.BLOCK)
            for side in ARM_SIDES
        }
        #: pumped: states wait in a queue until the control loop's :meth:`pump` takes them on its
        #: own thread, at its tick (what the loop sees then never depends on thread timing)
        self.pumped = bool(pumped)
        self._queue: deque[tuple[str, ArmState | PayloadError]] = deque()
        self._arrived = threading.Condition(self._lock)
        self.pump_waits_expired = 0
        # one subscriber for both arms' states ({ns}/arms/*/state): zenoh-python runs each
        # subscriber's callbacks on a thread of its own, and the emulator publishes both arms back
        # to back, so one thread wakes per pair instead of two (fewer GIL hand-overs per step)
        self._declared.append(session.declare_subscriber(self.keys.arm_state("*"), self._states_callback()))

    # ------------------------------------------------------------------ commands
    def send(
        self,
        side: str,
        position_rad: Sequence[float],
        velocity_rad_s: Sequence[float] | None = None,
    ) -> ArmCommand:
        """Publish a joint reference for one arm; returns the command sent.

        Raises ValueError (naming the field) for a wrong side, length or a non-finite value: no
        NaN ever leaves the companion.
        """
        s = self._side(side)
        position = as_joint_vector(position_rad, "position_rad")
        velocity = as_joint_vector(velocity_rad_s, "velocity_rad_s") if velocity_rad_s is not None else None
        with self._lock:
            now = self.clock.now()
            cmd = ArmCommand(s.seq, now, position, velocity)
            s.seq += 1
            new = np.clip(np.array(position), s.lower, s.upper)
            if s.command is not None:
                # a reference that jumped: the divergence timers restart for the joints it moved
                for i in np.flatnonzero(np.abs(new - s.command) > self.divergence_threshold_rad):
                    s.exceed_since[i] = None
            s.command = new
            s.command_time_s = now
        # outside the lock: a put that waits on the network never stalls the state callbacks
        self._publishers[side].put(encode_json_fast(cmd.to_json()))
        return cmd

    def hold(self, side: str) -> ArmCommand | None:
        """Freeze an arm where it is: command its last measured position, zero speed (a failsafe).

        Returns the command sent, or None when no state was ever received (nothing to hold to;
        the servos' own watchdog holds them 200 ms after the last command anyway).
        """
        state = self.latest_state(side)
        if state is None:
            return None
        return self.send(side, state.position_rad, (0.0,) * N_JOINTS)

    # ------------------------------------------------------------------ states
    def _on_clock(self, sample: zenoh.Sample) -> None:
        try:
            with self._lock:
                self.clock.on_clock_sample(sample.payload.to_bytes(), self.keys.clock)
        except PayloadError as exc:
            self.drops.drop("clock", exc)

    def _states_callback(self):
        by_key = {self.keys.arm_state(side): self._state_callback(side) for side in ARM_SIDES}

        def on_any_state(sample: zenoh.Sample) -> None:
            handler = by_key.get(str(sample.key_expr))
            if handler is not None:  # {ns}/arms/SIDE/state for a side that does not exist: ignored
                handler(sample)

        return on_any_state

    def _state_callback(self, side: str):
        key = self.keys.arm_state(side)

        def on_state(sample: zenoh.Sample) -> None:
            try:
                state = decode_state(sample.payload.to_bytes(), key)
            except PayloadError as exc:
                self.drops.drop("arm_state", exc)
                if self.pumped:
                    with self._arrived:
                        self._queue.append((side, exc))
                        self._arrived.notify_all()
                    return
                with self._lock:
                    s = self._sides[side]
                    s.malformed += 1
                    s.last_error = str(exc)
                return
            if self.pumped:
                with self._arrived:
                    self._queue.append((side, state))
                    self._arrived.notify_all()
                return
            with self._lock:
                self._on_state_locked(self._sides[side], state)

        return on_state

    def pump(self, until: dict[str, int] | None = None, *, timeout_s: float = 1.0) -> int:
        """Pumped mode: take the queued states, in arrival order, on the caller's thread. With
        ``until`` (side -> the arm emulator's last state ``seq`` of the previous lockstep tick)
        take states only up to those seqs (later ones wait for the next tick: the emulator runs
        its tick in parallel with the loop) and wait until they have come (bounded by
        ``timeout_s`` of wall time against a peer that died: ``pump_waits_expired``)."""
        n = 0
        deadline = None
        with self._arrived:
            while True:
                kept: deque[tuple[str, ArmState | PayloadError]] = deque()
                while self._queue:
                    side, item = self._queue.popleft()
                    s = self._sides[side]
                    if isinstance(item, PayloadError):
                        s.malformed += 1
                        s.last_error = str(item)
                        continue
                    if until is not None and side in until and item.seq > until[side]:
                        kept.append((side, item))
                        continue
                    self._on_state_locked(s, item)
                    n += 1
                self._queue = kept
                if until is None or all(
                        self._sides[side].state is not None and self._sides[side].state.seq >= seq
                        for side, seq in until.items() if side in self._sides):
                    return n
                if deadline is None:
                    deadline = time.monotonic() + timeout_s
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    self.pump_waits_expired += 1
                    return n
                self._arrived.wait(remaining)

    def last_command_seq(self) -> dict[str, int]:
        """Side -> ``seq`` of the last command sent (sides never commanded are absent)."""
        with self._lock:
            return {side: s.seq - 1 for side, s in self._sides.items() if s.seq > 0}

    def _on_state_locked(self, s: _Side, state: ArmState) -> None:
        now = self.clock.now()
        if (s.state is not None and 0 <= s.state.seq - state.seq < _REORDER_WINDOW
                and state.stamp_s <= s.state.stamp_s):
            # duplicated or reordered (a much lower seq, or a lower seq with a newer stamp: the
            # emulator restarted and its states are taken at once, issue 7)
            return
        s.state = state
        s.rx_time_s = now
        if s.command is None:
            s.max_error_rad = 0.0
            return
        err = np.abs(np.array(state.position_rad) - s.command)
        s.max_error_rad = float(err.max())
        for i in range(N_JOINTS):
            if err[i] <= self.divergence_threshold_rad:
                s.exceed_since[i] = None
            elif s.exceed_since[i] is None or err[i] < s.best_error[i] - self.progress_rad:
                # far from the command: (re)start the timer, unless the joint is closing in
                s.exceed_since[i] = now
                s.best_error[i] = float(err[i])

    # ------------------------------------------------------------------ queries
    def _side(self, side: str) -> _Side:
        if side not in self._sides:
            raise ValueError(f"arm side {side!r} is not valid: use one of {', '.join(ARM_SIDES)}")
        return self._sides[side]

    def latest_state(self, side: str) -> ArmState | None:
        """The last valid state of one arm, or None."""
        s = self._side(side)
        with self._lock:
            return s.state

    def joint_positions(self, side: str) -> np.ndarray | None:
        """Latest measured joint positions [rad] (bus order), or None before the first state."""
        state = self.latest_state(side)
        return None if state is None else np.array(state.position_rad)

    def joint_velocities(self, side: str) -> np.ndarray | None:
        """Latest measured joint velocities [rad/s] (bus order), or None before the first state."""
        state = self.latest_state(side)
        return None if state is None else np.array(state.velocity_rad_s)

    def malformed_count(self, side: str) -> int:
        s = self._side(side)
        with self._lock:
            return s.malformed

    def last_error(self, side: str) -> str | None:
        s = self._side(side)
        with self._lock:
            return s.last_error

    def health(self, side: str) -> ArmHealth:
        """Stale / diverging verdict for one arm, now."""
        s = self._side(side)
        with self._lock:
            now = self.clock.now()
            age = None if s.rx_time_s is None else now - s.rx_time_s
            stale = age is None or age > self.stale_timeout_s
            commanding = s.command_time_s is not None and now - s.command_time_s <= WATCHDOG_TIMEOUT_S
            joints = tuple(
                i
                for i, since in enumerate(s.exceed_since)
                if commanding and not stale and since is not None and now - since >= self.divergence_time_s
            )
            return ArmHealth(
                side=side,
                now_s=now,
                stale=stale,
                state_age_s=age,
                diverging=bool(joints),
                diverging_joints=joints,
                max_error_rad=s.max_error_rad,
                malformed_states=s.malformed,
                servo_watchdog=bool(s.state is not None and s.state.status.watchdog),
            )

    def request_info(self, timeout_s: float = 2.0) -> ArmInfo:
        """Ask the ``{ns}/arms/info`` queryable, retrying for ``timeout_s`` [s] (the session may
        still be connecting); raises TimeoutError when nobody answers."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            for reply in self._session.get(self.keys.arms_info, timeout=max(0.05, min(remaining, 1.0))):
                if reply.ok is not None:
                    try:
                        return decode_info(reply.ok.payload.to_bytes(), self.keys.arms_info)
                    except PayloadError as exc:
                        self.drops.drop("arm_info", exc)
                        raise
            if time.monotonic() >= deadline:
                break
            time.sleep(0.05)
        raise TimeoutError(f"no answer on {self.keys.arms_info} within {timeout_s} s (is arms-emulator running?)")

    def close(self) -> None:
        for d in self._declared:
            d.undeclare()
        for p in self._publishers.values():
            p.undeclare()
        self._declared = []
