"""Centre of mass of the arms in the vehicle frame (eq. 49-52): optimization, tight cooperation."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from companion.tpik.configuration import RobotConfiguration
from companion.tpik.task import EqualityTask, Role, TaskEval

from ._com_kernel import com_kernel
from ._common import as_vector, check_config, make_eval

__all__ = ["CenterOfMassTask"]


class CenterOfMassTask(EqualityTask):
    """sigma = ||[c_x^V, c_y^V]|| (eq. 49), m, with c^V the arms' centre of mass in F_V (eq. 50).

    J = (c_x dc_x + c_y dc_y) / sigma (eq. 51-52; Pinocchio's centre-of-mass Jacobian is already
    divided by the total mass). At sigma = 0 the norm is not differentiable: below
    ``guard_m`` the Jacobian is zero (the task is satisfied there), never NaN. The paper lists
    m = 2 but the task function is scalar; m = 1 here. Desired value 0 (align the arms' centre of
    mass with the vehicle's), settable with ``set_reference(desired, rate)``.
    """

    def __init__(
        self,
        config: RobotConfiguration,
        *,
        gain: ArrayLike = 1.0,
        guard_m: float = 1e-6,
        name: str | None = None,
        priority: int | None = None,
    ) -> None:
        self.dim = 1
        super().__init__(
            name or "center_of_mass",
            role=Role.OPTIMIZATION,
            value_agents=list(config.arms),
            gain=gain,
            priority=priority,
        )
        self._config = config
        self.guard_m = float(guard_m)
        self._eval = make_eval(1, 1, config.n)
        self._first = min(a.columns.start for a in config.arms.values())
        self._row = self._eval.jacobian[0, self._first :]
        self._full_row = self._eval.jacobian[0]
        self._coef = np.zeros(2)

    def set_reference(self, desired: ArrayLike, rate: ArrayLike | None = None) -> None:
        """Desired distance (m, >= 0) and its rate (m/s)."""
        self._eval.desired[:] = as_vector(self.name, "desired", desired, 1)
        self._eval.feedforward[:] = 0.0 if rate is None else as_vector(self.name, "rate", rate, 1)

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        """Value, error and Jacobian (compiled kernel; see :meth:`evaluate_numpy`)."""
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        com_kernel(
            config.com_vehicle, config.com_jacobian_vehicle, self._first, self.guard_m, ev.desired,
            ev.value, ev.error, self._full_row,
        )  # fmt: skip
        return ev

    def evaluate_numpy(self, config: RobotConfiguration) -> TaskEval:
        """The same as :meth:`evaluate` in plain floats and numpy (the kernel's reference)."""
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        cx, cy, _ = config.com_vehicle.tolist()
        sigma = math.sqrt(cx * cx + cy * cy)
        ev.value[0] = sigma
        if sigma > self.guard_m:
            jc = config.com_jacobian_vehicle
            coef = self._coef
            coef[0] = cx / sigma
            coef[1] = cy / sigma
            np.dot(coef, jc[0:2, self._first :], out=self._row)
        else:
            ev.jacobian[0] = 0.0
        ev.error[0] = ev.desired[0] - sigma
        return ev
