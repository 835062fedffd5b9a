"""The compiled step (``companion.tpik._fused``: every task's evaluation and the solver in one
numba call) equals the generic step (each task's ``evaluate``, then the compiled solver), bit for
bit, in closed loop; hierarchies it does not cover, and steps needing a numpy fallback, take the
generic path with the same results and errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.models import AerialConfiguration
from companion.models.hierarchies import aerial_case1, aerial_case2, movo_case1
from companion.models.movo import MovoConfiguration
from companion.tpik import Hierarchy, Solver
from companion.tpik.task import SetBounds, TaskError
from companion.tpik.tasks import FieldOfViewTask, JointLimitTask, VirtualWallTask


def _extra(config: AerialConfiguration, count: int) -> list:
    out = []
    for i in range(count):
        if i % 2:
            side = ("left", "right")[(i // 2) % 2]
            z0 = -0.2 - 0.01 * i
            pts = [[0.0, 0.0, z0], [0.0, 0.1, z0 + 0.02 * i], [0.1, 0.0, z0]]
            out.append(VirtualWallTask(config, f"{side}_ee", pts, name=f"w{i}", priority=2,
                                       bounds=SetBounds(lower_safety=0.03, lower_activation=0.06)))
        else:
            joint = ("left_elbow_pitch", "right_shoulder_pitch", "left_shoulder_roll")[i % 3]
            out.append(JointLimitTask(config, joint, name=f"j{i}", priority=1,
                                      safety_margin_rad=math.radians(2.0 + i)))
    return out


def _pair(make_config, make_tasks, **kw):
    runs = []
    for fused in (True, False):
        config = make_config()
        tasks = make_tasks(config)
        h = Hierarchy(config.make_system(), tasks, **kw)
        runs.append((config, h, Solver(h, fused=fused)))
    return runs


def _same_step(sol_a, sol_b) -> None:
    assert sol_a.n_solves == sol_b.n_solves
    np.testing.assert_array_equal(sol_a.active_mask, sol_b.active_mask)
    np.testing.assert_array_equal(sol_a.zeta, sol_b.zeta)
    assert sol_a.velocity_scale == sol_b.velocity_scale
    pa, pb = sol_a.problem, sol_b.problem
    np.testing.assert_array_equal(pa.jacobian, pb.jacobian)
    np.testing.assert_array_equal(pa.set_value, pb.set_value)
    np.testing.assert_array_equal(pa.rhs, pb.rhs)
    for ea, eb in zip(pa.evals, pb.evals, strict=True):
        np.testing.assert_array_equal(ea.value, eb.value)
        np.testing.assert_array_equal(ea.jacobian, eb.jacobian)
    ta, tb = sol_a.tasks, sol_b.tasks
    assert list(ta) == list(tb)
    for name, ra in ta.items():
        rb = tb[name]
        assert ra.active == rb.active
        for f in ("value", "desired", "error", "rate"):
            np.testing.assert_array_equal(getattr(ra, f), getattr(rb, f), err_msg=f"{name}.{f}")


@pytest.mark.parametrize("extra", [0, 20])
def test_fused_aerial_equals_generic_in_closed_loop(extra):
    def tasks(config):
        return aerial_case1(config, config.nominal_state()) + _extra(config, extra)

    (ca, ha, sa), (cb, hb, sb) = _pair(AerialConfiguration, tasks, max_velocity=2.0)
    pose_a = next(t for t in ha.tasks if t.name.startswith("global_pose"))
    pose_b = next(t for t in hb.tasks if t.name.startswith("global_pose"))
    x = ca.nominal_state()
    center = ca.positions[ca.frame_slot("left_ee")].copy()
    quat = pose_a._eval.desired[3:7].copy()
    switches = 0
    for k in range(150):
        t = 0.01 * k
        p_d = center + 0.12 * np.array([0.0, math.cos(1.6 * t) - 1.0, math.sin(1.6 * t)])
        zu = 0.05 * np.array([math.sin(3.1 * t), math.cos(2.3 * t)])
        for pose in (pose_a, pose_b):
            pose.set_reference(np.concatenate([p_d, quat]))
        ca.update(x)
        cb.update(x)
        sol_a, sol_b = sa.step(ca, zu), sb.step(cb, zu)
        _same_step(sol_a, sol_b)
        switches += len(sol_a.active)
        x = x + 0.01 * sol_a.zeta
    assert sa._fused is not None and sb._fused is None
    assert sa.mode_switches == sb.mode_switches
    assert switches > 0  # some set-based tasks were active


def test_fused_case2_and_random_states():
    (ca, ha, sa), (cb, hb, sb) = _pair(
        AerialConfiguration, lambda c: aerial_case2(c, c.nominal_state())
    )
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = ca.random_state(rng, margin_rad=0.12)
        ca.update(x)
        cb.update(x)
        _same_step(sa.step(ca, np.zeros(2)), sb.step(cb, np.zeros(2)))
    assert (sa._fused is not None) == all(
        type(t).__name__ in {"JointLimitTask", "VirtualWallTask", "GlobalPoseTask",
                             "FieldOfViewTask", "CenterOfMassTask", "ManipulabilityTask"}
        for t in ha.tasks
    )


def test_uncovered_tasks_take_the_generic_path():
    (ca, ha, sa), (cb, hb, sb) = _pair(MovoConfiguration, lambda c: movo_case1(c))
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = ca.random_state(rng, margin_rad=0.1)
        ca.update(x)
        cb.update(x)
        _same_step(sa.step(ca), sb.step(cb))
    assert sa._fused is None  # movo's tasks (base configuration, arm poses) are not covered


def test_frame_registered_later_rebuilds_the_plan():
    (ca, ha, sa), (cb, hb, sb) = _pair(AerialConfiguration, lambda c: aerial_case1(c))
    x = ca.nominal_state()
    for c in (ca, cb):
        c.update(x)
    _same_step(sa.step(ca, np.zeros(2)), sb.step(cb, np.zeros(2)))
    first = sa._fused
    for c in (ca, cb):
        c.frame_slot("left_arm_base")  # reallocates the stacked frame arrays
        c.update(x + 0.01)
    _same_step(sa.step(ca, np.zeros(2)), sb.step(cb, np.zeros(2)))
    assert sa._fused is not None and sa._fused is not first


def test_fallback_raises_the_generic_error():
    config = AerialConfiguration()
    fov = FieldOfViewTask(config, "right_camera", "right_camera", name="fov_self")
    h = Hierarchy(config.make_system(), [*aerial_case1(config), fov])
    solver = Solver(h)
    config.update(config.nominal_state())
    with pytest.raises(TaskError, match="coincides with the camera"):
        solver.step(config, np.zeros(2))
    assert solver._fused is not None and solver.steps == 0


def test_wrong_configuration_is_rejected_as_before():
    config = AerialConfiguration()
    h = Hierarchy(config.make_system(), aerial_case1(config))
    solver = Solver(h)
    config.update(config.nominal_state())
    solver.step(config, np.zeros(2))
    other = AerialConfiguration()
    with pytest.raises(TaskError, match="field 'config'"):
        solver.step(other, np.zeros(2))


def test_duplicated_rows_merge_like_the_reference():
    """Levels with bitwise-equal rows (limits on one joint with other margins, as in the
    scaling benchmark) are merged before the inversion (``_kernels._merge_duplicate_rows``):
    the compiled recursion still equals the numpy SVD reference on every mode tried."""
    from companion.tpik.problem import build_problem
    from companion.tpik.reference import solve_mode_numpy
    from companion.tpik.solver import solve_mode

    config = AerialConfiguration()
    tasks = aerial_case1(config, config.nominal_state())
    for i, joint in enumerate(["left_elbow_pitch", "left_elbow_pitch", "right_shoulder_pitch"]):
        tasks.append(JointLimitTask(config, joint, name=f"dup{i}", priority=1,
                                    safety_margin_rad=math.radians(3.0 + i)))
    h = Hierarchy(config.make_system(), tasks, weights={"base": 4.0})
    rng = np.random.default_rng(8)
    for _ in range(10):
        config.update(config.random_state(rng, margin_rad=0.1))
        problem = build_problem(h, config, rng.normal(0.0, 0.05, 2))
        for _ in range(12):
            active = rng.random(h.q) < 0.6
            np.testing.assert_allclose(
                solve_mode(problem, active), solve_mode_numpy(problem, active), rtol=1e-9,
                atol=1e-10,
            )
