"""The flight logic's decisions as plain objects, driven by injected time and inputs.

The control loop (:mod:`companion.control.aerial`) asks :class:`FlightPolicy` at every tick what
to do with what it sees: the health of its inputs (:class:`~companion.control.supervisor.Health`),
the vehicle's mode, whether the link is up and how long its own setpoint stream last paused. The
policy answers with a :class:`Decision`; it starts no thread, sends nothing and never sleeps, so
each path is unit-tested in milliseconds with a fake clock (``tests/test_flight_policy.py``), the
way PX4 tests its commander's failsafe state machine.

The policy, in the spirit of the paper's UAL and of PX4's own failsafes:

* **OFFBOARD ownership.** Once the companion has entered OFFBOARD it flies the vehicle. A mode it
  did not ask for (a pilot's POSCTL, a ground station's Hold, PX4's failsafe AUTO.LAND or RTL) is
  a *takeover*: the companion stands down (arms frozen, no landing, no OFFBOARD over it, as PX4
  itself never re-enters OFFBOARD). The one exception is PX4's offboard-loss Hold right after a
  pause of the companion's own setpoint stream longer than :data:`OFFBOARD_PAUSE_S`: that is the
  companion's own failsafe (``offboard_lost``) and OFFBOARD is requested again.
* **Failsafes** (:class:`~companion.control.supervisor.Supervisor`): link lost, mocap lost, arm
  states stale or diverging, a safety threshold passed, a non-finite estimate: hold (arms frozen,
  AUTO.LOITER); resume if everything clears within ``recover_timeout_s`` (2 s), else land.
* **Resume.** After a hold the vehicle goes back to the phase: the take-off is requested again,
  or OFFBOARD from the current pose (PX4's own offboard-loss Hold during a link loss is taken back
  too); a vehicle found in another mode when the hold ends has been taken over.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from companion.control.supervisor import Failsafe, Health, Supervisor, SupervisorAction

__all__ = [
    "OFFBOARD_PAUSE_S",
    "OWN_HOLD_WINDOW_S",
    "Action",
    "Decision",
    "FlightPolicy",
    "Resume",
    "left_offboard_by_our_pause",
]

#: A pause in the setpoint stream this long [s of the loop's time] explains PX4's offboard-loss
#: Hold (COM_OF_LOSS_T, 1 s by default): the companion takes OFFBOARD back instead of standing down.
OFFBOARD_PAUSE_S = 0.5

#: For this long after the companion asked for AUTO.LOITER [s of the loop's time], a vehicle
#: found in AUTO.LOITER is our own hold taking effect (a request sent before the fault cleared and
#: answered after it: the hold request's confirmation timeout, 2 s, plus a heartbeat period), not
#: a takeover.
OWN_HOLD_WINDOW_S = 3.0


def left_offboard_by_our_pause(mode: str, stream_pause_s: float) -> bool:
    """Whether the vehicle leaving OFFBOARD for ``mode`` is PX4's offboard-loss Hold caused by a
    pause of our own setpoint stream (``stream_pause_s``, the longest in the last 3 s)."""
    return mode == "AUTO.LOITER" and stream_pause_s >= OFFBOARD_PAUSE_S


class Action(StrEnum):
    """What the loop does at this tick."""

    CONTINUE = "continue"  #: command the mission
    HOLD = "hold"  #: a failsafe holds: freeze the arms, keep the vehicle holding
    RESUME = "resume"  #: the hold ends in time: give the vehicle back to the phase (see ``resume``)
    LAND = "land"  #: a failsafe lasted past the recover timeout: land, final
    STAND_DOWN = "stand_down"  #: someone else took the vehicle: stop commanding it
    RETAKE_OFFBOARD = "retake_offboard"  #: PX4's offboard-loss Hold after our own pause: OFFBOARD again
    RETAKE_OWN_HOLD = "retake_own_hold"  #: a hold of ours seen after the failsafe cleared (our late AUTO.LOITER, PX4's offboard-loss Hold of a link loss): OFFBOARD again


class Resume(StrEnum):
    """How a hold ends."""

    TAKEOFF_AGAIN = "takeoff_again"
    OFFBOARD_AGAIN = "offboard_again"
    NOTHING = "nothing"  #: the vehicle never left the phase's mode


@dataclass(frozen=True)
class Decision:
    action: Action
    new_failsafes: tuple[Failsafe, ...] = ()
    resume: Resume | None = None
    mode: str | None = None
    """The vehicle's mode that made this decision (a takeover's, PX4's hold)."""


