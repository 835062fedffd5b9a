"""Fault injection, the companion's stale/divergence detection, and the sim-clock mode.

Each test starts its own ``arms-emulator`` process (free port, unique namespace).
"""

from __future__ import annotations

import math
import signal
import threading
import time

import numpy as np

from aerial_interfaces.arm_protocol import HOME_POSITION_RAD
from aerial_interfaces.bus import Keys, encode_json, open_session
from arms.servo import ServoParams
from companion.arm_client import ArmClient
from tests.support.ports import free_port

from .conftest import StateRecorder, Streamer

P = ServoParams()
RES = P.encoder_resolution_rad


def _poll(predicate, timeout: float, period: float = 0.002):
    """Poll ``predicate()`` until it returns a truthy value; returns (value, host time)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value, time.monotonic()
        time.sleep(period)
    raise AssertionError(f"condition not met within {timeout} s")


def test_client_detects_stale_states_when_the_emulator_is_killed(make_emulator):
    emu = make_emulator()
    s = open_session(connect=[emu.endpoint])
    client = ArmClient(s, emu.namespace)
    try:
        _poll(lambda: not client.health("left").stale and not client.health("right").stale, 20)
        np.testing.assert_allclose(client.joint_positions("left"), HOME_POSITION_RAD["left"], atol=RES)
        np.testing.assert_allclose(client.joint_velocities("right"), 0.0)
        t_kill = time.monotonic()
        emu.stop(signal.SIGKILL)
        polls = []
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not (polls and polls[-1].stale):
            polls.append(client.health("left"))
            time.sleep(0.002)
        t_detect = time.monotonic()
        health, previous = polls[-1], polls[-2]
        assert health.stale and client.health("right").stale
        # the verdict flips exactly when the last state gets 200 ms old: the poll before still saw
        # a fresh arm, so the detection came within 200 ms of the last state plus one poll interval
        assert not previous.stale and previous.state_age_s <= 0.2
        assert 0.2 < health.state_age_s <= 0.2 + (health.now_s - previous.now_s) + 1e-9
        assert all(p.stale == (p.state_age_s > 0.2) for p in polls)
        assert t_detect - t_kill <= 0.2 + 1.0  # generous: the machine may be loaded
        assert health.malformed_states == 0 and not health.diverging
    finally:
        client.close()
        s.close()


def test_client_detects_a_stuck_joint_as_diverging(make_emulator):
    emu = make_emulator("--stuck-joint", "right:3")
    s = open_session(connect=[emu.endpoint])
    client = ArmClient(s, emu.namespace)
    rec = StateRecorder(s, Keys(emu.namespace).arm_state("right"))
    try:
        home = np.array(rec.wait_for(lambda st: True, timeout=20).position_rad)
        rate = np.array([0.0, -1.0, 0.0, 2.0])  # roll inward and the (stuck) elbow at 2 rad/s
        stream = Streamer(client, "right", lambda t: (home + rate * min(t, 0.6), rate * (t < 0.6)))
        left_stream = Streamer(client, "left", lambda t: np.array(HOME_POSITION_RAD["left"]))
        try:
            health, t_detect = _poll(lambda: (h := client.health("right")).diverging and h, 10)
            left = client.health("left")
        finally:
            stream.stop()
            left_stream.stop()
        assert health.diverging_joints == (3,)
        assert not left.diverging and not left.stale
        # the elbow command passed 0.15 rad from the stuck elbow at t = 0.075 s of the ramp:
        # the verdict needs 200 ms of no progress after that, plus at most a state period and the poll
        elapsed = t_detect - stream.t0
        assert elapsed >= 0.075 + 0.2 - 0.02, elapsed
        assert elapsed <= 0.075 + 0.2 + 1.0, elapsed  # generous: the machine may be loaded
        states = rec.snapshot()
        assert all(st.position_rad[3] == home[3] for st in states)  # it never moved
        assert max(abs(st.load[3]) for st in states) == 1.0  # pushing against the jam
        # the healthy roll joint tracked its ramp meanwhile
        assert home[1] - states[-1].position_rad[1] >= 0.2
        np.testing.assert_allclose(states[-1].position_rad[1], states[-1].reference_rad[1], atol=0.05)
        info = client.request_info(10)
        assert info.faults["stuck_joints"] == ["right:3"]
    finally:
        rec.close()
        client.close()
        s.close()


def test_dropped_fraction_and_added_latency(make_emulator):
    emu = make_emulator("--drop-fraction", "0.3", "--added-latency-s", "0.05", "--seed", "7")
    s = open_session(connect=[emu.endpoint])
    rec = StateRecorder(s, Keys(emu.namespace).arm_state("left"))
    key = Keys(emu.namespace).arm_command("left")
    try:
        rec.wait_for(lambda st: True, timeout=20)
        n = 300
        sent_at = {}
        pub = s.declare_publisher(key)
        home = list(HOME_POSITION_RAD["left"])
        for seq in range(n):
            t = time.monotonic()
            sent_at[seq] = t
            pub.put(encode_json({"seq": seq, "stamp": t, "position": home}))
            time.sleep(0.004)
        rec.wait_for(lambda st: st.stamp_s >= sent_at[n - 1] + 0.3, timeout=20)
        states = rec.snapshot()
        accepted = states[-1].status.counters["accepted"]
        # 30 % of the commands are lost: binomial, n = 300, 4 standard deviations
        sd = (n * 0.3 * 0.7) ** 0.5
        assert abs(accepted - 0.7 * n) <= 4 * sd, accepted
        assert states[-1].status.counters["stale_seq"] == 0
        # 30 % of the states are lost too: gaps in their seq
        seqs = np.array([st.seq for st in states])
        received = len(seqs) / (seqs[-1] - seqs[0] + 1)
        assert abs(received - 0.7) <= 4 * (0.3 * 0.7 / len(seqs)) ** 0.5 + 0.01, received
        # every applied command is at least 50 ms (+ the 2 ms bus) old when a state first shows it
        first_seen = {}
        for st in states:
            seq = st.status.last_command_seq
            if seq is not None and seq not in first_seen:
                first_seen[seq] = st.stamp_s
        assert len(first_seen) >= 30
        delays = np.array([t - sent_at[seq] for seq, t in first_seen.items()])
        assert delays.min() >= 0.05 + P.latency_s - 1e-3, delays.min()
    finally:
        rec.close()
        s.close()


class _ClockPublisher:
    """Publishes {ns}/clock like vehicle-sim: 10 ms of sim time per sample, at ``speed`` x real time."""

    def __init__(self, session, namespace: str, t0: float, speed: float) -> None:
        self._pub = session.declare_publisher(Keys(namespace).clock)
        self.t = t0
        self.speed = speed
        self.seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_wall = time.monotonic()
        while not self._stop.is_set():
            self._pub.put(encode_json({"sim_time_s": round(self.t, 6), "speed": self.speed, "seq": self.seq}))
            self.seq += 1
            self.t += 0.01
            next_wall += 0.01 / self.speed
            self._stop.wait(max(0.0, next_wall - time.monotonic()))

    def stop(self) -> float:
        self._stop.set()
        self._thread.join(5)
        return self.t - 0.01  # the last published sim time


def test_states_follow_the_sim_clock(make_emulator):
    emu = make_emulator()
    s = open_session(connect=[emu.endpoint])
    rec = StateRecorder(s, Keys(emu.namespace).arm_state("left"))
    try:
        rec.wait_for(lambda st: st.status.clock == "wall", timeout=20)
        t0 = 5000.0
        clock = _ClockPublisher(s, emu.namespace, t0, speed=4.0)
        rec.wait_for(lambda st: st.status.clock == "sim", timeout=20)
        client = ArmClient(s, emu.namespace)  # subscribes its own Clock to {ns}/clock
        _poll(lambda: client.clock.is_sim, 10)
        home = np.array(HOME_POSITION_RAD["left"])
        target = home + [1.0, 0, 0, 0]
        stream = Streamer(client, "left", lambda t: target, rate_hz=100)  # 25 Hz of sim time
        try:
            done = rec.wait_for(lambda st: abs(st.position_rad[0] - target[0]) <= RES and st.velocity_rad_s[0] == 0, 30)
        finally:
            stream.stop()
        rec.wait_for(lambda st: st.stamp_s >= done.stamp_s + 0.5, timeout=20)
        t_last = clock.stop()
        time.sleep(0.3)
        states = [st for st in rec.snapshot() if st.status.clock == "sim"]
        stamps = np.array([st.stamp_s for st in states])
        # on sim time: stamps start at the published clock, never run ahead of it by more than
        # the Clock's 20 ms extrapolation, and stop when the clock stops
        assert stamps[0] >= t0 and stamps[-1] <= t_last + 0.02 + 1e-6
        assert np.all(np.diff(stamps) > 0)
        np.testing.assert_allclose(np.median(np.diff(stamps)), 0.01, atol=1e-3)
        # it keeps up at 4x: (nearly) one state per 10 ms of sim time over the whole run
        span = stamps[-1] - stamps[0]
        assert len(stamps) >= 0.8 * span / 0.01, (len(stamps), span)
        # commands carry sim-time stamps, and the servo moves on sim time: while it cruises at its
        # rated 3 rad/s, its position advances 3 rad per second of sim stamps (4x per wall second)
        assert stream.sent[0].stamp_s >= t0
        cruise = [st for st in states if st.velocity_rad_s[0] >= 2.95]
        assert len(cruise) >= 5
        pos = np.array([st.position_rad[0] for st in cruise])
        t = np.array([st.stamp_s for st in cruise])
        consecutive = np.diff(t) < 0.015
        np.testing.assert_allclose(np.median((np.diff(pos) / np.diff(t))[consecutive]), 3.0, atol=0.1)
        n_before = len(rec.snapshot())
        time.sleep(0.2)
        assert len(rec.snapshot()) == n_before  # clock stopped: no more states
        client.close()
    finally:
        rec.close()
        s.close()


def test_through_a_zenoh_router(make_emulator):
    """A router between them (Zenoh's router mode, as zenohd runs it): states and info flow."""
    import json

    import zenoh

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("router"))
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(config)
    try:
        emu = make_emulator(connect=endpoint)
        s = open_session(connect=[endpoint])
        client = ArmClient(s, emu.namespace)
        try:
            _poll(lambda: not client.health("left").stale, 20)
            target = np.array(HOME_POSITION_RAD["left"]) + [0.2, 0.0, 0.0, 0.0]
            stream = Streamer(client, "left", lambda t: target)
            try:
                _poll(lambda: abs(client.joint_positions("left")[0] - target[0]) <= RES, 20)
            finally:
                stream.stop()
            assert client.request_info(10).namespace == emu.namespace
        finally:
            client.close()
            s.close()
    finally:
        router.close()


