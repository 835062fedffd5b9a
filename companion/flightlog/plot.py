"""`companion log plot FILE --out DIR`: the paper's figures from a flight log (matplotlib, Agg).

In the manner of Fig. 3, 4, 7 and 10: end-effector paths (solid blue) against their references
(dashed red); joint positions with their limits (red), safety thresholds (dashed red) and
activation thresholds (dotted orange); set-based task values with the time each was active
shaded red; field-of-view misalignment, centre of mass and manipulability; pose errors.

Each ``fig_*`` function returns ``(figure, axes)`` or None when the log has nothing for it, so
tests can check what was drawn; :func:`plot_all` writes the PNGs. :func:`fig_paper` composes one
figure laid out as the paper's Fig. 3, 4, 7 or 10 (its caption's panels, in its order) and
:func:`paper_figures` writes them byte-reproducibly (`make figures`, docs/figures/).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from companion.flightlog.info import active_intervals, task_series  # noqa: E402
from companion.flightlog.reader import FlightLog  # noqa: E402

__all__ = [
    "plot_all",
    "fig_ee_paths",
    "fig_joints",
    "fig_set_tasks",
    "fig_optimization",
    "fig_pose_errors",
    "fig_paper",
    "paper_figures",
]

_EE_TYPES = ("global_pose", "arm_pose", "ee_position")
_POSE_TYPES = ("global_pose", "arm_pose", "relative_pose")
_SHADE = {"color": "red", "alpha": 0.15, "lw": 0}

FigAxes = tuple[Figure, list[Axes]]


def _dt(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def _shade(ax: Axes, s: dict[str, Any]) -> None:
    for a, b in active_intervals(s["t"], s["active"], _dt(s["t"])):
        ax.axvspan(a, b, **_SHADE)


def _hierarchy(log: FlightLog) -> dict[str, dict[str, Any]]:
    m = log.mission or {}
    return {e["name"]: e for e in m.get("hierarchy", []) or [] if isinstance(e, dict) and "name" in e}


def _thr_lines(ax: Axes, entry: dict[str, Any] | None) -> None:
    if not entry:
        return
    th = entry.get("thresholds") or {}
    for key, style in (
        ("lower_safety", {"color": "red", "ls": "--", "lw": 1}),
        ("upper_safety", {"color": "red", "ls": "--", "lw": 1}),
        ("lower_activation", {"color": "orange", "ls": ":", "lw": 1}),
        ("upper_activation", {"color": "orange", "ls": ":", "lw": 1}),
    ):
        if th.get(key) is not None:
            ax.axhline(float(th[key]), **style)
    rng = entry.get("joint_range")
    if rng:
        for v in rng:
            ax.axhline(float(v), color="red", lw=1.5)


def fig_ee_paths(log: FlightLog) -> FigAxes | None:
    """End-effector paths against their references (Fig. 3 left, Fig. 4 top)."""
    tasks = [s for s in task_series(log).values() if s["type"] in _EE_TYPES and s["value"].shape[1] >= 3]
    if not tasks:
        return None
    hier = _hierarchy(log)
    fig = plt.figure(figsize=(11, 4.2 * len(tasks)))
    axes: list[Axes] = []
    for i, s in enumerate(tasks):
        frame = hier.get(s["name"], {}).get("frame")
        fr = f" ({frame})" if frame else ""
        v, d, t = s["value"][:, :3], s["desired"][:, :3], s["t"]
        ax3 = fig.add_subplot(len(tasks), 2, 2 * i + 1, projection="3d")
        ax3.plot(v[:, 0], v[:, 1], v[:, 2], color="tab:blue", lw=1.5, label="actual")
        if d.shape[1] >= 3:
            ax3.plot(d[:, 0], d[:, 1], d[:, 2], color="red", ls="--", lw=1.2, label="desired")
        ax3.set_xlabel(f"x [m]{fr}")
        ax3.set_ylabel("y [m]")
        ax3.set_zlabel("z [m]")
        ax3.set_title(f"{s['name']} ({s['type']}): path")
        ax3.legend(loc="best", fontsize=8)
        ax = fig.add_subplot(len(tasks), 2, 2 * i + 2)
        for k, (axis, col) in enumerate(zip("xyz", ("tab:blue", "tab:green", "tab:purple"), strict=True)):
            ax.plot(t, v[:, k], color=col, lw=1.5, label=f"{axis}")
            if d.shape[1] >= 3:
                ax.plot(t, d[:, k], color=col, ls="--", lw=1, label=f"{axis} desired")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"position [m]{fr}")
        ax.set_title(f"{s['name']}: position (solid) and reference (dashed)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7, ncol=3)
        axes += [ax3, ax]
    fig.tight_layout()
    return fig, axes


def fig_joints(log: FlightLog) -> FigAxes | None:
    """Joint positions with limits and thresholds, active time shaded (Fig. 3 centre, Fig. 7)."""
    series = task_series(log)
    hier = _hierarchy(log)
    joints = [s for s in series.values() if s["type"] == "joint_limit"]
    if not joints:
        return None
    sides = {"left": [], "right": [], "other": []}
    for s in joints:
        joint = hier.get(s["name"], {}).get("joint", s["name"])
        side = "left" if joint.startswith("left") else "right" if joint.startswith("right") else "other"
        sides[side].append((joint, s))
    cols = [k for k in ("left", "right", "other") if sides[k]]
    nrow = max(len(sides[k]) for k in cols)
    fig, grid = plt.subplots(nrow, len(cols), figsize=(max(8.0, 6.0 * len(cols)), 2.3 * nrow + 0.6), squeeze=False, sharex=True)
    axes: list[Axes] = []
    for c, side in enumerate(cols):
        for r in range(nrow):
            ax = grid[r][c]
            if r >= len(sides[side]):
                ax.set_visible(False)
                continue
            joint, s = sides[side][r]
            _shade(ax, s)
            ax.plot(s["t"], s["value"][:, 0], color="tab:blue", lw=1.5)
            _thr_lines(ax, hier.get(s["name"]))
            ax.set_title(f"{joint}", fontsize=9)
            ax.set_ylabel("q [rad]")
            ax.grid(True, alpha=0.3)
            axes.append(ax)
        grid[nrow - 1][c].set_xlabel("time [s]")
    fig.suptitle(
        "joint positions [rad]: limits (red), safety (dashed red), activation (dotted orange);\n"
        "red background: joint-limit task active",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return fig, axes


def fig_set_tasks(log: FlightLog) -> FigAxes | None:
    """Other set-based tasks (virtual walls, eq. 23), one column per arm: value, thresholds, and
    the time each was active shaded red (Fig. 4 bottom centre, Fig. 7 and 10 bottom)."""
    hier = _hierarchy(log)
    sets = [
        s for s in task_series(log).values()
        if s["type"] != "joint_limit" and (s["type"] == "virtual_wall" or s["name"] in hier and "thresholds" in hier[s["name"]])
    ]
    if not sets:
        return None
    cols: dict[str, list[dict[str, Any]]] = {}
    for s in sets:
        arm = hier.get(s["name"], {}).get("arm")
        cols.setdefault(f"{arm} arm" if arm else "", []).append(s)
    names = sorted(cols, key=lambda k: (k == "", k))
    nrow = max(len(v) for v in cols.values())
    fig, grid = plt.subplots(nrow, len(names), figsize=(max(8.0, 6.0 * len(names)), 2.3 * nrow + 0.4),
                             squeeze=False, sharex=True)
    axes = []
    for c, key in enumerate(names):
        for r in range(nrow):
            ax = grid[r][c]
            if r >= len(cols[key]):
                ax.set_visible(False)
                continue
            s = cols[key][r]
            _shade(ax, s)
            ax.plot(s["t"], s["value"][:, 0], color="tab:blue", lw=1.5)
            _thr_lines(ax, hier.get(s["name"]))
            ax.set_title(f"{s['name']} ({s['type']})", fontsize=9)
            ax.set_ylabel("distance [m]" if s["type"] == "virtual_wall" else "value")
            ax.grid(True, alpha=0.3)
            axes.append(ax)
        grid[nrow - 1][c].set_xlabel("time [s]")
    fig.suptitle("set-based tasks: safety (dashed red), activation (dotted orange); red background: active",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig, axes


def fov_misalignment_deg(value: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """Angle (deg) between the camera axis (eq. 39) and the direction to the target (eq. 41)."""
    v = value[:, :3] / np.linalg.norm(value[:, :3], axis=1, keepdims=True)
    d = desired[:, :3] / np.linalg.norm(desired[:, :3], axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(v * d, axis=1), -1.0, 1.0)))


def fig_optimization(log: FlightLog) -> FigAxes | None:
    """Field of view, centre of mass, manipulability, base optimization (Fig. 3 right, Fig. 10)."""
    series = [s for s in task_series(log).values()
              if s["type"] in ("field_of_view", "center_of_mass", "manipulability", "base_optimization")]
    if not series:
        return None
    fig, grid = plt.subplots(len(series), 1, figsize=(8, 2.6 * len(series)), squeeze=False, sharex=True)
    axes = []
    for i, s in enumerate(series):
        ax = grid[i][0]
        t = s["t"]
        if s["type"] == "field_of_view":
            ax.plot(t, fov_misalignment_deg(s["value"], s["desired"]), color="tab:blue")
            ax.set_ylabel("misalignment [deg]")
        elif s["type"] == "center_of_mass":
            ax.plot(t, s["value"][:, 0], color="tab:blue")
            ax.set_ylabel("CoM offset [m]")
        elif s["type"] == "manipulability":
            ax.plot(t, s["value"][:, 0], color="tab:blue")
            ax.set_ylabel("manipulability [-]")
        else:
            ax.plot(t, np.linalg.norm(np.nan_to_num(s["error"]), axis=1), color="tab:blue")
            ax.set_ylabel("|error| [m, rad]")
        ax.set_title(f"{s['name']} ({s['type']})", fontsize=9)
        ax.grid(True, alpha=0.3)
        axes.append(ax)
    grid[-1][0].set_xlabel("time [s]")
    fig.tight_layout()
    return fig, axes


def fig_pose_errors(log: FlightLog) -> FigAxes | None:
    """Norms of the operational task errors; pose tasks split into position and orientation
    (the quaternion vector part, eq. 27 and 35) as in Fig. 7 and 10."""
    series = [s for s in task_series(log).values() if s["role"] == "operational"]
    if not series:
        return None
    fig, grid = plt.subplots(len(series), 1, figsize=(8, 2.6 * len(series)), squeeze=False, sharex=True)
    axes = []
    for i, s in enumerate(series):
        ax = grid[i][0]
        e = np.nan_to_num(s["error"])
        if s["type"] in _POSE_TYPES and e.shape[1] >= 6:
            ax.plot(s["t"], np.linalg.norm(e[:, :3], axis=1), color="tab:blue", label="position [m]")
            ax.plot(s["t"], np.linalg.norm(e[:, 3:6], axis=1), color="tab:orange", label="orientation [-]")
            ax.legend(loc="best", fontsize=8)
            ax.set_ylabel("|error|")
        else:
            unit = "[m]" if s["type"] == "ee_position" else "[-]"
            ax.plot(s["t"], np.linalg.norm(e, axis=1), color="tab:blue")
            ax.set_ylabel(f"|error| {unit}")
        ax.set_title(f"{s['name']} ({s['type']}) error", fontsize=9)
        ax.grid(True, alpha=0.3)
        axes.append(ax)
    grid[-1][0].set_xlabel("time [s]")
    fig.tight_layout()
    return fig, axes


FIGURES = {
    "ee_paths": fig_ee_paths,
    "joints": fig_joints,
    "set_tasks": fig_set_tasks,
    "optimization": fig_optimization,
    "pose_errors": fig_pose_errors,
}


def plot_all(log: FlightLog, out_dir: str | Path, *, dpi: int = 110) -> list[Path]:
    """Write every figure the log has data for as ``<stem>_<figure>.png``; the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = Path(log.path).stem
    written = []
    for name, fn in FIGURES.items():
        got = fn(log)
        if got is None:
            continue
        fig, _ = got
        path = out / f"{stem}_{name}.png"
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        written.append(path)
    return written


