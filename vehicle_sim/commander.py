"""PX4-style commander: arming, flight modes, take-off, landing, offboard and its failsafe.

It merges what PX4 splits over commander, navigator and the land detector, with PX4's numbers
(custom modes, MAV_RESULT, MAV_STATE, MAV_LANDED_STATE) and PX4's STATUSTEXT words (from
PX4-Autopilot's Commander.cpp: "Arming denied: Resolve system health failures first", "Disarming
denied: not landed", "Armed by external command", "Disarmed by landing", "Switching to Offboard is
currently not available", "Landing at current position", ...).

State machine:

* disarmed -> armed by :meth:`Commander.arm` when the preflight checks pass (estimator ready,
  battery above COM_ARM_BAT_MIN, the current mode can run: OFFBOARD needs a fresh setpoint).
  Home is set at arming. Forced arming still runs the checks (current PX4, MAVLink source).
* AUTO.TAKEOFF climbs at MPC_TKO_SPEED to MIS_TAKEOFF_ALT (or the commanded altitude) above home,
  then AUTO.LOITER holds the take-off point. As PX4, a NAV_TAKEOFF altitude that is missing or
  below home + MIS_TAKEOFF_ALT is raised to it ("Using minimum takeoff altitude: 2.50 m"), never
  refused; a vehicle already higher keeps its altitude ("Already higher than takeoff altitude").
* AUTO.LOITER holds the position where it was entered; AUTO.LAND descends at the current
  position (MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2); AUTO.RTL
  climbs to RTL_RETURN_ALT, returns above home at MPC_XY_CRUISE and lands.
* OFFBOARD flies the latest setpoint; it is entered only with a setpoint newer than 0.5 s. With no
  setpoint for COM_OF_LOSS_T the vehicle holds (AUTO.LOITER) and after COM_FAIL_ACT_T takes the
  COM_OBL_RC_ACT action (0-2 and 5 keep holding: the simulator has no RC for Position, Altitude
  or Manual; 3 Return, 4 Land, 6 Terminate, 7 Disarm). It never re-enters OFFBOARD by itself.
* Land detector (PX4 MulticopterLandDetector, simplified): ground contact = no vertical motion
  (|vz| < LNDMC_Z_VEL_MAX), no horizontal motion (< LNDMC_XY_VEL_MAX) and a descent commanded or
  thrust below 0.6 hover; maybe landed = ground contact with thrust at most
  MPC_THR_MIN + 0.3 (MPC_THR_HOVER - MPC_THR_MIN); landed = maybe landed for LNDMC_TRIG_TIME.
* Auto-disarm COM_DISARM_LAND s after landing, COM_DISARM_PRFLT s after arming if it never took
  off.
* Armed on the ground in a position mode, the motors idle until the setpoint asks to climb
  (PX4's take-off handling).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

from vehicle_sim.params import ParamStore

__all__ = [
    "MavResult",
    "Reply",
    "OffboardSetpoint",
    "AttitudeSetpoint",
    "FlightSetpoint",
    "VehicleState",
    "Commander",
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
    "SEVERITY_WARNING",
    "SEVERITY_INFO",
]

# PX4 custom main modes and AUTO sub modes.
MAIN_MODE_MANUAL = 1
MAIN_MODE_ALTCTL = 2
MAIN_MODE_POSCTL = 3
MAIN_MODE_AUTO = 4
MAIN_MODE_ACRO = 5
MAIN_MODE_OFFBOARD = 6
MAIN_MODE_STABILIZED = 7
SUB_MODE_AUTO_READY = 1
SUB_MODE_AUTO_TAKEOFF = 2
SUB_MODE_AUTO_LOITER = 3
SUB_MODE_AUTO_MISSION = 4
SUB_MODE_AUTO_RTL = 5
SUB_MODE_AUTO_LAND = 6

MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4

SEVERITY_CRITICAL = 2
SEVERITY_ERROR = 3
SEVERITY_WARNING = 4
SEVERITY_INFO = 6

_MODE_FLAG_CUSTOM = 1
_MODE_FLAG_AUTO = 4
_MODE_FLAG_GUIDED = 8
_MODE_FLAG_STABILIZE = 16
_MODE_FLAG_MANUAL = 64
_MODE_FLAG_ARMED = 128

_NAN = float("nan")
_OFFBOARD_FRESH_S = 0.5
_SETPOINT_PERIOD_S = 0.02  # setpoint() is called at the 50 Hz position-loop rate
ESTIMATOR_READY_S = 1.0  # default sim time before the estimator is ready (PX4: EKF2 alignment)
_TAKEOFF_MIN_ALT_QUIET_M = 0.1  # PX4 raises a take-off altitude this close to the minimum silently

_MODE_NAMES = {
    (MAIN_MODE_MANUAL, 0): "MANUAL",
    (MAIN_MODE_ALTCTL, 0): "ALTCTL",
    (MAIN_MODE_POSCTL, 0): "POSCTL",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_READY): "AUTO.READY",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_TAKEOFF): "AUTO.TAKEOFF",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_LOITER): "AUTO.LOITER",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_MISSION): "AUTO.MISSION",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_RTL): "AUTO.RTL",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_LAND): "AUTO.LAND",
    (MAIN_MODE_ACRO, 0): "ACRO",
    (MAIN_MODE_OFFBOARD, 0): "OFFBOARD",
    (MAIN_MODE_STABILIZED, 0): "STABILIZED",
}
# PX4's nav_state_names, used in "Switching to %s is currently not available".
_PX4_NAV_NAMES = {
    (MAIN_MODE_MANUAL, 0): "Manual",
    (MAIN_MODE_ALTCTL, 0): "Altitude",
    (MAIN_MODE_POSCTL, 0): "Position",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_TAKEOFF): "Takeoff",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_LOITER): "Hold",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_MISSION): "Mission",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_RTL): "Return",
    (MAIN_MODE_AUTO, SUB_MODE_AUTO_LAND): "Land",
    (MAIN_MODE_ACRO, 0): "Acro",
    (MAIN_MODE_OFFBOARD, 0): "Offboard",
    (MAIN_MODE_STABILIZED, 0): "Stabilized",
}
_MANUAL_MODES = (MAIN_MODE_MANUAL, MAIN_MODE_ALTCTL, MAIN_MODE_POSCTL, MAIN_MODE_ACRO,
                 MAIN_MODE_STABILIZED)


class MavResult(IntEnum):
    """MAV_RESULT of a COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


