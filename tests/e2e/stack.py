"""The three real processes of the stack, started by tests on free loopback ports, and a lossy
UDP relay the tests control (real sockets; nothing is mocked).

Every multi-process test flies in deterministic lockstep (``Stack(lockstep=True)``, the default;
``companion sim`` without ``--no-lockstep``), as fast as the machine allows (``--speed max``), except a
small free-running smoke set. In lockstep a loaded machine slows the simulation down and changes
nothing else: a failure is a bug, never a reason to fly again."""

from __future__ import annotations

import random
import select
import socket
import subprocess
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from aerial_interfaces.bus import Keys, PayloadError, decode_json_object
from aerial_interfaces.lockstep import TurnAck, decode_clock_tick, encode_turn_ack, liveliness_key
from tests.support.ports import free_port
from tests.support.processes import BIN, start_logged, stop_session


@dataclass
class Stack:
    """arms-emulator + vehicle-sim on free ports; `companion run` connects with ``mavlink_url``.

    ``lockstep`` (the default): vehicle-sim runs the turn-based lockstep of :mod:`aerial_interfaces.lockstep`
    (``--lockstep --lockstep-peers companion,arms-emulator``: it waits at t = 0 for both, then
    passes every 10 ms tick only once each live peer has acknowledged it) and arms-emulator takes
    its ticks (``--lockstep``); the companion joins by itself (its liveliness token). Sim time then
    waits for a slow or stopped peer, so a loaded machine makes no data stale. ``speed``: ``"max"``
    (the default in lockstep: as fast as the processes allow) or a real-time factor K (in lockstep
    an upper bound; free-running the pace, default 1: real time, as on a vehicle, with room for a
    loaded machine)."""

    tmp: Path
    speed: float | str | None = None
    sim_args: list[str] = field(default_factory=list)
    arms_args: list[str] = field(default_factory=list)
    lockstep: bool = True
    namespace: str = field(default_factory=lambda: f"e2e{uuid.uuid4().hex[:8]}")

    def __post_init__(self) -> None:
        if self.speed is None:
            self.speed = "max" if self.lockstep else 1.0
        if self.speed == "max" and not self.lockstep:
            raise ValueError("--speed max is for lockstep stacks (free-running, the pace is the wall clock's)")
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.api_local = free_port(socket.SOCK_DGRAM)
        self.api_remote = free_port(socket.SOCK_DGRAM)
        self.arms: subprocess.Popen[bytes] | None = None
        self.sim: subprocess.Popen[bytes] | None = None

    @property
    def mavlink_url(self) -> str:
        return f"udpin://127.0.0.1:{self.api_remote}"

    @property
    def speed_arg(self) -> str:
        """``--speed``'s value: ``max`` or K."""
        return str(self.speed) if isinstance(self.speed, str) else f"{self.speed:g}"

    @property
    def sim_lockstep_args(self) -> list[str]:
        return ["--lockstep", "--lockstep-peers", "companion,arms-emulator"] if self.lockstep else []

    def start_arms(self) -> None:
        self.arms = start_logged(
            [str(BIN / "arms-emulator"), "--zenoh-listen", self.endpoint, "--namespace", self.namespace,
             *(["--lockstep"] if self.lockstep else []), *self.arms_args],
            self.tmp / "arms-emulator.log",
        )

    def sim_argv(self, remote_port: int | None = None, *, gcs_ports: tuple[int, int] | None = None) -> list[str]:
        """vehicle-sim's command line: its API link sends to ``remote_port`` (default the
        companion's, ``mavlink_url``); its GCS link on ``gcs_ports`` (local, remote), or none."""
        gcs = ["--gcs-local-port", str(gcs_ports[0]), "--gcs-remote-port", str(gcs_ports[1])] if gcs_ports else ["--no-gcs-link"]
        return [str(BIN / "vehicle-sim"), "--speed", self.speed_arg, "--namespace", self.namespace,
                "--zenoh-connect", self.endpoint, "--api-local-port", str(self.api_local),
                "--api-remote-port", str(remote_port or self.api_remote), *gcs, *self.sim_lockstep_args, *self.sim_args]

    def start_sim(self, remote_port: int | None = None, *, gcs_ports: tuple[int, int] | None = None) -> None:
        self.sim = start_logged(self.sim_argv(remote_port, gcs_ports=gcs_ports), self.tmp / "vehicle-sim.log")

    def companion_argv(self, mission: Path, log: Path, url: str | None = None) -> list[str]:
        return [str(BIN / "companion"), "run", str(mission), "--mavlink", url or self.mavlink_url,
                "--zenoh-connect", self.endpoint, "--namespace", self.namespace, "--log", str(log), "--no-live"]

    def close(self) -> None:
        stop_session(self.sim)
        stop_session(self.arms)


