"""Stable codes of the flight log's ``/events`` (foxglove.Log) records.

Every event the companion writes carries a ``code`` from :class:`EventCode` beside its
human-readable ``message``: tools and tests match the code, people read the message, so the
wording of a message may change without breaking anything that reads logs. docs/log-format.md
documents every code (when it is written, its level, its name and what the message holds);
``tests/companion/test_event_codes.py`` checks that the two agree.

Codes are dotted, ``<group>.<what>``:

* ``phase.<phase>``: the mission phase changed (one code per phase the control loop runs);
* ``task.activated`` / ``task.deactivated``: a set-based task entered or left the hierarchy
  (it crossed an activation threshold of the mission's hierarchy);
* ``failsafe.<kind>``: a failsafe was raised (the kinds of
  :class:`companion.control.supervisor.Failsafe`, and ``offboard_lost``);
* ``hold.*``, ``failsafe_land.*``, ``offboard.*``: what the companion did about it;
* ``vehicle.*``, ``autopilot.*``, ``clock.*``, ``mission.*``: the run itself;
* ``link.*``: the MAVLink link's events (:class:`companion.link.connection.LinkEvent` kinds);
* ``estimation.*``: the state estimator's transitions (``companion.estimation``).
"""

from __future__ import annotations

from enum import StrEnum

__all__ = [
    "EventCode",
    "ESTIMATION_EVENT_CODES",
    "LINK_EVENT_CODES",
    "estimation_code",
    "failsafe_code",
    "link_code",
    "phase_code",
]


class EventCode(StrEnum):
    """The code of one kind of ``/events`` record (the value is what the log holds)."""

    # mission phases (companion/control/aerial.py, and the kinematic runner's execute/hold)
    PHASE_PREFLIGHT = "phase.preflight"
    PHASE_TAKEOFF = "phase.takeoff"
    PHASE_MOVE_TO_START = "phase.move_to_start"
    PHASE_EXECUTE = "phase.execute"
    PHASE_HOLD = "phase.hold"
    PHASE_LAND = "phase.land"
    PHASE_FAILSAFE_LAND = "phase.failsafe_land"
    PHASE_DONE = "phase.done"
    # set-based task activations (companion/control/records.py)
    TASK_ACTIVATED = "task.activated"
    TASK_DEACTIVATED = "task.deactivated"
    # failsafes raised (companion/control/supervisor.py Failsafe, and PX4's offboard-loss hold)
    FAILSAFE_LINK_LOST = "failsafe.link_lost"
    FAILSAFE_MOCAP_LOST = "failsafe.mocap_lost"
    FAILSAFE_ARMS_STALE = "failsafe.arms_stale"
    FAILSAFE_ARMS_DIVERGING = "failsafe.arms_diverging"
    FAILSAFE_SAFETY_VIOLATION = "failsafe.safety_violation"
    FAILSAFE_ESTIMATE_INVALID = "failsafe.estimate_invalid"
    FAILSAFE_OFFBOARD_LOST = "failsafe.offboard_lost"
    # the companion's responses to failsafes
    HOLD_STARTED = "hold.started"
    HOLD_CONFIRMED = "hold.confirmed"
    HOLD_REFUSED = "hold.refused"
    HOLD_CLEARED = "hold.cleared"
    FAILSAFE_LAND_CONFIRMED = "failsafe_land.confirmed"
    FAILSAFE_LAND_REFUSED = "failsafe_land.refused"
    # OFFBOARD control of the vehicle
    OFFBOARD_ENTERED = "offboard.entered"
    OFFBOARD_RETAKEN = "offboard.retaken"
    OFFBOARD_OWN_HOLD_RETAKEN = "offboard.own_hold_retaken"
    OFFBOARD_TAKEN_OVER = "offboard.taken_over"
    # the vehicle and the autopilot
    VEHICLE_STATE = "vehicle.state"
    VEHICLE_RESUME_TAKEOVER = "vehicle.resume_takeover"
    VEHICLE_STREAMS_NOT_SET = "vehicle.streams_not_set"
    VEHICLE_PREARM_WAITING = "vehicle.prearm_waiting"
    VEHICLE_PREARM_PASSED = "vehicle.prearm_passed"
    VEHICLE_LANDED = "vehicle.landed"
    AUTOPILOT_STATUSTEXT = "autopilot.statustext"
    # the run
    CLOCK_LOCKSTEP_JOINED = "clock.lockstep_joined"
    MISSION_ABORTED = "mission.aborted"
    MISSION_INPUTS = "mission.inputs"
    MISSION_INTAKE_DROPS = "mission.intake_drops"
    # the MAVLink link (LinkEvent kinds, companion/link)
    LINK_VEHICLE_FOUND = "link.vehicle_found"
    LINK_LOST = "link.lost"
    LINK_REGAINED = "link.regained"
    LINK_STREAM_REFUSED = "link.stream_refused"
    LINK_COMMAND_RETRY = "link.command_retry"
    LINK_SETPOINT_REFUSED = "link.setpoint_refused"
    LINK_OFFBOARD_ERROR = "link.offboard_error"
    LINK_RECEIVE_ERROR = "link.receive_error"
    LINK_CALLBACK_ERROR = "link.callback_error"
    # the state estimator (companion/estimation.py)
    ESTIMATION_INIT = "estimation.init"
    ESTIMATION_REINIT = "estimation.reinit"
    ESTIMATION_MOCAP_LOST = "estimation.mocap_lost"
    ESTIMATION_MOCAP_REGAINED = "estimation.mocap_regained"
    ESTIMATION_DEGRADED = "estimation.degraded"
    ESTIMATION_RECOVERED = "estimation.recovered"


