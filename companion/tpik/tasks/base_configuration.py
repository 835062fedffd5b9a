"""Mobile base configuration optimization (eq. 46-48, eq. 54 for the Movo): place the vehicle
relative to an auxiliary frame F_A; optimization task."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from companion.tpik.configuration import RobotConfiguration
from companion.tpik.task import EqualityTask, Role, TaskError, TaskEval

from ._common import as_vector, check_config, make_eval, resolve_frame

__all__ = ["BaseConfigurationTask", "euler_zyx_of"]


def euler_zyx_of(r: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad of a rotation matrix, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))
    return math.atan2(float(r[2, 1]), float(r[2, 2])), pitch, math.atan2(float(r[1, 0]), float(r[0, 0]))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class BaseConfigurationTask(EqualityTask):
    """sigma = [L_p p_V^A; L_o phi_V^A] (eq. 46), m = m_p + m_o.

    p_V^A = R_A^T (p_V - p_A) (m) and phi_V^A the ZYX Euler angles (rad) of R_A^T R_V.
    Jacobian (eq. 47-48): [L_p R_A^T J_V,pos; L_o T_A^-1 R_A^T J_V,ori] on the vehicle columns,
    zero on the arms, where J_V is the vehicle frame's Jacobian (aerial: [I 0; 0 T(phi_V)],
    eq. 47). The factor T_A^-1 (the Euler-rate map of phi_V^A) makes the orientation rows the
    exact rates of phi_V^A; with L_o = [0 0 1] and vertical F_A and F_V (the Movo, eq. 54) it is
    the identity and the rows reduce to eq. 47.

    Auxiliary frame: ``auxiliary="ee_midpoint"`` (section 7.2): origin at the mid-point of the two
    end effectors, z up, y from the right hand to the left (horizontal), x = y x z; the motion of
    F_A due to the arms is ignored in the Jacobian, as the paper does, so the task is loose
    (value: vehicle; target: arms). ``auxiliary="fixed"``: F_A set by :meth:`set_auxiliary_frame`
    (default the world), non-cooperative.

    ``set_reference(desired (m,), rate (m,))``: the selected coordinates of the vehicle in F_A
    (m, rad); the orientation error is wrapped to [-pi, pi).
    """

    def __init__(
        self,
        config: RobotConfiguration,
        *,
        position_selection: ArrayLike = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        orientation_selection: ArrayLike = ((0.0, 0.0, 1.0),),
        auxiliary: str = "ee_midpoint",
        frames: tuple[str, str] = ("left_ee", "right_ee"),
        gain: ArrayLike = 1.0,
        name: str | None = None,
        priority: int | None = None,
    ) -> None:
        task_name = name or "base_configuration"
        lp = self._selection(task_name, "position_selection", position_selection)
        lo = self._selection(task_name, "orientation_selection", orientation_selection)
        if lp.shape[0] + lo.shape[0] == 0:
            raise TaskError(f"task {task_name!r}: the selection matrices select nothing")
        if auxiliary not in ("ee_midpoint", "fixed"):
            raise TaskError(
                f"task {task_name!r}: field 'auxiliary' must be 'ee_midpoint' or 'fixed', "
                f"got {auxiliary!r}"
            )
        target: list[str] = []
        slots: list[int] = []
        if auxiliary == "ee_midpoint":
            slots = [resolve_frame(task_name, config, f) for f in frames]
            target = [a.name for a in (config.carrying_arm(s) for s in slots) if a is not None]
        self.dim = lp.shape[0] + lo.shape[0]
        super().__init__(
            task_name,
            role=Role.OPTIMIZATION,
            value_agents=["base"],
            target_agents=target,
            gain=gain,
            priority=priority,
        )
        self._config = config
        self.position_selection = lp
        self.orientation_selection = lo
        self.auxiliary = auxiliary
        self._slots = slots
        self._mp = lp.shape[0]
        self._p_a = np.zeros(3)
        self._r_a = np.eye(3)
        self._eval = make_eval(self.dim, self.dim, config.n)

    @staticmethod
    def _selection(task_name: str, field: str, value: ArrayLike) -> np.ndarray:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise TaskError(f"task {task_name!r}: field {field!r} must be numbers") from None
        if arr.size == 0:
            return np.zeros((0, 3))
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] > 3 or not np.all(np.isfinite(arr)):
            raise TaskError(
                f"task {task_name!r}: field {field!r} must be a finite (k, 3) matrix, k <= 3, "
                f"got shape {arr.shape}"
            )
        return arr

    def set_auxiliary_frame(self, position: ArrayLike, rotation: ArrayLike) -> None:
        """F_A in the world (for ``auxiliary="fixed"``): position (3) m, rotation matrix (3, 3)."""
        p = as_vector(self.name, "auxiliary position", position, 3)
        r = np.asarray(rotation, dtype=float)
        if r.shape != (3, 3) or not np.all(np.isfinite(r)):
            raise TaskError(f"task {self.name!r}: field 'auxiliary rotation' must be a finite 3x3")
        if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise TaskError(f"task {self.name!r}: field 'auxiliary rotation' is not a rotation")
        self._p_a, self._r_a = p, r

    def auxiliary_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """F_A (position m, rotation) at the last update."""
        if self.auxiliary == "fixed":
            return self._p_a, self._r_a
        cfg = self._config
        v_pos = cfg.frame_positions_in_vehicle
        pl, pr = v_pos[self._slots[0]], v_pos[self._slots[1]]
        rv = cfg.vehicle_rotation
        d = rv @ (pl - pr)
        dx, dy = float(d[0]), float(d[1])
        norm = math.hypot(dx, dy)
        if norm < 1e-9:
            raise TaskError(
                f"task {self.name!r}: the end effectors are vertically aligned; the auxiliary "
                "frame's heading is undefined"
            )
        yx, yy = dx / norm, dy / norm
        rot = np.array(((yy, yx, 0.0), (-yx, yy, 0.0), (0.0, 0.0, 1.0)))
        return cfg.vehicle_position + rv @ (0.5 * (pl + pr)), rot

    def set_reference(self, desired: ArrayLike, rate: ArrayLike | None = None) -> None:
        """Desired [L_p p_V^A (m_p) m, L_o phi_V^A (m_o) rad] and its rate."""
        self._eval.desired[:] = as_vector(self.name, "desired", desired, self.dim)
        self._eval.feedforward[:] = (
            0.0 if rate is None else as_vector(self.name, "rate", rate, self.dim)
        )

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        if config is not self._config:
            check_config(self, config)
        ev = self._eval
        p_a, r_a = self.auxiliary_frame()
        r_at = r_a.T
        mp = self._mp
        jv = config.vehicle_jacobian
        if mp:
            ev.value[:mp] = self.position_selection @ (r_at @ (config.vehicle_position - p_a))
            ev.jacobian[:mp] = self.position_selection @ (r_at @ jv[0:3])
            ev.error[:mp] = ev.desired[:mp] - ev.value[:mp]
        if self.dim > mp:
            roll, pitch, yaw = euler_zyx_of(r_at @ config.vehicle_rotation)
            cp = math.cos(pitch)
            if abs(cp) < 1e-6:
                raise TaskError(
                    f"task {self.name!r}: relative pitch at +-90 deg, Euler rates undefined"
                )
            cy, sy, tp = math.cos(yaw), math.sin(yaw), math.tan(pitch)
            t_inv = np.array(((cy / cp, sy / cp, 0.0), (-sy, cy, 0.0), (cy * tp, sy * tp, 1.0)))
            lo = self.orientation_selection
            ev.value[mp:] = lo @ np.array((roll, pitch, yaw))
            ev.jacobian[mp:] = lo @ (t_inv @ (r_at @ jv[3:6]))
            for i in range(mp, self.dim):
                ev.error[i] = _wrap(float(ev.desired[i] - ev.value[i]))
        return ev