# --- The paper's figures: one composed figure per Fig. 3, 4, 7 and 10 -------------------------

PAPER_FIGURES = (3, 4, 7, 10)
#: Line colours of the task values: red is kept for the thresholds and the activity shading.
_NOT_RED = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
            "tab:olive", "tab:cyan")
_PAPER_CAPTIONS = {
    3: "Fig. 3 counterpart (aerial case 1, sec. 6.4): left end-effector path; right arm joints; "
       "field of view, centre of mass, manipulability",
    4: "Fig. 4 counterpart (aerial case 2, sec. 6.5): both end-effector paths; right and left arm joints; "
       "distance to the wall between the arms; centre of mass and manipulability",
    7: "Fig. 7 counterpart (Movo case 1, sec. 7.1): global and relative pose errors; arm joints; "
       "virtual-wall distances in the arm base frames",
    10: "Fig. 10 counterpart (Movo case 2, sec. 7.2): as Fig. 7 plus the base optimization error",
}


def _safety_lines(ax: Axes, entry: dict[str, Any] | None) -> None:
    """The safety thresholds of a set-based task (eq. 19-21, ``lower_safety``/``upper_safety``)
    as solid red horizontal lines: the paper's "limits (red lines)"."""
    th = (entry or {}).get("thresholds") or {}
    for key in ("lower_safety", "upper_safety"):
        if th.get(key) is not None:
            ax.axhline(float(th[key]), color="red", lw=1.2)


