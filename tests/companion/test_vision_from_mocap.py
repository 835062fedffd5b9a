"""What reaches the autopilot as vision is the motion-capture sample, not the fused estimate.

Real parts: a publisher process on a real Zenoh session sends mocap samples; the companion's
MocapClient (pumped, as in the loop) feeds its StateEstimator while a MiniPx4 on a real UDP
socket streams ATTITUDE and HIGHRES_IMU into the same estimator; the loop's own vision step
(:func:`companion.control.aerial.forward_vision`) sends to that MiniPx4, which records what
arrives. The samples are tilted 0.3 rad in roll and jump 5 cm between samples while PX4's
ATTITUDE says level: the fused estimate differs from every sample, so only the sample's own
values can match what the autopilot receives.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
import time
import uuid

import numpy as np

from aerial_interfaces.bus import Clock, open_session
from aerial_interfaces.frames import euler_zyx_to_quat
from companion.control.aerial import forward_vision
from companion.estimation import EstimatorConfig, StateEstimator, attach_to_link
from companion.link import VehicleLink
from companion.mocap_client import MocapClient
from tests.support.mini_px4 import MiniPx4
from tests.support.ports import free_tcp_port, free_udp_port

ROLL_RAD, PITCH_RAD = 0.3, -0.1

PUBLISHER = textwrap.dedent(
    """
    import math, sys, time
    from aerial_interfaces.bus import open_session, Keys, encode_json
    from aerial_interfaces.frames import euler_zyx_to_quat
    ns, endpoint = sys.argv[1], sys.argv[2]
    session = open_session(listen=[endpoint])
    pub = session.declare_publisher(Keys(ns).mocap_pose)
    for seq in range(100000):
        stamp = time.monotonic() - 0.004          # captured 4 ms before it is sent
        q = euler_zyx_to_quat(0.3, -0.1, 0.02 * seq)
        x = 1.0 + 0.05 * (seq % 2)                 # a 5 cm jitter the filter smooths
        pub.put(encode_json({"seq": seq, "stamp": stamp, "position_ned": [x, -2.0, -3.0 - 0.001 * seq],
                             "quaternion_wxyz": [float(v) for v in q]}))
        time.sleep(0.01)
    """
)


def _sample_pose(seq: int) -> tuple[list[float], tuple[float, float, float]]:
    return [1.0 + 0.05 * (seq % 2), -2.0, -3.0 - 0.001 * seq], (ROLL_RAD, PITCH_RAD, 0.02 * seq)


def test_the_autopilot_receives_the_mocap_sample_not_the_fused_estimate():
    ns = f"test_{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-c", PUBLISHER, ns, endpoint],
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, stderr=subprocess.PIPE)
    port = free_udp_port()
    clock = Clock()
    link = VehicleLink(f"udpin://127.0.0.1:{port}")
    link.start()
    peer = MiniPx4(port, heartbeat_hz=5.0, telemetry_hz=50.0).start()
    session = open_session(connect=[endpoint])
    client = None
    try:
        link.wait_vehicle(timeout_s=10)
        # PX4's ATTITUDE stays the estimate's attitude for the whole test however the machine
        # schedules this process (the 0.2 s default falls back to the mocap attitude: the
        # fallback has its own tests), and the first sample is taken once one has come
        est = StateEstimator(EstimatorConfig(attitude_timeout_s=3600.0), clock=clock)
        detach = attach_to_link(est, link.connection, clock)
        deadline = time.monotonic() + 30
        while est.stats().attitude_samples == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert est.stats().attitude_samples > 0, "no ATTITUDE from the MiniPx4 in 30 s"
        client = MocapClient(session, est, clock, namespace=ns, pumped=True)
        sent = []
        estimates = []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and len(sent) < 12:
            assert proc.poll() is None, proc.stderr.read().decode()
            client.wait_for_sample(0.2)
            client.pump()
            if forward_vision(client, link.vision):
                sent.append(client.latest_sample)
                estimates.append(est.estimate())
        detach()
        sent_seqs = [sample.seq for sample in sent]
        assert len(sent_seqs) >= 12, f"forwarded {len(sent_seqs)} samples in 30 s"
        assert sent_seqs == sorted(set(sent_seqs)), "a sample was forwarded twice or out of order"
        # The same sample is never forwarded twice, however often the loop asks.
        assert not forward_vision(client, link.vision) or client.latest_sample.seq not in sent_seqs
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(peer.messages("VISION_POSITION_ESTIMATE")) < len(sent_seqs):
            time.sleep(0.01)
        got = [r.msg for r in peer.messages("VISION_POSITION_ESTIMATE")][: len(sent_seqs)]
        assert len(got) == len(sent_seqs)
        assert peer.messages("ODOMETRY") == [], "the fused estimate went out as ODOMETRY"
        for sample, m, e in zip(sent, got, estimates, strict=True):
            position_ned, (roll, pitch, yaw) = _sample_pose(sample.seq)
            np.testing.assert_allclose([m.x, m.y, m.z], position_ned, rtol=0, atol=1e-6)
            np.testing.assert_allclose([m.roll, m.pitch, m.yaw],
                                       [roll, pitch, math.remainder(yaw, 2 * math.pi)], atol=1e-6)
            assert m.reset_counter == 0
            assert m.covariance[0] == m.covariance[6] == m.covariance[11] > 0
            # the capture stamp, not the send time and not the estimate's time
            assert m.usec == round(sample.stamp * 1e6)
            # ... and it is not the fused estimate: PX4's ATTITUDE (level) is in that one
            assert e.attitude_source == "autopilot"
            q_est = np.asarray(e.quaternion_wxyz)
            q_sample = euler_zyx_to_quat(roll, pitch, yaw)
            assert abs(abs(float(np.dot(q_est, q_sample))) - 1.0) > 1e-4
    finally:
        if client is not None:
            client.close()
        session.close()
        link.close()
        peer.close()
        proc.kill()
        proc.wait(timeout=10)
