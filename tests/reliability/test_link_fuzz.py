"""MAVLink fuzzing of the companion's link (issue 7, "Bad input"): 10,000 frames over real UDP into
a :class:`companion.link.VehicleLink` that a small PX4-like pymavlink peer
(:class:`tests.support.mini_px4.MiniPx4`) is talking to, from the peer's own socket:

* 2,500 datagrams of random bytes;
* 2,500 frames with valid MAVLink 2 framing (CRC right) and random payloads: known message ids
  (random fields, truncated payloads) and unknown ones, from the vehicle's ids and others;
* 2,500 frames with wrong ids: COMMAND_ACKs for someone else, telemetry and heartbeats from
  other systems, commands to other systems;
* 2,500 telemetry frames from the vehicle with NaN and infinite fields (ATTITUDE, HIGHRES_IMU,
  LOCAL_POSITION_NED, HIL_STATE_QUATERNION) and HEARTBEATs with bad modes.

Meanwhile a :class:`companion.estimation.StateEstimator` is fed by the link (``attach_to_link``)
and by motion capture. Afterwards: the link is still connected and sees the real heartbeat,
commands still get their ACK (while DENIED ACKs for another system fly past), no telemetry record
holds NaN or infinity, the counters account for the junk, and the estimate is finite and right.
The figures are printed (``-s``).
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from collections import Counter
from typing import Any

import numpy as np
import pytest

from aerial_interfaces.bus import Clock
from companion.estimation import MocapSample, StateEstimator, attach_to_link
from companion.link import VehicleLink
from companion.link._mav import mavlink
from tests.support.mini_px4 import MiniPx4
from tests.support.ports import free_port

N_PER_KIND = 2500
SEED = 20261213
VEHICLE = (1, 1)
MOCAP_POSITION_NED = (1.0, -2.0, -3.0)
TELEMETRY = ("ATTITUDE", "HIGHRES_IMU", "LOCAL_POSITION_NED", "HIL_STATE_QUATERNION")


class FrameFactory:
    """Builds the fuzz frames; remembers what it built (kinds, foreign and NaN counts)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.seq = 0
        self.known_ids = sorted(mavlink.mavlink_map)
        self.counts: Counter[str] = Counter()

    def _encoder(self, sysid: int, compid: int) -> Any:
        mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.seq = self.seq
        self.seq = (self.seq + 1) % 256
        return mav

    def _other_system(self) -> int:
        return int(self.rng.integers(2, 256))

    # ---------------------------------------------------------------- kinds
    def random_bytes(self) -> bytes:
        self.counts["random_bytes"] += 1
        return self.rng.bytes(int(self.rng.integers(1, 281)))

    def random_payload(self) -> bytes:
        rng = self.rng
        foreign = rng.random() < 0.5
        sysid, compid = (self._other_system(), int(rng.integers(0, 256))) if foreign else VEHICLE
        if rng.random() < 0.8:
            msgid = int(rng.choice(self.known_ids))
            cls = mavlink.mavlink_map[msgid]
            size, crc_extra = cls.unpacker.size, cls.crc_extra
            self.counts["random_payload_known_foreign" if foreign else "random_payload_known_vehicle"] += 1
        else:
            msgid = int(rng.integers(0, 1 << 24))
            while msgid in mavlink.mavlink_map:
                msgid = int(rng.integers(0, 1 << 24))
            size, crc_extra = int(rng.integers(1, 256)), int(rng.integers(0, 256))
            self.counts["random_payload_unknown_id"] += 1
        payload = rng.bytes(int(rng.integers(1, size + 1)))
        header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, self.seq, sysid, compid,
                             msgid & 0xFFFF, msgid >> 16)
        self.seq = (self.seq + 1) % 256
        crc = mavlink.x25crc(header[1:])
        crc.accumulate(payload)
        crc.accumulate(bytes([crc_extra]))
        return header + payload + struct.pack("<H", crc.crc)

    def wrong_ids(self) -> bytes:
        rng = self.rng
        kind = int(rng.integers(0, 5))
        other = self._other_system()
        if kind == 0:  # an ACK (DENIED) for another system's command, from the vehicle
            mav = self._encoder(*VEHICLE)
            msg = mav.command_ack_encode(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED,
                                         0, 0, other, int(rng.integers(0, 256)))
            self.counts["ack_for_another_system"] += 1
        elif kind == 1:  # telemetry from another system (finite, but not our vehicle's)
            mav = self._encoder(other, 1)
            msg = mav.attitude_encode(0, 1.234, -1.234, 2.5, 3.0, 3.0, 3.0)
            self.counts["foreign_telemetry"] += 1
        elif kind == 2:  # another autopilot's heartbeat
            mav = self._encoder(other, 1)
            msg = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                       mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0x06040000, 4)
            self.counts["foreign_heartbeat"] += 1
        elif kind == 3:  # a command from another system to our vehicle (not for the companion)
            mav = self._encoder(other, 190)
            msg = mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
            self.counts["foreign_command"] += 1
        else:  # a setpoint from the vehicle to another system
            mav = self._encoder(*VEHICLE)
            msg = mav.set_position_target_local_ned_encode(0, other, 1, 1, 0, 5.0, 5.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0)
            self.counts["setpoint_to_another_system"] += 1
        return msg.pack(mav)

    def non_finite(self) -> bytes:
        rng = self.rng
        mav = self._encoder(*VEHICLE)
        bad = [math.nan, math.inf, -math.inf]

        def floats(n: int) -> list[float]:
            v = list(rng.normal(0.0, 1.0, n))
            for i in rng.choice(n, size=int(rng.integers(1, n + 1)), replace=False):
                v[int(i)] = bad[int(rng.integers(0, 3))]
            return v

        kind = int(rng.integers(0, 7))
        if kind == 5:  # finite but absurd: a corrupt frame whose CRC happens to be right
            msg = mav.highres_imu_encode(0, *(float(x) for x in rng.choice([-1, 1], 3) * 10.0 ** rng.uniform(4, 38, 3)),
                                         0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1013.0, 0.0, 0.0, 20.0, 0x1FF)
            self.counts["huge_HIGHRES_IMU"] += 1
        elif kind == 6:
            msg = mav.attitude_encode(0, *(float(x) for x in rng.choice([-1, 1], 6) * 10.0 ** rng.uniform(2, 38, 6)))
            self.counts["huge_ATTITUDE"] += 1
        elif kind == 0:
            msg = mav.attitude_encode(0, *floats(6))
            self.counts["nan_ATTITUDE"] += 1
        elif kind == 1:
            f = floats(9)
            msg = mav.highres_imu_encode(0, *f, 1013.0, 0.0, 0.0, 20.0, 0x1FF)
            self.counts["nan_HIGHRES_IMU"] += 1
        elif kind == 2:
            msg = mav.local_position_ned_encode(0, *floats(6))
            self.counts["nan_LOCAL_POSITION_NED"] += 1
        elif kind == 3:
            q = floats(4)
            r = floats(3)
            msg = mav.hil_state_quaternion_encode(0, q, r[0], r[1], r[2], 473977420, 85455940, 488000,
                                                  0, 0, 0, 0, 0, 0, 0, 0)
            self.counts["nan_HIL_STATE_QUATERNION"] += 1
        else:  # a heartbeat from the vehicle with a nonsense mode and state
            msg = mav.heartbeat_encode(int(rng.integers(0, 256)), mavlink.MAV_AUTOPILOT_PX4,
                                       int(rng.integers(0, 256)), int(rng.integers(0, 1 << 32)),
                                       int(rng.integers(0, 256)))
            self.counts["bad_mode_HEARTBEAT"] += 1
        return msg.pack(mav)


