"""Set-based task-priority kinematic control of multi-robot systems (paper, sections 2-3).

Public API::

    from companion.tpik import Agent, MultiRobotSystem, Hierarchy, Solver
    agents = [Agent("base", 6), Agent("left_arm", 4), Agent("right_arm", 4)]
    system = MultiRobotSystem(agents, controlled=[0, 1, 2, 5, *range(6, 14)])  # eq. 4
    hierarchy = Hierarchy(system, tasks, weights={"base": 4.0}, max_velocity=2.0)
    solver = Solver(hierarchy)                      # keeps the active set between steps
    config.update(x)                                # kinematics once per step
    solution = solver.step(config, zeta_u=roll_pitch_rates)   # measured, eq. 5
    solution.zeta, solution.active, solution.tasks["global_pose_left_ee"].error

Build and solve apart: ``problem = build_problem(hierarchy, config, zeta_u)``, then
``solver.solve(problem)``; ``solve_mode(problem, active_mask)`` solves one mode (eq. 6-8).
Call ``warm_up()`` once at start-up: it compiles or loads the numba kernels.

The package knows no robot: tasks read a :class:`RobotConfiguration` (``configuration``), which
the robot models of ``companion.models`` subclass. Every exception it raises derives from
:class:`TpikError` (``errors``). Modules: ``hierarchy``, ``problem``, ``solution``, ``solver``
(compiled), ``reference`` (numpy), ``system``, ``task``, ``tasks``, ``configuration``.
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

# The solver pulls in numba (about 0.8 s to import); the names load on first use so that
# `companion mission check` and other commands that need only the task contract start fast.
_EXPORTS = {
    "companion.tpik.hierarchy": ("Hierarchy",),
    "companion.tpik.problem": ("Problem", "build_problem", "tangent_cone_ok"),
    "companion.tpik.solution": ("Solution", "TaskResult"),
    "companion.tpik.solver": ("Solver", "select_mode", "solve_mode", "warm_up"),
    "companion.tpik.configuration": ("ArmInfo", "RobotConfiguration"),
    "companion.tpik.errors": ("ConfigurationError", "SystemConfigError", "TaskError", "TpikError"),
    "companion.tpik.system": ("Agent", "MultiRobotSystem"),
    "companion.tpik.task": (
        "Cooperation", "EqualityTask", "Role", "SetBasedTask", "SetBounds", "Task", "TaskEval",
        "table1_priority",
    ),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'companion.tpik' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs
    from companion.tpik.configuration import ArmInfo, RobotConfiguration
    from companion.tpik.errors import ConfigurationError, SystemConfigError, TaskError, TpikError
    from companion.tpik.hierarchy import Hierarchy
    from companion.tpik.problem import Problem, build_problem, tangent_cone_ok
    from companion.tpik.solution import Solution, TaskResult
    from companion.tpik.solver import Solver, select_mode, solve_mode, warm_up
    from companion.tpik.system import Agent, MultiRobotSystem
    from companion.tpik.task import (
        Cooperation,
        EqualityTask,
        Role,
        SetBasedTask,
        SetBounds,
        Task,
        TaskEval,
        table1_priority,
    )

__all__ = [
    "TpikError",
    "ConfigurationError",
    "ArmInfo",
    "RobotConfiguration",
    "Agent",
    "MultiRobotSystem",
    "SystemConfigError",
    "Hierarchy",
    "Problem",
    "Solution",
    "Solver",
    "TaskResult",
    "build_problem",
    "select_mode",
    "solve_mode",
    "tangent_cone_ok",
    "warm_up",
    "Cooperation",
    "EqualityTask",
    "Role",
    "SetBasedTask",
    "SetBounds",
    "Task",
    "TaskError",
    "TaskEval",
    "table1_priority",
]
