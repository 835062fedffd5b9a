"""Linear synthetic tasks on a plain state vector, for tests and benchmarks of the solver.

The configuration object is the state vector ``x`` itself (shape (n,)); sigma = C x + offset, so
the Jacobian is the constant C. Real tasks live in ``companion.tpik.tasks``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.tpik.task import EqualityTask, Role, SetBasedTask, SetBounds, TaskEval

__all__ = ["LinearTask", "LinearSetTask"]


class LinearTask(EqualityTask):
    """Equality task sigma = C x + offset with desired value and rate (eq. 3)."""

    def __init__(
        self,
        name: str,
        matrix: ArrayLike,
        *,
        desired: ArrayLike,
        desired_rate: ArrayLike | None = None,
        offset: ArrayLike | None = None,
        role: Role = Role.OPERATIONAL,
        **kwargs: Any,
    ) -> None:
        c = np.atleast_2d(np.asarray(matrix, dtype=float))
        self.dim = c.shape[0]
        self.matrix = c
        self.desired = np.asarray(desired, dtype=float).reshape(self.dim)
        self.desired_rate = (
            np.zeros(self.dim) if desired_rate is None
            else np.asarray(desired_rate, dtype=float).reshape(self.dim)
        )
        self.offset = np.zeros(self.dim) if offset is None else np.asarray(offset, float).reshape(self.dim)
        super().__init__(name, role=role, **kwargs)

    def evaluate(self, config: Any) -> TaskEval:
        x = np.asarray(config, dtype=float)
        value = self.matrix @ x + self.offset
        return TaskEval(
            value=value,
            jacobian=self.matrix,
            error=self.desired - value,
            feedforward=self.desired_rate,
            desired=self.desired,
        )


class LinearSetTask(SetBasedTask):
    """Scalar set-based task sigma = c . x + offset with the thresholds of Fig. 1."""

    def __init__(
        self, name: str, row: ArrayLike, *, bounds: SetBounds, offset: float = 0.0, **kwargs: Any
    ) -> None:
        self.row = np.asarray(row, dtype=float).reshape(1, -1)
        self.offset = float(offset)
        super().__init__(name, bounds=bounds, **kwargs)

    def evaluate(self, config: Any) -> TaskEval:
        x = np.asarray(config, dtype=float)
        value = self.row @ x + self.offset
        z = np.zeros(1)
        return TaskEval(value=value, jacobian=self.row, error=z, feedforward=z, desired=value)


def random_unit_rows(rng: np.random.Generator, m: int, n: int) -> NDArray[np.float64]:
    """m random rows of unit norm (seeded generator)."""
    a = rng.standard_normal((m, n))
    rows: NDArray[np.float64] = a / np.linalg.norm(a, axis=1, keepdims=True)
    return rows
