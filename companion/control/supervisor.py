"""Failsafe supervision of the control loop (issue 5, "The control loop").

Every control step the loop reports the health of its inputs; the supervisor decides whether the
companion is still in control or has to fail safe, and logs each transition once. The policy,
in the spirit of the paper's UAL and of PX4's own failsafes:

* vehicle link lost (no heartbeat for the link timeout), mocap lost (no sample for the mocap
  timeout), arm states stale (no state for 200 ms) or diverging, a safety task past its safety
  threshold: the arms freeze at their measured position and the vehicle holds its position
  (AUTO.LOITER, or the last setpoint while the link is down: PX4 itself falls back to hold when
  offboard setpoints stop);
* if every condition clears within ``recover_timeout_s`` (default 2 s) the hold ends and the
  mission goes on (the loop asks for OFFBOARD again: PX4 never re-enters it by itself); the run
  still counts the failsafe, so `companion sim` exits non-zero;
* if a condition has not cleared after ``recover_timeout_s`` the vehicle lands, and that is final;
* arm states diverging latch (``LATCHING``): freezing the arms at their measured position makes
  the commanded and measured joints agree, which hides a stuck servo instead of clearing it (the
  fault came back 0.2 s after every resume, a hold/resume cycle that never landed), so once
  raised it stays raised and the vehicle lands after ``recover_timeout_s``;
* a condition counts once it is seen on ``confirm_steps`` consecutive control steps (default 2,
  i.e. 10 ms more at 100 Hz): a single late step of the companion itself (a scheduling stall, when
  the Zenoh and MAVLink callbacks have not run yet) does not ground the vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum


class Failsafe(StrEnum):
    """Reasons for failing safe (the names appear in logs and events)."""

    LINK_LOST = "link_lost"
    MOCAP_LOST = "mocap_lost"
    ARMS_STALE = "arms_stale"
    ARMS_DIVERGING = "arms_diverging"
    SAFETY_VIOLATION = "safety_violation"
    ESTIMATE_INVALID = "estimate_invalid"


#: Failsafes that do not clear by themselves once raised (see the module docstring).
LATCHING = frozenset({Failsafe.ARMS_DIVERGING})


class SupervisorAction(StrEnum):
    CONTINUE = "continue"
    HOLD = "hold"
    LAND = "land"


@dataclass
class Health:
    """What the loop knows about its inputs at one step."""

    link_ok: bool = True
    mocap_ok: bool = True
    arms_fresh: bool = True
    arms_tracking: bool = True
    safety_ok: bool = True
    estimate_ok: bool = True

    def failures(self) -> list[Failsafe]:
        out = []
        if not self.link_ok:
            out.append(Failsafe.LINK_LOST)
        if not self.mocap_ok:
            out.append(Failsafe.MOCAP_LOST)
        if not self.arms_fresh:
            out.append(Failsafe.ARMS_STALE)
        if not self.arms_tracking:
            out.append(Failsafe.ARMS_DIVERGING)
        if not self.safety_ok:
            out.append(Failsafe.SAFETY_VIOLATION)
        if not self.estimate_ok:
            out.append(Failsafe.ESTIMATE_INVALID)
        return out


@dataclass
class Supervisor:
    """Latches failsafes and escalates hold -> land.

    Args:
        recover_timeout_s: how long a hold may last before the vehicle is landed [s].
    """

    recover_timeout_s: float = 2.0
    confirm_steps: int = 2
    active: list[Failsafe] = field(default_factory=list)
    triggered: list[tuple[float, Failsafe]] = field(default_factory=list)
    _since_s: float | None = None
    _landing: bool = False
    _seen: dict[Failsafe, int] = field(default_factory=dict)

    @property
    def in_failsafe(self) -> bool:
        return self._since_s is not None

    def update(self, now_s: float, health: Health) -> tuple[SupervisorAction, list[Failsafe]]:
        """Returns the action and the failsafes newly raised at this step (to be logged)."""
        raw = health.failures()
        self._seen = {f: self._seen.get(f, 0) + 1 for f in raw}
        failures = [f for f in raw if self._seen[f] >= self.confirm_steps or f in self.active]
        failures += [f for f in self.active if f in LATCHING and f not in failures]
        new = [f for f in failures if f not in self.active]
        for f in new:
            self.triggered.append((now_s, f))
        self.active = failures
        if self._landing:
            return SupervisorAction.LAND, new
        if failures:
            if self._since_s is None:
                self._since_s = now_s
            if now_s - self._since_s >= self.recover_timeout_s - 1e-9:  # ticks are floats
                self._landing = True
                return SupervisorAction.LAND, new
            return SupervisorAction.HOLD, new
        self._since_s = None  # recovered in time
        return SupervisorAction.CONTINUE, new
