"""Virtual wall (eq. 23-26): a plane through three points in an arm base frame that the arm's
end effector must stay on one side of; set-based safety task, non-cooperative."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from companion.tpik.configuration import RobotConfiguration
from companion.tpik.task import Role, SetBasedTask, SetBounds, TaskError, TaskEval

from ._common import check_config, make_eval, resolve_frame
from ._wall_kernel import walls_kernel

__all__ = ["VirtualWallTask"]


class VirtualWallTask(SetBasedTask):
    """sigma = n^T (p_E^B - p1) (eq. 23), n = (p2 - p1) x (p3 - p1) / |...| (eq. 24).

    The points are in the base frame of the arm that carries ``frame``; sigma is the signed
    distance (m) of the frame's origin from the plane, positive on the side ``n`` points to.
    J has the arm block n^T J_pos^B and zeros elsewhere (eq. 25-26). Note: eq. 25-26 print a
    minus sign, -n^T J_pos; the derivative of eq. 23 is +n^T J_pos (checked against finite
    differences in the tests), which is what this class uses.

    Args:
        config: the robot configuration.
        frame: the end-effector frame (on an arm), e.g. "left_ee".
        points: three points (3, 3), one a row, in the arm base frame, m; not collinear.
        bounds: thresholds on the distance (m), e.g. SetBounds(lower_safety=0.03,
            lower_activation=0.06) to keep at least 3 cm on the positive side.
        gain: gain while active (1/s).
    """

    def __init__(
        self,
        config: RobotConfiguration,
        frame: str,
        points: ArrayLike,
        *,
        bounds: SetBounds,
        gain: ArrayLike = 1.0,
        name: str | None = None,
        priority: int | None = None,
    ) -> None:
        task_name = name or f"wall_{frame}"
        slot = resolve_frame(task_name, config, frame)
        try:
            arm = config.frame_arm(slot)
        except ValueError as exc:
            raise TaskError(f"task {task_name!r}: field 'frame': {exc}") from None
        try:
            pts = np.asarray(points, dtype=float)
        except (TypeError, ValueError):
            raise TaskError(f"task {task_name!r}: field 'points' must be numbers") from None
        if pts.shape != (3, 3) or not np.all(np.isfinite(pts)):
            raise TaskError(
                f"task {task_name!r}: field 'points' must be three finite 3-D points, shape (3, 3), "
                f"got shape {pts.shape}"
            )
        normal = np.cross(pts[1] - pts[0], pts[2] - pts[0])
        scale = max(float(np.linalg.norm(pts[1] - pts[0])), float(np.linalg.norm(pts[2] - pts[0])))
        norm = float(np.linalg.norm(normal))
        if scale == 0.0 or norm <= 1e-9 * scale * scale:
            raise TaskError(
                f"task {task_name!r}: field 'points' is degenerate (coincident or collinear "
                f"points define no plane): {pts.tolist()}"
            )
        self.dim = 1
        super().__init__(
            task_name,
            bounds=bounds,
            role=Role.SAFETY,
            value_agents=[arm.name],
            gain=gain,
            priority=priority,
        )
        self._config = config
        self.frame = frame
        self.points = pts
        self.normal = normal / norm
        """Unit normal n in the arm base frame (eq. 24)."""
        p_b, r_b = config.rigid_frame_in_vehicle(arm.base_frame)
        # sigma = n_V . p_E^V - offset, with n_V = R_B^V n (constant), offset = n.p1 + n_V.p_B^V.
        n_v = r_b @ self.normal
        self._n_v = n_v
        self._nx, self._ny, self._nz = n_v.tolist()
        self._offset = float(self.normal @ pts[0] + n_v @ p_b)
        self._slot = slot
        self._cols = arm.columns
        self._eval = make_eval(1, 1, config.n)
        self._row = self._eval.jacobian[0, arm.columns]

    def evaluate(self, config: RobotConfiguration) -> TaskEval:
        if config is not self._config:
            check_config(self, config)
        (px, py, pz), j_pos = config.vehicle_point(self._slot)
        self._eval.value[0] = self._nx * px + self._ny * py + self._nz * pz - self._offset
        np.dot(self._n_v, j_pos, out=self._row)
        return self._eval

    @staticmethod
    def distance_bounds(safety_m: float, activation_m: float) -> SetBounds:
        """Bounds keeping the point at least ``safety_m`` on the positive side of the plane."""
        if not (math.isfinite(safety_m) and math.isfinite(activation_m)):
            raise TaskError("virtual wall: thresholds must be finite")
        return SetBounds(lower_safety=safety_m, lower_activation=activation_m)

    @classmethod
    def _batch(cls, tasks: list[VirtualWallTask]) -> _WallBatch | None:
        """One vectorised evaluation of several walls on one configuration (the solver groups the
        set-based rows of a kind; see ``solver.Hierarchy``)."""
        if len({id(t._config) for t in tasks}) != 1:
            return None
        return _WallBatch(tasks)


class _WallBatch:
    """Virtual walls evaluated together, two matrix products per end-effector frame (eq. 23-26):
    sigma = N_f p_f^V - offsets, J_arm = N_f J_pos,f^V, with N_f the stacked normals n_V of the
    walls on frame f (their rows are contiguous in this batch's arrays).

    Owns one TaskEval per task (views of its arrays), distinct from the tasks' own buffers."""

    def __init__(self, tasks: list[VirtualWallTask]) -> None:
        self.tasks = tasks
        self._first = tasks[0]
        config = tasks[0]._config
        self._config = config
        k, n = len(tasks), config.n
        order = sorted(range(k), key=lambda i: tasks[i]._slot)  # rows grouped by frame
        row_of = {i: r for r, i in enumerate(order)}
        self.values = np.zeros(k)
        self.jacobian = np.zeros((k, n))
        self._offset = np.asarray([tasks[i]._offset for i in order])
        # (slot, value rows view, Jacobian rows view (arm columns), stacked normals (k_f, 3))
        self._groups = []
        start = 0
        for slot in dict.fromkeys(tasks[i]._slot for i in order):
            rows = [i for i in order if tasks[i]._slot == slot]
            stop = start + len(rows)
            cols = tasks[rows[0]]._cols
            normals = np.ascontiguousarray(np.stack([tasks[i]._n_v for i in rows]))
            self._groups.append(
                (slot, self.values[start:stop], self.jacobian[start:stop, cols], normals, cols)
            )
            start = stop
        self.evals = [
            TaskEval(self.values[r : r + 1], self.jacobian[r : r + 1], np.zeros(1), np.zeros(1),
                     self.values[r : r + 1])
            for r in (row_of[i] for i in range(k))
        ]

    def evaluate(self, config: RobotConfiguration) -> None:
        if config is not self._config:
            check_config(self._first, config)
        v_pos, v_jac = config.frame_positions_in_vehicle, config.frame_jacobians_in_vehicle
        g = self._groups
        if len(g) == 2:  # walls on two frames (both arms): one compiled call
            (s0, _, _, n0, c0), (s1, _, _, n1, c1) = g
            walls_kernel(
                v_pos[s0], v_jac[s0], n0, c0.start, c0.stop, v_pos[s1], v_jac[s1], n1, c1.start,
                c1.stop, self._offset, self.values, self.jacobian,
            )  # fmt: skip
        else:
            self.evaluate_numpy(config)

    def evaluate_numpy(self, config: RobotConfiguration) -> None:
        """:meth:`evaluate` in numpy, for any number of frames (the kernel's reference)."""
        if config is not self._config:
            check_config(self._first, config)
        v_pos, v_jac = config.frame_positions_in_vehicle, config.frame_jacobians_in_vehicle
        for slot, val, jrows, normals, cols in self._groups:
            np.matmul(normals, v_pos[slot], out=val)
            np.matmul(normals, v_jac[slot][0:3, cols], out=jrows)
        self.values -= self._offset
