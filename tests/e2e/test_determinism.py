"""Deterministic lockstep: the same mission and seed give the same bytes, whatever the load.

`companion sim` flies a short mission (missions/takeoff_arms_land.yaml with its execute and hold
shortened, tests.support.missions: every phase, 30 s of sim time) through the three real processes (vehicle-sim, arms-emulator,
the companion) in lockstep, twice with the same --seed: once on the machine as it is, once with a
busy loop taking a core (and a different --speed). The payloads of the six topics that carry no
wall-clock value must be identical, in the same order, with the same log times; and every control
step is exactly one 10 ms tick after the one before.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from tests.support.missions import short_takeoff_arms_land
from tests.support.processes import BIN

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

SIX = ["/tasks", "/setpoint/vehicle", "/setpoint/joints", "/state/estimate", "/state/joints", "/truth"]


def payloads(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in SIX}
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(topics=SIX, log_time_order=False):
            out[channel.topic].append((message.log_time, bytes(message.data)))
    return out


def fly(tmp: Path, name: str, speed: str, *, busy: bool) -> Path:
    log = tmp / f"{name}.mcap"
    hog = None
    if busy:
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        proc = subprocess.run(
            [str(BIN / "companion"), "sim", str(short_takeoff_arms_land(tmp)), "--seed", "11", "--speed", speed,
             "--log", str(log), "--no-live"],
            capture_output=True, text=True, timeout=600, cwd=tmp,
        )
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
    assert proc.returncode == 0, f"{name}: exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return log


def test_same_seed_same_bytes_at_any_speed_and_load(tmp_path: Path) -> None:
    a = payloads(fly(tmp_path, "max", "max", busy=False))
    b = payloads(fly(tmp_path, "busy", "8", busy=True))
    for topic in SIX:
        assert len(a[topic]) > 0, f"{topic}: nothing logged"
        assert len(a[topic]) == len(b[topic]), f"{topic}: {len(a[topic])} vs {len(b[topic])} messages"
        for i, (x, y) in enumerate(zip(a[topic], b[topic], strict=True)):
            assert x == y, f"{topic}: message {i} differs:\n{x!r}\n{y!r}"
    # every control step of the mission is one 10 ms tick after the previous one
    tasks = [orjson.loads(d) for _t, d in a["/tasks"]]
    for phase in {r["phase"] for r in tasks}:
        t = np.array([r["t"] for r in tasks if r["phase"] == phase])
        np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-9, err_msg=phase)
