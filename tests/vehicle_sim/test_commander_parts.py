"""The commander's parts as plain state machines fed an injected clock (PX4 tests its failsafe
the same way, ``commander/failsafe/failsafe_test.cpp``): the mode table against the shared one,
the land detector's stages and hold times, the navigator's take-off and RTL phases and speeds."""

from __future__ import annotations

import pytest

from aerial_interfaces import px4_modes
from vehicle_sim.commander.interface import SEVERITY_CRITICAL, VehicleState
from vehicle_sim.commander.land_detector import LandDetector
from vehicle_sim.commander.modes import (
    MAIN_MODE_AUTO,
    MAIN_MODE_OFFBOARD,
    PX4_NAV_NAMES,
    SIM_MODE_NAMES,
    SUB_MODE_AUTO_LAND,
    SUB_MODE_AUTO_LOITER,
    SUB_MODE_AUTO_RTL,
    SUB_MODE_AUTO_TAKEOFF,
    custom_mode,
    mode_name,
)
from vehicle_sim.commander.navigator import Navigator, RtlPhase
from vehicle_sim.params import ParamStore

DT_S = 0.02  # the commander's 50 Hz


def _state(t_s: float, position_ned=(0.0, 0.0, 0.0), velocity_ned=(0.0, 0.0, 0.0),
           thrust: float = 0.1) -> VehicleState:
    return VehicleState(t_s, tuple(position_ned), tuple(velocity_ned), 0.3, thrust, 1.0)


def test_the_mode_table_is_the_shared_one() -> None:
    for (main, sub), name in SIM_MODE_NAMES.items():
        assert px4_modes.main_sub_of(name) == (main, sub)
        assert px4_modes.mode_name(custom_mode(main, sub)) == name
        assert mode_name(main, sub) == name
    assert set(PX4_NAV_NAMES) <= set(SIM_MODE_NAMES)
    assert PX4_NAV_NAMES[(MAIN_MODE_AUTO, SUB_MODE_AUTO_LOITER)] == "Hold"
    assert custom_mode(MAIN_MODE_OFFBOARD, 0) == px4_modes.custom_mode_of("OFFBOARD") == 0x60000
    assert mode_name(MAIN_MODE_AUTO, 42) == "4.42"


def test_land_detector_stages_take_their_hold_times() -> None:
    params = ParamStore()
    det = LandDetector(params)
    det.update(_state(0.0), armed=True, descent_commanded=False)
    # airborne first: thrust at hover, then sitting still at idle thrust from t = 1 s
    det.update(_state(0.5, thrust=0.49, velocity_ned=(0.0, 0.0, 0.8)), armed=True,
               descent_commanded=False)
    assert not det.landed
    stages = {}
    t = 1.0
    while t < 4.0 and "landed" not in stages:
        just_landed = det.update(_state(t), armed=True, descent_commanded=True)
        for stage in ("ground_contact", "maybe_landed", "landed"):
            if getattr(det, stage) and stage not in stages:
                stages[stage] = t
        if just_landed:
            assert det.landed_since_s == t
        t = round(t + DT_S, 9)
    # each stage starts at the first 50 Hz update after its hold time: ground contact 0.35 s
    # after the vehicle sat still, maybe landed 0.25 s later, landed when maybe landed has
    # lasted LNDMC_TRIG_TIME in all
    still_since_s = 1.0
    gc_s = stages["ground_contact"]
    assert 0.0 <= gc_s - (still_since_s + 0.35) < DT_S
    assert 0.0 <= stages["maybe_landed"] - (gc_s + 0.25) < DT_S
    assert 0.0 <= stages["landed"] - (gc_s + params.get("LNDMC_TRIG_TIME") - 0.25) < DT_S
    # take-off is detected at once
    assert not det.update(_state(t, thrust=0.3), armed=True, descent_commanded=False)
    assert not det.landed and not det.maybe_landed and not det.ground_contact


