"""The commander: arming, mode switching, offboard and its failsafe (PX4 ``commander``).

It owns the vehicle's state machine and runs the pieces PX4 splits into modules:
:mod:`~vehicle_sim.commander.arming_checks` (HealthAndArmingChecks),
:mod:`~vehicle_sim.commander.navigator` (the AUTO modes' flight tasks) and
:mod:`~vehicle_sim.commander.land_detector` (land_detector), with the mode table of
:mod:`~vehicle_sim.commander.modes`. Numbers are PX4's (custom modes, MAV_RESULT, MAV_STATE,
MAV_LANDED_STATE), and so are the STATUSTEXT words (PX4-Autopilot's Commander.cpp: "Arming denied:
Resolve system health failures first", "Disarming denied: not landed", "Armed by external
command", "Disarmed by landing", "Switching to Offboard is currently not available", "Landing at
current position", ...).

State machine:

* disarmed -> armed by :meth:`Commander.arm` when the preflight checks pass (estimator ready,
  battery above COM_ARM_BAT_MIN, the current mode can run: OFFBOARD needs a fresh setpoint).
  Home is set at arming. Forced arming still runs the checks (current PX4, MAVLink source).
* AUTO.TAKEOFF climbs to MIS_TAKEOFF_ALT (or the commanded altitude) above home, then AUTO.LOITER
  holds the take-off point. As PX4, a NAV_TAKEOFF altitude that is missing or below home +
  MIS_TAKEOFF_ALT is raised to it ("Using minimum takeoff altitude: 2.50 m"), never refused; a
  vehicle already higher keeps its altitude ("Already higher than takeoff altitude").
* AUTO.LOITER, AUTO.LAND and AUTO.RTL: see :mod:`vehicle_sim.commander.navigator`.
* OFFBOARD flies the latest setpoint; it is entered only with a setpoint newer than 0.5 s. With no
  setpoint for COM_OF_LOSS_T the vehicle holds (AUTO.LOITER) and after COM_FAIL_ACT_T takes the
  COM_OBL_RC_ACT action (0-2 and 5 keep holding: the simulator has no RC for Position, Altitude
  or Manual; 3 Return, 4 Land, 6 Terminate, 7 Disarm). It never re-enters OFFBOARD by itself.
* Auto-disarm COM_DISARM_LAND s after landing, COM_DISARM_PRFLT s after arming if it never took
  off.
* Armed on the ground in a position mode, the motors idle until the setpoint asks to climb
  (PX4's take-off handling).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from vehicle_sim.commander import arming_checks
from vehicle_sim.commander.interface import (
    NAN,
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
    finite_scalar,
    finite_vec,
)
from vehicle_sim.commander.land_detector import LandDetector
from vehicle_sim.commander.modes import (
    MAIN_MODE_AUTO,
    MAIN_MODE_OFFBOARD,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    PX4_NAV_NAMES,
    SIM_MODE_NAMES,
    SUB_MODE_AUTO_LAND,
    SUB_MODE_AUTO_LOITER,
    SUB_MODE_AUTO_MISSION,
    SUB_MODE_AUTO_READY,
    SUB_MODE_AUTO_RTL,
    SUB_MODE_AUTO_TAKEOFF,
    base_mode_flags,
)
from vehicle_sim.commander.modes import custom_mode as _custom_mode
from vehicle_sim.commander.modes import mode_name as _mode_name
from vehicle_sim.commander.navigator import Navigator
from vehicle_sim.params import ParamStore

__all__ = ["Commander", "ESTIMATOR_READY_S"]

_OFFBOARD_FRESH_S = 0.5
_SETPOINT_PERIOD_S = 0.02  # setpoint() is called at the 50 Hz position-loop rate
ESTIMATOR_READY_S = 1.0  # default sim time before the estimator is ready (PX4: EKF2 alignment)
_TAKEOFF_MIN_ALT_QUIET_M = 0.1  # PX4 raises a take-off altitude this close to the minimum silently


class Commander:
    """PX4's commander state machine (see the module docstring). Constructed by VehicleSim.

    Args:
        params: the parameter store (read live).
        time_fn: returns the current sim time [s].

    Attributes:
        armed, main_mode, sub_mode (PX4 custom modes), custom_mode (main << 16 | sub << 24),
        base_mode (MAV_MODE_FLAG bits as PX4 sets them), system_status (MAV_STATE),
        landed_state (MAV_LANDED_STATE), mode_name ("OFFBOARD", "AUTO.LOITER", ...),
        landed, maybe_landed, ground_contact (land detector), in_failsafe;
        navigator (:class:`Navigator`), land_detector (:class:`LandDetector`).
    """

    def __init__(self, params: ParamStore, time_fn: Callable[[], float], *,
                 estimator_ready_s: float = ESTIMATOR_READY_S) -> None:
        self.params = params
        self._time = time_fn
        self.estimator_ready_s = float(estimator_ready_s)
        self.armed = False
        self.main_mode = MAIN_MODE_AUTO
        self.sub_mode = SUB_MODE_AUTO_LOITER
        self.navigator = Navigator(params)
        self.land_detector = LandDetector(params)
        self.in_failsafe = False
        self.have_taken_off = False
        self.home_ned: tuple[float, float, float] | None = None
        self._texts: list[tuple[int, str]] = []
        self._state: VehicleState | None = None
        self._arm_time = -math.inf
        self._offboard_sp: OffboardSetpoint | AttitudeSetpoint | None = None
        self._offboard_pos = (NAN, NAN, NAN)
        self._offboard_vel = (NAN, NAN, NAN)
        self._offboard_acc = (NAN, NAN, NAN)
        self._offboard_yaw = NAN
        self._offboard_yawspeed = NAN
        self._offboard_att: tuple | None = None
        self._last_sp_time = -math.inf
        self._failsafe_since = -math.inf
        self._failsafe_action_taken = False
        self._yaw_sp = NAN
        self._offboard_yaw_hold = NAN
        self._terminated = False

    # ------------------------------------------------------------------ status
    @property
    def landed(self) -> bool:
        """The land detector's verdict (True disarmed)."""
        return self.land_detector.landed

    @property
    def maybe_landed(self) -> bool:
        """The land detector's maybe-landed stage."""
        return self.land_detector.maybe_landed

    @property
    def ground_contact(self) -> bool:
        """The land detector's ground-contact stage."""
        return self.land_detector.ground_contact

    @property
    def custom_mode(self) -> int:
        """PX4 custom_mode of HEARTBEAT: main_mode << 16 | sub_mode << 24."""
        return _custom_mode(self.main_mode, self.sub_mode)

    @property
    def base_mode(self) -> int:
        """HEARTBEAT base_mode (MAV_MODE_FLAG bits) as PX4 sets them (armed OFFBOARD = 145,
        armed AUTO.* = 157, disarmed AUTO.LOITER = 29)."""
        return base_mode_flags(self.main_mode, self.armed)

    @property
    def mode_name(self) -> str:
        """PX4's mode name, e.g. "OFFBOARD", "AUTO.LOITER"."""
        return _mode_name(self.main_mode, self.sub_mode)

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
        if self.navigator.is_landing(self.main_mode, self.sub_mode):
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
        st = self._state
        return arming_checks.preflight_failures(
            time_s=self._time(),
            estimator_ready_s=self.estimator_ready_s,
            battery_remaining=None if st is None else st.battery_remaining,
            battery_min=self.params.get("COM_ARM_BAT_MIN"),
            mode_failure=self._mode_requirement_failure(self.main_mode, self.sub_mode),
        )

    def _mode_requirement_failure(self, main: int, sub: int) -> str | None:
        return arming_checks.mode_requirement_failure(main, sub, self.offboard_signal_fresh)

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
        self.land_detector.landed_since_s = self._arm_time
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
            a = float(altitude_m) if altitude_m is not None else NAN
        except (TypeError, ValueError):
            a = NAN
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
        self.navigator.takeoff_alt_m = alt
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
            if (main, sub) not in SIM_MODE_NAMES or sub == SUB_MODE_AUTO_READY:
                return Reply(MavResult.TEMPORARILY_REJECTED,
                             [self._t(SEVERITY_CRITICAL, "Unsupported auto mode")])
            if sub == SUB_MODE_AUTO_TAKEOFF:  # PX4: no take-off altitude, the minimum
                return self.takeoff(None)
        elif (main, 0) in SIM_MODE_NAMES:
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
                name = PX4_NAV_NAMES.get((main, sub), self.mode_name)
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
        for text in self.navigator.enter(main, sub, st, self.home_ned, self.landed):
            self._say(*text)
        self._yaw_sp = st.yaw_rad
        if main == MAIN_MODE_OFFBOARD:
            self._offboard_yaw_hold = st.yaw_rad

    def offboard_setpoint(self, sp: OffboardSetpoint | AttitudeSetpoint) -> Reply:
        """Store an offboard setpoint (it is also the proof of life for OFFBOARD).

        DENIED with a STATUSTEXT naming the field for non-finite numbers, a wrong vector length,
        a zero quaternion or a thrust outside [0, 1]; a refused setpoint changes nothing.
        """
        try:
            if isinstance(sp, OffboardSetpoint):
                pos = finite_vec("position_ned", sp.position_ned, 3)
                vel = finite_vec("velocity_ned", sp.velocity_ned, 3)
                acc = finite_vec("acceleration_ned", sp.acceleration_ned, 3)
                yaw = finite_scalar("yaw_rad", sp.yaw_rad)
                yawspeed = finite_scalar("yaw_rate_rad_s", sp.yaw_rate_rad_s)
                if all(x != x for x in pos + vel + acc):
                    raise SetpointError("no position, velocity or acceleration component set")
                self._offboard_pos, self._offboard_vel, self._offboard_acc = pos, vel, acc
                self._offboard_yaw, self._offboard_yawspeed = yaw, yawspeed
                self._offboard_att = None
            elif isinstance(sp, AttitudeSetpoint):
                q = None
                if sp.quaternion_wxyz is not None:
                    qv = finite_vec("quaternion_wxyz", sp.quaternion_wxyz, 4, False)
                    nq = math.sqrt(sum(x * x for x in qv))
                    if not 0.5 < nq < 1.5:
                        raise SetpointError(f"quaternion_wxyz: norm {nq:.3g} is not ~1")
                    q = tuple(x / nq for x in qv)
                rates = None
                if sp.body_rates_frd is not None:
                    rates = finite_vec("body_rates_frd", sp.body_rates_frd, 3)
                thrust = finite_scalar("thrust", sp.thrust)
                if thrust != thrust:
                    raise SetpointError("thrust: required")
                if not -1e-6 <= thrust <= 1.0 + 1e-6:
                    raise SetpointError(f"thrust: {thrust:g} outside [0, 1]")
                if q is None and rates is None:
                    raise SetpointError("neither quaternion_wxyz nor body_rates_frd set")
                self._offboard_att = (q, rates, min(max(thrust, 0.0), 1.0))
            else:
                raise SetpointError(f"unsupported setpoint type {type(sp).__name__}")
        except SetpointError as exc:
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
        if self.land_detector.update(st, armed=self.armed,
                                     descent_commanded=self._descent_commanded()):
            if self.have_taken_off:
                self._say(SEVERITY_INFO, "Landing detected")
        if not self.armed:
            return
        now = st.time_s
        if not self.landed:
            self.have_taken_off = True
        # auto-disarm
        if self.landed:
            if self.have_taken_off:
                t_land = self.params.get("COM_DISARM_LAND")
                if t_land > 0 and now - self.land_detector.landed_since_s >= t_land:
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
            if self.navigator.takeoff_reached(st, self.landed):
                self.main_mode, self.sub_mode = MAIN_MODE_AUTO, SUB_MODE_AUTO_LOITER
        if self.main_mode == MAIN_MODE_AUTO and self.sub_mode == SUB_MODE_AUTO_RTL:
            self.navigator.rtl_update(st, self.home_ned)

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

    def _descent_commanded(self) -> bool:
        """True if the current mode commands a descent (input of the land detector)."""
        if self.navigator.is_landing(self.main_mode, self.sub_mode):
            return True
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
        else:
            sp = self.navigator.setpoint(mm, sm, st, self.home_ned)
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
