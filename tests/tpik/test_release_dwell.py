"""The release dwell backs off for a chattering task, and activation is never delayed.

A joint-limit-like set task sits in its activation band while a goal task pulls it outward and
inward on alternate steps (the solution without the limit pushes it out, then in): the worst case
for chattering. With the fixed 5-step dwell it is released at every inward step it may be, and
activated again at the next; with the back-off (the default) its dwell doubles each time it comes
back within its dwell, so it switches a few times a second at most. Both ways it is active at
every step where the solution without it would move it outward (the tangent cone, eq. 6's
activation: safety is never traded for fewer switches).
"""

from __future__ import annotations

import numpy as np
import pytest

from companion.tpik import Hierarchy, MultiRobotSystem, Solver
from companion.tpik._synthetic import LinearSetTask, LinearTask
from companion.tpik.system import Agent
from companion.tpik.task import SetBounds, TaskError

X_IN_BAND = np.array([0.95, 0.0, 0.0])  # between activation 0.9 and safety 1.0


def _fly(steps: int, **dwell) -> tuple[Solver, list[bool], list[bool]]:
    system = MultiRobotSystem([Agent("a", 3)], controlled=[0, 1])
    lim = LinearSetTask("lim", [1.0, 0.0, 0.0], bounds=SetBounds(-1.0, -0.9, 0.9, 1.0),
                        value_agents=["a"])
    goal = LinearTask("goal", [[1.0, 1.0, 0.0]], desired=[5.0], value_agents=["a"])
    solver = Solver(Hierarchy(system, [lim, goal], **dwell))
    outward, active = [], []
    for k in range(steps):
        goal.desired[:] = 5.0 if k % 2 == 0 else -5.0  # without the limit: out, in, out, ...
        sol = solver.step(X_IN_BAND, np.zeros(1))
        outward.append(k % 2 == 0)
        active.append(bool(sol.active_mask[0]))
    return solver, outward, active


def test_a_fixed_dwell_lets_the_worst_case_chatter():
    solver, outward, active = _fly(600, release_dwell=5, release_dwell_max=5)
    assert all(a for o, a in zip(outward, active, strict=True) if o)
    assert solver.mode_switches >= 150  # released at every inward step past its 5-step dwell


def test_the_backed_off_dwell_bounds_the_switches_and_never_delays_an_activation():
    solver, outward, active = _fly(600)  # defaults: release_dwell 5, release_dwell_max 160
    assert all(a for o, a in zip(outward, active, strict=True) if o)
    # dwell 5, 10, 20, 40, 80, 160, 160...: 6 releases in the first 315 steps, then one per 161
    assert 8 <= solver.mode_switches <= 20, solver.mode_switches
    assert solver.release_dwell_steps[0] == 160


def test_the_dwell_comes_back_after_a_rest():
    solver, _, _ = _fly(600)
    assert solver.release_dwell_steps[0] == 160
    # inward for longer than release_dwell_max: released and rested, the dwell is 5 again
    h = solver.hierarchy
    goal = h.tasks[1]
    goal.desired[:] = -5.0
    for _ in range(200 + 160):
        solver.step(X_IN_BAND, np.zeros(1))
    assert not solver.active_mask[0]
    assert solver.release_dwell_steps[0] == 5


@pytest.mark.parametrize("bad", [4, 0, 2.5, True, "160"])
def test_a_bad_release_dwell_max_is_refused(bad):
    system = MultiRobotSystem([Agent("a", 3)], controlled=[0, 1])
    lim = LinearSetTask("lim", [1.0, 0.0, 0.0], bounds=SetBounds(-1.0, -0.9, 0.9, 1.0),
                        value_agents=["a"])
    with pytest.raises(TaskError, match="release_dwell_max"):
        Hierarchy(system, [lim], release_dwell=5, release_dwell_max=bad)
