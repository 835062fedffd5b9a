"""MAVLink fuzzing of the simulator process (issue 7): 10,000 bad frames, then MAVSDK flies it.

A `vehicle-sim` process hovers in OFFBOARD (a pymavlink client streams the hold setpoint) while
10,000 datagrams arrive on its API link, seeded (numpy default_rng):

* 2,000 datagrams of random bytes (1..280 bytes);
* 3,000 frames with valid framing and CRC and random payloads: a random message id of the common
  dialect with random field bytes, decoded and re-encoded by pymavlink (the target ids of the
  messages the simulator acts on are set to another system: a random, finite but valid setpoint
  for *this* vehicle is a legitimate command, not a fuzz case);
* 1,500 frames for other targets (system 2..255, or component 2..255): arm, force-disarm, land,
  mode changes, setpoints, attitude targets, parameter changes;
* 2,000 frames with NaN, +inf or -inf in every field of every setpoint (SET_POSITION_TARGET_LOCAL_NED,
  SET_ATTITUDE_TARGET), vision message (ODOMETRY, VISION_POSITION_ESTIMATE), PARAM_SET and the
  parameters of the commands (COMMAND_LONG and COMMAND_INT);
* 1,500 valid frames truncated or with a flipped byte.

Then: the process is alive, the vehicle stayed on its hold point (< 0.3 m), its mode and armed
state did not change, heartbeats still come at their rate, commands are still acknowledged; the
client lands it; MAVSDK (mavsdk.asyncio) connects, arms, takes off and lands it. Frames sent,
dropped by reason (the simulator's own counters, from its SIGUSR1 stats line) and the time are
printed.
"""

from __future__ import annotations

import asyncio
import math
import struct
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pymavlink.dialects.v20 import common as M
from pymavlink.generator.mavcrc import x25crc

from tests.reliability.test_signing import sim_stats
from tests.vehicle_sim.conftest import MavClient, SetpointStreamer, SimLauncher
from tests.vehicle_sim.test_mavsdk_offboard import _until

SPEED = 3.0
ALT_M = 2.5
POS_MASK = 0x9F8
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
OFFBOARD_CUSTOM_MODE = 6 << 16
COUNTS = {"random_bytes": 2000, "random_payload": 3000, "wrong_target": 1500, "nonfinite": 2000,
          "truncated_or_corrupted": 1500}
BAD = (math.nan, math.inf, -math.inf)
SYNC_EVERY = 50
SYNC_STAMP = 10**15
#: Messages the simulator acts on: random payloads for them go to another system.
ACTED_ON = {
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
    M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT, M.MAVLINK_MSG_ID_SET_MODE,
    M.MAVLINK_MSG_ID_PARAM_SET,
}
#: Acted on without a target id (external vision): covered by the NaN / inf category instead.
NO_TARGET_ACTED_ON = {M.MAVLINK_MSG_ID_ODOMETRY, M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE}


def _pack(mav: M.MAVLink, msg) -> bytes:
    buf = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return buf