@dataclass
class Reply:
    """The answer to a command: its MAV_RESULT and the STATUSTEXTs PX4 would send with it.

    statustexts: (MAV_SEVERITY, text) pairs, text in PX4's words.
    """

    result: MavResult
    statustexts: list[tuple[int, str]] = field(default_factory=list)


@dataclass
class OffboardSetpoint:
    """A SET_POSITION_TARGET_LOCAL_NED setpoint in LOCAL_NED, with PX4's semantics.

    Each of position_ned [m], velocity_ned [m/s], acceleration_ned [m/s^2] is None (ignored) or a
    3-tuple whose items are floats or None (that axis ignored, as a type_mask bit). yaw_rad and
    yaw_rate_rad_s are None when ignored (both None: hold the current heading). Position with
    velocity and/or acceleration: those are feed-forwards. Non-finite numbers are refused.
    """

    position_ned: tuple | None = None
    velocity_ned: tuple | None = None
    acceleration_ned: tuple | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None


@dataclass
class AttitudeSetpoint:
    """A SET_ATTITUDE_TARGET setpoint.

    quaternion_wxyz: attitude of body FRD in NED, or None (ignored). body_rates_frd: (p, q, r)
    [rad/s] or None; an item may be None (that rate ignored). thrust: collective thrust 0..1.
    """

    quaternion_wxyz: tuple | None = None
    body_rates_frd: tuple | None = None
    thrust: float = 0.0


@dataclass
class FlightSetpoint:
    """What the commander asks of the controllers (internal to the simulator).

    kind: 'off' (motors stopped), 'idle' (armed on the ground, motors at idle), 'position'
    (pos/vel/acc NED with NaN = uncontrolled, yaw/yawspeed NaN = uncontrolled, velocity limits),
    'attitude' (q_d or None, rates with NaN items or None, thrust).
    """

    kind: str = "off"
    pos: tuple = (_NAN, _NAN, _NAN)
    vel: tuple = (_NAN, _NAN, _NAN)
    acc: tuple = (_NAN, _NAN, _NAN)
    yaw: float = _NAN
    yawspeed: float = _NAN
    vel_max_xy: float | None = None
    vel_max_up: float | None = None
    vel_max_dn: float | None = None
    q_d: tuple | None = None
    rates: tuple | None = None
    thrust: float = 0.0


@dataclass
class VehicleState:
    """What the commander sees of the vehicle at each update (estimate, not truth)."""

    time_s: float
    position_ned: tuple
    velocity_ned: tuple
    yaw_rad: float
    thrust: float  # collective thrust setpoint of the last control step [0..1]
    battery_remaining: float


