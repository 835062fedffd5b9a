"""`companion log info`: what a flight log holds, in numbers.

:func:`log_info` computes a :class:`LogInfo` (also as JSON with ``--json``); :func:`format_info`
renders it for a terminal. Times are log times (s, the sim clock when there was one).
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from companion.flightlog.reader import FlightLog

__all__ = [
    "LogInfo",
    "TopicStats",
    "TaskStats",
    "log_info",
    "format_info",
    "task_series",
    "active_intervals",
    "safety_margin",
    "truth_joint_series",
    "judge_success",
]


@dataclass
class TopicStats:
    topic: str
    count: int
    first_s: float
    last_s: float
    rate_hz: float
    max_gap_s: float
    gaps: int  # intervals longer than 3 times the median period


@dataclass
class TaskStats:
    name: str
    type: str
    role: str
    cooperation: str
    priority: int
    activations: int | None  # rising edges of `active` (set-based tasks; None for equality tasks)
    time_active_s: float
    max_error_norm: float
    max_error_t_s: float
    final_error_norm: float
    min_safety_margin: float | None = None  # distance to the nearest safety threshold (task units)
    min_safety_margin_t_s: float | None = None
    min_safety_margin_truth: float | None = None  # the same from /truth joints (joint limits only)
    max_position_error_m: float | None = None  # position part (first 3 error components) of
    final_position_error_m: float | None = None  # position and pose tasks


@dataclass
class LogInfo:
    file: str
    size_bytes: int
    duration_s: float
    start_s: float
    end_s: float
    complete: bool
    recovery: str
    topics: list[TopicStats] = field(default_factory=list)
    mission: str | None = None
    platform: str | None = None
    mission_file: str | None = None
    phases: list[dict[str, Any]] = field(default_factory=list)  # {phase, start_s, end_s}
    tasks: list[TaskStats] = field(default_factory=list)
    smallest_safety_margin: dict[str, Any] | None = None
    failsafes: list[dict[str, Any]] = field(default_factory=list)  # {t_s, code, message}
    events: dict[str, int] = field(default_factory=dict)  # /events records per code (companion/events.py)
    result: dict[str, Any] | None = None
    criteria: list[dict[str, Any]] = field(default_factory=list)  # the mission's success criteria, judged

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def active_intervals(t: np.ndarray, active: np.ndarray, dt: float) -> list[tuple[float, float]]:
    """Intervals [start, end) in which ``active`` holds; each sample counts for ``dt`` s."""
    out: list[tuple[float, float]] = []
    start: float | None = None
    for k in range(len(t)):
        if active[k] and start is None:
            start = float(t[k])
        if start is not None and (not active[k]):
            out.append((start, float(t[k])))
            start = None
    if start is not None:
        out.append((start, float(t[-1]) + dt))
    return out


def task_series(log: FlightLog) -> dict[str, dict[str, Any]]:
    """Per task: its description and time series from ``/tasks`` (t, value, desired, error, active)."""
    td = log.topic("/tasks")
    series: dict[str, dict[str, Any]] = {}
    for lt, msg in zip(td.log_time_ns, td.messages, strict=True):
        for task in msg.get("tasks", []):
            name = task.get("name")
            if not isinstance(name, str):
                continue
            s = series.setdefault(
                name,
                {k: task.get(k) for k in ("name", "type", "role", "cooperation", "priority")}
                | {"t": [], "value": [], "desired": [], "error": [], "active": [], "phase": []},
            )
            s["t"].append(lt / 1e9)
            s["value"].append(_numbers(task.get("value")))
            s["desired"].append(_numbers(task.get("desired")))
            s["error"].append(_numbers(task.get("error")))
            s["active"].append(bool(task.get("active", True)))
            s["phase"].append(msg.get("phase", ""))
    for s in series.values():
        s["t"] = np.asarray(s["t"], dtype=float)
        s["active"] = np.asarray(s["active"], dtype=bool)
        for k in ("value", "desired", "error"):
            s[k] = _ragged(s[k])
    return series


def _numbers(v: Any) -> list[float]:
    """A list of numbers from a logged field; anything else (a damaged message) becomes NaN."""
    if not isinstance(v, list):
        return []
    return [float(x) if isinstance(x, int | float) and not isinstance(x, bool) else math.nan for x in v]


def _ragged(rows: list[list[float]]) -> np.ndarray:
    """Rows of (normally) equal length as a 2-D array; NaN-padded if a log mixes lengths."""
    n = max((len(r) for r in rows), default=0)
    out = np.full((len(rows), n), np.nan)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def _period(t: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float(np.median(np.diff(t)))


def _thresholds(log: FlightLog) -> dict[str, dict[str, Any]]:
    m = log.mission or {}
    out = {}
    for e in m.get("hierarchy", []) or []:
        if isinstance(e, dict) and isinstance(e.get("thresholds"), dict):
            out[e["name"]] = e
    return out


def safety_margin(value: np.ndarray, th: dict[str, Any]) -> np.ndarray:
    """Distance (task units) to the nearest safety threshold; negative past one."""
    m = np.full(value.shape, np.inf)
    ls, us = th.get("lower_safety"), th.get("upper_safety")
    if ls is not None:
        m = np.minimum(m, value - float(ls))
    if us is not None:
        m = np.minimum(m, float(us) - value)
    return m


def log_info(log: FlightLog) -> LogInfo:
    """Every number `companion log info` prints."""
    rng = log.time_range_s() or (0.0, 0.0)
    info = LogInfo(
        file=str(log.path),
        size_bytes=log.recovery.file_size,
        duration_s=rng[1] - rng[0],
        start_s=rng[0],
        end_s=rng[1],
        complete=log.complete and not log.recovery.truncated,
        recovery=log.recovery.describe(),
    )
    for name in sorted(log.topics):
        td = log.topics[name]
        t = td.times_s
        if len(t) == 0:
            continue
        dts = np.diff(t)
        med = float(np.median(dts)) if len(dts) else 0.0
        span = float(t[-1] - t[0])
        info.topics.append(
            TopicStats(
                topic=name,
                count=len(t),
                first_s=float(t[0]),
                last_s=float(t[-1]),
                rate_hz=(len(t) - 1) / span if span > 0 else 0.0,
                max_gap_s=float(dts.max()) if len(dts) else 0.0,
                gaps=int(np.sum(dts > 3.0 * med)) if med > 0 else 0,
            )
        )
    m = log.mission
    if m is not None:
        info.mission, info.platform, info.mission_file = m.get("name"), m.get("platform"), m.get("file")
    info.phases = _phases(log)
    thresholds = _thresholds(log)
    truth_q = truth_joint_series(log)
    best: dict[str, Any] | None = None
    for name, s in task_series(log).items():
        t, err, val = s["t"], s["error"], s["value"]
        dt = _period(t)
        norms = np.linalg.norm(np.nan_to_num(err), axis=1) if err.size else np.zeros(len(t))
        k = int(np.argmax(norms)) if len(norms) else 0
        act = s["active"]
        rising: int | None = int(np.sum(act[1:] & ~act[:-1]) + (1 if len(act) and act[0] else 0))
        if s["type"] not in ("joint_limit", "virtual_wall") and bool(np.all(act)):
            rising = None  # an equality task: always in the hierarchy
        ts = TaskStats(
            name=name,
            type=str(s["type"]),
            role=str(s["role"]),
            cooperation=str(s["cooperation"]),
            priority=int(s["priority"] or 0),
            activations=rising,
            time_active_s=float(np.sum(act)) * dt,
            max_error_norm=float(norms[k]) if len(norms) else 0.0,
            max_error_t_s=float(t[k]) if len(t) else 0.0,
            final_error_norm=float(norms[-1]) if len(norms) else 0.0,
        )
        if ts.type in ("global_pose", "arm_pose", "ee_position", "relative_pose") and err.shape[1] >= 3:
            pn = np.linalg.norm(np.nan_to_num(err[:, :3]), axis=1)
            ts.max_position_error_m, ts.final_position_error_m = float(pn.max()), float(pn[-1])
        th = thresholds.get(name, {}).get("thresholds")
        if th is not None and val.size:
            mg = safety_margin(val[:, 0], th)
            j = int(np.argmin(mg))
            if math.isfinite(float(mg[j])):
                ts.min_safety_margin, ts.min_safety_margin_t_s = float(mg[j]), float(t[j])
                if best is None or mg[j] < best["margin"]:
                    best = {"task": name, "margin": float(mg[j]), "t_s": float(t[j]), "value": float(val[j, 0])}
        entry = thresholds.get(name, {})
        if th is not None and entry.get("joint"):
            tq = truth_q.get(entry["joint"])
            if tq is not None and len(tq[1]):
                mg_truth = safety_margin(tq[1], th)
                ts.min_safety_margin_truth = float(mg_truth.min())
        info.tasks.append(ts)
    info.tasks.sort(key=lambda x: (x.priority, x.name))
    info.smallest_safety_margin = best
    ev = log.topic("/events")
    for lt, msg in zip(ev.log_time_ns, ev.messages, strict=True):
        code = str(msg.get("code", ""))  # "" in a log written before the codes
        info.events[code] = info.events.get(code, 0) + 1
        if str(msg.get("name", "")).endswith("failsafe") or str(msg.get("message", "")).startswith("failsafe"):
            info.failsafes.append({"t_s": lt / 1e9, "code": code, "message": msg.get("message", "")})
    info.events = dict(sorted(info.events.items()))
    info.result = log.summary
    info.criteria = judge_success(log)
    return info


def truth_joint_series(log: FlightLog) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Joint name -> (t s, position rad) from the arm servo states in ``/truth`` (joint order of
    the platform's robot model); empty without /truth joints or a known platform."""
    td = log.topic("/truth")
    m = log.mission or {}
    if not len(td) or not m.get("platform"):
        return {}
    try:
        from companion.missions.loader import platform_model

        model = platform_model(str(m["platform"]))
    except Exception:  # noqa: BLE001 - no model, no truth margins
        return {}
    out: dict[str, tuple[list[float], list[float]]] = {}
    for lt, msg in zip(td.log_time_ns, td.messages, strict=True):
        joints = msg.get("joints")
        if not isinstance(joints, dict):
            continue
        for side in ("left", "right"):
            pos = (joints.get(side) or {}).get("position") if isinstance(joints.get(side), dict) else None
            names = model.arm_joints(side)
            if not isinstance(pos, list) or len(pos) != len(names):
                continue
            for name, q in zip(names, pos, strict=True):
                if isinstance(q, int | float):
                    ts, qs = out.setdefault(name, ([], []))
                    ts.append(lt / 1e9)
                    qs.append(float(q))
    return {k: (np.asarray(a), np.asarray(b)) for k, (a, b) in out.items()}


