"""MocapClient over a real Zenoh session with a publisher in another process."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
import uuid

import numpy as np

from aerial_interfaces.bus import Clock, open_session
from companion.estimation import StateEstimator
from companion.mocap_client import MocapClient
from tests.support.ports import free_tcp_port, free_udp_port

PUBLISHER = textwrap.dedent(
    """
    import json, sys, time
    from aerial_interfaces.bus import open_session, Keys, encode_json
    ns, endpoint = sys.argv[1], sys.argv[2]
    session = open_session(listen=[endpoint])
    pub = session.declare_publisher(Keys(ns).mocap_pose)
    t0 = time.monotonic()
    seq = 0
    while time.monotonic() - t0 < 20:
        t = time.monotonic()
        pub.put(encode_json({"seq": seq, "stamp": t, "position_ned": [1.0, -2.0, -3.0 - 0.1 * (t - t0)],
                             "quaternion_wxyz": [1.0, 0.0, 0.0, 0.0]}))
        if seq % 10 == 5:
            pub.put(b'{"seq": "x"}')
            pub.put(b"garbage")
        seq += 1
        time.sleep(0.01)
    """
)


def test_mocap_over_zenoh_feeds_the_estimator():
    ns = f"test_{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-c", PUBLISHER, ns, endpoint],
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, stderr=subprocess.PIPE)
    session = open_session(connect=[endpoint])
    client = None
    try:
        # The publisher stamps with its own monotonic clock: the same host clock as Clock() here.
        clock = Clock()
        est = StateEstimator(clock=clock)
        client = MocapClient(session, est, clock, namespace=ns)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (client.accepted < 30 or client.malformed < 6):
            time.sleep(0.05)
            assert proc.poll() is None, proc.stderr.read().decode()
        assert client.accepted >= 30 and client.malformed >= 6
        assert "field 'seq' must be a non-negative integer" in client.last_error or \
            "payload is not JSON" in client.last_error
        e = est.estimate()
        assert e.valid and e.mocap_age_s < 0.5
        np.testing.assert_allclose(e.position_ned[:2], [1.0, -2.0], atol=1e-3)
        assert est.stats().mocap_malformed == client.malformed
    finally:
        if client is not None:
            client.close()
        session.close()
        proc.kill()
        proc.wait(timeout=10)


def test_attach_to_link_feeds_attitude_and_imu():
    from companion.estimation import attach_to_link
    from companion.link import MavlinkConnection
    from tests.support.mini_px4 import MiniPx4

    port = free_udp_port()
    clock = Clock()
    est = StateEstimator(clock=clock)
    conn = MavlinkConnection(f"udpin://127.0.0.1:{port}").start()
    detach = attach_to_link(est, conn, clock)
    peer = MiniPx4(port, telemetry_hz=50.0).start()
    try:
        conn.wait_vehicle(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and est.stats().imu_samples < 10:
            time.sleep(0.02)
        assert est.stats().attitude_samples >= 10 and est.stats().imu_samples >= 10
        from companion.estimation import MocapSample

        assert est.add_mocap(MocapSample(0, clock.now(), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0)))
        e = est.estimate()
        np.testing.assert_allclose([e.roll_rad, e.pitch_rad, e.yaw_rad], [0.01, -0.02, 0.5], rtol=1e-6)
        np.testing.assert_allclose(e.body_rates_frd_rad_s, [0.1, 0.2, 0.3], rtol=1e-6)
        assert e.attitude_source == "autopilot" and e.imu_ok
        detach()
        n = est.stats().attitude_samples
        time.sleep(0.2)
        assert est.stats().attitude_samples == n
    finally:
        conn.close()
        peer.close()
