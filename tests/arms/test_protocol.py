"""The arm-bus payloads, limits and home pose (in-process)."""

from __future__ import annotations

import json
import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerial_interfaces.arm_protocol import (
    HOME_POSITION_RAD,
    JOINT_NAMES,
    ArmCommand,
    ArmState,
    ArmStatus,
    CommandRejected,
    decode_command,
    decode_info,
    decode_state,
    joint_limits,
    urdf_joint_names,
)
from aerial_interfaces.bus import PayloadError
from aerial_interfaces.description import dual_arm_urdf_path

from .payloads import BAD_PAYLOADS

finite = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False, allow_infinity=False)
vec4 = st.lists(finite, min_size=4, max_size=4)


def test_limits_are_table2_from_the_urdf():
    table2_deg = {"shoulder_pitch": (-90, 90), "shoulder_roll": (-30, 120), "shoulder_yaw": (-90, 90), "elbow_pitch": (-135, 135)}
    for side in ("left", "right"):
        limits = joint_limits(side)
        assert tuple(lim.name for lim in limits) == urdf_joint_names(side) == tuple(f"{side}_{j}" for j in JOINT_NAMES)
        for lim, joint in zip(limits, JOINT_NAMES, strict=True):
            np.testing.assert_allclose([lim.lower_rad, lim.upper_rad], np.radians(table2_deg[joint]), atol=1e-6)
            assert lim.velocity_rad_s == 3.0 and lim.effort_nm == 3.0


def test_bad_urdf_is_a_clear_error(tmp_path):
    bad = tmp_path / "arm.urdf"
    bad.write_text('<robot name="x"><joint name="left_shoulder_pitch" type="revolute"/></robot>')
    with pytest.raises(ValueError, match="left_shoulder_pitch.*no <limit>"):
        joint_limits("left", bad)
    with pytest.raises(ValueError, match="side 'top'.*left, right"):
        joint_limits("top")


def test_home_is_the_take_off_pose_arms_horizontal_outward():
    model = pin.buildModelFromUrdf(str(dual_arm_urdf_path()))
    data = model.createData()
    q = pin.neutral(model)
    for side in ("left", "right"):
        home = HOME_POSITION_RAD[side]
        np.testing.assert_allclose(home, [0.0, math.pi / 2, 0.0, 0.0])
        for name, value, lim in zip(urdf_joint_names(side), home, joint_limits(side), strict=True):
            assert lim.lower_rad <= value <= lim.upper_rad
            q[model.joints[model.getJointId(name)].idx_q] = value
    pin.framesForwardKinematics(model, data, q)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        shoulder = data.oMf[model.getFrameId(f"{side}_arm_base")].translation
        hand = data.oMf[model.getFrameId(f"{side}_ee")].translation
        # +90 deg of roll: the whole 0.5 m arm points sideways, outward, level with the shoulder
        np.testing.assert_allclose(hand - shoulder, [0.0, sign * 0.5, 0.0], atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(seq=st.integers(0, 2**53), stamp=finite, position=vec4, velocity=st.none() | vec4)
def test_command_round_trip(seq, stamp, position, velocity):
    cmd = ArmCommand(seq, stamp, tuple(position), None if velocity is None else tuple(velocity))
    back = decode_command(cmd.encode())
    assert back == cmd
    assert json.loads(cmd.encode())["position"] == position


@pytest.mark.parametrize(
    ("reason", "payload"), [(reason, p) for reason, ps in BAD_PAYLOADS.items() for p in ps]
)
def test_bad_commands_are_rejected_with_their_reason(reason, payload):
    with pytest.raises(CommandRejected) as err:
        decode_command(payload, "uav1/arms/left/command")
    assert err.value.reason == reason
    assert "uav1/arms/left/command" in str(err.value)


def test_command_refuses_nan_and_wrong_length():
    with pytest.raises(ValueError, match="position_rad must be finite"):
        ArmCommand(0, 0.0, (0.0, math.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match="4 values"):
        ArmCommand(0, 0.0, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="seq"):
        ArmCommand(-1, 0.0, (0.0,) * 4)


def _state(**kw) -> ArmState:
    status = ArmStatus(
        mode="track", watchdog=False, clamped=(False, True, False, False), at_stop=(False,) * 4,
        counters={"accepted": 3, "malformed": 1, "non_finite": 0, "wrong_joint_count": 0, "stale_seq": 2, "clamped": 1},
        clock="sim", last_command_seq=41, command_age_s=0.012, last_error="x",
    )
    base = dict(seq=7, stamp_s=12.5, position_rad=(0.1, 1.5, 0.0, -0.3), velocity_rad_s=(0.0, 0.2, 0.0, 0.0),
                load=(0.0, 0.5, 0.0, -1.0), reference_rad=(0.1, 1.6, 0.0, -0.3), status=status, side="left")
    base.update(kw)
    return ArmState(**base)


def test_state_round_trip_and_validation():
    state = _state()
    back = decode_state(state.encode())
    assert back.to_json() == state.to_json()
    obj = state.to_json()
    for field, value, match in [
        ("position", [0, 0, 0], "position"),
        ("velocity", [0, float("nan"), 0, 0], "velocity"),
        ("status", None, "status"),
        ("seq", 1.5, "seq"),
    ]:
        bad = dict(obj, **{field: value})
        with pytest.raises(PayloadError, match=match):
            decode_state(json.dumps(bad).encode())
    bad = dict(obj, status=dict(obj["status"], watchdog="yes"))
    with pytest.raises(PayloadError, match="status.watchdog"):
        decode_state(json.dumps(bad).encode())


def test_info_decode_rejects_missing_fields():
    with pytest.raises(PayloadError, match="info"):
        decode_info(b'{"namespace": "uav1"}')
