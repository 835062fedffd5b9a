"""`vehicle-sim` as a process: its command line (every option in --help, bad options -> exit 2
without a traceback, clean SIGTERM/SIGINT shutdown), the sim clock and the motion-capture
emulator over real Zenoh, and the arm-state coupling."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from aerial_interfaces.arm_protocol import COUNTER_NAMES, ArmState, ArmStatus
from aerial_interfaces.bus import Keys, open_session
from vehicle_sim.mavlink_server import LinkConfig
from vehicle_sim.mavlink_telemetry import ONBOARD_RATES_HZ
from vehicle_sim.mocap import MocapConfig
from vehicle_sim.server import ServerConfig, SimServer

OPTIONS = [
    "--speed", "--seed", "--namespace", "--zenoh-listen", "--zenoh-connect", "--zenoh-config",
    "--no-zenoh", "--bind-host", "--api-local-port", "--api-remote-host", "--api-remote-port",
    "--gcs-local-port", "--gcs-remote-host", "--gcs-remote-port", "--no-gcs-link",
    "--mocap-rate-hz", "--mocap-noise-m", "--mocap-noise-rad", "--mocap-latency-s",
    "--mocap-dropout-prob", "--mocap-blackout", "--duration-s", "--lockstep", "--lockstep-peers",
    "--lockstep-start-timeout-s", "--lockstep-peer-timeout-s", "--estimator-ready-s",
]


def _cli(*args: str, timeout_s: float = 60.0, env: dict | None = None) -> subprocess.CompletedProcess:
    code = "from vehicle_sim.cli import main; main()"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=timeout_s, env=env)


def test_help_lists_every_option():
    # wide enough that the help does not cut the longest option names
    result = _cli("--help", env={**os.environ, "COLUMNS": "250", "NO_COLOR": "1", "TERM": "dumb"})
    assert result.returncode == 0, result.stderr
    for option in OPTIONS:
        assert option in result.stdout, option


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--speed", "-1"], "--speed"),
        (["--speed", "fast"], "--speed"),
        (["--mocap-blackout", "5"], "--mocap-blackout"),
        (["--mocap-blackout", "5:-1"], "--mocap-blackout"),
        (["--mocap-dropout-prob", "2"], "--mocap-dropout-prob"),
        (["--mocap-rate-hz", "0"], "--mocap-rate-hz"),
        (["--namespace", "a b"], "--namespace"),
        (["--zenoh-connect", "127.0.0.1:7447"], "--zenoh-connect"),
        (["--zenoh-config", "/no/such/file.json5"], "--zenoh-config"),
        (["--api-local-port", "70000"], "--api-local-port"),
        (["--no-such-option"], "--no-such-option"),
    ],
)
def test_bad_options_exit_2_with_a_message(args, named):
    # Safe values first: if the bad option were accepted, nothing would clash with anything.
    result = _cli("--api-local-port", "0", "--gcs-local-port", "0", "--duration-s", "0.01", *args)
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert named in result.stderr
    assert "Traceback" not in result.stderr + result.stdout


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_cleanly(start_sim, mav_client_class, sig):
    sim = start_sim(speed=1.0, zenoh_listen=False)  # default Zenoh: connect to 7447, retrying
    client = mav_client_class(sim.api_remote_port)
    try:
        client.wait_peer(60.0)
        assert client.heartbeat().type == 13
    finally:
        client.close()
    assert sim.stop(sig, timeout_s=15.0) == 0, sim.log()
    log = sim.log()
    assert "connect ['tcp/127.0.0.1:7447']" in log and "vehicle-sim: stopped" in log, log
    assert "Traceback" not in log


def test_clock_and_mocap_over_zenoh(start_sim):
    sim = start_sim(
        "--mocap-noise-m", "0.002", "--mocap-latency-s", "0.2", "--mocap-dropout-prob", "0.1",
        "--mocap-blackout", "3.0:0.5", "--mocap-blackout", "4.0:0.2", "--seed", "3",
        speed=2.0,
    )
    keys = Keys(sim.namespace)
    events: list[tuple[str, dict]] = []
    lock = threading.Lock()

    def on(kind):
        def callback(sample: zenoh.Sample) -> None:
            with lock:
                events.append((kind, json.loads(sample.payload.to_bytes())))
        return callback

    session = open_session(connect=[sim.zenoh_endpoint])
    try:
        subs = [session.declare_subscriber(keys.clock, on("clock")),
                session.declare_subscriber(keys.mocap_pose, on("mocap"))]
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            with lock:
                clocks = [e for k, e in events if k == "clock"]
                n_mocap = sum(1 for k, _ in events if k == "mocap")
            if clocks and clocks[-1]["sim_time_s"] > 5.0 and n_mocap >= 150:
                break
            time.sleep(0.05)
        for s in subs:
            s.undeclare()
    finally:
        session.close()
    assert sim.proc.poll() is None, sim.log()
    with lock:
        timeline = list(events)
    clocks = [e for k, e in timeline if k == "clock"]
    mocap = [e for k, e in timeline if k == "mocap"]
    assert clocks and clocks[-1]["sim_time_s"] > 5.0, "no sim clock on Zenoh"
    t = np.array([c["sim_time_s"] for c in clocks])
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-6)  # every 10 ms of sim time
    assert all(c["speed"] == 2.0 for c in clocks)
    assert [c["seq"] for c in clocks] == list(range(clocks[0]["seq"], clocks[0]["seq"] + len(clocks)))

    stamps = np.array([m["stamp"] for m in mocap])
    seqs = np.array([m["seq"] for m in mocap])
    np.testing.assert_allclose(stamps - seqs * 0.01, 0.0, atol=1e-6)  # 100 Hz of sim time
    in_blackout = ((stamps >= 3.0) & (stamps < 3.5)) | ((stamps >= 4.0) & (stamps < 4.2))
    assert stamps[0] < 3.0 and stamps[-1] > 4.2  # the windows are inside the record
    assert not in_blackout.any()
    all_seqs = np.arange(seqs[0], seqs[-1] + 1)
    all_stamps = np.round(all_seqs * 0.01, 9)
    blacked = ((all_stamps >= 3.0) & (all_stamps < 3.5)) | ((all_stamps >= 4.0) & (all_stamps < 4.2))
    lost = 1.0 - len(mocap) / int((~blacked).sum())
    assert 0.03 < lost < 0.2, lost  # --mocap-dropout-prob 0.1
    pos = np.array([m["position_ned"] for m in mocap])
    quat = np.array([m["quaternion_wxyz"] for m in mocap])
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-9)
    noise = pos[:, :2].std(axis=0)
    assert len(mocap) >= 150
    assert np.all((noise > 0.0013) & (noise < 0.003)), noise  # 2 mm, the vehicle at rest
    # Latency: a sample is published once the sim clock reaches stamp + 0.2 s. Zenoh orders
    # samples per key, not across keys, so judge the median age (and the 10 % quantile).
    last_clock = -math.inf
    ages = []
    for kind, e in timeline:
        if kind == "clock":
            last_clock = e["sim_time_s"]
        elif math.isfinite(last_clock):
            ages.append(last_clock - e["stamp"])
    assert ages and np.quantile(ages, 0.1) >= 0.2 - 0.03, np.quantile(ages, 0.1)
    assert np.median(ages) == pytest.approx(0.2, abs=0.02), np.median(ages)
    print(f"clock {len(clocks)} samples, mocap {len(mocap)} samples, lost {lost:.1%}, "
          f"noise {noise * 1000} mm")


def test_arm_states_drive_the_model_and_bad_payloads_are_counted(free_port):
    """In process: SimServer with a real Zenoh session; a second session publishes states."""
    port = free_port()
    tcp = f"tcp/127.0.0.1:{port}"
    ns = f"arms{port}"
    link = LinkConfig("api", "127.0.0.1", 0, "127.0.0.1", free_port(), dict(ONBOARD_RATES_HZ))
    server = SimServer(ServerConfig(namespace=ns, speed=None, links=(link,),
                                    zenoh_listen=(tcp,), zenoh_connect=(),
                                    mocap=MocapConfig(noise_m=0.0, noise_rad=0.0)))
    pub_session = open_session(connect=[tcp])
    try:
        home = server.vehicle.arm_joint_positions("left")
        right_home = server.vehicle.arm_joint_positions("right")
        keys = Keys(ns)
        pub = pub_session.declare_publisher(keys.arm_state("left"))
        target = [0.3, 1.3, 0.2, 0.4]  # near the folded home pose: clear of the ground
        bad = [b"not json", b"[1,2]", json.dumps({"position": [0.1, 0.2]}).encode(),
               json.dumps({"position": [0.1, math.nan, 0, 0]}).encode(),
               json.dumps({"position": ["a", 0, 0, 0]}).encode(),
               json.dumps({"seq": 1, "stamp": 0.0, "position": [0.1, 0, 0, 0]}).encode()]
        deadline = time.monotonic() + 30.0
        seq = 0
        while server.counters["arm_states_applied"] < 5 and time.monotonic() < deadline:
            seq += 1
            status = ArmStatus(mode="track", watchdog=False, clamped=(False,) * 4,
                               at_stop=(False,) * 4, counters={n: 0 for n in COUNTER_NAMES})
            state = ArmState(seq, 0.01 * seq, tuple(target), (0.0,) * 4, (0.0,) * 4,
                             tuple(target), status, side="left")
            pub.put(state.encode())
            for b in bad:
                pub.put(b)
            for _ in range(10):
                server.step_chunk()
            time.sleep(0.01)
        for _ in range(1000):  # 2 s of sim time for the position servos
            server.step_chunk()
        stats = server.stats()
        assert stats["server.arm_states_applied"] >= 5
        assert stats["server.arm_states_dropped"] >= 5 * len(bad)
        np.testing.assert_allclose(server.vehicle.arm_joint_positions("left"), target, atol=0.05)
        # No state for the right arm: it holds its home pose.
        np.testing.assert_allclose(server.vehicle.arm_joint_positions("right"), right_home,
                                   atol=0.02)
        assert not np.allclose(home, target, atol=0.05)
    finally:
        pub_session.close()
        server.close()
