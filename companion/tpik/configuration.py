"""One kinematic configuration per control step, shared by every task (pink/mink style).

The tasks of ``companion.tpik.tasks`` read the robot only through this interface; the concrete
robots (``companion.models``: the aerial manipulator of section 6, the Movo of section 7)
subclass it. A :class:`RobotConfiguration` owns a Pinocchio model and its data. :meth:`RobotConfiguration.update`
takes the paper's state vector (``x`` of eq. 17 for the aerial robot, ``s`` of eq. 53 for the
Movo) and runs the Pinocchio kinematics **once**: forward kinematics, joint Jacobians, and the
placement and Jacobian of every tracked frame. Tasks only read from it; ``x`` is read-only.

Both robots carry their arms rigidly on the vehicle frame F_V, so the kinematics is evaluated
with F_V at the origin: Pinocchio then gives each frame's pose and arm Jacobian directly in F_V
(``vehicle_relative``), which is what most tasks need (walls, arm poses, relative pose, field
of view, manipulability, centre of mass). World quantities, in the paper's velocity coordinates
``zeta`` (eq. 18: world linear velocity of the vehicle, Euler-angle rates, joint rates), are
composed from these and the vehicle pose on first use in a step (``positions``, ``rotations``,
``jacobians``): p = p_V + R_V p^V, R = R_V R^V, and J = [J_V,pos - S(R_V p^V) J_V,ori,
R_V J^V_pos; J_V,ori, R_V J^V_ori] (eq. 29-31), the vehicle block in zeta coordinates.

Frames are registered once, when tasks are built (:meth:`RobotConfiguration.frame_slot`), and
afterwards are addressed by an integer slot, so evaluating a task does no name lookups.

Conventions: world frame NWU, vehicle body frame FLU (``aerial_interfaces.frames``), metres, radians,
quaternions (w, x, y, z). Jacobians are (6, n): rows 0-2 the linear velocity of the frame
origin, rows 3-5 the angular velocity of the frame, in the frame they are expressed in.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from companion.tpik._configuration_kernel import compose_world_kernel
from companion.tpik.errors import ConfigurationError, ModelError
from companion.tpik.system import Agent, MultiRobotSystem

__all__ = ["ConfigurationError", "ModelError", "ArmInfo", "RobotConfiguration"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class ArmInfo:
    """One arm (agent) of a dual-arm system.

    name: agent name ("left_arm" / "right_arm").
    base_frame: name of the arm base frame F_{*,B}.
    ee_frame: name of the end-effector frame F_{*,E}.
    columns: slice of the state / zeta vector holding the arm joints.
    joint_names: names of the arm joints, in state order.
    """

    name: str
    base_frame: str
    ee_frame: str
    columns: slice
    joint_names: tuple[str, ...]


class RobotConfiguration:
    """Kinematics of a mobile dual-arm robot at one state; subclasses set up the model.

    Subclasses must, before calling :meth:`_finish_init`, set: ``model`` (pin.Model), ``n``,
    ``agent_names``, ``agent_sizes``, ``state_names``, ``controlled_indices``,
    ``uncontrolled_indices``, ``arms`` (dict name -> ArmInfo), ``vehicle_frame`` and
    ``state_lower`` / ``state_upper`` (limits of each state variable, +-inf when none), and
    implement :meth:`_to_pinocchio` (vehicle pose from the state, arm joints into the
    vehicle-origin q), :meth:`_fill_zeta_map` (zeta -> Pinocchio velocity at the vehicle
    origin), :meth:`_vehicle_block` (vehicle Jacobian) and :meth:`pinocchio_configuration`.

    Per-step outputs (valid until the next :meth:`update`; copy what you keep):
    ``positions[slot]``, ``rotations[slot]``, ``jacobians[slot]`` (world, zeta coordinates),
    ``vehicle_relative(slot)``, ``vehicle_point(slot)``, ``vehicle_rotation_of(slot)`` (in F_V),
    ``vehicle_position``, ``vehicle_rotation``, ``vehicle_euler``, ``vehicle_jacobian``,
    ``vehicle_angular_map`` (+ ``_derivatives``), ``com_vehicle``, ``com_jacobian_vehicle``.
    """

    model: pin.Model
    n: int
    agent_names: tuple[str, ...]
    agent_sizes: tuple[int, ...]
    state_names: tuple[str, ...]
    controlled_indices: NDArray[np.intp]
    uncontrolled_indices: NDArray[np.intp]
    arms: dict[str, ArmInfo]
    vehicle_frame: str
    state_lower: NDArray[np.float64]
    state_upper: NDArray[np.float64]
    vehicle_orientation_columns: tuple[int, ...]
    """State indices of the vehicle orientation coordinates (columns of ``vehicle_angular_map``)."""

    def _finish_init(self) -> None:
        self._data_v = self.model.createData()  # kinematics with F_V at the origin (hot path)
        self._data_w = self.model.createData()  # world kinematics, on demand (logs, viewers)
        # data.com[0] is a view of Pinocchio's storage (fixed size, never reallocated): bind it
        # once instead of converting the std::vector element every step
        self._com_view = self._data_v.com[0]
        self._dw_step = -1
        self.agent_slices: dict[str, slice] = {}
        start = 0
        for name, size in zip(self.agent_names, self.agent_sizes, strict=True):
            self.agent_slices[name] = slice(start, start + size)
            start += size
        if start != self.n:
            raise ModelError(f"agents cover {start} state variables, expected n = {self.n}")
        self._state_index = {name: i for i, name in enumerate(self.state_names)}
        self._x = np.zeros(self.n)
        self._shape_n = (self.n,)
        self._x_view = self._x.view()
        self._x_view.flags.writeable = False
        self._q_vehicle = pin.neutral(self.model)
        # Tracked frames and their per-step quantities.
        self._frame_names: list[str] = []
        self._frame_ids: list[int] = []
        self._frame_arm: list[ArmInfo | None] = []
        self._v_pos: list[NDArray[np.float64]] = []
        self._v_rot: list[NDArray[np.float64]] = []
        self._v_jac: list[NDArray[np.float64]] = []
        self._v_pos_all: NDArray[np.float64] = np.zeros((0, 3))
        self._v_rot_all: NDArray[np.float64] = np.zeros((0, 3, 3))
        self._v_jac_all: NDArray[np.float64] = np.zeros((0, 6, self.model.nv))
        self._frames_version = 0
        self._w_step: list[int] = []
        self._pt_step: list[int] = []
        self._pt: list[tuple[tuple[float, float, float], NDArray[np.float64]]] = []
        self._w_pos: list[NDArray[np.float64]] = []
        self._w_rot: list[NDArray[np.float64]] = []
        self._w_jac: list[NDArray[np.float64]] = []
        self.positions = _Lazy(self._world_position)
        """World position (3,) m of each tracked frame, by slot: ``config.positions[slot]``."""
        self.rotations = _Lazy(self._world_rotation)
        """World rotation (3, 3) of each tracked frame, by slot."""
        self.jacobians = _Lazy(self._world_jacobian)
        """World Jacobian (6, n) in zeta coordinates of each tracked frame, by slot."""
        self._step = 0
        # Rigid frames on the vehicle (arm bases): constant placement in the vehicle frame.
        self._rigid: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        vid = self.model.getFrameId(self.vehicle_frame)
        self._vehicle_fid = vid
        self.vehicle_position = np.zeros(3)
        """World position p_V of the vehicle frame F_V, m."""
        self.vehicle_rotation = np.eye(3)
        """World rotation R_V of the vehicle frame."""
        self.vehicle_euler = np.zeros(3)
        """(roll, pitch, yaw) of F_V, ZYX convention, rad."""
        self._vehicle_jacobian = np.zeros((6, self.n))
        self._vj_step = -1
        self.vehicle_angular_map = np.zeros((3, len(self.vehicle_orientation_columns)))
        """Omega: d omega_V^V / d(orientation rates), the vehicle's body angular velocity per unit
        rate of each orientation coordinate, in the vehicle frame (aerial: E = R^T T, eq. 31)."""
        self._com_vehicle = np.zeros(3)
        self._com_jacobian_vehicle = np.zeros((3, self.n))
        self._com_step = -1
        self._bd_step = -1
        self._bd = np.zeros((6, 6))
        self._zeta_map = np.eye(self.n)
        self._tmp6n = np.zeros((6, self.n))
        self._dmap_step = -1
        self._dmap = np.zeros((self._dmap_idx.size, 3, len(self.vehicle_orientation_columns)))
        self.arm_mass_kg = float(sum(inertia.mass for inertia in self.model.inertias))
        if self.arm_mass_kg <= 0.0:
            raise ModelError("the model carries no mass: the centre of mass is undefined")
        for arm in self.arms.values():
            self.frame_slot(arm.ee_frame)
            self._rigid_placement(arm.base_frame)
        self._updated = False

    # ------------------------------------------------------------------ names
    @property
    def x(self) -> NDArray[np.float64]:
        """The state of the last :meth:`update` (read-only view)."""
        return self._x_view

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Names of the tracked frames, by slot."""
        return tuple(self._frame_names)

    def _check_frame(self, name: str) -> int:
        if not isinstance(name, str) or not self.model.existFrame(name):
            valid = sorted(f.name for f in self.model.frames if f.name != "universe")
            raise ModelError(f"unknown frame {name!r}; valid frames: {', '.join(valid)}")
        return int(self.model.getFrameId(name))

    def frame_slot(self, name: str) -> int:
        """Slot of a frame, registering it for tracking (placement and Jacobian) if needed."""
        if name in self._frame_names:
            return self._frame_names.index(name)
        fid = self._check_frame(name)
        self._frame_names.append(name)
        self._frame_ids.append(fid)
        self._frame_arm.append(self._arm_of_frame(fid))
        self._grow_frame_arrays()
        self._w_step.append(-1)
        self._pt_step.append(-1)
        self._pt.append(((0.0, 0.0, 0.0), np.zeros((3, 0))))
        self._w_pos.append(np.zeros(3))
        self._w_rot.append(np.eye(3))
        self._w_jac.append(np.zeros((6, self.n)))
        if self._step > 0:  # keep the configuration consistent: fill the new frame now
            self.update(self._x.copy())
        return len(self._frame_names) - 1

    def _grow_frame_arrays(self) -> None:
        """One more slot in the stacked per-frame arrays (p^V (F, 3), R^V (F, 3, 3), J^V
        (F, 6, nv)); ``_v_pos`` / ``_v_rot`` / ``_v_jac`` are views of their rows, refilled in
        place by :meth:`update`, so that a compiled step (``companion.tpik._fused``) reads every
        tracked frame from three arrays. ``_frames_version`` counts the reallocations."""
        f = len(self._v_pos) + 1
        pos = np.zeros((f, 3))
        rot = np.zeros((f, 3, 3))
        jac = np.zeros((f, 6, self.model.nv))
        if f > 1:  # keep the filled slots (a frame registered after an update)
            pos[:-1] = self._v_pos_all
            rot[:-1] = self._v_rot_all
            jac[:-1] = self._v_jac_all
        rot[-1] = np.eye(3)
        self._v_pos_all, self._v_rot_all, self._v_jac_all = pos, rot, jac
        self._v_pos[:] = list(pos)
        self._v_rot[:] = list(rot)
        self._v_jac[:] = list(jac)
        self._frames_version += 1

    def _arm_of_frame(self, fid: int) -> ArmInfo | None:
        """The arm whose joints move frame ``fid`` (None for frames rigid on the vehicle)."""
        joint = self.model.frames[fid].parentJoint
        support = [self.model.idx_vs[j] for j in self.model.supports[joint] if j > 0]
        cols = {v for v in support}
        for arm in self.arms.values():
            if cols & set(range(arm.columns.start, arm.columns.stop)):
                return arm
        return None

    def frame_arm(self, slot: int) -> ArmInfo:
        """The arm that carries tracked frame ``slot``; ModelError if it is not on an arm."""
        arm = self._frame_arm[slot]
        if arm is None:
            raise ModelError(
                f"frame {self._frame_names[slot]!r} is not carried by an arm; arm frames: "
                f"{', '.join(a.ee_frame for a in self.arms.values())}"
            )
        return arm

    def carrying_arm(self, slot: int) -> ArmInfo | None:
        """The arm that carries tracked frame ``slot``, or None for a frame rigid on the vehicle."""
        return self._frame_arm[slot]

    @property
    def n_vehicle(self) -> int:
        """Number of vehicle state variables: the leading block of x and zeta (6 for both robots)."""
        return self._n_vehicle

    @property
    def frame_positions_in_vehicle(self) -> Sequence[NDArray[np.float64]]:
        """p^V (3,) m of every tracked frame in F_V, by slot, at the last :meth:`update`.

        Rows of one stacked array, refilled in place by each update: copy what you keep."""
        return self._v_pos

    @property
    def frame_rotations_in_vehicle(self) -> Sequence[NDArray[np.float64]]:
        """R^V (3, 3) of every tracked frame relative to F_V, by slot (no copy, this step)."""
        return self._v_rot

    @property
    def frame_jacobians_in_vehicle(self) -> Sequence[NDArray[np.float64]]:
        """Pinocchio's frame Jacobian (6, nv) with F_V at the origin, by slot: rows linear then
        angular velocity in F_V (LOCAL_WORLD_ALIGNED); its arm columns are J^V of eq. 25, 32,
        36, 40 (see :meth:`vehicle_relative`). No copy, valid this step."""
        return self._v_jac

    def vehicle_relative(self, slot: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(p^V (3,), J^V (6, n_arm)) of tracked frame ``slot`` on an arm, in the vehicle frame.

        p^V = R_V^T (p - p_V); J^V: the velocity of the frame relative to the vehicle, in F_V,
        per joint rate of the arm that carries it (the arm-base Jacobians of eq. 25, 32, 36, 40
        up to the constant arm-base rotation). The vehicle columns of the relative velocity are
        exactly zero (arms are mounted rigidly on F_V). Views, no copy (refilled by each update).
        """
        arm = self._frame_arm[slot]
        if arm is None:
            arm = self.frame_arm(slot)  # raises with the message
        return self._v_pos[slot], self._v_jac[slot][:, arm.columns]

    def vehicle_point(self, slot: int) -> tuple[tuple[float, float, float], NDArray[np.float64]]:
        """((x, y, z) of p^V as floats, J^V_pos (3, n_arm) contiguous) of tracked frame ``slot``,
        cached for the step: shared by every task on the same point (the virtual walls)."""
        if self._pt_step[slot] != self._step:
            p_v, j_v = self.vehicle_relative(slot)
            self._pt[slot] = (tuple(p_v.tolist()), np.ascontiguousarray(j_v[0:3]))
            self._pt_step[slot] = self._step
        return self._pt[slot]

    def vehicle_rotation_of(self, slot: int) -> NDArray[np.float64]:
        """R^V (3, 3): rotation of tracked frame ``slot`` relative to the vehicle frame."""
        return self._v_rot[slot]

    # World quantities, composed on first use in a step.
    def _compose_world(self, slot: int) -> None:
        # J = blockdiag(R_V, R_V) J^V_pin C: Pinocchio's Jacobian at the vehicle origin, its
        # vehicle columns mapped from zeta by C (eq. 31: v_body = R_V^T v_V, omega_body =
        # R_V^T T phi_dot for the aerial robot) and its rows rotated to the world.
        rv = self.vehicle_rotation
        if self._bd_step != self._step:
            self._fill_zeta_map(self._zeta_map)
            self._bd_step = self._step
        compose_world_kernel(
            self._v_pos[slot], self._v_rot[slot], self._v_jac[slot], self._zeta_map, rv,
            self.vehicle_position, self._w_pos[slot], self._w_rot[slot], self._w_jac[slot],
        )  # fmt: skip
        self._w_step[slot] = self._step

    def _compose_world_numpy(self, slot: int) -> tuple[NDArray[np.float64], ...]:
        """(p, R, J) of :meth:`_compose_world` in numpy (the reference of the compiled kernel)."""
        if self._bd_step != self._step:
            self._compose_world(slot)
        rv = self.vehicle_rotation
        bd = np.zeros((6, 6))
        bd[0:3, 0:3] = rv
        bd[3:6, 3:6] = rv
        return (
            self.vehicle_position + rv @ self._v_pos[slot],
            rv @ self._v_rot[slot],
            bd @ (self._v_jac[slot] @ self._zeta_map),
        )

    def _fill_zeta_map(self, c: NDArray[np.float64]) -> None:
        """Fill the vehicle block of C (n, n): pinocchio velocity at the vehicle origin = C zeta."""
        raise NotImplementedError

    def _world_position(self, slot: int) -> NDArray[np.float64]:
        if self._w_step[slot] != self._step:
            self._compose_world(slot)
        return self._w_pos[slot]

    def _world_rotation(self, slot: int) -> NDArray[np.float64]:
        if self._w_step[slot] != self._step:
            self._compose_world(slot)
        return self._w_rot[slot]

    def _world_jacobian(self, slot: int) -> NDArray[np.float64]:
        if self._w_step[slot] != self._step:
            self._compose_world(slot)
        return self._w_jac[slot]

    def _rigid_placement(self, name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Constant (p^V, R^V) of a frame rigidly attached to the vehicle frame."""
        if name in self._rigid:
            return self._rigid[name]
        fid = self._check_frame(name)
        data = self.model.createData()
        q = pin.neutral(self.model)
        pin.framesForwardKinematics(self.model, data, q)
        o_v = data.oMf[self._vehicle_fid]
        o_f = data.oMf[fid]
        # Rigid on the vehicle: the frame's joint must be the vehicle's joint.
        if self.model.frames[fid].parentJoint != self.model.frames[self._vehicle_fid].parentJoint:
            raise ModelError(f"frame {name!r} is not rigidly attached to {self.vehicle_frame!r}")
        v_f = o_v.actInv(o_f)
        placement = (np.array(v_f.translation), np.array(v_f.rotation))
        self._rigid[name] = placement
        return placement

    def rigid_frame_in_vehicle(self, name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(p^V m, R^V) of a frame rigidly attached to the vehicle (an arm base frame)."""
        p, r = self._rigid_placement(name)
        return p.copy(), r.copy()

    def state_index(self, name: str) -> int:
        """Index in the state vector of a state variable (joint name, or 'x', 'yaw', ...)."""
        try:
            return self._state_index[name]
        except (KeyError, TypeError):
            raise ModelError(
                f"unknown state variable {name!r}; valid names: {', '.join(self.state_names)}"
            ) from None

    def arm(self, name: str) -> ArmInfo:
        """The arm agent ``name`` ("left_arm" or "right_arm")."""
        try:
            return self.arms[name]
        except (KeyError, TypeError):
            raise ModelError(f"unknown arm {name!r}; valid arms: {', '.join(self.arms)}") from None

    def agent_of_index(self, index: int) -> str:
        """Agent owning state variable ``index``."""
        for name, sl in self.agent_slices.items():
            if sl.start <= index < sl.stop:
                return name
        raise ModelError(f"state index {index} out of range [0, {self.n})")

    # ------------------------------------------------------------------ update
    def _check_state(self, x: ArrayLike) -> NDArray[np.float64]:
        if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == self._shape_n:
            if math.isfinite(x @ x):  # fast path: a float vector of the right shape
                return x
        xa = np.asarray(x, dtype=float)
        if xa.shape != (self.n,):
            raise ModelError(
                f"{type(self).__name__}.update: field 'x' has shape {xa.shape}, expected "
                f"({self.n},) ordered as {list(self.state_names)}"
            )
        if not math.isfinite(float(xa @ xa)):
            bad = [self.state_names[i] for i in np.flatnonzero(~np.isfinite(xa))]
            if bad:
                raise ModelError(
                    f"{type(self).__name__}.update: field 'x' has non-finite entries {bad}"
                )
        return xa

    def _to_pinocchio(self, x: NDArray[np.float64]) -> None:
        """Set the vehicle pose (vehicle_position, vehicle_rotation, vehicle_euler, Omega) and the
        arm joints of self._q_vehicle (its vehicle part stays at the identity)."""
        raise NotImplementedError

    def _vehicle_block(self) -> None:
        """Fill self._vehicle_jacobian at the current state."""
        raise NotImplementedError

    _n_vehicle: int = 6
    """Number of vehicle state variables (the leading block of x and zeta)."""

    def update(self, x: ArrayLike) -> None:
        """Run the kinematics at state ``x`` once; every task then reads from this object.

        Pinocchio's forward kinematics and joint Jacobians (vehicle at the origin) and every
        tracked frame's placement and Jacobian in F_V are computed here; world quantities, the
        centre of mass and the vehicle Jacobian on first use in the step.
        Raises ModelError (naming the field) on a wrong shape or a NaN/infinite entry.
        """
        xa = self._check_state(x)
        self._x[:] = xa
        self._to_pinocchio(self._x)
        model, data = self.model, self._data_v
        pin.computeJointJacobians(model, data, self._q_vehicle)
        v_pos, v_rot, v_jac = self._v_pos, self._v_rot, self._v_jac
        for k, fid in enumerate(self._frame_ids):
            h = pin.updateFramePlacement(model, data, fid).homogeneous
            v_pos[k][:] = h[0:3, 3]
            v_rot[k][:] = h[0:3, 0:3]
            v_jac[k][:] = pin.getFrameJacobian(model, data, fid, _LWA)
        self._step += 1
        self._updated = True

    @property
    def com_vehicle(self) -> NDArray[np.float64]:
        """Centre of mass of the arms in the vehicle frame, c^V (eq. 50), m."""
        if self._com_step != self._step:
            self._update_com()
        return self._com_vehicle

    @property
    def com_jacobian_vehicle(self) -> NDArray[np.float64]:
        """d c^V / d zeta (3, n); non-zero on the arm columns only (eq. 51)."""
        if self._com_step != self._step:
            self._update_com()
        return self._com_jacobian_vehicle

    def _update_com(self) -> None:
        data = self._data_v
        # vehicle at the origin: F_V coordinates; the returned Jcom saves converting data.Jcom
        jcom = pin.jacobianCenterOfMass(self.model, data, False)
        self._com_vehicle = self._com_view.copy()
        first = self._n_vehicle
        self._com_jacobian_vehicle[:, first:] = jcom[:, first:]
        self._com_step = self._step

    @property
    def vehicle_jacobian(self) -> NDArray[np.float64]:
        """Jacobian (6, n) of the vehicle frame in zeta coordinates (world linear, world angular)."""
        if self._vj_step != self._step:
            self._vehicle_block()
            self._vj_step = self._step
        return self._vehicle_jacobian

    @property
    def vehicle_angular_map_derivatives(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """(indices (k,), d Omega / d x_idx (k, 3, n_o)) for the state variables Omega depends
        on (aerial: roll and pitch; Movo: none, k = 0). Computed on first use in a step."""
        if self._dmap_step != self._step:
            self._angular_map_derivatives(self._dmap)
            self._dmap_step = self._step
        return self._dmap_idx, self._dmap

    _dmap_idx: NDArray[np.int64] = np.zeros(0, dtype=np.int64)

    def _angular_map_derivatives(self, out: NDArray[np.float64]) -> None:
        return None

    @property
    def data(self) -> pin.Data:
        """Pinocchio data with the forward kinematics at the world pose of the current state
        (``pinocchio_configuration()``), computed on first access in a step; for logs and
        viewers. The IK tasks do not use it."""
        if self._dw_step != self._step:
            pin.forwardKinematics(self.model, self._data_w, self.pinocchio_configuration())
            self._dw_step = self._step
        return self._data_w

    @property
    def _q_pin(self) -> NDArray[np.float64]:
        """Deprecated alias of :meth:`pinocchio_configuration` (kept for existing callers)."""
        return self.pinocchio_configuration()

    def pinocchio_configuration(self) -> NDArray[np.float64]:
        """Pinocchio's configuration vector q (nq,) of the current state, vehicle at its world
        pose (aerial: [p, quaternion (x, y, z, w), q_L, q_R]; Movo: s itself)."""
        raise NotImplementedError

    @property
    def step(self) -> int:
        """Number of updates so far (tasks use it to cache per-step quantities)."""
        return self._step

    @property
    def updated(self) -> bool:
        """True once :meth:`update` ran (frames registered later are filled at registration)."""
        return self._updated

    # ------------------------------------------------------------------ helpers
    def integrate(self, x: ArrayLike, zeta: ArrayLike, dt_s: float) -> NDArray[np.float64]:
        """State after applying the velocity ``zeta`` (eq. 18) for ``dt_s`` seconds.

        zeta is the time derivative of the paper's state (linear velocity in the world frame,
        Euler-angle rates, joint rates), so the update is exact: x + dt * zeta.
        """
        xa = self._check_state(x)
        za = np.asarray(zeta, dtype=float)
        if za.shape != (self.n,) or not np.all(np.isfinite(za)):
            raise ModelError(
                f"{type(self).__name__}.integrate: field 'zeta' must be finite with shape "
                f"({self.n},), got shape {za.shape}"
            )
        if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s >= 0):
            raise ModelError(f"integrate: field 'dt_s' must be a finite number >= 0, got {dt_s!r}")
        return xa + dt_s * za

    def base_frame_pose(self, base_frame: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World (p, R) of a frame rigid on the vehicle, at the current state."""
        p_v, r_v = self._rigid_placement(base_frame)
        rv = self.vehicle_rotation
        return self.vehicle_position + rv @ p_v, rv @ r_v

    def frame_world_pose(self, slot: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World (p, R) of tracked frame ``slot`` at the current state (copies)."""
        return self._world_position(slot).copy(), self._world_rotation(slot).copy()

    def frame_position_in_vehicle(self, slot: int) -> NDArray[np.float64]:
        """Position of tracked frame ``slot`` in the vehicle frame, m."""
        return self._v_pos[slot].copy()

    def random_state(
        self, rng: np.random.Generator, margin_rad: float = 0.05
    ) -> NDArray[np.float64]:
        """A random state with joints inside their limits (margin inside), vehicle near the origin.

        For tests and benchmarks; uses the given generator only.
        """
        lo = np.where(np.isfinite(self.state_lower), self.state_lower + margin_rad, -1.0)
        hi = np.where(np.isfinite(self.state_upper), self.state_upper - margin_rad, 1.0)
        return lo + (hi - lo) * rng.random(self.n)

    def make_system(self) -> MultiRobotSystem:
        """The solver's MultiRobotSystem for this robot: agents and the controlled split (eq. 4)."""
        agents = [Agent(n, s) for n, s in zip(self.agent_names, self.agent_sizes, strict=True)]
        return MultiRobotSystem(agents, controlled=self.controlled_indices)

    def describe(self) -> str:
        """One line per agent with its state variables."""
        lines = []
        for name, sl in self.agent_slices.items():
            lines.append(f"{name}: {list(self.state_names[sl])}")
        return "\n".join(lines)


class _Lazy:
    """Read-only per-slot access ``obj[slot]`` computed on demand (world quantities)."""

    __slots__ = ("_get",)

    def __init__(self, getter: Callable[[int], NDArray[np.float64]]) -> None:
        self._get = getter

    def __getitem__(self, slot: int) -> NDArray[np.float64]:
        return self._get(slot)
