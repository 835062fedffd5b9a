"""`companion mission preview`: a mission's IK on the kinematic model (companion.control.preview)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from companion.cli import app
from companion.control.preview import preview_mission
from companion.missions.loader import load_mission, load_mission_text

REPO = Path(__file__).resolve().parents[2]


def test_preview_of_the_movo_mission_matches_its_kinematic_claims() -> None:
    # 7.1 on the model: three safety tasks end on their thresholds, the global pose converges
    p = preview_mission(load_mission(REPO / "missions" / "movo_case1.yaml"))
    end = sorted(s.name for s in p.set_tasks if s.active_at_end)
    assert len(end) >= 3, end
    assert p.errors["global_pose"][1] < 1e-3
    assert p.steps == round(p.duration_s * 100)


def test_preview_counts_activations_and_holds() -> None:
    # the demo mission: the summary's bookkeeping is consistent
    text = (REPO / "missions" / "takeoff_arms_land.yaml").read_text()
    m = load_mission_text(text)
    p = preview_mission(m)
    for s in p.set_tasks:
        assert (s.activations == 0) == (s.first_s is None), s
        assert s.longest_s <= p.duration_s + 1e-9
        if s.activations:
            assert s.longest_s > 0
    assert set(p.errors) | set(p.values) == {t.name for t in m.tasks if t.type not in ("joint_limit", "virtual_wall")}


def test_cli_preview(tmp_path: Path) -> None:
    runner = CliRunner()
    r = runner.invoke(app, ["mission", "preview", str(REPO / "missions" / "aerial_case2.yaml")])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0].startswith("aerial_case2: the IK on the kinematic model")
    walls = [ln.split() for ln in lines if ln.strip().startswith("wall_between_arms_")]
    assert len(walls) == 2 and all(w[-1] == "active" and float(w[2]) >= 10.0 for w in walls), walls
    bad = tmp_path / "bad.yaml"
    bad.write_text(text := (REPO / "missions" / "aerial_case2.yaml").read_text().replace("gain: 2.5, priority: 2", "gain: -1, priority: 2", 1))
    assert "gain: -1" in text
    r = runner.invoke(app, ["mission", "preview", str(bad)])
    assert r.exit_code == 2
    assert f"{bad}:" in r.output and "must be greater than 0" in r.output


def test_preview_is_deterministic() -> None:
    m = load_mission(REPO / "missions" / "aerial_case2.yaml")
    a, b = preview_mission(m), preview_mission(m)
    assert a.set_tasks == b.set_tasks
    np.testing.assert_array_equal(np.array(list(a.errors.values())), np.array(list(b.errors.values())))
