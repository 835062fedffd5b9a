"""fig_paper / paper_figures (issue 13 item 4): Fig. 3, 4, 7 and 10 laid out as the paper's, drawn
from small synthetic logs written with the real writer under the paper missions' hierarchies (no
flight): panel count per figure, red shading exactly over the active intervals, safety thresholds
as red lines, and identical PNG bytes when written twice."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from matplotlib.colors import to_rgba

from companion.flightlog import FlightLogWriter, TaskRecord, read_log
from companion.flightlog.info import active_intervals
from companion.flightlog.plot import PAPER_FIGURES, fig_paper, paper_figures
from companion.missions import load_mission

REPO = Path(__file__).resolve().parents[2]
MISSIONS = {3: "aerial_case1", 4: "aerial_case2", 7: "movo_case1", 10: "movo_case2"}
PANELS = {3: 5, 4: 7, 7: 6, 10: 7}
DT = 0.01
STEPS = 600


def _series(k: int) -> tuple[np.ndarray, np.ndarray]:
    """A value oscillating through an activation band, and its active mask (phase by task k)."""
    t = np.arange(STEPS) * DT
    x = np.sin(2 * np.pi * t / 2.0 + 0.7 * k)
    return x, x > 0.6


def make_paper_log(path: Path, number: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """A log of the mission of Fig. ``number`` whose set-based tasks oscillate (active above 0.6);
    the other tasks carry smooth values. Returns the set-based series by task name."""
    file = REPO / "missions" / f"{MISSIONS[number]}.yaml"
    mission = load_mission(file)
    entries = yaml.safe_load(file.read_text())["tasks"]
    w = FlightLogWriter(path, background_flush=False, wall_clock=lambda: 0.0)
    w.write_mission(mission, file.read_text(), file=f"missions/{file.name}")
    truth: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for i, e in enumerate(entries):
        if e["type"] in ("joint_limit", "virtual_wall"):
            truth[e["name"]] = _series(i)
    for k in range(STEPS):
        tk = k * DT
        recs = []
        for e in entries:
            name, typ = e["name"], e["type"]
            if name in truth:
                x, a = truth[name]
                recs.append(TaskRecord(name, typ, "safety", "none", 1, [x[k]], [x[k]], [0.0], bool(a[k])))
            elif typ in ("global_pose", "relative_pose", "ee_position"):
                v = [0.1 * np.sin(tk), 0.05 * tk, -0.4, 0.0, 0.0, 0.0]
                recs.append(TaskRecord(name, typ, "operational", "none", 2, v, v, [0.01 * np.exp(-tk)] * 6))
            elif typ == "field_of_view":
                recs.append(TaskRecord(name, typ, "operational", "loose", 2, [np.cos(tk), np.sin(tk), 0.0],
                                       [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
            else:
                recs.append(TaskRecord(name, typ, "optimization", "tight", 3, [np.exp(-tk)], [0.0], [-np.exp(-tk)]))
        w.tasks(tk, k, "execute", recs)
    w.close(success=True, reason="mission complete", steps=STEPS, t=(STEPS - 1) * DT)
    return truth


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[object, dict]]:
    d = tmp_path_factory.mktemp("paper_figs")
    out = {}
    for n in PAPER_FIGURES:
        truth = make_paper_log(d / f"fig{n}.mcap", n)
        out[n] = (read_log(d / f"fig{n}.mcap"), truth)
    return out


def _spans(ax) -> list[tuple[float, float]]:
    out = []
    for p in ax.patches:
        x = p.get_x()
        out.append((x, x + p.get_width()))
    return out


@pytest.mark.parametrize("number", PAPER_FIGURES)
def test_panels_shading_and_red_thresholds(logs: dict, number: int) -> None:
    log, truth = logs[number]
    fig, axes = fig_paper(log, number)
    assert len(axes) == PANELS[number]
    hier = {e["name"]: e for e in log.mission["hierarchy"]}
    t = np.arange(STEPS) * DT
    checked = 0
    for ax in axes:
        names = [ln.get_label() for ln in ax.lines if not ln.get_label().startswith("_")]
        tasks = [n for n in truth if hier[n].get("joint", n) in names]
        if not tasks:
            continue
        active = np.zeros(STEPS, dtype=bool)
        for n in tasks:
            active |= truth[n][1]
        np.testing.assert_allclose(_spans(ax), active_intervals(t, active, DT), atol=1e-9)
        assert all(to_rgba(p.get_facecolor())[:3] == (1.0, 0.0, 0.0) for p in ax.patches)
        # every safety threshold of the panel's tasks is a red horizontal line
        red = sorted({round(float(ln.get_ydata()[0]), 6) for ln in ax.lines
                      if to_rgba(ln.get_color())[:3] == (1.0, 0.0, 0.0) and len(set(ln.get_ydata())) == 1})
        want = sorted({round(float(hier[n]["thresholds"][k]), 6) for n in tasks
                       for k in ("lower_safety", "upper_safety") if hier[n]["thresholds"].get(k) is not None})
        assert red == want
        for n in tasks:
            label = hier[n].get("joint", n)
            line = next(ln for ln in ax.lines if ln.get_label() == label)
            np.testing.assert_array_equal(line.get_ydata(), truth[n][0])
        checked += 1
    assert checked >= {3: 1, 4: 3, 7: 4, 10: 4}[number]


def test_fig_paper_rejects_other_numbers(logs: dict) -> None:
    with pytest.raises(ValueError):
        fig_paper(logs[3][0], 5)


@pytest.mark.slow
def test_paper_figures_write_the_same_bytes_twice(logs: dict, tmp_path: Path) -> None:
    sel = {n: logs[n][0] for n in PAPER_FIGURES}
    a = paper_figures(sel, tmp_path / "a")
    b = paper_figures(sel, tmp_path / "b")
    assert [p.name for p in a] == ["fig3.png", "fig4.png", "fig7.png", "fig10.png"] == [p.name for p in b]
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert pa.read_bytes() == pb.read_bytes()
