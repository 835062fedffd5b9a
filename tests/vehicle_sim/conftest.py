"""Fixtures for the simulator's process-level tests: `vehicle-sim` as its own process on free
ports with a unique Zenoh namespace, and a small pymavlink client over real UDP."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from tests.support.ports import free_tcp_port, free_udp_port  # noqa: E402
from tests.support.processes import stop_process  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def _sim_command() -> list[str]:
    exe = Path(sys.executable).parent / "vehicle-sim"
    return [str(exe)] if exe.exists() else [sys.executable, "-c", "from vehicle_sim.cli import main; main()"]


@dataclass
class SimProcess:
    """A running `vehicle-sim` and the ports it uses."""

    proc: subprocess.Popen
    api_local_port: int  # where the simulator's API link receives
    api_remote_port: int  # where the simulator sends API telemetry (the client listens here)
    gcs_local_port: int
    gcs_remote_port: int
    namespace: str
    zenoh_endpoint: str
    log_path: Path
    args: list[str] = field(default_factory=list)

    def log(self) -> str:
        try:
            return self.log_path.read_text()
        except OSError:
            return ""

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        """:func:`~tests.support.processes.stop_process` on it; its exit code."""
        rc = stop_process(self.proc, sig, timeout_s)
        assert rc is not None
        return rc


class SimLauncher:
    """Starts `vehicle-sim` processes on free ports (extra CLI args allowed) and kills them."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.started: list[SimProcess] = []

    def __call__(self, *extra: str, speed: float = 1.0, zenoh_listen: bool = True) -> SimProcess:
        api_local, api_remote = free_udp_port(), free_udp_port()
        gcs_local, gcs_remote = free_udp_port(), free_udp_port()
        namespace = f"t{uuid.uuid4().hex[:10]}"
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        args = [
            *_sim_command(),
            "--speed", str(speed),
            "--namespace", namespace,
            *(["--zenoh-listen", endpoint] if zenoh_listen else []),
            "--api-local-port", str(api_local),
            "--api-remote-port", str(api_remote),
            "--gcs-local-port", str(gcs_local),
            "--gcs-remote-port", str(gcs_remote),
            *extra,
        ]
        log_path = self.log_dir / f"vehicle-sim-{uuid.uuid4().hex[:6]}.log"
        with open(log_path, "w") as log:
            proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
        sim = SimProcess(proc, api_local, api_remote, gcs_local, gcs_remote, namespace, endpoint,
                         log_path, args)
        self.started.append(sim)
        return sim

    def close(self) -> None:
        for sim in self.started:
            sim.stop(signal.SIGTERM, timeout_s=5)  # stop() kills it if SIGTERM is not enough


@pytest.fixture
def start_sim(tmp_path: Path) -> Iterator[SimLauncher]:
    """Factory: start `vehicle-sim` as its own process; every process is killed at teardown."""
    launcher = SimLauncher(tmp_path)
    yield launcher
    launcher.close()


@pytest.fixture(scope="module")
def module_sim_launcher(tmp_path_factory) -> Iterator[SimLauncher]:
    """Like :func:`start_sim`, shared by the tests of one module."""
    launcher = SimLauncher(tmp_path_factory.mktemp("vehicle-sim"))
    yield launcher
    launcher.close()


