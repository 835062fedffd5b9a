"""Soak: a long simulated flight through the whole stack, checked for lost messages and memory
growth (issue 7, "Nothing lost"). Prints ONE JSON object.

It starts the three real processes on free loopback ports (arms-emulator, vehicle-sim, and
``companion run``, in deterministic lockstep by default: ``--speed max`` runs as fast as they allow,
``--speed K`` is an upper bound; ``--no-lockstep`` paces the simulator on the wall clock at K) on ``missions/soak.yaml``: take-off, then the left end
effector circling under the joint-limit safety tasks), samples the companion's resident memory
(VmRSS from /proc/PID/status) every ``--rss-interval-s`` of wall time, follows the sim clock on
Zenoh, and stops the flight with SIGINT (the operator's Ctrl-C) once ``--sim-minutes`` of sim
time have passed since the companion started. Then it reads the flight log:

* ``sequence_gaps``: for every per-step topic (/tasks, /timing, /state/estimate, /state/joints,
  /setpoint/vehicle, /setpoint/joints) the MCAP sequence numbers must run 1, 2, 3, ... with no
  jump, and the control steps numbered in /timing must be consecutive (must be 0);
* ``memory``: RSS at the baseline (``--warmup-s`` of sim time into the execute phase, after the
  caches and buffers have filled), its largest value after it, the growth (limit
  ``--max-growth-mb``, 50 MB) and a least-squares slope in MB per sim hour;
* ``control``: steps run, deadline misses (the loop found itself more than one period late; it
  then skips to the present instead of running the missed steps), the tick lateness (p50, p99,
  max, in wall ms), the control rate actually achieved in execute (in Hz of sim time, the mission
  asks for ``rates.control_hz``) and the mission time reached in execute: the trajectory advances
  one period per step, so a loop that cannot keep up flies its mission more slowly in sim time;
* ``failsafes``: what the supervisor raised, by kind, and whether the vehicle was still flying.

Exit code 0 when the flight lasted the requested sim time (nothing landed it early), there are no
gaps and the growth is under the limit (``"ok"``), 1 otherwise.

    .venv/bin/python benchmarks/soak.py [--speed max|K] [--no-lockstep] [--sim-minutes 30]
        [--mission missions/soak.yaml]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import signal
import socket
import sys
import tempfile
import time
import uuid
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from goals import judge  # noqa: E402  (benchmarks/goals.py; run as a script, its folder is on sys.path)

from aerial_interfaces.bus import Clock, Keys, PayloadError, open_session  # noqa: E402
from companion.control.procs import ManagedProcess, console_script, free_port  # noqa: E402

#: Topics written once per control step in execute and hold.
PER_STEP_TOPICS = ("/tasks", "/timing", "/state/estimate", "/state/joints", "/setpoint/vehicle", "/setpoint/joints")


def rss_kb(pid: int) -> int | None:
    """Resident set size of a process [kB], None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


def scan_log(path: Path) -> dict[str, Any]:
    """Stream the MCAP log once: per-topic sequence numbers, /timing steps and lateness, phases
    and failsafes (without decoding the bulky /tasks payloads)."""
    from mcap.reader import make_reader

    last_seq: dict[str, int] = {}
    counts: Counter[str] = Counter()
    gaps: Counter[str] = Counter()
    disorder: Counter[str] = Counter()
    steps: list[int] = []
    timing_t: list[float] = []
    late_ms: list[float] = []
    step_ms: list[float] = []
    phases: list[tuple[float, str]] = []
    failsafes: Counter[str] = Counter()
    summary: dict[str, Any] | None = None
    last_heartbeat: dict[str, Any] | None = None
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            topic = channel.topic
            counts[topic] += 1
            if topic in PER_STEP_TOPICS:
                prev = last_seq.get(topic)
                if prev is not None:
                    if message.sequence > prev + 1:
                        gaps[topic] += message.sequence - prev - 1
                    elif message.sequence <= prev:
                        disorder[topic] += 1
                last_seq[topic] = message.sequence
            if topic == "/timing":
                m = json.loads(message.data)
                steps.append(int(m["step"]))
                timing_t.append(float(m["t"]))
                late_ms.append(float(m["late_ms"]))
                step_ms.append(float(m["step_ms"]))
            elif topic == "/events":
                m = json.loads(message.data)
                if m.get("name") == "companion.phase":
                    phases.append((message.log_time / 1e9, m["message"].split()[1].rstrip(":")))
                elif m.get("name") == "companion.failsafe" and m["message"].startswith("failsafe ") and ":" in m["message"]:
                    kind = m["message"].split()[1].rstrip(":")
                    if kind not in ("holding", "vehicle", "cleared", "landing", "hold", "land"):
                        failsafes[kind] += 1
            elif topic == "/summary":
                summary = json.loads(message.data)
            elif topic == "/mavlink/heartbeat":
                last_heartbeat = json.loads(message.data)
    step_jumps = int(sum(max(0, b - a - 1) for a, b in zip(steps, steps[1:], strict=False)))
    return {
        "counts": dict(counts), "gaps": dict(gaps), "disorder": dict(disorder), "steps": steps,
        "step_jumps": step_jumps, "timing_t": timing_t, "late_ms": late_ms, "step_ms": step_ms,
        "phases": phases, "failsafes": dict(failsafes), "summary": summary, "last_heartbeat": last_heartbeat,
    }


