"""arms-emulator as its own process, reached over real Zenoh sessions (module-scoped emulator).

Times asserted are the emulator's own stamps (its model time), never the test's wall clock.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from aerial_interfaces.arm_protocol import (
    HOME_POSITION_RAD,
    JOINT_NAMES,
    joint_limits,
    urdf_joint_names,
)
from aerial_interfaces.bus import Keys, encode_json, open_session
from arms.servo import ServoParams
from companion.arm_client import ArmClient

from .conftest import StateRecorder, Streamer
from .payloads import BAD_PAYLOADS

P = ServoParams()
LIM = joint_limits("left")
VMAX = np.array([lim.velocity_rad_s for lim in LIM])
LOWER = np.array([lim.lower_rad for lim in LIM])
UPPER = np.array([lim.upper_rad for lim in LIM])
RES = P.encoder_resolution_rad
VRES = P.velocity_resolution_rad_s


@pytest.fixture
def left(emulator, session):
    """A recorder of the left arm's states and a fresh client, once the servos hold (watchdog)."""
    rec = StateRecorder(session, Keys(emulator.namespace).arm_state("left"))
    rec.wait_for(lambda s: s.status.watchdog, timeout=20)
    client = ArmClient(session, emulator.namespace)
    yield rec, client
    client.close()
    rec.close()


def _motion(states, t_from: float):
    return [s for s in states if s.stamp_s >= t_from]


def _assert_within_servo_limits(states) -> None:
    pos = np.array([s.position_rad for s in states])
    vel = np.array([s.velocity_rad_s for s in states])
    stamps = np.array([s.stamp_s for s in states])
    assert np.all(pos <= UPPER + 1e-12) and np.all(pos >= LOWER - 1e-12)
    assert np.all(np.abs(vel) <= VMAX + VRES), np.abs(vel).max(axis=0)
    dt = np.diff(stamps)[:, None]
    acc = np.abs(np.diff(vel, axis=0)) / dt
    assert np.all(acc <= P.max_acceleration_rad_s2 + 2 * VRES / dt + 1e-6), acc.max(axis=0)


def test_step_response_within_limits(left):
    rec, client = left
    start = np.array(rec.wait_for(lambda s: True).position_rad)
    target = start.copy()
    target[0] = start[0] + 1.0 if start[0] < 0.5 else start[0] - 1.0  # shoulder pitch, 1 rad step
    target[3] = -1.0 if start[3] > 0 else 1.0  # elbow, to the other side
    rec.clear()
    stream = Streamer(client, "left", lambda t: target)
    try:
        done = rec.wait_for(
            lambda s: np.all(np.abs(np.array(s.position_rad) - target) <= RES) and not any(s.velocity_rad_s),
            timeout=20,
        )
    finally:
        stream.stop()
    states = rec.snapshot()
    first = next(s for s in states if s.status.mode == "track")
    moving = _motion(states, first.stamp_s)
    _assert_within_servo_limits(moving)
    pos = np.array([s.position_rad for s in moving])
    d = abs(target[0] - start[0])
    overshoot = np.max((pos[:, 0] - target[0]) * np.sign(target[0] - start[0]))
    assert overshoot <= 0.01, overshoot
    # reaching it takes at least the trapezoid (d/vmax + vmax/a_max) and not much more
    t_min = d / VMAX[0] + VMAX[0] / P.max_acceleration_rad_s2
    settle = done.stamp_s - first.stamp_s
    assert t_min - 0.02 <= settle <= t_min + 0.4, (settle, t_min)
    # it cruises at the rated speed and accelerates at full load
    vel = np.array([s.velocity_rad_s for s in moving])
    np.testing.assert_allclose(np.abs(vel[:, 0]).max(), VMAX[0], atol=2 * VRES)
    assert max(abs(s.load[0]) for s in moving) >= 0.99
    assert done.status.watchdog is False and done.status.clamped == (False,) * 4
    assert done.status.last_command_seq in {c.seq for c in stream.sent}


