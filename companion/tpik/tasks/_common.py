"""Helpers shared by the task modules: validation, references, quaternion errors in plain floats.

Buffers: every task preallocates its arrays and one :class:`TaskEval`, refills them in place on
each ``evaluate`` and returns the same object. The arrays of a TaskEval are therefore valid until
the next ``evaluate`` of the same task: copy what you keep across steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from companion.tpik.configuration import ModelError, RobotConfiguration
from companion.tpik.task import EqualityTask, TaskError, TaskEval

__all__ = [
    "make_eval",
    "check_config",
    "as_vector",
    "as_unit_quaternion",
    "quaternion_wxyz",
    "quaternion_error",
    "resolve_frame",
    "ReferencedTask",
]


def make_eval(m_value: int, m: int, n: int) -> TaskEval:
    """A TaskEval with zeroed buffers: value and desired (m_value,), the others (m,) / (m, n)."""
    return TaskEval(
        value=np.zeros(m_value),
        jacobian=np.zeros((m, n)),
        error=np.zeros(m),
        feedforward=np.zeros(m),
        desired=np.zeros(m_value),
    )


def check_config(task: Any, config: Any) -> None:
    """The configuration passed to evaluate must be the one the task was built for."""
    if config is not task._config:
        raise TaskError(
            f"task {task.name!r}: field 'config' must be the configuration the task was built "
            f"with ({type(task._config).__name__} id {id(task._config)}), got {type(config).__name__}"
        )


def resolve_frame(task_name: str, config: RobotConfiguration, frame: str) -> int:
    """Slot of ``frame`` in ``config``, turning unknown names into a TaskError naming the task."""
    try:
        return config.frame_slot(frame)
    except ModelError as exc:
        raise TaskError(f"task {task_name!r}: field 'frame': {exc}") from None


def as_vector(task_name: str, field: str, value: ArrayLike, size: int) -> NDArray[np.float64]:
    """A finite float vector of the given size, or a TaskError naming the task and field."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise TaskError(f"task {task_name!r}: field {field!r} must be numbers, got {value!r}") from None
    if arr.shape != (size,):
        raise TaskError(
            f"task {task_name!r}: field {field!r} has {arr.size} entries, expected {size}"
        )
    if not np.all(np.isfinite(arr)):
        raise TaskError(f"task {task_name!r}: field {field!r} must be finite, got {arr.tolist()}")
    return arr


def as_unit_quaternion(task_name: str, field: str, value: ArrayLike) -> NDArray[np.float64]:
    """A unit quaternion (w, x, y, z) with w >= 0; rejects non-finite or far-from-unit input."""
    q = as_vector(task_name, field, value, 4)
    norm = float(np.linalg.norm(q))
    if not 0.9 < norm < 1.1:
        raise TaskError(
            f"task {task_name!r}: field {field!r} must be a unit quaternion (w, x, y, z), "
            f"got norm {norm:.4g}"
        )
    q = q / norm
    return q if q[0] >= 0.0 else -q


def quaternion_wxyz(rotation: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix: Pinocchio's conversion
    (``pinocchio.Quaternion``), with the sign fixed so the error of eq. 29-30 is continuous."""
    x, y, z, w = pin.Quaternion(np.ascontiguousarray(rotation, dtype=np.float64)).coeffs().tolist()
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        norm = -norm
    return w / norm, x / norm, y / norm, z / norm


def quaternion_error(
    desired: Sequence[float] | NDArray[np.float64],
    actual: tuple[float, float, float, float],
) -> tuple[float, float, float, float]:
    """Quaternion error Q_d * Q^-1 = (eta_e, eps_e), sign chosen so that eta_e >= 0 (eq. 27-31).

    With omega the angular velocity in the frame the quaternions are expressed in, the vector
    part eps_e obeys d eps_e / dt = -1/2 (eta_e I + S(eps_e)) omega for a constant Q_d, and
    eps_e = eta eps_d - eta_d eps - eps_d x eps (Siciliano et al. 2009, eq. 3.91).
    """
    wd, xd, yd, zd = float(desired[0]), float(desired[1]), float(desired[2]), float(desired[3])
    w, x, y, z = actual
    eta = wd * w + xd * x + yd * y + zd * z
    ex = w * xd - wd * x - (yd * z - zd * y)
    ey = w * yd - wd * y - (zd * x - xd * z)
    ez = w * zd - wd * z - (xd * y - yd * x)
    if eta < 0.0:
        return -eta, -ex, -ey, -ez
    return eta, ex, ey, ez


def unit(task_name: str, field: str, v: NDArray[np.float64]) -> NDArray[np.float64]:
    norm = math.sqrt(float(v @ v))
    if norm < 1e-12:
        raise TaskError(f"task {task_name!r}: field {field!r} is a zero vector")
    return v / norm


class ReferencedTask(EqualityTask):
    """The reference handling shared by the pose tasks (global pose, arm pose, relative pose,
    position): one copy of ``set_reference`` and ``hold_current``.

    A task of dimension 6 tracks a pose: desired [p (3) m, Q (4) wxyz] (the quaternion made unit
    with w >= 0) and rate [v (3) m/s, omega (3) rad/s]; any other dimension m tracks a vector:
    desired (m,) and rate (m,). The frame both are expressed in is the task's (see each class).
    Until a reference is set, the first evaluation holds the current value
    (:meth:`hold_current`), so a task built without one holds still. Subclasses set ``dim`` and
    ``_eval`` (``make_eval``) and implement :meth:`current_reference`.
    """

    _eval: TaskEval
    _desired_set: bool = False
    _desired_floats: tuple[float, ...] = ()

    def current_reference(self) -> NDArray[np.float64]:
        """The task value at the last update, shaped as ``set_reference``'s ``desired``."""
        raise NotImplementedError

    def set_reference(self, desired: ArrayLike, rate: ArrayLike | None = None) -> None:
        """Desired value and its rate (feedforward), in the task's frame (see the class)."""
        ev = self._eval
        if self.dim == 6:
            d = as_vector(self.name, "desired", desired, 7)
            q = as_unit_quaternion(self.name, "desired quaternion", d[3:])
            ev.desired[0:3] = d[0:3]
            ev.desired[3:7] = q
            ev.feedforward[:] = np.zeros(6) if rate is None else as_vector(self.name, "rate", rate, 6)
        else:
            ev.desired[:] = as_vector(self.name, "desired", desired, self.dim)
            ev.feedforward[:] = 0.0 if rate is None else as_vector(self.name, "rate", rate, self.dim)
        self._desired_floats = tuple(ev.desired.tolist())
        self._desired_set = True

    def hold_current(self) -> None:
        """Make the current value (last update) the desired one, with zero rate."""
        self.set_reference(self.current_reference())
