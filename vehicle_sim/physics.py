"""Headless MuJoCo physics of the aerial manipulator, read and written in NED/FRD.

The model lives in NWU/FLU (z up, see :mod:`vehicle_sim.model`); this wrapper converts to the
autopilot's frames with plain-float arithmetic (the flip diag(1, -1, -1), its own inverse), so a
step costs little more than ``mj_step`` itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from vehicle_sim.model import ARM_HOME_POSITION_RAD, ARM_JOINTS, GEAR_HEIGHT_M, build_model

__all__ = ["Physics", "ARM_SIDES"]

ARM_SIDES = tuple(ARM_JOINTS)


class Physics:
    """The MuJoCo model and data, stepped at ``rate_hz``.

    Args:
        rate_hz: physics step rate [Hz], at least 1000.
    """

    def __init__(self, rate_hz: float = 1000.0) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= 1000.0):
            raise ValueError(f"physics rate_hz must be >= 1000, got {rate_hz!r}")
        self.model, self.info = build_model()
        self.model.opt.timestep = 1.0 / rate_hz
        self.data = mujoco.MjData(self.model)
        self.dt_s = 1.0 / rate_hz
        self._motor = list(self.info.motor_actuators)
        self._arm_ctrl = {s: list(a) for s, a in self.info.arm_actuators.items()}
        self._arm_qpos = {s: list(a) for s, a in self.info.arm_qpos.items()}
        self._arm_lo = {s: [float(self.model.actuator_ctrlrange[a, 0]) for a in acts]
                        for s, acts in self._arm_ctrl.items()}
        self._arm_hi = {s: [float(self.model.actuator_ctrlrange[a, 1]) for a in acts]
                        for s, acts in self._arm_ctrl.items()}
        for side in ARM_SIDES:
            for qa, a, q0 in zip(self._arm_qpos[side], self._arm_ctrl[side],
                                 ARM_HOME_POSITION_RAD[side], strict=True):
                self.data.qpos[qa] = q0
                self.data.ctrl[a] = q0
        mujoco.mj_forward(self.model, self.data)
        # Motor commands are clipped to [0, 1] and copied to ctrl before each step.
        self._u = [0.0] * 6
        #: simulated time [s] (MjData.time, refreshed by step(): a plain attribute, as it is read
        #: a few thousand times per simulated second)
        self.time_s = float(self.data.time)
        # numpy views of the MjData buffers (fixed for the life of self.data): one attribute
        # lookup and one slice .tolist() per state read instead of a pybind getter per element
        self._qpos = self.data.qpos
        self._qvel = self.data.qvel
        self._qacc = self.data.qacc
        self._ctrl = self.data.ctrl
        m = self._motor
        self._motor_slice = (slice(m[0], m[0] + 6) if m == list(range(m[0], m[0] + 6))
                             else None)


    @property
    def total_mass_kg(self) -> float:
        """Mass of the vehicle with its arms [kg]."""
        return self.info.total_mass_kg

    def set_motor_commands(self, u: Sequence[float]) -> None:
        """Commands of the six motors, SIH numbering, each clipped to [0, 1]; NaN -> 0."""
        clipped = self._u
        for i in range(6):
            v = float(u[i])
            clipped[i] = 0.0 if not v > 0.0 else (1.0 if v > 1.0 else v)
        if self._motor_slice is not None:  # SIH numbering: the motors are ctrl[0:6]
            self._ctrl[self._motor_slice] = clipped
        else:
            ctrl = self._ctrl
            for i, a in enumerate(self._motor):
                ctrl[a] = clipped[i]

    @property
    def motor_commands(self) -> tuple[float, ...]:
        """The six commanded motor values [0..1]."""
        return tuple(self._u)

    @property
    def motor_states(self) -> tuple[float, ...]:
        """The six lagged motor states [0..1] (thrust = MAX_THRUST_N * state)."""
        return tuple(self.data.act[0:6].tolist())

    def set_arm_targets(self, side: str, positions_rad: Sequence[float]) -> None:
        """Servo targets [rad] of arm ``side`` in URDF joint order, clipped to the joint range.

        Non-finite entries keep their previous target.
        """
        if side not in self._arm_ctrl:
            raise ValueError(f"arm side must be one of {ARM_SIDES}, got {side!r}")
        if len(positions_rad) != 4:
            raise ValueError(f"arm {side}: 4 joint positions expected, got {len(positions_rad)}")
        ctrl = self.data.ctrl
        for a, lo, hi, v in zip(self._arm_ctrl[side], self._arm_lo[side], self._arm_hi[side],
                                positions_rad, strict=True):
            try:
                x = float(v)
            except (TypeError, ValueError):
                continue
            if math.isfinite(x):
                ctrl[a] = min(max(x, lo), hi)

    def arm_targets(self, side: str) -> list[float]:
        """Current servo targets [rad] of arm ``side``."""
        return [float(self.data.ctrl[a]) for a in self._arm_ctrl[side]]

    def arm_positions(self, side: str) -> list[float]:
        """Measured joint positions [rad] of arm ``side`` (URDF order)."""
        if side not in self._arm_qpos:
            raise ValueError(f"arm side must be one of {ARM_SIDES}, got {side!r}")
        return [float(self.data.qpos[a]) for a in self._arm_qpos[side]]

    def set_arm_positions(self, side: str, positions_rad: Sequence[float]) -> None:
        """Teleport arm ``side`` to ``positions_rad`` (and make them the targets); for tests."""
        for qa, v in zip(self._arm_qpos[side], positions_rad, strict=True):
            self.data.qpos[qa] = float(v)
        self.set_arm_targets(side, positions_rad)
        mujoco.mj_forward(self.model, self.data)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps with the current commands."""
        mujoco.mj_step(self.model, self.data, n)
        self.time_s = float(self.data.time)

    # --- state in NED / FRD (plain floats) ---
    def position_ned(self) -> tuple[float, float, float]:
        """Body frame origin [m] in the local NED frame (origin: the body at rest at the start,
        as PX4's EKF origin, so z = 0 on the ground and the floor is at z = +GEAR_HEIGHT_M)."""
        x, y, z = self._qpos[0:3].tolist()
        return (x, -y, GEAR_HEIGHT_M - z)

    def velocity_ned(self) -> tuple[float, float, float]:
        """Body frame origin velocity [m/s] in NED."""
        x, y, z = self._qvel[0:3].tolist()
        return (x, -y, -z)

    def quaternion_wxyz(self) -> tuple[float, float, float, float]:
        """Attitude of body FRD in NED: F q F with q the FLU-in-NWU quaternion, F = flip."""
        w, x, y, z = self._qpos[3:7].tolist()
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        return (w, x, -y, -z)

    def angular_velocity_frd(self) -> tuple[float, float, float]:
        """Body angular velocity [rad/s] in FRD (MuJoCo's free joint gives it in the body)."""
        x, y, z = self._qvel[3:6].tolist()
        return (x, -y, -z)

    def acceleration_ned(self) -> tuple[float, float, float]:
        """Kinematic acceleration [m/s^2] of the body origin in NED (of the last step)."""
        x, y, z = self._qacc[0:3].tolist()
        return (x, -y, -z)

    def angular_acceleration_frd(self) -> tuple[float, float, float]:
        """Body angular acceleration [rad/s^2] in FRD (of the last step)."""
        x, y, z = self._qacc[3:6].tolist()
        return (x, -y, -z)

    def in_ground_contact(self) -> bool:
        """True if any geom of the vehicle touches the floor."""
        return int(self.data.ncon) > 0

    def ee_pose_world(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and rotation matrix of ``{side}_ee`` in the model's NWU world (origin on
        the floor)."""
        b = self.info.ee_body[side]
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def body_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and rotation matrix of the body (FLU) in NWU."""
        b = self.info.body_id
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def set_body_pose(self, position_ned: Sequence[float],
                      quaternion_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0)) -> None:
        """Teleport the body (zero velocity); for tests and set-ups."""
        w, x, y, z = (float(v) for v in quaternion_wxyz)
        q = self.data.qpos
        q[0], q[1] = float(position_ned[0]), -float(position_ned[1])
        q[2] = GEAR_HEIGHT_M - float(position_ned[2])
        q[3], q[4], q[5], q[6] = w, x, -y, -z
        self.data.qvel[:6] = 0.0
        mujoco.mj_forward(self.model, self.data)
