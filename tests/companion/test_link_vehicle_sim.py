"""The link and the estimator against the real `vehicle-sim` process (real UDP, real Zenoh):
link loss and recovery, arm, take off, OFFBOARD held by the setpoint stream, the estimate against
the simulator's ground truth, land and disarm."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from aerial_interfaces.bus import Clock, open_session
from companion.estimation import StateEstimator, attach_to_link
from companion.link import CommandTemporarilyRejected, LinkState, VehicleLink
from companion.mocap_client import MocapClient
from tests.support.ports import free_tcp_port, free_udp_port
from tests.support.processes import stop_process

pytestmark = pytest.mark.slow
SPEED = 2.0


def wait_for(pred, timeout_s: float, period_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(period_s)
    return bool(pred())


@pytest.fixture
def sim(tmp_path: Path):
    exe = Path(sys.executable).parent / "vehicle-sim"
    api_local, api_remote = free_udp_port(), free_udp_port()
    ns = f"lk{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    log_path = tmp_path / "vehicle-sim.log"
    args = [str(exe), "--speed", str(SPEED), "--seed", "5", "--namespace", ns, "--zenoh-listen", endpoint,
            "--api-local-port", str(api_local), "--api-remote-port", str(api_remote), "--no-gcs-link"]
    with open(log_path, "w") as log:
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)
    try:
        yield proc, api_remote, ns, endpoint, log_path
    finally:
        stop_process(proc, resume=True)


def test_flight_against_vehicle_sim(sim):
    proc, api_port, ns, endpoint, log_path = sim
    events = []
    link = VehicleLink(f"udpin://127.0.0.1:{api_port}", on_event=events.append)
    session = open_session(connect=[endpoint])
    clock = Clock()
    est = StateEstimator(clock=clock)
    mocap = MocapClient(session, est, clock, namespace=ns, feed_clock=True)
    try:
        link.start()
        attach_to_link(est, link.connection, clock)
        try:
            link.wait_vehicle(timeout_s=60)
        except Exception:
            raise AssertionError(f"vehicle-sim did not come up:\n{log_path.read_text()}") from None
        tm = link.telemetry
        assert wait_for(lambda: tm.heartbeat is not None and tm.local_position is not None, 20)
        assert not tm.heartbeat.armed

        # Link loss: freeze the simulator process, then let it go on.
        proc.send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()
        assert wait_for(lambda: link.connection.state is LinkState.LOST, 10)
        assert time.monotonic() - t_stop >= 1.5 - 1.0 / SPEED  # not before the 1.5 s timeout
        proc.send_signal(signal.SIGCONT)
        assert wait_for(lambda: link.connection.state is LinkState.CONNECTED, 20)
        kinds = [e.kind for e in events]
        assert "link_lost" in kinds and "link_regained" in kinds

        # Estimator on the simulator's mocap (latency compensated) and IMU.
        assert wait_for(lambda: est.estimate().valid and est.stats().imu_samples > 20, 20)

        # Arm once the preflight checks pass (SYS_STATUS prearm bit, MAVSDK's is_armable), and
        # retry while PX4 still says "temporarily rejected" (its estimator needs a moment).
        assert wait_for(lambda: tm.sys_status is not None and tm.sys_status.prearm_ok, 30), tm.statustexts()
        deadline = time.monotonic() + 20
        while True:
            try:
                link.commands.arm()
                break
            except CommandTemporarilyRejected as exc:
                assert time.monotonic() < deadline, str(exc)
                assert "Arming denied" in str(exc)
                time.sleep(0.2)
        assert wait_for(lambda: tm.heartbeat.armed, 10)
        link.commands.takeoff(altitude_m=2.0)
        assert wait_for(lambda: tm.local_position.position_ned[2] < -1.8, 40), tm.local_position
        hover = tm.local_position.position_ned
        yaw = tm.attitude.yaw_rad
        assert link.offboard.set_setpoint((hover[0], hover[1], -2.0), yaw, velocity_ned=(0.0, 0.0, 0.0))
        link.start_offboard()
        assert tm.heartbeat.mode == "OFFBOARD"
        target = (hover[0] + 1.0, hover[1], -2.0)
        assert link.offboard.set_setpoint(target, yaw, velocity_ned=(0.0, 0.0, 0.0))
        # The estimate against the ground truth, taken the moment each HIL_STATE_QUATERNION
        # arrives (Telemetry, subscribed first, has already decoded it).
        errors = []

        def on_truth(_msg, _t):
            gt = tm.ground_truth
            if gt is not None and gt.position_ned is not None:
                e = est.estimate()
                errors.append(np.linalg.norm(np.array(e.position_ned) - np.array(gt.position_ned)))

        link.connection.subscribe("HIL_STATE_QUATERNION", on_truth)
        # OFFBOARD is kept for well over COM_OF_LOSS_T while the stream runs.
        t_end = time.monotonic() + 5.0 / SPEED + 2.0
        while time.monotonic() < t_end:
            assert tm.heartbeat.mode == "OFFBOARD", tm.statustexts()
            time.sleep(0.05)
        np.testing.assert_allclose(tm.local_position.position_ned, target, atol=0.3)
        assert len(errors) > 10
        rms = float(np.sqrt(np.mean(np.square(errors))))
        print(f"\nestimate vs vehicle-sim ground truth in OFFBOARD: position RMS {rms * 1000:.1f} mm, "
              f"max {max(errors) * 1000:.1f} mm over {len(errors)} samples")
        assert rms < 0.05
        assert link.offboard.refused_count == 0

        link.commands.land()
        assert wait_for(lambda: not tm.heartbeat.armed, 60), tm.statustexts()
        assert tm.snapshot().extended_sys_state.landed_state == "ON_GROUND"
    finally:
        mocap.close()
        link.close()
        session.close()


def test_request_streams_sets_the_vehicles_rates(sim):
    """CONTROL_STREAMS_HZ through SET_MESSAGE_INTERVAL: what the control loop does not read stops,
    ATTITUDE stays at 100 Hz and LOCAL_POSITION_NED drops to 10 Hz (of sim time); a refusal (PX4
    answers FAILED for HEARTBEAT) is returned and reported, not raised."""
    from companion.link.vehicle import CONTROL_STREAMS_HZ

    proc, api_port, *_ = sim
    events = []
    link = VehicleLink(f"udpin://127.0.0.1:{api_port}", on_event=events.append)
    seen: list[tuple[str, int]] = []
    try:
        link.start()
        link.wait_vehicle(timeout_s=60)
        assert wait_for(lambda: link.telemetry.attitude is not None, 20)
        assert link.request_streams() == {}
        time.sleep(0.5)  # what was already on the wire

        def on_any(msg, _t):
            seen.append((msg.get_type(), getattr(msg, "time_boot_ms", -1)))

        unsubscribe = link.connection.subscribe("*", on_any)
        assert wait_for(lambda: sum(1 for n, _ in seen if n == "ATTITUDE") >= 300, 30)
        unsubscribe()
        att_t = [t for n, t in seen if n == "ATTITUDE"]
        sim_s = (att_t[-1] - att_t[0]) / 1000.0
        counts = {n: sum(1 for m, _ in seen if m == n) for n, _ in seen}
        off = [n for n, r in CONTROL_STREAMS_HZ.items() if r < 0]
        assert not any(counts.get(n) for n in off), counts
        assert len(att_t) / sim_s == pytest.approx(100.0, rel=0.15), counts
        assert counts.get("LOCAL_POSITION_NED", 0) / sim_s == pytest.approx(10.0, abs=3.0), counts
        assert counts.get("HIGHRES_IMU", 0) / sim_s == pytest.approx(50.0, rel=0.2), counts

        refused = link.request_streams({"HEARTBEAT": 2.0})
        assert list(refused) == ["HEARTBEAT"] and "FAILED" in refused["HEARTBEAT"].upper(), refused
        assert any(e.kind == "stream_refused" and "HEARTBEAT" in e.message for e in events)
        with pytest.raises(ValueError, match="unknown MAVLink message 'NOT_A_MESSAGE'"):
            link.request_streams({"NOT_A_MESSAGE": 1.0})
    finally:
        link.close()