def _udp_socket_row(port: int) -> list[str]:
    with open("/proc/net/udp") as f:
        for line in f.readlines()[1:]:
            cols = line.split()
            if int(cols[1].split(":")[1], 16) == port:
                return cols
    raise AssertionError(f"no UDP socket on port {port}")


def _kernel_drops(port: int) -> int:
    """Datagrams the kernel dropped on our UDP socket (last column of /proc/net/udp)."""
    return int(_udp_socket_row(port)[-1])


def _receive_queue_bytes(port: int) -> int:
    """Bytes waiting in our UDP socket's receive queue (tx_queue:rx_queue column)."""
    return int(_udp_socket_row(port)[4].split(":")[1], 16)


def _all_finite(record: Any) -> bool:
    for v in vars(record).values():
        seq = v if isinstance(v, tuple) else (v,)
        if any(isinstance(x, float) and not math.isfinite(x) for x in seq):
            return False
    return True


@pytest.fixture
def rig():
    port = free_port(socket.SOCK_DGRAM)
    link = VehicleLink(f"udpin://127.0.0.1:{port}", command_timeout_s=0.5, command_tries=3).start()
    peer = MiniPx4(port, heartbeat_hz=5.0, telemetry_hz=50.0).start()
    clock = Clock()
    estimator = StateEstimator(clock=clock)
    detach = attach_to_link(estimator, link.connection, clock)
    try:
        yield port, link, peer, estimator, clock
    finally:
        detach()
        peer.close()
        link.close()