def _finite_vec(name: str, v: tuple | None, n: int, allow_none_items: bool = True) -> tuple:
    """Validate an optional vector; returns a tuple with NaN for ignored items."""
    if v is None:
        return (_NAN,) * n
    try:
        items = list(v)
    except TypeError:
        raise ValueError(f"{name}: expected {n} numbers, got {v!r}") from None
    if len(items) != n:
        raise ValueError(f"{name}: expected {n} numbers, got {len(items)}")
    out = []
    for i, x in enumerate(items):
        if x is None and allow_none_items:
            out.append(_NAN)
            continue
        try:
            f = float(x)
        except (TypeError, ValueError):
            raise ValueError(f"{name}[{i}]: not a number ({x!r})") from None
        if not math.isfinite(f):
            raise ValueError(f"{name}[{i}]: non-finite value {x!r}")
        out.append(f)
    return tuple(out)


def _finite_scalar(name: str, x: float | None) -> float:
    if x is None:
        return _NAN
    try:
        f = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not a number ({x!r})") from None
    if not math.isfinite(f):
        raise ValueError(f"{name}: non-finite value {x!r}")
    return f


class Commander:
    """PX4's commander state machine (see the module docstring). Constructed by VehicleSim.

    Args:
        params: the parameter store (read live).
        time_fn: returns the current sim time [s].

    Attributes:
        armed, main_mode, sub_mode (PX4 custom modes), custom_mode (main << 16 | sub << 24),
        base_mode (MAV_MODE_FLAG bits as PX4 sets them), system_status (MAV_STATE),
        landed_state (MAV_LANDED_STATE), mode_name ("OFFBOARD", "AUTO.LOITER", ...),
        landed, maybe_landed, ground_contact (land detector), in_failsafe.
    """

    def __init__(self, params: ParamStore, time_fn: Callable[[], float], *,
                 estimator_ready_s: float = ESTIMATOR_READY_S) -> None:
        self.params = params
        self._time = time_fn
        self.estimator_ready_s = float(estimator_ready_s)
        self.armed = False
        self.main_mode = MAIN_MODE_AUTO
        self.sub_mode = SUB_MODE_AUTO_LOITER
        self.landed = True
        self.maybe_landed = True
        self.ground_contact = True
        self.in_failsafe = False
        self.have_taken_off = False
        self.home_ned: tuple[float, float, float] | None = None
        self._texts: list[tuple[int, str]] = []
        self._state: VehicleState | None = None
        self._arm_time = -math.inf
        self._landed_since = 0.0
        self._gc_since: float | None = None
        self._ml_since: float | None = None
        self._offboard_sp: OffboardSetpoint | AttitudeSetpoint | None = None
        self._offboard_pos = (_NAN, _NAN, _NAN)
        self._offboard_vel = (_NAN, _NAN, _NAN)
        self._offboard_acc = (_NAN, _NAN, _NAN)
        self._offboard_yaw = _NAN
        self._offboard_yawspeed = _NAN
        self._offboard_att: tuple | None = None
        self._last_sp_time = -math.inf
        self._failsafe_since = -math.inf
        self._failsafe_action_taken = False
        self._hold_pos: tuple | None = None
        self._hold_yaw = _NAN
        self._task_target: tuple | None = None
        self._rtl_phase = 0
        self._yaw_sp = _NAN
        self._offboard_yaw_hold = _NAN
        self._takeoff_alt = params.get("MIS_TAKEOFF_ALT")
        self._terminated = False

    # ------------------------------------------------------------------ status
    @property
    def custom_mode(self) -> int:
        """PX4 custom_mode of HEARTBEAT: main_mode << 16 | sub_mode << 24."""
        return (self.main_mode << 16) | (self.sub_mode << 24)

    @property
    def base_mode(self) -> int:
        """HEARTBEAT base_mode (MAV_MODE_FLAG bits) as PX4 sets them (armed OFFBOARD = 145,
        armed AUTO.* = 157, disarmed AUTO.LOITER = 29)."""
        m = _MODE_FLAG_CUSTOM
        if self.armed:
            m |= _MODE_FLAG_ARMED
        mm = self.main_mode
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

    @property
    def mode_name(self) -> str:
        """PX4's mode name, e.g. "OFFBOARD", "AUTO.LOITER"."""
        sub = self.sub_mode if self.main_mode == MAIN_MODE_AUTO else 0
        return _MODE_NAMES.get((self.main_mode, sub), f"{self.main_mode}.{self.sub_mode}")

    @property
    def system_status(self) -> int:
        """MAV_STATE: STANDBY disarmed, ACTIVE armed, CRITICAL armed in failsafe."""
        if not self.armed:
            return MAV_STATE_STANDBY
        return MAV_STATE_CRITICAL if self.in_failsafe else MAV_STATE_ACTIVE

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE as PX4's EXTENDED_SYS_STATE stream reports it."""
        if self.landed or not self.armed:
            return MAV_LANDED_STATE_ON_GROUND
        if self.main_mode == MAIN_MODE_AUTO and self.sub_mode == SUB_MODE_AUTO_TAKEOFF:
            return MAV_LANDED_STATE_TAKEOFF
        if self.main_mode == MAIN_MODE_AUTO and (
            self.sub_mode == SUB_MODE_AUTO_LAND
            or (self.sub_mode == SUB_MODE_AUTO_RTL and self._rtl_phase == 2)
        ):
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    @property
    def offboard_signal_fresh(self) -> bool:
        """True if a valid offboard setpoint arrived within the last 0.5 s."""
        return (self._time() - self._last_sp_time) <= _OFFBOARD_FRESH_S

    @property
    def last_setpoint_time_s(self) -> float:
        """Sim time [s] of the last valid offboard setpoint (-inf if none)."""
        return self._last_sp_time

    def drain_statustexts(self) -> list[tuple[int, str]]:
        """Return and forget the asynchronous STATUSTEXTs (failsafe, landing detected, ...)."""
        out, self._texts = self._texts, []
        return out

    def _say(self, severity: int, text: str) -> tuple[int, str]:
        """Queue an asynchronous STATUSTEXT (drained by drain_statustexts)."""
        self._texts.append((severity, text))
        return (severity, text)

    @staticmethod
    def _t(severity: int, text: str) -> tuple[int, str]:
        """A STATUSTEXT that goes with a command's Reply (not queued)."""
        return (severity, text)

    # ---------------------------------------------------------------- checks
    def preflight_failures(self) -> list[str]:
        """The failing preflight checks for arming in the current mode (empty: can arm)."""
        fails: list[str] = []
        now = self._time()
        if now < self.estimator_ready_s:
            fails.append("Preflight Fail: ekf2 not ready (attitude estimate invalid)")
        st = self._state
        if st is not None and st.battery_remaining < self.params.get("COM_ARM_BAT_MIN"):
            fails.append("Preflight Fail: low battery")
        mode_fail = self._mode_requirement_failure(self.main_mode, self.sub_mode)
        if mode_fail:
            fails.append(mode_fail)
        return fails

    def _mode_requirement_failure(self, main: int, sub: int) -> str | None:
        if main == MAIN_MODE_OFFBOARD and not self.offboard_signal_fresh:
            return "No offboard signal"
        if main in _MANUAL_MODES:
            return "No manual control input"
        if main == MAIN_MODE_AUTO and sub == SUB_MODE_AUTO_MISSION:
            return "No valid mission available"
        return None

    # -------------------------------------------------------------- commands
    def arm(self, force: bool = False) -> Reply:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1. force (param2 = 21196) still runs the
        preflight checks for a command from MAVLink, as current PX4. TEMPORARILY_REJECTED with
        "Arming denied: ..." on failure; ACCEPTED (no change) if already armed."""
        del force
        if self.armed:
            return Reply(MavResult.ACCEPTED)
        fails = self.preflight_failures()
        if fails:
            texts = [self._t(SEVERITY_CRITICAL, f) for f in fails]
            texts.append(self._t(SEVERITY_CRITICAL,
                                   "Arming denied: Resolve system health failures first"))
            return Reply(MavResult.TEMPORARILY_REJECTED, texts)
        self.armed = True
        self._terminated = False
        self.have_taken_off = False
        self._arm_time = self._time()
        self._landed_since = self._arm_time
        st = self._state
        if st is not None:
            self.home_ned = tuple(st.position_ned)  # type: ignore[assignment]
        self.in_failsafe = False
        self._failsafe_action_taken = False
        self._enter_mode(self.main_mode, self.sub_mode)
        return Reply(MavResult.ACCEPTED, [self._t(SEVERITY_INFO, "Armed by external command")])

    def disarm(self, force: bool = False) -> Reply:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 0. Refused in the air unless forced."""
        if not self.armed:
            return Reply(MavResult.ACCEPTED)
        if not force and not (self.landed or self.maybe_landed):
            return Reply(MavResult.TEMPORARILY_REJECTED,
                         [self._t(SEVERITY_CRITICAL, "Disarming denied: not landed")])
        return Reply(MavResult.ACCEPTED, [self._disarm("external command", queue=False)])

    def _disarm(self, reason: str, queue: bool = True) -> tuple[int, str]:
        self.armed = False
        self.have_taken_off = False
        self.in_failsafe = False
        if self.main_mode == MAIN_MODE_AUTO and self.sub_mode in (
            SUB_MODE_AUTO_TAKEOFF, SUB_MODE_AUTO_LAND, SUB_MODE_AUTO_RTL
        ):
            self.main_mode, self.sub_mode = MAIN_MODE_AUTO, SUB_MODE_AUTO_LOITER
        text = (SEVERITY_INFO, f"Disarmed by {reason}")
        if queue:
            self._texts.append(text)
        return text

    def takeoff(self, altitude_m: float | None = None) -> Reply:
        """MAV_CMD_NAV_TAKEOFF: climb to altitude_m [m] above home (the MAVLink server turns
        PX4's AMSL param7 into it). Accepted disarmed too (the vehicle climbs once armed), as PX4.

        Never refused for its altitude: PX4's rule (navigator takeoff.cpp) takes home +
        MIS_TAKEOFF_ALT as the minimum. None, NaN or not a number: the minimum, with the info
        "Using minimum takeoff altitude: %.2f m" (MIS_TAKEOFF_ALT); below the minimum: raised to
        it, with that text as critical when the request was more than 0.1 m too low (PX4 says
        nothing within 10 cm). Already higher than the altitude: the vehicle keeps its own
        ("Already higher than takeoff altitude", critical, when the mode is entered).
        """
        min_alt = self.params.get("MIS_TAKEOFF_ALT")
        minimum_text = f"Using minimum takeoff altitude: {min_alt:.2f} m"
        try:
            a = float(altitude_m) if altitude_m is not None else _NAN
        except (TypeError, ValueError):
            a = _NAN
        texts: list[tuple[int, str]] = []
        if not math.isfinite(a):
            alt = min_alt
            texts.append(self._t(SEVERITY_INFO, minimum_text))
        elif a < min_alt:
            alt = min_alt
            if a < min_alt - _TAKEOFF_MIN_ALT_QUIET_M:
                texts.append(self._t(SEVERITY_CRITICAL, minimum_text))
        else:
            alt = a
        self._takeoff_alt = alt
        reply = self._switch(MAIN_MODE_AUTO, SUB_MODE_AUTO_TAKEOFF, reject_text=True)
        if reply.result == MavResult.ACCEPTED:
            reply.statustexts[:0] = texts
        return reply

    def land(self) -> Reply:
        """MAV_CMD_NAV_LAND: AUTO.LAND at the current position."""
        reply = self._switch(MAIN_MODE_AUTO, SUB_MODE_AUTO_LAND, reject_text=True)
        if reply.result == MavResult.ACCEPTED:
            reply.statustexts.append(self._t(SEVERITY_INFO, "Landing at current position"))
        return reply

    def return_to_launch(self) -> Reply:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH: AUTO.RTL."""
        reply = self._switch(MAIN_MODE_AUTO, SUB_MODE_AUTO_RTL, reject_text=True)
        if reply.result == MavResult.ACCEPTED:
            reply.statustexts.append(self._t(SEVERITY_INFO, "Returning to launch"))
        return reply

    def set_mode(self, main_mode: int, sub_mode: int) -> Reply:
        """DO_SET_MODE / SET_MODE with PX4 custom main and sub mode (AUTO sub 0 = MISSION).
        TEMPORARILY_REJECTED with PX4's text when the mode cannot run."""
        try:
            main, sub = int(main_mode), int(sub_mode)
        except (TypeError, ValueError):
            return Reply(MavResult.DENIED, [self._t(
                SEVERITY_CRITICAL, f"Unsupported mode: main {main_mode!r} sub {sub_mode!r}")])
        if main == MAIN_MODE_AUTO:
            if sub == 0:
                sub = SUB_MODE_AUTO_MISSION
            if (main, sub) not in _MODE_NAMES or sub == SUB_MODE_AUTO_READY:
                return Reply(MavResult.TEMPORARILY_REJECTED,
                             [self._t(SEVERITY_CRITICAL, "Unsupported auto mode")])
            if sub == SUB_MODE_AUTO_TAKEOFF:  # PX4: no take-off altitude, the minimum
                return self.takeoff(None)
        elif (main, 0) in _MODE_NAMES:
            sub = 0
        else:
            return Reply(MavResult.TEMPORARILY_REJECTED, [self._t(
                SEVERITY_CRITICAL, f"Unsupported mode: main {main} sub {sub}")])
        return self._switch(main, sub, reject_text=True)

    def _switch(self, main: int, sub: int, reject_text: bool) -> Reply:
        fail = self._mode_requirement_failure(main, sub)
        if fail is not None:
            texts = []
            if reject_text:
                name = _PX4_NAV_NAMES.get((main, sub), self.mode_name)
                texts.append(self._t(SEVERITY_CRITICAL,
                                       f"Switching to {name} is currently not available"))
            texts.append(self._t(SEVERITY_ERROR, fail))
            return Reply(MavResult.TEMPORARILY_REJECTED, texts)
        self.in_failsafe = False
        self._failsafe_action_taken = False
        self._enter_mode(main, sub)
        return Reply(MavResult.ACCEPTED)

    def _enter_mode(self, main: int, sub: int) -> None:
        """Switch mode and initialise the flight task from the current estimate."""
        self.main_mode, self.sub_mode = main, sub
        st = self._state
        if st is None:
            return
        pos, yaw = st.position_ned, st.yaw_rad
        self._hold_pos = tuple(pos)
        self._hold_yaw = yaw
        self._yaw_sp = yaw
        if main == MAIN_MODE_AUTO and sub == SUB_MODE_AUTO_TAKEOFF:
            home_z = self.home_ned[2] if self.home_ned is not None else pos[2]
            alt = self._takeoff_alt
            target_z = home_z - alt
            if target_z > pos[2] and not self.landed:
                self._say(SEVERITY_CRITICAL, "Already higher than takeoff altitude")
                target_z = pos[2]
            self._task_target = (pos[0], pos[1], target_z)
        elif main == MAIN_MODE_AUTO and sub == SUB_MODE_AUTO_RTL:
            self._rtl_phase = 0
            home_z = self.home_ned[2] if self.home_ned is not None else pos[2]
            self._task_target = (pos[0], pos[1],
                                 min(pos[2], home_z - self.params.get("RTL_RETURN_ALT")))
        elif main == MAIN_MODE_OFFBOARD:
            self._offboard_yaw_hold = yaw

    def offboard_setpoint(self, sp: OffboardSetpoint | AttitudeSetpoint) -> Reply:
        """Store an offboard setpoint (it is also the proof of life for OFFBOARD).

        DENIED with a STATUSTEXT naming the field for non-finite numbers, a wrong vector length,
        a zero quaternion or a thrust outside [0, 1]; a refused setpoint changes nothing.
        """
        try:
            if isinstance(sp, OffboardSetpoint):
                pos = _finite_vec("position_ned", sp.position_ned, 3)
                vel = _finite_vec("velocity_ned", sp.velocity_ned, 3)
                acc = _finite_vec("acceleration_ned", sp.acceleration_ned, 3)
                yaw = _finite_scalar("yaw_rad", sp.yaw_rad)
                yawspeed = _finite_scalar("yaw_rate_rad_s", sp.yaw_rate_rad_s)
                if all(x != x for x in pos + vel + acc):
                    raise ValueError("no position, velocity or acceleration component set")
                self._offboard_pos, self._offboard_vel, self._offboard_acc = pos, vel, acc
                self._offboard_yaw, self._offboard_yawspeed = yaw, yawspeed
                self._offboard_att = None
            elif isinstance(sp, AttitudeSetpoint):
                q = None
                if sp.quaternion_wxyz is not None:
                    qv = _finite_vec("quaternion_wxyz", sp.quaternion_wxyz, 4, False)
                    nq = math.sqrt(sum(x * x for x in qv))
                    if not 0.5 < nq < 1.5:
                        raise ValueError(f"quaternion_wxyz: norm {nq:.3g} is not ~1")
                    q = tuple(x / nq for x in qv)
                rates = None
                if sp.body_rates_frd is not None:
                    rates = _finite_vec("body_rates_frd", sp.body_rates_frd, 3)
                thrust = _finite_scalar("thrust", sp.thrust)
                if thrust != thrust:
                    raise ValueError("thrust: required")
                if not -1e-6 <= thrust <= 1.0 + 1e-6:
                    raise ValueError(f"thrust: {thrust:g} outside [0, 1]")
                if q is None and rates is None:
                    raise ValueError("neither quaternion_wxyz nor body_rates_frd set")
                self._offboard_att = (q, rates, min(max(thrust, 0.0), 1.0))
            else:
                raise ValueError(f"unsupported setpoint type {type(sp).__name__}")
        except ValueError as exc:
            return Reply(MavResult.DENIED,
                         [self._t(SEVERITY_WARNING, f"Offboard setpoint rejected: {exc}")])
        self._offboard_sp = sp
        self._last_sp_time = self._time()
        return Reply(MavResult.ACCEPTED)

    # ----------------------------------------------------------------- update
    def update(self, st: VehicleState) -> None:
        """Run the land detector, failsafes, auto-disarm and flight-task transitions (50 Hz)."""
        first = self._state is None
        self._state = st
        if first:
            self._enter_mode(self.main_mode, self.sub_mode)
        if self.home_ned is None and st.time_s >= self.estimator_ready_s:
            self.home_ned = tuple(st.position_ned)  # type: ignore[assignment]
        self._land_detector(st)
        if not self.armed:
            return
        now = st.time_s
        if not self.landed:
            self.have_taken_off = True
        # auto-disarm
        if self.landed:
            if self.have_taken_off:
                t_land = self.params.get("COM_DISARM_LAND")
                if t_land > 0 and now - self._landed_since >= t_land:
                    self._disarm("landing")
                    return
            else:
                t_pre = self.params.get("COM_DISARM_PRFLT")
                if t_pre > 0 and now - self._arm_time >= t_pre:
                    self._disarm("auto preflight disarming")
                    return
        # offboard loss
        if self.main_mode == MAIN_MODE_OFFBOARD and now - self._last_sp_time > self.params.get(
            "COM_OF_LOSS_T"
        ):
            self._say(SEVERITY_CRITICAL, "Failsafe activated: Offboard signal lost, Hold")
            self.in_failsafe = True
            self._failsafe_since = now
            self._failsafe_action_taken = False
            self._enter_mode(MAIN_MODE_AUTO, SUB_MODE_AUTO_LOITER)
        if self.in_failsafe and not self._failsafe_action_taken and (
            now - self._failsafe_since >= self.params.get("COM_FAIL_ACT_T")
        ):
            self._failsafe_action_taken = True
            self._failsafe_action(int(self.params.get("COM_OBL_RC_ACT")))
            if not self.armed:
                return
        # flight-task transitions
        if self.main_mode == MAIN_MODE_AUTO and self.sub_mode == SUB_MODE_AUTO_TAKEOFF:
            tgt = self._task_target
            if tgt is not None and not self.landed and abs(st.position_ned[2] - tgt[2]) < min(
                self.params.get("NAV_MC_ALT_RAD"), 0.3
            ):
                self.main_mode, self.sub_mode = MAIN_MODE_AUTO, SUB_MODE_AUTO_LOITER
                self._hold_pos = tgt
        if self.main_mode == MAIN_MODE_AUTO and self.sub_mode == SUB_MODE_AUTO_RTL:
            self._rtl_update(st)

    def _failsafe_action(self, action: int) -> None:
        if action == 3:
            self._say(SEVERITY_CRITICAL, "Failsafe: Return")
            self._enter_mode(MAIN_MODE_AUTO, SUB_MODE_AUTO_RTL)
        elif action == 4:
            self._say(SEVERITY_CRITICAL, "Failsafe: Land")
            self._enter_mode(MAIN_MODE_AUTO, SUB_MODE_AUTO_LAND)
        elif action == 6:
            self._say(SEVERITY_CRITICAL, "Failsafe: Terminate")
            self._terminated = True
            self._disarm("failsafe")
        elif action == 7:
            self._say(SEVERITY_CRITICAL, "Failsafe: Disarm")
            self._disarm("failsafe")
        else:  # 0 Position, 1 Altitude, 2 Manual need RC (none here), 5 Hold: keep holding
            self._say(SEVERITY_CRITICAL, "Failsafe: Hold")

    def _rtl_update(self, st: VehicleState) -> None:
        """AUTO.RTL phases: 0 climb to the return altitude, 1 fly above home, 2 land."""
        home = self.home_ned or st.position_ned
        pos = st.position_ned
        tgt = self._task_target or (pos[0], pos[1], pos[2])
        if self._rtl_phase == 0 and abs(pos[2] - tgt[2]) < 0.5:
            self._rtl_phase = 1
            self._task_target = (home[0], home[1], tgt[2])
        elif self._rtl_phase == 1 and math.hypot(pos[0] - home[0], pos[1] - home[1]) < 0.5:
            self._rtl_phase = 2
            self._hold_pos = (home[0], home[1], pos[2])

    def _land_detector(self, st: VehicleState) -> None:
        p = self.params
        now = st.time_s
        if not self.armed:
            self.landed = self.maybe_landed = self.ground_contact = True
            self._gc_since = self._ml_since = None
            self._landed_since = now
            return
        vx, vy, vz = st.velocity_ned
        hover = p.get("MPC_THR_HOVER")
        thr_min = p.get("MPC_THR_MIN")
        low_thrust = st.thrust <= thr_min + (hover - thr_min) * 0.3
        descending = self._descent_commanded()
        still = abs(vz) < p.get("LNDMC_Z_VEL_MAX") and math.hypot(vx, vy) < p.get(
            "LNDMC_XY_VEL_MAX")
        gc = still and (descending or st.thrust < 0.6 * hover)
        self._gc_since = (self._gc_since if self._gc_since is not None else now) if gc else None
        self.ground_contact = gc and now - self._gc_since >= 0.35
        ml = self.ground_contact and low_thrust
        self._ml_since = (self._ml_since if self._ml_since is not None else now) if ml else None
        self.maybe_landed = ml and now - self._ml_since >= 0.25
        was = self.landed
        if self.landed:
            # take-off detected as soon as thrust leaves idle (PX4: not maybe-landed any more)
            self.landed = not (st.thrust > thr_min + (hover - thr_min) * 0.3 or abs(vz) > 0.5)
        else:
            self.landed = self.maybe_landed and now - self._ml_since >= p.get(
                "LNDMC_TRIG_TIME") - 0.25
        if self.landed and not was:
            self._landed_since = now
            if self.have_taken_off:
                self._say(SEVERITY_INFO, "Landing detected")
        elif was and not self.landed:
            self._gc_since = self._ml_since = None
            self.maybe_landed = self.ground_contact = False

    def _descent_commanded(self) -> bool:
        if self.main_mode == MAIN_MODE_AUTO and self.sub_mode == SUB_MODE_AUTO_LAND:
            return True
        if self.main_mode == MAIN_MODE_AUTO and self.sub_mode == SUB_MODE_AUTO_RTL:
            return self._rtl_phase == 2
        if self.main_mode == MAIN_MODE_OFFBOARD and self._offboard_att is None:
            vz = self._offboard_vel[2]
            if vz == vz and vz > 0.1:
                return True
            st = self._state
            pz = self._offboard_pos[2]
            return st is not None and pz == pz and pz > st.position_ned[2] + 0.1
        return False

    # -------------------------------------------------------------- setpoint
    def setpoint(self, st: VehicleState) -> FlightSetpoint:
        """The controllers' setpoint for the current mode (called at the position-loop rate)."""
        if not self.armed:
            return FlightSetpoint(kind="off")
        p = self.params
        mm, sm = self.main_mode, self.sub_mode
        if mm == MAIN_MODE_OFFBOARD and self._offboard_att is not None:
            q, rates, thrust = self._offboard_att
            return FlightSetpoint(kind="attitude", q_d=q, rates=rates, thrust=thrust)
        if mm == MAIN_MODE_OFFBOARD:
            yaw = self._offboard_yaw
            yawspeed = self._offboard_yawspeed
            if yaw != yaw:
                if yawspeed == yawspeed:
                    # integrate the yaw setpoint from the commanded rate
                    base = self._yaw_sp if self._yaw_sp == self._yaw_sp else st.yaw_rad
                    yaw = base + yawspeed * _SETPOINT_PERIOD_S
                    yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
                else:
                    yaw = self._offboard_yaw_hold if self._offboard_yaw_hold == \
                        self._offboard_yaw_hold else st.yaw_rad
            self._yaw_sp = yaw
            sp = FlightSetpoint(kind="position", pos=self._offboard_pos, vel=self._offboard_vel,
                                acc=self._offboard_acc, yaw=yaw, yawspeed=yawspeed)
        elif mm == MAIN_MODE_AUTO and sm == SUB_MODE_AUTO_TAKEOFF:
            tgt = self._task_target or st.position_ned
            sp = FlightSetpoint(kind="position", pos=tuple(tgt), yaw=self._hold_yaw,
                                vel_max_up=p.get("MPC_TKO_SPEED"))
        elif mm == MAIN_MODE_AUTO and (sm == SUB_MODE_AUTO_LAND or (
                sm == SUB_MODE_AUTO_RTL and self._rtl_phase == 2)):
            hold = self._hold_pos or st.position_ned
            home_z = self.home_ned[2] if self.home_ned is not None else 0.0
            height = home_z - st.position_ned[2]
            alt1, alt2 = p.get("MPC_LAND_ALT1"), p.get("MPC_LAND_ALT2")
            v_fast, v_land = p.get("MPC_Z_VEL_MAX_DN"), p.get("MPC_LAND_SPEED")
            if height >= alt1:
                vz = v_fast
            elif height <= alt2 or alt1 <= alt2:
                vz = v_land
            else:
                vz = v_land + (v_fast - v_land) * (height - alt2) / (alt1 - alt2)
            sp = FlightSetpoint(kind="position", pos=(hold[0], hold[1], _NAN),
                                vel=(_NAN, _NAN, vz), yaw=self._hold_yaw)
        elif mm == MAIN_MODE_AUTO and sm == SUB_MODE_AUTO_RTL:
            tgt = self._task_target or st.position_ned
            sp = FlightSetpoint(kind="position", pos=tuple(tgt), yaw=self._hold_yaw,
                                vel_max_xy=p.get("MPC_XY_CRUISE"))
        else:  # AUTO.LOITER and anything else: hold
            hold = self._hold_pos or st.position_ned
            sp = FlightSetpoint(kind="position", pos=tuple(hold), yaw=self._hold_yaw)
        if self.landed and not self._wants_takeoff(sp, st):
            return FlightSetpoint(kind="idle")
        return sp

    @staticmethod
    def _wants_takeoff(sp: FlightSetpoint, st: VehicleState) -> bool:
        pz, vz, az = sp.pos[2], sp.vel[2], sp.acc[2]
        if pz == pz and pz < st.position_ned[2] - 0.2:
            return True
        if vz == vz and vz < -0.3:
            return True
        return az == az and az < -0.5

    @property
    def terminated(self) -> bool:
        """True after a flight termination (motors stay off until re-armed)."""
        return self._terminated