def _shade_any(ax: Axes, series: list[dict[str, Any]]) -> None:
    """Red background while any of ``series`` (set-based tasks, same /tasks time base) is active."""
    if not series:
        return
    t = series[0]["t"]
    active = np.zeros(len(t), dtype=bool)
    for s in series:
        active |= s["active"]
    for a, b in active_intervals(t, active, _dt(t)):
        ax.axvspan(a, b, **_SHADE)


def _no_data(ax: Axes, title: str) -> None:
    text = getattr(ax, "text2D", ax.text)  # a 3-D axes places 2-D text with text2D
    text(0.5, 0.5, "not in this log", ha="center", va="center", transform=ax.transAxes, fontsize=8)
    ax.set_title(title, fontsize=9)


def _truth_path(log: FlightLog, s: dict[str, Any] | None) -> np.ndarray | None:
    """The real path of the end effector of task ``s`` (``/truth`` through the model; aerial
    logs only), over the task's time span, in the task's frame: the world for a global pose, the
    arm base frame for an arm-frame task."""
    if s is None or s.get("type") not in ("global_pose", "ee_position", "arm_pose") or not log.topic("/truth").messages:
        return None
    side = "left" if s["name"].startswith("left") else "right" if s["name"].startswith("right") else None
    if side is None:
        return None
    from companion.flightlog.truth import truth_end_effector

    ee = truth_end_effector(log, side)
    t = s["t"]
    w = (ee.t_s >= t[0]) & (ee.t_s <= t[-1]) if t.size else np.zeros(ee.t_s.shape, dtype=bool)
    if not np.any(w):
        return None
    return (ee.position_world_nwu if s["type"] == "global_pose" else ee.position_base)[w]


