"""``arms-emulator`` as a lockstep peer (:mod:`aerial_interfaces.lockstep`).

The test plays the simulator (lockstep clock samples out; the emulator's states and acks in) and
the companion (arm commands out), each on a Zenoh session of its own, against an in-process
:class:`arms.emulator.ArmEmulator` on a third session listening on a free port.
"""

from __future__ import annotations

import math
import queue
import random
import threading
import time

import pytest

from aerial_interfaces.arm_protocol import HOME_POSITION_RAD, ArmCommand, decode_state
from aerial_interfaces.bus import Keys, encode_json, open_session
from aerial_interfaces.lockstep import (
    ARMS_EMULATOR_PEER,
    COMPANION_PEER,
    TurnAck,
    decode_turn_ack,
    encode_clock_sample,
    liveliness_key,
    liveliness_pattern,
)
from arms.emulator import LOCKSTEP_COMMAND_WAIT_S, ArmEmulator, EmulatorConfig, StuckJoint
from arms.servo import ServoParams
from tests.support.ports import free_port

from .conftest import unique_namespace

SIDES = ("left", "right")
TICK_S = 0.01


def _wait(predicate, timeout: float = 10.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not met within {timeout} s")
        time.sleep(0.001)


class Lockstep:
    """The emulator under test, and the test's simulator and companion sessions."""

    def __init__(self, **config) -> None:
        self.ns = unique_namespace("ls")
        self.config = EmulatorConfig(namespace=self.ns, **config)
        self.keys = Keys(self.ns)
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.emu_session = open_session(listen=[endpoint])
        self.emu = ArmEmulator(self.emu_session, self.config)
        self._runner = threading.Thread(target=self.emu.run, daemon=True)
        self._runner.start()
        self.sim = open_session(connect=[endpoint])
        self.companion = open_session(connect=[endpoint])
        self._lock = threading.Lock()
        self.states: dict[str, list[bytes]] = {side: [] for side in SIDES}
        self.acks: list[bytes] = []
        self._subs = [
            self.sim.declare_subscriber(self.keys.arm_state(side), self._recorder(self.states[side]))
            for side in SIDES
        ]
        self._subs.append(self.sim.declare_subscriber(self.keys.clock_ack(ARMS_EMULATOR_PEER), self._recorder(self.acks)))
        self._clock_pub = self.sim.declare_publisher(self.keys.clock)
        self._cmd_pubs = {side: self.companion.declare_publisher(self.keys.arm_command(side)) for side in SIDES}
        self._clock_seq = 0
        token = liveliness_key(self.ns, ARMS_EMULATOR_PEER)
        for s in (self.sim, self.companion):
            # the token is the emulator's last declaration: seen, its subscribers are known here
            _wait(lambda s=s: any(r.ok is not None for r in s.liveliness().get(token, timeout=1.0)),
                  what="the emulator's liveliness token")
            # an answered query came after this session's subscribers: the emulator knows them
            _wait(lambda s=s: any(r.ok is not None for r in s.get(self.keys.arms_info, timeout=1.0)),
                  what="the emulator's info")

    def _recorder(self, out: list[bytes]):
        def on_sample(sample) -> None:
            with self._lock:
                out.append(sample.payload.to_bytes())
        return on_sample

    def tick(self, t: float, acks: dict[str, TurnAck] | None = None, *, held: bool = False) -> None:
        """Publish the clock sample of tick ``t`` as ``vehicle-sim --lockstep`` does."""
        sample = encode_clock_sample(t, seq=self._clock_seq, speed=1.0, mavlink_seq={}, mocap_seq=None,
                                     acks=acks or {}, held=held)
        self._clock_seq += 1
        self._clock_pub.put(encode_json(sample))

    def send(self, side: str, seq: int, stamp: float, position, velocity=None) -> None:
        """An arm command as the companion's ArmClient sends it."""
        self._cmd_pubs[side].put(encode_json(ArmCommand(seq, stamp, tuple(position), velocity).to_json()))

    def distinct_acks(self) -> int:
        """Acks received, a held repeat's re-ack (the same bytes again) not counted."""
        with self._lock:
            acks = list(self.acks)
        return sum(1 for i, a in enumerate(acks) if i == 0 or a != acks[i - 1])

    def wait_acks(self, n: int, timeout: float = 10.0) -> list[bytes]:
        # distinct ones: counting a re-ack let the test go on before the tick's own ack came
        _wait(lambda: self.distinct_acks() >= n, timeout, f"{n} acks")
        with self._lock:
            return list(self.acks)

    def received(self) -> tuple[dict[str, list[bytes]], list[bytes]]:
        """What arrived, once the states named by the last ack are all in."""
        with self._lock:
            last = decode_turn_ack(self.acks[-1]) if self.acks else None
        if last is not None:
            for side, seq in last.arm_state_seq.items():
                _wait(lambda side=side, seq=seq: any(decode_state(p).seq == seq for p in list(self.states[side])),
                      what=f"{side} state {seq}")
        with self._lock:
            return {side: list(v) for side, v in self.states.items()}, list(self.acks)

    def close(self) -> None:
        self.emu.stop()
        self._runner.join(10)
        assert not self._runner.is_alive(), "run() did not end on stop()"
        for sub in self._subs:
            sub.undeclare()
        self.emu.close()
        for s in (self.sim, self.companion, self.emu_session):
            s.close()


@pytest.fixture
def lockstep():
    made: list[Lockstep] = []

    def make(**config) -> Lockstep:
        h = Lockstep(**config)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def _t(k: int, t0: float = 0.0) -> float:
    return round(t0 + k * TICK_S, 9)


# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rate_hz", [100.0, 50.0])
def test_one_ack_per_tick_naming_the_states_stamped_at_it(lockstep, rate_hz):
    # no --lockstep: the emulator free-runs on the wall clock until the first lockstep tick
    h = lockstep(rate_hz=rate_hz)
    _wait(lambda: h.states["left"], what="a wall-clock state")
    t0, n = 5.0, 40
    ticks = [_t(k, t0) for k in range(1, n + 1)]
    for k, t in enumerate(ticks, start=1):
        h.tick(t, held=(k == 10))  # a held sample with a new time is a tick
        if k % 4 == 0:
            h.tick(t, held=True)  # the simulator's "still alive" repeat: not a tick
        h.wait_acks(k)
    h.tick(ticks[-1], held=True)
    _wait(lambda: h.emu.stats()["lockstep_repeated_ticks"] == n // 4 + 1, what="the last repeat")
    h.wait_acks(n)  # every tick's own ack in (a re-ack no longer stands for one)
    states, raw = h.received()
    # one ack per tick; a held repeat of the tick just acked is acked again, byte for byte (an
    # ack lost on the way must not hold the simulator)
    first = [a for i, a in enumerate(raw) if i == 0 or a != raw[i - 1]]
    assert len(raw) - len(first) <= n // 4 + 1  # a repeat that came before the ack: none
    acks = [decode_turn_ack(a) for a in first]
    assert [a.sim_time_s for a in acks] == ticks
    assert all(a.mavlink is None and not a.arm_command_seq for a in acks)
    # states on the rate grid of sim time (100 Hz: at every 10 ms tick), stamped exactly at a tick
    grid = [t for i, t in enumerate(ticks) if i == 0 or math.floor(t * rate_hz + 1e-6) > math.floor(ticks[i - 1] * rate_hz + 1e-6)]
    # (50 Hz: the first tick, 5.01, has the state of grid point 5.00 due, then 5.02, 5.04, ...)
    assert grid == (ticks if rate_hz == 100.0 else [ticks[0], *ticks[1::2]])
    for side in SIDES:
        sim_states = [decode_state(p) for p in states[side] if decode_state(p).status.clock == "sim"]
        assert [st.stamp_s for st in sim_states] == grid  # never two with one stamp
        seqs = [st.seq for st in sim_states]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # no drop configured: no gap
        # each ack names the last state published at or before its tick
        for ack in acks:
            assert ack.arm_state_seq[side] == [st.seq for st in sim_states if st.stamp_s <= ack.sim_time_s][-1]
    _wait(lambda: h.emu.stats()["lockstep_repeated_ticks"] == n // 4 + 1, what="the last repeat")
    assert h.emu.stats()["lockstep_ticks"] == n
    assert h.emu.stats()["lockstep_command_waits_expired"] == 0


def _announced_command_run(h: Lockstep, command_first: bool) -> dict[str, list[bytes]]:
    target = [HOME_POSITION_RAD["left"][0] + 0.4, *HOME_POSITION_RAD["left"][1:]]
    for k in (1, 2, 3):
        h.tick(_t(k))
        h.wait_acks(k)
    # the companion took tick 3 and sent command 0 stamped 0.03; tick 4 announces it
    tick4_acks = {COMPANION_PEER: TurnAck(_t(3), arm_command_seq={"left": 0})}
    if command_first:
        h.send("left", 0, _t(3), target)
        time.sleep(0.03)
        h.tick(_t(4), tick4_acks)
    else:
        h.tick(_t(4), tick4_acks)
        time.sleep(0.03)  # the command is late: the emulator must wait for it
        h.send("left", 0, _t(3), target)
    h.wait_acks(4)
    for k in (5, 6, 7):
        h.tick(_t(k), {COMPANION_PEER: TurnAck(_t(k - 1), arm_command_seq={"left": 0})})
        h.wait_acks(k)
    states, _ = h.received()
    return states


def test_the_emulator_waits_for_an_announced_command(lockstep):
    first = lockstep(lockstep=True)
    late = lockstep(lockstep=True)
    in_order = _announced_command_run(first, command_first=True)
    waited = _announced_command_run(late, command_first=False)
    assert waited == in_order  # byte for byte, both arms
    assert late.emu.stats()["lockstep_command_waits"] >= 1
    assert late.emu.stats()["lockstep_command_waits_expired"] == 0
    left = {st.stamp_s: st for st in map(decode_state, waited["left"])}
    assert sorted(left) == [_t(k) for k in range(1, 8)]
    assert left[_t(3)].status.last_command_seq is None
    # applied at its stamp (0.03) + the 2 ms bus latency, in the step to 0.04: 8 ms old there
    applied = left[_t(4)]
    assert applied.status.last_command_seq == 0 and applied.status.mode == "track"
    latency = ServoParams().latency_s
    assert applied.status.command_age_s == round(_t(4) - (_t(3) + latency), 6)
    assert applied.reference_rad[0] == HOME_POSITION_RAD["left"][0] + 0.4
    assert applied.velocity_rad_s[0] > 0  # moving already (by less than an encoder count)
    assert left[_t(5)].position_rad[0] > HOME_POSITION_RAD["left"][0]


def _script(n_ticks: int) -> dict[int, list[tuple[str, list[float], list[float] | None]]]:
    """The companion's commands after it takes tick k (stamped t_k): most ticks, both arms, a
    sine on every joint; some ticks one arm or none."""
    plan = {}
    for k in range(1, n_ticks + 1):
        t = _t(k)
        cmds = []
        for i, side in enumerate(SIDES):
            if (k + i) % 5 == 0:
                continue
            home = HOME_POSITION_RAD[side]
            pos = [h + 0.5 * math.sin(2 * math.pi * 2.0 * t + j) for j, h in enumerate(home)]
            vel = [0.5 * 2 * math.pi * 2.0 * math.cos(2 * math.pi * 2.0 * t + j) for j in range(4)] if k % 2 else None
            cmds.append((side, pos, vel))
        plan[k] = cmds
    return plan


def _drive(h: Lockstep, plan, rng: random.Random | None) -> None:
    """Play the simulator and the companion through ``plan``. With ``rng``, the companion (a
    worker thread, in order) sends each step's commands after a random wall delay, often after the
    simulator has already published the next tick announcing them; the simulator publishes with
    jitter and repeats held samples."""
    steps: queue.Queue = queue.Queue()

    def companion() -> None:
        while (item := steps.get()) is not None:
            k, seqs = item
            for side, pos, vel in plan[k]:
                if rng is not None:
                    time.sleep(rng.uniform(0.0, 0.012))
                h.send(side, seqs[side], _t(k), pos, vel)

    worker = threading.Thread(target=companion, daemon=True)
    worker.start()
    next_seq = dict.fromkeys(SIDES, 0)
    announced: dict[str, int] = {}
    try:
        for k in sorted(plan):
            acks = {COMPANION_PEER: TurnAck(_t(k - 1), arm_command_seq=dict(announced))} if k > 1 else {}
            if rng is not None:
                time.sleep(rng.uniform(0.0, 0.004))
            h.tick(_t(k), acks)
            if rng is not None and rng.random() < 0.3:
                h.tick(_t(k), acks, held=True)
            seqs = {}
            for side, _, _ in plan[k]:
                seqs[side] = next_seq[side]
                next_seq[side] += 1
            steps.put((k, seqs))
            if rng is None:
                _wait(lambda: steps.empty(), what="the companion's step")
            h.wait_acks(k)
            announced.update(seqs)  # what the companion sent in step k, announced at tick k + 1
    finally:
        steps.put(None)
        worker.join(10)


def _distinct(acks: list[bytes]) -> list[bytes]:
    return [a for i, a in enumerate(acks) if i == 0 or a != acks[i - 1]]


def test_a_lockstep_run_is_reproducible_byte_for_byte(lockstep):
    plan = _script(60)
    config = dict(lockstep=True, drop_fraction=0.2, seed=11,
                  stuck_joints=(StuckJoint("right", 3),), stuck_after_s=0.25)
    calm = lockstep(**config)
    _drive(calm, plan, rng=None)
    calm_states, calm_acks = calm.received()
    jittery = lockstep(**config)
    _drive(jittery, plan, rng=random.Random(5))
    jittery_states, jittery_acks = jittery.received()

    assert jittery_states == calm_states
    # a held repeat of a tick already acked is acked again (byte for byte); how many repeats
    # fall after the ack depends on timing, the acks themselves do not
    assert _distinct(jittery_acks) == _distinct(calm_acks)
    assert len(_distinct(calm_acks)) == 60
    for h in (calm, jittery):
        stats = h.emu.stats()
        assert stats["lockstep_command_waits_expired"] == 0
    # the jittery run did make the emulator wait for announced commands
    assert jittery.emu.stats()["lockstep_command_waits"] > 0
    # and the faults were there: states lost (seq gaps), commands lost, the right elbow jammed
    acks = [decode_turn_ack(a) for a in calm_acks]
    for side in SIDES:
        states = [decode_state(p) for p in calm_states[side]]
        assert [st.stamp_s for st in states] == sorted({st.stamp_s for st in states})
        assert states[-1].seq + 1 > len(states)  # some dropped
        assert acks[-1].arm_state_seq[side] == states[-1].seq
        sent = sum(1 for k in range(1, 60) for s, _, _ in plan[k] if s == side)
        assert 0 < states[-1].status.counters["accepted"] < sent
    right = [decode_state(p) for p in calm_states["right"]]
    jammed = [st.position_rad[3] for st in right if st.stamp_s >= _t(26)]
    free = [st.position_rad[3] for st in right if st.stamp_s < _t(25)]
    assert len(set(jammed)) == 1 and len(set(free)) > 3


def test_a_command_that_never_comes_holds_the_emulator_one_second_at_most(lockstep):
    h = lockstep(lockstep=True)
    h.tick(_t(1))
    h.wait_acks(1)
    # tick 2 announces left command 0, which the companion (killed) never sent
    h.tick(_t(2), {COMPANION_PEER: TurnAck(_t(1), arm_command_seq={"left": 0})})
    h.wait_acks(2, timeout=LOCKSTEP_COMMAND_WAIT_S + 10)
    assert h.emu.stats()["lockstep_command_waits_expired"] == 1
    # the same stale ack again: not waited for a second time
    h.tick(_t(3), {COMPANION_PEER: TurnAck(_t(1), arm_command_seq={"left": 0})})
    h.wait_acks(3)
    states, acks = h.received()
    assert [decode_turn_ack(a).sim_time_s for a in acks] == [_t(1), _t(2), _t(3)]
    left = [decode_state(p) for p in states["left"]]
    assert [st.stamp_s for st in left] == [_t(1), _t(2), _t(3)]
    assert all(st.status.last_command_seq is None for st in left)
    assert h.emu.stats()["lockstep_command_waits_expired"] == 1


def test_liveliness_token_lives_as_long_as_the_emulator():
    ns = unique_namespace("lv")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    watcher = open_session(listen=[endpoint])
    events: list[tuple[str, str]] = []
    lock = threading.Lock()

    def on_token(sample) -> None:
        with lock:
            events.append((str(sample.key_expr), str(sample.kind)))

    sub = watcher.liveliness().declare_subscriber(liveliness_pattern(ns), on_token, history=True)
    session = open_session(connect=[endpoint])
    emu = ArmEmulator(session, EmulatorConfig(namespace=ns))
    runner = threading.Thread(target=emu.run, daemon=True)
    runner.start()
    key = liveliness_key(ns, ARMS_EMULATOR_PEER)
    try:
        _wait(lambda: (key, "SampleKind.PUT") in events, what="the token")
    finally:
        emu.stop()
        runner.join(10)
        emu.close()
    _wait(lambda: (key, "SampleKind.DELETE") in events, what="the token's end")
    assert events == [(key, "SampleKind.PUT"), (key, "SampleKind.DELETE")]
    sub.undeclare()
    session.close()
    watcher.close()
