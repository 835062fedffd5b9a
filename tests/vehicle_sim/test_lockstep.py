"""Lockstep (`vehicle-sim --lockstep`): the turn-based protocol of `aerial_interfaces.lockstep`, simulator side.

Ticks at exactly k * 10 ms; the simulator passes tick t only when every live peer (liveliness
token alive, acked) has acked t and what the ack names has arrived (the MAVLink frame, within
`MAVLINK_GRACE_S`; the arm states); expected peers are waited for before sim time 0 is passed; a
peer whose session goes is left behind at once; the same inputs at the same ticks give the same
bytes. In process: SimServer with real Zenoh sessions and real UDP sockets (no mocks), run as
fast as it can; the test's own Zenoh sessions play the peers. No wall-clock duration is asserted:
waits are bounded generously, only to fail instead of hanging.
"""

from __future__ import annotations

import json
import os
import queue
import random
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from aerial_interfaces.arm_protocol import COUNTER_NAMES, ArmState, ArmStatus  # noqa: E402
from aerial_interfaces.bus import Keys, open_session  # noqa: E402
from aerial_interfaces.lockstep import (  # noqa: E402
    ARMS_EMULATOR_PEER,
    COMPANION_PEER,
    MAVLINK_GRACE_S,
    TurnAck,
    decode_clock_tick,
    encode_turn_ack,
    liveliness_key,
)
from vehicle_sim.mavlink_server import LinkConfig  # noqa: E402
from vehicle_sim.mavlink_telemetry import ONBOARD_RATES_HZ  # noqa: E402
from vehicle_sim.server import LockstepStartTimeout, ServerConfig, SimServer  # noqa: E402

COMPANION_SYS, COMPANION_COMP = 1, 191