def judge_success(log: FlightLog) -> list[dict[str, Any]]:
    """The mission's success criteria judged on the log.

    * each ``success.tracking`` entry: the largest error norm of the task from ``after_s`` after
      the start of the first execute phase to its end (``{"criterion", "task", "bound", "value",
      "passed"}``);
    * ``safety_thresholds_respected``: the smallest safety margin of every set-based task in
      ``/tasks`` and, for joint limits, in the ``/truth`` joints, must be >= 0.

    Returns an empty list when the log has no parsable mission.
    """
    m = log.mission or {}
    text = m.get("text")
    if not isinstance(text, str):
        return []
    try:
        from companion.missions.loader import load_mission_text

        mission = load_mission_text(text, str(m.get("file") or "<log>"))
    except Exception:  # noqa: BLE001 - a mission the current schema rejects is not judged
        return []
    series = task_series(log)
    execute = [p for p in _phases(log) if p["phase"] == "execute"]
    out: list[dict[str, Any]] = []
    for c in mission.success.tracking:
        s = series.get(c.task)
        value = None
        if s is not None and execute:
            t0, t1 = execute[0]["start_s"] + c.after_s, execute[0]["end_s"]
            sel = (s["t"] >= t0 - 1e-9) & (s["t"] <= t1 + 1e-9)
            if np.any(sel):
                value = float(np.max(np.linalg.norm(np.nan_to_num(s["error"][sel]), axis=1)))
        out.append({
            "criterion": f"tracking {c.task}: max |error| after {c.after_s:g} s of execution <= {c.max_error_norm:g}",
            "task": c.task, "bound": c.max_error_norm, "value": value,
            "passed": value is not None and value <= c.max_error_norm,
        })
    if mission.success.safety_thresholds_respected:
        thresholds = _thresholds(log)
        truth_q = truth_joint_series(log)
        worst: tuple[float, str] | None = None
        for name, entry in thresholds.items():
            th = entry["thresholds"]
            cands = []
            if name in series and series[name]["value"].size:
                cands.append((float(np.nanmin(safety_margin(series[name]["value"][:, 0], th))), name))
            if entry.get("joint") in truth_q and len(truth_q[entry["joint"]][1]):
                cands.append((float(safety_margin(truth_q[entry["joint"]][1], th).min()), f"{name} (truth)"))
            for cand in cands:
                if worst is None or cand[0] < worst[0]:
                    worst = cand
        out.append({
            "criterion": "safety thresholds respected: smallest margin >= 0",
            "task": worst[1] if worst else None, "bound": 0.0, "value": worst[0] if worst else None,
            "passed": worst is None or worst[0] >= 0.0,
        })
    return out


