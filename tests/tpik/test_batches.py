"""The vectorised / compiled evaluation paths equal the per-task numpy ones (performance work
must not change behaviour): set-based batches (joint limits, virtual walls), world composition,
and the stacked Solution.tasks."""

from __future__ import annotations

import math

import numpy as np

from companion.models import AerialConfiguration
from companion.models.hierarchies import aerial_case1
from companion.models.movo import MovoConfiguration
from companion.tpik import Hierarchy, Solver
from companion.tpik.task import SetBounds
from companion.tpik.tasks import JointLimitTask, VirtualWallTask


def _extra_walls(config: AerialConfiguration, count: int) -> list[VirtualWallTask]:
    out = []
    for i in range(count):
        side = ("left", "right", "left")[i % 3]
        z0 = -0.2 - 0.01 * i
        pts = [[0.0, 0.0, z0], [0.0, 0.1, z0 + 0.02 * i], [0.1, 0.0, z0]]
        out.append(VirtualWallTask(config, f"{side}_ee", pts, name=f"w{i}", priority=2,
                                   bounds=SetBounds(lower_safety=0.03, lower_activation=0.06)))
    return out


def test_batches_equal_per_task_evaluation():
    config = AerialConfiguration()
    tasks = aerial_case1(config, config.nominal_state()) + _extra_walls(config, 5)
    tasks.append(JointLimitTask(config, "left_elbow_pitch", name="dup", priority=1,
                                safety_margin_rad=math.radians(2.0)))
    h = Hierarchy(config.make_system(), tasks)
    kinds = sorted(type(b).__name__ for b in h._batches)
    assert kinds == ["_JointLimitBatch", "_WallBatch"]
    rng = np.random.default_rng(11)
    for _ in range(8):
        config.update(config.random_state(rng) + np.r_[rng.normal(0, 0.2, 6), np.zeros(8)])
        for batch in h._batches:
            batch.evaluate(config)
            got = [(ev.value.copy(), ev.jacobian.copy()) for ev in batch.evals]
            for t, (val, jac) in zip(batch.tasks, got, strict=True):
                ref = t.evaluate(config)
                np.testing.assert_allclose(val, ref.value, atol=1e-13, err_msg=t.name)
                np.testing.assert_allclose(jac, ref.jacobian, atol=1e-13, err_msg=t.name)
            if hasattr(batch, "evaluate_numpy"):
                batch.evaluate_numpy(config)
                for ev, (val, jac) in zip(batch.evals, got, strict=True):
                    np.testing.assert_allclose(ev.value, val, atol=1e-13)
                    np.testing.assert_allclose(ev.jacobian, jac, atol=1e-13)


def test_world_composition_kernel_equals_numpy():
    rng = np.random.default_rng(5)
    for config in (AerialConfiguration(), MovoConfiguration()):
        for _ in range(4):
            x = config.random_state(rng)
            x[: config._n_vehicle] += rng.normal(0.0, 0.3, config._n_vehicle)
            config.update(x)
            for slot in range(len(config.frame_names)):
                p, r, j = config._compose_world_numpy(slot)
                np.testing.assert_allclose(config.positions[slot], p, atol=1e-13)
                np.testing.assert_allclose(config.rotations[slot], r, atol=1e-13)
                np.testing.assert_allclose(config.jacobians[slot], j, atol=1e-13)