def test_ramp_tracking_and_saturation(left):
    rec, client = left
    q0 = np.array(rec.wait_for(lambda s: True).position_rad)
    slope = np.zeros(4)
    slope[2] = 0.5 if q0[2] < 0 else -0.5  # shoulder yaw at 0.5 rad/s, with feed-forward
    slope[3] = -5.0 if q0[3] > 0 else 5.0  # elbow at 5 rad/s, beyond its rating, no feed-forward
    rec.clear()
    stream = Streamer(
        client, "left", lambda t: (q0 + slope * min(t, 1.2), np.where(t < 1.2, slope * [0, 0, 1, 0], 0.0))
    )
    try:
        time.sleep(1.4)
        rec.wait_for(lambda s: s.stamp_s >= stream.t0 + 1.3, timeout=20)
    finally:
        stream.stop()
    states = [s for s in rec.snapshot() if s.status.mode == "track"]
    _assert_within_servo_limits(states)
    t0 = states[0].stamp_s
    # between two commands the servo runs on the feed-forward: it should be at ref + v_ff * age.
    # Judged where the newest command is at most three stream periods old: the streamer is a
    # thread on the wall clock, and on a loaded machine (two suites' workers) a command came
    # late now and then; over a longer gap the servo's own dynamics, not the feed-forward model,
    # set the residual (0.045 rad once)
    cruise = [s for s in states if t0 + 0.4 <= s.stamp_s <= t0 + 1.1
              and s.status.command_age_s is not None and s.status.command_age_s <= 0.03]
    assert len(cruise) >= 30, len(cruise)
    yaw_err = np.array([s.position_rad[2] - s.reference_rad[2] - slope[2] * s.status.command_age_s for s in cruise])
    yaw_vel = np.array([s.velocity_rad_s[2] for s in cruise])
    assert np.abs(yaw_err).max() <= 0.02, np.abs(yaw_err).max()
    np.testing.assert_allclose(np.median(yaw_vel), slope[2], atol=0.03)
    # the elbow saturates at its rated speed (3 rad/s) while the reference runs away at 5 rad/s
    elbow_vel = np.array([s.velocity_rad_s[3] for s in states])
    np.testing.assert_allclose(np.abs(elbow_vel).max(), VMAX[3], atol=2 * VRES)


def test_stops_never_passed_and_clamp_flagged(left):
    rec, client = left
    q0 = np.array(rec.wait_for(lambda s: True).position_rad)
    target = q0.copy()
    target[1] = -3.0  # shoulder roll below -30 deg
    target[3] = 3.5 if q0[3] <= 0 else -3.5  # elbow beyond +-135 deg
    rec.clear()
    stream = Streamer(client, "left", lambda t: target)
    try:
        end = rec.wait_for(lambda s: s.status.at_stop[1] and s.status.at_stop[3] and not any(s.velocity_rad_s), 20)
    finally:
        stream.stop()
    states = [s for s in rec.snapshot() if s.status.mode == "track"]
    _assert_within_servo_limits(states)
    expected = np.where(target > UPPER, UPPER, np.where(target < LOWER, LOWER, target))
    np.testing.assert_allclose(end.position_rad, expected, atol=RES)
    np.testing.assert_allclose(end.reference_rad, expected, atol=1e-12)
    assert LOWER[1] <= end.position_rad[1] <= LOWER[1] + RES
    assert end.status.clamped == (False, True, False, True)
    assert end.status.counters["clamped"] >= len(states) // 2


