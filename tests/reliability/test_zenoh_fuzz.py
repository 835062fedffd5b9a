"""Zenoh fuzzing of every intake of the three processes (issue 12, item 5: hostile input).

For each process, 10,000 hostile payloads, a seeded random mix of every class below, are
published on its intakes from a Zenoh session of the test's own (BLOCK congestion control: none is
lost on the way):

* ``arms-emulator`` (a real process): ``{ns}/arms/{left,right}/command`` (intake ``arm_command``)
  and ``{ns}/clock`` (``clock``);
* ``vehicle-sim --lockstep`` (a real process): ``{ns}/arms/{left,right}/state`` (``arm_state``)
  and ``{ns}/clock/ack/fuzz`` (``clock_ack``);
* the companion's intakes, wired as its control loop wires them (``companion/control/aerial.py``:
  :class:`LockstepTicks` on the bus clock, a pumped :class:`MocapClient` into a
  :class:`StateEstimator`, a pumped :class:`ArmClient`) on a Zenoh session of their own in this
  process, pumped by a thread as the loop pumps them: ``{ns}/mocap/pose`` (``mocap_pose``),
  ``{ns}/arms/{left,right}/state`` (``arm_state``), ``{ns}/clock`` (``clock``) and the replies of
  a hostile ``{ns}/arms/info`` queryable to :meth:`ArmClient.request_info` (``arm_info``);
* ``companion run`` (a real process) flying a mission in the lockstep stack of
  tests/e2e/stack.py: ``{ns}/mocap/pose``, ``{ns}/arms/{left,right}/state`` and ``{ns}/clock``
  in its execute phase, the test holding each tick of the fuzz as a lockstep peer of the
  simulator until what it sent is judged (see its test); its counts are also the last word of
  its flight log (``/events`` code ``mission.intake_drops``), and the flight must succeed.

The classes, each named after the :class:`aerial_interfaces.bus.DropReason` it must be dropped
under: ``too_large`` (over the 1 MiB cap), ``empty``, ``not_utf8`` (invalid UTF-8 in a string),
``too_deep`` (arrays or objects nested 3,000 to 6,000 deep), ``huge_number`` (a 400-digit integer,
a 400-digit number with a fraction, 1e400), ``non_finite`` (``NaN``, ``Infinity``, ``-Infinity``
in a field the decoder reads or one it ignores), ``not_json`` (truncated JSON, garbage),
``not_object`` (JSON arrays, strings, numbers, null), ``missing_field`` (a required field left
out) and ``wrong_type`` (a required field of the wrong JSON type). Every payload is otherwise the
intake's valid payload, so a decoder that let one class through would act on it.

Afterwards, for each process: it is alive, its intake drop counters (the queryable
``{ns}/stats/{process}/intake_drops``; the emulator's exit and the simulator's SIGUSR1 ``stats``
lines too) equal what was sent, per intake per class, exactly; nothing hostile moved anything
(the servos accepted no command and hold the home pose; the simulator applied no arm state; the
companion fused no mocap sample and took no arm state) and it still works (the emulator follows a
valid command; the simulator's clock advances and it applies a valid arm state; the companion
takes a valid clock sample, mocap sample, arm state and arm info; the companion process flies
its mission to success, no NaN in its setpoints). The figures are printed
(``-s``) and are the README's "Zenoh fuzz" rows::

    .venv/bin/python -m pytest -s -n 0 tests/reliability/test_zenoh_fuzz.py
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from aerial_interfaces.arm_protocol import HOME_POSITION_RAD, ArmCommand, decode_state
from aerial_interfaces.bus import DROP_REASONS, Clock, Keys, decode_json_object, open_session
from aerial_interfaces.lockstep import COMPANION_PEER
from companion.arm_client import ArmClient
from companion.control.ticks import LockstepTicks, TickClock
from companion.estimation import StateEstimator
from companion.mocap_client import MocapClient
from tests.reliability import unique_namespace

N_PAYLOADS = 10_000
SEED = 20261222
MIB = 1 << 20
BIN = Path(sys.executable).parent

#: Every class sent, and how often (too_large is rarer: each is over 1 MiB on the wire).
CLASS_WEIGHTS = {
    "too_large": 0.01, "empty": 0.11, "not_utf8": 0.11, "too_deep": 0.11, "huge_number": 0.11,
    "non_finite": 0.11, "not_json": 0.11, "not_object": 0.11, "missing_field": 0.11,
    "wrong_type": 0.11,
}
assert set(CLASS_WEIGHTS) <= set(DROP_REASONS) and abs(sum(CLASS_WEIGHTS.values()) - 1) < 1e-9


# ------------------------------------------------------------------------------------------------
# The intakes' valid payloads, and how each is broken
# ------------------------------------------------------------------------------------------------

_STATUS = {"mode": "hold", "watchdog": True, "clamped": [False] * 4, "at_stop": [False] * 4,
           "counters": {"accepted": 0}, "clock": "wall", "last_command_seq": None,
           "command_age_s": None, "last_error": None}


class Intake:
    """One intake's valid payload (``template``), the fields a decoder requires (``required``),
    the numeric fields (``numbers``) and the wrong-typed values a field can be given."""

    def __init__(self, name: str, template: dict[str, Any], required: tuple[str, ...],
                 numbers: tuple[str, ...], wrong_types: dict[str, tuple[Any, ...]]) -> None:
        self.name, self.template, self.required = name, template, required
        self.numbers, self.wrong_types = numbers, wrong_types


def arm_command_intake() -> Intake:
    return Intake("arm_command", {"seq": 5, "stamp": 0.5, "position": [0.1, 1.2, 0.0, 0.3]},
                  ("seq", "stamp", "position"), ("seq", "stamp"),
                  {"seq": ("7", 1.5, True, {"n": 7}), "stamp": ("0.5", [0.5], True, None),
                   "position": ({"a": 1}, "x", [0, "x", 0, 0], [0, True, 0, 0])})


def arm_state_intake(side: str = "left") -> Intake:
    vec = {"position": ([0, "x", 0, 0], "x", {"a": 1}), "velocity": ("x", [None, 0, 0, 0]),
           "load": (0.5, [0, 0, {}, 0])}
    return Intake("arm_state",
                  {"seq": 3, "stamp": 0.5, "side": side, "joint_names": ["a", "b", "c", "d"],
                   "position": [0.0, 1.5, 0.0, 0.0], "velocity": [0.0] * 4, "load": [0.0] * 4,
                   "reference": [0.0, 1.5, 0.0, 0.0], "status": _STATUS},
                  ("seq", "stamp", "position", "velocity", "load", "status"), ("seq", "stamp"),
                  {"seq": ("3", 3.5, False), "stamp": ("0.5", [0.5], True), "side": (5, ["left"]),
                   **vec, "status": ([1], "hold", 7)})


def clock_intake() -> Intake:
    return Intake("clock", {"sim_time_s": 12.5, "speed": 1.0}, ("sim_time_s",), ("sim_time_s", "speed"),
                  {"sim_time_s": ("12.5", [12.5], True, None), "speed": ("fast", [1.0])})


def clock_ack_intake() -> Intake:
    return Intake("clock_ack", {"sim_time_s": 0.5, "arm_state_seq": {"left": 3}}, ("sim_time_s",),
                  ("sim_time_s",),
                  {"sim_time_s": ("0.5", None, [0]), "mavlink": ([1], "x", 3),
                   "arm_state_seq": ([1], {"left": "3"}, {"left": 2.5}),
                   "arm_command_seq": ("x", {"right": True})})


def mocap_intake() -> Intake:
    # seq is judged as the arm protocol judges it (companion/estimation.py parse_mocap_payload):
    # absent is missing_field, a string, a fraction, a bool or null is wrong_type
    return Intake("mocap_pose", {"seq": 4, "stamp": 0.5, "position_ned": [1.0, -2.0, -3.0],
                                 "quaternion_wxyz": [1.0, 0.0, 0.0, 0.0]},
                  ("seq", "stamp", "position_ned", "quaternion_wxyz"), ("seq", "stamp"),
                  {"seq": ("4", 4.5, True, None, [4]), "stamp": ("0.5", None, [0.5]),
                   "position_ned": ("x", {"a": 1}, [0, "x", 0]),
                   "quaternion_wxyz": ([1, "0", 0, 0], 1.0)})


def arm_info_template(ns: str) -> dict[str, Any]:
    from aerial_interfaces.arm_protocol import joint_limits, urdf_joint_names
    sides = ("left", "right")
    return {"namespace": ns, "joint_order": ["a", "b", "c", "d"],
            "joint_names": {s: list(urdf_joint_names(s)) for s in sides},
            "limits": {s: [lim.to_json() for lim in joint_limits(s)] for s in sides},
            "servo": {"latency_s": 0.004}, "rate_hz": 100.0, "watchdog_timeout_s": 0.2,
            "home_position_rad": {s: list(HOME_POSITION_RAD[s]) for s in sides},
            "clock": "wall", "faults": {}}


def arm_info_intake(ns: str) -> Intake:
    return Intake("arm_info", arm_info_template(ns),
                  ("namespace", "joint_names", "limits", "servo", "rate_hz", "watchdog_timeout_s",
                   "home_position_rad"), ("rate_hz", "watchdog_timeout_s"),
                  {"rate_hz": ([1],), "watchdog_timeout_s": ({"a": 1},), "servo": ([1],),
                   "joint_names": (5,), "limits": (5,), "home_position_rad": (5,)})


class Fuzzer:
    """Builds the hostile payloads from an intake's valid one; counts what it built per intake."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.sent: dict[str, Counter[str]] = {}
        self.last_class = ""  # the class of the last payload built
        self._classes = list(CLASS_WEIGHTS)
        self._p = np.array(list(CLASS_WEIGHTS.values()))

    def _with(self, intake: Intake, field: str, literal: bytes) -> bytes:
        """The template with ``field`` (a new one if the template has none) set to ``literal``."""
        obj = {**intake.template, field: "__FUZZ__"}
        return json.dumps(obj, separators=(",", ":")).encode().replace(b'"__FUZZ__"', literal)

    def _pick(self, options):
        return options[int(self.rng.integers(len(options)))]

    def payload(self, intake: Intake) -> bytes:
        rng = self.rng
        cls = self._classes[int(rng.choice(len(self._classes), p=self._p))]
        self.sent.setdefault(intake.name, Counter())[cls] += 1
        self.last_class = cls
        valid = json.dumps(intake.template, separators=(",", ":")).encode()
        if cls == "too_large":
            return self._with(intake, "pad", b'"' + b"x" * (MIB + int(rng.integers(0, 4096))) + b'"')
        if cls == "empty":
            return b""
        if cls == "not_utf8":
            bad = b"\xff" + rng.bytes(int(rng.integers(0, 8)))
            return self._with(intake, "note", b'"' + bad + b'"')
        if cls == "too_deep":
            depth = int(rng.integers(3000, 6001))
            kind = int(rng.integers(3))
            if kind == 0:
                return self._with(intake, self._pick(intake.required), b"[" * depth + b"]" * depth)
            if kind == 1:
                return b'{"a":' * depth + b"1" + b"}" * depth
            return b"[" * depth  # unterminated as well
        if cls == "huge_number":
            literal = self._pick([b"1" * 400, b"-" + b"9" * 400, b"7" * 400 + b".25", b"1e400", b"-2E999"])
            return self._with(intake, self._pick((*intake.numbers, "extra")), literal)
        if cls == "non_finite":
            literal = self._pick([b"NaN", b"Infinity", b"-Infinity", b"[0,NaN]"])
            return self._with(intake, self._pick((*intake.numbers, "extra")), literal)
        if cls == "not_json":
            if rng.random() < 0.8:
                return valid[: int(rng.integers(1, len(valid)))]  # truncated
            return self._pick([b"not json", b"{", b"}{", b'{"seq":1,}', b"{'seq': 1}", b"\x00\x01"])
        if cls == "not_object":
            return self._pick([b"[" + valid + b"]", b'"text"', b"42", b"null", b"true", b"[]", b"-1.5"])
        if cls == "missing_field":
            field = self._pick(intake.required)
            return json.dumps({k: v for k, v in intake.template.items() if k != field}).encode()
        assert cls == "wrong_type"
        field = self._pick(list(intake.wrong_types))
        value = self._pick(intake.wrong_types[field])
        return json.dumps({**intake.template, field: value}).encode()

    def expected(self) -> dict[str, dict[str, int]]:
        """What the process must have counted: ``{intake: {reason: n}}`` in DROP_REASONS order."""
        return {name: {r: c[r] for r in DROP_REASONS if c.get(r)} for name, c in sorted(self.sent.items())}

    def total(self) -> int:
        return sum(sum(c.values()) for c in self.sent.values())


