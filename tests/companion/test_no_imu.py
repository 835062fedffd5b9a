"""Issue 10's "no IMU" failure, reproduced without flying.

What the log of the failing flight showed: 0.2 s into execute the estimate was degraded with
"no IMU" for 1.1 s, no vehicle setpoint left for 1.118 s, PX4 held ("Offboard signal lost") and
the companion stood down as for a takeover. Its mechanism: the control loop stepped on a clock
that ran ahead of the MAVLink frames it had read. The frames came on a receive thread of their
own; whenever that thread (or the loop, or the simulator left running after its peer timeout)
fell behind, the loop judged the newest IMU sample by the loop's clock and found it old: "no
IMU", a degraded estimate, and a loop that stopped streaming until it recovered.

The fix, tested here with real UDP sockets and a fake clock:

* the loop reads MAVLink on its own thread, at each tick, up to the frame the simulator says it
  sent for that tick (``MavlinkConnection(threaded=False).pump(until_seq)``), so in lockstep the
  IMU of a tick is in the estimator before the step, however late the datagram arrives (within
  the 50 ms grace for a lost one);
* the estimate's "no IMU" is a property of the inputs' sim times, not of scheduling: the same
  samples at the same tick give the same estimate;
* with a degraded estimate the loop keeps flying the coasting estimate, and the setpoint stream
  never pauses while the loop runs (``OffboardStream.keep_alive`` at every tick), so PX4's
  offboard-loss timer cannot fire because of the companion's own pause.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav2

from companion.estimation import EstimatorConfig, MocapSample, StateEstimator
from companion.link.connection import MavlinkConnection
from companion.link.offboard import OffboardStream
from tests.support.ports import free_udp_port


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _link(clock: FakeClock) -> tuple[MavlinkConnection, mavutil.mavfile]:
    port = free_udp_port()
    conn = MavlinkConnection(f"udpin://127.0.0.1:{port}", threaded=False, time_source=clock).start()
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    vehicle.mav.heartbeat_send(mav2.MAV_TYPE_HEXAROTOR, mav2.MAV_AUTOPILOT_PX4, 0, 0, mav2.MAV_STATE_STANDBY)
    deadline = time.monotonic() + 5.0
    while conn.last_seq_from(1, 1) is None:
        conn.pump()
        assert time.monotonic() < deadline, "the vehicle's heartbeat never arrived"
        time.sleep(0.001)
    return conn, vehicle


def _imu(vehicle: mavutil.mavfile, t_s: float) -> int:
    """Send one HIGHRES_IMU stamped ``t_s``; returns its 8-bit header sequence."""
    seq = vehicle.mav.seq
    vehicle.mav.highres_imu_send(int(t_s * 1e6), 0.0, 0.0, -9.80665, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 1013.0, 0.0, 0.0, 20.0, 0x1FF)
    return seq


def test_a_tick_holds_the_imu_the_vehicle_sent_for_it_even_when_it_arrives_late() -> None:
    clock = FakeClock()
    conn, vehicle = _link(clock)
    try:
        got: list[float] = []
        conn.subscribe("HIGHRES_IMU", lambda m, _t: got.append(m.time_usec / 1e6))
        # the vehicle's IMU of tick 0.10 s leaves 20 ms after the loop is ready for the tick
        seq = vehicle.mav.seq
        sender = threading.Timer(0.02, _imu, args=(vehicle, 0.10))
        sender.start()
        # what the old loop did: read what had arrived and step: no IMU for this tick
        conn.pump()
        assert got == []
        # the lockstep loop: the tick names the frame, the pump waits for it (within the grace)
        conn.pump(until_seq=seq, grace_s=2.0)
        sender.join()
        assert got == [0.10]
        assert conn.sync_grace_expired == 0
        # a frame that never comes (a lost datagram) costs the grace once, then is not waited for
        t0 = time.monotonic()
        conn.pump(until_seq=(seq + 5) % 256, grace_s=0.05)
        assert time.monotonic() - t0 >= 0.05 and conn.sync_grace_expired == 1
        conn.pump(until_seq=(seq + 6) % 256, grace_s=0.05)
        assert conn.sync_grace_expired == 1  # out of sync: no second wait
        seq2 = _imu(vehicle, 0.11)
        conn.pump(until_seq=seq2, grace_s=2.0)
        deadline = time.monotonic() + 2.0
        while 0.11 not in got and time.monotonic() < deadline:  # back in sync once its frame is there
            conn.pump()
        assert got == [0.10, 0.11]
    finally:
        conn.close()
        vehicle.close()


def _estimator_at(imu_times: list[float], t_s: float) -> tuple[bool, bool]:
    est = StateEstimator(EstimatorConfig())
    for k in range(int(round(t_s / 0.01)) + 1):
        t = k * 0.01
        est.add_attitude(0.0, 0.0, 0.0, t_s=t)
        if any(abs(t - ti) < 1e-9 for ti in imu_times):
            est.add_imu([0.0, 0.0, -9.80665], t_s=t)
        est.add_mocap(MocapSample(k, t, (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0)), received_s=t + 0.005)
    e = est.estimate(t_s)
    return bool(e.imu_ok), bool(e.degraded)


def test_no_imu_is_a_matter_of_the_samples_sim_times_not_of_scheduling() -> None:
    """The estimate at a tick depends only on the samples and their sim times: with every IMU
    sample up to the tick it has its IMU; with the IMU 1.1 s behind the loop's clock (what the
    old receive thread's stall left) it is degraded, "no IMU", exactly as the failing flight's
    log showed."""
    every = [k * 0.01 for k in range(301)]
    assert _estimator_at(every, 3.0) == (True, False)
    assert _estimator_at(every, 3.0) == _estimator_at(every, 3.0)
    behind = [t for t in every if t <= 1.9 + 1e-9]
    imu_ok, degraded = _estimator_at(behind, 3.0)
    assert not imu_ok and degraded


def test_the_setpoint_stream_never_pauses_while_the_loop_ticks() -> None:
    """A degraded estimate, a hold, a wait for a mode change: whatever the loop does in a tick,
    its end-of-tick keep-alive re-sends the last setpoint once a stream period has passed in the
    loop's time, so the vehicle never sees a pause of the companion's own making."""
    clock = FakeClock()
    port = free_udp_port()
    vehicle = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    conn = MavlinkConnection(f"udpout://127.0.0.1:{port}", threaded=False, time_source=clock).start()
    try:
        stream = OffboardStream(conn, rate_hz=50.0, time_source=clock)
        assert not stream.keep_alive()  # nothing to keep alive before the first setpoint
        assert stream.set_setpoint([1.0, 2.0, -1.5], 0.3, send_immediately=True)
        sent = 1
        for k in range(1, 151):  # 1.5 s of 10 ms ticks with no new setpoint (the loop holding)
            clock.t = k * 0.01
            sent += int(stream.keep_alive())
        assert sent == 76  # every other tick: 50 Hz
        assert stream.longest_pause_since(0.0) == 0.0  # no gap over 50 ms
        got = []
        deadline = time.monotonic() + 5.0
        while len(got) < sent and time.monotonic() < deadline:
            m = vehicle.recv_match(type="SET_POSITION_TARGET_LOCAL_NED", blocking=True, timeout=0.2)
            if m is not None:
                got.append(m)
        assert len(got) == sent
        np.testing.assert_allclose([[m.x, m.y, m.z, m.yaw] for m in got], [[1.0, 2.0, -1.5, 0.3]] * sent, rtol=1e-6)
    finally:
        conn.close()
        vehicle.close()
