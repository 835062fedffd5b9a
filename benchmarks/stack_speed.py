"""The whole stack faster than real time (issue 5: "At --speed 4, the paper's first aerial mission
must finish in under a third of its simulated duration plus the start-up").

Runs ``companion sim MISSION --speed K`` (vehicle-sim and arms-emulator as separate processes on
loopback, real UDP and Zenoh; in deterministic lockstep unless ``--no-lockstep``; ``--speed max``,
the default, as fast as the processes allow) ``--runs`` times and, for each run, reads:

* the outcome (exit code, the result line), the simulated and wall durations from the summary
  (measured by the companion from the start of its run, after the start-up: process starts,
  imports, MuJoCo's model, Zenoh's discovery, printed separately) and the criterion
  ``wall <= sim x --fraction`` (1/3 by default, issue 5's at speed 4);
* the CPU time of each of the three processes (utime + stime from /proc/PID/stat, sampled every
  0.2 s until each exits) in ms per simulated second: K times that, summed, is the number of
  cores the stack needs at speed K;
* the context switches of each process (all its threads, voluntary and involuntary, from
  /proc/PID/task/*/status, sampled the same way) per simulated second: the wake-ups a tick costs;
* from the log's ``/timing``: deadline misses, the control rate achieved in execute (Hz of sim
  time; the mission asks for ``rates.control_hz``), the step's wall time (p50, p99), and the wall
  time per control step of the whole run (wall / steps: what a tick costs the stack);
* the speed achieved (sim / wall, from the run's start, and over the whole command with start-up).

Prints ONE JSON object (each run, and the medians); exit code 0 when every run succeeded and met
the criterion.

    .venv/bin/python benchmarks/stack_speed.py [--speed max|K] [--runs 3] [--no-lockstep]
        [--mission missions/aerial_case1.yaml] [--seed N --workdir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from goals import judge  # benchmarks/goals.py (run as a script: its folder is on sys.path)
from procstat import context_switches, cpu_s  # benchmarks/procstat.py

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _name(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            argv = f.read().split(b"\0")
    except OSError:
        return None
    for a in argv[:2]:
        base = os.path.basename(a.decode(errors="replace"))
        if base in ("companion", "vehicle-sim", "arms-emulator"):
            return base
    return None


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except OSError:
        return []


def one_run(mission: Path, speed: str, workdir: Path, k: int, fraction: float, lockstep: bool = True,
            seed: int | None = None) -> dict[str, Any]:
    from companion.flightlog import read_log

    log_path = workdir / f"run{k}.mcap"
    exe = Path(sys.executable).with_name("companion")
    wall0 = time.monotonic()
    proc = subprocess.Popen([str(exe), "sim", str(mission), "--speed", str(speed), "--no-live", "--log", str(log_path),
                             "--lockstep" if lockstep else "--no-lockstep",
                             *([] if seed is None else ["--seed", str(seed)])],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO)
    cpu: dict[str, float] = {}
    switches: dict[str, int] = {}
    while proc.poll() is None:
        for pid in [proc.pid, *_children(proc.pid)]:
            name = _name(pid)
            if name is None:
                continue
            try:
                used, n_sw = cpu_s(pid), context_switches(pid)
            except OSError:  # it has exited since
                continue
            cpu[name] = max(cpu.get(name, 0.0), used)
            switches[name] = max(switches.get(name, 0), n_sw)
        time.sleep(0.2)
    wall_total = time.monotonic() - wall0
    out = proc.stdout.read() if proc.stdout else ""
    m = re.search(r"steps: (\d+), simulated ([\d.]+) s in ([\d.]+) s wall.*deadline misses (\d+)", out)
    result = next((line for line in out.splitlines() if line.startswith("result:")), "")
    run: dict[str, Any] = {"exit_code": proc.returncode, "result": result, "wall_total_s": round(wall_total, 2)}
    if m is None:
        run["output_tail"] = out[-800:]
        return run
    steps, sim_s, wall_s, misses = int(m.group(1)), float(m.group(2)), float(m.group(3)), int(m.group(4))
    log = read_log(log_path)
    ev = log.topic("/events")
    first_phase = next((t for t, e in zip(ev.times_s, ev.messages, strict=True) if e["name"] == "companion.phase"), 0.0)
    timing = log.topic("/timing").messages
    step_ms = np.array([t["step_ms"] for t in timing]) if timing else np.zeros(1)
    t_exec = [t for t, e in zip(ev.times_s, ev.messages, strict=True) if e["message"].startswith("phase execute")]
    t_after = [t for t, e in zip(ev.times_s, ev.messages, strict=True)
               if e["name"] == "companion.phase" and t_exec and t > t_exec[0]]
    achieved = None
    if t_exec and t_after:
        n = sum(1 for t in log.topic("/timing").times_s if t_exec[0] <= t < t_after[0])
        achieved = round(n / (t_after[0] - t_exec[0]), 1)
    startup_s = wall_total - wall_s  # process start, imports, Zenoh discovery, the sim clock
    run.update({
        "sim_s": sim_s, "wall_s": wall_s, "startup_wall_s": round(startup_s, 2),
        "criterion": f"wall {wall_s:.1f} s (from the run's start, start-up {startup_s:.1f} s before it) "
                     f"<= sim {sim_s:.1f} s x {fraction:.3g} = {sim_s * fraction:.1f} s",
        "criterion_met": wall_s <= sim_s * fraction,
        "first_phase_sim_s": round(first_phase, 2),
        "deadline_misses": misses, "control_hz_achieved_in_execute": achieved,
        "step_wall_ms": {"p50": round(float(np.percentile(step_ms, 50)), 2), "p99": round(float(np.percentile(step_ms, 99)), 2)},
        "cpu_ms_per_sim_s": {k2: round(v / sim_s * 1000.0, 1) for k2, v in sorted(cpu.items())},
        "speed_achieved": round(sim_s / wall_s, 2) if wall_s > 0 else None,
        "speed_achieved_with_startup": round(sim_s / wall_total, 2) if wall_total > 0 else None,
        "wall_ms_per_control_step": round(wall_s / steps * 1000.0, 2) if steps else None,
        "cpu_core_s_per_sim_s": round(sum(cpu.values()) / sim_s, 3),
        # thread wake-ups and preemptions (all threads: Python, Zenoh's, the flush thread), per
        # simulated second; / 100 = per 10 ms lockstep tick
        "context_switches_per_sim_s": {k2: round(v / sim_s) for k2, v in sorted(switches.items())},
        "cores_needed_at_speed": None if speed == "max" else round(sum(cpu.values()) / sim_s * float(speed), 2),
        "failsafes": re.findall(r"failsafes?: ([a-z_, ]+)", result),
    })
    return run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", default="max", help="'max' or a real-time factor K (in lockstep an upper bound)")
    ap.add_argument("--no-lockstep", dest="lockstep", action="store_false",
                    help="free-running simulator paced on the wall clock (default: deterministic lockstep)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--mission", type=Path, default=REPO / "missions" / "aerial_case1.yaml")
    ap.add_argument("--workdir", type=Path, default=None, help="keep the logs here")
    ap.add_argument("--seed", type=int, default=None,
                    help="the mission's seed (companion sim --seed; default: the mission's own): with "
                         "--workdir, a run's log can be compared byte for byte with another flight's")
    ap.add_argument("--fraction", type=float, default=1.0 / 3.0,
                    help="criterion: the run's wall time <= this fraction of its sim time (issue 5: 1/3 at speed 4)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.workdir or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        runs = [one_run(args.mission, args.speed, workdir, k, args.fraction, args.lockstep, args.seed)
                for k in range(args.runs)]
    ok = [r for r in runs if "sim_s" in r]
    med = {}
    if ok:
        med = {
            "wall_s": statistics.median(r["wall_s"] for r in ok),
            "sim_s": statistics.median(r["sim_s"] for r in ok),
            "deadline_misses": statistics.median(r["deadline_misses"] for r in ok),
            "speed_achieved": statistics.median(r["speed_achieved"] for r in ok),
            "speed_achieved_with_startup": statistics.median(r["speed_achieved_with_startup"] for r in ok),
            "wall_ms_per_control_step": statistics.median(r["wall_ms_per_control_step"] for r in ok),
            "cpu_core_s_per_sim_s": statistics.median(r["cpu_core_s_per_sim_s"] for r in ok),
            "cpu_ms_per_sim_s": {k: statistics.median(r["cpu_ms_per_sim_s"].get(k, 0.0) for r in ok)
                                 for k in ("companion", "vehicle-sim", "arms-emulator")},
            "context_switches_per_sim_s": {
                k: statistics.median(r["context_switches_per_sim_s"].get(k, 0) for r in ok)
                for k in ("companion", "vehicle-sim", "arms-emulator")},
        }
    succeeded = sum(1 for r in runs if r["exit_code"] == 0)
    met = sum(1 for r in ok if r["exit_code"] == 0 and r["criterion_met"])
    report = {
        "benchmark": "stack_speed", "mission": str(args.mission.relative_to(REPO) if args.mission.is_relative_to(REPO) else args.mission),
        "speed": args.speed, "lockstep": args.lockstep, "cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2),
        "runs": runs, "succeeded": f"{succeeded}/{len(runs)}", "criterion_met": f"{met}/{len(runs)}", "median": med,
    }
    if args.speed == "max":  # issue 11: 10x over the whole command, 0.2 core-s per sim s
        report.update(judge(med, {"speed_achieved_with_startup": (">=", 10.0),
                                  "cpu_core_s_per_sim_s": ("<=", 0.2)}))
    print(json.dumps(report))
    if args.speed == "max":  # no target speed to meet: every run must succeed
        return 0 if succeeded == len(runs) else 1
    return 0 if met == len(runs) else 1


if __name__ == "__main__":
    sys.exit(main())