def _panel_path(ax3: Axes, s: dict[str, Any] | None, title: str, truth: np.ndarray | None = None) -> None:
    """End-effector path: the IK's solid blue, desired dashed red (Fig. 3 left, Fig. 4 top);
    where the simulated robot really put it (``/truth``) thin green, when the log has it."""
    if s is None or s["value"].shape[1] < 3:
        _no_data(ax3, title)
        return
    v, d = s["value"][:, :3], s["desired"][:, :3]
    ax3.plot(v[:, 0], v[:, 1], v[:, 2], color="tab:blue", lw=1.5, label="actual (IK)")
    if d.shape[1] >= 3:
        ax3.plot(d[:, 0], d[:, 1], d[:, 2], color="red", ls="--", lw=1.2, label="desired")
    if truth is not None:
        ax3.plot(truth[:, 0], truth[:, 1], truth[:, 2], color="tab:green", lw=0.8, label="real (/truth)")
    ax3.set_xlabel("x [m]", fontsize=8)
    ax3.set_ylabel("y [m]", fontsize=8)
    ax3.set_zlabel("z [m]", fontsize=8)
    ax3.tick_params(labelsize=7)
    ax3.set_title(title, fontsize=9)
    ax3.legend(loc="upper left", fontsize=7)


def _panel_sets(ax: Axes, series: list[dict[str, Any]], hier: dict[str, dict[str, Any]], title: str,
                ylabel: str) -> None:
    """Set-based task values (joint positions, eq. 19; wall distances, eq. 23) in one panel, their
    safety thresholds red, red background while any of them is active."""
    if not series:
        _no_data(ax, title)
        return
    _shade_any(ax, series)
    for i, s in enumerate(series):
        label = hier.get(s["name"], {}).get("joint", s["name"])
        ax.plot(s["t"], s["value"][:, 0], color=_NOT_RED[i % len(_NOT_RED)], lw=1.3, label=label)
    for s in series:
        _safety_lines(ax, hier.get(s["name"]))
    ax.set_title(title, fontsize=9)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=6, ncol=2)


