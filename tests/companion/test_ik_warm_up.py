"""MissionIk's warm-up leaves nothing for the flight to pay: from a cold numba cache (a fresh
clone), after ``MissionIk(mission)`` no numba kernel compiles during 300 execute-like control
steps (IK step, safety margins, ``StepRecorder.record`` of /tasks and /tf into a flight log), and
the compile's cyclic garbage has been collected (else the next gen-2 collection, in flight, frees
~70k objects holding the GIL: ~0.25 s on an idle machine, far more on a loaded one).

Run in a subprocess with ``NUMBA_CACHE_DIR`` set to an empty directory: in this process the
kernels may already be compiled or loaded from the tree's cache. A second process then solves a
small hierarchy against the cache the first one filled: it loads every kernel from it (the cache
gains no file) and gets the exact answer. One cold compile serves both claims (a cold compile of
the kernels costs about 30 s of CPU). No wall-clock assertions.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
MISSION = REPO / "missions" / "aerial_case1.yaml"

SCRIPT = textwrap.dedent(
    """
    import gc, json, sys, tempfile
    from pathlib import Path

    import numpy as np
    from numba.core import event
    from numba.core.registry import CPUDispatcher

    from companion.control.ik import MissionIk
    from companion.missions import load_mission

    mission = load_mission(sys.argv[1])
    ik = MissionIk(mission)  # warms up
    garbage = gc.collect()  # cyclic garbage the warm-up left for a later (in-flight) collection

    from companion.control.records import safety_margins
    from companion.control.runner import StepRecorder
    from companion.flightlog import FlightLogWriter


    def signatures():
        out = {}
        for name, mod in list(sys.modules.items()):
            if not name.startswith("companion"):
                continue
            for value in list(vars(mod).values()):
                if isinstance(value, CPUDispatcher):
                    key = f"{value.py_func.__module__}.{value.py_func.__name__}"
                    out[key] = [str(s) for s in value.signatures]
        return out


    before = signatures()
    cfg = ik.config
    x = np.array(cfg.nominal_state(), dtype=float)
    for joint, value in mission.initial.joints.items():
        x[cfg.state_index(joint)] = value
    rng = np.random.default_rng(0)
    log = FlightLogWriter(Path(tempfile.mkdtemp()) / "warm.mcap", background_flush=False)
    rec = StepRecorder(log, ik)
    dt = 1.0 / mission.rates.control_hz


    def measured(x):  # as AerialRunner._state: a fresh concatenated x, measured roll/pitch rates
        rpy = [rng.normal(0.0, 0.02), rng.normal(0.0, 0.02), x[5]]
        xs = np.concatenate([x[0:3] + rng.normal(0.0, 1e-3, 3), rpy, x[6:10], x[10:14]])
        return xs, np.array([rng.normal(0.0, 0.1), rng.normal(0.0, 0.1)])


    with event.install_recorder("numba:compile") as compiled:
        ik.start_execution(measured(x)[0])
        t_exec = 0.0
        for k in range(300):
            xs, zeta_u = measured(x)
            sol = ik.step(t_exec, xs, zeta_u)
            margins = safety_margins(sol, ik.hierarchy.tasks)
            rec.record(k * dt, t_exec, "execute", sol, margins)
            x = ik.integrate(x, sol.zeta, dt)
            t_exec += dt
    log.close(success=True, reason="warm-up test", steps=rec.step, t=300 * dt)
    after = signatures()
    new = {k: [s for s in v if s not in before.get(k, [])] for k, v in after.items()}
    print(json.dumps({
        "compiles": [str(ev.data.get("dispatcher")) for _, ev in compiled.buffer if ev.is_start],
        "new_signatures": {k: v for k, v in new.items() if v},
        "dispatchers": len(after),
        "garbage_after_warm_up": garbage,
        "steps": rec.step,
    }))
    """
)


#: A second process: the solver on a two-task hierarchy, from the cache the first one filled.
SOLVER_SCRIPT = textwrap.dedent(
    """
    import numpy as np
    from companion.tpik import Agent, Hierarchy, MultiRobotSystem, SetBounds, Solver
    from companion.tpik._synthetic import LinearSetTask, LinearTask

    system = MultiRobotSystem([Agent("a", 3)], controlled=[0, 1])
    lim = LinearSetTask("lim", [1.0, 0.0, 0.0], bounds=SetBounds(-1.0, -0.9, 0.9, 1.0),
                        gain=2.0, value_agents=["a"])
    goal = LinearTask("goal", [[1.0, 1.0, 0.0]], desired=[5.0], value_agents=["a"])
    sol = Solver(Hierarchy(system, [lim, goal])).step(np.array([0.95, 0.0, 0.0]), [0.0])
    print(sol.active, np.round(sol.zeta, 6).tolist())
    """
)


def test_no_compilation_and_no_compile_garbage_after_warm_up(tmp_path: Path) -> None:
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop("NUMBA_DISABLE_JIT", None)
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(MISSION)],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert any(cache.rglob("*.nbi")), "the kernels were not compiled into the empty cache"
    assert out["steps"] == 300
    assert out["dispatchers"] >= 10, out  # the project's kernels were found
    assert out["compiles"] == [], f"numba compiled during the execute steps: {out}"
    assert out["new_signatures"] == {}, out
    # a cold compile leaves ~67k objects of cyclic garbage; the warm-up collects them
    assert out["garbage_after_warm_up"] < 5000, out

    # a second process loads the kernels from that cache (it adds no file) and solves exactly
    cached = sorted(p.relative_to(cache) for p in cache.rglob("*") if p.is_file())
    proc = subprocess.run([sys.executable, "-c", SOLVER_SCRIPT], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    # the active limit is driven to its safety threshold: rate 2 * (1.0 - 0.95) = 0.1 on x; the
    # goal's rate 1 * (5 - 0.95) = 4.05 = 0.1 + y_dot
    assert proc.stdout.strip() == "('lim',) [0.1, 3.95, 0.0]"
    assert sorted(p.relative_to(cache) for p in cache.rglob("*") if p.is_file()) == cached