def test_ten_thousand_bad_frames_leave_the_link_working(rig) -> None:
    port, link, peer, estimator, clock = rig
    link.wait_vehicle(timeout_s=10)
    assert link.connection.vehicle_ids == VEHICLE

    # Motion capture at 100 Hz all along, so the estimator is running while the junk arrives.
    stop = threading.Event()
    q_yaw = (math.cos(0.25), 0.0, 0.0, math.sin(0.25))  # yaw 0.5 rad, as the peer's ATTITUDE

    worst_error_m = [0.0]  # largest |estimate - mocap| seen by a 100 Hz reader, as the loop reads it
    mocap_gap_s = [0.0]  # longest interval between two mocap samples fed (a loaded machine stalls this thread)

    def mocap() -> None:
        seq = 0
        last = None
        while not stop.is_set():
            now = clock.now()
            if last is not None:
                mocap_gap_s[0] = max(mocap_gap_s[0], now - last)
            last = now
            estimator.add_mocap(MocapSample(seq, now, MOCAP_POSITION_NED, q_yaw))
            seq += 1
            est = estimator.estimate()
            if est.valid:
                err = float(np.max(np.abs(np.asarray(est.position_ned) - MOCAP_POSITION_NED)))
                worst_error_m[0] = max(worst_error_m[0], err if math.isfinite(err) else math.inf)
            stop.wait(0.01)

    mocap_thread = threading.Thread(target=mocap, daemon=True)
    mocap_thread.start()

    rng = np.random.default_rng(SEED)
    factory = FrameFactory(rng)
    makers = [factory.random_bytes, factory.random_payload, factory.wrong_ids, factory.non_finite]
    order = np.repeat(np.arange(4), N_PER_KIND)
    rng.shuffle(order)
    frames = [makers[int(k)]() for k in order]
    assert len(frames) == 4 * N_PER_KIND == 10_000

    before = link.connection.stats()
    nonfinite_before = link.telemetry.non_finite_dropped()
    drops_before = _kernel_drops(port)
    t0 = time.monotonic()
    for i, frame in enumerate(frames):
        peer.send_raw(frame)
        if i % 25 == 24:
            # A fast link, not a flood the kernel must drop: wait while the receive queue is
            # more than a quarter full (the default buffer holds ~200 small datagrams).
            time.sleep(0.001)
            deadline = time.monotonic() + 5
            while _receive_queue_bytes(port) > 50_000 and time.monotonic() < deadline:
                time.sleep(0.001)
    t_sent = time.monotonic()

    def settled() -> tuple[int, int, int]:  # counters only the fuzz moves (not the peer's traffic)
        s = link.connection.stats()
        return s.bad_frames, s.foreign_frames, sum(link.telemetry.non_finite_dropped().values())

    last, last_change = settled(), time.monotonic()
    while time.monotonic() - last_change < 0.3 and time.monotonic() - t_sent < 20:
        time.sleep(0.05)
        now = settled()
        if now != last:
            last, last_change = now, time.monotonic()
    t_done = last_change
    after = link.connection.stats()
    nonfinite = {k: v - nonfinite_before.get(k, 0) for k, v in link.telemetry.non_finite_dropped().items()}
    kernel_drops = _kernel_drops(port) - drops_before

    # 1. The link is alive and hears the real vehicle.
    t_check = time.monotonic()
    deadline = t_check + 5
    while (link.telemetry.heartbeat is None or link.telemetry.heartbeat.received_s < t_check
           or link.telemetry.heartbeat.mode != "AUTO.LOITER"):
        assert time.monotonic() < deadline, f"no real heartbeat after the fuzz: {link.telemetry.heartbeat}"
        time.sleep(0.01)
    assert link.link_ok and link.connection.vehicle_ids == VEHICLE
    assert after.link_losses == before.link_losses

    # 2. Commands still get their ACK, while DENIED ACKs for another system fly past.
    mav_other = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    flood_stop = threading.Event()

    def deny_for_others() -> None:
        while not flood_stop.is_set():
            peer.send_raw(mav_other.command_ack_encode(
                mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED, 0, 0, 42, 191).pack(mav_other))
            flood_stop.wait(0.002)

    flooder = threading.Thread(target=deny_for_others, daemon=True)
    flooder.start()
    try:
        link.commands.arm()
        deadline = time.monotonic() + 5
        while not (link.telemetry.heartbeat and link.telemetry.heartbeat.armed):
            assert time.monotonic() < deadline, "the peer never reported armed"
            time.sleep(0.01)
        link.commands.disarm()
    finally:
        flood_stop.set()
        flooder.join(2)
    assert peer.commands_seen >= 2 and not peer.armed

    # 3. No telemetry record holds NaN or infinity; the NaN frames were dropped and counted.
    snap = link.telemetry.snapshot()
    for name in ("heartbeat", "attitude", "imu", "local_position", "ground_truth", "sys_status"):
        rec = getattr(snap, name)
        assert rec is None or _all_finite(rec), f"{name} holds a non-finite field: {rec}"
    # pymavlink parses a UDP link as a byte stream: a junk datagram ending in a partial header
    # swallows the start of the next datagram, whose frame then fails its CRC (a bad frame,
    # counted). So only most of the NaN frames reach the telemetry filter; none gets past it.
    for msg_type in TELEMETRY:
        sent = factory.counts[f"nan_{msg_type}"]
        assert sent > 250
        assert 0.5 * sent <= nonfinite.get(msg_type, 0) <= sent + factory.counts["random_payload_known_vehicle"], (
            msg_type, nonfinite, sent)
    # Telemetry from other systems never reached the vehicle's records.
    assert snap.attitude is not None and snap.attitude.roll_rad != pytest.approx(1.234)

    # 4. The counters account for the junk.
    bad = after.bad_frames - before.bad_frames
    foreign = after.foreign_frames - before.foreign_frames
    received = after.messages_received - before.messages_received
    n_foreign_sent = sum(factory.counts[k] for k in ("foreign_telemetry", "foreign_heartbeat", "foreign_command"))
    junk = factory.counts["random_bytes"] + factory.counts["random_payload_unknown_id"]
    assert bad >= 0.9 * junk, (bad, factory.counts)
    assert 0.5 * n_foreign_sent <= foreign <= n_foreign_sent + factory.counts["random_payload_known_foreign"], (
        foreign, n_foreign_sent)

    # 5. The estimator was not poisoned: 0.5 s more of good data, then a finite, right estimate.
    time.sleep(0.5)
    stop.set()
    mocap_thread.join(2)
    est = estimator.estimate()
    assert est.valid
    # Never thrown off, not even for one control step: the absurd IMU/ATTITUDE frames were dropped.
    # The plausible junk that passes (a finite specific force near 0 g reads as free fall) can
    # only move the estimate while mocap is away: by at most g t^2 / 2 over the longest gap of
    # this test's own 100 Hz mocap thread (10 ms: 0.5 mm; a machine that stalls it 230 ms: 0.26 m).
    bound_m = 0.25 + 0.5 * 9.81 * mocap_gap_s[0] ** 2
    assert worst_error_m[0] < bound_m, (f"the estimate strayed {worst_error_m[0]:.3g} m from the mocap position "
                                        f"(bound {bound_m:.3g} m, longest mocap gap {mocap_gap_s[0] * 1000:.0f} ms)")
    assert estimator.stats().imu_dropped >= factory.counts["huge_HIGHRES_IMU"] // 2
    values = np.concatenate([np.asarray(est.position_ned), np.asarray(est.velocity_ned),
                             np.asarray(est.quaternion_wxyz)])
    assert np.all(np.isfinite(values)), est
    np.testing.assert_allclose(est.position_ned, MOCAP_POSITION_NED, atol=0.05)
    np.testing.assert_allclose(est.velocity_ned, (0.0, 0.0, 0.0), atol=0.5)
    np.testing.assert_allclose(abs(float(np.dot(est.quaternion_wxyz, q_yaw))), 1.0, atol=0.05)

    print(
        f"\n[link fuzz] {len(frames)} frames sent in {t_sent - t0:.2f} s, all handled "
        f"{t_done - t0:.2f} s after the first; kernel drops {kernel_drops}; "
        f"bad frames counted {bad}; foreign-system frames dropped {foreign}; decoded messages "
        f"{received} (includes the peer's own traffic); NaN/inf telemetry dropped {sum(nonfinite.values())} "
        f"{dict(sorted(nonfinite.items()))} of {sum(factory.counts[f'nan_{m}'] for m in TELEMETRY)} sent; callback errors {after.callback_errors - before.callback_errors}; "
        f"receive errors {after.receive_errors - before.receive_errors}; worst estimate error "
        f"{worst_error_m[0]:.4f} m (longest mocap gap {mocap_gap_s[0] * 1000:.0f} ms); IMU samples dropped by the estimator {estimator.stats().imu_dropped}; kinds {dict(sorted(factory.counts.items()))}"
    )
