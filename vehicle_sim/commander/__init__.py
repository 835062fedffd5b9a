"""PX4-style commander of the simulated vehicle, split as PX4 splits it.

=====================================  ==========================================================
module                                 PX4 counterpart
=====================================  ==========================================================
:mod:`.commander`                      ``commander/Commander.cpp``: arming, mode switching,
                                       offboard and its failsafe, auto-disarm
:mod:`.arming_checks`                  ``commander/HealthAndArmingChecks/``
:mod:`.modes`                          ``commander/px4_custom_mode.h`` (numbers from
                                       :mod:`aerial_interfaces.px4_modes`)
:mod:`.navigator`                      ``navigator/``: take-off, hold, land, return to launch
:mod:`.land_detector`                  ``land_detector/MulticopterLandDetector.cpp``
:mod:`.interface`                      the uORB messages in and out: setpoints, replies
=====================================  ==========================================================

The names below are importable from ``vehicle_sim.commander`` as before the split.
"""

from __future__ import annotations

from vehicle_sim.commander.commander import ESTIMATOR_READY_S, Commander
from vehicle_sim.commander.interface import (
    SEVERITY_CRITICAL,
    SEVERITY_ERROR,
    SEVERITY_INFO,
    SEVERITY_WARNING,
    AttitudeSetpoint,
    FlightSetpoint,
    MavResult,
    OffboardSetpoint,
    Reply,
    SetpointError,
    VehicleState,
)
from vehicle_sim.commander.modes import (
    MAIN_MODE_ACRO,
    MAIN_MODE_ALTCTL,
    MAIN_MODE_AUTO,
    MAIN_MODE_MANUAL,
    MAIN_MODE_OFFBOARD,
    MAIN_MODE_POSCTL,
    MAIN_MODE_STABILIZED,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    SUB_MODE_AUTO_LAND,
    SUB_MODE_AUTO_LOITER,
    SUB_MODE_AUTO_MISSION,
    SUB_MODE_AUTO_READY,
    SUB_MODE_AUTO_RTL,
    SUB_MODE_AUTO_TAKEOFF,
)

__all__ = [
    "MavResult",
    "Reply",
    "OffboardSetpoint",
    "AttitudeSetpoint",
    "FlightSetpoint",
    "VehicleState",
    "SetpointError",
    "Commander",
    "ESTIMATOR_READY_S",
    "MAIN_MODE_MANUAL",
    "MAIN_MODE_ALTCTL",
    "MAIN_MODE_POSCTL",
    "MAIN_MODE_AUTO",
    "MAIN_MODE_ACRO",
    "MAIN_MODE_OFFBOARD",
    "MAIN_MODE_STABILIZED",
    "SUB_MODE_AUTO_READY",
    "SUB_MODE_AUTO_TAKEOFF",
    "SUB_MODE_AUTO_LOITER",
    "SUB_MODE_AUTO_MISSION",
    "SUB_MODE_AUTO_RTL",
    "SUB_MODE_AUTO_LAND",
    "MAV_STATE_STANDBY",
    "MAV_STATE_ACTIVE",
    "MAV_STATE_CRITICAL",
    "MAV_LANDED_STATE_ON_GROUND",
    "MAV_LANDED_STATE_IN_AIR",
    "MAV_LANDED_STATE_TAKEOFF",
    "MAV_LANDED_STATE_LANDING",
    "SEVERITY_CRITICAL",
    "SEVERITY_ERROR",
    "SEVERITY_WARNING",
    "SEVERITY_INFO",
]