def test_the_fuzz_classes_are_what_the_decoders_say() -> None:
    """The generator's own check (no process): every payload it builds for an intake is refused by
    that intake's decoder with the class's reason."""
    from aerial_interfaces.arm_protocol import CommandRejected, decode_command, decode_info
    from aerial_interfaces.bus import PayloadError
    from aerial_interfaces.lockstep import decode_turn_ack
    from companion.estimation import parse_mocap_payload

    def clock(payload: bytes) -> None:
        Clock().on_clock_sample(payload, "clock")

    decoders: list[tuple[Intake, Callable[[bytes], Any]]] = [
        (arm_command_intake(), decode_command), (arm_state_intake(), decode_state),
        (clock_intake(), clock), (clock_ack_intake(), decode_turn_ack),
        (mocap_intake(), parse_mocap_payload), (arm_info_intake("ns"), decode_info),
    ]
    fuzz = Fuzzer(SEED + 1)
    seen: Counter[str] = Counter()
    for intake, decode in decoders:
        decode(json.dumps(intake.template).encode())  # the template itself is valid
        for _ in range(300):
            payload = fuzz.payload(intake)
            with pytest.raises(PayloadError) as info:
                decode(payload)
            cls = fuzz.last_class
            assert info.value.drop_reason == cls, (intake.name, cls, payload[:200], str(info.value))
            if isinstance(info.value, CommandRejected):
                assert info.value.reason in ("malformed", "non_finite")
            seen[cls] += 1
    assert set(seen) == set(CLASS_WEIGHTS)


