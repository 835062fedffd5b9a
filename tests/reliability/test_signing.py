"""MAVLink 2 message signing, both ways, over real UDP with the real processes (issue 7).

* ``vehicle-sim --signing-key-file``: frames that are unsigned (MAVLink 2 and MAVLink 1), signed
  with a wrong key, replayed, or signed with a timestamp more than a minute old on a new stream
  are refused and counted by reason (the ``vehicle-sim: stats`` line it prints on SIGUSR1); none
  of them is acknowledged or changes the vehicle (disarmed stays disarmed, the mode stays, an
  armed vehicle in the air stays armed). A correctly signed client is acknowledged, and the
  companion's own link (``VehicleLink`` with the same key) arms and takes off.
* The companion with the right key refuses a fake vehicle that signs with a wrong key, or does
  not sign: it never sees a heartbeat, and counts every frame in ``LinkStats.signing_rejected``.
* A bad key (short, long, not hexadecimal, all zero, unreadable, empty variable) exits with code 2
  and a message naming the source, for ``vehicle-sim`` and ``companion run/status/sim``.
* The key appears in no process's argv (``/proc/PID/cmdline``), in no log, and ``companion sim``
  hands it to its vehicle-sim through the environment.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v10 import common as mav1
from pymavlink.dialects.v20 import common as M

from aerial_interfaces.signing_key import ENV_VAR, SigningKeyError, load_signing_key
from companion.link import LinkTimeout, SigningConfig, VehicleLink
from tests.support.mini_px4 import MiniPx4
from tests.support.ports import free_udp_port
from tests.support.processes import stop_process
from tests.vehicle_sim.conftest import MavClient, SimLauncher, SimProcess
from vehicle_sim.mavlink_frames import iter_candidate_frames
from vehicle_sim.mavlink_signing import NEW_STREAM_WINDOW, SigningGate, signing_timestamp

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[2]
RNG_SEED = 20261213
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED


def _key(rng: np.random.Generator) -> bytes:
    return rng.integers(0, 256, 32, dtype=np.uint8).tobytes()


def _write_key(path: Path, key: bytes) -> Path:
    path.write_text(key.hex() + "\n")
    path.chmod(0o600)
    return path


@pytest.fixture
def sims(tmp_path: Path):
    launcher = SimLauncher(tmp_path)
    yield launcher
    launcher.close()


def sim_stats(sim: SimProcess, timeout_s: float = 10.0) -> dict[str, int]:
    """The counters of a running vehicle-sim: SIGUSR1, then its next ``stats`` line."""
    before = sim.log().count("vehicle-sim: stats ")
    sim.proc.send_signal(signal.SIGUSR1)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        lines = [ln for ln in sim.log().splitlines() if ln.startswith("vehicle-sim: stats ")]
        if len(lines) > before:
            return json.loads(lines[-1][len("vehicle-sim: stats "):])
        time.sleep(0.05)
    raise AssertionError(f"no stats line after SIGUSR1:\n{sim.log()}")


def _signer(key: bytes, link_id: int, timestamp: int | None = None) -> M.MAVLink:
    """A pymavlink encoder (system 245, component 190) signing with ``key``."""
    mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp(time.time()) if timestamp is None else timestamp
    return mav


def _attacks(mav: M.MAVLink | mav1.MAVLink, far_ned: tuple[float, float, float]) -> list[bytes]:
    """Everything a hostile client on the link would try: arm (also forced), take off, OFFBOARD
    by command and by SET_MODE, a far setpoint, a parameter change, a force disarm, land."""
    msgs = [
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, *[math.nan] * 7),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, CUSTOM, 6, 0, 0, 0, 0, 0),
        M.MAVLink_set_mode_message(1, CUSTOM, 6 << 16),
        M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x9F8, *far_ned, 0, 0, 0, 0, 0, 0, 0, 0),
        M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 9.0, M.MAV_PARAM_TYPE_REAL32),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_LAND, 0, *[math.nan] * 7),
        M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_DO_SET_MODE, 0, 0, CUSTOM, 6, 0, 0, 0, 0, 0),
    ]
    out = []
    for m in msgs:
        if isinstance(mav, mav1.MAVLink):
            args = [getattr(m, "_param_id_raw", None) if f == "param_id" else getattr(m, f)
                    for f in m.get_fieldnames()]
            m = getattr(mav1, type(m).__name__)(*args)
        out.append(bytes(m.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


def _no_reaction(client: MavClient, duration_s: float) -> list:
    """Messages a client hears for ``duration_s``; none may answer its attacks."""
    got = client.collect(duration_s)
    answers = [m for m in got if m.get_type() in ("COMMAND_ACK", "PARAM_VALUE")]
    assert not answers, answers
    return got


@pytest.mark.e2e
@pytest.mark.timeout(150)
def test_signed_sim_refuses_unsigned_wrong_replayed_and_old_frames_and_flies_signed(sims, tmp_path):
    rng = np.random.default_rng(RNG_SEED)
    key, wrong_key = _key(rng), _key(rng)
    key_file = _write_key(tmp_path / "mavlink.key", key)
    sim = sims("--signing-key-file", str(key_file), "--no-zenoh", speed=2.0, zenoh_listen=False)
    gcs = MavClient(sim.gcs_remote_port)  # hostile: listens on the GCS link, does not sign
    clients = [gcs]
    try:
        gcs.wait_peer(30.0)
        hb = gcs.heartbeat(10.0)
        assert hb.get_msgbuf()[2] & 0x01 and len(hb.get_msgbuf()) == 10 + 9 + 2 + 13, "signed"
        mode0 = hb.custom_mode
        assert not hb.base_mode & ARMED
        home = gcs.recv("LOCAL_POSITION_NED", 10.0)
        far = (home.x + 30.0, home.y - 20.0, home.z - 8.0)

        sent = {"unsigned": 0, "bad_signature": 0, "replayed": 0, "too_old": 0}
        # Unsigned MAVLink 2 and MAVLink 1 frames.
        for data in _attacks(M.MAVLink(None, srcSystem=245, srcComponent=190), far) + \
                _attacks(mav1.MAVLink(None, srcSystem=245, srcComponent=190), far):
            gcs.send_raw(data)
            sent["unsigned"] += 1
        # Signed with a wrong key (one stream per attack set, several link ids).
        for link_id in (0, 1, 2):
            for data in _attacks(_signer(wrong_key, link_id), far):
                gcs.send_raw(data)
                sent["bad_signature"] += 1
        # A genuine, correctly signed request (the right key): acknowledged once ...
        good = _signer(key, link_id=7)
        request = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        frame = bytes(request.pack(good))
        gcs.drain()
        gcs.send_raw(frame)
        ack = gcs.recv("COMMAND_ACK", 5.0, lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        # ... but a replay of that very frame, or a correctly signed arm command stamped before
        # it on the same stream (recorded earlier, played back now), is refused.
        for _ in range(5):
            gcs.send_raw(frame)
            sent["replayed"] += 1
        good.signing.timestamp = int.from_bytes(frame[-12:-6], "little") - 50
        gcs.send_raw(bytes(M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0).pack(good)))
        sent["replayed"] += 1
        # A new stream whose timestamp is two minutes old (a recording played back later).
        stale = _signer(key, link_id=11,
                        timestamp=signing_timestamp(time.time()) - 2 * NEW_STREAM_WINDOW)
        for data in _attacks(stale, far)[:3]:
            gcs.send_raw(data)
            sent["too_old"] += 1

        gcs.drain()
        _no_reaction(gcs, 1.5)
        hb = gcs.heartbeat(5.0)
        assert not hb.base_mode & ARMED, "a refused frame armed the vehicle"
        assert hb.custom_mode == mode0, "a refused frame changed the mode"
        stats = sim_stats(sim)
        for reason, n in sent.items():
            assert stats.get(f"gcs.rx.signing.rejected.{reason}", 0) == n, (reason, stats)
        assert stats["gcs.rx.signing.accepted"] == 1
        assert stats["signing.rejected"] == sum(sent.values())
        assert stats["gcs.rx.gated_frames"] == sum(sent.values())
        assert stats.get("rx.param_rejected", 0) == 0 and stats.get("rx.setpoints.position", 0) == 0

        # The companion's link with the same key: arm, take off, ACKs.
        link = VehicleLink(f"udpin://127.0.0.1:{sim.api_remote_port}",
                           signing=SigningConfig(secret_key=key))
        link.start()
        try:
            link.wait_vehicle(30.0)
            deadline = time.monotonic() + 30.0
            while True:
                try:
                    link.commands.arm()
                    break
                except Exception as exc:  # TEMPORARILY_REJECTED while the estimator settles
                    assert time.monotonic() < deadline, exc
                    time.sleep(0.3)
            link.commands.takeoff(2.0)
            deadline = time.monotonic() + 40.0
            while True:
                lp = link.telemetry.local_position
                if lp is not None and lp.position_ned[2] < home.z - 1.5:
                    break
                assert time.monotonic() < deadline, f"no climb: {lp}"
                time.sleep(0.1)
            # The hostile client now tries to disarm, land, move it: nothing happens.
            gcs.drain()
            for data in _attacks(M.MAVLink(None, srcSystem=245, srcComponent=190), far)[-3:]:
                gcs.send_raw(data)
            _no_reaction(gcs, 1.0)
            hb = gcs.heartbeat(5.0)
            assert hb.base_mode & ARMED
            lp = link.telemetry.local_position
            assert lp.position_ned[2] < home.z - 1.5, "a refused land command was obeyed"
            link_stats = link.connection.stats()
            assert link_stats.signing_rejected == 0 and link_stats.bad_frames == 0
            assert link_stats.by_type.get("HEARTBEAT", 0) >= 2
            acked = link.commands.sent_count
        finally:
            link.close()
        stats = sim_stats(sim)
        assert stats["api.rx.signing.accepted"] >= acked
        assert stats.get("api.rx.signing.rejected.bad_signature", 0) == 0
        assert stats["gcs.rx.signing.rejected.unsigned"] == sent["unsigned"] + 3

        # The key is in no argv and no log.
        cmdline = Path(f"/proc/{sim.proc.pid}/cmdline").read_bytes()
        assert key.hex().encode() not in cmdline.lower() and key not in cmdline
        assert "signing on (key from --signing-key-file" in sim.log()
        print(f"signing: sim refused {sent} (by reason, all counted), accepted "
              f"{stats['api.rx.signing.accepted']} companion frames and 1 signed request")
    finally:
        for c in clients:
            c.close()
        code = sim.stop()
    log = sim.log()
    assert code == 0, log
    assert key.hex() not in log.lower() and key.hex().upper() not in log
    assert "Traceback" not in log


@pytest.mark.timeout(60)
def test_companion_refuses_a_vehicle_signing_with_the_wrong_key():
    rng = np.random.default_rng(RNG_SEED + 1)
    key, wrong_key = _key(rng), _key(rng)
    results = {}
    for name, vehicle_key in (("wrong_key", wrong_key), ("unsigned", None), ("right_key", key)):
        port = free_udp_port()
        link = VehicleLink(f"udpin://127.0.0.1:{port}", signing=SigningConfig(secret_key=key)).start()
        fake = MiniPx4(port, heartbeat_hz=20.0, telemetry_hz=50.0)
        if vehicle_key is not None:
            fake.conn.setup_signing(vehicle_key, sign_outgoing=True, link_id=3)
        try:
            fake.start()
            try:
                link.wait_vehicle(2.0)
                seen = True
                time.sleep(0.5)  # telemetry after the first heartbeat
                if name == "right_key":
                    results["poisoned"] = _forge_future_stream(port, wrong_key, link)
            except LinkTimeout:
                seen = False
            results[name] = (seen, link.connection.stats(), link.telemetry.attitude)
        finally:
            fake.close()
            link.close()
    for name in ("wrong_key", "unsigned"):
        seen, stats, attitude = results[name]
        assert not seen and attitude is None, name
        assert stats.messages_received == 0, (name, stats)
        assert stats.signing_rejected >= 40, (name, stats)  # 2 s of 20 Hz heartbeats + telemetry
        assert stats.signing_rejected == stats.bad_frames
    seen, stats, attitude = results["right_key"]
    assert seen and attitude is not None and stats.messages_received > 0
    # Forged frames on the vehicle's own stream, stamped a day ahead, are refused and do not
    # make its genuine frames look replayed (pymavlink's own check would: it records the
    # timestamp before comparing the signature).
    forged, heartbeats_after = results["poisoned"]
    assert stats.signing_rejected == forged
    assert heartbeats_after >= 10, heartbeats_after  # 1 s of 20 Hz heartbeats still arrive
    print("companion signing: rejected "
          f"{results['wrong_key'][1].signing_rejected} wrong-key and "
          f"{results['unsigned'][1].signing_rejected} unsigned frames of a fake vehicle in 2 s each")


def _forge_future_stream(port: int, wrong_key: bytes, link: VehicleLink) -> tuple[int, int]:
    """Send forged vehicle heartbeats (system 1, component 1, link id 3: the fake vehicle's
    stream) signed with a wrong key and stamped one day ahead; return (frames forged, genuine
    heartbeats received in the second that follows)."""
    forger = _signer(wrong_key, link_id=3, timestamp=signing_timestamp(time.time() + 86400))
    forger.srcSystem, forger.srcComponent = 1, 1
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _ in range(20):
            hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_HEXAROTOR, M.MAV_AUTOPILOT_PX4,
                                             0, 0, M.MAV_STATE_STANDBY, 3)
            sock.sendto(bytes(hb.pack(forger)), ("127.0.0.1", port))
    time.sleep(0.2)
    before = link.connection.stats().by_type.get("HEARTBEAT", 0)
    time.sleep(1.0)
    return 20, link.connection.stats().by_type.get("HEARTBEAT", 0) - before


BAD_KEYS = {
    "short": "0123abcd",
    "long": "ab" * 33,
    "not_hex": "g" * 64,
    "all_zero": "0" * 64,
    "63_chars": "a" * 63,
    "empty": "  \n",
}


def test_key_parsing_accepts_64_hex_and_names_what_is_wrong(tmp_path):
    key = _key(np.random.default_rng(RNG_SEED + 3))
    f = _write_key(tmp_path / "good.key", key)
    loaded = load_signing_key(f, environ={ENV_VAR: "0" * 64})  # the file wins over the variable
    assert loaded.key == key and loaded.source == f"--signing-key-file {f}"
    assert key.hex() not in repr(loaded)
    env = load_signing_key(None, environ={ENV_VAR: key.hex().upper()})
    assert env.key == key and env.source == f"environment variable {ENV_VAR}"
    assert load_signing_key(None, environ={}) is None
    expected = {"short": "has 8 characters", "long": "has 66 characters", "63_chars": "has 63 characters",
                "not_hex": "not hexadecimal", "all_zero": "all-zero", "empty": "empty"}
    for name, text in BAD_KEYS.items():
        bad = tmp_path / f"{name}.key"
        bad.write_text(text)
        for source, call in ((f"--signing-key-file {bad}", lambda b=bad: load_signing_key(b, environ={})),
                             (f"environment variable {ENV_VAR}",
                              lambda t=text: load_signing_key(None, environ={ENV_VAR: t}))):
            with pytest.raises(SigningKeyError) as err:
                call()
            message = str(err.value)
            assert message.startswith(source) and expected[name] in message, message
            if len(text.strip()) > 8:
                assert text.strip() not in message
    (tmp_path / "big.key").write_bytes(b"a" * 5000)
    with pytest.raises(SigningKeyError, match="larger than 4096 bytes"):
        load_signing_key(tmp_path / "big.key", environ={})
    with pytest.raises(SigningKeyError, match="cannot read the key file"):
        load_signing_key(tmp_path / "none.key", environ={})


def _run(argv: list[str], env: dict[str, str] | None = None, timeout_s: float = 60.0):
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, cwd=REPO,
                          env={**{k: v for k, v in os.environ.items() if k != ENV_VAR}, **(env or {})})


@pytest.mark.timeout(120)
def test_bad_keys_exit_2_naming_the_source(tmp_path):
    mission = REPO / "missions" / "aerial_case1.yaml"
    for name, text in BAD_KEYS.items():
        (tmp_path / f"{name}.key").write_text(text)
    cases = [
        ("sim_short", [str(BIN / "vehicle-sim"), "--signing-key-file", str(tmp_path / "short.key")],
         None, f"--signing-key-file {tmp_path / 'short.key'}", BAD_KEYS["short"]),
        ("sim_empty_env", [str(BIN / "vehicle-sim")], {ENV_VAR: ""}, f"environment variable {ENV_VAR}", None),
        ("companion_run", [str(BIN / "companion"), "run", str(mission), "--signing-key-file",
                           str(tmp_path / "long.key")], None, "--signing-key-file", BAD_KEYS["long"]),
        ("companion_status", [str(BIN / "companion"), "status", "--mavlink", "udpin://127.0.0.1:9"],
         {ENV_VAR: BAD_KEYS["not_hex"]}, f"environment variable {ENV_VAR}", BAD_KEYS["not_hex"]),
        ("companion_sim", [str(BIN / "companion"), "sim", str(mission), "--signing-key-file",
                           str(tmp_path / "all_zero.key")], None, "all-zero", None),
    ]
    for name, argv, env, must_name, secret in cases:
        r = _run(argv, env)
        out = r.stdout + r.stderr
        assert r.returncode == 2, (name, r.returncode, out)
        assert must_name in out, (name, out)
        assert "Traceback" not in out, (name, out)
        assert re.search(r"64 hexadecimal|all-zero", out), (name, out)
        if secret is not None and len(secret) > 8:
            assert secret not in out, (name, out)


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_companion_sim_passes_the_key_through_the_environment(tmp_path):
    key = _key(np.random.default_rng(RNG_SEED + 2))
    key_file = _write_key(tmp_path / "k.key", key)
    log = tmp_path / "flight.mcap"
    argv = [str(BIN / "companion"), "sim", str(REPO / "missions" / "aerial_case1.yaml"),
            "--speed", "4", "--no-live", "--log", str(log), "--signing-key-file", str(key_file)]
    out_path = tmp_path / "companion.out"
    with open(out_path, "wb") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, cwd=REPO,
                                env={k: v for k, v in os.environ.items() if k != ENV_VAR},
                                start_new_session=True)
    children: list[int] = []
    try:
        sim_pid = None
        deadline = time.monotonic() + 40.0
        while sim_pid is None:
            assert proc.poll() is None, out_path.read_text()
            assert time.monotonic() < deadline, "no vehicle-sim child"
            for pid in _descendants(proc.pid):
                if pid not in children:
                    children.append(pid)
                try:
                    cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
                except OSError:
                    continue
                if b"vehicle-sim" in cmd:
                    sim_pid = pid
            time.sleep(0.1)
        sim_log = log.parent / f"{log.stem}-processes" / "vehicle-sim.log"
        deadline = time.monotonic() + 40.0
        while "vehicle-sim: ready" not in (sim_log.read_text() if sim_log.exists() else ""):
            assert time.monotonic() < deadline, "vehicle-sim not ready"
            time.sleep(0.1)
        assert "signing on (key from environment variable MAVLINK_SIGNING_KEY)" in sim_log.read_text()
        environ = Path(f"/proc/{sim_pid}/environ").read_bytes().split(b"\0")
        assert f"{ENV_VAR}={key.hex()}".encode() in environ
        # the companion talks to it signed: the signing simulator accepts its frames, none refused
        sim_proc = SimProcess(proc=None, api_local_port=0, api_remote_port=0, gcs_local_port=0,  # type: ignore[arg-type]
                              gcs_remote_port=0, namespace="", zenoh_endpoint="", log_path=sim_log)
        deadline = time.monotonic() + 40.0
        while True:
            assert proc.poll() is None, out_path.read_text()
            sim_proc.proc = _Pid(sim_pid)  # type: ignore[assignment]
            stats = sim_stats(sim_proc)
            if stats.get("api.rx.signing.accepted", 0) >= 20:
                break
            assert time.monotonic() < deadline, stats
            time.sleep(0.5)
        assert stats["signing.rejected"] == 0, stats
        for pid in [proc.pid, *_descendants(proc.pid)]:
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            assert key.hex().encode() not in cmd.lower() and key not in cmd, pid
    finally:
        stop_process(proc, signal.SIGINT, timeout_s=30)
        for pid in children:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    texts = [out_path.read_bytes()]
    for p in tmp_path.rglob("*"):
        if p.is_file() and p != key_file:
            texts.append(p.read_bytes())
    for blob in texts:
        assert key.hex().encode() not in blob.lower() and key not in blob


class _Pid:
    """Enough of Popen for :func:`sim_stats` (a process we did not start ourselves)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid

    def send_signal(self, sig: int) -> None:
        os.kill(self.pid, sig)


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            kids = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        for k in kids:
            out.append(int(k))
            todo.append(int(k))
    return out


