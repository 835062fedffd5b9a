"""Simulation time: pacing the physics against the wall clock, and the ``{ns}/clock`` payload.

The simulation is the clock of the whole system. :class:`Pacer` keeps sim time at ``speed`` times
the wall time elapsed since start (``speed`` None: as fast as possible, for benchmarks and
batch runs) and measures how late each physics chunk starts. :class:`ClockPublisher` decides when
a clock sample is due (every 10 ms of sim time by default) and builds its payload, the one
``aerial_interfaces.bus.Clock`` reads: ``{"sim_time_s", "speed", "seq"}``. In lockstep the simulator publishes
ticks at exactly ``k * period`` (:func:`tick_time`) with the payload of
``aerial_interfaces.lockstep.encode_clock_sample`` instead (``vehicle_sim.server``).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

#: Re-anchor the schedule when sim time lags the wall clock by more than this [s of wall time]:
#: after a stall (debugger, overloaded machine) the simulation resumes at the requested speed
#: instead of racing to catch up.
MAX_LAG_S = 0.25


class Pacer:
    """Maps sim time to wall-clock deadlines.

    Args:
        speed: real-time factor K (> 0), or None for as fast as possible.
        wall_clock: monotonic clock [s].
        lateness_window: how many lateness samples :attr:`lateness_s` keeps.
    """

    def __init__(
        self,
        speed: float | None,
        *,
        wall_clock: Callable[[], float] = time.monotonic,
        lateness_window: int = 200_000,
    ) -> None:
        if speed is not None and not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive finite number or None, got {speed!r}")
        self.speed = speed
        self._wall = wall_clock
        self._wall0 = 0.0
        self._sim0 = 0.0
        self.started = False
        #: Lateness [s of wall time] of each paced chunk: wall time at which the chunk actually
        #: started minus the wall time it was due (>= 0 when late).
        self.lateness_s: deque[float] = deque(maxlen=lateness_window)
        #: How often the schedule was re-anchored after falling more than MAX_LAG_S behind.
        self.reanchors = 0

    def start(self, sim_time_s: float) -> None:
        """Anchor sim time ``sim_time_s`` to the wall clock now."""
        self._wall0 = self._wall()
        self._sim0 = sim_time_s
        self.started = True

    def deadline(self, sim_time_s: float) -> float:
        """Wall time [s] at which sim time ``sim_time_s`` is due (-inf if unpaced)."""
        if self.speed is None:
            return -math.inf
        return self._wall0 + (sim_time_s - self._sim0) / self.speed

    def wait_time(self, sim_time_s: float) -> float:
        """Wall seconds until ``sim_time_s`` is due (<= 0: due now or late)."""
        if self.speed is None:
            return 0.0
        return self.deadline(sim_time_s) - self._wall()

    def record_start(self, sim_time_s: float) -> None:
        """Record the lateness of the chunk starting at ``sim_time_s``; re-anchor after stalls."""
        if self.speed is None:
            return
        late = self._wall() - self.deadline(sim_time_s)
        self.lateness_s.append(max(0.0, late))
        if late > MAX_LAG_S:
            self.reanchors += 1
            self.start(sim_time_s)


class ClockPublisher:
    """Produces ``{ns}/clock`` samples every ``period_s`` of sim time.

    Args:
        speed: the real-time factor announced in the payload (None: unpaced, announced as 0
            would break consumers, so the measured speed is not known; we announce 1.0).
        period_s: sim-time period between samples [s] (default 10 ms).
    """

    def __init__(self, speed: float | None, period_s: float = 0.01) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"clock period must be positive, got {period_s!r}")
        self.speed = float(speed) if speed is not None else 1.0
        self.period_s = period_s
        self.seq = 0
        self._next_s = 0.0

    def due(self, sim_time_s: float) -> bool:
        return sim_time_s + 1e-9 >= self._next_s

    def sample(self, sim_time_s: float) -> dict[str, Any]:
        """The payload for ``sim_time_s``; schedules the next one."""
        payload = {"sim_time_s": round(sim_time_s, 9), "speed": self.speed, "seq": self.seq}
        self.seq += 1
        self._next_s += self.period_s
        if self._next_s <= sim_time_s:
            self._next_s = sim_time_s + self.period_s
        return payload


def tick_time(k: int, period_s: float) -> float:
    """Lockstep: the sim time [s] of tick ``k``, exactly ``k * period_s`` to 1e-9 s (never
    accumulated, so tick 100 is 1.0 and not 0.9999999999999999)."""
    return round(k * period_s, 9)
