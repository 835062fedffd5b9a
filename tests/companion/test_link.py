"""The MAVLink link over real UDP against a PX4-like pymavlink peer (tests.support.mini_px4.MiniPx4):
heartbeats, telemetry, commands with retries and typed errors, mode confirmation, the offboard
stream, ODOMETRY and link loss. The peer is used for the faults the simulator cannot produce."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from companion.link import (
    TYPE_MASK_POSITION_VELOCITY_YAW,
    TYPE_MASK_POSITION_YAW,
    CommandDenied,
    CommandFailed,
    CommandTemporarilyRejected,
    CommandTimeout,
    CommandUnsupported,
    LinkState,
    ModeChangeTimeout,
    SigningConfig,
    VehicleLink,
    custom_mode_of,
)
from companion.link._mav import mavlink
from tests.support.mini_px4 import MiniPx4
from tests.support.ports import free_udp_port


def wait_for(pred, timeout_s: float = 10.0, period_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(period_s)
    return pred()


@pytest.fixture
def pair(request):
    """A started VehicleLink listening on a free port and a MiniPx4 sending to it."""
    opts = getattr(request, "param", {})
    port = free_udp_port()
    events = []
    link = VehicleLink(f"udpin://127.0.0.1:{port}", on_event=events.append,
                       link_timeout_s=opts.get("link_timeout_s", 1.5))
    link.start()
    peer = MiniPx4(port, heartbeat_hz=opts.get("heartbeat_hz", 5.0)).start()
    try:
        link.wait_vehicle(timeout_s=10)
        yield link, peer, events
    finally:
        link.close()
        peer.close()


def test_heartbeats_and_telemetry(pair):
    link, peer, events = pair
    assert link.connection.vehicle_ids == (1, 1)
    assert wait_for(lambda: link.telemetry.snapshot().local_position is not None
                    and link.telemetry.snapshot().extended_sys_state is not None)
    tm = link.telemetry.snapshot()
    assert tm.heartbeat.mode == "AUTO.LOITER"
    assert tm.heartbeat.custom_mode == 0x3040000 and tm.heartbeat.base_mode == 1 | 16 | 8 | 4
    assert tm.heartbeat.armed is False and tm.heartbeat.system_status_name == "STANDBY"
    np.testing.assert_allclose([tm.attitude.roll_rad, tm.attitude.pitch_rad, tm.attitude.yaw_rad],
                               [0.01, -0.02, 0.5], rtol=1e-6)
    np.testing.assert_allclose(tm.imu.accel_frd_m_s2, [0.1, 0.2, -9.81], rtol=1e-6)
    assert tm.extended_sys_state.landed_state == "ON_GROUND"
    assert any(e.kind == "vehicle_found" for e in events)
    # Our heartbeat: MAVLink 2, onboard controller, system 1 component 191, at 1 Hz.
    assert wait_for(lambda: len(peer.messages("HEARTBEAT")) >= 2, timeout_s=5)
    hb = peer.messages("HEARTBEAT")[0].msg
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 191)
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER and hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 magic
    rates = link.connection.message_rates_hz(window_s=1.0)
    assert rates["ATTITUDE"] > 5.0 and link.connection.heartbeat_age_s() < 1.5


def test_arm_takeoff_land_as_px4_expects(pair):
    link, peer, _ = pair
    link.commands.arm()
    assert peer.armed
    link.commands.takeoff(altitude_m=3.0)
    assert peer.params["MIS_TAKEOFF_ALT"] == pytest.approx(3.0)
    assert peer.mode == "AUTO.TAKEOFF" and peer.in_air
    takeoff = [r.msg for r in peer.messages("COMMAND_LONG") if r.msg.command == mavlink.MAV_CMD_NAV_TAKEOFF]
    assert len(takeoff) == 1 and all(math.isnan(getattr(takeoff[0], f"param{i}")) for i in range(1, 8))
    assert (takeoff[0].target_system, takeoff[0].target_component) == (1, 1)
    assert wait_for(lambda: link.telemetry.heartbeat.armed and link.telemetry.heartbeat.mode == "AUTO.TAKEOFF")
    # Disarming in the air is refused; the message quotes the vehicle's STATUSTEXT.
    with pytest.raises(CommandDenied) as info:
        link.commands.disarm()
    assert str(info.value) == ("disarm (MAV_CMD 400) failed: MAV_RESULT_DENIED "
                               "(vehicle says: 'Disarming denied: not landed')")
    link.commands.disarm(force=True)
    assert not peer.armed
    forced = peer.messages("COMMAND_LONG")[-1].msg
    assert (forced.param1, forced.param2) == (0.0, 21196.0)
    link.commands.land()
    assert peer.mode == "AUTO.LAND"
    assert link.telemetry.statustexts()[-1].text == "Disarming denied: not landed"


def test_retries_then_success_and_timeout(pair):
    link, peer, events = pair
    peer.faults.drop_commands = 2
    link.commands.arm()  # third try answered
    arms = [r.msg for r in peer.messages("COMMAND_LONG")]
    assert [m.confirmation for m in arms] == [0, 1, 2]
    assert link.commands.retry_count == 2
    assert sum(e.kind == "command_retry" for e in events) == 2
    assert peer.armed
    peer.faults.drop_commands = 3
    with pytest.raises(CommandTimeout) as info:
        link.commands.land()
    assert str(info.value) == ("land (MAV_CMD 21) failed: MAV_RESULT_TIMEOUT "
                               "(no COMMAND_ACK after 3 tries of 0.5 s)")
    assert info.value.result is None and info.value.command_name == "land"


@pytest.mark.parametrize(
    ("result", "error", "name"),
    [
        (mavlink.MAV_RESULT_DENIED, CommandDenied, "DENIED"),
        (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, CommandTemporarilyRejected, "TEMPORARILY_REJECTED"),
        (mavlink.MAV_RESULT_UNSUPPORTED, CommandUnsupported, "UNSUPPORTED"),
        (mavlink.MAV_RESULT_FAILED, CommandFailed, "FAILED"),
        (6, CommandFailed, "CANCELLED"),
    ],
)
def test_results_map_to_typed_errors(pair, result, error, name):
    link, peer, _ = pair
    peer.faults.results[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] = result
    with pytest.raises(error) as info:
        link.commands.arm()
    assert str(info.value) == f"arm (MAV_CMD 400) failed: MAV_RESULT_{name}"
    assert info.value.result == result and info.value.command_id == 400
    assert len(peer.messages("COMMAND_LONG")) == 1  # a refusal is not retried


def test_offboard_needs_the_stream_and_the_stream_keeps_it(pair):
    link, peer, events = pair
    link.commands.arm()
    # Without setpoints PX4 refuses OFFBOARD.
    with pytest.raises(CommandTemporarilyRejected, match="set_mode OFFBOARD .*TEMPORARILY_REJECTED"):
        link.commands.set_mode("OFFBOARD")
    assert link.offboard.set_setpoint((1.0, 2.0, -3.0), 0.5, velocity_ned=(0.1, 0.2, -0.3))
    link.start_offboard()
    assert peer.mode == "OFFBOARD" and link.telemetry.heartbeat.mode == "OFFBOARD"
    # Held for longer than COM_OF_LOSS_T (1 s) while the stream runs...
    t_end = time.monotonic() + 1.6
    while time.monotonic() < t_end:
        assert peer.mode == "OFFBOARD"
        time.sleep(0.05)
    # ...and lost once it stops (so the stream is what kept it).
    link.offboard.stop()
    assert wait_for(lambda: peer.mode == "AUTO.LOITER", timeout_s=5)
    assert wait_for(lambda: link.telemetry.heartbeat.mode == "AUTO.LOITER", timeout_s=5)


def test_mode_change_confirmed_by_heartbeat_or_times_out(pair):
    link, peer, _ = pair
    link.commands.set_mode("POSCTL")
    assert link.telemetry.heartbeat.mode == "POSCTL"
    peer.faults.ignore_mode_changes = True
    t0 = time.monotonic()
    with pytest.raises(ModeChangeTimeout) as info:
        link.commands.set_mode("AUTO.LAND", confirm_timeout_s=1.2)
    assert time.monotonic() - t0 >= 1.2
    assert str(info.value) == ("set_mode AUTO.LAND (MAV_CMD 176) failed: MAV_RESULT_ACCEPTED "
                               "(accepted, but the heartbeat still shows POSCTL after 1.2 s)")
    requests = [r for r in peer.messages("COMMAND_LONG") if r.msg.command == 176 and r.msg.param2 == 4]
    # Re-requested every 300 ms: at least 3 requests in 1.2 s even on a loaded machine.
    assert len(requests) >= 3
    assert all((r.msg.param1, r.msg.param2, r.msg.param3) == (1.0, 4.0, 6.0) for r in requests)


def test_setpoint_fields_on_the_wire_and_nan_never_sent(pair):
    link, peer, events = pair
    off = link.offboard
    assert off.set_setpoint((1.5, -2.0, -4.0), -1.2, velocity_ned=(0.5, 0.25, -0.125))
    off.start()
    assert wait_for(lambda: len(peer.messages("SET_POSITION_TARGET_LOCAL_NED")) >= 10)
    bad = [((math.nan, 0.0, -1.0), 0.0, None), ((0.0, 0.0, -1.0), math.inf, None),
           ((0.0, 0.0, -1.0), 0.0, (0.0, -math.inf, 0.0)), ((0.0, 0.0), 0.0, None),
           (("a", 0.0, 0.0), 0.0, None)]
    for pos, yaw, vel in bad:
        assert off.set_setpoint(pos, yaw, velocity_ned=vel) is False
    assert off.refused_count == len(bad)
    assert off.last_refusal == "position_ned must be 3 numbers, got ('a', 0.0, 0.0)"
    refused = [e for e in events if e.kind == "setpoint_refused"]
    assert len(refused) == 1 and "holding the last valid setpoint" in refused[0].message
    n_before = len(peer.messages("SET_POSITION_TARGET_LOCAL_NED"))
    assert wait_for(lambda: len(peer.messages("SET_POSITION_TARGET_LOCAL_NED")) >= n_before + 10)
    msgs = [r.msg for r in peer.messages("SET_POSITION_TARGET_LOCAL_NED")]
    for m in msgs:
        assert m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
        assert m.type_mask == TYPE_MASK_POSITION_VELOCITY_YAW == 0x9C0
        assert (m.target_system, m.target_component) == (1, 1)
        np.testing.assert_allclose([m.x, m.y, m.z, m.vx, m.vy, m.vz, m.yaw],
                                   [1.5, -2.0, -4.0, 0.5, 0.25, -0.125, -1.2], rtol=1e-6)
        assert (m.afx, m.afy, m.afz, m.yaw_rate) == (0.0, 0.0, 0.0, 0.0)
    # Position-only setpoints use MAVSDK's mask.
    assert off.set_setpoint((0.0, 0.0, -2.0), 0.0)
    assert wait_for(lambda: peer.messages("SET_POSITION_TARGET_LOCAL_NED")[-1].msg.type_mask
                    == TYPE_MASK_POSITION_YAW == 0x9F8)
    # The stream runs at its fixed rate (50 Hz; the bound is loose for a loaded machine).
    times = [r.time_s for r in peer.messages("SET_POSITION_TARGET_LOCAL_NED")]
    span = times[-1] - times[0]
    assert len(times) <= 50.0 * span + 5


def test_odometry_fields_and_rate_limit(pair):
    link, peer, _ = pair
    yaw = math.pi / 2  # nose east: a north velocity is to the body's left (-y in FRD)
    q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    t0 = time.monotonic()
    attempts = 0
    while time.monotonic() - t0 < 0.5:
        link.vision.send_pose(12.345678, (1.0, 2.0, -3.0), q, (1.0, 0.0, 0.5), (0.01, 0.02, 0.03))
        attempts += 1
        time.sleep(0.002)
    elapsed = time.monotonic() - t0
    assert link.vision.sent_count <= 30.0 * elapsed + 1 and link.vision.sent_count >= 1
    assert link.vision.skipped_count == attempts - link.vision.sent_count
    assert not link.vision.send_pose(1.0, (math.nan, 0, 0), q, (0, 0, 0), (0, 0, 0))
    assert wait_for(lambda: len(peer.messages("ODOMETRY")) == link.vision.sent_count)
    m = peer.messages("ODOMETRY")[0].msg
    assert m.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_VISION == 2
    assert m.frame_id == mavlink.MAV_FRAME_LOCAL_NED and m.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
    assert m.time_usec == 12345678
    np.testing.assert_allclose([m.x, m.y, m.z], [1.0, 2.0, -3.0])
    np.testing.assert_allclose(list(m.q), q, atol=1e-7)
    np.testing.assert_allclose([m.vx, m.vy, m.vz], [0.0, -1.0, 0.5], atol=1e-6)
    np.testing.assert_allclose([m.rollspeed, m.pitchspeed, m.yawspeed], [0.01, 0.02, 0.03], rtol=1e-6)
    cov = list(m.pose_covariance)
    np.testing.assert_allclose([cov[0], cov[6], cov[11], cov[15], cov[18], cov[20]],
                               [1e-4, 1e-4, 1e-4, 4e-4, 4e-4, 4e-4], rtol=1e-5)
    assert all(math.isfinite(c) for c in cov)


@pytest.mark.parametrize("pair", [{"link_timeout_s": 0.6, "heartbeat_hz": 10.0}], indirect=True)
def test_link_loss_declared_within_timeout_and_regained(pair):
    link, peer, events = pair
    states = []
    link.connection.add_link_state_callback(lambda s, t: states.append((s, t)))
    assert link.connection.state is LinkState.CONNECTED
    peer.faults.silent = True
    assert wait_for(lambda: link.connection.state is LinkState.LOST, timeout_s=10)
    lost = [e for e in events if e.kind == "link_lost"]
    assert len(lost) == 1 and lost[0].level == "error"
    last_hb = link.connection._last_vehicle_heartbeat_s
    # Declared after the timeout, and promptly (the watchdog runs every 20 ms; slack for load).
    delay = states[0][1] - last_hb
    assert states[0][0] is LinkState.LOST and 0.6 <= delay < 0.6 + 1.0
    assert lost[0].message.startswith("no vehicle heartbeat for 0.6")
    peer.faults.silent = False
    assert wait_for(lambda: link.connection.state is LinkState.CONNECTED, timeout_s=10)
    assert states[-1][0] is LinkState.CONNECTED
    regained = [e for e in events if e.kind == "link_regained"]
    assert len(regained) == 1 and "back after" in regained[0].message
    assert link.connection.stats().link_losses == 1


def test_garbage_never_kills_the_receive_thread(pair):
    link, peer, _ = pair
    rng = np.random.default_rng(7)
    good = peer.conn.mav.attitude_encode(1, 0.3, 0.2, 0.1, 0, 0, 0).pack(peer.conn.mav)
    corrupted = bytearray(good)
    corrupted[-1] ^= 0xFF  # bad CRC
    for _ in range(30):
        peer.send_raw(rng.integers(0, 256, size=int(rng.integers(1, 300)), dtype=np.uint8).tobytes())
    peer.send_raw(good[:7])  # truncated
    peer.send_raw(bytes(corrupted))
    peer.send_raw(b"\xfd" + b"\xff" * 20)
    assert wait_for(lambda: link.connection.stats().bad_frames >= 3)
    n = link.connection.stats().by_type.get("ATTITUDE", 0)
    assert wait_for(lambda: link.connection.stats().by_type.get("ATTITUDE", 0) > n + 5)
    assert link.connection.state is LinkState.CONNECTED
    link.commands.arm()  # and commands still work
    assert peer.armed


def test_signed_link():
    port = free_udp_port()
    key = bytes(range(32))
    link = VehicleLink(f"udpin://127.0.0.1:{port}", signing=SigningConfig(secret_key=key)).start()
    good = MiniPx4(port, heartbeat_hz=10.0)
    good.conn.setup_signing(key, sign_outgoing=True)
    try:
        good.start()
        link.wait_vehicle(timeout_s=10)
        link.commands.arm()
        assert good.armed
        assert good.messages("COMMAND_LONG")[0].msg.get_signed()
    finally:
        link.close()
        good.close()
    # Unsigned frames are rejected when signing is on.
    port = free_udp_port()
    link = VehicleLink(f"udpin://127.0.0.1:{port}", signing=SigningConfig(secret_key=key)).start()
    plain = MiniPx4(port, heartbeat_hz=20.0).start()
    try:
        time.sleep(0.5)
        assert link.connection.state is LinkState.CONNECTING
        assert link.telemetry.heartbeat is None
    finally:
        link.close()
        plain.close()


def test_mode_names_used_on_the_wire(pair):
    link, peer, _ = pair
    link.commands.set_mode("hold")
    assert peer.custom_mode == custom_mode_of("AUTO.LOITER")


def test_send_immediately_without_waiting_for_the_stream_tick(pair):
    link, peer, _ = pair
    off = link.offboard
    assert not off.is_streaming
    assert off.set_setpoint((0.0, 1.0, -1.0), 0.25, velocity_ned=(0.0, 0.0, 0.0), send_immediately=True)
    assert wait_for(lambda: len(peer.messages("SET_POSITION_TARGET_LOCAL_NED")) == 1)
    m = peer.messages("SET_POSITION_TARGET_LOCAL_NED")[0].msg
    np.testing.assert_allclose([m.x, m.y, m.z, m.yaw], [0.0, 1.0, -1.0, 0.25])
    time.sleep(0.2)
    assert len(peer.messages("SET_POSITION_TARGET_LOCAL_NED")) == 1  # no stream: nothing else
    # a refused setpoint is never sent, even "immediately"
    assert not off.set_setpoint((0.0, math.nan, -1.0), 0.0, send_immediately=True)
    time.sleep(0.2)
    assert len(peer.messages("SET_POSITION_TARGET_LOCAL_NED")) == 1


def test_stream_skips_its_tick_when_the_loop_just_sent(pair):
    """The keep-alive adds nothing while a faster control loop sends its own setpoints
    (send_immediately every 5 ms, the stream's period is 20 ms), and takes over once it stops."""
    link, peer, _ = pair
    off = link.offboard
    assert off.set_setpoint((0.0, 0.0, -1.0), 0.0)
    off.start()
    assert wait_for(lambda: off.sent_count >= 5)  # streaming on its own
    loop_sends = 0
    before = off.sent_count
    for k in range(200):
        assert off.set_setpoint((0.0, 0.001 * k, -1.0), 0.0, send_immediately=True)
        loop_sends += 1
        time.sleep(0.005)
    stream_sends = off.sent_count - before - loop_sends
    assert 0 <= stream_sends <= loop_sends // 8, (stream_sends, loop_sends)  # without the skip: ~50
    resumed = off.sent_count
    assert wait_for(lambda: off.sent_count >= resumed + 5)  # the keep-alive is back on its own
    assert wait_for(lambda: len(peer.messages("SET_POSITION_TARGET_LOCAL_NED")) >= off.sent_count - 2)


def test_chunked_statustext_is_reassembled(pair):
    link, peer, _ = pair
    long_text = "Arming denied: " + "x" * 40 + " and the last chunk"  # 74 characters
    chunks = [long_text[:50].encode(), long_text[50:].encode()]
    for seq, chunk in enumerate(chunks):
        peer.send(peer.conn.mav.statustext_encode(4, chunk, 7, seq))
    peer.send(peer.conn.mav.statustext_encode(6, b"short one", 0, 0))
    assert wait_for(lambda: len(link.telemetry.statustexts()) >= 2)
    texts = [s.text for s in link.telemetry.statustexts()]
    assert texts[-2:] == [long_text, "short one"]
    assert link.telemetry.statustexts()[-2].severity_name == "WARNING"


class _FedClock:
    """The companion's real sim clock (aerial_interfaces.bus.Clock), fed clock samples at ``speed`` of real time
    every 10 ms by a thread (as vehicle-sim does on Zenoh) until ``stall()``."""

    def __init__(self, speed: float) -> None:
        import threading

        from aerial_interfaces.bus import Clock

        self.clock, self.speed = Clock(), speed
        self._stop = threading.Event()
        self._w0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.01):
            t = 5.0 + (time.monotonic() - self._w0) * self.speed
            self.clock.on_clock_sample(b'{"sim_time_s":%r,"speed":%r}' % (t, self.speed))

    def stall(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


@pytest.mark.parametrize("pair", [{"link_timeout_s": 0.6}], indirect=True)
def test_link_loss_against_a_simulation_slower_than_real_time(pair):
    """vehicle-sim in lockstep on a loaded machine runs slower than real time, and its heartbeat is
    periodic in sim time: at 0.25x the link is lost after 0.6 s of *sim* time (2.4 s of wall), not
    0.6 s of wall (which would be a false loss at every heartbeat). A simulator that stops (no
    clock sample for SIM_CLOCK_STALL_S) is lost on the wall clock again."""
    from companion.link import SIM_CLOCK_STALL_S

    link, peer, events = pair
    fed = _FedClock(0.25)
    conn = link.connection
    states = []
    conn.add_link_state_callback(lambda s, t: states.append((s, t)))
    try:
        conn.sim_clock = fed.clock
        assert wait_for(lambda: fed.clock.is_sim)
        time.sleep(0.5)  # heartbeats stamped on both clocks
        assert conn._last_vehicle_heartbeat.sim_s is not None
        peer.faults.silent = True
        assert wait_for(lambda: conn.state is LinkState.LOST, timeout_s=10)
        delay = states[0][1] - conn._last_vehicle_heartbeat_s
        print(f"\n0.25x simulation: link lost {delay:.2f} s (wall) after the last heartbeat")
        assert states[0][0] is LinkState.LOST and 0.6 / 0.25 - 0.1 <= delay < 0.6 / 0.25 + 1.0, delay
        lost = [e for e in events if e.kind == "link_lost"]
        assert lost[-1].message.startswith("no vehicle heartbeat for 0.6"), lost[-1].message
        peer.faults.silent = False
        assert wait_for(lambda: conn.state is LinkState.CONNECTED, timeout_s=10)
        # the simulator stops: its clock stands still, the wall clock rules
        fed.stall()
        time.sleep(0.2)
        peer.faults.silent = True
        assert wait_for(lambda: conn.state is LinkState.LOST, timeout_s=10)
        delay = states[-1][1] - conn._last_vehicle_heartbeat_s
        print(f"stopped simulation: link lost {delay:.2f} s (wall) after the last heartbeat")
        assert states[-1][0] is LinkState.LOST
        assert 0.6 - 0.05 <= delay < max(0.6, SIM_CLOCK_STALL_S) + 1.0, delay
    finally:
        conn.sim_clock = None
        fed.stall()


def test_mode_change_wait_allows_for_a_simulation_slower_than_real_time(pair):
    link, peer, _ = pair
    fed = _FedClock(0.25)
    try:
        link.connection.sim_clock = fed.clock
        assert wait_for(lambda: fed.clock.is_sim)
        peer.faults.ignore_mode_changes = True
        t0 = time.monotonic()
        with pytest.raises(ModeChangeTimeout, match=r"still shows .* after 0.4 s"):
            link.commands.set_mode("AUTO.LAND", confirm_timeout_s=0.4)
        waited = time.monotonic() - t0
        print(f"\n0.25x simulation: mode change given up after {waited:.2f} s of wall time (0.4 s of sim)")
        assert waited >= 0.4 / 0.25 - 0.05, waited
    finally:
        link.connection.sim_clock = None
        fed.stall()


def test_vehicle_age_is_the_smaller_of_wall_and_sim_unless_the_sim_clock_stopped_or_went_back():
    from aerial_interfaces.bus import Clock
    from companion.link import SIM_CLOCK_STALL_S, MavlinkConnection

    wall = [100.0]
    conn = MavlinkConnection(f"udpin://127.0.0.1:{free_udp_port()}", time_source=lambda: wall[0])
    assert conn.vehicle_age_s(conn.vehicle_stamp()) == 0.0  # no sim clock: the wall clock
    clock = Clock()
    clock.on_clock_sample(b'{"sim_time_s": 10.0, "speed": 0.5}')
    conn.sim_clock = clock
    since = conn.vehicle_stamp()
    assert since.wall_s == 100.0 and since.sim_s is not None and 10.0 <= since.sim_s <= 10.02
    wall[0] = 102.0
    clock.on_clock_sample(b'{"sim_time_s": 10.5, "speed": 0.5}')
    np.testing.assert_allclose(conn.vehicle_age_s(since), 10.5 - since.sim_s, atol=0.021)  # 0.5x: sim
    clock.on_clock_sample(b'{"sim_time_s": 20.0, "speed": 4.0}')
    assert conn.vehicle_age_s(since) == 2.0  # faster than real time: the wall age
    clock.on_clock_sample(b'{"sim_time_s": 10.6, "speed": 0.5}')  # 9.4 s back: a restart
    assert clock.now() < since.sim_s + 1.0
    clock.on_clock_sample(b'{"sim_time_s": 1.0, "speed": 0.5}')
    assert conn.vehicle_age_s(since) == 2.0  # the sim went back: the wall age
    since = conn.vehicle_stamp()
    wall[0] = 105.0
    time.sleep(SIM_CLOCK_STALL_S + 0.05)  # no sample since: a stopped simulator
    assert conn.vehicle_age_s(since) == 3.0