def test_watchdog_holds_last_position(left):
    rec, client = left
    q0 = np.array(rec.wait_for(lambda s: True).position_rad)
    slope = np.array([0.0, 0.0, 0.8 if q0[2] < 0 else -0.8, 0.0])
    rec.clear()
    stream = Streamer(client, "left", lambda t: (q0 + slope * t, slope))
    moving = rec.wait_for(lambda s: s.status.mode == "track" and abs(s.velocity_rad_s[2]) > 0.7, timeout=20)
    stream.stop()
    fired = rec.wait_for(lambda s: s.status.watchdog and s.stamp_s > moving.stamp_s, timeout=20)
    time.sleep(0.5)
    states = rec.snapshot()
    before = [s for s in states if s.stamp_s < fired.stamp_s and s.status.mode == "track"][-1]
    assert fired.status.mode == "hold"
    assert before.status.command_age_s < 0.2 <= fired.status.command_age_s
    # every state says "watchdog" exactly when the last valid command is 200 ms old or more
    tracked = [s for s in states if s.status.command_age_s is not None]
    assert len(tracked) >= 30
    for s in tracked:
        assert s.status.watchdog == (s.status.command_age_s >= 0.2 - 1e-9), s.status
    after = [s for s in rec.snapshot() if s.stamp_s >= fired.stamp_s + 0.2]
    assert len(after) >= 20
    held = np.array([s.position_rad for s in after])
    np.testing.assert_allclose(held - held[0], 0.0, atol=1e-12)  # holds, not a drift
    assert all(s.velocity_rad_s == (0.0,) * 4 for s in after)
    # it stopped where a full-torque stop from ~0.8 rad/s ends, not at some far reference
    stop_distance = 0.8**2 / (2 * P.max_acceleration_rad_s2)
    assert abs(held[0][2] - fired.position_rad[2]) <= stop_distance + 0.02
    assert all(s.status.watchdog and s.status.mode == "hold" for s in after)


def test_every_bad_payload_is_dropped_and_counted(left, emulator, session):
    rec, client = left
    key = Keys(emulator.namespace).arm_command("left")
    q0 = np.array(rec.wait_for(lambda s: True).position_rad)
    target = {"q": q0.copy()}
    stream = Streamer(client, "left", lambda t: target["q"])
    try:
        base = rec.wait_for(lambda s: s.status.mode == "track", timeout=20).status.counters
        n_sent = 0
        for payloads in BAD_PAYLOADS.values():
            for p in payloads:
                session.put(key, p)
                n_sent += 1
        stale = [encode_json({"seq": 0, "stamp": 0.0, "position": list(q0)}) for _ in range(3)]
        for p in stale:
            session.put(key, p)
        expected = {reason: base[reason] + len(v) for reason, v in BAD_PAYLOADS.items()}
        expected["stale_seq"] = base["stale_seq"] + len(stale)
        st = rec.wait_for(lambda s: all(s.status.counters[k] >= v for k, v in expected.items()), timeout=20)
        assert {k: st.status.counters[k] for k in expected} == expected
        # still serving: accepting the stream and following a new reference
        accepted = st.status.counters["accepted"]
        target["q"] = q0 + np.array([0.3 if q0[0] < 0 else -0.3, 0, 0, 0])
        moved = rec.wait_for(lambda s: abs(s.position_rad[0] - target["q"][0]) <= RES, timeout=20)
    finally:
        stream.stop()
    assert moved.status.counters["accepted"] > accepted
    assert moved.status.mode == "track"
    assert {k: moved.status.counters[k] for k in expected} == expected
    assert "seq" in moved.status.last_error and "not above" in moved.status.last_error
    states = rec.snapshot()
    assert all(all(math.isfinite(v) for v in s.position_rad + s.reference_rad) for s in states)
    seqs = [s.seq for s in states]
    assert seqs == sorted(seqs) and len(seqs) >= 10
    assert rec.malformed == 0


def test_info_queryable(emulator, session):
    client = ArmClient(session, emulator.namespace)
    try:
        info = client.request_info(timeout_s=10)
    finally:
        client.close()
    assert info.namespace == emulator.namespace
    for side in ("left", "right"):
        assert info.joint_names[side] == urdf_joint_names(side)
        assert info.limits[side] == joint_limits(side)
        np.testing.assert_allclose(info.home_position_rad[side], HOME_POSITION_RAD[side])
    np.testing.assert_allclose(
        [info.limits["left"][i].upper_rad for i in range(4)], np.radians([90, 120, 90, 135]), atol=1e-6
    )
    assert info.servo["max_acceleration_rad_s2"] == P.max_acceleration_rad_s2
    assert info.servo["encoder_resolution_rad"] == pytest.approx(2 * math.pi / 4096)
    assert info.rate_hz == 100.0 and info.watchdog_timeout_s == 0.2
    assert info.faults["stuck_joints"] == [] and info.faults["drop_fraction"] == 0.0
    assert JOINT_NAMES == ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch")