#: LinkEvent ``kind`` (companion/link) -> its code.
LINK_EVENT_CODES: dict[str, EventCode] = {
    "vehicle_found": EventCode.LINK_VEHICLE_FOUND,
    "link_lost": EventCode.LINK_LOST,
    "link_regained": EventCode.LINK_REGAINED,
    "stream_refused": EventCode.LINK_STREAM_REFUSED,
    "command_retry": EventCode.LINK_COMMAND_RETRY,
    "setpoint_refused": EventCode.LINK_SETPOINT_REFUSED,
    "offboard_error": EventCode.LINK_OFFBOARD_ERROR,
    "receive_error": EventCode.LINK_RECEIVE_ERROR,
    "callback_error": EventCode.LINK_CALLBACK_ERROR,
}

#: State-estimator event ``kind`` (companion/estimation.py) -> its code.
ESTIMATION_EVENT_CODES: dict[str, EventCode] = {
    "estimator_init": EventCode.ESTIMATION_INIT,
    "estimator_reinit": EventCode.ESTIMATION_REINIT,
    "mocap_lost": EventCode.ESTIMATION_MOCAP_LOST,
    "mocap_regained": EventCode.ESTIMATION_MOCAP_REGAINED,
    "estimate_degraded": EventCode.ESTIMATION_DEGRADED,
    "estimate_recovered": EventCode.ESTIMATION_RECOVERED,
}


def _lookup(group: str, kind: str) -> EventCode:
    try:
        return EventCode(f"{group}.{kind}")
    except ValueError:
        raise ValueError(f"no event code for {group} {kind!r} (add it to companion/events.py "
                         "and docs/log-format.md)") from None


def phase_code(phase: str) -> EventCode:
    """``phase.<phase>``; ValueError for a phase without a code."""
    return _lookup("phase", phase)


def failsafe_code(kind: str) -> EventCode:
    """``failsafe.<kind>``; ValueError for a kind without a code."""
    return _lookup("failsafe", kind)


def link_code(kind: str) -> EventCode:
    """The code of a LinkEvent kind; ValueError for a kind without one."""
    try:
        return LINK_EVENT_CODES[kind]
    except KeyError:
        raise ValueError(f"no event code for the link event {kind!r} (add it to companion/events.py "
                         "and docs/log-format.md)") from None


def estimation_code(kind: str) -> EventCode:
    """The code of a state-estimator event kind; ValueError for a kind without one."""
    try:
        return ESTIMATION_EVENT_CODES[kind]
    except KeyError:
        raise ValueError(f"no event code for the estimator event {kind!r} (add it to companion/events.py "
                         "and docs/log-format.md)") from None
