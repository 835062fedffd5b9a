"""The flight modes the simulated PX4 flies, and what its HEARTBEAT says about them.

The mode numbers are not defined here: they come from the one shared table,
:data:`aerial_interfaces.px4_modes.PX4_MODES` (PX4's ``px4_custom_mode.h``). This module picks
the subset the simulator knows (:data:`SIM_MODE_NAMES`: a mode outside it is refused with
"Unsupported mode"), keeps PX4's nav-state display names where they differ from the mode names
(:data:`PX4_NAV_NAMES`, PX4 ``commander/px4_custom_mode.h`` ``nav_state_names``, used in
"Switching to %s is currently not available"), and sets the HEARTBEAT ``base_mode`` flags as
PX4's ``Commander::get_base_mode`` does.
"""

from __future__ import annotations

from aerial_interfaces.px4_modes import PX4_MODES

__all__ = [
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
    "MANUAL_MODES",
    "MAV_STATE_STANDBY",
    "MAV_STATE_ACTIVE",
    "MAV_STATE_CRITICAL",
    "MAV_LANDED_STATE_ON_GROUND",
    "MAV_LANDED_STATE_IN_AIR",
    "MAV_LANDED_STATE_TAKEOFF",
    "MAV_LANDED_STATE_LANDING",
    "PX4_NAV_NAMES",
    "SIM_MODE_NAMES",
    "base_mode_flags",
    "custom_mode",
    "mode_name",
]

# PX4 custom main modes and AUTO sub modes, read from the shared table.
MAIN_MODE_MANUAL = PX4_MODES["MANUAL"][0]
MAIN_MODE_ALTCTL = PX4_MODES["ALTCTL"][0]
MAIN_MODE_POSCTL = PX4_MODES["POSCTL"][0]
MAIN_MODE_AUTO = PX4_MODES["AUTO.LOITER"][0]
MAIN_MODE_ACRO = PX4_MODES["ACRO"][0]
MAIN_MODE_OFFBOARD = PX4_MODES["OFFBOARD"][0]
MAIN_MODE_STABILIZED = PX4_MODES["STABILIZED"][0]
SUB_MODE_AUTO_READY = PX4_MODES["AUTO.READY"][1]
SUB_MODE_AUTO_TAKEOFF = PX4_MODES["AUTO.TAKEOFF"][1]
SUB_MODE_AUTO_LOITER = PX4_MODES["AUTO.LOITER"][1]
SUB_MODE_AUTO_MISSION = PX4_MODES["AUTO.MISSION"][1]
SUB_MODE_AUTO_RTL = PX4_MODES["AUTO.RTL"][1]
SUB_MODE_AUTO_LAND = PX4_MODES["AUTO.LAND"][1]

#: Modes that need an RC (manual control input), which the simulator does not have.
MANUAL_MODES = (MAIN_MODE_MANUAL, MAIN_MODE_ALTCTL, MAIN_MODE_POSCTL, MAIN_MODE_ACRO,
                MAIN_MODE_STABILIZED)

# MAV_STATE (HEARTBEAT system_status) and MAV_LANDED_STATE (EXTENDED_SYS_STATE) values.
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4

# MAV_MODE_FLAG bits of HEARTBEAT base_mode.
_MODE_FLAG_CUSTOM = 1
_MODE_FLAG_AUTO = 4
_MODE_FLAG_GUIDED = 8
_MODE_FLAG_STABILIZE = 16
_MODE_FLAG_MANUAL = 64
_MODE_FLAG_ARMED = 128

#: The PX4 modes the simulator knows, by PX4_MODES name.
_SIM_MODES = (
    "MANUAL", "ALTCTL", "POSCTL", "AUTO.READY", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION",
    "AUTO.RTL", "AUTO.LAND", "ACRO", "OFFBOARD", "STABILIZED",
)
#: (main_mode, sub_mode) -> PX4 mode name ("AUTO.LOITER"); sub_mode is 0 outside AUTO.
SIM_MODE_NAMES: dict[tuple[int, int], str] = {PX4_MODES[name]: name for name in _SIM_MODES}

#: (main_mode, sub_mode) -> PX4's nav_state_names spelling, where it differs from the mode name
#: (AUTO.READY has none: PX4 cannot switch to it).
PX4_NAV_NAMES: dict[tuple[int, int], str] = {
    PX4_MODES[name]: nav_name
    for name, nav_name in (
        ("MANUAL", "Manual"),
        ("ALTCTL", "Altitude"),
        ("POSCTL", "Position"),
        ("AUTO.TAKEOFF", "Takeoff"),
        ("AUTO.LOITER", "Hold"),
        ("AUTO.MISSION", "Mission"),
        ("AUTO.RTL", "Return"),
        ("AUTO.LAND", "Land"),
        ("ACRO", "Acro"),
        ("OFFBOARD", "Offboard"),
        ("STABILIZED", "Stabilized"),
    )
}


def custom_mode(main_mode: int, sub_mode: int) -> int:
    """PX4 custom_mode of HEARTBEAT: main_mode << 16 | sub_mode << 24."""
    return (main_mode << 16) | (sub_mode << 24)


def mode_name(main_mode: int, sub_mode: int) -> str:
    """PX4's mode name, e.g. "OFFBOARD", "AUTO.LOITER" ("main.sub" for an unknown pair)."""
    sub = sub_mode if main_mode == MAIN_MODE_AUTO else 0
    return SIM_MODE_NAMES.get((main_mode, sub), f"{main_mode}.{sub_mode}")


def base_mode_flags(main_mode: int, armed: bool) -> int:
    """HEARTBEAT base_mode (MAV_MODE_FLAG bits) as PX4 sets them (armed OFFBOARD = 145,
    armed AUTO.* = 157, disarmed AUTO.LOITER = 29)."""
    m = _MODE_FLAG_CUSTOM
    if armed:
        m |= _MODE_FLAG_ARMED
    mm = main_mode
    if mm == MAIN_MODE_AUTO:
        m |= _MODE_FLAG_AUTO | _MODE_FLAG_GUIDED | _MODE_FLAG_STABILIZE
    elif mm == MAIN_MODE_OFFBOARD:
        m |= _MODE_FLAG_STABILIZE
    elif mm == MAIN_MODE_POSCTL:
        m |= _MODE_FLAG_MANUAL | _MODE_FLAG_STABILIZE | _MODE_FLAG_GUIDED
    elif mm in (MAIN_MODE_ALTCTL, MAIN_MODE_STABILIZED, MAIN_MODE_MANUAL):
        m |= _MODE_FLAG_MANUAL | _MODE_FLAG_STABILIZE
    elif mm == MAIN_MODE_ACRO:
        m |= _MODE_FLAG_MANUAL
    return m
