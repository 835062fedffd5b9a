"""The control loop's /tasks rows (records.task_rows, static fields cached once per mission) are
exactly what records.task_records gives, field for field, step after step."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.control.ik import MissionIk
from companion.control.records import task_records, task_rows, task_statics
from companion.missions import load_mission

REPO = Path(__file__).resolve().parents[2]


def test_task_rows_equal_task_records_at_every_step() -> None:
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
        records = [r.__dict__ for r in task_records(sol, ik.hierarchy.tasks, types)]
        assert rows == records
        active_seen |= {r["name"] for r in rows if r["active"] and r["role"] == "safety"}
        x = ik.integrate(x, sol.zeta, 0.01)
    assert [r["name"] for r in rows] == [t.name for t in ik.hierarchy.tasks]
    assert {r["type"] for r in rows} >= {"joint_limit", "virtual_wall", "global_pose", "field_of_view"}
