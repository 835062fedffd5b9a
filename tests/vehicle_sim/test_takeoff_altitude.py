"""NAV_TAKEOFF's altitude as PX4's navigator (takeoff.cpp) treats it: param7 is AMSL; NaN, an
invalid value or anything below home + MIS_TAKEOFF_ALT is raised to that minimum, never refused
("Using minimum takeoff altitude: %.2f m", critical when the request was more than 10 cm too
low); a vehicle already higher keeps its altitude ("Already higher than takeoff altitude").

In process: param7 is turned into an altitude above home as the MAVLink server does it."""

from __future__ import annotations

import math

import pytest

from tests.vehicle_sim import airborne_sim, run_until
from vehicle_sim.commander import (
    MAIN_MODE_AUTO,
    SEVERITY_CRITICAL,
    SEVERITY_INFO,
    SUB_MODE_AUTO_TAKEOFF,
    MavResult,
)
from vehicle_sim.mavlink_telemetry import PX4_SITL_ORIGIN
from vehicle_sim.params import ParamStore
from vehicle_sim.vehicle import VehicleSim

ALREADY_HIGHER = (SEVERITY_CRITICAL, "Already higher than takeoff altitude")


def _home_amsl(sim: VehicleSim) -> float:
    return PX4_SITL_ORIGIN[2] - sim.home_position_ned[2]


def _nav_takeoff(sim: VehicleSim, param7: float):
    """MAV_CMD_NAV_TAKEOFF with param7 [m AMSL], converted as vehicle_sim.mavlink_server does."""
    altitude_m = param7 - _home_amsl(sim) if math.isfinite(param7) else None
    return sim.commander.takeoff(altitude_m)


def _armed_sim(**params: float) -> VehicleSim:
    sim = VehicleSim(seed=3, params=ParamStore(params))
    sim.run_for(1.2)
    assert sim.commander.arm().result == MavResult.ACCEPTED
    return sim


def _height(sim: VehicleSim) -> float:
    return sim.home_position_ned[2] - sim.truth().position_ned[2]


def _fly_to_loiter(sim: VehicleSim) -> float:
    run_until(sim, lambda: sim.commander.mode_name == "AUTO.LOITER", 40.0)
    sim.run_for(3.0)
    return _height(sim)


@pytest.mark.parametrize("mis_takeoff_alt", [2.5, 4.0])
def test_mavproxy_takeoff_2_5_is_raised_to_the_minimum(mis_takeoff_alt: float) -> None:
    # MAVProxy's `takeoff 2.5` sends param7 = 2.5, home AMSL - 485.5 here: PX4 climbs to the
    # minimum, with a critical text; it does not refuse the command.
    sim = _armed_sim(MIS_TAKEOFF_ALT=mis_takeoff_alt)
    assert _home_amsl(sim) == pytest.approx(488.0, abs=0.5)
    reply = _nav_takeoff(sim, _home_amsl(sim) - 485.0)
    assert reply.result == MavResult.ACCEPTED
    assert reply.statustexts == [
        (SEVERITY_CRITICAL, f"Using minimum takeoff altitude: {mis_takeoff_alt:.2f} m")]
    assert sim.commander.mode_name == "AUTO.TAKEOFF"
    assert _fly_to_loiter(sim) == pytest.approx(mis_takeoff_alt, abs=0.3)
    assert ALREADY_HIGHER not in sim.commander.drain_statustexts()


def test_mavproxy_takeoff_2_5_literal_words() -> None:
    sim = _armed_sim()
    reply = _nav_takeoff(sim, 2.5)
    assert (reply.result, reply.statustexts) == (
        MavResult.ACCEPTED, [(2, "Using minimum takeoff altitude: 2.50 m")])


def test_nan_takes_mis_takeoff_alt_with_an_info_text() -> None:
    sim = _armed_sim(MIS_TAKEOFF_ALT=3.0)
    reply = _nav_takeoff(sim, math.nan)
    assert reply.result == MavResult.ACCEPTED
    assert reply.statustexts == [(SEVERITY_INFO, "Using minimum takeoff altitude: 3.00 m")]
    assert _fly_to_loiter(sim) == pytest.approx(3.0, abs=0.3)