class LossyRelay:
    """A UDP relay between the vehicle (which sends to ``vehicle_port``) and the companion
    (listening on ``companion_port``), dropping a fraction of the datagrams, or all of them
    during a blackout. Bounded: it stops by itself after ``max_s`` seconds."""

    def __init__(self, companion_port: int, *, seed: int = 0, max_s: float = 300.0) -> None:
        self.rng = random.Random(seed)
        self.loss = 0.0
        self.blackout = False
        self.companion = ("127.0.0.1", companion_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.vehicle_port = self.sock.getsockname()[1]  # the vehicle sends here
        self.vehicle_addr: tuple[str, int] | None = None
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # towards the companion
        self.out.bind(("127.0.0.1", 0))
        self.forwarded = 0
        self.dropped = 0
        self._stop = threading.Event()
        self._deadline = time.monotonic() + max_s
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    #: random loss (``loss``) spares the vehicle's HEARTBEATs (a blackout still drops them)
    spare_heartbeats: bool = False

    @staticmethod
    def carries_vehicle_heartbeat(data: bytes) -> bool:
        """Whether a datagram holds a MAVLink 2 HEARTBEAT of system 1, component 1."""
        i = 0
        while i + 12 <= len(data) and data[i] == 0xFD:
            n, incompat = data[i + 1], data[i + 2]
            if data[i + 5] == 1 and data[i + 6] == 1 and data[i + 7 : i + 10] == b"\x00\x00\x00":
                return True
            i += 12 + n + (13 if incompat & 1 else 0)
        return False

    def _drop(self, data: bytes = b"", *, from_vehicle: bool = False) -> bool:
        if not self.blackout and self.spare_heartbeats and from_vehicle and self.carries_vehicle_heartbeat(data):
            self.forwarded += 1
            return False
        if self.blackout or (self.loss > 0 and self.rng.random() < self.loss):
            self.dropped += 1
            return True
        self.forwarded += 1
        return False

    def _run(self) -> None:
        while not self._stop.is_set() and time.monotonic() < self._deadline:
            ready, _, _ = select.select([self.sock, self.out], [], [], 0.05)
            for s in ready:
                data, addr = s.recvfrom(65535)
                if s is self.sock:
                    self.vehicle_addr = addr
                    if not self._drop(data, from_vehicle=True):
                        self.out.sendto(data, self.companion)
                        self.on_vehicle_datagram_forwarded(data)
                else:
                    self.on_companion_datagram(data)
                    if self.vehicle_addr is not None and not self._drop():
                        self.sock.sendto(data, self.vehicle_addr)

    def on_vehicle_datagram_forwarded(self, data: bytes) -> None:
        """Called with every datagram of the vehicle's that reached the companion (a hook)."""

    def on_companion_datagram(self, data: bytes) -> None:
        """Called with every datagram the companion sends, before loss is applied (a hook for
        relays that inspect the companion's traffic)."""

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()
        self.out.close()


class LockstepPeer:
    """The test itself as a lockstep peer of ``vehicle-sim --lockstep``
    (:mod:`aerial_interfaces.lockstep`): it declares the liveliness token
    ``{ns}/lockstep/peer/{name}`` and acknowledges only the ticks the test lets pass
    (:meth:`next_tick`, then :meth:`ack`), so the whole lockstep stack stands at a tick for as long
    as the test works there (the simulator republishes it ``held``; the companion and the arm
    emulator wait in sim time, so nothing goes stale). Start the simulator with
    ``--lockstep-peers NAME`` as well (``Stack(sim_args=["--lockstep-peers", NAME])``: the option
    adds to the stack's own peers) so that it waits for this peer from sim time 0.

    The simulator leaves a peer behind that has not acknowledged for its
    ``--lockstep-peer-timeout-s`` (10 s of wall time by default): a test holds a tick for less.
    A clock sample that is not the simulator's lockstep sample (a test's hostile payload on
    ``{ns}/clock``) is ignored. ``session`` is the caller's (closed by it, after :meth:`close`)."""

    def __init__(self, session: Any, namespace: str, name: str = "test") -> None:
        self.keys = Keys(namespace)
        self.name = name
        self._cv = threading.Condition()
        self._ticks: list[float] = []
        self._taken: float | None = None
        self._acked: float | None = None
        # BLOCK: a dropped ack would hold the simulator until its peer timeout
        self._pub = session.declare_publisher(self.keys.clock_ack(name), express=True,
                                              congestion_control=zenoh.CongestionControl.BLOCK)
        self._sub = session.declare_subscriber(self.keys.clock, self._on_clock)
        self._token = session.liveliness().declare_token(liveliness_key(namespace, name))

    def _on_clock(self, sample: Any) -> None:
        try:
            tick = decode_clock_tick(decode_json_object(sample.payload.to_bytes(), self.keys.clock),
                                     self.keys.clock)
        except PayloadError:
            return  # not the simulator's sample
        if tick is None:
            return
        with self._cv:
            if tick.held and self._acked is not None and abs(tick.sim_time_s - self._acked) < 1e-9:
                self._put(self._acked)  # still held at the tick this peer acked: again
            self._ticks.append(tick.sim_time_s)
            self._cv.notify_all()

    def next_tick(self, timeout_s: float) -> float | None:
        """The sim time [s] of the next tick not taken yet (the one the simulator holds for this
        peer), waiting up to ``timeout_s`` of wall time for it; None if none came."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                while self._ticks:
                    t = self._ticks.pop(0)
                    if self._taken is None or t > self._taken + 1e-9:
                        self._taken = t
                        return t
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cv.wait(remaining)

    def ack(self, t: float) -> None:
        """This peer is done with tick ``t`` [s]: the simulator may pass it."""
        with self._cv:
            self._acked = t
        self._put(t)

    def _put(self, t: float) -> None:
        self._pub.put(encode_turn_ack(TurnAck(t)))

    def close(self) -> None:
        """Leave the lockstep (the token goes: the simulator stops waiting for this peer at once)."""
        for obj in (self._token, self._sub, self._pub):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001 - the session is closing
                pass