def test_solution_tasks_match_evaluations():
    config = AerialConfiguration()
    rng = np.random.default_rng(2)
    x = config.random_state(rng, margin_rad=0.12)  # joints anywhere: some in activation bands
    tasks = aerial_case1(config, x)
    h = Hierarchy(config.make_system(), tasks)
    solver = Solver(h)
    n_active = 0
    for _ in range(30):
        config.update(x)
        sol = solver.step(config, np.zeros(2))
        res = sol.tasks
        assert list(res) == list(h.task_names)
        rates = sol.problem.jacobian @ sol.zeta
        k = 0
        for t, ev in zip(h.tasks, sol.problem.evals, strict=True):
            r = res[t.name]
            np.testing.assert_array_equal(r.rate, rates[h.rows(t.name)])
            np.testing.assert_array_equal(r.value, ev.value)
            if t.is_set_based:
                side = int(sol.problem.set_side[k])
                des = {1: h._upper_safety[k], -1: h._lower_safety[k]}.get(side, ev.value[0])
                assert r.active == bool(sol.active_mask[k])
                n_active += r.active
                np.testing.assert_array_equal(r.desired, [des])
                np.testing.assert_array_equal(r.error, [des - ev.value[0]] if r.active else [0.0])
                k += 1
            else:
                np.testing.assert_array_equal(r.desired, ev.desired)
                np.testing.assert_array_equal(r.error, ev.error)
                assert r.active
        x = x + 0.01 * sol.zeta
    assert n_active > 0  # the set-based branch (active tasks) was exercised


def test_field_of_view_kernel_equals_numpy():
    from companion.tpik.tasks import FieldOfViewTask

    config = AerialConfiguration()
    task = FieldOfViewTask(config)
    rng = np.random.default_rng(9)
    for _ in range(6):
        x = config.random_state(rng)
        x[:6] += rng.normal(0.0, 0.3, 6)
        config.update(x)
        ev = task.evaluate(config)
        got = [a.copy() for a in (ev.value, ev.desired, ev.error, ev.jacobian)]
        ref = task.evaluate_numpy(config)
        for a, b in zip(got, (ref.value, ref.desired, ref.error, ref.jacobian), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-13)


def test_global_pose_kernel_equals_numpy():
    from companion.tpik.tasks import GlobalPoseTask

    config = AerialConfiguration()
    task = GlobalPoseTask(config, "left_ee")
    rng = np.random.default_rng(4)
    for _ in range(8):
        x = config.random_state(rng)
        x[:6] += rng.normal(0.0, 0.5, 6)
        config.update(x)
        q = rng.normal(size=4)
        task.set_reference(np.r_[rng.normal(size=3), q / np.linalg.norm(q)], rng.normal(size=6))
        ev = task.evaluate(config)
        got = [a.copy() for a in (ev.value, ev.desired, ev.error, ev.jacobian)]
        ref = task.evaluate_numpy(config)
        for a, b in zip(got, (ref.value, ref.desired, ref.error, ref.jacobian), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-13)


def test_center_of_mass_kernel_equals_numpy():
    from companion.tpik.tasks import CenterOfMassTask

    rng = np.random.default_rng(6)
    for config in (AerialConfiguration(), MovoConfiguration()):
        task = CenterOfMassTask(config)
        for _ in range(6):
            config.update(config.random_state(rng))
            ev = task.evaluate(config)
            got = [a.copy() for a in (ev.value, ev.error, ev.jacobian)]
            ref = task.evaluate_numpy(config)
            for a, b in zip(got, (ref.value, ref.error, ref.jacobian), strict=True):
                np.testing.assert_allclose(a, b, atol=1e-13)


def test_frame_world_pose_is_pinocchios_placement():
    # the public accessor against Pinocchio's own forward kinematics of the same configuration
    import pinocchio as pin

    rng = np.random.default_rng(8)
    config = AerialConfiguration()
    slot = config.frame_slot("left_ee")
    for _ in range(5):
        x = config.random_state(rng)
        config.update(x)
        p, r = config.frame_world_pose(slot)
        data = config.model.createData()
        pin.framesForwardKinematics(config.model, data, config.pinocchio_configuration())
        oMf = data.oMf[config.model.getFrameId("left_ee")]
        np.testing.assert_allclose(p, oMf.translation, atol=1e-12)
        np.testing.assert_allclose(r, oMf.rotation, atol=1e-12)
        p[0] += 1.0  # a copy: the configuration is not changed through it
        np.testing.assert_allclose(config.frame_world_pose(slot)[0], oMf.translation, atol=1e-12)
