"""Where the control loop's ticks come from: the simulator's lockstep clock, or a timer.

The loop does everything at its ticks: it reads what has arrived (MAVLink, motion capture, arm
states, all *pumped* on its own thread), decides, sends, and logs, all stamped with the tick's
time (:class:`TickClock`). Two sources of ticks:

* :class:`LockstepTicks`, against ``vehicle-sim --lockstep`` (:mod:`aerial_interfaces.lockstep`): a tick is a
  clock sample ``t``; before the loop takes it, it holds everything the sample announces (the
  simulator's last MAVLink frame, its newest mocap sample, the arm emulator's states of the
  previous tick); when its step is done it acknowledges ``t`` naming its last MAVLink frame and arm
  commands, and the simulator goes on only then. Every tick is taken, at its exact sim time, none
  late, none skipped, whatever the machine's load: the same mission and seed give the same log.
* the timer (:meth:`TickClock.sleep_until`): the sim clock of a free-running simulator (``--no-lockstep``) or
  the wall clock of a real vehicle; late ticks are counted as deadline misses.

A simulator that stops publishing its clock (killed) must still look like a lost link to the
flight logic, so after a silence the tick clock goes on at the announced speed from the last sim
time (``stalled``): :data:`SIM_CLOCK_STALL_S` of wall time free-running, and
:data:`LOCKSTEP_STALL_S` in lockstep. A lockstep simulator that is alive publishes a held sample
every 50 ms even while it waits, so only a dead or hung one is silent that long: a step taken on
the loop's own extrapolated time has no tick behind it and breaks the byte-for-byte guarantee,
which the old 0.5 s did on a machine loaded enough to starve the simulator for half a second.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any

import zenoh

from aerial_interfaces.bus import (
    PROCESS_INTAKE_DROPS,
    Clock,
    IntakeDrops,
    Keys,
    PayloadError,
    declare_intake_drops_queryable,
    decode_json_object,
)
from aerial_interfaces.lockstep import (
    COMPANION_PEER,
    ClockTick,
    TurnAck,
    decode_clock_tick,
    encode_turn_ack,
    liveliness_key,
)

__all__ = ["LOCKSTEP_STALL_S", "LockstepTicks", "SIM_CLOCK_STALL_S", "TickClock"]

#: No clock sample for this long [wall s]: a free-running simulator is gone.
SIM_CLOCK_STALL_S = 0.5
#: No lockstep clock sample (not even a held one) for this long [wall s]: the simulator is gone
#: (its peer timeout, the backstop on the other side, is 10 s too).
LOCKSTEP_STALL_S = 10.0


class TickClock:
    """The loop's time: the time of the current tick, the same for everything done in it.

    ``bus_clock``: the :class:`aerial_interfaces.bus.Clock` fed by ``{ns}/clock`` (sim time, or the wall clock
    on a real vehicle)."""

    def __init__(self, bus_clock: Clock) -> None:
        self.bus = bus_clock
        self._t = 0.0
        self.stalled = False

    def now(self) -> float:
        return self._t

    def set(self, t: float) -> None:
        """Move to tick time ``t`` (never backwards)."""
        if t > self._t:
            self._t = t

    def rebase(self, t: float) -> None:
        """Jump to ``t`` even backwards: the clock changed source (a simulator's clock appeared
        after the loop started on the wall clock)."""
        self._t = t

    @property
    def is_sim(self) -> bool:
        return self.bus.is_sim

    @property
    def speed(self) -> float:
        return self.bus.speed

    @property
    def lockstep(self) -> bool:
        return self.bus.lockstep

    def sample_wall_age_s(self) -> float:
        return self.bus.sample_wall_age_s()

    def wait_bus(self, t: float) -> float:
        """Timer ticks: sleep until the bus clock reaches ``t`` and return its time then. A sim
        clock without samples for :data:`SIM_CLOCK_STALL_S` (a stopped simulator) no longer moves:
        time then goes on from the last tick at the announced speed (``stalled``), so that the
        flight logic sees a lost link instead of freezing."""
        bus = self.bus
        while True:
            now = bus.now()
            if now >= t:
                self.stalled = False
                return now
            speed = max(bus.speed, 1e-6)
            if bus.is_sim and bus.sample_wall_age_s() > SIM_CLOCK_STALL_S:
                self.stalled = True
                time.sleep(max(0.0, t - self._t) / speed)
                return t
            time.sleep(min((t - now) / speed, 0.005))


class LockstepTicks:
    """The lockstep clock of ``vehicle-sim --lockstep`` on ``{ns}/clock`` (see the module
    docstring). Also feeds ``bus_clock`` with every sample.

    A clock sample that is malformed (the lockstep fields included: it is judged whole before
    ``bus_clock`` sees it) is dropped, counted in ``malformed`` and in ``drops`` (intake
    ``clock``; the process's :data:`aerial_interfaces.bus.PROCESS_INTAKE_DROPS` by default). The
    companion's intake counters, ``drops`` (which its mocap and arm clients count in too), are
    answered on ``{ns}/stats/{peer}/intake_drops``."""

    def __init__(self, session: zenoh.Session, keys: Keys, bus_clock: Clock, *, peer: str = COMPANION_PEER,
                 drops: IntakeDrops | None = None) -> None:
        self.keys = keys
        self.drops = PROCESS_INTAKE_DROPS if drops is None else drops
        self.bus = bus_clock
        self.peer = peer
        self._cv = threading.Condition()
        self._ticks: deque[ClockTick] = deque()
        self._last_sample_wall = -math.inf
        self.malformed = 0
        self.last_taken: float | None = None
        self._last_ack: tuple[float, bytes] | None = None
        self._token: Any = None
        self._session = session
        # BLOCK, not Zenoh's default DROP: a dropped ack would hold the simulator until its peer
        # timeout; and a held tick we have acked is acked again (see _on_clock)
        self._ack_pub = session.declare_publisher(keys.clock_ack(peer), express=True,
                                                  congestion_control=zenoh.CongestionControl.BLOCK)
        # last: its callback may run at once, on Zenoh's thread, and reads everything above
        # (declared first, a sample in between raised AttributeError: _last_ack)
        self._sub = session.declare_subscriber(keys.clock, self._on_clock)
        self._drops_queryable = declare_intake_drops_queryable(session, keys, peer, self.drops)

    def announce(self) -> None:
        """Declare this peer's liveliness token: the simulator waits for it from now on."""
        if self._token is None:
            self._token = self._session.liveliness().declare_token(liveliness_key(self.keys.namespace, self.peer))

    def _on_clock(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        try:
            tick = decode_clock_tick(decode_json_object(payload, self.keys.clock), self.keys.clock)
            self.bus.on_clock_sample(payload, self.keys.clock)
        except PayloadError as exc:
            self.drops.drop("clock", exc)
            with self._cv:
                self.malformed += 1
            return
        with self._cv:
            self._last_sample_wall = time.monotonic()
            last_ack = self._last_ack
            if tick is not None:
                if tick.held and last_ack is not None and abs(last_ack[0] - tick.sim_time_s) < 1e-9:
                    self._put(last_ack[1])  # the simulator still holds the tick we acked: again
                else:
                    self._ticks.append(tick)
            self._cv.notify_all()

    @property
    def lockstep(self) -> bool:
        return self.bus.lockstep

    def join(self, dt: float, *, stall_s: float = LOCKSTEP_STALL_S) -> None:
        """Become a lockstep peer of the simulator and leave exactly one tick to take: the one it
        holds for this loop. At sim time 0, held for its expected peers, that is tick 0. A loop
        that joins a running simulation (a companion restarted mid-flight) declares its
        liveliness token and acknowledges the tick before the newest, which makes the simulator
        wait for it at the tick it has reached; once a held sample shows it waiting, every tick
        before it is dropped. The loop's first step then sees what the simulator produced up to
        that tick and nothing after it (without this, the simulator ran on at full speed while
        the token propagated, and the loop began 1.3 s of sim time behind its own telemetry).
        Returns at once when no clock sample comes for ``stall_s`` (the loop then finds the
        simulator stopped)."""
        self.announce()
        newest = self._newest(stall_s)
        # tick 0: the simulator holds it until its expected peers have acked it (its first
        # sample is not marked held yet; waiting for a later one here deadlocked the start)
        if newest is None or newest.sim_time_s < 1e-9:
            return
        self.ack(newest.sim_time_s - dt, mavlink=None, arm_command_seq={})
        self._newest(stall_s, held=True)

    def _newest(self, stall_s: float, *, held: bool = False) -> ClockTick | None:
        """Wait for a tick (``held``: until the newest is a held sample); drop all but the newest,
        which stays to be taken. None when no sample came for ``stall_s``."""
        with self._cv:
            while True:
                if self._ticks and (self._ticks[-1].held or not held):
                    while len(self._ticks) > 1:
                        self._ticks.popleft()
                    return self._ticks[-1]
                silent = time.monotonic() - self._last_sample_wall
                if silent >= stall_s:
                    return None
                self._cv.wait(stall_s - silent)

    def next_tick(self, after_s: float | None, *, stall_s: float = LOCKSTEP_STALL_S) -> ClockTick | None:
        """The first tick later than ``after_s`` (None: any), waiting for it; None when no clock
        sample at all came for ``stall_s`` of wall time (the simulator stopped)."""
        with self._cv:
            while True:
                while self._ticks:
                    tick = self._ticks.popleft()
                    if after_s is None or tick.sim_time_s > after_s + 1e-9:
                        self.last_taken = tick.sim_time_s
                        return tick
                silent = time.monotonic() - self._last_sample_wall
                if silent >= stall_s:
                    return None
                self._cv.wait(stall_s - silent)

    def ack(self, t: float, *, mavlink: tuple[int, int, int] | None, arm_command_seq: dict[str, int]) -> None:
        """Tick ``t`` done: what was sent in it (the simulator waits for it)."""
        payload = encode_turn_ack(TurnAck(t, mavlink, dict(arm_command_seq)))
        with self._cv:
            self._last_ack = (t, payload)
        self._put(payload)

    def _put(self, payload: bytes) -> None:
        try:
            self._ack_pub.put(payload)
        except Exception:  # noqa: BLE001 - a session closing; the simulator's peer timeout copes
            pass

    def close(self) -> None:
        for obj in (self._token, self._sub, self._drops_queryable, self._ack_pub):
            if obj is not None:
                try:
                    obj.undeclare()
                except Exception:  # noqa: BLE001
                    pass
        self._token = None
