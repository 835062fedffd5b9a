"""`companion log info|plot|export` through CliRunner and as a subprocess: figures drawn from the
log's data, CSV values and time windows exact, damaged logs give a warning and what was recovered,
never a traceback."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from companion.cli import app
from companion.flightlog import read_log
from companion.flightlog.export import flatten
from companion.flightlog.info import active_intervals
from companion.flightlog.plot import (
    fig_ee_paths,
    fig_joints,
    fig_optimization,
    fig_pose_errors,
    fig_set_tasks,
    fov_misalignment_deg,
)
from tests.companion.test_flightlog_fixture import DT, STEPS, UPPER_SAFETY, make_log

EXE = str(Path(sys.executable).parent / "companion")


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("cli") / "synth.mcap"
    return path, make_log(path)


def test_info_command(synth: tuple[Path, dict]) -> None:
    path, truth = synth
    r = CliRunner().invoke(app, ["log", "info", str(path)])
    assert r.exit_code == 0, r.output
    out = r.output
    assert "complete" in out and "mission: takeoff_arms_land on aerial_dual_arm" in out
    assert "/tasks                     1000    100.00      0.010     0" in out
    assert "failsafe mocap_lost" in out
    k = int(np.argmax(truth["q"]))
    assert f"smallest safety margin: left_elbow_pitch_limit {UPPER_SAFETY - truth['q'][k]:.4f}" in out
    r = CliRunner().invoke(app, ["log", "info", str(path), "--json"])
    d = json.loads(r.output)
    assert {t["topic"]: t["count"] for t in d["topics"]}["/state/joints"] == STEPS


def test_plot_figures_show_the_logged_data(synth: tuple[Path, dict], tmp_path: Path) -> None:
    path, truth = synth
    log = read_log(path)
    fig, axes = fig_joints(log)
    ax = axes[0]
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), truth["q"])
    hlines = sorted(float(line.get_ydata()[0]) for line in ax.lines[1:])
    np.testing.assert_allclose(hlines, sorted([-2.23, 2.23, -2.13, 2.13, -2.356194, 2.356194]))
    spans = active_intervals(truth["t"], truth["active"], DT)
    assert len(ax.patches) == len(spans) == 3  # red shading: one patch per activation
    fig, axes = fig_ee_paths(log)
    xs, ys, zs = axes[0].lines[0].get_data_3d()
    np.testing.assert_array_equal(np.stack([xs, ys, zs], axis=1), truth["value"])
    np.testing.assert_array_equal(axes[1].lines[1].get_ydata(), truth["desired"][:, 0])  # x reference, dashed
    assert axes[1].lines[1].get_linestyle() == "--"
    assert axes[1].get_xlabel() == "time [s]" and axes[1].get_ylabel() == "position [m] (left_arm_base)"
    fig, axes = fig_set_tasks(log)
    assert [a.get_title() for a in axes] == ["wall (virtual_wall)"] and axes[0].get_ylabel() == "distance [m]"
    np.testing.assert_array_equal(axes[0].lines[0].get_ydata(), truth["wall"])
    assert len(axes[0].patches) == len(active_intervals(truth["t"], truth["wall_active"], DT)) == 2
    (a, b) = (axes[0].patches[0].get_x(), axes[0].patches[0].get_x() + axes[0].patches[0].get_width())
    first = np.flatnonzero(truth["wall_active"])
    np.testing.assert_allclose([a, b], [truth["t"][first[0]], truth["t"][first[0]] + DT * np.sum(
        truth["wall_active"][first[0]:first[0] + np.argmin(truth["wall_active"][first[0]:])])], atol=1e-9)
    fig, axes = fig_optimization(log)
    fov = np.degrees(np.arccos(np.clip(truth["cam"][:, 0], -1, 1)))
    np.testing.assert_allclose(axes[0].lines[0].get_ydata(), fov, atol=1e-9)
    np.testing.assert_allclose(fov_misalignment_deg(np.array([[0, 1.0, 0]]), np.array([[1.0, 0, 0]])), [90.0])
    np.testing.assert_array_equal(axes[1].lines[0].get_ydata(), truth["com"])
    assert axes[1].get_ylabel() == "CoM offset [m]"
    np.testing.assert_array_equal(axes[2].lines[0].get_ydata(), truth["man"])
    fig, axes = fig_pose_errors(log)
    names = [a.get_title() for a in axes]
    i = next(j for j, n in enumerate(names) if n.startswith("left_ee_path"))
    np.testing.assert_allclose(axes[i].lines[0].get_ydata(), np.linalg.norm(truth["err"], axis=1), rtol=1e-12)
    r = CliRunner().invoke(app, ["log", "plot", str(path), "--out", str(tmp_path / "png")])
    assert r.exit_code == 0, r.output
    pngs = sorted(p.name for p in (tmp_path / "png").glob("*.png"))
    assert pngs == ["synth_ee_paths.png", "synth_joints.png", "synth_optimization.png", "synth_pose_errors.png",
                    "synth_set_tasks.png"]
    for p in (tmp_path / "png").glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def _middle_of_a_chunk(data: bytes, after: int) -> int:
    """Offset of the middle of the first chunk record that starts after ``after``."""
    p = 8
    while p < len(data):
        op, length = data[p], int.from_bytes(data[p + 1 : p + 9], "little")
        if op == 6 and p > after:
            return p + 9 + length // 2
        p += 9 + length
    raise AssertionError("no chunk found")


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_export_csv_values_and_window(synth: tuple[Path, dict], tmp_path: Path) -> None:
    path, truth = synth
    out = tmp_path / "csv"
    r = CliRunner().invoke(app, ["log", "export", str(path), "--out", str(out), "--topics", "/tasks,state/joints",
                                 "--start", "1.5", "--end", "2.5"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == ["synth_state_joints.csv", "synth_tasks.csv"]
    rows = _rows(out / "synth_tasks.csv")
    steps = [int(r["step"]) for r in rows]
    assert steps == list(range(150, 251))  # 1.5 <= t <= 2.5 s
    np.testing.assert_array_equal([float(r["tasks.left_elbow_pitch_limit.value[0]"]) for r in rows], truth["q"][150:251])
    np.testing.assert_array_equal(
        [[float(r[f"tasks.left_ee_path.error[{i}]"]) for i in range(3)] for r in rows], truth["err"][150:251]
    )
    assert [r["tasks.left_elbow_pitch_limit.active"] for r in rows] == [str(int(a)) for a in truth["active"][150:251]]
    assert [r["phase"] for r in rows][49:52] == ["takeoff", "execute", "execute"]
    np.testing.assert_allclose([float(r["log_time_s"]) for r in rows], truth["t"][150:251], atol=1e-9)
    j = _rows(out / "synth_state_joints.csv")
    assert list(j[0])[:4] == ["log_time_s", "sequence", "t", "left.position[0]"]
    np.testing.assert_array_equal([float(r["left.position[3]"]) for r in j], truth["q"][150:251])
    # every topic when none is named; the mission text is left out of /mission
    r = CliRunner().invoke(app, ["log", "export", str(path), "--out", str(tmp_path / "all")])
    assert r.exit_code == 0
    assert len(list((tmp_path / "all").glob("*.csv"))) == 10
    m = _rows(tmp_path / "all" / "synth_mission.csv")
    assert "text" not in m[0] and m[0]["name"] == "takeoff_arms_land"
    tf = _rows(tmp_path / "all" / "synth_tf.csv")
    assert list(tf[0])[2:] == ["timestamp.sec", "timestamp.nsec", "parent_frame_id", "child_frame_id", "translation.x",
                               "translation.y", "translation.z", "rotation.x", "rotation.y", "rotation.z", "rotation.w"]


def test_flatten_rules() -> None:
    assert flatten({"a": {"b": [1, 2]}, "c": True, "tasks": [{"name": "x", "v": [3.5]}]}) == {
        "a.b[0]": 1, "a.b[1]": 2, "c": 1, "tasks.x.v[0]": 3.5,
    }


def test_export_bad_options(synth: tuple[Path, dict], tmp_path: Path) -> None:
    path, _ = synth
    r = CliRunner().invoke(app, ["log", "export", str(path), "--out", str(tmp_path), "--topics", "/nope"])
    assert r.exit_code == 2 and "unknown topic(s) /nope; topics in this log: /events" in r.output
    r = CliRunner().invoke(app, ["log", "export", str(path), "--out", str(tmp_path), "--start", "3", "--end", "2"])
    assert r.exit_code == 2 and "--end (2.0) must not be before --start (3.0)" in r.output


def test_export_out_is_required_and_csv_is_a_deprecated_alias(synth: tuple[Path, dict], tmp_path: Path) -> None:
    path, _ = synth
    from companion.flightlog.cli import CSV_DEPRECATED

    r = CliRunner().invoke(app, ["log", "export", str(path), "-o", str(tmp_path / "short"), "--topics", "/tasks"])
    assert r.exit_code == 0, r.output
    assert [p.name for p in (tmp_path / "short").iterdir()] == ["synth_tasks.csv"]
    assert "deprecated" not in r.stderr
    # the old --csv still works, with a one-line notice on stderr (not on stdout)
    r = CliRunner().invoke(app, ["log", "export", str(path), "--csv", str(tmp_path / "old"), "--topics", "/tasks"])
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines() == [CSV_DEPRECATED]
    assert CSV_DEPRECATED == "warning: `companion log export --csv DIR` is deprecated, use --out DIR"
    assert "deprecated" not in r.stdout and r.stdout.startswith("wrote ")
    assert (tmp_path / "old" / "synth_tasks.csv").read_bytes() == (tmp_path / "short" / "synth_tasks.csv").read_bytes()
    # both naming the same directory is fine; two different ones is a usage error
    r = CliRunner().invoke(app, ["log", "export", str(path), "--csv", str(tmp_path / "old"), "--out", str(tmp_path / "old"),
                                 "--topics", "/tasks"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["log", "export", str(path), "--csv", str(tmp_path / "a"), "--out", str(tmp_path / "b")])
    assert r.exit_code == 2 and "give --out only" in r.stderr
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    # neither: exit 2 naming --out, as typer does for a missing required option
    r = CliRunner().invoke(app, ["log", "export", str(path)])
    assert r.exit_code == 2 and "Missing option '--out'" in r.stderr
    # --out is in the help, --csv is not
    r = CliRunner().invoke(app, ["log", "export", "--help"])
    assert r.exit_code == 0 and "--out" in r.output and "--csv" not in r.output


def test_damaged_logs_through_the_cli_subprocess(synth: tuple[Path, dict], tmp_path: Path) -> None:
    path, truth = synth
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    r = subprocess.run([EXE, "log", "info", str(cut)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    assert "warning:" in r.stderr and "cut short" in r.stderr
    assert "CUT SHORT" in r.stdout
    n = int(next(line.split()[1] for line in r.stdout.splitlines() if line.startswith("/tasks ")))
    assert 0 < n < STEPS
    runner = CliRunner()
    r = runner.invoke(app, ["log", "export", str(cut), "--out", str(tmp_path / "c"), "--topics", "/tasks"])
    assert r.exit_code == 0 and r.exception is None and "cut short" in r.output
    rows = _rows(tmp_path / "c" / "cut_tasks.csv")
    assert len(rows) == n and [int(x["step"]) for x in rows] == list(range(n))
    r = runner.invoke(app, ["log", "plot", str(cut), "--out", str(tmp_path / "p")])
    assert r.exit_code == 0 and r.exception is None
    assert len(list((tmp_path / "p").glob("*.png"))) == 5
    corrupt = tmp_path / "corrupt.mcap"
    b = bytearray(data)
    mid = _middle_of_a_chunk(data, len(data) // 3)
    b[mid : mid + 100] = b"\xff" * 100
    corrupt.write_bytes(bytes(b))
    r = runner.invoke(app, ["log", "info", str(corrupt)])
    assert r.exit_code == 0 and r.exception is None and "lost" in r.output and "complete" in r.output
    junk = tmp_path / "junk.mcap"
    junk.write_text("this is not a log\n")
    r = subprocess.run([EXE, "log", "info", str(junk)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "error:" in r.stderr and "not an MCAP file" in r.stderr and "Traceback" not in r.stderr


def test_messages_of_the_wrong_shape_give_no_traceback(tmp_path: Path) -> None:
    from companion.flightlog import FlightLogWriter

    path = tmp_path / "odd.mcap"
    w = FlightLogWriter(path, background_flush=False)
    w.write("/tasks", 0.0, {"t": 0.0, "step": 0, "phase": "x", "tasks": [{"name": "a", "type": "joint_limit",
                                                                          "value": "oops", "active": "?"}]})
    w.write("/tasks", 0.01, {"t": 0.01, "step": 1, "phase": "x", "tasks": [{"name": "a", "value": [1.0, True]}]})
    w.close()
    for cmd in (["info"], ["plot", "--out", str(tmp_path / "p")], ["export", "--out", str(tmp_path / "c")]):
        r = CliRunner().invoke(app, ["log", cmd[0], str(path), *cmd[1:]])
        # either it copes (NaN for the odd values) or it says why; never an exception
        assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
        assert r.exit_code in (0, 1), r.output
    r = CliRunner().invoke(app, ["log", "info", str(path)])
    assert r.exit_code == 0 and "joint_limit" in r.output
