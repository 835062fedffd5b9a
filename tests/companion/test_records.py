"""The control loop's /tasks rows (records.task_rows, static fields cached once per mission) say,
field for field and step after step, what each task is and what the solution gives for it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.control.ik import MissionIk
from companion.control.records import task_rows, task_statics
from companion.missions import load_mission

REPO = Path(__file__).resolve().parents[2]


def test_task_rows_are_the_tasks_and_their_results_at_every_step() -> None:
    mission = load_mission(REPO / "missions" / "aerial_case1.yaml")
    ik = MissionIk(mission)
    types = {t.name: t.type for t in mission.tasks}
    statics = task_statics(ik.hierarchy.tasks, types)
    cfg = ik.config
    x = np.array(cfg.nominal_state(), dtype=float)
    for joint, value in mission.initial.joints.items():
        x[cfg.state_index(joint)] = value
    ik.start_execution(x)
    rng = np.random.default_rng(3)
    active_seen = set()
    for k in range(200):
        sol = ik.step(0.01 * k, x, rng.normal(0.0, 0.05, 2))
        rows = task_rows(sol, statics)
        results = sol.tasks
        expected = [{"name": t.name, "type": types.get(t.name, type(t).__name__), "role": t.role.name.lower(),
                     "cooperation": t.cooperation.name.lower(), "priority": int(t.priority),
                     "value": results[t.name].value.tolist(), "desired": results[t.name].desired.tolist(),
                     "error": results[t.name].error.tolist(), "active": bool(results[t.name].active)}
                    for t in ik.hierarchy.tasks]
        assert rows == expected
        active_seen |= {r["name"] for r in rows if r["active"] and r["role"] == "safety"}
        x = ik.integrate(x, sol.zeta, 0.01)
    assert [r["name"] for r in rows] == [t.name for t in ik.hierarchy.tasks]
    assert {r["type"] for r in rows} >= {"joint_limit", "virtual_wall", "global_pose", "field_of_view"}