@pytest.mark.parametrize("bad", [None, math.inf, -math.inf, "high"])
def test_missing_or_invalid_altitude_is_the_minimum(bad) -> None:
    sim = _armed_sim()
    reply = sim.commander.takeoff(bad)
    assert reply.result == MavResult.ACCEPTED
    assert reply.statustexts == [(SEVERITY_INFO, "Using minimum takeoff altitude: 2.50 m")]
    assert sim.commander.sub_mode == SUB_MODE_AUTO_TAKEOFF


def test_set_mode_auto_takeoff_says_the_minimum() -> None:
    sim = _armed_sim()
    reply = sim.commander.set_mode(MAIN_MODE_AUTO, SUB_MODE_AUTO_TAKEOFF)
    assert reply.result == MavResult.ACCEPTED
    assert reply.statustexts == [(SEVERITY_INFO, "Using minimum takeoff altitude: 2.50 m")]


def test_altitude_above_the_minimum_is_flown() -> None:
    sim = _armed_sim()
    reply = _nav_takeoff(sim, _home_amsl(sim) + 5.0)
    assert (reply.result, reply.statustexts) == (MavResult.ACCEPTED, [])
    assert _fly_to_loiter(sim) == pytest.approx(5.0, abs=0.3)


def test_within_10_cm_below_the_minimum_is_raised_silently() -> None:
    sim = _armed_sim()
    reply = _nav_takeoff(sim, _home_amsl(sim) + 2.45)
    assert (reply.result, reply.statustexts) == (MavResult.ACCEPTED, [])
    assert _fly_to_loiter(sim) == pytest.approx(2.5, abs=0.3)


def test_already_higher_keeps_its_altitude() -> None:
    sim = airborne_sim(6.0, seed=7)
    sim.commander.drain_statustexts()
    start = _height(sim)
    assert start == pytest.approx(6.0, abs=0.3)
    reply = _nav_takeoff(sim, _home_amsl(sim) + 3.0)
    assert (reply.result, reply.statustexts) == (MavResult.ACCEPTED, [])
    assert ALREADY_HIGHER in sim.commander.drain_statustexts()
    assert _fly_to_loiter(sim) == pytest.approx(start, abs=0.3)


def test_already_higher_and_below_the_minimum_says_both() -> None:
    sim = airborne_sim(4.0, seed=8)
    sim.commander.drain_statustexts()
    start = _height(sim)
    reply = _nav_takeoff(sim, 2.5)  # MAVProxy's `takeoff 2.5`
    assert (reply.result, reply.statustexts) == (
        MavResult.ACCEPTED, [(SEVERITY_CRITICAL, "Using minimum takeoff altitude: 2.50 m")])
    assert ALREADY_HIGHER in sim.commander.drain_statustexts()
    assert _fly_to_loiter(sim) == pytest.approx(start, abs=0.3)
    assert start == pytest.approx(4.0, abs=0.3)


@pytest.mark.e2e
@pytest.mark.timeout(200)
def test_mavproxy_takeoff_2_5_over_mavlink(start_sim, mav_client_class) -> None:
    # The GCS link as MAVProxy used it: COMMAND_LONG NAV_TAKEOFF with param7 = 2.5 (AMSL).
    from pymavlink.dialects.v20 import common as M

    sim = start_sim(speed=4.0)
    client = mav_client_class(sim.api_remote_port)
    try:
        client.wait_peer(60.0)
        home = client.recv("LOCAL_POSITION_NED", 3.0)
        client.arm()
        client.drain()
        ack = client.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 2.5)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        texts = [(m.severity, m.text) for m in client.received if m.get_type() == "STATUSTEXT"]
        assert (M.MAV_SEVERITY_CRITICAL, "Using minimum takeoff altitude: 2.50 m") in texts
        client.wait_position((home.x, home.y, home.z - 2.5), 0.3, 40.0)
        client.heartbeat(cond=lambda m: m.custom_mode == 0x3040000, timeout_s=20.0)
    finally:
        client.close()
    assert sim.proc.poll() is None, sim.log()
