"""A mission's IK on the kinematic model: ``companion mission preview``.

The execute and hold phases of a mission run through its own :class:`MissionIk` in closed loop
on the IK's own state: the controlled velocity of each step is integrated exactly (eq. 5's
zeta_c; roll and pitch stay zero), with no vehicle, servo or estimator in the loop. Seconds for a
mission, so paths, targets and initial joints can be tried before flying them.

An aerial mission with ``ik.vehicle_pose: reference`` flies this same IK in the whole stack
(its tasks are evaluated on the references), so its ``/tasks`` repeat the preview; with
``measured`` the flight differs by what the vehicle's tracking does to the estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aerial_interfaces import frames
from companion.control.ik import MissionIk
from companion.control.runner import movo_initial_state
from companion.missions import schema as S

__all__ = ["Preview", "SetTaskSummary", "preview_mission"]


@dataclass(frozen=True)
class SetTaskSummary:
    """One set-based task over the preview: how many times it was activated, its longest hold
    (s), when it was first active (s of execution; None if never), whether it ends active."""

    name: str
    activations: int
    longest_s: float
    first_s: float | None
    active_at_end: bool


@dataclass
class Preview:
    """What :func:`preview_mission` measured (times in s of execution; the hold phases follow)."""

    mission: str
    duration_s: float
    steps: int
    set_tasks: list[SetTaskSummary] = field(default_factory=list)
    #: per operational task: (largest error norm after the first second of execution, or over
    #: the whole run if it is shorter; final error norm)
    errors: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: manipulability and centre of mass: (first value, final value)
    values: dict[str, tuple[float, float]] = field(default_factory=dict)

    def lines(self) -> list[str]:
        out = [f"{self.mission}: the IK on the kinematic model (its own state; no vehicle, servo or "
               f"estimator dynamics), {self.duration_s:.1f} s in {self.steps} steps"]
        active = [s for s in self.set_tasks if s.activations]
        if active:
            out.append("set-based tasks that activate: activations, longest hold, first active, at the end")
            for s in active:
                out.append(f"  {s.name:30s} {s.activations:3d}  {s.longest_s:6.2f} s  {s.first_s:6.2f} s  "
                           f"{'active' if s.active_at_end else 'released'}")
        else:
            out.append("no set-based task activates")
        for name, (mx, fin) in self.errors.items():
            out.append(f"  {name}: error max {mx:.4f} after the first second, final {fin:.4f}")
        for name, (v0, v1) in self.values.items():
            out.append(f"  {name}: {v0:.4f} -> {v1:.4f}")
        return out


def _initial_state(mission: S.Mission, ik: MissionIk) -> np.ndarray:
    cfg = ik.config
    if mission.platform == "movo":
        return movo_initial_state(mission, ik)
    position_nwu, yaw_nwu = np.zeros(3), 0.0
    for ph in mission.phases:  # where execute starts: the last start pose before it
        if ph.type == "takeoff":
            position_nwu = np.array([0.0, 0.0, ph.altitude_m])
        elif ph.type == "move_to_start":
            position_nwu = frames.ned_to_nwu(ph.position_ned)
            yaw_nwu = frames.yaw_ned_to_nwu(math.radians(ph.yaw_deg))
        elif ph.type == "execute":
            break
    x = np.asarray(type(cfg).nominal_state(position_nwu, yaw_nwu), dtype=float).copy()  # type: ignore[attr-defined]
    for name, value in mission.initial.joints.items():
        x[cfg.state_index(name)] = value
    return x


def preview_mission(mission: S.Mission) -> Preview:
    """Run ``mission``'s execute and hold phases on the kinematic model (module docstring)."""
    ik = MissionIk(mission)
    x = _initial_state(mission, ik)
    ik.start_execution(x)
    dt = 1.0 / mission.rates.control_hz
    nu = ik.system.uncontrolled_idx.size
    zeta_u = np.zeros(nu) if nu else None
    names = list(ik.set_based)
    runs = {n: 0 for n in names}
    longest = {n: 0 for n in names}
    count = {n: 0 for n in names}
    first: dict[str, float | None] = dict.fromkeys(names)
    prev: set[str] = set()
    err_max: dict[str, float] = {}  # after the first second of execution
    err_all: dict[str, float] = {}
    err_final: dict[str, float] = {}
    values: dict[str, tuple[float, float]] = {}
    t_exec, steps = 0.0, 0
    kinds = {t.name: t.type for t in mission.tasks}
    for phase in mission.phases:
        if phase.type not in ("execute", "hold"):
            continue
        for _ in range(int(round(phase.duration_s / dt))):
            sol = ik.step(t_exec, x, zeta_u)
            now = set(sol.active)
            for n in names:
                if n in now:
                    runs[n] += 1
                    longest[n] = max(longest[n], runs[n])
                    if n not in prev:
                        count[n] += 1
                        if first[n] is None:
                            first[n] = t_exec
                else:
                    runs[n] = 0
            prev = now
            for t in ik.hierarchy.tasks:
                if t.is_set_based:
                    continue
                r = sol.tasks[t.name]
                n = t.name
                if kinds.get(n) in ("manipulability", "center_of_mass"):
                    v = float(r.value[0])
                    values[n] = (values[n][0] if n in values else v, v)
                    continue
                e = float(np.linalg.norm(r.error))
                err_final[n] = e
                err_all[n] = max(err_all.get(n, 0.0), e)
                if t_exec >= 1.0:
                    err_max[n] = max(err_max.get(n, 0.0), e)
            x = ik.integrate(x, sol.zeta, dt)
            if phase.type == "execute":
                t_exec += dt
            steps += 1
    return Preview(
        mission=mission.name,
        duration_s=steps * dt,
        steps=steps,
        set_tasks=[SetTaskSummary(n, count[n], longest[n] * dt, first[n], n in prev) for n in names],
        errors={n: (err_max.get(n, err_all[n]), e) for n, e in err_final.items()},
        values=values,
    )