def _stats(a: list[float] | np.ndarray) -> dict[str, float | None]:
    x = np.asarray(a, dtype=float)
    if x.size == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": round(float(np.median(x)), 3), "p99": round(float(np.percentile(x, 99)), 3),
            "max": round(float(np.max(x)), 3)}


def run_soak(
    *,
    mission: Path,
    speed: float | str,
    sim_s: float,
    workdir: Path,
    rss_interval_s: float = 1.0,
    warmup_s: float = 20.0,
    max_growth_mb: float = 50.0,
    seed: int = 0,
    sim_args: tuple[str, ...] = (),
    arms_args: tuple[str, ...] = (),
    lockstep: bool = True,
) -> dict[str, Any]:
    """Fly ``mission`` for ``sim_s`` seconds of sim time at ``speed``; returns the figures."""
    ns = f"soak{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    api_local, api_remote = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    log_path = workdir / "soak.mcap"
    log_path.unlink(missing_ok=True)  # its appearance marks the companion's start
    arms = ManagedProcess("arms-emulator", console_script("arms-emulator") + [
        "--zenoh-listen", endpoint, "--namespace", ns, *(["--lockstep"] if lockstep else []), *arms_args],
        workdir / "arms-emulator.log")
    sim = ManagedProcess("vehicle-sim", console_script("vehicle-sim") + [
        "--speed", str(speed), "--seed", str(seed), "--namespace", ns, "--zenoh-connect", endpoint,
        "--api-local-port", str(api_local), "--api-remote-port", str(api_remote), "--no-gcs-link",
        *(["--lockstep", "--lockstep-peers", "companion,arms-emulator"] if lockstep else []), *sim_args],
        workdir / "vehicle-sim.log")
    companion = ManagedProcess("companion", console_script("companion") + [
        "run", str(mission), "--mavlink", f"udpin://127.0.0.1:{api_remote}", "--zenoh-connect", endpoint,
        "--namespace", ns, "--log", str(log_path), "--no-live"], workdir / "companion.log")
    clock = Clock()
    keys = Keys(ns)
    session = open_session(connect=[endpoint])

    def on_clock(sample: Any) -> None:
        try:
            clock.on_clock_sample(sample.payload.to_bytes(), keys.clock)
        except PayloadError:
            pass

    sub = session.declare_subscriber(keys.clock, on_clock)
    samples: list[tuple[float, float, int]] = []  # (wall s, sim s, rss kB)
    stopped_by_soak = False
    wall0 = time.monotonic()
    try:
        arms.start()
        sim.start()

        def wait_clock() -> None:
            t_wait = time.monotonic() + 60
            while not clock.is_sim and time.monotonic() < t_wait:
                time.sleep(0.05)
            if not clock.is_sim:
                raise RuntimeError(f"no sim clock on {endpoint} within 60 s; vehicle-sim said:\n{sim.tail()}")

        if not lockstep:
            wait_clock()
        companion.start()  # in lockstep the simulator waits for it (and the emulator) at t = 0
        assert companion.proc is not None
        # the flight time counts from when the companion has opened its log (imports done)
        while companion.proc.poll() is None and not log_path.exists():
            time.sleep(0.02)
        wait_clock()
        t0_sim = clock.now()
        wall0 = time.monotonic()
        sigint_wall: float | None = None
        while companion.proc.poll() is None:
            now_sim = clock.now() - t0_sim
            r = rss_kb(companion.proc.pid)
            if r is not None:
                samples.append((time.monotonic() - wall0, now_sim, r))
            if now_sim >= sim_s and sigint_wall is None:
                companion.proc.send_signal(signal.SIGINT)
                stopped_by_soak = True
                sigint_wall = time.monotonic()
            if sigint_wall is not None and time.monotonic() - sigint_wall > 60:
                companion.proc.kill()
            time.sleep(rss_interval_s)
        rc = companion.proc.wait()
        wall_s = time.monotonic() - wall0
        sim_flown_s = clock.now() - t0_sim
    finally:
        companion.stop()
        sim.stop()
        arms.stop()
        sub.undeclare()
        session.close()
    out_text = companion.log_path.read_text(errors="replace")
    m = re.search(r"deadline misses (\d+)", out_text)
    deadline_misses = int(m.group(1)) if m else None
    if not log_path.exists():
        raise RuntimeError(f"the companion exited (code {rc}) without writing {log_path}:\n{out_text}")
    scan = scan_log(log_path)
    # memory: baseline warmup_s of sim time into execute
    t_exec0 = next((t for t, p in scan["phases"] if p == "execute"), None)
    mem: dict[str, Any] = {"samples": len(samples)}
    if samples:
        # sim times of the samples are from the companion's start; the log's from the sim's start
        offset = t0_sim
        base_idx = 0  # without an execute phase: the companion's start (log opened)
        if t_exec0 is not None:
            tb = t_exec0 - offset + warmup_s
            base_idx = next((i for i, s in enumerate(samples) if s[1] >= tb), len(samples) - 1)
        base = samples[base_idx]
        after = samples[base_idx:]
        peak = max(s[2] for s in after)
        sim_t = np.array([s[1] for s in after])
        rss = np.array([s[2] for s in after], dtype=float) / 1024.0
        slope = float(np.polyfit(sim_t, rss, 1)[0]) * 3600.0 if len(after) >= 3 and np.ptp(sim_t) > 0 else 0.0
        mem.update({
            "rss_start_mb": round(samples[0][2] / 1024.0, 1),
            "rss_baseline_mb": round(base[2] / 1024.0, 1),
            "baseline_sim_s": round(base[1], 1),
            "rss_peak_after_baseline_mb": round(peak / 1024.0, 1),
            "rss_final_mb": round(samples[-1][2] / 1024.0, 1),
            "growth_mb": round((peak - base[2]) / 1024.0, 1),
            "slope_mb_per_sim_hour": round(slope, 2),
            "limit_mb": max_growth_mb,
            # about 20 samples over the run: (sim s since the companion started, RSS MB)
            "series_sim_s_mb": [(round(s[1], 1), round(s[2] / 1024.0, 1))
                                for s in samples[:: max(1, len(samples) // 20)]],
        })
    from companion.missions.loader import load_mission

    control_hz = float(load_mission(mission).rates.control_hz)
    steps = scan["steps"]
    timing_t = np.asarray(scan["timing_t"])
    exec_rate = None
    mission_time_reached_s = None
    phase_times = dict((p, t) for t, p in reversed(scan["phases"]))
    if t_exec0 is not None and timing_t.size:
        t_exec1 = next((t for t, p in scan["phases"] if p not in ("preflight", "takeoff", "move_to_start", "execute")
                        and t > t_exec0), float(timing_t[-1]))
        in_exec = (timing_t >= t_exec0) & (timing_t <= t_exec1)
        n_exec = int(np.count_nonzero(in_exec))
        if t_exec1 > t_exec0:
            exec_rate = round(n_exec / (t_exec1 - t_exec0), 1)
        mission_time_reached_s = round(n_exec / control_hz, 1)
    gaps_total = int(sum(scan["gaps"].values()) + sum(scan["disorder"].values()) + scan["step_jumps"])
    summary = scan["summary"] or {}
    hb = scan["last_heartbeat"] or {}
    result = {
        "benchmark": "soak",
        "mission": str(mission.relative_to(REPO) if mission.is_relative_to(REPO) else mission),
        "speed": speed,
        "lockstep": lockstep,
        "sim_s_requested": sim_s,
        "sim_s_flown": round(sim_flown_s, 1),
        "wall_s": round(wall_s, 1),
        "achieved_real_time_factor": round(sim_flown_s / wall_s, 2) if wall_s > 0 else None,
        "stopped_by_soak": stopped_by_soak,
        "companion_exit_code": rc,
        "companion_reason": summary.get("reason"),
        "phases": {p: round(t, 2) for p, t in phase_times.items()},
        "vehicle_at_end": {"mode": hb.get("mode"), "armed": hb.get("armed")},
        "sequence_gaps": gaps_total,
        "sequence_gaps_by_topic": {t: int(scan["gaps"].get(t, 0) + scan["disorder"].get(t, 0)) for t in PER_STEP_TOPICS},
        "step_numbering_jumps": scan["step_jumps"],
        "messages": {t: scan["counts"].get(t, 0) for t in PER_STEP_TOPICS},
        "log_bytes": log_path.stat().st_size,
        "memory": mem,
        "control": {
            "steps": len(steps),
            "deadline_misses": deadline_misses,
            "control_hz_requested": control_hz,
            "control_hz_achieved_in_execute": exec_rate,
            "mission_time_reached_in_execute_s": mission_time_reached_s,
            "late_ms": _stats(scan["late_ms"]),
            "step_ms": _stats(scan["step_ms"]),
        },
        "failsafes": scan["failsafes"],
    }
    result["ok"] = bool(stopped_by_soak and gaps_total == 0 and mem.get("growth_mb", math.inf) < max_growth_mb)
    return result


def _interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, default=REPO / "missions" / "soak.yaml")
    ap.add_argument("--speed", default="max", help="'max' (lockstep only: as fast as the processes allow) or the "
                    "real-time factor K (in lockstep an upper bound)")
    ap.add_argument("--no-lockstep", dest="lockstep", action="store_false",
                    help="free-running: the simulator paced on the wall clock at --speed")
    ap.add_argument("--sim-minutes", type=float, default=30.0, help="sim time to fly before the SIGINT")
    ap.add_argument("--rss-interval-s", type=float, default=1.0, help="wall time between RSS samples")
    ap.add_argument("--warmup-s", type=float, default=20.0, help="sim time into execute of the RSS baseline")
    ap.add_argument("--max-growth-mb", type=float, default=50.0)
    ap.add_argument("--workdir", type=Path, default=None, help="keep the log and process outputs here")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rates-hz", type=float, default=None,
                    help="fly the mission's control loop and setpoints, the mocap and the arm states at this "
                         "rate (sim Hz) instead of the mission's and the defaults (100 Hz): a lighter soak")
    ap.add_argument("--sim-arg", action="append", default=[], help="extra vehicle-sim option (repeatable)")
    ap.add_argument("--arms-arg", action="append", default=[], help="extra arms-emulator option (repeatable)")
    args = ap.parse_args()
    signal.signal(signal.SIGTERM, _interrupt)  # unwinds like Ctrl-C: the processes are stopped
    if args.speed != "max":
        try:
            args.speed = float(args.speed)
        except ValueError:
            ap.error(f"--speed must be 'max' or a positive number, got {args.speed!r}")
    elif not args.lockstep:
        ap.error("--speed max needs lockstep (free-running, the pace is the wall clock's: give K)")
    for name in ("sim_minutes", "rss_interval_s", "max_growth_mb", *(() if args.speed == "max" else ("speed",))):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            ap.error(f"--{name.replace('_', '-')} must be a positive number, got {v}")
    if not args.mission.is_file():
        ap.error(f"--mission {args.mission}: no such file")

    def go(workdir: Path) -> dict[str, Any]:
        mission = args.mission.resolve()
        if args.rates_hz is not None:
            hz = args.rates_hz
            text = mission.read_text()
            for key in ("control_hz", "setpoint_hz"):
                text, n = re.subn(rf"(\n\s*{key}:\s*)[\d.]+", rf"\g<1>{hz:g}", text)
                if n != 1:
                    raise SystemExit(f"--rates-hz: {mission} has no single rates.{key} to replace")
            mission = workdir / f"{mission.stem}-{hz:g}hz.yaml"
            mission.write_text(text)
            args.sim_arg.append(f"--mocap-rate-hz={hz:g}")
            args.arms_arg.append(f"--rate-hz={hz:g}")
        return run_soak(mission=mission, speed=args.speed, sim_s=args.sim_minutes * 60.0,
                        workdir=workdir, rss_interval_s=args.rss_interval_s, warmup_s=args.warmup_s,
                        max_growth_mb=args.max_growth_mb, seed=args.seed,
                        sim_args=tuple(args.sim_arg), arms_args=tuple(args.arms_arg), lockstep=args.lockstep)

    if args.workdir is not None:
        args.workdir.mkdir(parents=True, exist_ok=True)
        result = go(args.workdir)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            result = go(Path(tmp))
    result.update(judge(  # issue 11: 30 minutes of sim time at --speed max in lockstep
        {"sim_minutes_flown": result["sim_s_flown"] / 60.0, "sequence_gaps": result["sequence_gaps"],
         "deadline_misses": result["control"]["deadline_misses"],
         "companion_rss_growth_mb": result["memory"].get("growth_mb", math.inf)},
        {"sim_minutes_flown": (">=", 30.0), "sequence_gaps": ("==", 0), "deadline_misses": ("==", 0),
         "companion_rss_growth_mb": ("<", 50.0)}))
    print(json.dumps(result))
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
