"""Navigator: the AUTO modes' flight tasks (take-off, hold, land, return to launch).

As PX4's navigator (``src/modules/navigator/``: ``takeoff.cpp``, ``loiter.cpp``, ``land.cpp``,
``rtl.cpp``) with the multicopter flight tasks' speeds (``mc_pos_control``):

* AUTO.TAKEOFF climbs at MPC_TKO_SPEED to the take-off altitude above home, then the commander
  switches to AUTO.LOITER at the take-off point (within min(NAV_MC_ALT_RAD, 0.3 m));
* AUTO.LOITER (and any mode without its own task) holds the position where it was entered;
* AUTO.LAND descends at the current position, MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1,
  MPC_LAND_SPEED below MPC_LAND_ALT2, blended in between;
* AUTO.RTL climbs to RTL_RETURN_ALT, returns above home at MPC_XY_CRUISE and lands there
  (:class:`RtlPhase`).
"""

from __future__ import annotations

import math
from enum import IntEnum

from vehicle_sim.commander.interface import NAN, SEVERITY_CRITICAL, FlightSetpoint, VehicleState
from vehicle_sim.commander.modes import (
    MAIN_MODE_AUTO,
    SUB_MODE_AUTO_LAND,
    SUB_MODE_AUTO_RTL,
    SUB_MODE_AUTO_TAKEOFF,
)
from vehicle_sim.params import ParamStore

__all__ = ["Navigator", "RtlPhase"]

_RTL_ALT_REACHED_M = 0.5  # climb phase done within this of the return altitude
_RTL_HOME_REACHED_M = 0.5  # return phase done within this horizontal distance of home


class RtlPhase(IntEnum):
    """AUTO.RTL's phases (PX4 rtl.cpp: RTL_STATE_CLIMB, RTL_STATE_RETURN, RTL_STATE_LAND)."""

    CLIMB = 0
    RETURN = 1
    LAND = 2


