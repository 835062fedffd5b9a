"""PX4 flight modes: the one place that maps a HEARTBEAT ``custom_mode`` to a name and back.

PX4 packs its mode into ``custom_mode`` as ``main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h).
Names follow PX4's own spelling (``OFFBOARD``, ``AUTO.LOITER``, ``POSCTL``...); a few MAVSDK/QGC
names are accepted as aliases (``HOLD`` = ``AUTO.LOITER``, ``POSITION`` = ``POSCTL``...).
"""

from __future__ import annotations

from aerial_interfaces.errors import InterfaceError

__all__ = [
    "MODE_ALIASES",
    "PX4_MODES",
    "UnknownModeError",
    "custom_mode_of",
    "main_sub_of",
    "mode_name",
    "resolve_mode_name",
]

# name -> (main_mode, sub_mode)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "POSCTL.ORBIT": (3, 1),
    "POSCTL.SLOW": (3, 2),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "AUTO.FOLLOW_TARGET": (4, 8),
    "AUTO.PRECLAND": (4, 9),
    "AUTO.VTOL_TAKEOFF": (4, 10),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
    "RATTITUDE": (8, 0),
    "SIMPLE": (9, 0),
    "TERMINATION": (10, 0),
}

MODE_ALIASES: dict[str, str] = {
    "HOLD": "AUTO.LOITER",
    "LOITER": "AUTO.LOITER",
    "LAND": "AUTO.LAND",
    "TAKEOFF": "AUTO.TAKEOFF",
    "RTL": "AUTO.RTL",
    "RETURN": "AUTO.RTL",
    "MISSION": "AUTO.MISSION",
    "POSITION": "POSCTL",
    "ALTITUDE": "ALTCTL",
    "STABILIZE": "STABILIZED",
}

_BY_CUSTOM_MODE = {(main << 16) | (sub << 24): name for name, (main, sub) in PX4_MODES.items()}


class UnknownModeError(InterfaceError, ValueError):
    """A mode name PX4 does not have; the message lists the valid names."""


def resolve_mode_name(name: str) -> str:
    """The canonical PX4 name of ``name`` (case-insensitive, aliases resolved)."""
    key = name.strip().upper()
    key = MODE_ALIASES.get(key, key)
    if key not in PX4_MODES:
        raise UnknownModeError(
            f"unknown PX4 mode {name!r}; valid modes: {', '.join(PX4_MODES)} "
            f"(aliases: {', '.join(f'{a}={c}' for a, c in MODE_ALIASES.items())})"
        )
    return key


def main_sub_of(name: str) -> tuple[int, int]:
    """(main_mode, sub_mode) of a mode name, as DO_SET_MODE's param2 and param3."""
    return PX4_MODES[resolve_mode_name(name)]


def custom_mode_of(name: str) -> int:
    """The HEARTBEAT ``custom_mode`` value PX4 reports in mode ``name``."""
    main, sub = main_sub_of(name)
    return (main << 16) | (sub << 24)


def mode_name(custom_mode: int) -> str:
    """PX4's name of a HEARTBEAT ``custom_mode``; ``UNKNOWN(0x...)`` if it is not a PX4 mode."""
    name = _BY_CUSTOM_MODE.get(int(custom_mode) & 0xFFFF0000)
    if name is None and (int(custom_mode) >> 16) & 0xFF == 4 and (int(custom_mode) >> 24) == 0:
        return "AUTO.MISSION"  # AUTO with sub mode 0 means MISSION
    return name if name is not None else f"UNKNOWN(0x{int(custom_mode):x})"