# ------------------------------------------------------------------------------------------------
# Processes and sessions
# ------------------------------------------------------------------------------------------------


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Process:
    """A console script as a real process; its stdout lines are kept and can be waited for."""

    def __init__(self, script: str, *args: str, ready: str = "ready", timeout_s: float = 60.0) -> None:
        self.argv = [str(BIN / script), *args]
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     stdin=subprocess.DEVNULL, text=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.lines: list[str] = []
        self._q: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        self.wait_line(ready, timeout_s)

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            self._q.put(line)

    def wait_line(self, text: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self._q.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                if time.monotonic() >= deadline or self.proc.poll() is not None:
                    rc = self.stop(signal.SIGKILL)
                    err = self.proc.stderr.read() if self.proc.stderr else ""
                    raise AssertionError(f"{self.argv} printed no {text!r} (rc {rc}): "
                                         f"{''.join(self.lines)}{err}") from None
                continue
            if text in line:
                return line

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


@pytest.fixture
def procs() -> Iterator[list[_Process]]:
    started: list[_Process] = []
    yield started
    for p in started:
        p.stop(signal.SIGKILL)


def _wait(predicate: Callable[[], Any], timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


def _intake_drops(session: zenoh.Session, keys: Keys, process: str) -> dict[str, dict[str, int]]:
    """The process's answer on ``{ns}/stats/{process}/intake_drops`` ({} when none came)."""
    for reply in session.get(keys.intake_drops(process), timeout=2.0):
        if reply.ok is not None:
            obj = decode_json_object(reply.ok.payload.to_bytes(), keys.intake_drops(process))
            assert obj["process"] == process and obj["reasons"] == list(DROP_REASONS)
            return obj["dropped"]
    return {}


def _intake_drops_answered(session: zenoh.Session, keys: Keys, process: str) -> bool:
    return any(r.ok is not None for r in session.get(keys.intake_drops(process), timeout=2.0))


def _total(dropped: dict[str, dict[str, int]]) -> int:
    return sum(sum(per.values()) for per in dropped.values())


def _publisher(session: zenoh.Session, key: str) -> Any:
    # BLOCK: never dropped on the way under the burst (every payload must reach the intake)
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)


def _report(process: str, fuzz: Fuzzer, dropped: dict[str, dict[str, int]], wall_s: float) -> None:
    by_reason: Counter[str] = Counter()
    for per in dropped.values():
        by_reason.update(per)
    print(f"\n[zenoh fuzz] {process}: {fuzz.total()} payloads sent in {wall_s:.1f} s, "
          f"{_total(dropped)} dropped; by reason {dict(sorted(by_reason.items(), key=lambda kv: DROP_REASONS.index(kv[0])))}; "
          f"by intake {json.dumps(dropped, separators=(',', ':'))}")


# ------------------------------------------------------------------------------------------------
# arms-emulator
# ------------------------------------------------------------------------------------------------


def test_arms_emulator_drops_and_counts_every_hostile_payload(procs: list[_Process]) -> None:
    ns = unique_namespace("zfz")
    keys = Keys(ns)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    emu = _Process("arms-emulator", "--zenoh-listen", endpoint, "--namespace", ns)
    procs.append(emu)
    session = open_session(connect=[endpoint])
    states: dict[str, list[bytes]] = {"left": [], "right": []}
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        side = str(sample.key_expr).split("/")[-2]
        with lock:
            states[side].append(sample.payload.to_bytes())

    sub = session.declare_subscriber(keys.arm_state("*"), on_state)
    try:
        _wait(lambda: all(states.values()), 30, "the emulator's states")
        pubs = {side: _publisher(session, keys.arm_command(side)) for side in ("left", "right")}
        clock_pub = _publisher(session, keys.clock)
        fuzz = Fuzzer(SEED)
        command, clock = arm_command_intake(), clock_intake()
        t0 = time.monotonic()
        for _ in range(N_PAYLOADS):
            if fuzz.rng.random() < 0.8:
                pubs["left" if fuzz.rng.random() < 0.5 else "right"].put(fuzz.payload(command))
            else:
                clock_pub.put(fuzz.payload(clock))
        assert fuzz.total() == N_PAYLOADS
        expected = fuzz.expected()
        dropped = _wait(lambda: (d := _intake_drops(session, keys, "arms-emulator")) and
                        _total(d) >= N_PAYLOADS and d, 60, "the emulator's drop counters")
        wall_s = time.monotonic() - t0
        assert dropped == expected
        assert emu.proc.poll() is None

        # The servos dropped every command too (status.counters), accepted none: the home pose held.
        def servo_drops() -> int:
            with lock:
                last = {side: decode_state(v[-1], keys.arm_state(side)) for side, v in states.items()}
            assert all(st.status.counters["accepted"] == 0 for st in last.values())
            for side, st in last.items():
                assert st.position_rad == pytest.approx(HOME_POSITION_RAD[side], abs=1e-3)
                assert all(math.isfinite(v) for v in (*st.position_rad, *st.velocity_rad_s, *st.load))
            return sum(st.status.counters[r] for st in last.values()
                       for r in ("malformed", "non_finite", "wrong_joint_count"))

        n_commands = sum(expected["arm_command"].values())
        _wait(lambda: servo_drops() == n_commands, 30, "the servos to judge every command")
        assert last_state_clock(states, lock, keys) == "wall"  # no hostile clock sample was taken

        # Still working: a valid command, streamed at 50 Hz as the companion does, is followed.
        target = (0.2, 1.3, -0.1, 0.4)
        seq = iter(range(1_000_000))

        def follows() -> bool:
            pubs["left"].put(ArmCommand(next(seq), 0.0, target).encode())
            time.sleep(0.02)
            with lock:
                st = decode_state(states["left"][-1], keys.arm_state("left"))
            return st.status.counters["accepted"] > 0 and st.reference_rad == pytest.approx(target) \
                and st.position_rad == pytest.approx(target, abs=0.01)

        _wait(follows, 30, "the servos to follow a valid command")
        assert _intake_drops(session, keys, "arms-emulator") == expected
    finally:
        sub.undeclare()
        session.close()
    assert emu.stop(signal.SIGTERM) == 0
    line = emu.wait_line("arms-emulator: stats ", 10)
    stats = json.loads(line.split("arms-emulator: stats ", 1)[1])
    assert stats["intake_drops"] == expected
    assert stats["clock_errors"] == sum(expected["clock"].values())
    _report("arms-emulator", fuzz, dropped, wall_s)


def last_state_clock(states: dict[str, list[bytes]], lock: threading.Lock, keys: Keys) -> str:
    with lock:
        return decode_state(states["left"][-1], keys.arm_state("left")).status.clock


# ------------------------------------------------------------------------------------------------
# vehicle-sim
# ------------------------------------------------------------------------------------------------


def _sim_stats(sim: _Process) -> dict[str, Any]:
    n = sum(1 for ln in sim.lines if "vehicle-sim: stats " in ln)
    sim.proc.send_signal(signal.SIGUSR1)
    _wait(lambda: sum(1 for ln in sim.lines if "vehicle-sim: stats " in ln) > n, 10, "a stats line")
    line = [ln for ln in sim.lines if "vehicle-sim: stats " in ln][-1]
    return json.loads(line.split("vehicle-sim: stats ", 1)[1])


def test_vehicle_sim_drops_and_counts_every_hostile_payload(procs: list[_Process]) -> None:
    ns = unique_namespace("zfz")
    keys = Keys(ns)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    sim = _Process("vehicle-sim", "--namespace", ns, "--zenoh-listen", endpoint, "--lockstep",
                   "--no-gcs-link", "--api-local-port", "0",
                   "--api-remote-port", str(_free_port(socket.SOCK_DGRAM)))
    procs.append(sim)
    session = open_session(connect=[endpoint])
    clock_times: list[float] = []

    def on_clock(sample: zenoh.Sample) -> None:
        clock_times.append(float(decode_json_object(sample.payload.to_bytes(), keys.clock)["sim_time_s"]))

    sub = session.declare_subscriber(keys.clock, on_clock)
    try:
        _wait(lambda: len(clock_times) > 10, 30, "the simulator's clock")
        pubs = {side: _publisher(session, keys.arm_state(side)) for side in ("left", "right")}
        ack_pub = _publisher(session, keys.clock_ack("fuzz"))
        fuzz = Fuzzer(SEED + 2)
        states = {side: arm_state_intake(side) for side in ("left", "right")}
        ack = clock_ack_intake()
        t0 = time.monotonic()
        n_state = 0
        # The arm states wait in a ring channel of ARM_STATE_QUEUE (64) per side until the loop's
        # next step drains it: sent in batches of at most 40 per side, each drained (counted)
        # before the next, so Zenoh overwrites none.
        while fuzz.total() < N_PAYLOADS:
            per_side: Counter[str] = Counter()
            for _ in range(min(100, N_PAYLOADS - fuzz.total())):
                if fuzz.rng.random() < 0.6:
                    side = "left" if fuzz.rng.random() < 0.5 else "right"
                    if per_side[side] < 40:
                        per_side[side] += 1
                        n_state += 1
                        pubs[side].put(fuzz.payload(states[side]))
                        continue
                ack_pub.put(fuzz.payload(ack))
            sent = fuzz.total()
            _wait(lambda sent=sent: _total(_intake_drops(session, keys, "vehicle-sim")) >= sent, 30,
                  f"the simulator to judge {sent} payloads")
        assert fuzz.total() == N_PAYLOADS
        expected = fuzz.expected()
        dropped = _intake_drops(session, keys, "vehicle-sim")
        wall_s = time.monotonic() - t0
        assert dropped == expected
        assert sim.proc.poll() is None
        stats = _sim_stats(sim)
        assert {k: v for k, v in stats.items() if k.startswith("intake_drops.")} == {
            f"intake_drops.{intake}.{reason}": n for intake, per in expected.items() for reason, n in per.items()}
        assert stats["server.arm_states_dropped"] == n_state
        assert stats["server.arm_states_applied"] == 0  # nothing hostile moved the arms
        assert stats["lockstep.acks_malformed"] == sum(expected["clock_ack"].values())

        # Still working: the clock advances, a valid arm state is applied.
        t_before = clock_times[-1]
        _wait(lambda: clock_times[-1] > t_before + 0.2, 30, "the sim clock to advance")
        valid = dict(states["left"].template, seq=10_000)
        pubs["left"].put(json.dumps(valid).encode())
        _wait(lambda: _sim_stats(sim)["server.arm_states_applied"] == 1, 30, "a valid arm state applied")
        assert _intake_drops(session, keys, "vehicle-sim") == expected
    finally:
        sub.undeclare()
        session.close()
    _report("vehicle-sim", fuzz, dropped, wall_s)


# ------------------------------------------------------------------------------------------------
# companion
# ------------------------------------------------------------------------------------------------


def test_companion_intakes_drop_and_count_every_hostile_payload() -> None:
    from aerial_interfaces.bus import IntakeDrops, PayloadError

    ns = unique_namespace("zfz")
    keys = Keys(ns)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    drops = IntakeDrops()
    # the companion's intakes, as companion/control/aerial.py opens them
    companion = open_session(listen=[endpoint])
    bus_clock = Clock()
    tick_clock = TickClock(bus_clock)
    ticks = LockstepTicks(companion, keys, bus_clock, drops=drops)
    estimator = StateEstimator(clock=tick_clock)
    mocap = MocapClient(companion, estimator, tick_clock, namespace=ns, pumped=True, drops=drops)
    arms = ArmClient(companion, ns, clock=tick_clock, pumped=True, drops=drops)
    stop = threading.Event()

    def loop() -> None:  # the control loop's pumping, at 200 Hz
        while not stop.is_set():
            mocap.pump()
            arms.pump()
            time.sleep(0.005)

    pumper = threading.Thread(target=loop, daemon=True)
    pumper.start()
    fuzzer_session = open_session(connect=[endpoint])
    info_replies: queue.Queue[bytes] = queue.Queue()

    def on_info(query: zenoh.Query) -> None:
        query.reply(query.key_expr, info_replies.get(timeout=5))

    info_q = fuzzer_session.declare_queryable(keys.arms_info, on_info)
    try:
        # connected both ways: the companion's queryable answers, and its subscribers are known
        _wait(lambda: list(companion.info.peers_zid()) and
              _intake_drops_answered(fuzzer_session, keys, COMPANION_PEER), 20, "the companion's session")
        pubs = {"mocap": _publisher(fuzzer_session, keys.mocap_pose),
                "clock": _publisher(fuzzer_session, keys.clock),
                "left": _publisher(fuzzer_session, keys.arm_state("left")),
                "right": _publisher(fuzzer_session, keys.arm_state("right"))}
        fuzz = Fuzzer(SEED + 3)
        intakes = {"mocap": mocap_intake(), "clock": clock_intake(), "left": arm_state_intake("left"),
                   "right": arm_state_intake("right"), "info": arm_info_intake(ns)}
        t0 = time.monotonic()
        info_errors = 0
        for _ in range(N_PAYLOADS):
            u = fuzz.rng.random()
            which = ("mocap" if u < 0.4 else "clock" if u < 0.6 else "left" if u < 0.775
                     else "right" if u < 0.95 else "info")
            payload = fuzz.payload(intakes[which])
            if which != "info":
                pubs[which].put(payload)
                continue
            info_replies.put(payload)
            try:
                arms.request_info(timeout_s=5.0)
            except PayloadError:
                info_errors += 1
        assert fuzz.total() == N_PAYLOADS
        expected = fuzz.expected()
        _wait(lambda: drops.total() >= N_PAYLOADS, 60, "the companion to judge every payload")
        wall_s = time.monotonic() - t0
        dropped = drops.snapshot()
        assert dropped == expected
        assert _intake_drops(fuzzer_session, keys, COMPANION_PEER) == expected
        assert info_errors == sum(expected["arm_info"].values())
        # nothing hostile was taken: no clock sample, no mocap sample fused, no arm state
        assert not bus_clock.is_sim and ticks.malformed == sum(expected["clock"].values())
        assert mocap.accepted == 0 and estimator.stats().mocap_accepted == 0
        assert mocap.malformed == sum(expected["mocap_pose"].values())
        assert arms.latest_state("left") is None and arms.latest_state("right") is None
        assert arms.malformed_count("left") + arms.malformed_count("right") == sum(expected["arm_state"].values())

        # Still working: a clock sample, a mocap sample, an arm state and the arm info are taken.
        pubs["clock"].put(json.dumps({"sim_time_s": 20.0, "speed": 1.0}).encode())
        _wait(lambda: bus_clock.is_sim, 10, "a valid clock sample")
        tick_clock.set(bus_clock.now())
        t = tick_clock.now()
        pubs["mocap"].put(json.dumps({"seq": 1, "stamp": t, "position_ned": [1.0, -2.0, -3.0],
                                      "quaternion_wxyz": [1.0, 0.0, 0.0, 0.0]}).encode())
        pubs["left"].put(json.dumps(dict(intakes["left"].template, seq=5, stamp=t)).encode())
        _wait(lambda: mocap.accepted == 1 and arms.latest_state("left") is not None, 10,
              "a valid mocap sample and arm state")
        est = estimator.estimate()
        assert est.valid and est.position_ned == pytest.approx((1.0, -2.0, -3.0), abs=1e-6)
        assert arms.latest_state("left").seq == 5
        info_replies.put(json.dumps(intakes["info"].template).encode())
        assert arms.request_info(timeout_s=5.0).rate_hz == 100.0
        assert drops.snapshot() == expected
    finally:
        stop.set()
        pumper.join(5)
        info_q.undeclare()
        fuzzer_session.close()
        for obj in (mocap, arms, ticks):
            obj.close()
        companion.close()
    _report("companion", fuzz, dropped, wall_s)


# ------------------------------------------------------------------------------------------------
# companion, the real process, in flight
# ------------------------------------------------------------------------------------------------

#: The name of the test's lockstep peer (``vehicle-sim --lockstep-peers``).
FUZZ_PEER = "fuzz"
#: The fuzz starts at the first tick at or after this sim time: in the execute phase of the
#: mission flown (10.97 s to 14.97 s; the test checks it on the log).
FUZZ_FROM_S = 12.0
#: Hostile payloads published per tick held, and at most this many arm states per side (the
#: simulator's arm-state ring channel holds ARM_STATE_QUEUE = 64 per side between two drains).
CHUNK, MAX_ARM_STATES_PER_SIDE = 100, 40


def _until(predicate: Callable[[], Any], what: str, timeout_s: float = 30.0) -> Any:
    """Poll ``predicate`` every 2 ms until it is true (the bound only fails a broken process)."""
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.002)
    return value


