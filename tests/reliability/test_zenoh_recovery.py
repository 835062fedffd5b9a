"""A Zenoh peer disappears and returns (issue 7, "Faults survived"): sessions recover without
restarting any process.

1. ``arms-emulator`` listens, the companion's :class:`ArmClient` connects; the emulator is killed
   with SIGKILL and restarted on the same endpoint: the client sees the arm go stale, then receives
   states again from the new emulator, in the same session.
2. ``vehicle-sim`` connects to the emulator; the emulator is killed and restarted while the
   simulator runs: the simulator's clock and motion capture keep flowing, and the new emulator
   is coupled to the simulator again (its joint states are stamped on the simulator's clock,
   ``status.clock == "sim"``, which it can only hear over Zenoh from the simulator).

The recovery times are printed (``-s`` shows them); the assertions are on behaviour, with
generous time limits for a loaded machine.
"""

from __future__ import annotations

import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from aerial_interfaces.arm_protocol import decode_state
from aerial_interfaces.bus import Keys, decode_json_object, open_session
from companion.arm_client import ArmClient
from tests.reliability import unique_namespace
from tests.support.ports import free_port
from tests.support.processes import Proc


def _wait(predicate: Callable[[], bool], timeout_s: float, what: str, period_s: float = 0.005) -> float:
    """Poll until ``predicate()``; returns the monotonic time it became true."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(period_s)
    return time.monotonic()


@pytest.fixture
def procs() -> Iterator[list[Proc]]:
    started: list[Proc] = []
    yield started
    for p in started:
        p.stop(signal.SIGKILL)


def _emulator(procs: list[Proc], endpoint: str, ns: str) -> Proc:
    p = Proc("arms-emulator", "--zenoh-listen", endpoint, "--namespace", ns)
    procs.append(p)
    return p


def test_arm_client_recovers_when_the_emulator_is_killed_and_restarted(procs: list[Proc]) -> None:
    ns = unique_namespace()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    emu = _emulator(procs, endpoint, ns)
    session = open_session(connect=[endpoint])
    client = ArmClient(session, ns)
    key = Keys(ns).arm_state("left")
    raw_rx: list[tuple[float, int, float]] = []  # (rx time, seq, stamp) of every left-arm sample
    raw = session.declare_subscriber(key, lambda smp: raw_rx.append(
        (time.monotonic(), *(lambda st: (st.seq, st.stamp_s))(decode_state(smp.payload.to_bytes(), key)))))
    try:
        _wait(lambda: all(client.latest_state(s) is not None and client.latest_state(s).seq >= 80
                          for s in ("left", "right")), 30, "80 states of each arm")
        assert client.health("left").ok and client.health("right").ok
        seq_at_kill = client.latest_state("left").seq

        t_kill = time.monotonic()
        emu.stop(signal.SIGKILL)
        t_stale = _wait(lambda: client.health("left").stale and client.health("right").stale, 10,
                        "the client to declare both arms stale")
        time.sleep(0.5)  # the peer is really gone for a while
        assert client.health("left").stale

        t_restart = time.monotonic()
        emu2 = _emulator(procs, endpoint, ns)
        # Both run on the host's monotonic clock (no simulator here): a stamp after the kill
        # can only come from the new emulator.
        t_back = _wait(lambda: not client.health("left").stale and not client.health("right").stale
                       and client.latest_state("left").stamp_s > t_kill
                       and client.latest_state("right").stamp_s > t_kill, 30,
                       "states from the restarted emulator")
        st = client.latest_state("left")
        assert st.status.clock == "wall" and st.stamp_s > t_kill
        # The restarted emulator counts seq from 0 again: ArmClient takes its states at once (a
        # newer stamp), it does not wait until they pass the old emulator's seq.
        t_session, first_new_seq, _ = next(r for r in raw_rx if r[2] > t_kill)
        if first_new_seq + 30 < seq_at_kill:  # the old emulator's last seq is still ahead
            assert st.seq < seq_at_kill, (st.seq, first_new_seq, seq_at_kill)
        # And they keep coming: 0.5 s later the arm is still fresh, with newer states.
        time.sleep(0.5)
        assert not client.health("left").stale and client.latest_state("left").seq > st.seq
        assert emu2.proc.poll() is None
        assert t_session <= t_back
        print(f"\n[zenoh recovery] session: first sample {1000 * (t_session - emu2.ready_s):.0f} ms after the "
              f"new emulator was ready")
        print(f"[zenoh recovery] ArmClient: stale {1000 * (t_stale - t_kill):.0f} ms after SIGKILL; "
              f"states again {1000 * (t_back - emu2.ready_s):.0f} ms after the new emulator was ready "
              f"({t_back - t_restart:.2f} s after its launch, {t_back - t_kill:.2f} s after the kill)")
    finally:
        raw.undeclare()
        client.close()
        session.close()


class _Recorder:
    """Every sample on some keys, with the local receive time."""

    def __init__(self, session, keys: list[str]) -> None:
        self.lock = threading.Lock()
        self.samples: dict[str, list[tuple[float, bytes]]] = {k: [] for k in keys}
        self._subs = [session.declare_subscriber(k, self._cb(k)) for k in keys]

    def _cb(self, key: str):
        def on(sample) -> None:
            with self.lock:
                self.samples[key].append((time.monotonic(), sample.payload.to_bytes()))
        return on

    def count_since(self, key: str, t: float) -> int:
        with self.lock:
            return sum(1 for rx, _ in self.samples[key] if rx >= t)

    def last(self, key: str) -> bytes | None:
        with self.lock:
            return self.samples[key][-1][1] if self.samples[key] else None

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def test_simulator_keeps_running_and_recouples_when_the_emulator_restarts(procs: list[Proc]) -> None:
    ns = unique_namespace()
    keys = Keys(ns)
    emu_ep = f"tcp/127.0.0.1:{free_port()}"
    sim_ep = f"tcp/127.0.0.1:{free_port()}"
    _emulator(procs, emu_ep, ns)
    sim = Proc(
        "vehicle-sim", "--namespace", ns, "--zenoh-connect", emu_ep, "--zenoh-listen", sim_ep,
        "--no-gcs-link", "--api-local-port", "0", "--api-remote-port", str(free_port(socket.SOCK_DGRAM)),
    )
    procs.append(sim)
    # Two observers: one on the simulator's endpoint, one on the emulator's.
    sim_obs = open_session(connect=[sim_ep])
    emu_obs = open_session(connect=[emu_ep])
    at_sim = _Recorder(sim_obs, [keys.clock, keys.mocap_pose])
    at_emu = _Recorder(emu_obs, [keys.arm_state("left")])

    def emulator_on_sim_clock_since(t: float) -> bool:
        raw = at_emu.last(keys.arm_state("left"))
        return at_emu.count_since(keys.arm_state("left"), t) > 0 and raw is not None and \
            decode_state(raw, keys.arm_state("left")).status.clock == "sim"

    try:
        t0 = time.monotonic()
        _wait(lambda: emulator_on_sim_clock_since(t0), 40, "the emulator's states on the sim clock")
        _wait(lambda: at_sim.count_since(keys.mocap_pose, t0) > 0 and at_sim.count_since(keys.clock, t0) > 0,
              20, "the simulator's clock and mocap at the observer")

        t_kill = time.monotonic()
        procs[0].stop(signal.SIGKILL)
        time.sleep(1.0)
        # The simulator lives on without its arm bus peer: clock and mocap still published.
        assert sim.proc.poll() is None
        assert at_sim.count_since(keys.clock, t_kill + 0.5) > 0
        assert at_sim.count_since(keys.mocap_pose, t_kill + 0.5) > 0

        emu2 = _emulator(procs, emu_ep, ns)
        t_back = _wait(lambda: emulator_on_sim_clock_since(emu2.ready_s), 40,
                       "the restarted emulator to run on the simulator's clock")
        clock = decode_json_object(at_sim.last(keys.clock), keys.clock)
        st = decode_state(at_emu.last(keys.arm_state("left")), keys.arm_state("left"))
        # On the sim clock: its stamp is sim time (seconds since the sim started), not boot time.
        assert abs(st.stamp_s - clock["sim_time_s"]) < 2.0, (st.stamp_s, clock)
        assert sim.proc.poll() is None and emu2.proc.poll() is None
        print(f"\n[zenoh recovery] vehicle-sim <-> arms-emulator: coupled again "
              f"{1000 * (t_back - emu2.ready_s):.0f} ms after the new emulator was ready "
              f"({t_back - t_kill:.2f} s after the kill); sim clock and mocap never stopped")
    finally:
        at_sim.close()
        at_emu.close()
        sim_obs.close()
        emu_obs.close()