class MavClient:
    """A GCS-like pymavlink client over real UDP: listens where the simulator sends (udpin, as
    MAVSDK does) and replies to the address it hears from."""

    def __init__(self, listen_port: int, system_id: int = 245, component_id: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)  # telemetry backlog
        self.sock.bind(("127.0.0.1", listen_port))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.received: list[mavlink.MAVLink_message] = []
        self._pending: deque[mavlink.MAVLink_message] = deque()  # read, not yet consumed
        self._chunks: dict[int, list[str]] = {}
        #: (command, attempts, latency of the acknowledged attempt [s]) of every command()
        self.ack_log: list[tuple[int, int, float]] = []

    def close(self) -> None:
        self.sock.close()

    def _read(self) -> list[mavlink.MAVLink_message]:
        try:
            data, addr = self.sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            return []
        except ConnectionRefusedError:
            return []
        self.peer = addr
        out = []
        for m in self.rx.parse_buffer(data) or []:
            if isinstance(m, mavlink.MAVLink_bad_data):
                continue
            if m.get_type() == "STATUSTEXT" and m.id != 0:  # reassemble MAVLink 2 chunks
                parts = self._chunks.setdefault(m.id, [])
                parts.append(m.text)
                if len(m.text) == 50:
                    continue
                m.text = "".join(self._chunks.pop(m.id))
            out.append(m)
        self.received.extend(out)
        self._pending.extend(out)
        return out

    def wait_peer(self, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.peer is None:
            if time.monotonic() > deadline:
                raise AssertionError("no datagram from the simulator")
            self._read()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.send_raw(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        self.wait_peer()
        self.sock.sendto(data, self.peer)

    def drain(self) -> None:
        """Forget everything received so far (reads what is queued in the socket, no waiting)."""
        self.sock.settimeout(0.0)
        try:
            for _ in range(100000):
                try:
                    self.sock.recvfrom(65535)
                except (BlockingIOError, ConnectionRefusedError):
                    break
        finally:
            self.sock.settimeout(0.05)
        self.received.clear()
        self._pending.clear()

    def recv(self, msg_type: str, timeout_s: float = 5.0,
             cond: Callable[[mavlink.MAVLink_message], bool] | None = None) -> mavlink.MAVLink_message:
        """The next message of ``msg_type`` (satisfying ``cond``) received from now on."""
        deadline = time.monotonic() + timeout_s
        while True:
            while self._pending:
                m = self._pending.popleft()
                if m.get_type() == msg_type and (cond is None or cond(m)):
                    return m
            if time.monotonic() >= deadline:
                raise AssertionError(f"no {msg_type} within {timeout_s} s")
            self._read()

    def collect(self, duration_s: float) -> list[mavlink.MAVLink_message]:
        self._pending.clear()
        out = []
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            out.extend(self._read())
        self._pending.clear()
        return out

    def collect_sim(self, sim_duration_s: float, timeout_s: float = 60.0
                    ) -> list[mavlink.MAVLink_message]:
        """Everything received while the simulator's clock (ATTITUDE stamps) advances by
        ``sim_duration_s`` (robust to a simulator slowed down by a loaded machine)."""
        self._pending.clear()
        out: list[mavlink.MAVLink_message] = []
        t0 = None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self._read():
                out.append(m)
                if m.get_type() == "ATTITUDE":
                    t = m.time_boot_ms / 1000.0
                    t0 = t if t0 is None else t0
                    if t - t0 >= sim_duration_s:
                        self._pending.clear()
                        return out
        raise AssertionError(f"the sim clock did not advance {sim_duration_s} s in {timeout_s} s")

    def sim_time_s(self, timeout_s: float = 5.0) -> float:
        """The simulator's clock [s], from the next SYSTEM_TIME-like stamp (ATTITUDE)."""
        return self.recv("ATTITUDE", timeout_s).time_boot_ms / 1000.0

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET (REAL32), confirmed by the PARAM_VALUE the simulator echoes (PX4's protocol)."""
        for _ in range(3):
            self.send(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value,
                                                        mavlink.MAV_PARAM_TYPE_REAL32))
            try:
                echo = self.recv("PARAM_VALUE", 1.0, lambda m: m.param_id == name)
            except AssertionError:
                continue
            assert abs(echo.param_value - value) <= 1e-6 * max(1.0, abs(value)), (name, echo.param_value)
            return
        raise AssertionError(f"no PARAM_VALUE echo for {name}")

    def heartbeat(self, timeout_s: float = 5.0,
                  cond: Callable[[mavlink.MAVLink_message], bool] | None = None
                  ) -> mavlink.MAVLink_message:
        return self.recv("HEARTBEAT", timeout_s,
                         lambda m: m.get_srcSystem() == 1 and (cond is None or cond(m)))

    def command(self, command: int, *params: float, target_system: int = 1,
                target_component: int = 1, retries: int = 3, ack_timeout_s: float = 0.5,
                texts: list[str] | None = None) -> mavlink.MAVLink_message:
        """COMMAND_LONG and its COMMAND_ACK, retried like MAVSDK (0.5 s timeout, 3 retries).

        STATUSTEXTs seen meanwhile are appended to ``texts``; the attempts and the latency of
        the acknowledged attempt are kept in ``last_attempts`` / ``last_ack_latency_s``.
        """
        p = list(params) + [0.0] * (7 - len(params))
        self._pending = deque(m for m in self._pending if m.get_type() != "COMMAND_ACK")
        for attempt in range(retries + 1):
            sent = time.monotonic()
            self.send(mavlink.MAVLink_command_long_message(
                target_system, target_component, command, attempt, *p))
            while time.monotonic() - sent < ack_timeout_s:
                for m in self._read():
                    if m.get_type() == "STATUSTEXT" and texts is not None:
                        texts.append(m.text)
                    if m.get_type() == "COMMAND_ACK" and m.command == command:
                        self._pending.remove(m)
                        self.last_attempts = attempt + 1
                        self.last_ack_latency_s = time.monotonic() - sent
                        self.ack_log.append((command, attempt + 1, self.last_ack_latency_s))
                        return m
        raise AssertionError(f"no COMMAND_ACK for command {command} after {retries + 1} attempts")

    def arm(self, timeout_s: float = 20.0) -> None:
        """Arm, retrying while TEMPORARILY_REJECTED (the estimator settling after start-up)."""
        deadline = time.monotonic() + timeout_s
        while True:
            ack = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                return
            assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED, ack
            assert time.monotonic() < deadline, "arming still refused"
            time.sleep(0.2)

    def wait_position(self, target: tuple[float, float, float], tol_m: float = 0.3,
                      timeout_s: float = 30.0, settled_m_s: float | None = None) -> float:
        """Wait for LOCAL_POSITION_NED within tol_m of target (and slower than settled_m_s);
        returns the error [m]."""
        deadline = time.monotonic() + timeout_s
        m = None
        while time.monotonic() < deadline:
            m = self.recv("LOCAL_POSITION_NED", 3.0)
            err = math.dist((m.x, m.y, m.z), target)
            if err < tol_m and (settled_m_s is None or math.hypot(m.vx, m.vy, m.vz) < settled_m_s):
                return err
        raise AssertionError(f"position {target} not reached (last {m})")

    def expect_no_ack(self, command: int, *params: float, target_system: int = 1,
                      target_component: int = 1, wait_s: float = 1.0) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(
            target_system, target_component, command, 0, *p))
        for m in self.collect(wait_s):
            assert not (m.get_type() == "COMMAND_ACK" and m.command == command), m


@pytest.fixture
def mav_client_factory() -> Iterator[Callable[[int], MavClient]]:
    clients: list[MavClient] = []

    def make(port: int) -> MavClient:
        c = MavClient(port)
        clients.append(c)
        return c

    yield make
    for c in clients:
        c.close()


@pytest.fixture(scope="session")
def mav_client_class() -> type[MavClient]:
    """The :class:`MavClient` class (tests do not import conftest)."""
    return MavClient


class SetpointStreamer:
    """Streams SET_POSITION_TARGET_LOCAL_NED from its own thread (every 50 ms of wall time)."""

    def __init__(self, client: MavClient, down_m: float) -> None:
        self.client = client
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=191)
        self.lock = threading.Lock()
        self.args = (mavlink.MAV_FRAME_LOCAL_NED, 0x9F8, 0.0, 0.0, down_m, 0.0, 0.0, 0.0, 0.0)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def set(self, frame: int, mask: int, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0,
            yaw=0.0) -> None:
        with self.lock:
            self.args = (frame, mask, x, y, z, vx, vy, vz, yaw)

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            with self.lock:
                frame, mask, x, y, z, vx, vy, vz, yaw = self.args
            msg = mavlink.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, frame, mask, x, y, z, vx, vy, vz, 0.0, 0.0, 0.0, yaw, 0.0)
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            self.client.sock.sendto(buf, self.client.peer)

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)


@pytest.fixture(scope="session")
def setpoint_streamer_class() -> type[SetpointStreamer]:
    return SetpointStreamer


@pytest.fixture(scope="session")
def free_port() -> Callable[[], int]:
    """A function returning a free UDP port on 127.0.0.1."""
    return free_udp_port