def _wait(pred, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return bool(pred())


@dataclass
class Sim:
    server: SimServer
    tcp: str
    ns: str
    api_port: int  # where the simulator's API link receives
    collector: socket.socket  # the API link's remote address: every datagram it sends
    thread: threading.Thread | None = None

    def start(self, duration_s: float | None = None) -> None:
        self.thread = threading.Thread(target=self.server.run, kwargs={"duration_s": duration_s},
                                       daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.request_stop()
        if self.thread is not None:
            self.thread.join(timeout=20)
        self.server.close()
        self.collector.close()


def _sim(free_port, **config) -> Sim:
    port = free_port()
    tcp = f"tcp/127.0.0.1:{port}"
    ns = f"lock{port}"
    collector = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    collector.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    collector.bind(("127.0.0.1", 0))
    link = LinkConfig("api", "127.0.0.1", 0, "127.0.0.1", collector.getsockname()[1],
                      dict(ONBOARD_RATES_HZ))
    server = SimServer(ServerConfig(namespace=ns, speed=None, links=(link,), zenoh_listen=(tcp,),
                                    zenoh_connect=(), lockstep=True, **config))
    return Sim(server, tcp, ns, server.mavlink.local_ports()["api"], collector)


class Peer:
    """A lockstep peer: a Zenoh session with its liveliness token, the clock samples it has
    received (in order) and a queue of the new ticks, its ack publisher, and a UDP socket that
    sends MAVLink frames as system 1 component 191 (the companion's ids) to the simulator."""

    def __init__(self, sim: Sim, name: str = COMPANION_PEER, token: bool = True) -> None:
        self.name = name
        self.keys = Keys(sim.ns)
        self.session = open_session(connect=[sim.tcp])
        self.token = (self.session.liveliness().declare_token(liveliness_key(sim.ns, name))
                      if token else None)
        self.ack_pub = self.session.declare_publisher(self.keys.clock_ack(name))
        self.samples: list[dict] = []
        self.raw: list[bytes] = []
        self.ticks: queue.Queue[int] = queue.Queue()
        self._last_k = -1
        self._lock = threading.Lock()
        self.sub = self.session.declare_subscriber(self.keys.clock, self._on_clock)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.api = ("127.0.0.1", sim.api_port)
        self.mav = mavlink.MAVLink(None, srcSystem=COMPANION_SYS, srcComponent=COMPANION_COMP)
        self.closed = False

    def _on_clock(self, sample) -> None:
        raw = sample.payload.to_bytes()
        obj = json.loads(raw)
        with self._lock:
            self.samples.append(obj)
            self.raw.append(raw)
            k = obj["seq"]
            if k > self._last_k:  # a held sample is its tick too (to a peer that missed it)
                self._last_k = k
                self.ticks.put(k)

    def next_tick(self, timeout_s: float = 20.0) -> int:
        return self.ticks.get(timeout=timeout_s)

    def ack(self, t: float, mavlink_seq: int | None = None, **fields) -> None:
        mav = None if mavlink_seq is None else (COMPANION_SYS, COMPANION_COMP, mavlink_seq)
        self.ack_pub.put(encode_turn_ack(TurnAck(t, mav, **fields)))

    def send_setpoint(self, x: float, seq: int | None = None) -> int:
        """SET_POSITION_TARGET_LOCAL_NED (position x, 0, -1 m); returns the frame's seq."""
        if seq is not None:
            self.mav.seq = seq
        return self.send(mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x9F8, x, 0.0, -1.0, 0, 0, 0, 0, 0, 0, 0.0, 0))

    def send(self, msg) -> int:
        """Send one frame; returns its MAVLink header seq."""
        used = self.mav.seq
        self.sock.sendto(msg.pack(self.mav), self.api)
        self.mav.seq = (used + 1) % 256
        return used

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.sub.undeclare()
        except Exception:
            pass
        self.session.close()
        self.sock.close()


def _t(k: int) -> float:
    return round(k * 0.01, 9)


# ---------------------------------------------------------------------------------------- ticks
def test_the_simulator_never_passes_a_tick_its_peer_has_not_acked(free_port):
    sim = _sim(free_port, lockstep_peers=(COMPANION_PEER,))
    peer = Peer(sim)
    n = 60
    violations: list[str] = []
    try:  # the peer's clock subscription has reached the simulator: it gets tick 0 as published
        assert _wait(lambda: sim.server._clock_pub.matching_status.matching, 10.0)
        sim.start(duration_s=n * 0.01)
        for _ in range(n):
            k = peer.next_tick()
            time.sleep(random.uniform(0.0, 0.003))
            if k == 30:
                time.sleep(0.3)  # held for a while: held samples of tick 30
            t_sim = float(sim.server.vehicle.time_s)
            if t_sim > _t(k) + 1e-6:
                violations.append(f"tick {k}: the physics is at {t_sim} before the ack")
            if not peer.ticks.empty():
                violations.append(f"tick {k}: the next tick came before the ack")
            peer.ack(_t(k))
        sim.thread.join(timeout=30)
        assert not sim.thread.is_alive()
        assert not violations, violations[:5]
        time.sleep(0.2)
        with peer._lock:
            samples = list(peer.samples)
        ticks = [s for s in samples if not s.get("held")]
        held = [s for s in samples if s.get("held")]
        assert [s["seq"] for s in ticks] == list(range(n + 1))
        assert [s["sim_time_s"] for s in ticks] == [_t(k) for k in range(n + 1)]  # exactly k * 10 ms
        assert all(s["lockstep"] is True for s in samples)
        assert len([s for s in held if s["seq"] == 30]) >= 3, held[-3:]
        for s in held:  # a held sample repeats its tick's payload
            tick = ticks[s["seq"]]
            assert s == {**tick, "held": True}
        # each tick names the acks that released the previous one, and what was produced before it
        for k in range(1, n + 1):
            c = decode_clock_tick(ticks[k])
            assert c is not None and c.sim_time_s == _t(k)
            assert c.acks[COMPANION_PEER].sim_time_s == _t(k - 1)
            assert c.mavlink_seq["api"] >= 0
        assert decode_clock_tick(ticks[0]).acks == {}
        assert ticks[n]["mocap_seq"] == n - 1  # published 5 ms after each 10 ms capture
        stats = sim.server.stats()
        assert stats["lockstep.ticks"] == n + 1
        assert stats["lockstep.longest_wait_peer"] == COMPANION_PEER
        assert stats["lockstep.wait_s"] >= stats["lockstep.longest_wait_s"] > 0
        assert stats["sim_time_s"] == pytest.approx(n * 0.01)
        assert stats["wall_time_s"] > 0 and stats["achieved_speed"] > 0
    finally:
        peer.close()
        sim.close()


# ------------------------------------------------------------------------------------- MAVLink
def test_an_ack_naming_a_mavlink_frame_holds_the_tick_until_the_frame_arrives(free_port):
    """The ack goes first and the frame 20 ms later: the simulator waits for the frame, so the
    setpoint acts from that tick. A frame that never comes costs one grace period, once; the
    sender is then not waited for until an ack finds its frame already there."""
    sim = _sim(free_port, lockstep_peers=(COMPANION_PEER,))
    peer = Peer(sim)
    commander = sim.server.vehicle.commander
    try:
        sim.start()
        last_seq: int | None = None
        k = -1
        while k < 120:
            k = peer.next_tick()
            t = _t(k)
            if k == 20:  # ack before the frame, frame 20 ms later
                last_seq = peer.mav.seq
                peer.ack(t, last_seq)
                time.sleep(0.02)
                assert peer.send_setpoint(1.0) == last_seq
                continue
            if k == 21:
                assert commander.last_setpoint_time_s == pytest.approx(_t(20), abs=1e-9)
                assert sim.server.stats()["lockstep.mavlink_grace_expired"] == 0
            if k == 40:  # an ack naming a frame that is never sent
                peer.ack(t, (last_seq + 1) % 256)
                continue
            if k == 41:
                assert sim.server.stats()["lockstep.mavlink_grace_expired"] == 1
                peer.ack(t, (last_seq + 1) % 256)  # still out of sync: not waited for
                continue
            if k == 60:  # the frame first, then the ack: it finds it there, back in sync
                last_seq = peer.send_setpoint(2.0, seq=(last_seq + 2) % 256)
                rx, want = sim.server.mavlink.rx_seq, last_seq
                assert _wait(lambda rx=rx, want=want: rx.get((COMPANION_SYS, COMPANION_COMP)) == want, 10.0)
                peer.ack(t, last_seq)
                continue
            if k == 80:  # in sync again: waited for again
                last_seq = peer.mav.seq
                peer.ack(t, last_seq)
                time.sleep(0.02)
                peer.send_setpoint(3.0)
                continue
            if k == 81:
                assert commander.last_setpoint_time_s == pytest.approx(_t(80), abs=1e-9)
            peer.ack(t, last_seq)
        stats = sim.server.stats()
        assert stats["lockstep.mavlink_grace_expired"] == 1, stats
        assert stats["rx.setpoints.position"] == 3
    finally:
        peer.close()
        sim.close()


def test_the_grace_is_short():
    assert 0 < MAVLINK_GRACE_S <= 0.1


# ------------------------------------------------------------------------- expected peers, start
def test_nothing_steps_before_the_expected_peer_acks_sim_time_zero(free_port):
    sim = _sim(free_port, lockstep_peers=(COMPANION_PEER,))
    peer = Peer(sim)
    try:
        sim.start()
        assert peer.next_tick() == 0
        assert _wait(lambda: sum(1 for s in list(peer.samples) if s.get("held")) >= 3, 20.0)
        assert float(sim.server.vehicle.time_s) == 0.0
        assert all(s["sim_time_s"] == 0.0 and s["seq"] == 0 for s in list(peer.samples))
        peer.ack(0.0)
        assert peer.next_tick() == 1
        assert _wait(lambda: float(sim.server.vehicle.time_s) > 0.0, 20.0)
    finally:
        peer.close()
        sim.close()


def test_a_missing_expected_peer_ends_the_start_with_a_named_exception(free_port):
    sim = _sim(free_port, lockstep_peers=(COMPANION_PEER, ARMS_EMULATOR_PEER),
               lockstep_start_timeout_s=0.3)
    peer = Peer(sim)  # the companion acks 0; the arm emulator never comes
    try:
        peer.ack(0.0)
        assert _wait(lambda: COMPANION_PEER in sim.server.live_peers(), 10.0)
        with pytest.raises(LockstepStartTimeout) as err:
            sim.server.run()
        assert err.value.missing == [ARMS_EMULATOR_PEER]
        assert ARMS_EMULATOR_PEER in str(err.value) and COMPANION_PEER not in err.value.missing
        assert float(sim.server.vehicle.time_s) == 0.0
    finally:
        peer.close()
        sim.close()


# -------------------------------------------------------------------------------- liveliness
def test_a_peer_whose_session_closes_is_left_behind_at_once_and_rejoins(free_port):
    sim = _sim(free_port, lockstep_peers=(COMPANION_PEER,), lockstep_peer_timeout_s=30.0)
    peer = Peer(sim)
    try:
        sim.start()
        for _ in range(20):
            k = peer.next_tick()
            peer.ack(_t(k))
        k = peer.next_tick()  # held at this tick now: the peer is killed before acking it
        held_at = _t(k)
        time.sleep(0.2)
        assert float(sim.server.vehicle.time_s) == pytest.approx(held_at, abs=1e-9)
        peer.close()  # its liveliness token goes with its session
        # the simulation goes on long before the 30 s peer timeout
        assert _wait(lambda: float(sim.server.vehicle.time_s) > held_at + 0.5, 20.0)
        assert sim.server.live_peers() == {}
        # a new session under the same name acks: it is waited for again
        again = Peer(sim)
        try:
            k = again.next_tick()
            again.ack(_t(k))  # a tick the simulation has passed already (it ran alone)
            assert _wait(lambda: COMPANION_PEER in sim.server.live_peers(), 20.0)
            time.sleep(0.2)  # live, its ack behind: the simulation holds at its current tick
            while not again.ticks.empty():
                k = again.next_tick()
            assert float(sim.server.vehicle.time_s) == pytest.approx(_t(k), abs=1e-9)
            again.ack(_t(k))
            assert again.next_tick() == k + 1  # waited for at every tick again
            time.sleep(0.2)
            assert again.ticks.empty()
            assert float(sim.server.vehicle.time_s) == pytest.approx(_t(k + 1), abs=1e-9)
            k += 1
        finally:
            again.close()
        assert _wait(lambda: float(sim.server.vehicle.time_s) > _t(k) + 0.1, 20.0)
        assert sim.server.stats()["lockstep.peers_left_behind"] == 2
    finally:
        peer.close()
        sim.close()


def test_a_hung_peer_is_left_behind_after_the_peer_timeout(free_port):
    sim = _sim(free_port, lockstep_peer_timeout_s=0.3)
    peer = Peer(sim)  # token alive, acks once, then hangs
    try:
        peer.ack(0.0)
        assert _wait(lambda: COMPANION_PEER in sim.server.live_peers(), 10.0)
        sim.start(duration_s=0.5)
        sim.thread.join(timeout=30)
        assert not sim.thread.is_alive()
        assert sim.server.stats()["lockstep.peers_left_behind"] == 1
        assert sim.server.live_peers() == {}
        assert float(sim.server.vehicle.time_s) == pytest.approx(0.5)
    finally:
        peer.close()
        sim.close()


def test_a_peer_without_a_liveliness_token_is_not_waited_for(free_port):
    sim = _sim(free_port)
    peer = Peer(sim, token=False)
    try:
        peer.ack(0.0)
        time.sleep(0.3)
        assert sim.server.live_peers() == {}
        sim.start(duration_s=0.5)
        sim.thread.join(timeout=30)
        assert not sim.thread.is_alive()
        assert sim.server.stats()["lockstep.wait_s"] == 0.0
    finally:
        peer.close()
        sim.close()


def test_without_lockstep_the_clock_says_nothing_and_no_peer_is_waited_for(free_port):
    port = free_port()
    tcp = f"tcp/127.0.0.1:{port}"
    link = LinkConfig("api", "127.0.0.1", 0, "127.0.0.1", free_port(), dict(ONBOARD_RATES_HZ))
    server = SimServer(ServerConfig(namespace=f"free{port}", speed=None, links=(link,),
                                    zenoh_listen=(tcp,), zenoh_connect=()))
    try:
        assert "lockstep" not in server.clock.sample(0.0)
        server.run(duration_s=0.5)
        stats = server.stats()
        assert server.live_peers() == {} and server.lockstep_wait_s == 0.0
        assert not any(k.startswith("lockstep.") for k in stats)
        assert stats["sim_time_s"] == pytest.approx(0.5) and stats["achieved_speed"] > 0
    finally:
        server.close()


# ----------------------------------------------------------------------------------- the CLI
def _cli(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    code = "from vehicle_sim.cli import main; main()"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=timeout_s)


def _cli_ports(free_port) -> list[str]:
    return ["--api-local-port", "0", "--api-remote-port", str(free_port()), "--no-gcs-link",
            "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}"]


def test_vehicle_sim_lockstep_without_peers_runs(free_port):
    r = _cli("--lockstep", "--speed", "max", "--duration-s", "1", *_cli_ports(free_port))
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stdout.splitlines() if x.startswith("vehicle-sim: stats "))
    stats = json.loads(line.removeprefix("vehicle-sim: stats "))
    assert stats["sim_time_s"] == pytest.approx(1.0)
    assert stats["lockstep.ticks"] == 101 and stats["lockstep.wait_s"] == 0.0
    assert "speed max, lockstep" in r.stdout