def _panel_pose_error(ax: Axes, s: dict[str, Any] | None, title: str) -> None:
    """Pose task error norms: position [m] and quaternion vector part [-] (eq. 27, 35)."""
    if s is None:
        _no_data(ax, title)
        return
    e = np.nan_to_num(s["error"])
    ax.plot(s["t"], np.linalg.norm(e[:, :3], axis=1), color="tab:blue", label="position [m]")
    if e.shape[1] >= 6:
        ax.plot(s["t"], np.linalg.norm(e[:, 3:6], axis=1), color="tab:orange", label="quaternion [-]")
    ax.set_title(title, fontsize=9)
    ax.set_ylabel("|error|", fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)


def _panel_scalar(ax: Axes, s: dict[str, Any] | None, title: str, ylabel: str) -> None:
    """One optimization / operational quantity against time (Fig. 3 right, Fig. 4 bottom right)."""
    if s is None:
        _no_data(ax, title)
        return
    t = s["t"]
    if s["type"] == "field_of_view":
        y = fov_misalignment_deg(s["value"], s["desired"])
    elif s["type"] == "base_optimization":
        y = np.linalg.norm(np.nan_to_num(s["error"]), axis=1)
    else:
        y = s["value"][:, 0]
    ax.plot(t, y, color="tab:blue", lw=1.3)
    ax.set_title(title, fontsize=9)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.grid(True, alpha=0.3)


def _pick(series: dict[str, dict[str, Any]], hier: dict[str, dict[str, Any]], types: tuple[str, ...],
          side: str | None = None, name_has: str = "") -> list[dict[str, Any]]:
    """Series of the given task types (log order), optionally of one arm (``arm`` or joint prefix)."""
    out = []
    for s in series.values():
        if s["type"] not in types or name_has not in s["name"]:
            continue
        if side is not None:
            e = hier.get(s["name"], {})
            arm = e.get("arm") or str(e.get("joint", s["name"])).split("_")[0]
            if arm != side:
                continue
        out.append(s)
    return out


def _first(lst: list[dict[str, Any]]) -> dict[str, Any] | None:
    return lst[0] if lst else None


