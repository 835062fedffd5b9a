"""Command-to-state round trip of the arm bus, over real Zenoh between two processes.

Starts ``arms-emulator`` as its own process on a free loopback port, connects a Zenoh session,
and for each sample publishes a command (new ``seq``) and waits for the first joint state that
reports it applied (``status.last_command_seq``). The round trip is: Zenoh transport both ways,
the servo-bus latency of the model (2 ms), and the wait for the next state tick (states publish
at ``--rate-hz``, so up to one period). Samples are sent at a random phase (seeded) against the
tick. Prints one JSON object: median and p99 [ms] at the default 100 Hz, and at 1 kHz, where the
tick wait mostly vanishes and the transport shows.

    .venv/bin/python benchmarks/arm_latency.py [--samples 300]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid

import numpy as np

from aerial_interfaces.arm_protocol import HOME_POSITION_RAD, decode_state
from aerial_interfaces.bus import Keys, open_session
from companion.arm_client import ArmClient
from companion.control.procs import free_port


def measure(samples: int, rate_hz: float, seed: int) -> dict[str, float]:
    port = free_port()
    ns = f"bench{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "arms.cli", "--zenoh-listen", endpoint, "--namespace", ns, "--rate-hz", str(rate_hz)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert proc.stdout is not None
        if "ready" not in proc.stdout.readline():
            raise RuntimeError("arms-emulator did not start")
        session = open_session(connect=[endpoint])
        client = ArmClient(session, ns)
        applied = threading.Condition()
        last = {"seq": -1, "t": 0.0}

        def on_state(sample) -> None:
            st = decode_state(sample.payload.to_bytes())
            seq = st.status.last_command_seq
            with applied:
                if seq is not None and seq > last["seq"]:
                    last["seq"], last["t"] = seq, time.perf_counter()
                    applied.notify_all()

        sub = session.declare_subscriber(Keys(ns).arm_state("left"), on_state)
        rng = np.random.default_rng(seed)
        home = np.array(HOME_POSITION_RAD["left"])
        deadline = time.monotonic() + 20
        while client.latest_state("left") is None and time.monotonic() < deadline:
            time.sleep(0.01)
        rtts = []
        for k in range(samples + 10):
            time.sleep(rng.uniform(0.0, 2.0 / rate_hz))
            target = home + [0.01 * (k % 2), 0, 0, 0]
            t0 = time.perf_counter()
            cmd = client.send("left", target)
            with applied:
                ok = applied.wait_for(lambda cmd=cmd: last["seq"] >= cmd.seq, timeout=2.0)
                t1 = last["t"]
            if ok and k >= 10:  # the first few warm the path up
                rtts.append(t1 - t0)
        sub.undeclare()
        client.close()
        session.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
    ms = np.array(rtts) * 1e3
    return {
        "samples": len(ms),
        "median_ms": round(float(np.median(ms)), 3),
        "p99_ms": round(float(np.percentile(ms, 99)), 3),
        "max_ms": round(float(ms.max()), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=300, help="round trips per rate (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.samples < 10:
        parser.error("--samples must be at least 10")
    at_100 = measure(args.samples, 100.0, args.seed)
    at_1k = measure(args.samples, 1000.0, args.seed)
    print(json.dumps({
        "benchmark": "arm_latency",
        "what": "command published -> first joint state reporting it applied, two processes, Zenoh over tcp loopback",
        "rate_hz": 100.0,
        **at_100,
        "at_1000_hz": at_1k,
    }))


if __name__ == "__main__":
    main()
