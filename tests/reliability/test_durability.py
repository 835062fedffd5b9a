"""Nothing lost (issue 7), with the three real processes:

* a companion killed with SIGKILL mid-flight leaves an MCAP log that reads (with recovery) up to
  at most 1 s of sim time before the kill (the sim clock the test follows on Zenoh), and
  `companion log info` says it was cut short (exit 0, no traceback);
* a short soak (benchmarks/soak.py, missions/soak.yaml): no sequence gaps in the per-step topics,
  bounded memory growth of the companion, deadline misses counted and printed.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from aerial_interfaces.bus import Clock, Keys, PayloadError, open_session
from companion.flightlog import read_log
from tests.e2e.stack import Stack
from tests.e2e.test_companion_e2e import _in_phase
from tests.support.processes import BIN, REPO

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

DEMO = REPO / "missions" / "takeoff_arms_land.yaml"


def test_sigkill_leaves_a_log_that_reads_to_within_1s(tmp_path: Path) -> None:
    stack = Stack(tmp_path)  # lockstep: no failsafe before the kill, whatever the load
    log_path = tmp_path / "killed.mcap"
    session = None
    comp: subprocess.Popen[str] | None = None
    try:
        stack.start_arms()
        stack.start_sim()
        clock, keys = Clock(), Keys(stack.namespace)
        session = open_session(connect=[stack.endpoint])
        last_clock_s: list[float] = []

        def on_clock(sample: Any) -> None:
            try:
                clock.on_clock_sample(sample.payload.to_bytes(), keys.clock)
                last_clock_s.append(clock.now())
            except PayloadError:
                pass

        session.declare_subscriber(keys.clock, on_clock)
        comp = subprocess.Popen(stack.companion_argv(DEMO, log_path), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=REPO)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _in_phase(log_path, "move_to_start"):
            assert comp.poll() is None, comp.communicate()
            time.sleep(0.25)
        assert _in_phase(log_path, "move_to_start")
        time.sleep(1.3)  # somewhere between two flushes
        t_kill = clock.now()
        comp.send_signal(signal.SIGKILL)
        comp.wait(timeout=10)
        size = log_path.stat().st_size
    finally:
        if comp is not None and comp.poll() is None:
            comp.kill()
        if session is not None:
            session.close()
        stack.close()
    log = read_log(log_path)
    rec = log.recovery
    assert not rec.clean and rec.truncated, rec
    assert not log.complete
    t_last = log.time_range_s()[1]
    lost_s = t_kill - t_last
    n_steps = len(log.topic("/setpoint/vehicle"))
    info = subprocess.run([str(BIN / "companion"), "log", "info", str(log_path)], capture_output=True, text=True,
                          timeout=60, cwd=REPO)
    print(f"\nSIGKILL at sim t = {t_kill:.3f} s: the {size}-byte log reads to t = {t_last:.3f} s "
          f"({lost_s * 1000:.0f} ms of sim time lost, {n_steps} vehicle setpoints recovered); "
          f"{rec.describe()}")
    assert -0.05 <= lost_s <= 1.0, lost_s
    assert info.returncode == 0, info.stdout + info.stderr
    assert "Traceback" not in info.stdout + info.stderr
    assert "CUT SHORT" in info.stdout, info.stdout
    assert "cut short" in info.stderr, info.stderr  # the recovery warning
    assert "move_to_start" in info.stdout


def test_short_soak_no_gaps_bounded_memory(tmp_path: Path) -> None:
    """60 s of sim time of missions/soak.yaml in lockstep at --speed max (benchmarks/soak.py flies
    30 minutes): no sequence gap, no missed tick, memory bounded."""
    sim_minutes = 60.0 / 60.0
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "soak.py"), "--speed", "max", "--sim-minutes", f"{sim_minutes:.4f}",
         "--warmup-s", "10", "--max-growth-mb", "25", "--workdir", str(tmp_path)],
        capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.stdout.strip(), proc.stderr
    r = json.loads(proc.stdout)
    print(f"\nshort soak: {json.dumps({k: r[k] for k in ('sim_s_flown', 'wall_s', 'sequence_gaps', 'memory', 'control', 'failsafes')})}")
    assert "Traceback" not in proc.stderr
    assert r["stopped_by_soak"], r  # it flew the whole time: nothing landed it early
    assert r["phases"].get("execute") is not None, r["phases"]
    assert r["sequence_gaps"] == 0, r["sequence_gaps_by_topic"]
    assert r["step_numbering_jumps"] == 0
    assert r["messages"]["/tasks"] == r["control"]["steps"] > 1000
    assert r["control"]["deadline_misses"] == 0, r["control"]
    assert r["lockstep"] is True
    assert r["memory"]["samples"] > 20
    assert r["memory"]["growth_mb"] < 25.0, r["memory"]
    assert proc.returncode == 0, r
