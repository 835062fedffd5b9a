"""Telemetry mathematics: the local-to-global projection of GLOBAL_POSITION_INT / HOME_POSITION /
HIL_STATE_QUATERNION, and PX4's bytewise INT32 parameter encoding."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle_sim.mavlink_telemetry import (
    EARTH_RADIUS_M,
    PX4_SITL_ORIGIN,
    float_as_int32,
    int32_as_float,
    ned_to_global,
)
from vehicle_sim.params import PARAM_SPECS


def _great_circle_m(lat1, lon1, lat2, lon2) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(math.sqrt(a))


def _bearing_rad(lat1, lon1, lat2, lon2) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dl = math.radians(lon2 - lon1)
    return math.atan2(math.sin(dl) * math.cos(p2),
                      math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl))


@settings(max_examples=200, deadline=None)
@given(st.floats(-5000, 5000), st.floats(-5000, 5000), st.floats(-500, 500))
def test_projection_is_azimuthal_equidistant(north_m, east_m, down_m):
    """Distance and bearing from the origin are preserved (what PX4's MapProjection does)."""
    lat, lon, alt = ned_to_global(PX4_SITL_ORIGIN, (north_m, east_m, down_m))
    lat0, lon0, alt0 = PX4_SITL_ORIGIN
    r = math.hypot(north_m, east_m)
    np.testing.assert_allclose(_great_circle_m(lat0, lon0, lat, lon), r, atol=1e-6)
    if r > 1.0:
        err = (_bearing_rad(lat0, lon0, lat, lon) - math.atan2(east_m, north_m) + math.pi) % (
            2 * math.pi) - math.pi
        assert abs(err) * r < 1e-8  # cross-track error [m]: 1e-9 rad was below float precision near 1 m
    np.testing.assert_allclose(alt, alt0 - down_m, atol=1e-9)


def test_projection_origin_and_small_offsets():
    assert ned_to_global(PX4_SITL_ORIGIN, (0.0, 0.0, 0.0)) == PX4_SITL_ORIGIN
    lat, lon, _ = ned_to_global(PX4_SITL_ORIGIN, (1.0, 1.0, 0.0))
    np.testing.assert_allclose(lat - PX4_SITL_ORIGIN[0], math.degrees(1 / EARTH_RADIUS_M), rtol=1e-6)
    np.testing.assert_allclose(
        lon - PX4_SITL_ORIGIN[1],
        math.degrees(1 / (EARTH_RADIUS_M * math.cos(math.radians(PX4_SITL_ORIGIN[0])))), rtol=1e-6)


@given(st.integers(-(2**22), 2**22))
def test_int32_bytewise_roundtrip(value):
    assert float_as_int32(int32_as_float(value)) == value


def test_int32_params_roundtrip_over_their_ranges():
    for spec in PARAM_SPECS:
        if spec.type == "INT32":
            for v in range(int(spec.min), int(spec.max) + 1):
                assert float_as_int32(int32_as_float(v)) == v, spec.name
    # Bytewise is not a cast: 1 travels as the float with bits 0x00000001.
    assert int32_as_float(1) != 1.0 and int32_as_float(1) > 0


def test_plain_float_rotations_are_bit_identical_to_aerial_interfaces() -> None:
    """The telemetry's numpy-free euler angles and world-to-body rotation give the very doubles
    of aerial_interfaces.frames (quat_to_euler_zyx, quat_to_matrix(q).T @ v)."""
    import numpy as np

    from aerial_interfaces.frames import quat_to_euler_zyx, quat_to_matrix
    from vehicle_sim.mavlink_telemetry import _euler_zyx, _world_to_body

    rng = np.random.default_rng(20261222)
    for _ in range(20000):
        q = tuple(float(v) for v in rng.normal(size=4) * rng.choice([1e-3, 1.0, 30.0]))
        v = tuple(float(x) for x in rng.normal(0.0, 5.0, 3))
        assert _euler_zyx(q) == quat_to_euler_zyx(q)
        assert _world_to_body(q, v) == tuple(float(x) for x in quat_to_matrix(q).T @ np.asarray(v))