def _sum(dropped: dict[str, dict[str, int]], *intakes: str) -> int:
    return sum(sum(dropped.get(i, {}).values()) for i in intakes)


def _numbers(m: Any) -> list[float]:
    if isinstance(m, dict):
        return [x for v in m.values() for x in _numbers(v)]
    if isinstance(m, list):
        return [x for v in m for x in _numbers(v)]
    return [float(m)] if isinstance(m, (int, float)) and not isinstance(m, bool) else []


@pytest.mark.slow
def test_companion_process_drops_and_counts_every_hostile_payload_in_flight(tmp_path: Path) -> None:
    """The companion as a real process (``companion run``, tests/e2e/stack.py: vehicle-sim,
    arms-emulator and the companion, lockstep) flies missions/takeoff_arms_land.yaml (its execute
    and hold phases shorter, tests.support.missions.SHORTER_PHASES); in its
    execute phase 10,000 hostile payloads are published on its intakes ``{ns}/mocap/pose``
    (``mocap_pose``), ``{ns}/arms/{left,right}/state`` (``arm_state``; the simulator takes them
    too) and ``{ns}/clock`` (``clock``; the arm emulator takes them too). (``arm_info`` is not
    among them: the companion process asks ``{ns}/arms/info`` nothing; the in-process test above
    fuzzes it.)

    Exact whatever the machine's speed: the test is a lockstep peer of the simulator
    (:class:`tests.e2e.stack.LockstepPeer`), so the flight stands at a tick while the test works
    there. At each tick from FUZZ_FROM_S on it first waits until everything published so far has
    been judged (the companion's ``arm_state`` and ``clock`` counts, which its Zenoh callbacks
    take, and the simulator's ``arm_state`` count, so its ring channel never overwrites), then
    publishes CHUNK more (BLOCK congestion control), then lets the tick pass. After the last, it
    lets tick after tick pass until the companion's counts (``mocap_pose`` is judged as the loop
    pumps it, at its ticks) equal what was sent. The companion's session is open all that time
    (it flies), and subscribed before (it joins the lockstep, at sim time 0, only after)."""
    from companion.flightlog import read_log
    from tests.e2e.stack import LockstepPeer, Stack
    from tests.support.missions import short_takeoff_arms_land
    from tests.support.processes import REPO

    mission = short_takeoff_arms_land(tmp_path)
    stack = Stack(tmp_path, sim_args=["--lockstep-peers", FUZZ_PEER])
    keys = Keys(stack.namespace)
    log_path = tmp_path / "fuzz.mcap"
    fuzz = Fuzzer(SEED + 4)
    intakes = {"mocap": mocap_intake(), "clock": clock_intake(), "left": arm_state_intake("left"),
               "right": arm_state_intake("right")}
    stop = threading.Event()
    errors: list[BaseException] = []
    seen: dict[str, Any] = {}
    comp: subprocess.Popen[str] | None = None
    session = None
    try:
        stack.start_arms()
        stack.start_sim()
        session = open_session(connect=[stack.endpoint])
        peer = LockstepPeer(session, stack.namespace, FUZZ_PEER)
        pubs = {"mocap": _publisher(session, keys.mocap_pose), "clock": _publisher(session, keys.clock),
                "left": _publisher(session, keys.arm_state("left")),
                "right": _publisher(session, keys.arm_state("right"))}

        def judged() -> bool:
            """Everything published so far that is judged on arrival has been: the companion's
            arm_state and clock, the simulator's arm_state."""
            sent = fuzz.expected()
            n_cb = _sum(sent, "arm_state", "clock")
            return (_sum(_intake_drops(session, keys, COMPANION_PEER), "arm_state", "clock") == n_cb
                    and _sum(_intake_drops(session, keys, "vehicle-sim"), "arm_state") == _sum(sent, "arm_state"))

        def publish_chunk() -> None:
            per_side: Counter[str] = Counter()
            for _ in range(min(CHUNK, N_PAYLOADS - fuzz.total())):
                u = fuzz.rng.random()
                which = "mocap" if u < 0.4 else "clock" if u < 0.6 else "left" if u < 0.8 else "right"
                if which in ("left", "right"):
                    if per_side[which] >= MAX_ARM_STATES_PER_SIDE:
                        which = "mocap"
                    else:
                        per_side[which] += 1
                pubs[which].put(fuzz.payload(intakes[which]))

        def fly() -> None:
            """The peer's ticks: acked at once, except from FUZZ_FROM_S until all is counted."""
            try:
                while not stop.is_set():
                    t = peer.next_tick(0.5)
                    if t is None:
                        continue
                    if t >= FUZZ_FROM_S - 1e-9 and "done_s" not in seen:
                        if "first_s" not in seen:
                            assert _intake_drops_answered(session, keys, COMPANION_PEER), "the companion's queryable"
                            seen["before"] = _intake_drops(session, keys, COMPANION_PEER)
                            seen["first_s"], seen["wall0"] = t, time.monotonic()
                        _until(judged, f"the payloads sent before tick {t:.2f} s to be judged")
                        if fuzz.total() < N_PAYLOADS:
                            publish_chunk()
                            seen["last_s"] = t
                        elif (dropped := _intake_drops(session, keys, COMPANION_PEER)) == fuzz.expected():
                            seen["done_s"], seen["dropped"] = t, dropped
                            seen["wall_s"] = time.monotonic() - seen["wall0"]
                    peer.ack(t)
            except BaseException as exc:  # noqa: BLE001 - reported by the test; the flight goes on
                errors.append(exc)
                peer.close()  # the simulator stops waiting for this peer at once

        flyer = threading.Thread(target=fly, daemon=True)
        flyer.start()
        comp = subprocess.Popen(stack.companion_argv(mission, log_path), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=REPO)
        out, err = comp.communicate(timeout=600)
        stop.set()
        flyer.join(10)
        if errors:
            raise errors[0]
        # the other intakes counted them too: the simulator the arm states, the emulator the clock
        expected = fuzz.expected()
        sim_dropped = _intake_drops(session, keys, "vehicle-sim")
        emu_dropped = _intake_drops(session, keys, "arms-emulator")
        peer.close()
    finally:
        stop.set()
        if comp is not None and comp.poll() is None:
            comp.kill()
            comp.wait(10)
        if session is not None:
            session.close()
        stack.close()

    # the companion lived, flew the mission and succeeded
    assert comp.returncode == 0, out[-3000:] + err[-3000:]
    assert "Traceback" not in err
    assert fuzz.total() == N_PAYLOADS
    assert seen["before"] == {}  # nothing dropped before the fuzz
    assert seen["dropped"] == expected  # every hostile payload dropped and counted, per class
    assert sim_dropped == {"arm_state": expected["arm_state"]}
    assert emu_dropped == {"clock": expected["clock"]}
    log = read_log(log_path)
    summary = log.topic("/summary").messages[-1]
    assert summary["success"] is True and summary["reason"] == "mission completed", summary
    ev = log.topic("/events")
    at = {m["code"]: t for t, m in zip(ev.times_s, ev.messages, strict=True)}
    # fuzzed in flight, in the execute phase, and every payload judged before it ended
    assert at["phase.execute"] <= seen["first_s"] < seen["last_s"] < seen["done_s"] < at["phase.hold"], (seen, at)
    # the flight log's last word on it (companion/events.py mission.intake_drops)
    last = [m["message"] for m in ev.messages if m["code"] == "mission.intake_drops"]
    assert last == [f"intake drops: {N_PAYLOADS} {json.dumps(expected, separators=(',', ':'))}"], last
    # no NaN left it
    for topic in ("/setpoint/vehicle", "/setpoint/joints"):
        values = [x for m in log.topic(topic).messages for x in _numbers(m)]
        assert values and all(math.isfinite(x) for x in values), topic
    _report(f"companion (the process, in flight: sim time {seen['first_s']:.2f}-{seen['done_s']:.2f} s)",
            fuzz, seen["dropped"], seen["wall_s"])