class Navigator:
    """The flight task of the current AUTO mode.

    Args:
        params: the parameter store (read live).

    Attributes:
        hold_pos: NED position [m] held in AUTO.LOITER (and landed on in AUTO.LAND), set at mode
            entry; hold_yaw_rad: heading held [rad]; task_target: the NED target [m] of
            AUTO.TAKEOFF and of AUTO.RTL's current phase; rtl_phase: :class:`RtlPhase`;
            takeoff_alt_m: the take-off altitude above home [m] of the next AUTO.TAKEOFF.
    """

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self.hold_pos: tuple | None = None
        self.hold_yaw_rad = NAN
        self.task_target: tuple | None = None
        self.rtl_phase = RtlPhase.CLIMB
        self.takeoff_alt_m = params.get("MIS_TAKEOFF_ALT")

    def is_landing(self, main_mode: int, sub_mode: int) -> bool:
        """True while the task descends to land (AUTO.LAND, AUTO.RTL's last phase)."""
        return main_mode == MAIN_MODE_AUTO and (
            sub_mode == SUB_MODE_AUTO_LAND
            or (sub_mode == SUB_MODE_AUTO_RTL and self.rtl_phase == RtlPhase.LAND)
        )

    def enter(self, main_mode: int, sub_mode: int, st: VehicleState,
              home_ned: tuple | None, landed: bool) -> list[tuple[int, str]]:
        """Initialise the task of the mode just entered from the estimate st; returns the
        STATUSTEXTs PX4's navigator sends on entry."""
        texts: list[tuple[int, str]] = []
        pos, yaw = st.position_ned, st.yaw_rad
        self.hold_pos = tuple(pos)
        self.hold_yaw_rad = yaw
        if main_mode == MAIN_MODE_AUTO and sub_mode == SUB_MODE_AUTO_TAKEOFF:
            home_z = home_ned[2] if home_ned is not None else pos[2]
            target_z = home_z - self.takeoff_alt_m
            if target_z > pos[2] and not landed:
                texts.append((SEVERITY_CRITICAL, "Already higher than takeoff altitude"))
                target_z = pos[2]
            self.task_target = (pos[0], pos[1], target_z)
        elif main_mode == MAIN_MODE_AUTO and sub_mode == SUB_MODE_AUTO_RTL:
            self.rtl_phase = RtlPhase.CLIMB
            home_z = home_ned[2] if home_ned is not None else pos[2]
            self.task_target = (pos[0], pos[1],
                                min(pos[2], home_z - self.params.get("RTL_RETURN_ALT")))
        return texts

    def takeoff_reached(self, st: VehicleState, landed: bool) -> bool:
        """AUTO.TAKEOFF: True when the take-off altitude is reached; the task then holds the
        take-off point (the commander switches to AUTO.LOITER)."""
        tgt = self.task_target
        if tgt is not None and not landed and abs(st.position_ned[2] - tgt[2]) < min(
            self.params.get("NAV_MC_ALT_RAD"), 0.3
        ):
            self.hold_pos = tgt
            return True
        return False

    def rtl_update(self, st: VehicleState, home_ned: tuple | None) -> None:
        """AUTO.RTL: advance the phase (climb to the return altitude, fly above home, land)."""
        home = home_ned or st.position_ned
        pos = st.position_ned
        tgt = self.task_target or (pos[0], pos[1], pos[2])
        if self.rtl_phase == RtlPhase.CLIMB and abs(pos[2] - tgt[2]) < _RTL_ALT_REACHED_M:
            self.rtl_phase = RtlPhase.RETURN
            self.task_target = (home[0], home[1], tgt[2])
        elif (self.rtl_phase == RtlPhase.RETURN
              and math.hypot(pos[0] - home[0], pos[1] - home[1]) < _RTL_HOME_REACHED_M):
            self.rtl_phase = RtlPhase.LAND
            self.hold_pos = (home[0], home[1], pos[2])

    def setpoint(self, main_mode: int, sub_mode: int, st: VehicleState,
                 home_ned: tuple | None) -> FlightSetpoint:
        """The position setpoint of the current task (any non-AUTO mode: hold)."""
        p = self.params
        mm, sm = main_mode, sub_mode
        if mm == MAIN_MODE_AUTO and sm == SUB_MODE_AUTO_TAKEOFF:
            tgt = self.task_target or st.position_ned
            return FlightSetpoint(kind="position", pos=tuple(tgt), yaw=self.hold_yaw_rad,
                                  vel_max_up=p.get("MPC_TKO_SPEED"))
        if self.is_landing(mm, sm):
            hold = self.hold_pos or st.position_ned
            home_z = home_ned[2] if home_ned is not None else 0.0
            height = home_z - st.position_ned[2]
            alt1, alt2 = p.get("MPC_LAND_ALT1"), p.get("MPC_LAND_ALT2")
            v_fast, v_land = p.get("MPC_Z_VEL_MAX_DN"), p.get("MPC_LAND_SPEED")
            if height >= alt1:
                vz = v_fast
            elif height <= alt2 or alt1 <= alt2:
                vz = v_land
            else:
                vz = v_land + (v_fast - v_land) * (height - alt2) / (alt1 - alt2)
            return FlightSetpoint(kind="position", pos=(hold[0], hold[1], NAN),
                                  vel=(NAN, NAN, vz), yaw=self.hold_yaw_rad)
        if mm == MAIN_MODE_AUTO and sm == SUB_MODE_AUTO_RTL:
            tgt = self.task_target or st.position_ned
            return FlightSetpoint(kind="position", pos=tuple(tgt), yaw=self.hold_yaw_rad,
                                  vel_max_xy=p.get("MPC_XY_CRUISE"))
        # AUTO.LOITER and anything else: hold
        hold = self.hold_pos or st.position_ned
        return FlightSetpoint(kind="position", pos=tuple(hold), yaw=self.hold_yaw_rad)
