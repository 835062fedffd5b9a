"""From a mission to a running set-based TPIK: configuration, tasks, hierarchy, references.

:class:`MissionIk` builds, once, the robot configuration (``companion.models``), one task of
``companion.tpik.tasks`` per mission task, the hierarchy (Table 1 priorities unless the mission
gives them; weights of eq. 33-34) and the solver. At each control step :meth:`MissionIk.step`
updates the kinematics once, feeds every task its reference at the execution time, and solves
(eq. 5-8 with the measured uncontrolled velocities).

Frames: the models work in NWU/FLU; mission references given in ``world_ned`` are converted here
through ``aerial_interfaces.frames`` (positions, velocities and angular velocities by the flip F,
orientations by F * q); references in an arm base frame are used as they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from aerial_interfaces import frames
from companion.missions import build_reference
from companion.missions import schema as S
from companion.missions.trajectories import AnchoredTrajectory, Trajectory, TrajectorySample
from companion.models.aerial import AerialConfiguration
from companion.models.movo import MovoConfiguration
from companion.tpik import (
    Agent,
    Hierarchy,
    MultiRobotSystem,
    SetBounds,
    Solution,
    Solver,
    Task,
    warm_up,
)
from companion.tpik import tasks as T
from companion.tpik.configuration import RobotConfiguration
from companion.tpik.task import Role, table1_priority

__all__ = ["MissionIk", "BoundReference", "make_configuration", "DEFAULT_MAX_VELOCITY"]

#: Bound on each controlled velocity (uniform scaling, direction kept): vehicle/base linear
#: 1.0 m/s, vehicle yaw / base heading 0.8 rad/s, torso 0.2 m/s, arm joints 1.5 rad/s (the
#: servos' limit is 3 rad/s). Chosen here; the paper gives none.
DEFAULT_MAX_VELOCITY = {"linear": 1.0, "angular": 0.8, "torso": 0.2, "joint": 1.5}

#: Target w_d of the manipulability task (eq. 44) per platform: above the values the arms reach
#: (about 0.08 at most on the aerial dual arm), so the task keeps increasing w, but not so far
#: above that gain * (w_d - w) saturates the velocity bound (the uniform scaling would then slow
#: every higher-priority task). Same value as companion.models.hierarchies (aerial cases).
MANIPULABILITY_TARGET = {"aerial_dual_arm": 0.1, "movo": 1.0}


def make_configuration(platform: str) -> RobotConfiguration:
    """The robot configuration of a mission platform."""
    if platform == "aerial_dual_arm":
        return AerialConfiguration()
    if platform == "movo":
        return MovoConfiguration()
    raise ValueError(f"platform {platform!r} is not supported; use 'aerial_dual_arm' or 'movo'")


def _bounds(th: S.Thresholds) -> SetBounds:
    inf = math.inf
    return SetBounds(
        lower_safety=-inf if th.lower_safety is None else th.lower_safety,
        lower_activation=-inf if th.lower_activation is None else th.lower_activation,
        upper_activation=inf if th.upper_activation is None else th.upper_activation,
        upper_safety=inf if th.upper_safety is None else th.upper_safety,
    )


def _gain6(g: S.PoseGains) -> list[float]:
    def axis3(v: Any) -> list[float]:
        return [float(v)] * 3 if not isinstance(v, list) else [float(a) for a in v]

    return axis3(g.position) + axis3(g.orientation)


def _gain(v: Any) -> Any:
    return float(v) if not isinstance(v, list) else [float(a) for a in v]


@dataclass
class BoundReference:
    """A mission reference bound to a library task.

    kind: "pose" (value [p, Q], rate [v, w]) or "position" (value p, rate v).
    frame: the trajectory's frame (world_ned, world_nwu or an arm base frame).
    trajectory: what the mission gave; None means hold the value at the start of execution.
    """

    task: Task
    kind: str
    frame: str
    trajectory: Trajectory | None
    relative: bool = False
    active: Trajectory | None = None  # the trajectory in use (anchored when relative)
    hold_value: NDArray[np.float64] | None = None


class MissionIk:
    """The IK of one mission (see the module docstring).

    Args:
        mission: a validated mission.
        max_velocity: per-kind velocity bounds (see DEFAULT_MAX_VELOCITY).
    """

    def __init__(self, mission: S.Mission, *, max_velocity: dict[str, float] | None = None) -> None:
        self.mission = mission
        self.config = make_configuration(mission.platform)
        cfg = self.config
        self.system = MultiRobotSystem(
            [Agent(n, int(s)) for n, s in zip(cfg.agent_names, cfg.agent_sizes, strict=True)],
            controlled=cfg.controlled_indices,
        )
        self.specs: dict[str, Any] = {t.name: t for t in mission.tasks}
        self.references: list[BoundReference] = []
        tasks = [self._build(spec) for spec in mission.tasks]
        self.tasks: dict[str, Task] = {t.name: t for t in tasks}
        self.hierarchy = Hierarchy(
            self.system, tasks, weights=self._weights(), max_velocity=self._max_velocity(max_velocity)
        )
        self.solver = Solver(self.hierarchy)
        self.set_based = [t.name for t in self.hierarchy.tasks if t.is_set_based]
        self._warm_up()

    def _warm_up(self) -> None:
        """Run, now, before anything flies, what the first control steps run: compile (or load
        from numba's cache) every kernel, and touch the per-step logging path once.

        The exact path of an execute step: :meth:`start_execution`, two :meth:`step` calls (the
        first builds the solver's gather cache, the second uses it), the step's safety margins,
        task records and frame transforms (what ``StepRecorder.record`` logs), into nothing.

        Then a full garbage collection: a cold numba compile leaves ~70k objects of cyclic
        garbage (its IR and typing state) and grows the heap to ~1.9x a warm process's; the next
        gen-2 collection, which Python runs by itself after some tens of thousands of net
        allocations, i.e. in flight, freed them holding the GIL for ~0.25 s on an idle machine
        (~3x a warm tree's; much longer on a loaded one). Collected here it is paid at start-up
        (only when something compiled: from numba's cache there is nothing to collect).
        """
        import gc

        from numba.core import event

        with event.install_recorder("numba:compile") as compiled:
            self._warm_up_steps()
        if compiled.buffer:
            gc.collect()

    def _warm_up_steps(self) -> None:
        from companion.control.records import (
            frame_transforms,
            safety_margins,
            task_rows,
            task_statics,
        )

        warm_up()
        cfg = self.config
        x0 = np.asarray(cfg.nominal_state() if hasattr(cfg, "nominal_state") else type(cfg).initial_state(), dtype=float)
        zeta_u = np.zeros(self.system.uncontrolled_idx.size) if self.system.uncontrolled_idx.size else None
        self.start_execution(x0)
        types = {t.name: t.type for t in self.mission.tasks}
        statics = task_statics(self.hierarchy.tasks, types)
        for k in range(2):
            sol = self.step(0.01 * k, x0, zeta_u)
            margins = safety_margins(sol, self.hierarchy.tasks)
            min(margins.values(), default=math.inf)
            task_rows(sol, statics)
            _ = sol.active, sol.zeta[0:3]
        frame_transforms(cfg)
        for ref in self.references:
            ref.active, ref.hold_value = None, None
        self.solver.reset()

    # ------------------------------------------------------------------ construction
    def _arm_frames(self, side: str) -> tuple[str, str]:
        return f"{side}_ee", f"{side}_arm_base"

    def _build(self, spec: Any) -> Task:
        cfg = self.config
        kw: dict[str, Any] = {"name": spec.name, "priority": spec.priority}
        t = spec.type
        task: Task
        if t == "joint_limit":
            task = T.JointLimitTask(cfg, spec.joint, bounds=_bounds(spec.thresholds), gain=spec.gain, **kw)
        elif t == "virtual_wall":
            task = T.VirtualWallTask(
                cfg, f"{spec.arm}_ee", [spec.p1, spec.p2, spec.p3], bounds=_bounds(spec.thresholds),
                gain=spec.gain, **kw,
            )
        elif t == "global_pose":
            task = T.GlobalPoseTask(cfg, f"{spec.ee}_ee", gain=_gain6(spec.gains), **kw)
            self._bind(task, spec, "pose")
        elif t == "arm_pose":
            task = T.ArmPoseTask(cfg, f"{spec.ee}_ee", gain=_gain6(spec.gains), **kw)
            self._bind(task, spec, "pose")
        elif t == "ee_position":
            frame = S.task_frame(spec, self.mission.trajectories) or "world_ned"
            expressed = "arm_base" if frame.endswith("_arm_base") else "world"
            task = T.PositionTask(cfg, f"{spec.ee}_ee", expressed_in=expressed, gain=_gain(spec.gain), **kw)
            self._bind(task, spec, "position")
        elif t == "relative_pose":
            task = T.RelativePoseTask(cfg, gain=_gain6(spec.gains), **kw)
            self._bind(task, spec, "pose")
        elif t == "field_of_view":
            cam = f"{spec.camera}_camera" if f"{spec.camera}_camera" in cfg.frame_names or spec.camera == "right" else f"{spec.camera}_ee"
            task = T.FieldOfViewTask(cfg, cam, f"{spec.target}_ee", gain=_gain(spec.gain), **kw)
        elif t == "manipulability":
            desired = MANIPULABILITY_TARGET.get(self.mission.platform, 1.0)
            task = T.ManipulabilityTask(cfg, desired=desired, gain=spec.gain, **kw)
        elif t == "center_of_mass":
            task = T.CenterOfMassTask(cfg, gain=spec.gain, **kw)
        elif t == "base_optimization":
            axes = {"x": 0, "y": 1, "z": 2, "roll": 0, "pitch": 1, "yaw": 2}
            lp = [[1.0 if j == axes[a] else 0.0 for j in range(3)] for a in spec.select_position]
            lo = [[1.0 if j == axes[a] else 0.0 for j in range(3)] for a in spec.select_orientation]
            task = T.BaseConfigurationTask(
                cfg, position_selection=lp or np.zeros((0, 3)), orientation_selection=lo or np.zeros((0, 3)),
                gain=_gain(spec.gain), **kw,
            )
            desired = list(spec.desired_position_m) + [math.radians(a) for a in spec.desired_orientation_deg]
            task.set_reference(np.asarray(desired), np.zeros(len(desired)))
        else:  # pragma: no cover - the schema admits no other type
            raise ValueError(f"task {spec.name!r}: unknown type {t!r}")
        if spec.role is not None and Role[spec.role.upper()] != task.role:
            task.role = Role[spec.role.upper()]
            if spec.priority is None:
                task.priority = table1_priority(task.role, task.cooperation)
        return task

    def _bind(self, task: Task, spec: Any, kind: str) -> None:
        traj = build_reference(self.mission, spec)
        relative = False
        frame = "world_ned"
        ref = spec.reference
        if isinstance(ref, str) and ref in self.mission.trajectories:
            tspec = self.mission.trajectories[ref]
            relative = bool(tspec.relative)
            frame = tspec.frame
        elif isinstance(ref, S.ConstantReference):
            frame = ref.frame
        if spec.type == "arm_pose" or spec.type == "relative_pose":
            frame = "native"  # already in the task's own frame
        self.references.append(BoundReference(task, kind, frame, traj, relative))

    def _weights(self) -> dict[str, Any]:
        w = self.mission.weights
        cfg = self.config
        out: dict[str, Any] = {}
        for agent, size in zip(cfg.agent_names, cfg.agent_sizes, strict=True):
            v = getattr(w, agent, 1.0)
            if isinstance(v, list):
                if agent == "base" and len(v) != size:
                    # the mission lists the controlled base DOFs only; spread them over the block
                    full = np.ones(size)
                    ctrl = [i for i in cfg.controlled_indices if i < size]
                    full[ctrl[: len(v)]] = v
                    v = full.tolist()
                out[agent] = np.asarray(v, dtype=float)
            else:
                out[agent] = float(v)
        return out

    def _max_velocity(self, override: dict[str, float] | None) -> NDArray[np.float64]:
        lim = {**DEFAULT_MAX_VELOCITY, **(override or {})}
        cfg = self.config
        out = []
        for i in cfg.controlled_indices:
            name = cfg.state_names[int(i)]
            if name in ("x", "y", "z"):
                out.append(lim["linear"])
            elif name == "z_torso":
                out.append(lim["torso"])
            elif name in ("roll", "pitch", "yaw", "theta"):
                out.append(lim["angular"])
            else:
                out.append(lim["joint"])
        return np.asarray(out)

    # ------------------------------------------------------------------ references
    def _to_model(self, ref: BoundReference, s: TrajectorySample) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A sample in the task's value/rate layout and the model's frames."""
        p, v = np.asarray(s.position, float), np.asarray(s.velocity, float)
        q = None if s.quaternion_wxyz is None else np.asarray(s.quaternion_wxyz, float)
        w = np.zeros(3) if s.angular_velocity is None else np.asarray(s.angular_velocity, float)
        if ref.frame == "world_ned":
            p, v, w = frames.ned_to_nwu(p), frames.ned_to_nwu(v), frames.ned_to_nwu(w)
            if q is not None:
                q = frames.world_quat_ned_to_nwu(q)
        if ref.kind == "position":
            return p, v
        if q is None:  # position-only trajectory on a pose task: hold the start orientation
            assert ref.hold_value is not None
            q = ref.hold_value[3:7]
        return np.concatenate([p, q]), np.concatenate([v, w])

    def _from_model_value(self, ref: BoundReference, value: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """The task's value as a (position, quaternion) in the trajectory's frame (anchoring)."""
        p = value[0:3].copy()
        q = value[3:7].copy() if ref.kind == "pose" else None
        if ref.frame == "world_ned":
            p = frames.nwu_to_ned(p)
            if q is not None:
                q = frames.world_quat_nwu_to_ned(q)
        return p, q

    def start_execution(self, x: ArrayLike) -> None:
        """Anchor the references at the start of an execute phase (``initial`` and relative)."""
        self.config.update(x)
        for ref in self.references:
            value = np.array(ref.task.evaluate(self.config).value, dtype=float)
            ref.hold_value = value
            if ref.trajectory is not None and ref.relative:
                p, q = self._from_model_value(ref, value)
                ref.active = AnchoredTrajectory(ref.trajectory, p, q)
            else:
                ref.active = ref.trajectory
        self.solver.reset()

    def apply_references(self, t_exec_s: float) -> None:
        for ref in self.references:
            if ref.active is None:
                assert ref.hold_value is not None, "start_execution() first"
                rate = np.zeros(6 if ref.kind == "pose" else 3)
                ref.task.set_reference(ref.hold_value, rate)  # type: ignore[attr-defined]
                continue
            desired, rate = self._to_model(ref, ref.active.evaluate(t_exec_s))
            ref.task.set_reference(desired, rate)  # type: ignore[attr-defined]

    def reference_sample(self, task_name: str, t_exec_s: float) -> TrajectorySample | None:
        """The raw reference sample (trajectory frame) of a task, for logs and plots."""
        for ref in self.references:
            if ref.task.name == task_name and ref.active is not None:
                return ref.active.evaluate(t_exec_s)
        return None

    # ------------------------------------------------------------------ step
    def step(self, t_exec_s: float, x: ArrayLike, zeta_u: ArrayLike | None = None) -> Solution:
        """One IK step at execution time ``t_exec_s`` and state ``x`` (eq. 17 / 53).

        ``zeta_u``: measured uncontrolled velocities (aerial: roll and pitch rates, eq. 5).
        """
        self.config.update(x)
        self.apply_references(t_exec_s)
        if self.system.uncontrolled_idx.size == 0:
            zeta_u = None
        return self.solver.step(self.config, zeta_u)

    def integrate(self, x: ArrayLike, zeta: ArrayLike, dt_s: float) -> NDArray[np.float64]:
        """x + zeta dt on the state manifold of the model (Euler angles, joints)."""
        return self.config.integrate(x, zeta, dt_s)
