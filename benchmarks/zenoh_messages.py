"""What a Zenoh message costs between two processes, the unit of a lockstep tick's overhead.
Prints ONE JSON object.

A lockstep tick of the stack carries 8 Zenoh puts and 11 deliveries between the three processes
(docs/performance.md). This benchmark measures what one more message in a round costs, on the
sessions the stack opens (``aerial_interfaces.bus.open_session``: peer mode, loopback TCP,
scouting off) and with its publisher options (express, congestion control BLOCK):

* a responder process listens; on each ping it publishes ``--messages`` payloads (the size of an
  arm state) on as many keys, back to back;
* this process pings and waits (a ``threading.Condition``, as the control loop waits) until all
  of them are in, ``--rounds`` times after a warm-up.

Variants, measured in the same run, one after the other:

* ``one``: one message per round (the peer: what a protocol with one message per peer per tick
  would cost);
* ``three``: three messages per round (the arm emulator's two states and its ack);
* ``three_direct``: three, with the subscribers' callbacks run on Zenoh's receive thread
  (``zenoh.handlers.Callback(f, indirect=False)``, unstable in zenoh-python) instead of on a Python
  thread of their own (zenoh-python's default for a plain callable).

For each: the round trip (median, p99, in us of wall time) and the CPU per round of each side
(user + system, both processes measured from /proc). Ratios: ``three`` over ``one`` and
``three_direct`` over ``three``.

    .venv/bin/python benchmarks/zenoh_messages.py [--rounds 3000] [--messages 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from procstat import cpu_s  # noqa: E402  (benchmarks/procstat.py; its folder is on sys.path)

from aerial_interfaces.bus import open_session  # noqa: E402
from companion.control.procs import free_port  # noqa: E402

#: about the size of an arm state payload
PAYLOAD = b'{"seq":1234,"stamp":12.34,"position":[0.1,0.2,0.3,0.4],"velocity":[0.0,0.0,0.0,0.0],' + b" " * 300 + b"}"


def _handler(callback, direct: bool):
    return zenoh.handlers.Callback(callback, indirect=False) if direct else callback


def respond(endpoint: str, ns: str, messages: int, direct: bool) -> None:
    session = open_session(listen=[endpoint])
    pubs = [session.declare_publisher(f"{ns}/data/{i}", express=True,
                                      congestion_control=zenoh.CongestionControl.BLOCK)
            for i in range(messages)]

    def on_ping(_sample: zenoh.Sample) -> None:
        for p in pubs:
            p.put(PAYLOAD)

    sub = session.declare_subscriber(f"{ns}/ping", _handler(on_ping, direct))
    print("ready", flush=True)
    sys.stdin.read()  # until the driver closes our stdin
    sub.undeclare()
    session.close()


def measure(messages: int, direct: bool, rounds: int) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ns = f"zbench{os.getpid()}"
    proc = subprocess.Popen(
        [sys.executable, __file__, "--respond", endpoint, "--namespace", ns, "--messages", str(messages),
         *(["--direct"] if direct else [])],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        session = open_session(connect=[endpoint])
        cv = threading.Condition()
        got = [0]

        def on_data(_sample: zenoh.Sample) -> None:
            with cv:
                got[0] += 1
                cv.notify()

        subs = [session.declare_subscriber(f"{ns}/data/{i}", _handler(on_data, direct)) for i in range(messages)]
        ping = session.declare_publisher(f"{ns}/ping", express=True, congestion_control=zenoh.CongestionControl.BLOCK)

        def one_round() -> float:
            with cv:
                got[0] = 0
            t0 = time.perf_counter()
            ping.put(b"p")
            with cv:
                while got[0] < messages:
                    if not cv.wait(10.0):
                        raise RuntimeError(f"{messages} messages: {got[0]} came within 10 s")
            return time.perf_counter() - t0

        deadline = time.monotonic() + 30.0
        while True:  # the route is there once a round goes through
            try:
                one_round()
                break
            except RuntimeError:
                if time.monotonic() > deadline:
                    raise
        for _ in range(200):
            one_round()
        c0, r0 = time.process_time(), cpu_s(proc.pid)
        rtt = [one_round() for _ in range(rounds)]
        c1, r1 = time.process_time(), cpu_s(proc.pid)
        for s in subs:
            s.undeclare()
        session.close()
    finally:
        if proc.stdin is not None:
            proc.stdin.close()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    rtt_us = sorted(x * 1e6 for x in rtt)
    return {
        "messages_per_round": messages,
        "callbacks": "zenoh receive thread" if direct else "python thread (zenoh-python default)",
        "round_trip_us": {"median": round(statistics.median(rtt_us), 1),
                          "p99": round(rtt_us[int(0.99 * (len(rtt_us) - 1))], 1)},
        "cpu_us_per_round": {"driver": round((c1 - c0) / rounds * 1e6, 1),
                             "responder": round((r1 - r0) / rounds * 1e6, 1)},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3000)
    ap.add_argument("--messages", type=int, default=3, help="messages per round of the 'three' variants")
    ap.add_argument("--respond", metavar="ENDPOINT", help=argparse.SUPPRESS)
    ap.add_argument("--namespace", default="zbench", help=argparse.SUPPRESS)
    ap.add_argument("--direct", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.respond:
        respond(args.respond, args.namespace, args.messages, args.direct)
        return 0
    if args.rounds < 100 or args.messages < 2:
        ap.error("--rounds must be >= 100 and --messages >= 2")
    one = measure(1, False, args.rounds)
    three = measure(args.messages, False, args.rounds)
    direct = measure(args.messages, True, args.rounds)

    def total(v: dict) -> float:
        return v["cpu_us_per_round"]["driver"] + v["cpu_us_per_round"]["responder"]

    print(json.dumps({
        "benchmark": "zenoh_messages",
        "rounds": args.rounds,
        "cpu_count": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "one": one,
        "three": three,
        "three_direct": direct,
        "cpu_us_per_extra_message": round((total(three) - total(one)) / (args.messages - 1), 1),
        "ratios": {
            "cpu_three_over_one": round(total(three) / total(one), 2),
            "round_trip_median_three_over_one": round(three["round_trip_us"]["median"] / one["round_trip_us"]["median"], 2),
            "cpu_direct_over_default": round(total(direct) / total(three), 2),
            "round_trip_median_direct_over_default": round(
                direct["round_trip_us"]["median"] / three["round_trip_us"]["median"], 2),
        },
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
