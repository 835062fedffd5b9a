"""CPU cost of the ``arms-emulator`` process per second of simulated time, driven like ``companion sim``.

Starts the real emulator (``python -m arms.cli``) on a free loopback port and drives it from this
process the way the stack does:

* a clock publisher on ``{ns}/clock``: ``{"sim_time_s", "speed", "seq"}`` every 10 ms of sim time
  (the payload of ``vehicle_sim.clock.ClockPublisher``), paced at ``speed`` x the wall clock;
* a command publisher per arm at 100 Hz of sim time (``aerial_interfaces.arm_protocol.ArmCommand`` payloads with a
  sim-time stamp, a slow sine around the home pose and its velocity feed-forward).

After a warm-up (the emulator has switched to the sim clock), it reads the emulator's user+system
CPU time from ``/proc/PID/stat`` over ``--sim-s`` seconds of sim time and prints one JSON object:
per speed, ms of emulator CPU per sim-second, and checks that the behaviour is the nominal one
(states per sim-second on each side, commands accepted, nothing rejected).

    .venv/bin/python benchmarks/arms_cpu.py [--speeds 4,10] [--sim-s 40]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import uuid

from procstat import cpu_s  # benchmarks/procstat.py (run as a script: its folder is on sys.path)

from aerial_interfaces.arm_protocol import HOME_POSITION_RAD, decode_state
from aerial_interfaces.bus import ARM_SIDES, Keys, encode_json, open_session
from companion.control.procs import free_port

CLOCK_PERIOD_S = 0.01
"""Sim time between clock samples and between the commands of one arm [s] (100 Hz)."""



def measure(speed: float, sim_s: float, warmup_sim_s: float = 2.0) -> dict[str, float]:
    port = free_port()
    ns = f"bench{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{port}"
    keys = Keys(ns)
    proc = subprocess.Popen(
        [sys.executable, "-m", "arms.cli", "--zenoh-listen", endpoint, "--namespace", ns],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert proc.stdout is not None
        if "ready" not in proc.stdout.readline():
            raise RuntimeError("arms-emulator did not start")
        session = open_session(connect=[endpoint])
        lock = threading.Lock()
        received = dict.fromkeys(ARM_SIDES, 0)
        last_payload: dict[str, bytes] = {}

        def on_state(side: str):
            def cb(sample) -> None:  # keep the observer cheap: count, keep the last payload
                with lock:
                    received[side] += 1
                    last_payload[side] = sample.payload.to_bytes()

            return cb

        subs = [session.declare_subscriber(keys.arm_state(side), on_state(side)) for side in ARM_SIDES]
        clock_pub = session.declare_publisher(keys.clock, express=True)
        cmd_pubs = {side: session.declare_publisher(keys.arm_command(side), express=True) for side in ARM_SIDES}
        # wait until the emulator publishes (its session is connected)
        deadline = time.monotonic() + 20
        while not all(received.values()):
            if time.monotonic() > deadline:
                raise RuntimeError("no joint state from arms-emulator")
            time.sleep(0.01)

        n_warmup = round(warmup_sim_s / CLOCK_PERIOD_S)
        n_total = n_warmup + round(sim_s / CLOCK_PERIOD_S)
        t0_sim = 100.0
        wall0 = time.monotonic()
        cpu0 = counts0 = None
        sent = 0
        for k in range(n_total + 1):
            wait = wall0 + k * CLOCK_PERIOD_S / speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            t = t0_sim + k * CLOCK_PERIOD_S
            if k == n_warmup:
                cpu0 = cpu_s(proc.pid)
                with lock:
                    counts0 = dict(received)
            clock_pub.put(encode_json({"sim_time_s": round(t, 9), "speed": float(speed), "seq": k}))
            for side in ARM_SIDES:
                home = HOME_POSITION_RAD[side]
                w = 2 * math.pi * 0.2  # 0.2 Hz sine, 0.3 rad on the shoulder pitch and the elbow
                pos = [home[0] + 0.3 * math.sin(w * t), home[1], home[2], home[3] + 0.3 * math.sin(w * t)]
                vel = [0.3 * w * math.cos(w * t), 0.0, 0.0, 0.3 * w * math.cos(w * t)]
                cmd_pubs[side].put(encode_json({"seq": k, "stamp": t, "position": pos, "velocity": vel}))
            if k >= n_warmup:
                sent += 1
        cpu1 = cpu_s(proc.pid)
        wall_s = time.monotonic() - wall0
        with lock:
            counts1 = dict(received)
        time.sleep(0.1)
        with lock:
            states = {side: decode_state(p) for side, p in last_payload.items()}
        for sub in subs:
            sub.undeclare()
        session.close()
        assert cpu0 is not None and counts0 is not None
        measured_sim_s = (n_total - n_warmup) * CLOCK_PERIOD_S
        out: dict[str, float] = {
            "speed": speed,
            "sim_s": round(measured_sim_s, 3),
            "wall_s": round(wall_s, 2),
            "cpu_ms_per_sim_s": round(1000 * (cpu1 - cpu0) / measured_sim_s, 1),
        }
        for side in ARM_SIDES:
            st = states[side]
            out[f"{side}_states_per_sim_s"] = round((counts1[side] - counts0[side]) / measured_sim_s, 1)
            out[f"{side}_accepted"] = st.status.counters["accepted"]
            out[f"{side}_rejected"] = sum(v for k, v in st.status.counters.items() if k not in ("accepted", "clamped"))
            out[f"{side}_clock"] = st.status.clock
        out["commands_sent_per_side"] = n_total + 1
        return out
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speeds", default="4,10", help="comma-separated real-time factors")
    parser.add_argument("--sim-s", type=float, default=40.0, help="measured sim time per speed [s]")
    args = parser.parse_args()
    results = [measure(float(s), args.sim_s) for s in args.speeds.split(",")]
    print(json.dumps({
        "benchmark": "arms_cpu",
        "unit": "ms of arms-emulator CPU per sim-second",
        "cpu_ms_per_sim_s": {f"speed_{r['speed']:g}": r["cpu_ms_per_sim_s"] for r in results},
        "runs": results,
    }))


if __name__ == "__main__":
    main()
