"""Reading a mission's flight log for the paper's claims: task series from ``/tasks``, safety
margins (on the IK's values and on the simulator's ground-truth joints), activation spans."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerial_interfaces.arm_protocol import JOINT_NAMES
from companion.events import EventCode
from companion.flightlog import FlightLog, read_log
from companion.flightlog.truth import truth_end_effector, truth_with_both_arms

__all__ = ["TaskSeries", "MissionLog", "load"]


@dataclass
class TaskSeries:
    """One task over the run: times (s), value, desired, error (rows per step), active flags."""

    name: str
    type: str
    role: str
    t_s: np.ndarray
    phase: np.ndarray
    value: np.ndarray
    desired: np.ndarray
    error: np.ndarray
    active: np.ndarray

    @property
    def error_norm(self) -> np.ndarray:
        return np.linalg.norm(self.error, axis=1)

    def window(self, t0_s: float, t1_s: float = math.inf) -> np.ndarray:
        return (self.t_s >= t0_s) & (self.t_s <= t1_s)


class MissionLog:
    """The ``/tasks`` of a log as :class:`TaskSeries`, the hierarchy and the execute window."""

    def __init__(self, log: FlightLog) -> None:
        self.log = log
        msgs = log.topic("/tasks").messages
        if not msgs:
            raise AssertionError(f"{log.path}: no /tasks messages")
        t = np.array([m["t"] for m in msgs])
        phase = np.array([m["phase"] for m in msgs])
        self.hierarchy = {h["name"]: h for h in (log.mission or {}).get("hierarchy", [])}
        self.tasks: dict[str, TaskSeries] = {}
        for i, rec in enumerate(msgs[0]["tasks"]):
            name = rec["name"]
            assert all(m["tasks"][i]["name"] == name for m in msgs[:: max(1, len(msgs) // 50)])
            self.tasks[name] = TaskSeries(
                name=name,
                type=rec["type"],
                role=rec["role"],
                t_s=t,
                phase=phase,
                value=np.array([m["tasks"][i]["value"] for m in msgs], dtype=float),
                desired=np.array([m["tasks"][i]["desired"] for m in msgs], dtype=float),
                error=np.array([m["tasks"][i]["error"] for m in msgs], dtype=float),
                active=np.array([m["tasks"][i]["active"] for m in msgs], dtype=bool),
            )
        ex = t[phase == "execute"]
        self.t_exec0_s = float(ex[0]) if ex.size else float(t[0])
        self.t_exec1_s = float(ex[-1]) if ex.size else float(t[-1])

    def __getitem__(self, name: str) -> TaskSeries:
        return self.tasks[name]

    def by_type(self, type_: str) -> list[TaskSeries]:
        return [s for s in self.tasks.values() if s.type == type_]

    def safety(self) -> list[TaskSeries]:
        return [s for s in self.tasks.values() if s.role == "safety"]

    def thresholds(self, name: str) -> dict[str, float]:
        th = self.hierarchy[name]["thresholds"]
        inf = math.inf
        return {
            "lower_safety": -inf if th.get("lower_safety") is None else th["lower_safety"],
            "lower_activation": -inf if th.get("lower_activation") is None else th["lower_activation"],
            "upper_activation": inf if th.get("upper_activation") is None else th["upper_activation"],
            "upper_safety": inf if th.get("upper_safety") is None else th["upper_safety"],
        }

    def margin(self, name: str) -> np.ndarray:
        """Signed distance of the task's value from its nearest safety threshold, per step."""
        th = self.thresholds(name)
        v = self[name].value[:, 0]
        return np.minimum(v - th["lower_safety"], th["upper_safety"] - v)

    def truth_times_s(self) -> np.ndarray:
        """The times of the /truth samples of :meth:`truth_joint_margins`."""
        return np.array([m["t"] for m in truth_with_both_arms(self.log)])

    def truth_joint_margins(self) -> dict[str, np.ndarray]:
        """Per joint-limit task: the safety margin of the servo states logged in /truth (the
        samples that carry both arms' joints, at :meth:`truth_times_s`)."""
        truth = truth_with_both_arms(self.log)
        out: dict[str, np.ndarray] = {}
        if not truth:
            return out
        for name, h in self.hierarchy.items():
            if h.get("type") != "joint_limit":
                continue
            side, _, joint = h["joint"].partition("_")
            idx = JOINT_NAMES.index(joint) if joint in JOINT_NAMES else None
            if idx is None:
                continue
            vals = np.array([m["joints"][side]["position"][idx] for m in truth])
            th = self.thresholds(name)
            out[name] = np.minimum(vals - th["lower_safety"], th["upper_safety"] - vals)
        return out

    def truth_ee(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Where the end effector of ``side`` really was (``companion.flightlog.truth``): times,
        world (NWU) position (n, 3), world rotation (n, 3, 3), position in its arm base frame."""
        ee = truth_end_effector(self.log, side)
        return ee.t_s, ee.position_world_nwu, ee.rotation_world_nwu, ee.position_base

    def truth_wall_distance(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Times and the signed distance (m) of the real end effector (:meth:`truth_ee`) from
        the virtual wall task ``name``'s plane, on the side its normal points to (eq. 23-24:
        the plane through p1, p2, p3 of the arm base frame, n = (p2 - p1) x (p3 - p1))."""
        from companion.missions.loader import load_mission_text

        spec = load_mission_text(self.log.mission["text"]).task(name)
        p1, p2, p3 = (np.asarray(p, dtype=float) for p in (spec.p1, spec.p2, spec.p3))
        n = np.cross(p2 - p1, p3 - p1)
        n /= np.linalg.norm(n)
        t, _pw, _rw, pb = self.truth_ee(spec.arm)
        return t, (pb - p1) @ n

    def active_time_s(self, name: str, t0_s: float = -math.inf, t1_s: float = math.inf) -> float:
        s = self[name]
        w = s.window(t0_s, t1_s)
        if not np.any(w):
            return 0.0
        dt = np.median(np.diff(s.t_s)) if s.t_s.size > 1 else 0.0
        return float(np.count_nonzero(s.active[w]) * dt)

    def longest_active_span_s(self, name: str) -> float:
        s = self[name]
        best = run = 0
        for a in s.active:
            run = run + 1 if a else 0
            best = max(best, run)
        dt = np.median(np.diff(s.t_s)) if s.t_s.size > 1 else 0.0
        return float(best * dt)

    def longest_active_window_s(self, name: str) -> tuple[float, float]:
        """(first, last) log time of the task's longest run of active steps; (nan, nan) if never."""
        s = self[name]
        best, best_end, run = 0, -1, 0
        for i, a in enumerate(s.active):
            run = run + 1 if a else 0
            if run > best:
                best, best_end = run, i
        if best == 0:
            return math.nan, math.nan
        return float(s.t_s[best_end - best + 1]), float(s.t_s[best_end])


def load(path: str | Path) -> MissionLog:
    return MissionLog(read_log(path))


def nominal_mask(log: MissionLog, t_s: np.ndarray, settle_s: float = 1.0, lead_s: float = 0.5) -> np.ndarray:
    """True at the times the stack ran nominally: the vehicle estimate was not degraded (mocap
    fresh) and no failsafe hold was in force, each with ``settle_s`` after it ended and ``lead_s``
    before it was flagged (the estimator flags mocap as late only once its age passes the
    estimator's threshold: it was coasting before). A loaded
    machine stalls the processes; the paper's claims assume working measurements, so tracking
    is judged on these times (and the tests print the numbers over all times too)."""
    bad: list[tuple[float, float]] = []
    est = log.log.topic("/state/estimate").messages
    if est:
        te = np.array([m["t"] for m in est])
        deg = np.array([bool(m.get("degraded")) for m in est])
        start = None
        for t, d in zip(te, deg, strict=True):
            if d and start is None:
                start = t
            elif not d and start is not None:
                bad.append((start, t))
                start = None
        if start is not None:
            bad.append((start, math.inf))
    hold = None
    for m in log.log.topic("/events").messages:
        ts = m.get("timestamp", {})
        t = ts.get("sec", 0) + ts.get("nsec", 0) / 1e9
        code = m.get("code", "")
        if code == EventCode.HOLD_STARTED and hold is None:
            hold = t
        elif code in (EventCode.HOLD_CLEARED, EventCode.OFFBOARD_RETAKEN) and hold is not None:
            bad.append((hold, t))
            hold = None
    if hold is not None:
        bad.append((hold, math.inf))
    ok = np.ones(t_s.shape, dtype=bool)
    for a, b in bad:
        ok &= ~((t_s >= a - lead_s) & (t_s <= b + settle_s))
    return ok
