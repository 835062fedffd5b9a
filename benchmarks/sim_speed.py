"""Simulator speed: real-time factor with all telemetry streaming, and physics-loop lateness in
real-time mode. Prints ONE JSON object.

It runs the simulator's own server loop in process (vehicle_sim.server.SimServer: VehicleSim +
the MAVLink endpoint at PX4's onboard-link rates on both links + the mocap emulator + the sim
clock), with the vehicle armed and hovering at 5 m in AUTO.LOITER and the arms sweeping, so the
controllers, the arm servos and the contact-free flight are all exercised. Two local UDP sockets
play the clients (API and GCS links) and drain every datagram, so the telemetry is really sent.
Zenoh runs too (a peer session listening on loopback, publishing clock and mocap) unless
--no-zenoh is given.

1. as fast as possible for --sim-s seconds of sim time: real_time_factor = sim time / wall time,
   and the telemetry rate actually received;
2. real time (speed 1) for --rt-s seconds with SimServer.run() itself: the lateness of each 2 ms
   physics chunk (wall time at which it started minus the time it was due, the server's Pacer
   records it), its p50/p99/max.

Targets (issue 3): real_time_factor >= 10 and p99 lateness < 2 ms on this 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import socket
import sys
import threading
import time

import numpy as np
from goals import judge  # benchmarks/goals.py (run as a script: its folder is on sys.path)

from companion.control.procs import free_port
from vehicle_sim.clock import Pacer
from vehicle_sim.mavlink_server import default_links
from vehicle_sim.server import ServerConfig, SimServer


def _client_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    return s



def _drain(socks: list[socket.socket]) -> tuple[int, int]:
    n = b = 0
    for s in socks:
        while True:
            try:
                data = s.recv(65536)
            except BlockingIOError:
                break
            n += 1
            b += len(data)
    return n, b


def _make_server(speed: float | None, zenoh: bool, clients: list[socket.socket]) -> SimServer:
    links = tuple(default_links(
        api_local_port=free_port(socket.SOCK_DGRAM), api_remote_port=clients[0].getsockname()[1],
        gcs_local_port=free_port(socket.SOCK_DGRAM), gcs_remote_port=clients[1].getsockname()[1],
    ))
    cfg = ServerConfig(
        speed=speed, seed=1, links=links, zenoh_enabled=zenoh,
        zenoh_listen=("tcp/127.0.0.1:0",) if zenoh else (), zenoh_connect=(),
        namespace=f"bench{os.getpid()}",
    )
    return SimServer(cfg)


def _fly_to_hover(server: SimServer, clients: list[socket.socket]) -> None:
    """Arm, take off to 5 m and settle (unpaced chunks)."""
    v = server.vehicle
    while v.time_s < 1.2:
        server.step_chunk()
    assert v.commander.arm().result == 0, "arming failed"
    assert v.commander.takeoff(5.0).result == 0, "take-off refused"
    while v.time_s < 12.0:
        server.step_chunk()
        _drain(clients)
    assert v.commander.mode_name == "AUTO.LOITER", v.commander.mode_name


def _sweep_arms(server: SimServer) -> None:
    t = server.vehicle.time_s
    s = math.sin(2.0 * math.pi * t / 4.0)
    q = [1.0 * s, math.pi / 2 - 0.6 - 0.6 * s, 0.8 * s, 1.0 * s]
    server.vehicle.set_arm_joint_targets("left", q)
    server.vehicle.set_arm_joint_targets("right", q)


def measure_rtf(sim_s: float, zenoh: bool) -> dict:
    clients = [_client_socket(), _client_socket()]
    server = _make_server(None, zenoh, clients)
    try:
        _fly_to_hover(server, clients)
        _drain(clients)
        t_sim0 = server.vehicle.time_s
        msgs = nbytes = 0
        k = 0
        wall0 = time.perf_counter()
        cpu0 = time.process_time()
        while server.vehicle.time_s - t_sim0 < sim_s:
            if k % 10 == 0:
                _sweep_arms(server)
            server.step_chunk()
            k += 1
            if k % 50 == 0:
                n, b = _drain(clients)
                msgs += n
                nbytes += b
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        n, b = _drain(clients)
        msgs += n
        nbytes += b
        sim = server.vehicle.time_s - t_sim0
        return {
            "sim_s": round(sim, 3),
            "wall_s": round(wall, 3),
            "cpu_s": round(cpu, 3),
            "real_time_factor": round(sim / wall, 2),
            "real_time_factor_cpu": round(sim / cpu, 2) if cpu > 0 else None,
            "telemetry_msgs_per_sim_s": round(msgs / sim, 1),
            "telemetry_bytes_per_sim_s": round(nbytes / sim, 1),
            "mode": server.vehicle.commander.mode_name,
        }
    finally:
        server.close()
        for c in clients:
            c.close()


def measure_lateness(rt_s: float, zenoh: bool) -> dict:
    """SimServer.run() paced at real time (speed 1), exactly as `vehicle-sim` runs by default.

    Two helper threads load it as in service: one drains the client sockets, one hands arm
    joint targets to the loop at 50 Hz the way the Zenoh arm-state callback does.
    """
    clients = [_client_socket(), _client_socket()]
    server = _make_server(None, zenoh, clients)
    stop = threading.Event()

    def drain() -> None:
        while not stop.is_set():
            select.select(clients, [], [], 0.05)
            _drain(clients)

    def arms() -> None:
        t0 = time.monotonic()
        while not stop.wait(0.02):
            s = math.sin(2.0 * math.pi * (time.monotonic() - t0) / 4.0)
            q = [1.0 * s, math.pi / 2 - 0.6 - 0.6 * s, 0.8 * s, 1.0 * s]
            with server._arm_lock:
                server._arm_targets.update({"left": q, "right": list(q)})

    try:
        _fly_to_hover(server, clients)
        server.pacer = Pacer(1.0)
        threads = [threading.Thread(target=drain, daemon=True),
                   threading.Thread(target=arms, daemon=True)]
        for t in threads:
            t.start()
        server.run(duration_s=rt_s)
        stop.set()
        for t in threads:
            t.join(timeout=2.0)
        late_ms = np.array(server.pacer.lateness_s) * 1e3
        return {
            "duration_s": rt_s,
            "chunks": int(late_ms.size),
            "chunk_s": server.config.loop_period_s,
            "lateness_p50_ms": round(float(np.percentile(late_ms, 50)), 3),
            "lateness_p99_ms": round(float(np.percentile(late_ms, 99)), 3),
            "lateness_max_ms": round(float(late_ms.max()), 3),
            "reanchors": server.pacer.reanchors,
            "arm_states_applied": server.counters["arm_states_applied"],
            "mode": server.vehicle.commander.mode_name,
        }
    finally:
        stop.set()
        server.close()
        for c in clients:
            c.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=60.0, help="sim seconds for the RTF run")
    ap.add_argument("--rt-s", type=float, default=10.0, help="wall seconds of real-time run")
    ap.add_argument("--no-zenoh", action="store_true", help="run without the Zenoh session")
    args = ap.parse_args(argv)
    zenoh = not args.no_zenoh
    rtf = measure_rtf(args.sim_s, zenoh)
    lat = measure_lateness(args.rt_s, zenoh)
    out = {
        "benchmark": "sim_speed",
        "what": "vehicle_sim.server.SimServer in process: physics 1 kHz, rate 500 Hz, attitude "
                "250 Hz, position 50 Hz, MAVLink telemetry at PX4 onboard rates on the API and "
                "GCS links, mocap 100 Hz" + (", Zenoh clock and mocap" if zenoh else "")
                + "; hovering with both arms sweeping",
        "cpu_count": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "real_time_factor": rtf["real_time_factor"],
        "real_time_factor_target": 10.0,  # issue 3's; issue 11's goal (60) is in "goals"
        "p99_lateness_ms": lat["lateness_p99_ms"],
        "p99_lateness_target_ms": 2.0,
        "as_fast_as_possible": rtf,
        "real_time": lat,
        "pass": bool(rtf["real_time_factor"] >= 10.0 and lat["lateness_p99_ms"] < 2.0),
    }
    out.update(judge(out, {"real_time_factor": (">=", 60.0), "p99_lateness_ms": ("<", 2.0)}))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