def test_disarmed_is_landed() -> None:
    det = LandDetector(ParamStore())
    det.update(_state(2.0, thrust=0.6, velocity_ned=(0.0, 0.0, -2.0)), armed=False,
               descent_commanded=False)
    assert (det.landed, det.maybe_landed, det.ground_contact, det.landed_since_s) == (
        True, True, True, 2.0)


def test_navigator_takeoff_target_and_reaching_it() -> None:
    params = ParamStore()
    nav = Navigator(params)
    home = (1.0, 2.0, -0.1)
    texts = nav.enter(MAIN_MODE_AUTO, SUB_MODE_AUTO_TAKEOFF, _state(0.0, (1.0, 2.0, -0.1)),
                      home, landed=True)
    assert texts == []
    assert nav.task_target == pytest.approx((1.0, 2.0, -0.1 - params.get("MIS_TAKEOFF_ALT")))
    sp = nav.setpoint(MAIN_MODE_AUTO, SUB_MODE_AUTO_TAKEOFF, _state(0.0), home)
    assert sp.vel_max_up == params.get("MPC_TKO_SPEED")
    assert not nav.takeoff_reached(_state(1.0, (1.0, 2.0, -2.0)), landed=False)
    assert nav.takeoff_reached(_state(2.0, (1.1, 2.0, -2.45)), landed=False)
    assert nav.hold_pos == nav.task_target
    # already above the take-off altitude: keep the altitude, say so (PX4's words)
    texts = nav.enter(MAIN_MODE_AUTO, SUB_MODE_AUTO_TAKEOFF, _state(3.0, (0.0, 0.0, -8.0)),
                      home, landed=False)
    assert texts == [(SEVERITY_CRITICAL, "Already higher than takeoff altitude")]
    assert nav.task_target == (0.0, 0.0, -8.0)


def test_navigator_rtl_climbs_returns_and_lands_at_px4_speeds() -> None:
    params = ParamStore()
    params.set("RTL_RETURN_ALT", 10.0)
    nav = Navigator(params)
    home = (0.0, 0.0, 0.0)
    nav.enter(MAIN_MODE_AUTO, SUB_MODE_AUTO_RTL, _state(0.0, (20.0, 0.0, -4.0)), home, False)
    assert (nav.rtl_phase, nav.task_target) == (RtlPhase.CLIMB, (20.0, 0.0, -10.0))
    sp = nav.setpoint(MAIN_MODE_AUTO, SUB_MODE_AUTO_RTL, _state(0.0, (20.0, 0.0, -4.0)), home)
    assert (sp.pos, sp.vel_max_xy) == ((20.0, 0.0, -10.0), params.get("MPC_XY_CRUISE"))
    nav.rtl_update(_state(5.0, (20.0, 0.0, -9.6)), home)
    assert (nav.rtl_phase, nav.task_target) == (RtlPhase.RETURN, (0.0, 0.0, -10.0))
    assert not nav.is_landing(MAIN_MODE_AUTO, SUB_MODE_AUTO_RTL)
    nav.rtl_update(_state(10.0, (0.3, 0.2, -10.0)), home)
    assert nav.rtl_phase == RtlPhase.LAND and nav.hold_pos == (0.0, 0.0, -10.0)
    assert nav.is_landing(MAIN_MODE_AUTO, SUB_MODE_AUTO_RTL)
    # descent speed: MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2,
    # linear in between
    fast, slow = params.get("MPC_Z_VEL_MAX_DN"), params.get("MPC_LAND_SPEED")
    alt1, alt2 = params.get("MPC_LAND_ALT1"), params.get("MPC_LAND_ALT2")
    for height, vz in ((alt1 + 1.0, fast), (alt2 - 1.0, slow),
                       (0.5 * (alt1 + alt2), 0.5 * (fast + slow))):
        sp = nav.setpoint(MAIN_MODE_AUTO, SUB_MODE_AUTO_LAND, _state(11.0, (0.0, 0.0, -height)),
                          home)
        assert sp.vel[2] == pytest.approx(vz, abs=1e-12)
        assert sp.pos[:2] == (0.0, 0.0)