def test_vehicle_sim_exits_1_naming_a_missing_expected_peer(free_port):
    r = _cli("--lockstep", "--lockstep-peers", "companion,arms-emulator",
             "--lockstep-start-timeout-s", "0.5", *_cli_ports(free_port))
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    assert "companion, arms-emulator" in r.stderr and "--lockstep-start-timeout-s" in r.stderr


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--speed", "0"], "--speed"),
        (["--speed", "fast"], "--speed"),
        (["--lockstep-peers", "bad name"], "--lockstep-peers"),
        (["--lockstep-peers", "companion,"], "--lockstep-peers"),
        (["--lockstep-peer-timeout-s", "601"], "--lockstep-peer-timeout-s"),
        (["--lockstep-start-timeout-s", "0"], "--lockstep-start-timeout-s"),
    ],
)
def test_bad_lockstep_options_exit_2_naming_the_option(args, named):
    r = _cli(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert named in r.stderr and "Traceback" not in r.stderr


def test_speed_max_is_accepted(free_port):
    r = _cli("--speed", "max", "--duration-s", "0.2", *_cli_ports(free_port))
    assert r.returncode == 0, r.stderr
    assert "speed max" in r.stdout


# ------------------------------------------------------------------------------- determinism
@dataclass
class Run:
    mavlink: list[bytes] = field(default_factory=list)
    mocap: list[bytes] = field(default_factory=list)
    clock: list[bytes] = field(default_factory=list)
    stats: dict = field(default_factory=dict)


def _scripted_run(free_port, n_ticks: int, jitter: bool, seed: int) -> Run:
    """Two scripted peers, the same inputs at the same ticks; with ``jitter`` random wall-clock
    delays before every ack (and some acks sent before the frame they name)."""
    rnd = random.Random(seed)
    sim = _sim(free_port, lockstep_peers=(COMPANION_PEER, ARMS_EMULATOR_PEER), seed=3)
    out = Run()
    companion = Peer(sim, COMPANION_PEER)
    emulator = Peer(sim, ARMS_EMULATOR_PEER)
    mocap_sub = companion.session.declare_subscriber(
        Keys(sim.ns).mocap_pose, lambda s: out.mocap.append(s.payload.to_bytes()))
    state_pubs = {side: emulator.session.declare_publisher(Keys(sim.ns).arm_state(side))
                  for side in ("left", "right")}
    stop = threading.Event()
    errors: list[BaseException] = []

    def collect() -> None:
        sim.collector.settimeout(0.05)
        while not stop.is_set():
            try:
                out.mavlink.append(sim.collector.recv(65535))
            except TimeoutError:
                continue
            except OSError:
                return

    def delay() -> None:
        if jitter:
            time.sleep(rnd.choice((0.0, 0.0, rnd.uniform(0.0, 0.004), rnd.uniform(0.0, 0.02))))

    def companion_loop() -> None:
        try:
            last = None
            for _ in range(n_ticks):
                k = companion.next_tick()
                frame = None
                if k == 3:
                    frame = mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
                elif k == 5:
                    frame = mavlink.MAVLink_command_long_message(
                        1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                        mavlink.MAVLINK_MSG_ID_ATTITUDE, 20000, 0, 0, 0, 0, 0)
                elif k == 7:
                    frame = mavlink.MAVLink_param_request_read_message(1, 1, b"MPC_XY_P", -1)
                elif k == 9:
                    frame = mavlink.MAVLink_command_long_message(
                        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                elif k >= 10 and k % 3 == 0:
                    frame = mavlink.MAVLink_set_position_target_local_ned_message(
                        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x9F8, 0.01 * k, 0.0, -1.0,
                        0, 0, 0, 0, 0, 0, 0.0, 0)
                delay()
                if frame is not None and jitter and k % 4 == 0:  # the ack first, the frame soon
                    last = companion.mav.seq
                    companion.ack(_t(k), last)
                    time.sleep(0.003)
                    companion.send(frame)
                    continue
                if frame is not None:
                    last = companion.send(frame)
                companion.ack(_t(k), last)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    def emulator_loop() -> None:
        try:
            status = ArmStatus(mode="track", watchdog=False, clamped=(False,) * 4,
                               at_stop=(False,) * 4, counters={n: 0 for n in COUNTER_NAMES})
            seq = 0
            for _ in range(n_ticks):
                k = emulator.next_tick()
                seq += 1
                for i, side in enumerate(("left", "right")):
                    q = (0.002 * k * (1 + i), 1.5, -0.001 * k, 0.003 * k)
                    state = ArmState(seq, _t(k), q, (0.0,) * 4, (0.0,) * 4, q, status, side=side)
                    state_pubs[side].put(state.encode())
                delay()
                emulator.ack(_t(k), arm_state_seq={"left": seq, "right": seq})
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=f, daemon=True) for f in (collect, companion_loop, emulator_loop)]
    try:
        for th in threads:
            th.start()
        sim.start(duration_s=n_ticks * 0.01)
        sim.thread.join(timeout=120)
        assert not sim.thread.is_alive()
        time.sleep(0.3)  # the last datagrams and samples
        stop.set()
        assert not errors, errors
        out.stats = sim.server.stats()
        with companion._lock:
            out.clock = [r for r, s in zip(companion.raw, companion.samples, strict=True)
                         if not s.get("held") and s["seq"] > 0]  # tick 0 may come held only
        return out
    finally:
        stop.set()
        mocap_sub.undeclare()
        companion.close()
        emulator.close()
        sim.close()


def test_the_same_inputs_at_the_same_ticks_give_the_same_bytes(free_port):
    n = 150
    a = _scripted_run(free_port, n, jitter=False, seed=1)
    b = _scripted_run(free_port, n, jitter=True, seed=2)
    for run in (a, b):
        assert run.stats["lockstep.mavlink_grace_expired"] == 0, run.stats
        assert run.stats["server.arm_states_applied"] > 0
        assert run.stats["rx.setpoints.position"] > 0
        assert len(run.clock) == n
    assert b.stats["lockstep.wait_s"] > 0
    assert len(a.mavlink) > 300 and len(a.mocap) > 100
    assert len(a.mavlink) == len(b.mavlink)
    assert a.mavlink == b.mavlink
    assert a.mocap == b.mocap
    assert a.clock == b.clock
