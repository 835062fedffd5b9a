"""Benchmark of one full IK step, printed as ONE JSON object (run by ``make bench``).

* ours: the section 6.4 aerial hierarchy (``companion.models.hierarchies.aerial_case1``: 8
  joint limits, 4 virtual walls, global pose of the left end effector, field of view of the
  right camera, centre of mass, manipulability), under-actuated (roll and pitch measured), one
  full step = kinematics update + task evaluation + mode selection + hierarchy (the reference
  update of the mission is outside the timed part, for both), on a closed-loop
  kinematic run at 100 Hz where the left end effector tracks a circle that drives joints and
  walls into their activation bands;
* pink: ``pink.solve_ik`` (daqp) on the same Pinocchio model, with a FrameTask for the left end
  effector (same circle), an orientation-only FrameTask (position cost 0) for the right one, a
  PostureTask and the ConfigurationLimit; one step = configuration update + solve;
* scaling: the same hierarchy with q = 12, 24, 48, 96 set-based tasks (duplicated joint limits
  with other margins, and extra virtual walls);
* release rules (issue 13): the mode switches per second and the hierarchy solves per step of
  the closed-loop run with the paper's deactivation rule (section 2, after Moe et al. 2016; the
  solver's default: release_fraction 0.01, release_dwell 5 steps) and with the former one
  (release_fraction 0.5, release_dwell 1: a held task released only when it moves inward at
  half its own active rate, tested from the next step).

Times in microseconds, measured in this process with time.perf_counter; the runs advance in
blocks of 50 steps each, in turn, so that the load of a shared machine affects them alike.
IK_BENCH_STEPS sets the number of timed steps (default 3000, after 200 warm-up steps).
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from typing import Any

import numpy as np
import pinocchio as pin
from goals import judge  # benchmarks/goals.py (run as a script: its folder is on sys.path)

from companion.models import AerialConfiguration
from companion.models.hierarchies import aerial_case1
from companion.tpik import Hierarchy, MultiRobotSystem, Solver
from companion.tpik.system import Agent
from companion.tpik.task import SetBounds
from companion.tpik.tasks import JointLimitTask, VirtualWallTask

DT_S = 0.01
WARMUP = 200
STEPS = int(os.environ.get("IK_BENCH_STEPS", "3000"))
RADIUS_M = 0.12
BLOCK = 50
PERIOD_S = 4.0


def _system(config: AerialConfiguration) -> MultiRobotSystem:
    agents = [Agent(n, s) for n, s in zip(config.agent_names, config.agent_sizes, strict=True)]
    return MultiRobotSystem(agents, controlled=config.controlled_indices)


def _circle(center: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    w = 2.0 * math.pi / PERIOD_S
    offset = RADIUS_M * np.array([0.0, math.cos(w * t) - 1.0, math.sin(w * t)])
    rate = RADIUS_M * w * np.array([0.0, -math.sin(w * t), math.cos(w * t)])
    return center + offset, rate


def _stats(wall_s: list[float], cpu_s: list[float]) -> dict:
    """Median and p99 of the wall-clock time and of the process CPU time (the latter is robust
    to other processes on a shared machine), in microseconds."""
    wall = np.asarray(wall_s) * 1e6
    cpu = np.asarray(cpu_s) * 1e6
    return {
        "median_us": round(float(np.median(wall)), 1),
        "p99_us": round(float(np.percentile(wall, 99)), 1),
        "cpu_median_us": round(float(np.median(cpu)), 1),
        "cpu_p99_us": round(float(np.percentile(cpu, 99)), 1),
    }


def _extra_set_tasks(config: AerialConfiguration, count: int) -> list:
    """Extra set-based tasks: joint limits duplicated with other margins, and extra walls."""
    joints = [f"{s}_{j}" for s in ("left", "right") for j in
              ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch")]
    out = []
    for i in range(count):
        if i % 2 == 0:
            j = joints[(i // 2) % len(joints)]
            margin = math.radians(3.0 + (i // 16) * 0.5)
            out.append(JointLimitTask(config, j, safety_margin_rad=margin, activation_margin_rad=margin,
                                      gain=2.0, name=f"extra_limit_{i}", priority=1))
        else:
            side = "left" if (i // 2) % 2 == 0 else "right"
            p_b, _ = config.rigid_frame_in_vehicle(f"{side}_arm_base")
            z0 = -0.10 - float(p_b[2]) - 0.01 * (1 + (i // 4) % 5)
            pts = [[0.0, 0.0, z0], [0.0, 0.1, z0], [0.1, 0.0, z0]]
            out.append(VirtualWallTask(config, f"{side}_ee", pts,
                                       bounds=SetBounds(lower_safety=0.03, lower_activation=0.06),
                                       gain=2.5, name=f"extra_wall_{i}", priority=2))
    return out


class OursRun:
    """The section 6.4 hierarchy (plus extra set tasks up to ``q_total``) in closed loop."""

    def __init__(self, q_total: int = 12, **release: Any) -> None:
        config = AerialConfiguration()
        self.x = config.nominal_state()
        tasks = aerial_case1(config, self.x)
        if q_total > 12:
            tasks = tasks + _extra_set_tasks(config, q_total - 12)
        self.pose = next(t for t in tasks if t.name.startswith("global_pose"))
        hierarchy = Hierarchy(_system(config), tasks, weights={"base": 4.0}, max_velocity=2.0, **release)
        assert hierarchy.q == q_total, hierarchy.q
        self.config = config
        self.solver = Solver(hierarchy)
        self.slot = config.frame_slot("left_ee")
        self.center = config.positions[self.slot].copy()
        self.quat = self.pose._eval.desired[3:7].copy()
        self.rng = np.random.default_rng(0)
        self.zu = np.zeros(2)
        self.times: list[float] = []
        self.cpu_times: list[float] = []
        self.solves: list[int] = []
        self.actives: list[int] = []
        self.first_step_s = float("nan")

    def step(self, k: int) -> None:
        t = k * DT_S
        p_d, v_d = _circle(self.center, t)
        self.zu[:] = 0.05 * np.array([math.sin(3.1 * t), math.cos(2.3 * t)])
        self.zu += 0.005 * self.rng.standard_normal(2)
        # the mission's reference update is outside the timed IK step (for pink too)
        self.pose.set_reference(np.concatenate([p_d, self.quat]), np.concatenate([v_d, np.zeros(3)]))
        cpu0 = time.process_time()
        start = time.perf_counter()
        self.config.update(self.x)
        sol = self.solver.step(self.config, self.zu)
        stop = time.perf_counter()
        cpu1 = time.process_time()
        if k == 0:
            self.first_step_s = stop - start
        self.x = self.x + DT_S * sol.zeta
        if k >= WARMUP:
            self.times.append(stop - start)
            self.cpu_times.append(cpu1 - cpu0)
            self.solves.append(sol.n_solves)
            self.actives.append(len(sol.active))

    def result(self) -> dict:
        n_steps = WARMUP + len(self.times)
        err = self.config.positions[self.slot] - _circle(self.center, (n_steps - 1) * DT_S)[0]
        return {
            **_stats(self.times, self.cpu_times),
            "mean_hierarchy_solves": round(float(np.mean(self.solves)), 2),
            "p99_hierarchy_solves": round(float(np.percentile(self.solves, 99)), 1),
            "max_hierarchy_solves": int(np.max(self.solves)),
            "mean_active_set_tasks": round(float(np.mean(self.actives)), 2),
            "max_active_set_tasks": int(np.max(self.actives)),
            "mode_switches_per_s": round(self.solver.mode_switches / (n_steps * DT_S), 2),
            "first_step_s": round(self.first_step_s, 3),
            "left_ee_tracking_error_m_final": round(float(np.linalg.norm(err)), 5),
        }


class PinkRun:
    """pink.solve_ik (daqp) on the same model: left frame task, right orientation task, posture
    task, configuration limit, tracking the same circle."""

    def __init__(self) -> None:
        import pink
        from pink.limits import ConfigurationLimit
        from pink.tasks import FrameTask, PostureTask

        config = AerialConfiguration()
        self.model = config.model
        config.update(config.nominal_state())
        self.q = config._q_pin.copy()
        self.conf = pink.Configuration(self.model, self.model.createData(), self.q)
        self.left = FrameTask("left_ee", position_cost=1.0, orientation_cost=1.0)
        right = FrameTask("right_ee", position_cost=0.0, orientation_cost=1.0)
        posture = PostureTask(cost=1e-3)
        for task in (self.left, right, posture):
            task.set_target_from_configuration(self.conf)
        self.tasks = [self.left, right, posture]
        self.limits = [ConfigurationLimit(self.model)]
        self.target = self.left.transform_target_to_world.copy()
        self.center = self.target.translation.copy()
        self.times: list[float] = []
        self.cpu_times: list[float] = []

    def step(self, k: int) -> None:
        from pink import solve_ik

        p_d, _ = _circle(self.center, k * DT_S)
        self.target.translation = p_d
        self.left.set_target(self.target)
        cpu0 = time.process_time()
        start = time.perf_counter()
        self.conf.update(self.q)
        v = solve_ik(self.conf, self.tasks, DT_S, solver="daqp", limits=self.limits)
        stop = time.perf_counter()
        cpu1 = time.process_time()
        self.q = pin.integrate(self.model, self.q, v * DT_S)
        if k >= WARMUP:
            self.times.append(stop - start)
            self.cpu_times.append(cpu1 - cpu0)

    def result(self) -> dict:
        return _stats(self.times, self.cpu_times)


def main() -> None:
    # The runs advance in blocks of BLOCK steps each, in turn (caches stay warm within a block),
    # so that the varying load of a shared machine affects them alike.
    runs: dict[str, OursRun | PinkRun] = {"pink": PinkRun()}
    for q in (12, 24, 48, 96):
        runs[str(q)] = OursRun(q)
    runs["12_former_rule"] = OursRun(12, release_fraction=0.5, release_dwell=1)
    for k0 in range(0, WARMUP + STEPS, BLOCK):
        for run in runs.values():
            for k in range(k0, min(k0 + BLOCK, WARMUP + STEPS)):
                run.step(k)
    ours = runs["12"].result()
    pink_res = runs["pink"].result()
    scaling = {q: runs[q].result() for q in ("12", "24", "48", "96")}
    former = runs["12_former_rule"].result()
    rule_keys = ("mode_switches_per_s", "mean_hierarchy_solves", "p99_hierarchy_solves",
                 "max_hierarchy_solves", "mean_active_set_tasks", "median_us",
                 "left_ee_tracking_error_m_final")
    release_rules = {
        "paper": {"release_fraction": 0.01, "release_dwell": 5, **{k: ours[k] for k in rule_keys}},
        "former": {"release_fraction": 0.5, "release_dwell": 1, **{k: former[k] for k in rule_keys}},
    }
    result = {
        "benchmark": "ik_step",
        "hierarchy": "section 6.4 aerial (8 joint limits, 4 walls, global pose, field of view, CoM, manipulability), under-actuated",
        "steps": STEPS,
        "ours": ours,
        "pink": pink_res,
        "release_rules": release_rules,
        "ratio_median_ours_over_pink": round(ours["median_us"] / pink_res["median_us"], 3),
        "ratio_p99_ours_over_pink": round(ours["p99_us"] / pink_res["p99_us"], 3),
        "cpu_ratio_median_ours_over_pink": round(ours["cpu_median_us"] / pink_res["cpu_median_us"], 3),
        "cpu_ratio_p99_ours_over_pink": round(ours["cpu_p99_us"] / pink_res["cpu_p99_us"], 3),
        "scaling_median_us": {q: r["median_us"] for q, r in scaling.items()},
        "scaling_p99_us": {q: r["p99_us"] for q, r in scaling.items()},
        "scaling_mean_solves": {q: r["mean_hierarchy_solves"] for q, r in scaling.items()},
        "scaling_mean_active": {q: r["mean_active_set_tasks"] for q, r in scaling.items()},
        "scaling_ratio_96_over_12": round(scaling["96"]["median_us"] / scaling["12"]["median_us"], 3),
        "scaling_cpu_median_us": {q: r["cpu_median_us"] for q, r in scaling.items()},
        "scaling_cpu_ratio_96_over_12": round(
            scaling["96"]["cpu_median_us"] / scaling["12"]["cpu_median_us"], 3
        ),
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count(),
                    "load_avg_1min": round(os.getloadavg()[0], 2)},
    }
    result.update(judge(result, {"ratio_median_ours_over_pink": ("<=", 0.25),
                                 "scaling_ratio_96_over_12": ("<=", 1.5)}))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
