"""PX4 parameters of the simulated autopilot.

The controllers and the commander read every gain and limit from a :class:`ParamStore` at each
update, so a MAVLink PARAM_SET takes effect at once, as on PX4. Names, types, units and ranges are
PX4's; the defaults are PX4's except where the 9 kg hexarotor needs other values (marked "tuned"
in the description; the reasons are in :mod:`vehicle_sim.control`).

The order of :meth:`ParamStore.names` is stable (it is the PARAM_VALUE ``param_index``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle_sim.errors import VehicleSimError

__all__ = ["ParamError", "ParamSpec", "ParamStore", "PARAM_SPECS"]


class ParamError(VehicleSimError, ValueError):
    """An unknown parameter name, or a value outside the parameter's range or type."""


@dataclass(frozen=True)
class ParamSpec:
    """One PX4 parameter: its type ('FLOAT' or 'INT32'), default, range and meaning (with unit)."""

    name: str
    type: str
    default: float
    min: float
    max: float
    description: str


def _f(name: str, default: float, lo: float, hi: float, description: str) -> ParamSpec:
    return ParamSpec(name, "FLOAT", float(default), float(lo), float(hi), description)


def _i(name: str, default: int, lo: int, hi: int, description: str) -> ParamSpec:
    return ParamSpec(name, "INT32", int(default), int(lo), int(hi), description)


