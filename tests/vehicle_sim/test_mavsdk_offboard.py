"""Interoperability with the real client: MAVSDK 4 (mavsdk.asyncio) flies `vehicle-sim` as it
flies PX4 SITL, in PX4's own MAVSDK offboard scenario (test/mavsdk_tests): connect, health,
parameters, arm, take off, offboard position square with yaw changes (each point within 0.3 m),
land within 2 m of home, auto-disarm.

The simulator runs at --speed 3 (MAVSDK's timeouts are wall-clock; it copes at this speed).
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import PositionNedYaw
from mavsdk.plugins.telemetry import FlightMode

from vehicle_sim.params import PARAM_SPECS

SPEED = 3.0
TAKEOFF_ALT_M = 2.5
SQUARE = [  # north, east, down [m], yaw [deg]: PX4's offboard test visits 180 and 90 deg too
    (4.0, 0.0, -TAKEOFF_ALT_M, 90.0),
    (4.0, 4.0, -TAKEOFF_ALT_M, 180.0),
    (0.0, 4.0, -TAKEOFF_ALT_M, -90.0),
    (0.0, 0.0, -TAKEOFF_ALT_M, 0.0),
]


def _yaw_error_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


async def _until(predicate, timeout_s: float, what: str, period_s: float = 0.05):
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        try:
            last = await predicate()
        except Exception as exc:  # telemetry not received yet
            last = exc
        else:
            if last:
                return last
        await asyncio.sleep(period_s)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


async def _fly(api_port: int) -> dict:
    out: dict = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{api_port}")
        system = await sdk.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel = TelemetryAsync(system)
        action = ActionAsync(system)
        offboard = OffboardAsync(system)
        param = ParamAsync(system)

        async def healthy():
            h = await tel.health()
            return h if (h.is_armable and h.is_global_position_ok and h.is_home_position_ok
                         and h.is_local_position_ok) else None

        out["health"] = await _until(healthy, 30.0, "health all ok")

        await param.set_param_float("MIS_TAKEOFF_ALT", TAKEOFF_ALT_M)
        out["MIS_TAKEOFF_ALT"] = await param.get_param_float("MIS_TAKEOFF_ALT")
        out["COM_OBL_RC_ACT"] = await param.get_param_int("COM_OBL_RC_ACT")
        await param.set_param_int("COM_OBL_RC_ACT", 5)
        out["COM_OBL_RC_ACT_set"] = await param.get_param_int("COM_OBL_RC_ACT")
        await param.set_param_int("COM_OBL_RC_ACT", 0)

        all_params = await param.get_all_params()
        out["int_params"] = {p.name: p.value for p in all_params.int_params}
        out["float_params"] = {p.name: p.value for p in all_params.float_params}
        async def received(getter):
            value = await getter()
            return value if math.isfinite(value.latitude_deg) and value.latitude_deg != 0 else None

        out["home_global"] = await _until(lambda: received(tel.home), 10.0, "HOME_POSITION")
        out["ground_truth"] = await _until(lambda: received(tel.ground_truth), 10.0,
                                           "HIL_STATE_QUATERNION")

        async def local_position():  # NaN until MAVSDK's first LOCAL_POSITION_NED
            pv = await tel.position_velocity_ned()
            return pv if math.isfinite(pv.position.down_m) else None

        home = await _until(local_position, 10.0, "LOCAL_POSITION_NED")
        out["home_ned"] = (home.position.north_m, home.position.east_m, home.position.down_m)

        await action.arm()
        await _until(tel.armed, 10.0, "armed")
        await action.takeoff()

        async def at_altitude():
            pv = await tel.position_velocity_ned()
            return abs(pv.position.down_m + TAKEOFF_ALT_M) < 0.3

        await _until(at_altitude, 60.0, "take-off altitude")
        out["takeoff_mode"] = await tel.flight_mode()

        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -TAKEOFF_ALT_M, 0.0))
        await offboard.start()

        async def in_offboard():
            return await tel.flight_mode() == FlightMode.OFFBOARD

        await _until(in_offboard, 10.0, "OFFBOARD in the heartbeat")

        out["errors"] = []
        for north, east, down, yaw in SQUARE:
            await offboard.set_position_ned(PositionNedYaw(north, east, down, yaw))

            async def reached(n=north, e=east, d=down, y=yaw):
                pv = await tel.position_velocity_ned()
                att = await tel.attitude_euler()
                err = math.dist((pv.position.north_m, pv.position.east_m, pv.position.down_m),
                                (n, e, d))
                return (err, _yaw_error_deg(att.yaw_deg, y)) if (
                    err < 0.3 and _yaw_error_deg(att.yaw_deg, y) < 5.0) else None

            out["errors"].append(await _until(reached, 60.0, f"setpoint {north, east, down, yaw}"))
            async def steady():
                pv = await tel.position_velocity_ned()
                v = pv.velocity
                return pv if math.hypot(v.north_m_s, v.east_m_s, v.down_m_s) < 0.05 else None

            pv = await _until(steady, 60.0, "a steady hover at the point")
            out.setdefault("settled", []).append(math.dist(
                (pv.position.north_m, pv.position.east_m, pv.position.down_m), (north, east, down)))

        await offboard.stop()
        await action.land()

        async def disarmed():
            return not await tel.armed()

        await _until(disarmed, 90.0, "auto-disarm after landing")
        pv = await tel.position_velocity_ned()
        out["landed_ned"] = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
        out["flight_mode_end"] = await tel.flight_mode()
    return out


@pytest.mark.e2e
@pytest.mark.timeout(240)
def test_mavsdk_flies_the_px4_offboard_scenario(start_sim):
    sim = start_sim(speed=SPEED)
    out = asyncio.run(_fly(sim.api_remote_port))
    assert sim.proc.poll() is None, sim.log()

    h = out["health"]
    assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
    assert out["MIS_TAKEOFF_ALT"] == pytest.approx(TAKEOFF_ALT_M)
    assert out["COM_OBL_RC_ACT"] == 0
    assert out["COM_OBL_RC_ACT_set"] == 5
    assert out["takeoff_mode"] in (FlightMode.TAKEOFF, FlightMode.HOLD)
    # MAVSDK's whole-list download (PARAM_REQUEST_LIST) sees every parameter with its type.
    specs = {s.name: s for s in PARAM_SPECS}
    assert set(out["int_params"]) | set(out["float_params"]) == set(specs)
    for name, value in out["int_params"].items():
        assert specs[name].type == "INT32", name
        assert isinstance(value, int)
    assert out["float_params"]["MIS_TAKEOFF_ALT"] == pytest.approx(TAKEOFF_ALT_M)
    home = out["home_global"]
    assert (home.latitude_deg, home.longitude_deg) == pytest.approx((47.397742, 8.545594), abs=1e-5)
    assert home.absolute_altitude_m == pytest.approx(488.0, abs=1.0)
    truth = out["ground_truth"]
    assert (truth.latitude_deg, truth.longitude_deg) == pytest.approx((47.397742, 8.545594), abs=1e-5)
    assert len(out["errors"]) == 4
    for err_m, yaw_err_deg in out["errors"]:
        assert err_m < 0.3 and yaw_err_deg < 5.0
    assert max(out["settled"]) < 0.3, out["settled"]
    home = out["home_ned"]
    landed = out["landed_ned"]
    horizontal = math.hypot(landed[0] - home[0], landed[1] - home[1])
    assert horizontal < 2.0, f"landed {horizontal:.2f} m from home"
    assert abs(landed[2] - home[2]) < 0.3, "not on the ground"
    print(f"MAVSDK offboard square: points reached (< 0.3 m), error once steady "
          f"{[round(e, 3) for e in out['settled']]} m, "
          f"landed {horizontal:.2f} m from home")