def fig_paper(log: FlightLog, number: int) -> FigAxes:
    """One figure laid out as the paper's Fig. ``number`` (3, 4, 7 or 10), panels in the order
    the caption lists them; red background while a set-based task of the panel is active, safety
    thresholds as red lines. Returns ``(figure, axes)``, axes in caption order."""
    if number not in PAPER_FIGURES:
        raise ValueError(f"the paper's figures are {PAPER_FIGURES}, not {number}")
    series, hier = task_series(log), _hierarchy(log)
    ee = _pick(series, hier, _EE_TYPES)
    left_ee = _first([s for s in ee if s["name"].startswith("left")] or ee)
    right_ee = _first([s for s in ee if s["name"].startswith("right")])
    one = lambda typ: _first(_pick(series, hier, (typ,)))  # noqa: E731
    axes: list[Axes] = []
    if number == 3:
        # Left: left end-effector path; centre: right arm joints; right: FoV, CoM, manipulability.
        fig = plt.figure(figsize=(15, 5.2))
        gs = fig.add_gridspec(3, 3)
        axes.append(fig.add_subplot(gs[:, 0], projection="3d"))
        _panel_path(axes[-1], left_ee, "left end-effector path", _truth_path(log, left_ee))
        axes.append(fig.add_subplot(gs[:, 1]))
        _panel_sets(axes[-1], _pick(series, hier, ("joint_limit",), "right"), hier,
                    "right arm joint positions, limits (red)", "q [rad]")
        for r, (typ, title, unit) in enumerate((
            ("field_of_view", "field of view misalignment", "[deg]"),
            ("center_of_mass", "centre of mass offset", "[m]"),
            ("manipulability", "manipulability (left arm)", "[-]"),
        )):
            axes.append(fig.add_subplot(gs[r, 2]))
            _panel_scalar(axes[-1], one(typ), title, unit)
        axes[-1].set_xlabel("time [s]")
        axes[1].set_xlabel("time [s]")
    elif number == 4:
        # Top: left path, right path, right arm joints; bottom: left arm joints, wall between
        # the arms, centre of mass and manipulability.
        fig = plt.figure(figsize=(15, 9))
        gs = fig.add_gridspec(4, 3)
        axes.append(fig.add_subplot(gs[0:2, 0], projection="3d"))
        _panel_path(axes[-1], left_ee, "left end-effector path (world)", _truth_path(log, left_ee))
        axes.append(fig.add_subplot(gs[0:2, 1], projection="3d"))
        _panel_path(axes[-1], right_ee, "right end-effector path (its arm base frame)", _truth_path(log, right_ee))
        axes.append(fig.add_subplot(gs[0:2, 2]))
        _panel_sets(axes[-1], _pick(series, hier, ("joint_limit",), "right"), hier,
                    "right arm joint positions, limits (red)", "q [rad]")
        axes.append(fig.add_subplot(gs[2:4, 0]))
        _panel_sets(axes[-1], _pick(series, hier, ("joint_limit",), "left"), hier,
                    "left arm joint positions, limits (red)", "q [rad]")
        axes.append(fig.add_subplot(gs[2:4, 1]))
        _panel_sets(axes[-1], _pick(series, hier, ("virtual_wall",), name_has="between"), hier,
                    "end-effector distance to the wall between the arms, minimum (red)", "distance [m]")
        axes.append(fig.add_subplot(gs[2, 2]))
        _panel_scalar(axes[-1], one("center_of_mass"), "centre of mass offset", "[m]")
        axes.append(fig.add_subplot(gs[3, 2]))
        _panel_scalar(axes[-1], one("manipulability"), "manipulability (left arm)", "[-]")
        for ax in axes[3:5] + axes[-1:]:
            ax.set_xlabel("time [s]")
    else:
        # Top-left to bottom-right: global pose error, relative pose error, left / right arm
        # joints, left / right arm walls; Fig. 10 adds the optimization task error.
        rows = 4 if number == 10 else 3
        fig, grid = plt.subplots(rows, 2, figsize=(13, 3.3 * rows), squeeze=False)
        _panel_pose_error(grid[0][0], one("global_pose"), "global pose error")
        _panel_pose_error(grid[0][1], one("relative_pose"), "relative pose error")
        for c, side in enumerate(("left", "right")):
            _panel_sets(grid[1][c], _pick(series, hier, ("joint_limit",), side), hier,
                        f"{side} arm joint positions, safety thresholds (red)", "q [rad]")
            _panel_sets(grid[2][c], _pick(series, hier, ("virtual_wall",), side), hier,
                        f"{side} end-effector distance to its walls (base frame), thresholds (red)",
                        "distance [m]")
        axes = [grid[r][c] for r in range(3) for c in range(2)]
        if number == 10:
            gs = grid[3][0].get_gridspec()
            grid[3][0].remove()
            grid[3][1].remove()
            axes.append(fig.add_subplot(gs[3, :]))
            _panel_scalar(axes[-1], one("base_optimization"), "optimization task error (base)", "|error|")
        for ax in axes[-2:] if number == 7 else axes[-1:]:
            ax.set_xlabel("time [s]")
    fig.suptitle(_PAPER_CAPTIONS[number] + "; red background: a set-based task active", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig, axes


def paper_figures(logs: dict[int, FlightLog], out_dir: str | Path, *, dpi: int = 100) -> list[Path]:
    """Write ``fig<N>.png`` for each paper figure number N in ``logs`` (the log of its
    experiment); fixed dpi and no software/time metadata, so the same logs give the same bytes."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for number in sorted(logs):
        fig, _ = fig_paper(logs[number], number)
        path = out / f"fig{number}.png"
        fig.savefig(path, dpi=dpi, metadata={"Software": None})
        plt.close(fig)
        written.append(path)
    return written