#: Every parameter the simulated autopilot implements, in PARAM_VALUE index order.
PARAM_SPECS: tuple[ParamSpec, ...] = (
    # --- mission / commander ---
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 1000.0, "Take-off altitude above home [m]"),
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "Offboard setpoint loss timeout [s]"),
    _i("COM_OBL_RC_ACT", 0, 0, 7,
       "Offboard loss action: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, "
       "6 Terminate, 7 Disarm (no RC in the simulator: 0-2 hold position)"),
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "Auto-disarm delay after landing [s] (<= 0: off)"),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "Auto-disarm delay if no take-off after arming [s]"),
    _f("COM_FAIL_ACT_T", 5.0, 0.0, 25.0,
       "Delay in Hold before a failsafe action (Return, Land) is taken [s]"),
    _i("COM_ARM_WO_GPS", 1, 0, 2, "Allow arming without a global position (1: yes)"),
    _f("COM_ARM_BAT_MIN", 0.2, 0.0, 1.0,
       "Minimum remaining battery to arm [0..1] (simulator; PX4 uses BAT_LOW_THR)"),
    _f("BAT_LOW_THR", 0.15, 0.12, 0.5, "Low battery threshold [0..1]"),
    _f("BAT_CRIT_THR", 0.07, 0.05, 0.5, "Critical battery threshold [0..1]"),
    # --- multicopter position control (PX4 mc_pos_control) ---
    _f("MPC_XY_P", 0.95, 0.0, 2.0, "Horizontal position P gain [1/s]"),
    _f("MPC_Z_P", 1.0, 0.0, 2.0, "Vertical position P gain [1/s]"),
    _f("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "Horizontal velocity P gain [m/s^2 per m/s]"),
    _f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "Horizontal velocity I gain [m/s^3 per m/s]"),
    _f("MPC_XY_VEL_D_ACC", 0.2, 0.0, 2.0, "Horizontal velocity D gain [m/s per m/s]"),
    _f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "Vertical velocity P gain [m/s^2 per m/s]"),
    _f("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "Vertical velocity I gain [m/s^3 per m/s]"),
    _f("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "Vertical velocity D gain [m/s per m/s]"),
    _f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "Maximum horizontal velocity [m/s]"),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "Maximum ascent velocity [m/s]"),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "Maximum descent velocity [m/s]"),
    _f("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "Horizontal cruise speed of AUTO modes [m/s]"),
    _f("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "Maximum tilt in air [deg]"),
    _f("MPC_THR_HOVER", 0.49, 0.1, 0.8,
       "Hover thrust [0..1] (tuned: 9 kg on six 30 N rotors hover at 0.49)"),
    _f("MPC_THR_MIN", 0.12, 0.05, 1.0, "Minimum collective thrust in air [0..1]"),
    _f("MPC_THR_MAX", 1.0, 0.0, 1.0, "Maximum collective thrust [0..1]"),
    _f("MPC_THR_XY_MARG", 0.3, 0.0, 0.5, "Horizontal thrust margin kept at full thrust [0..1]"),
    _f("MPC_LAND_SPEED", 0.7, 0.6, 4.0, "Landing descent speed [m/s]"),
    _f("MPC_LAND_ALT1", 10.0, 0.0, 122.0,
       "Altitude above home for the land slow-down to start [m]"),
    _f("MPC_LAND_ALT2", 5.0, 0.0, 122.0, "Altitude above home below which MPC_LAND_SPEED [m]"),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "Take-off climb rate [m/s]"),
    _f("MPC_ACC_HOR", 3.0, 2.0, 15.0, "Horizontal acceleration of AUTO modes [m/s^2]"),
    _f("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "Return altitude above home [m]"),
    _f("LNDMC_Z_VEL_MAX", 0.5, 0.1, 5.0, "Land detector: maximum vertical speed [m/s]"),
    _f("LNDMC_XY_VEL_MAX", 1.5, 0.1, 5.0, "Land detector: maximum horizontal speed [m/s]"),
    _f("LNDMC_TRIG_TIME", 1.0, 0.1, 10.0, "Land detector: trigger time [s]"),
    _f("NAV_ACC_RAD", 10.0, 0.05, 200.0, "Acceptance radius of a waypoint [m]"),
    _f("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "Acceptance altitude radius of a waypoint [m]"),
    # --- multicopter attitude control (PX4 mc_att_control) ---
    _f("MC_ROLL_P", 6.0, 0.0, 12.0, "Roll attitude P gain [1/s] (tuned: PX4 4.0)"),
    _f("MC_PITCH_P", 6.0, 0.0, 12.0, "Pitch attitude P gain [1/s] (tuned: PX4 4.0)"),
    _f("MC_YAW_P", 2.8, 0.0, 5.0, "Yaw attitude P gain [1/s]"),
    _f("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, "Yaw weight of the attitude control (0: roll/pitch only)"),
    _f("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "Maximum roll rate [deg/s]"),
    _f("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "Maximum pitch rate [deg/s]"),
    _f("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "Maximum yaw rate [deg/s]"),
    # --- multicopter rate control (PX4 mc_rate_control); normalized torque per rad/s ---
    _f("MC_ROLLRATE_P", 0.15, 0.01, 0.5, "Roll rate P gain [normalized torque per rad/s]"),
    _f("MC_ROLLRATE_I", 0.8, 0.0, 2.0,
       "Roll rate I gain [normalized torque per rad] (tuned: PX4 0.2)"),
    _f("MC_ROLLRATE_D", 0.003, 0.0, 0.01, "Roll rate D gain [normalized torque per rad/s^2]"),
    _f("MC_RR_INT_LIM", 0.3, 0.0, 1.0, "Roll rate integrator limit [normalized torque]"),
    _f("MC_PITCHRATE_P", 0.15, 0.01, 0.6, "Pitch rate P gain [normalized torque per rad/s]"),
    _f("MC_PITCHRATE_I", 0.8, 0.0, 2.0,
       "Pitch rate I gain [normalized torque per rad] (tuned: PX4 0.2)"),
    _f("MC_PITCHRATE_D", 0.003, 0.0, 0.01, "Pitch rate D gain [normalized torque per rad/s^2]"),
    _f("MC_PR_INT_LIM", 0.3, 0.0, 1.0, "Pitch rate integrator limit [normalized torque]"),
    _f("MC_YAWRATE_P", 0.8, 0.0, 2.0,
       "Yaw rate P gain [normalized torque per rad/s] (tuned: PX4 0.2)"),
    _f("MC_YAWRATE_I", 0.3, 0.0, 2.0,
       "Yaw rate I gain [normalized torque per rad] (tuned: PX4 0.1)"),
    _f("MC_YAWRATE_D", 0.0, 0.0, 0.01, "Yaw rate D gain [normalized torque per rad/s^2]"),
    _f("MC_YR_INT_LIM", 0.3, 0.0, 1.0, "Yaw rate integrator limit [normalized torque]"),
    # --- estimator (EKF2 stand-in) ---
    _i("EKF2_EV_CTRL", 15, 0, 15,
       "External vision aiding bitmask: 1 horizontal position, 2 vertical position, "
       "4 velocity, 8 yaw"),
    _f("EKF2_EV_DELAY", 0.0, 0.0, 300.0, "External vision measurement delay [ms]"),
    _f("EKF2_EVP_NOISE", 0.1, 0.01, 10.0, "External vision position noise [m]"),
    _f("EKF2_EVV_NOISE", 0.1, 0.01, 10.0, "External vision velocity noise [m/s]"),
    _f("EKF2_EVA_NOISE", 0.05, 0.05, 10.0, "External vision yaw noise [rad]"),
)


class ParamStore:
    """PX4 parameters: name -> value, with type ('FLOAT' | 'INT32'), min, max and description.

    Args:
        overrides: optional initial values, validated like :meth:`set`.
    """

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._specs: dict[str, ParamSpec] = {s.name: s for s in PARAM_SPECS}
        self._names: list[str] = [s.name for s in PARAM_SPECS]
        #: Incremented by every successful set(): controllers cache their gains against it.
        self.version = 0
        self._values: dict[str, float | int] = {
            s.name: (int(s.default) if s.type == "INT32" else float(s.default))
            for s in PARAM_SPECS
        }
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def spec(self, name: str) -> ParamSpec:
        """The :class:`ParamSpec` of ``name``; ParamError if unknown."""
        try:
            return self._specs[name]
        except KeyError:
            raise ParamError(
                f"unknown parameter {name!r}; known: {', '.join(self._names)}"
            ) from None

    def get(self, name: str) -> float | int:
        """Current value of ``name`` (int for INT32, float for FLOAT); ParamError if unknown."""
        try:
            return self._values[name]
        except KeyError:
            self.spec(name)
            raise

    def set(self, name: str, value: float) -> float | int:
        """Set ``name`` to ``value`` and return the stored value.

        Raises ParamError on an unknown name, a non-finite value, a non-integral value for an
        INT32 parameter, or a value outside [min, max] (the message names the range).
        """
        spec = self.spec(name)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParamError(f"{name}: value {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ParamError(f"{name}: value {value!r} is not finite")
        if spec.type == "INT32":
            if v != round(v):
                raise ParamError(f"{name}: INT32 parameter, got non-integer {value!r}")
            stored: float | int = int(round(v))
        else:
            stored = v
        if not (spec.min <= v <= spec.max):
            lo = int(spec.min) if spec.type == "INT32" else spec.min
            hi = int(spec.max) if spec.type == "INT32" else spec.max
            raise ParamError(f"{name}: {value!r} out of range [{lo}, {hi}]")
        self._values[name] = stored
        self.version += 1
        return stored

    def names(self) -> list[str]:
        """All parameter names in a stable order (index = PARAM_VALUE param_index)."""
        return list(self._names)

    def index(self, name: str) -> int:
        """PARAM_VALUE ``param_index`` of ``name``; ParamError if unknown."""
        self.spec(name)
        return self._names.index(name)

    def is_int(self, name: str) -> bool:
        """True if ``name`` is an INT32 parameter (MAV_PARAM_TYPE_INT32), else FLOAT (REAL32)."""
        return self.spec(name).type == "INT32"

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __len__(self) -> int:
        return len(self._names)