def test_two_emulators_side_by_side_without_crosstalk(emulator, make_emulator):
    other = make_emulator(connect=emulator.endpoint)
    s = open_session(connect=[emulator.endpoint, other.endpoint])
    try:
        rec_a = StateRecorder(s, Keys(emulator.namespace).arm_state("right"))
        rec_b = StateRecorder(s, Keys(other.namespace).arm_state("right"))
        a0 = rec_a.wait_for(lambda st: st.status.watchdog, timeout=20)
        b0 = rec_b.wait_for(lambda st: True, timeout=20)
        client_b = ArmClient(s, other.namespace)
        target = np.array(HOME_POSITION_RAD["right"]) + [0.5, -0.4, 0.3, 1.0]
        stream = Streamer(client_b, "right", lambda t: target)
        try:
            b_end = rec_b.wait_for(lambda st: np.all(np.abs(np.array(st.position_rad) - target) <= RES), timeout=20)
        finally:
            stream.stop()
        a_states = [st for st in rec_a.snapshot() if st.stamp_s >= a0.stamp_s]
        assert len(a_states) >= 20
        for st in a_states:  # A never saw B's commands
            assert st.position_rad == a0.position_rad
            assert st.status.counters == a0.status.counters
        assert b_end.status.counters["accepted"] >= 1 and b0.status.counters["accepted"] == 0
        replies = [r.ok for r in s.get(Keys(other.namespace).arms_info, timeout=10) if r.ok is not None]
        assert len(replies) == 1
        assert other.namespace.encode() in replies[0].payload.to_bytes()
        client_b.close()
        rec_a.close()
        rec_b.close()
    finally:
        s.close()


def test_client_refuses_nan_and_counts_malformed_states(emulator, session):
    rec = StateRecorder(session, Keys(emulator.namespace).arm_state("right"))
    client = ArmClient(session, emulator.namespace)
    try:
        before = rec.wait_for(lambda s: True, timeout=20).status.counters
        for bad in ([0.0, math.nan, 0.0, 0.0], [0.0, 0.0, math.inf, 0.0], [0.0, 0.0, 0.0]):
            with pytest.raises(ValueError, match="position_rad"):
                client.send("right", bad)
        with pytest.raises(ValueError, match="velocity_rad_s"):
            client.send("right", [0.0] * 4, [math.nan] * 4)
        with pytest.raises(ValueError, match="side 'up'"):
            client.send("up", [0.0] * 4)
        key = Keys(emulator.namespace).arm_state("right")
        garbage = [b"{", b'{"seq": 1}', encode_json({"seq": 1, "stamp": 0, "position": [0, 0, 0], "velocity": [0] * 4,
                                                        "load": [0] * 4, "status": {}})]
        for g in garbage:
            session.put(key, g)
        deadline = time.monotonic() + 10
        while client.malformed_count("right") < len(garbage) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert client.malformed_count("right") == len(garbage)
        assert "position" in client.last_error("right")
        rec.clear()
        later = rec.wait_for(lambda s: True, timeout=20)
        assert later.status.counters == before  # nothing reached the servos
        time.sleep(0.05)
        health = client.health("right")
        assert not health.stale and health.malformed_states == len(garbage)
        np.testing.assert_allclose(client.joint_positions("right"), later.position_rad, atol=0.05)
        held = client.hold("right")
        assert held.position_rad == client.latest_state("right").position_rad and held.velocity_rad_s == (0.0,) * 4
        accepted = rec.wait_for(lambda s: s.status.last_command_seq == held.seq, timeout=20)
        np.testing.assert_allclose(accepted.reference_rad, held.position_rad, atol=1e-12)
    finally:
        client.close()
        rec.close()