def test_joint_jams_after_the_given_time(make_emulator):
    emu = make_emulator("--stuck-joint", "left:0", "--stuck-after-s", "3.0")
    s = open_session(connect=[emu.endpoint])
    rec = StateRecorder(s, Keys(emu.namespace).arm_state("left"))
    client = ArmClient(s, emu.namespace)
    try:
        rec.wait_for(lambda st: True, timeout=20)
        stuck_at = client.request_info(10).faults["stuck_at_s"]
        home = np.array(HOME_POSITION_RAD["left"])
        amp = np.array([0.5, 0.0, 0.0, 0.0])
        stream = Streamer(client, "left", lambda t: home + amp * math.sin(2 * math.pi * 1.5 * t))
        try:
            rec.wait_for(lambda st: st.stamp_s >= stuck_at + 0.8, timeout=20)
        finally:
            stream.stop()
        states = rec.snapshot()
        before = np.array([st.position_rad[0] for st in states if stuck_at - 0.7 <= st.stamp_s < stuck_at])
        after = [st for st in states if st.stamp_s >= stuck_at + 0.011]
        assert np.ptp(before) >= 0.3  # it followed the sine while free
        jammed = [st.position_rad[0] for st in after]
        assert len(jammed) >= 50 and np.ptp(jammed) == 0.0
        assert all(st.velocity_rad_s[0] == 0.0 for st in after)
    finally:
        client.close()
        rec.close()
        s.close()
