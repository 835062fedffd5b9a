"""Shared pieces of a mission run: the result, the per-step recorder, and the Movo's kinematic
simulation (issue 6: the Movo is not a MAVLink vehicle, so `companion sim` runs it in process
through the same IK, control loop and log format).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from companion.control.ik import MissionIk
from companion.control.records import (
    SAFETY_TOLERANCE,
    frame_transforms,
    safety_margins,
    task_rows,
    task_statics,
)
from companion.events import EventCode
from companion.flightlog import FlightLogWriter
from companion.missions import schema as S
from companion.tpik import Solution

__all__ = ["RunResult", "StepRecorder", "KinematicPlant", "run_movo_mission"]


@dataclass
class RunResult:
    """Outcome of a mission run; ``success`` decides the exit code of `companion sim|run`."""

    success: bool
    reason: str
    log_path: Path
    steps: int = 0
    sim_duration_s: float = 0.0
    wall_duration_s: float = 0.0
    failsafes: list[str] = field(default_factory=list)
    min_safety_margin: float = math.inf
    max_tracking_error: dict[str, float] = field(default_factory=dict)
    final_errors: dict[str, float] = field(default_factory=dict)
    activations: dict[str, int] = field(default_factory=dict)
    deadline_misses: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def summary_lines(self) -> list[str]:
        out = [
            f"result: {'SUCCESS' if self.success else 'FAILED'} ({self.reason})",
            f"log: {self.log_path}",
            f"steps: {self.steps}, simulated {self.sim_duration_s:.1f} s in {self.wall_duration_s:.1f} s wall"
            f" (speed achieved {self.sim_duration_s / max(self.wall_duration_s, 1e-9):.2f}x)"
            f", deadline misses {self.deadline_misses}",
            f"smallest safety margin: {self.min_safety_margin:.4f}",
        ]
        if self.failsafes:
            out.append(f"failsafes: {', '.join(self.failsafes)}")
        for name, err in self.final_errors.items():
            out.append(f"  {name}: final error {err:.4f}, largest after settling {self.max_tracking_error.get(name, 0.0):.4f}")
        active = {k: v for k, v in self.activations.items() if v}
        if active:
            out.append("set-based activations: " + ", ".join(f"{k} x{v}" for k, v in active.items()))
        return out


class StepRecorder:
    """Logs one control step (``/tasks``, ``/tf``) and keeps the run statistics."""

    def __init__(self, log: FlightLogWriter, ik: MissionIk, *, tf_every: int = 10) -> None:
        self.log = log
        self.ik = ik
        self.types = {t.name: t.type for t in ik.mission.tasks}
        self._statics = task_statics(ik.hierarchy.tasks, self.types)
        self.tf_every = tf_every
        self.step = 0
        self.min_margin = math.inf
        self.min_margin_task = ""
        self.active: set[str] = set()
        self.activations: dict[str, int] = dict.fromkeys(ik.set_based, 0)
        self.max_error: dict[str, float] = {}
        self.final_error: dict[str, float] = {}
        self._criteria = {c.task: c for c in ik.mission.success.tracking}

    def record(self, t_s: float, t_exec_s: float | None, phase: str, sol: Solution,
               margins: dict[str, float] | None = None) -> float:
        """Log the step; returns the smallest safety margin of this step (``margins``: the
        step's :func:`safety_margins`, if the caller has them already)."""
        hierarchy_tasks = self.ik.hierarchy.tasks
        self.log.tasks(t_s, self.step, phase, task_rows(sol, self._statics))
        if self.step % self.tf_every == 0:
            self.log.transforms(t_s, frame_transforms(self.ik.config))
        if margins is None:
            margins = safety_margins(sol, hierarchy_tasks)
        step_min = min(margins.values(), default=math.inf)
        if step_min < self.min_margin:
            self.min_margin = step_min
            self.min_margin_task = min(margins, key=margins.get) if margins else ""  # type: ignore[arg-type]
        now_active = set(sol.active)
        for name in sorted(now_active - self.active):
            self.activations[name] += 1
            self.log.task_activation(t_s, name, True)
        for name in sorted(self.active - now_active):
            self.log.task_activation(t_s, name, False)
        self.active = now_active
        results = sol.tasks
        for t in hierarchy_tasks:
            if t.is_set_based:
                continue
            err = float(np.linalg.norm(results[t.name].error))
            self.final_error[t.name] = err
            crit = self._criteria.get(t.name)
            after = crit.after_s if crit is not None else 0.0
            if t_exec_s is not None and t_exec_s >= after:
                self.max_error[t.name] = max(self.max_error.get(t.name, 0.0), err)
        self.step += 1
        return step_min

    def check_success(self) -> tuple[bool, str]:
        m = self.ik.mission.success
        if m.safety_thresholds_respected and self.min_margin < -SAFETY_TOLERANCE:
            return False, f"safety task {self.min_margin_task} passed its safety threshold by {-self.min_margin:.4f}"
        for c in m.tracking:
            got = self.max_error.get(c.task)
            if got is None:
                return False, f"tracking criterion on {c.task!r}: the task never ran"
            if got > c.max_error_norm:
                return False, f"task {c.task} error {got:.4f} exceeded {c.max_error_norm} after {c.after_s} s"
        return True, "mission completed"


class KinematicPlant:
    """First-order velocity tracking of every state variable (the Movo's base and arms).

    v <- v + (zeta - v) dt / tau; x <- x (+) v dt; joints clamped at their limits. ``tau_s`` per
    state variable: 0.3 s for the base (wheels and torso), 0.05 s for the arm joints (chosen here).
    """

    def __init__(self, ik: MissionIk, x0: NDArray[np.float64], *, tau_base_s: float = 0.3, tau_joint_s: float = 0.05) -> None:
        cfg = ik.config
        self.ik = ik
        self.x = np.array(x0, dtype=float)
        self.v = np.zeros(cfg.n)
        base = cfg.agent_slices["base"]
        self.tau = np.full(cfg.n, tau_joint_s)
        self.tau[base] = tau_base_s
        self.lower = np.asarray(cfg.state_lower, dtype=float)
        self.upper = np.asarray(cfg.state_upper, dtype=float)

    def advance(self, zeta: NDArray[np.float64], dt_s: float) -> None:
        alpha = np.minimum(1.0, dt_s / self.tau)
        self.v += (zeta - self.v) * alpha
        self.x = self.ik.integrate(self.x, self.v, dt_s)
        self.x = np.clip(self.x, self.lower, self.upper)


def movo_initial_state(mission: S.Mission, ik: MissionIk) -> NDArray[np.float64]:
    cfg = ik.config
    x = np.array(type(cfg).initial_state(), dtype=float)  # type: ignore[attr-defined]
    ini = mission.initial
    if ini.base is not None:
        x[0:3] = ini.base.position_m
        x[3] = math.radians(ini.base.yaw_deg)
    for name, value in ini.joints.items():
        x[cfg.state_index(name)] = value
    return x


def run_movo_mission(
    mission: S.Mission,
    mission_text: str,
    mission_path: str,
    log_path: Path,
    *,
    speed: float | None = None,
    on_step: Callable[[str, float, float], None] | None = None,
) -> RunResult:
    """Run a Movo mission on the in-process kinematic simulation (see the module docstring).

    ``speed``: real-time factor to pace the loop at; None runs as fast as the machine allows.
    """
    wall0 = time.monotonic()
    ik = MissionIk(mission)
    log = FlightLogWriter(log_path)
    log.write_mission(mission, mission_text, file=mission_path, t=0.0)
    rec = StepRecorder(log, ik)
    dt = 1.0 / mission.rates.control_hz
    plant = KinematicPlant(ik, movo_initial_state(mission, ik))
    ik.start_execution(plant.x)
    t = 0.0
    t_exec = 0.0
    result_reason = "mission completed"
    success = True
    try:
        for phase in mission.phases:
            log.phase_change(t, phase.type)
            steps = int(round(phase.duration_s / dt))  # type: ignore[union-attr]
            for _ in range(steps):
                sol = ik.step(t_exec, plant.x)
                zeta = sol.zeta  # in hold the references stay at their end values
                rec.record(t, t_exec, phase.type, sol)
                _log_movo_state(log, t, ik, plant, zeta)
                plant.advance(zeta, dt)
                t += dt
                if phase.type == "execute":
                    t_exec += dt
                if speed is not None:
                    lag = (t / speed) - (time.monotonic() - wall0)
                    if lag > 0:
                        time.sleep(lag)
                if on_step is not None:
                    on_step(phase.type, t, rec.min_margin)
        success, result_reason = rec.check_success()
    except Exception as exc:  # log what happened, then let the CLI report it
        log.event(t, f"run aborted: {exc!r}", code=EventCode.MISSION_ABORTED, level="ERROR")
        log.close(success=False, reason=f"aborted: {exc}", steps=rec.step, t=t)
        raise
    log.close(success=success, reason=result_reason, steps=rec.step, t=t)
    return RunResult(
        success=success,
        reason=result_reason,
        log_path=log_path,
        steps=rec.step,
        sim_duration_s=t,
        wall_duration_s=time.monotonic() - wall0,
        min_safety_margin=rec.min_margin,
        max_tracking_error=rec.max_error,
        final_errors=rec.final_error,
        activations=rec.activations,
        extra={"final_active": sorted(rec.active)},
    )


def _log_movo_state(log: FlightLogWriter, t: float, ik: MissionIk, plant: KinematicPlant, zeta: NDArray[np.float64]) -> None:
    cfg = ik.config
    left, right = cfg.arms["left_arm"].columns, cfg.arms["right_arm"].columns
    joints_l = {"position": plant.x[left].tolist(), "velocity": plant.v[left].tolist()}
    joints_r = {"position": plant.x[right].tolist(), "velocity": plant.v[right].tolist()}
    log.state_joints(t, joints_l, joints_r)
    log.setpoint_joints(t, {"position": plant.x[left].tolist(), "velocity": zeta[left].tolist()},
                        {"position": plant.x[right].tolist(), "velocity": zeta[right].tolist()})