def test_sim_gate_rules_forgery_cannot_poison_a_stream():
    """SigningGate on its own: the spec's rules in order, and a forged far-future frame on a
    stream does not make that stream's next genuine frame look replayed."""
    rng = np.random.default_rng(RNG_SEED + 4)
    key, wrong_key = _key(rng), _key(rng)
    gate = SigningGate(key, max_streams=4)

    def check(mav: M.MAVLink, link: str = "api") -> str | None:
        buf = bytes(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav))
        frame = next(iter_candidate_frames(buf))
        return gate.check(frame, link)

    good = _signer(key, link_id=3)
    assert check(good) is None
    forger = _signer(wrong_key, link_id=3, timestamp=signing_timestamp(time.time() + 86400))
    assert check(forger) == "bad_signature"
    assert check(good) is None, "the forged timestamp moved the stream"
    good.signing.timestamp -= 10
    assert check(good) == "replayed"
    assert check(_signer(key, 5, timestamp=signing_timestamp(time.time()) - NEW_STREAM_WINDOW - 100)) == "too_old"
    assert check(_signer(key, 5, timestamp=signing_timestamp(time.time()) - NEW_STREAM_WINDOW + 10_000)) is None
    assert check(M.MAVLink(None, srcSystem=245, srcComponent=190)) == "unsigned"
    assert check(_signer(key, 3), link="gcs") is None  # streams are per link
    for link_id in (6, 7):
        assert check(_signer(key, link_id)) is None
    assert check(_signer(key, 8)) == "too_many_streams"  # api: link ids 3, 5, 6, 7
    assert key.hex() not in repr(gate)
