"""End-to-end latency from a motion-capture sample to the setpoint built from it (issue 5).

Runs the demo mission through the whole stack in real time (`companion sim`, so vehicle-sim and
arms-emulator are separate processes on loopback) and reads the companion's `/timing` topic:
for each control step of the execute and hold phases, the wall time from the arrival of the
newest mocap sample in the companion's Zenoh callback to the SET_POSITION_TARGET_LOCAL_NED built
from it leaving the MAVLink socket (sendto returned). The loop runs right after a fresh sample
(mocap and control both at 100 Hz), so this is the companion's own share of the latency; the
transport from the simulator (Zenoh on loopback) is not included.

Prints one JSON object: median and p99 of that latency (target: p99 under 5 ms in real time),
of the step's compute time, and of the tick lateness; the number of steps.

    .venv/bin/python benchmarks/mocap_to_setpoint.py [--speed 1] [--mission missions/takeoff_arms_land.yaml]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from goals import judge  # benchmarks/goals.py (run as a script: its folder is on sys.path)

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--mission", type=Path, default=REPO / "missions" / "takeoff_arms_land.yaml")
    args = ap.parse_args()
    from companion.flightlog import read_log

    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "latency.mcap"
        exe = Path(sys.executable).with_name("companion")
        proc = subprocess.run(
            # real time, free-running: what a real vehicle sees (in lockstep every step runs at its tick)
            [str(exe), "sim", str(args.mission), "--speed", str(args.speed), "--log", str(log_path), "--no-live",
             "--no-lockstep"],
            capture_output=True, text=True, cwd=REPO,
        )
        if proc.returncode != 0:
            print(proc.stdout + proc.stderr, file=sys.stderr)
            return 1
        msgs = read_log(log_path).topic("/timing").messages
    lat = np.array([m["mocap_to_setpoint_ms"] for m in msgs])
    lat = lat[lat >= 0]
    step = np.array([m["step_ms"] for m in msgs])
    late = np.array([m["late_ms"] for m in msgs])

    def stats(a: np.ndarray) -> dict[str, float]:
        return {"median": round(float(np.median(a)), 3), "p99": round(float(np.percentile(a, 99)), 3),
                "max": round(float(np.max(a)), 3)}

    out = {
        "benchmark": "mocap_to_setpoint",
        "speed": args.speed,
        "steps": int(len(msgs)),
        "steps_with_fresh_mocap": int(lat.size),
        "mocap_to_setpoint_ms": stats(lat),
        "step_compute_ms": stats(step),
        "tick_lateness_ms": stats(late),
        "target_p99_ms": 5.0,
        "meets_target": bool(np.percentile(lat, 99) < 5.0),
    }
    out.update(judge({"mocap_to_setpoint_p99_ms": out["mocap_to_setpoint_ms"]["p99"]},
                     {"mocap_to_setpoint_p99_ms": ("<", 2.0)}))  # issue 11, in real time
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
