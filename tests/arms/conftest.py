"""Fixtures: ``arms-emulator`` as a real process on a free port, and a Zenoh session to reach it."""

from __future__ import annotations

import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator

import pytest

from aerial_interfaces.arm_protocol import ArmState, decode_state
from aerial_interfaces.bus import open_session
from tests.support.ports import free_port
from tests.support.processes import ReadyProcess


def unique_namespace(prefix: str = "t") -> str:
    return f"{prefix}{uuid.uuid4().hex[:10]}"


class Emulator(ReadyProcess):
    """One ``arms-emulator`` process (started with ``python -m arms.cli``), waited for until it
    prints its ``ready`` line (30 s at most)."""

    def __init__(
        self, *extra: str, namespace: str | None = None, connect: str | None = None, listen: bool = True
    ) -> None:
        self.namespace = namespace or unique_namespace()
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        args = [sys.executable, "-m", "arms.cli", "--namespace", self.namespace]
        if listen:
            args += ["--zenoh-listen", self.endpoint]
        if connect:
            args += ["--zenoh-connect", connect]
        super().__init__([*args, *extra], ready="ready", timeout_s=30.0)


class StateRecorder:
    """Every state of one arm, decoded, with the receive time (host monotonic clock)."""

    def __init__(self, session, key: str) -> None:
        self.key = key
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)
        self.states: list[ArmState] = []
        self.rx_times: list[float] = []
        self.malformed = 0
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        try:
            st = decode_state(sample.payload.to_bytes(), self.key)
        except ValueError:
            with self._lock:
                self.malformed += 1
            return
        with self._cv:
            self.states.append(st)
            self.rx_times.append(time.monotonic())
            self._cv.notify_all()

    def snapshot(self) -> list[ArmState]:
        with self._lock:
            return list(self.states)

    def clear(self) -> None:
        with self._lock:
            self.states.clear()
            self.rx_times.clear()

    def wait_for(self, predicate: Callable[[ArmState], bool], timeout: float = 10.0) -> ArmState:
        """The first state (from now on or already received after ``clear``) matching ``predicate``."""
        deadline = time.monotonic() + timeout
        idx = 0
        with self._cv:
            while True:
                while idx < len(self.states):
                    if predicate(self.states[idx]):
                        return self.states[idx]
                    idx += 1
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    last = self.states[-1] if self.states else None
                    raise AssertionError(f"{self.key}: no state matched within {timeout} s; last: {last}")
                self._cv.wait(remaining)

    def close(self) -> None:
        self._sub.undeclare()


class Streamer:
    """Sends ``reference(t)`` (t: seconds since start) through an ArmClient at ``rate_hz`` in a thread."""

    def __init__(self, client, side: str, reference, rate_hz: float = 100.0) -> None:
        self.client, self.side, self.reference, self.period = client, side, reference, 1.0 / rate_hz
        self._stop = threading.Event()
        self.sent = []
        self.t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_t = self.t0
        while not self._stop.is_set():
            t = time.monotonic() - self.t0
            out = self.reference(t)
            pos, vel = out if isinstance(out, tuple) else (out, None)
            self.sent.append(self.client.send(self.side, pos, vel))
            next_t += self.period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)


@pytest.fixture
def make_emulator() -> Iterator[Callable[..., Emulator]]:
    started: list[Emulator] = []

    def make(*extra: str, **kw) -> Emulator:
        emu = Emulator(*extra, **kw)
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.stop(signal.SIGKILL)


@pytest.fixture(scope="module")
def emulator() -> Iterator[Emulator]:
    """One emulator shared by a module's tests (each test waits for its watchdog hold first)."""
    emu = Emulator()
    yield emu
    rc = emu.stop()
    assert rc == 0, f"arms-emulator exited with {rc} on SIGTERM: {emu.proc.stderr.read()}"


@pytest.fixture(scope="module")
def session(emulator: Emulator):
    s = open_session(connect=[emulator.endpoint])
    yield s
    s.close()
