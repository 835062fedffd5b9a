"""Preflight (arming) checks and mode requirements, as PX4's HealthAndArmingChecks.

PX4 (``src/modules/commander/HealthAndArmingChecks/``) runs one check per subsystem and reports
each failure in its own words; arming is denied while any fails, and a mode switch is denied while
the mode's requirements fail (``ModeUtil::getModeRequirements``). The simulator has three checks:
the estimator (EKF2 alignment), the battery (COM_ARM_BAT_MIN) and the current mode's requirement
(OFFBOARD: a fresh setpoint; manual modes: an RC, which there is none of; AUTO.MISSION: a mission,
which there is none of).
"""

from __future__ import annotations

from vehicle_sim.commander.modes import (
    MAIN_MODE_AUTO,
    MAIN_MODE_OFFBOARD,
    MANUAL_MODES,
    SUB_MODE_AUTO_MISSION,
)

__all__ = ["mode_requirement_failure", "preflight_failures"]


def mode_requirement_failure(main_mode: int, sub_mode: int,
                             offboard_signal_fresh: bool) -> str | None:
    """PX4's words for why mode (main_mode, sub_mode) cannot run now, or None if it can.

    offboard_signal_fresh: a valid offboard setpoint arrived within the last 0.5 s.
    """
    if main_mode == MAIN_MODE_OFFBOARD and not offboard_signal_fresh:
        return "No offboard signal"
    if main_mode in MANUAL_MODES:
        return "No manual control input"
    if main_mode == MAIN_MODE_AUTO and sub_mode == SUB_MODE_AUTO_MISSION:
        return "No valid mission available"
    return None


def preflight_failures(*, time_s: float, estimator_ready_s: float,
                       battery_remaining: float | None, battery_min: float,
                       mode_failure: str | None) -> list[str]:
    """The failing preflight checks for arming (empty: can arm), in PX4's words.

    time_s: sim time [s]; estimator_ready_s: sim time [s] the estimator is ready at;
    battery_remaining: fraction 0..1 (None: no vehicle state yet, not checked); battery_min:
    COM_ARM_BAT_MIN; mode_failure: :func:`mode_requirement_failure` of the current mode.
    """
    fails: list[str] = []
    if time_s < estimator_ready_s:
        fails.append("Preflight Fail: ekf2 not ready (attitude estimate invalid)")
    if battery_remaining is not None and battery_remaining < battery_min:
        fails.append("Preflight Fail: low battery")
    if mode_failure:
        fails.append(mode_failure)
    return fails
