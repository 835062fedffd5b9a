"""CPU cost of the paced simulator process per simulated second, with clients attached.
Prints ONE JSON object (medians of --runs runs per speed).

It starts the real ``vehicle-sim`` command (``--speed K``, Zenoh listening on a free loopback
port, MAVLink on free ports) and plays its clients from this process, in sim time, as the
companion and the arm emulator do in ``companion sim``:

* the API and GCS client sockets drain every telemetry datagram (PX4 onboard / normal rates);
* on every ``{ns}/clock`` sample (100 Hz of sim time) it sends SET_POSITION_TARGET_LOCAL_NED
  (position hold 2.5 m above home, LOCAL_NED), publishes the joint states of both arms on
  ``{ns}/arms/{side}/state`` (2 x 100 Hz, the arm emulator's JSON), ODOMETRY (vision, the latest
  mocap pose) at 30 Hz and a HEARTBEAT at 1 Hz;
* it arms, takes off and switches to OFFBOARD over MAVLink, so the vehicle flies.

The simulator's CPU time (utime + stime of every thread, /proc/PID/stat) is read at the clock
sample that crosses --warmup-s of sim time and again --sim-s later; the figure is
``cpu_ms_per_sim_s`` = CPU ms / sim s over that window.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from procstat import cpu_s  # noqa: E402  (benchmarks/procstat.py; its folder is on sys.path)
from pymavlink.dialects.v20 import common as M  # noqa: E402

from aerial_interfaces.arm_protocol import COUNTER_NAMES, ArmState, ArmStatus  # noqa: E402
from aerial_interfaces.bus import Keys, open_session  # noqa: E402
from companion.control.procs import free_port  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
POS_MASK = 0x9F8  # position + yaw (MAVSDK / MAVROS)
OFFBOARD = 0x60000
LOITER = 0x3040000



def _sim_command() -> list[str]:
    exe = Path(sys.executable).parent / "vehicle-sim"
    if exe.exists():
        return [str(exe)]
    return [sys.executable, "-c", "from vehicle_sim.cli import main; main()"]


class _Clients:
    """The fake companion + arm emulator (see the module docstring)."""

    def __init__(self, api_port: int, gcs_port: int) -> None:
        self.socks = []
        for port in (api_port, gcs_port):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            s.bind(("127.0.0.1", port))
            s.setblocking(False)
            self.socks.append(s)
        self.api = self.socks[0]
        self.peer: tuple[str, int] | None = None
        self.mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
        self.lock = threading.Lock()
        self.custom_mode = 0
        self.armed = False
        self.received = 0
        self.mocap: tuple[float, list[float], list[float]] | None = None
        self.home_z: float | None = None

    def send(self, msg) -> None:
        if self.peer is None:
            return
        with self.lock:
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
        try:
            self.api.sendto(buf, self.peer)
        except OSError:
            pass

    def drain(self, timeout_s: float) -> None:
        ready, _, _ = select.select(self.socks, [], [], timeout_s)
        for s in ready:
            while True:
                try:
                    data, addr = s.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                self.received += 1
                if s is self.api:
                    self.peer = addr
                    # MAVLink 2 HEARTBEAT (one frame per datagram): msgid 0 at bytes 7..9,
                    # custom_mode uint32 at payload offset 0, base_mode at offset 6.
                    if len(data) >= 19 and data[0] == 0xFD and data[7:10] == b"\x00\x00\x00":
                        self.custom_mode = int.from_bytes(data[10:14], "little")
                        self.armed = bool(data[16] & M.MAV_MODE_FLAG_SAFETY_ARMED)


def _arm_state(side: str, seq: int, stamp_s: float) -> bytes:
    s = math.sin(2.0 * math.pi * stamp_s / 4.0)
    q = (0.3 * s, math.pi / 2 - 0.6 - 0.2 * s, 0.3 * s, 0.3 * s)
    status = ArmStatus("track", False, (False,) * 4, (False,) * 4,
                       dict.fromkeys(COUNTER_NAMES, 0), "sim", seq, 0.01, None)
    return ArmState(seq, stamp_s, q, (0.0,) * 4, (0.1,) * 4, q, status, side).encode()


def run_once(speed: float, warmup_s: float, sim_s: float, log_dir: Path,
             sim_pythonpath: str | None = None, sim_args: tuple[str, ...] = ()) -> dict:
    api_local, api_remote = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    gcs_local, gcs_remote = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    namespace = f"cpu{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    clients = _Clients(api_remote, gcs_remote)
    args = [*_sim_command(), "--speed", str(speed), "--namespace", namespace,
            "--zenoh-listen", endpoint, "--api-local-port", str(api_local),
            "--api-remote-port", str(api_remote), "--gcs-local-port", str(gcs_local),
            "--gcs-remote-port", str(gcs_remote), *sim_args]
    log_path = log_dir / f"sim_cpu-{namespace}.log"
    env = dict(os.environ)
    if sim_pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (sim_pythonpath, env.get("PYTHONPATH")) if p)
    with open(log_path, "w") as log:
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, cwd=REPO, env=env)
    keys = Keys(namespace)
    session = open_session(connect=(endpoint,))
    pubs = {side: session.declare_publisher(keys.arm_state(side)) for side in ("left", "right")}
    window: dict[str, float] = {}
    done = threading.Event()
    state = {"seq": 0, "odom_k": -1, "hb_k": -1, "t": 0.0}

    def on_mocap(sample) -> None:
        obj = json.loads(sample.payload.to_bytes())
        clients.mocap = (obj["stamp"], obj["position_ned"], obj["quaternion_wxyz"])
        if clients.home_z is None:
            clients.home_z = obj["position_ned"][2]

    def on_clock(sample) -> None:
        if done.is_set():
            return
        t = json.loads(sample.payload.to_bytes())["sim_time_s"]
        state["t"] = t
        if "t0" not in window and t >= warmup_s:
            window["cpu0"], window["t0"], window["wall0"] = cpu_s(proc.pid), t, time.monotonic()
        elif "t0" in window and "t1" not in window and t >= window["t0"] + sim_s:
            window["cpu1"], window["t1"], window["wall1"] = cpu_s(proc.pid), t, time.monotonic()
            done.set()
            return
        state["seq"] += 1
        try:
            for side, pub in pubs.items():
                pub.put(_arm_state(side, state["seq"], t))
        except Exception:  # the session closes while the last callbacks run
            return
        boot_ms = int(t * 1000)
        if clients.home_z is not None:
            clients.send(M.MAVLink_set_position_target_local_ned_message(
                boot_ms, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_MASK, 0.0, 0.0,
                clients.home_z - 2.5, 0, 0, 0, 0, 0, 0, 0.0, 0.0))
        odom_k = int(t * 30.0)
        if odom_k != state["odom_k"] and clients.mocap is not None:
            state["odom_k"] = odom_k
            stamp, p, q = clients.mocap
            clients.send(M.MAVLink_odometry_message(
                int(stamp * 1e6), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, *p, q,
                math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                [math.nan] * 21, [math.nan] * 21, 0, M.MAV_ESTIMATOR_TYPE_VISION, 100))
        hb_k = int(t)
        if hb_k != state["hb_k"]:
            state["hb_k"] = hb_k
            clients.send(M.MAVLink_heartbeat_message(
                M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    subs = [session.declare_subscriber(keys.clock, on_clock),
            session.declare_subscriber(keys.mocap_pose, on_mocap)]
    wall0 = time.monotonic()
    last_cmd_t = -1.0
    try:
        while not done.is_set():
            if proc.poll() is not None:
                raise RuntimeError(f"vehicle-sim exited ({proc.returncode}), see {log_path}")
            if time.monotonic() - wall0 > 60.0 + 2.0 * (warmup_s + sim_s) / speed:
                raise RuntimeError(f"timeout waiting for the sim clock, see {log_path}")
            clients.drain(0.02)
            t = state["t"]
            if t - last_cmd_t < 0.5 or clients.peer is None or t < 1.5:
                continue
            if not clients.armed:
                clients.send(M.MAVLink_command_long_message(
                    1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
                clients.send(M.MAVLink_command_long_message(
                    1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, *[math.nan] * 7))
                last_cmd_t = t
            elif clients.custom_mode == LOITER:
                clients.send(M.MAVLink_command_long_message(
                    1, 1, M.MAV_CMD_DO_SET_MODE, 0,
                    M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0))
                last_cmd_t = t
        final_mode = clients.custom_mode
    finally:
        done.set()
        for sub in subs:
            sub.undeclare()
        session.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        for s in clients.socks:
            s.close()
    cpu = window["cpu1"] - window["cpu0"]
    sim = window["t1"] - window["t0"]
    return {
        "cpu_ms_per_sim_s": round(1e3 * cpu / sim, 1),
        "cpu_s": round(cpu, 2),
        "sim_s": round(sim, 3),
        "achieved_speed": round(sim / (window["wall1"] - window["wall0"]), 2),
        "offboard": final_mode == OFFBOARD,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", type=float, nargs="+", default=[4.0, 10.0])
    ap.add_argument("--sim-s", type=float, default=40.0, help="measured sim seconds per run")
    ap.add_argument("--warmup-s", type=float, default=5.0, help="sim seconds before measuring")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--log-dir", default="/tmp", help="where the simulator logs go")
    ap.add_argument("--sim-pythonpath", default=None,
                    help="put this directory first on the simulator's PYTHONPATH (e.g. an export "
                         "of another commit's vehicle_sim/, for A/B comparisons)")
    ap.add_argument("--sim-arg", action="append", default=[],
                    help="extra vehicle-sim argument (repeatable), e.g. --sim-arg=--chunk-steps=1")
    args = ap.parse_args(argv)
    log_dir = Path(args.log_dir)
    results: dict[str, dict] = {}
    for speed in args.speeds:
        runs = [run_once(speed, args.warmup_s, args.sim_s, log_dir, args.sim_pythonpath,
                         tuple(args.sim_arg)) for _ in range(args.runs)]
        figures = [r["cpu_ms_per_sim_s"] for r in runs]
        results[f"speed_{speed:g}"] = {
            "cpu_ms_per_sim_s_median": round(statistics.median(figures), 1),
            "cpu_ms_per_sim_s_runs": figures,
            "achieved_speed_runs": [r["achieved_speed"] for r in runs],
            "offboard_reached": [r["offboard"] for r in runs],
        }
    out = {
        "benchmark": "sim_cpu",
        "what": "CPU ms of the vehicle-sim process per simulated second, paced at --speed K, "
                "with fake clients: telemetry drained on both links, SET_POSITION_TARGET_LOCAL_NED "
                "100 Hz + ODOMETRY 30 Hz + HEARTBEAT 1 Hz, 2 x 100 Hz arm states over Zenoh, "
                "flying OFFBOARD",
        "sim_s_per_run": args.sim_s,
        "runs": args.runs,
        "cpu_count": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        **results,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