@dataclass
class FlightPolicy:
    """OFFBOARD ownership + failsafe policy (see the module docstring).

    The loop tells it what it did (:meth:`entered_offboard`, :meth:`left_offboard`,
    :meth:`vehicle_holding`) and calls :meth:`step` once per tick.
    """

    recover_timeout_s: float = 2.0
    confirm_steps: int = 2
    in_offboard: bool = False
    """The companion flies the vehicle in OFFBOARD (it left no other mode asked)."""
    in_hold: bool = False
    """A failsafe hold is on."""
    holding_requested: bool = False
    """Our own AUTO.LOITER was confirmed during this hold."""
    hold_asked_s: float = float("-inf")
    """When the companion last asked for AUTO.LOITER (loop time)."""
    link_resumed_s: float = float("-inf")
    """When a hold that included a link loss last ended (loop time): PX4's own offboard-loss Hold
    of that loss may show only in the heartbeats that follow."""
    _hold_had_link_loss: bool = False
    supervisor: Supervisor = field(init=False)

    def __post_init__(self) -> None:
        self.supervisor = Supervisor(recover_timeout_s=self.recover_timeout_s, confirm_steps=self.confirm_steps)

    # ---------------------------------------------------------------- what the loop did
    def entered_offboard(self) -> None:
        self.in_offboard = True

    def left_offboard(self) -> None:
        """Our own mode change (hold, land): not a takeover."""
        self.in_offboard = False

    def vehicle_holding(self) -> None:
        """Our AUTO.LOITER request was confirmed."""
        self.holding_requested = True

    def asked_hold(self, now_s: float) -> None:
        """We sent an AUTO.LOITER request (it may take effect after the hold ends)."""
        self.hold_asked_s = now_s
        self.in_offboard = False

    @property
    def active(self) -> list[Failsafe]:
        return list(self.supervisor.active)

    # ---------------------------------------------------------------- the decision
    def judge_mode(self, mode: str | None, *, link_ok: bool, stream_pause_s: float,
                   now_s: float | None = None) -> Action | None:
        """While the companion flies in OFFBOARD (and no hold is on): a takeover, PX4's
        offboard-loss Hold after our own pause, our own late hold, or nothing (None)."""
        if not self.in_offboard or self.in_hold or not link_ok or mode is None or mode == "OFFBOARD":
            return None
        if mode == "AUTO.LOITER" and now_s is not None and (
                now_s - self.hold_asked_s <= OWN_HOLD_WINDOW_S or now_s - self.link_resumed_s <= OWN_HOLD_WINDOW_S):
            return Action.RETAKE_OWN_HOLD
        if left_offboard_by_our_pause(mode, stream_pause_s):
            return Action.RETAKE_OFFBOARD
        return Action.STAND_DOWN

    def resume_action(self, phase: str, mode: str | None) -> Resume | None:
        """How the hold ends in ``phase`` with the vehicle in ``mode``; None: taken over."""
        if phase != "takeoff" and mode not in (None, "OFFBOARD", "AUTO.LOITER"):
            return None  # a pilot (POSCTL...) or the autopilot's failsafe action (AUTO.LAND, RTL)
        if self.holding_requested or (phase != "takeoff" and mode == "AUTO.LOITER"):
            # our hold, or PX4's own offboard-loss Hold while the link was down: take it back
            return Resume.TAKEOFF_AGAIN if phase == "takeoff" else Resume.OFFBOARD_AGAIN
        return Resume.NOTHING

    def step(self, now_s: float, health: Health, *, phase: str, mode: str | None, link_ok: bool,
             stream_pause_s: float = 0.0) -> Decision:
        """One tick: what to do now. ``stream_pause_s``: the longest pause of our setpoint stream
        in the last 3 s [s of the loop's time]."""
        verdict = self.judge_mode(mode, link_ok=link_ok, stream_pause_s=stream_pause_s, now_s=now_s)
        if verdict is Action.STAND_DOWN:
            self.in_offboard = False
            return Decision(Action.STAND_DOWN, mode=mode)
        if verdict in (Action.RETAKE_OFFBOARD, Action.RETAKE_OWN_HOLD):
            return Decision(verdict, mode=mode)
        action, new = self.supervisor.update(now_s, health)
        new_t = tuple(new)
        if action is SupervisorAction.CONTINUE:
            if not self.in_hold:
                return Decision(Action.CONTINUE, new_t)
            self.in_hold = False
            if self._hold_had_link_loss:
                self.link_resumed_s = now_s
            self._hold_had_link_loss = False
            resume = self.resume_action(phase, mode)
            self.holding_requested = False
            if resume is None:
                self.in_offboard = False
                return Decision(Action.STAND_DOWN, new_t, mode=mode)
            return Decision(Action.RESUME, new_t, resume=resume, mode=mode)
        if action is SupervisorAction.HOLD:
            self.in_hold = True
            self._hold_had_link_loss = self._hold_had_link_loss or Failsafe.LINK_LOST in self.supervisor.active
            return Decision(Action.HOLD, new_t, mode=mode)
        self.in_hold = True
        self.in_offboard = False
        return Decision(Action.LAND, new_t, mode=mode)