def _phases(log: FlightLog) -> list[dict[str, Any]]:
    """Phase intervals from the ``phase.<name>`` events (the ``phase <name>`` message in a log
    written before the event codes), else from the phase field of /tasks."""
    ev = log.topic("/events")
    marks = []
    for lt, msg in zip(ev.log_time_ns, ev.messages, strict=True):
        code = str(msg.get("code", ""))
        text = str(msg.get("message", ""))
        if code.startswith("phase."):
            marks.append((lt / 1e9, code[len("phase."):]))
        elif not code and msg.get("name") == "companion.phase" and text.startswith("phase "):
            marks.append((lt / 1e9, text[len("phase ") :].split(":")[0].strip()))
    if not marks:
        td = log.topic("/tasks")
        last = None
        for lt, msg in zip(td.log_time_ns, td.messages, strict=True):
            ph = msg.get("phase")
            if ph != last:
                marks.append((lt / 1e9, str(ph)))
                last = ph
    rng = log.time_range_s() or (0.0, 0.0)
    out = []
    for i, (t0, name) in enumerate(marks):
        t1 = marks[i + 1][0] if i + 1 < len(marks) else rng[1]
        out.append({"phase": name, "start_s": t0, "end_s": t1})
    return out


def format_info(info: LogInfo) -> str:
    """The report printed by `companion log info`."""
    L: list[str] = []
    L.append(f"file: {info.file} ({info.size_bytes} bytes)")
    state = "complete" if info.complete else "CUT SHORT (no /summary or no footer): the end of the run is missing"
    L.append(f"duration: {info.duration_s:.3f} s (t = {info.start_s:.3f} .. {info.end_s:.3f} s); {state}")
    if info.recovery != "log read cleanly":
        L.append(f"recovery: {info.recovery}")
    if info.mission:
        L.append(f"mission: {info.mission} on {info.platform}" + (f" ({info.mission_file})" if info.mission_file else ""))
    if info.result:
        L.append(f"result: {'success' if info.result.get('success') else 'FAILED'}: {info.result.get('reason', '')} "
                 f"({info.result.get('steps', 0)} steps)")
    L.append("")
    L.append(f"{'topic':<22}{'messages':>9}{'rate Hz':>10}{'max gap s':>11}{'gaps':>6}")
    for ts in info.topics:
        L.append(f"{ts.topic:<22}{ts.count:>9}{ts.rate_hz:>10.2f}{ts.max_gap_s:>11.3f}{ts.gaps:>6}")
    if info.phases:
        L.append("")
        L.append("phases:")
        for p in info.phases:
            L.append(f"  {p['phase']:<16} {p['start_s']:9.3f} .. {p['end_s']:9.3f} s  ({p['end_s'] - p['start_s']:.3f} s)")
    if info.tasks:
        L.append("")
        L.append(f"{'task':<28}{'type':<17}{'role':<13}{'coop':<6}{'prio':>4}{'activ.':>7}{'active s':>10}"
                 f"{'max |err|':>11}{'at s':>9}{'final |err|':>12}{'min margin':>11}")
        for t in info.tasks:
            mm = f"{t.min_safety_margin:.4f}" if t.min_safety_margin is not None else "-"
            na = "-" if t.activations is None else str(t.activations)
            L.append(f"{t.name:<28}{t.type:<17}{t.role:<13}{t.cooperation:<6}{t.priority:>4}{na:>7}"
                     f"{t.time_active_s:>10.2f}{t.max_error_norm:>11.4f}{t.max_error_t_s:>9.2f}"
                     f"{t.final_error_norm:>12.4f}{mm:>11}")
        ops = [t for t in info.tasks if t.role == "operational"]
        if ops:
            worst = max(ops, key=lambda t: t.max_error_norm)
            L.append(f"largest tracking error: {worst.name} {worst.max_error_norm:.4f} at t = {worst.max_error_t_s:.2f} s")
            for t in ops:
                if t.max_position_error_m is not None:
                    L.append(f"  {t.name}: position error max {t.max_position_error_m * 1000:.1f} mm, "
                             f"final {(t.final_position_error_m or 0.0) * 1000:.1f} mm")
    if info.smallest_safety_margin:
        b = info.smallest_safety_margin
        flag = " (PAST THE SAFETY THRESHOLD)" if b["margin"] < 0 else ""
        L.append(f"smallest safety margin: {b['task']} {b['margin']:.4f} at t = {b['t_s']:.2f} s (value {b['value']:.4f}){flag}")
    truth = [t for t in info.tasks if t.min_safety_margin_truth is not None]
    if truth:
        w = min(truth, key=lambda t: t.min_safety_margin_truth or 0.0)
        flag = " (PAST THE SAFETY THRESHOLD)" if (w.min_safety_margin_truth or 0.0) < 0 else ""
        L.append(f"smallest safety margin on ground truth (/truth joints): {w.name} {w.min_safety_margin_truth:.4f}{flag}")
    if info.criteria:
        L.append("")
        L.append("success criteria:")
        for c in info.criteria:
            v = "n/a" if c["value"] is None else f"{c['value']:.4f}"
            who = f" ({c['task']})" if c.get("task") and "safety" in c["criterion"] else ""
            L.append(f"  {'PASS' if c['passed'] else 'FAIL'}  {c['criterion']}: {v}{who}")
    L.append("")
    if info.failsafes:
        L.append(f"failsafes ({len(info.failsafes)}):")
        for f in info.failsafes:
            code = f"[{f['code']}] " if f.get("code") else ""
            L.append(f"  t = {f['t_s']:.3f} s: {code}{f['message']}")
    else:
        L.append("failsafes: none")
    if info.events:
        L.append(f"events by code ({sum(info.events.values())}):")
        L.extend(textwrap.wrap(", ".join(f"{c or '(no code)'} {n}" for c, n in info.events.items()), 100,
                               initial_indent="  ", subsequent_indent="  ", break_on_hyphens=False))
    return "\n".join(L)