def _raw_frame(msg_id: int, payload: bytes, seq: int) -> bytes:
    """A MAVLink 2 frame with a correct CRC around ``payload`` (system 245, component 190)."""
    cls = M.mavlink_map[msg_id]
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq & 0xFF, 245, 190,
                         msg_id & 0xFFFF, msg_id >> 16)
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([cls.crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)


def _random_payload(rng: np.random.Generator, mav: M.MAVLink, decoder: M.MAVLink,
                    ids: list[int]) -> tuple[int, bytes]:
    msg_id = ids[int(rng.integers(len(ids)))]
    size = M.mavlink_map[msg_id].unpacker.size
    payload = rng.integers(0, 256, int(rng.integers(1, size + 1)), dtype=np.uint8).tobytes()
    frame = _raw_frame(msg_id, payload, mav.seq)
    try:
        msg = decoder.decode(bytearray(frame))
        if msg_id in ACTED_ON:
            msg.target_system = int(rng.integers(2, 256))
        elif hasattr(msg, "target_system") and rng.random() < 0.5:
            msg.target_system, msg.target_component = 1, int(rng.choice([0, 1]))
        return msg_id, _pack(mav, msg)
    except Exception:  # a field pymavlink cannot re-encode: send the raw, CRC-valid frame
        mav.seq = (mav.seq + 1) % 256
        return msg_id, frame


def _setpoint(x, y, z, *, mask=POS_MASK, target=(1, 1), v=(0, 0, 0), a=(0, 0, 0), yaw=0.0,
              yaw_rate=0.0):
    return M.MAVLink_set_position_target_local_ned_message(
        0, target[0], target[1], M.MAV_FRAME_LOCAL_NED, mask, x, y, z, *v, *a, yaw, yaw_rate)


def _wrong_target(rng: np.random.Generator, i: int, far) -> M.MAVLink_message:
    if i % 2:
        target = (int(rng.integers(2, 256)), int(rng.choice([0, 1])))
    else:
        target = (1, int(rng.integers(2, 256)))
    kind = i % 8
    if kind == 0:
        return M.MAVLink_command_long_message(*target, 400, 0, 0, 21196, 0, 0, 0, 0, 0)
    if kind == 1:
        return M.MAVLink_command_long_message(*target, 21, 0, *[0.0] * 7)
    if kind == 2:
        return M.MAVLink_command_long_message(*target, 176, 0, CUSTOM, 5, 0, 0, 0, 0, 0)
    if kind == 3:
        return M.MAVLink_command_int_message(*target, 0, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    if kind == 4:
        return _setpoint(*far, target=target)
    if kind == 5:
        return M.MAVLink_set_attitude_target_message(0, *target, 0, [0.7, 0.7, 0, 0], 0, 0, 0, 0.9)
    if kind == 6:
        return M.MAVLink_param_set_message(*target, b"MPC_XY_P", 9.0, M.MAV_PARAM_TYPE_REAL32)
    return M.MAVLink_set_mode_message(target[0] if target[0] != 1 else 2, CUSTOM, 5 << 16 | 3 << 24)


_SP_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")
#: Commands whose parameters must be finite (NaN is not "use the default" for them).
_COMMANDS = (400, 176, 511, 512, 178, 179, 183)


def _nonfinite(i: int, hold) -> M.MAVLink_message:
    bad = BAD[i % 3]
    kind = (i // 3) % 7
    n = i // 21
    if kind == 0:  # every field of SET_POSITION_TARGET_LOCAL_NED, all fields used
        vals = dict(zip(_SP_FIELDS, [*hold, 0, 0, 0, 0, 0, 0, 0, 0], strict=True))
        vals[_SP_FIELDS[n % len(_SP_FIELDS)]] = bad
        return _setpoint(vals["x"], vals["y"], vals["z"], mask=0x0000,
                         v=(vals["vx"], vals["vy"], vals["vz"]),
                         a=(vals["afx"], vals["afy"], vals["afz"]),
                         yaw=vals["yaw"], yaw_rate=vals["yaw_rate"])
    if kind == 1:  # SET_ATTITUDE_TARGET: each quaternion component, rate and the thrust
        q, rates, thrust = [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.5
        j = n % 8
        if j < 4:
            q[j] = bad
        elif j < 7:
            rates[j - 4] = bad
        else:
            thrust = bad
        return M.MAVLink_set_attitude_target_message(0, 1, 1, 0, q, *rates, thrust)
    if kind == 2:  # COMMAND_LONG: each of the 7 parameters of each command
        p = [0.0] * 7
        p[n % 7] = bad
        command = _COMMANDS[(n // 7) % len(_COMMANDS)]
        if command == 400:
            p[0] = bad  # arm/disarm: param1 decides, it must not be read as "arm"
        return M.MAVLink_command_long_message(1, 1, command, 0, *p)
    if kind == 3:  # COMMAND_INT: params 1..4 and z are floats
        p = [0.0] * 5
        p[n % 5] = bad
        command = _COMMANDS[(n // 5) % len(_COMMANDS)]
        if command == 400:
            p[0] = bad
        return M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_LOCAL_NED, command, 0, 0,
                                             *p[:4], 0, 0, p[4])
    if kind == 4:
        vals = [hold[0], hold[1], hold[2], 0.0, 0.0, 0.0]
        vals[n % 6] = bad
        return M.MAVLink_vision_position_estimate_message(0, *vals, [0.0] * 21, 0)
    if kind == 5:
        pos = [hold[0], hold[1], hold[2]]
        q = [1.0, 0.0, 0.0, 0.0]
        vel = [0.0] * 6
        j = n % 13
        if j < 3:
            pos[j] = bad
        elif j < 7:
            q[j - 3] = bad
        else:
            vel[j - 7] = bad
        return M.MAVLink_odometry_message(
            0, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, *pos, q, *vel, [0.0] * 21, [0.0] * 21,
            0, M.MAV_ESTIMATOR_TYPE_VISION, 100)
    return M.MAVLink_param_set_message(1, 1, b"MPC_XY_P", bad, M.MAV_PARAM_TYPE_REAL32)


def _frames(rng: np.random.Generator, hold) -> list[tuple[str, bytes]]:
    mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
    decoder = M.MAVLink(None)
    far = (hold[0] + 40.0, hold[1] - 30.0, hold[2] + 2.0)
    ids = sorted(set(M.mavlink_map) - NO_TARGET_ACTED_ON)
    out: list[tuple[str, bytes]] = []
    for _ in range(COUNTS["random_bytes"]):
        out.append(("random_bytes",
                    rng.integers(0, 256, int(rng.integers(1, 281)), dtype=np.uint8).tobytes()))
    id_counts: Counter[int] = Counter()
    for _ in range(COUNTS["random_payload"]):
        msg_id, data = _random_payload(rng, mav, decoder, ids)
        id_counts[msg_id] += 1
        out.append(("random_payload", data))
    for i in range(COUNTS["wrong_target"]):
        out.append(("wrong_target", _pack(mav, _wrong_target(rng, i, far))))
    for i in range(COUNTS["nonfinite"]):
        out.append(("nonfinite", _pack(mav, _nonfinite(i, hold))))
    valid = [_pack(mav, _setpoint(*far)),
             _pack(mav, M.MAVLink_command_long_message(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)),
             _pack(mav, M.MAVLink_command_long_message(1, 1, 21, 0, *[math.nan] * 7)),
             _pack(mav, M.MAVLink_set_mode_message(1, CUSTOM, 5 << 16 | 3 << 24))]
    for i in range(COUNTS["truncated_or_corrupted"]):
        frame = bytearray(valid[i % len(valid)])
        if i % 2:
            out.append(("truncated_or_corrupted", bytes(frame[: int(rng.integers(1, len(frame)))])))
        else:
            pos = int(rng.integers(1, len(frame)))
            frame[pos] ^= int(rng.integers(1, 256))
            out.append(("truncated_or_corrupted", bytes(frame)))
    assert len(id_counts) > 150, "random payloads cover most of the dialect"
    order = rng.permutation(len(out))
    return [out[int(k)] for k in order]


async def _mavsdk_flight(port: int) -> dict:
    out: dict = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, action = TelemetryAsync(system), ActionAsync(system)

        async def armable():
            h = await tel.health()
            return h.is_armable and h.is_local_position_ok

        await _until(armable, 30.0, "armable")

        async def home_known():
            # health says the local position is OK from SYS_STATUS / ESTIMATOR_STATUS, which can
            # come before MAVSDK's first LOCAL_POSITION_NED: until then its position is NaN
            out["home"] = await tel.position_velocity_ned()
            return math.isfinite(out["home"].position.down_m)

        await _until(home_known, 30.0, "a local position")
        home = out.pop("home")
        await action.set_takeoff_altitude(ALT_M)
        await action.arm()
        await _until(tel.armed, 10.0, "armed")
        await action.takeoff()

        async def up():
            pv = await tel.position_velocity_ned()
            out["climb"] = (pv.position.down_m, home.position.down_m, await tel.flight_mode())
            return pv.position.down_m < home.position.down_m - 1.5

        try:
            await _until(up, 60.0, "take-off")
        except AssertionError as exc:
            raise AssertionError(f"{exc}: down, home down, mode {out.get('climb')}") from None
        pv = await tel.position_velocity_ned()
        out["takeoff_down_m"] = pv.position.down_m - home.position.down_m
        await action.land()

        async def disarmed():
            return not await tel.armed()

        await _until(disarmed, 90.0, "landed and disarmed")
        pv = await tel.position_velocity_ned()
        out["landed_down_m"] = pv.position.down_m - home.position.down_m
    return out


@pytest.mark.e2e
@pytest.mark.timeout(240)
def test_sim_survives_10000_fuzzed_frames_and_mavsdk_flies_it(tmp_path: Path):
    rng = np.random.default_rng(77)
    launcher = SimLauncher(tmp_path)
    sim = launcher("--no-zenoh", speed=SPEED, zenoh_listen=False)
    client = MavClient(sim.api_remote_port)
    streamer = SetpointStreamer(client, 0.0)
    try:
        client.wait_peer(30.0)
        home = client.recv("LOCAL_POSITION_NED", 10.0)
        hold = (home.x, home.y, home.z - ALT_M)
        client.arm()
        assert client.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7).result == 0
        client.wait_position(hold, 0.3, 40.0)
        streamer.set(M.MAV_FRAME_LOCAL_NED, POS_MASK, *hold)
        streamer.start()
        client.collect(0.3)
        assert client.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0).result == 0
        client.wait_position(hold, 0.15, 30.0, settled_m_s=0.1)

        frames = _frames(rng, hold)
        before = sim_stats(sim)
        client.drain()
        sent: Counter[str] = Counter()
        max_err = 0.0
        heartbeats_during = 0
        t0 = time.monotonic()
        sync_mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
        for k, (category, data) in enumerate(frames):
            client.send_raw(data)
            sent[category] += 1
            if k % SYNC_EVERY == SYNC_EVERY - 1:
                # Flow control: a PING after every SYNC_EVERY frames, and wait for its answer (the
                # link is in order), so the kernel never drops a datagram the simulator has not
                # had the time to read.
                stamp = SYNC_STAMP + k
                client.send_raw(_pack(sync_mav, M.MAVLink_ping_message(stamp, k & 0xFFFF, 0, 0)))
                deadline = time.monotonic() + 5.0
                answered = False
                while not answered and time.monotonic() < deadline:
                    for m in client._read():
                        if m.get_type() == "LOCAL_POSITION_NED":
                            max_err = max(max_err, math.dist((m.x, m.y, m.z), hold))
                        elif m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1:
                            heartbeats_during += 1
                        elif m.get_type() == "PING" and m.time_usec == stamp:
                            answered = True
                assert answered, f"no PING answer after {k + 1} fuzzed frames"
        fuzz_s = time.monotonic() - t0
        after_window = client.collect(3.0)
        for m in after_window:
            if m.get_type() == "LOCAL_POSITION_NED":
                max_err = max(max_err, math.dist((m.x, m.y, m.z), hold))
        heartbeats_after = [m for m in after_window
                            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
        stats = sim_stats(sim)
        assert sim.proc.poll() is None, sim.log()

        # Still serving: heartbeat rate (1 Hz of sim time = SPEED Hz of wall time, >= 1 Hz of
        # wall time whatever the load), OFFBOARD and armed, on the hold point, commands ACKed.
        assert len(heartbeats_after) >= 2, f"{len(heartbeats_after)} heartbeats in 3 s"
        hb = heartbeats_after[-1]
        assert hb.custom_mode == OFFBOARD_CUSTOM_MODE and hb.base_mode & ARMED, hb
        assert max_err < 0.3, f"the vehicle moved {max_err:.3f} m under fuzzing"
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        streamer.stop()
        assert client.command(M.MAV_CMD_NAV_LAND, *[math.nan] * 7).result == 0
        client.heartbeat(cond=lambda m: not m.base_mode & ARMED, timeout_s=40.0)
        client.close()

        delta = {k: stats.get(k, 0) - before.get(k, 0) for k in stats}
        n = len(frames)
        assert n == 10_000
        # every datagram reached the simulator (plus the flow-control PINGs and commands)
        assert delta["api.rx.datagrams"] >= n + n // SYNC_EVERY, delta
        dropped = {k.removeprefix("api.rx."): v for k, v in delta.items()
                   if v and (k.startswith("api.rx.dropped.") or k in (
                       "api.rx.garbage_bytes", "api.rx.unknown_messages"))}
        refused = {k: v for k, v in delta.items() if v and k.startswith(("rx.", "tx.ack."))
                   and k not in ("rx.heartbeat",)}
        assert delta.get("rx.handler_errors", 0) == 0, refused
        assert delta["api.rx.dropped.truncated"] >= COUNTS["truncated_or_corrupted"] // 2
        assert delta["api.rx.dropped.crc_or_payload"] >= 0.9 * COUNTS["truncated_or_corrupted"] // 2
        assert delta["rx.other_target"] >= COUNTS["wrong_target"] * 5 // 8
        for name in ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET", "ODOMETRY",
                     "VISION_POSITION_ESTIMATE"):
            assert delta[f"rx.nonfinite.{name}"] > 0, name
        assert delta["rx.param_rejected"] >= COUNTS["nonfinite"] // 7 - 1
        assert delta.get("rx.setpoints.attitude", 0) == 0

        t1 = time.monotonic()
        flight = asyncio.run(_mavsdk_flight(sim.api_remote_port))
        flight_s = time.monotonic() - t1
        assert flight["takeoff_down_m"] < -1.5
        assert abs(flight["landed_down_m"]) < 0.3
        assert sim.proc.poll() is None, sim.log()
        print(f"\nsim fuzz: {n} frames {dict(sent)} in {fuzz_s:.1f} s; max deviation "
              f"{max_err * 100:.1f} cm; heartbeats during {heartbeats_during}, after "
              f"{len(heartbeats_after)} in 3 s; dropped by the receive path {dropped}; "
              f"refused by the handlers {refused}; MAVSDK arm/take-off/land after it: "
              f"{flight_s:.1f} s (take-off {-flight['takeoff_down_m']:.2f} m)")
    finally:
        streamer.stop()
        client.close()
        launcher.close()
    assert "Traceback" not in sim.log()
