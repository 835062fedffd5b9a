"""The simulated vehicle: MuJoCo physics, sensors, estimator, PX4-style controllers, commander.

:class:`VehicleSim` is the one object the MAVLink endpoint, the mocap emulator and the tests use.
Loop rates, as PX4 on a Pixhawk: physics at ``physics_rate_hz`` (1 kHz default), rate control and
allocation at 500 Hz, attitude control at 250 Hz, position control, estimator position update and
commander at 50 Hz. All run inside :meth:`VehicleSim.step`, synchronously, so the simulation is
deterministic for a given seed and can run at any speed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vehicle_sim.commander import ESTIMATOR_READY_S, Commander, FlightSetpoint, VehicleState
from vehicle_sim.control import (
    AttitudeControl,
    ControlAllocator,
    PositionControl,
    RateControl,
    thrust_to_attitude,
    yaw_of,
)
from vehicle_sim.control_kernels import rate_pid_allocate, warm_up
from vehicle_sim.params import ParamStore
from vehicle_sim.physics import ARM_SIDES, Physics
from vehicle_sim.sensors import Estimator, Imu, ImuReading, NoiseSource

__all__ = ["VehicleSim", "TruthState", "ImuSample", "EstimateState", "BatteryState",
           "RATE_LOOP_HZ", "ATTITUDE_LOOP_HZ", "POSITION_LOOP_HZ", "MOTOR_IDLE"]

RATE_LOOP_HZ = 500
ATTITUDE_LOOP_HZ = 250
POSITION_LOOP_HZ = 50
MOTOR_IDLE = 0.05  # motor command when armed on the ground (PX4 spins the motors at idle)

ImuSample = ImuReading

# Battery: 6S 7000 mAh (Table 3). Current = avionics + K * sum(u_i^1.5) (rotor power ~ T^1.5):
# ~27 A in hover, so ~15 min of flight to empty, the paper's maximum flight time.
_BATT_CAPACITY_AH = 7.0
_BATT_AVIONICS_A = 1.5
_BATT_K_A = 12.4
_BATT_R_OHM = 0.03


@dataclass(frozen=True)
class TruthState:
    """Ground truth of the vehicle body (its base_link frame, FRD) in the local NED frame.

    position_ned [m], velocity_ned [m/s], quaternion_wxyz (FRD in NED), angular_velocity_frd
    [rad/s], acceleration_ned [m/s^2] (kinematic acceleration, gravity not included).
    """

    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]
    angular_velocity_frd: tuple[float, float, float]
    acceleration_ned: tuple[float, float, float]


@dataclass(frozen=True)
class EstimateState:
    """What the autopilot reports (EKF2 stand-in): position_ned [m], velocity_ned [m/s],
    quaternion_wxyz (FRD in NED), angular_velocity_frd [rad/s]."""

    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]
    angular_velocity_frd: tuple[float, float, float]


@dataclass(frozen=True)
class BatteryState:
    """6S 7000 mAh battery (Table 3): voltage_v [V], remaining [0..1], current_a [A]."""

    voltage_v: float
    remaining: float
    current_a: float


def _lpf_alpha(dt_s: float, cutoff_hz: float) -> float:
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (dt_s + rc)


class VehicleSim:
    """The hexarotor with the dual arm, flown by PX4-style control.

    Args:
        params: the parameter store (a fresh one with PX4/tuned defaults if None).
        seed: seeds every noise source (numpy default_rng).
        physics_rate_hz: MuJoCo step rate [Hz], >= 1000 and a multiple of 500.
    """

    def __init__(
        self, *, params: ParamStore | None = None, seed: int = 0, physics_rate_hz: float = 1000.0,
        estimator_ready_s: float = ESTIMATOR_READY_S,
    ) -> None:
        try:
            rate = float(physics_rate_hz)
        except (TypeError, ValueError):
            raise ValueError(f"physics_rate_hz must be a number, got {physics_rate_hz!r}") from None
        if not (math.isfinite(rate) and rate >= 1000.0 and abs(rate / RATE_LOOP_HZ
                                                                 - round(rate / RATE_LOOP_HZ))
                < 1e-9):
            raise ValueError(
                f"physics_rate_hz must be >= 1000 and a multiple of {RATE_LOOP_HZ}, got {rate!r}")
        warm_up()  # the compiled rate loop, loaded before the first armed tick needs it
        self.params = params if params is not None else ParamStore()
        self.physics = Physics(rate)
        noise = NoiseSource(np.random.default_rng(seed))
        self._imu = Imu(noise)
        self._est = Estimator(self.params, noise)
        self.commander = Commander(self.params, lambda: self.time_s, estimator_ready_s=estimator_ready_s)
        self._pos_ctrl = PositionControl(self.params)
        self._att_ctrl = AttitudeControl(self.params)
        self._rate_ctrl = RateControl(self.params)
        self._alloc = ControlAllocator()
        self._k_rate = int(round(rate / RATE_LOOP_HZ))
        self._phase = 0
        self._tick = 0
        self._sp = FlightSetpoint(kind="off")
        self._q_d: tuple | None = None
        self._yawspeed_ff = float("nan")
        self._rates_direct: tuple | None = None
        self._thrust = 0.0
        self._rate_sp = (0.0, 0.0, 0.0)
        self._ang_acc = [0.0, 0.0, 0.0]
        self._vel_dot = [0.0, 0.0, 0.0]
        self._a_rate = _lpf_alpha(1.0 / RATE_LOOP_HZ, 30.0)
        self._a_pos = _lpf_alpha(1.0 / POSITION_LOOP_HZ, 5.0)
        self._u = [0.0] * 6
        self._batt_used_ah = 0.0
        self._batt_current = _BATT_AVIONICS_A
        self._batt_override: float | None = None
        self._imu_cache: tuple[float, ImuReading] | None = None
        self._was_landed = True
        self._estimate_cache: EstimateState | None = None  # estimate() of the current tick
        self._control_tick()  # initial estimate and commander state at t = 0

    # ------------------------------------------------------------- stepping
    @property
    def time_s(self) -> float:
        """Simulated time [s]."""
        return self.physics.time_s

    @property
    def physics_rate_hz(self) -> float:
        """Physics step rate [Hz]."""
        return 1.0 / self.physics.dt_s

    def step(self, n: int = 1) -> None:
        """Advance n physics steps, including sensors, estimator, controllers and commander."""
        n = int(n)
        if n < 0:
            raise ValueError(f"step: n must be >= 0, got {n}")
        k = self._k_rate
        while n > 0:
            if self._phase == 0:
                self._control_tick()
            s = min(n, k - self._phase)
            self.physics.step(s)
            self._phase = (self._phase + s) % k
            n -= s

    def run_for(self, duration_s: float) -> None:
        """Advance by duration_s [s] of simulated time (rounded to physics steps)."""
        self.step(int(round(duration_s / self.physics.dt_s)))

    def _control_tick(self) -> None:
        """One 500 Hz tick: estimator, (position, commander), (attitude), rate, allocation."""
        ph = self.physics
        self._estimate_cache = None  # the estimator moves on below
        q_true = ph.quaternion_wxyz()
        w_true = ph.angular_velocity_frd()
        est = self._est
        est.update_attitude(q_true, w_true, 1.0 / RATE_LOOP_HZ)
        tick = self._tick
        self._tick += 1
        dt_rate = 1.0 / RATE_LOOP_HZ
        aa = ph.angular_acceleration_frd()
        a = self._a_rate
        for i in range(3):
            self._ang_acc[i] += a * (aa[i] - self._ang_acc[i])

        if tick % (RATE_LOOP_HZ // POSITION_LOOP_HZ) == 0:
            self._position_tick(q_true)

        kind = self._sp.kind
        if kind in ("off", "idle"):
            self._rate_ctrl.reset()
            u = [0.0 if kind == "off" else MOTOR_IDLE] * 6
            self._u = u
            ph.set_motor_commands(u)
            return
        if tick % (RATE_LOOP_HZ // ATTITUDE_LOOP_HZ) == 0:
            if self._q_d is not None:
                self._rate_sp = self._att_ctrl.update(est.quaternion_wxyz, self._q_d,
                                                      self._yawspeed_ff)
            elif self._rates_direct is not None:
                r = self._rates_direct
                self._rate_sp = tuple(0.0 if x != x else x for x in r)  # type: ignore[assignment]
        # rate PID and allocation in one compiled call (RateControl.update then
        # ControlAllocator.allocate, bit-identical; the saturation flags of the previous tick gate
        # the integrators)
        rc = self._rate_ctrl
        al = self._alloc
        w = est.angular_velocity_frd
        sp = self._rate_sp
        aa = self._ang_acc
        al.sat_bits = rate_pid_allocate(
            dt_rate, w[0], w[1], w[2], float(sp[0]), float(sp[1]), float(sp[2]),
            aa[0], aa[1], aa[2], bool(self.commander.landed), rc.current_gains(), rc.rate_int,
            al.sat_bits, float(self._thrust), al.mix, al.mix_norm_sq, al.u, al._achieved)
        u = al.u.tolist()
        self._u = u
        ph.set_motor_commands(u)

    def _position_tick(self, q_true: tuple) -> None:
        ph = self.physics
        est = self._est
        t = self.time_s
        pos_true = ph.position_ned()
        vel_true = ph.velocity_ned()
        est.update_position(t, pos_true, vel_true, q_true)
        acc = ph.acceleration_ned()
        a = self._a_pos
        for i in range(3):
            self._vel_dot[i] += a * (acc[i] - self._vel_dot[i])
        dt = 1.0 / POSITION_LOOP_HZ
        self._battery_update(dt)
        yaw = yaw_of(est.quaternion_wxyz)
        st = VehicleState(t, est.position_ned, est.velocity_ned, yaw, self._thrust,
                          self.battery.remaining)
        cmd = self.commander
        cmd.update(st)
        sp = cmd.setpoint(st)
        prev_kind = self._sp.kind
        self._sp = sp
        if sp.kind in ("off", "idle"):
            self._pos_ctrl.reset()
            self._thrust = 0.0 if sp.kind == "off" else MOTOR_IDLE
            self._q_d = None
            self._rates_direct = None
            return
        if sp.kind == "position":
            if prev_kind in ("off", "idle", "attitude"):
                self._pos_ctrl.reset()
            thr = self._pos_ctrl.update(dt, est.position_ned, est.velocity_ned,
                                        tuple(self._vel_dot), sp.pos, sp.vel, sp.acc,
                                        sp.vel_max_xy, sp.vel_max_up, sp.vel_max_dn)
            yaw_sp = sp.yaw if sp.yaw == sp.yaw else yaw
            self._q_d, self._thrust = thrust_to_attitude(thr[0], thr[1], thr[2], yaw_sp)
            self._yawspeed_ff = sp.yawspeed
            self._rates_direct = None
        else:  # attitude
            self._q_d = sp.q_d
            self._rates_direct = sp.rates
            r = sp.rates
            self._yawspeed_ff = r[2] if (r is not None and sp.q_d is not None) else float("nan")
            self._thrust = sp.thrust

    def _battery_update(self, dt_s: float) -> None:
        s = 0.0
        for v in self.physics.motor_states:
            s += v ** 1.5 if v > 0.0 else 0.0
        self._batt_current = _BATT_AVIONICS_A + _BATT_K_A * s
        self._batt_used_ah += self._batt_current * dt_s / 3600.0

    # --------------------------------------------------------------- state
    def truth(self) -> TruthState:
        """Ground truth of the body (see TruthState)."""
        ph = self.physics
        return TruthState(ph.position_ned(), ph.velocity_ned(), ph.quaternion_wxyz(),
                          ph.angular_velocity_frd(), ph.acceleration_ned())

    def imu(self) -> ImuSample:
        """The IMU sample at the current sim time (noise and bias, seeded; cached per time)."""
        t = self.time_s
        if self._imu_cache is not None and self._imu_cache[0] == t:
            return self._imu_cache[1]
        ph = self.physics
        r = self._imu.sample(t, ph.quaternion_wxyz(), ph.angular_velocity_frd(),
                             ph.acceleration_ned(), ph.position_ned())
        self._imu_cache = (t, r)
        return r

    def estimate(self) -> EstimateState:
        """The autopilot's state estimate (what LOCAL_POSITION_NED / ATTITUDE report).

        The estimator moves only in the 500 Hz tick, so the (frozen) state is built once per tick
        however many telemetry messages read it."""
        cached = self._estimate_cache
        if cached is not None:
            return cached
        e = self._est
        cached = EstimateState(tuple(e.position_ned), tuple(e.velocity_ned),  # type: ignore[arg-type]
                               tuple(e.quaternion_wxyz),  # type: ignore[arg-type]
                               tuple(e.angular_velocity_frd))  # type: ignore[arg-type]
        self._estimate_cache = cached
        return cached

    @property
    def vision_fused(self) -> bool:
        """True while external vision is being fused."""
        return self._est.vision_active(self.time_s)

    def feed_external_vision(
        self,
        position_ned: Sequence[float],
        quaternion_wxyz: Sequence[float] | None = None,
        velocity_ned: Sequence[float] | None = None,
        stamp_s: float | None = None,
    ) -> None:
        """External vision (ODOMETRY vision / VISION_POSITION_ESTIMATE), fused per EKF2_EV_CTRL.

        position_ned [m]; quaternion_wxyz FRD in NED; velocity_ned [m/s]; stamp_s: sim time of
        the measurement [s] (None: now minus EKF2_EV_DELAY). A sample with a non-finite or
        malformed position is dropped; a non-finite quaternion or velocity is ignored.
        """
        pos = _finite_tuple(position_ned, 3)
        if pos is None:
            return
        q = _finite_tuple(quaternion_wxyz, 4) if quaternion_wxyz is not None else None
        if q is not None:
            nq = math.sqrt(sum(x * x for x in q))
            q = tuple(x / nq for x in q) if nq > 1e-6 else None
        v = _finite_tuple(velocity_ned, 3) if velocity_ned is not None else None
        stamp = None
        if stamp_s is not None:
            try:
                stamp = float(stamp_s)
            except (TypeError, ValueError):
                stamp = None
            if stamp is not None and not math.isfinite(stamp):
                stamp = None
        self._est.fuse_vision(self.time_s, pos, q, v, stamp)

    # ---------------------------------------------------------------- arms
    def set_arm_joint_targets(self, side: str, positions_rad: Sequence[float]) -> None:
        """Position targets [rad] of the 4 joints of arm side 'left' or 'right' (URDF order:
        shoulder pitch, shoulder roll, shoulder yaw, elbow pitch), clipped to the joint ranges;
        non-finite values are ignored. ValueError on an unknown side or a wrong length."""
        self.physics.set_arm_targets(side, positions_rad)

    def arm_joint_positions(self, side: str) -> list[float]:
        """Measured joint positions [rad] of arm 'left' or 'right' (URDF order)."""
        return self.physics.arm_positions(side)

    @property
    def arm_sides(self) -> tuple[str, ...]:
        """('left', 'right')."""
        return ARM_SIDES

    # -------------------------------------------------------------- misc
    @property
    def home_position_ned(self) -> tuple[float, float, float]:
        """Home position [m] NED (set when the estimate is ready, again at arming, as PX4)."""
        h = self.commander.home_ned
        return tuple(h) if h is not None else self._est.position_ned  # type: ignore[return-value]

    @property
    def battery(self) -> BatteryState:
        """Battery state (6S: 25.2 V full, 21.0 V empty, 30 mOhm internal resistance)."""
        rem = max(0.0, 1.0 - self._batt_used_ah / _BATT_CAPACITY_AH)
        if self._batt_override is not None:
            rem = self._batt_override
        v = 6.0 * (3.5 + 0.7 * rem) - _BATT_R_OHM * self._batt_current
        return BatteryState(v, rem, self._batt_current)

    def set_battery_remaining(self, remaining: float) -> None:
        """Force the remaining charge [0..1] (a depleted pack, for tests); None-like NaN clears."""
        r = float(remaining)
        self._batt_override = None if not math.isfinite(r) else min(max(r, 0.0), 1.0)

    @property
    def motor_outputs(self) -> tuple[float, ...]:
        """The six motor commands 0..1, SIH numbering (see vehicle_sim.model)."""
        return self.physics.motor_commands

    @property
    def thrust_setpoint(self) -> float:
        """Collective thrust setpoint [0..1] of the last control step."""
        return self._thrust

    @property
    def attitude_setpoint_wxyz(self) -> tuple[float, float, float, float] | None:
        """Attitude setpoint (FRD in NED) of the last position/attitude step, if any."""
        return self._q_d

    @property
    def position_setpoint(self) -> FlightSetpoint:
        """The commander's current flight setpoint (for POSITION_TARGET_LOCAL_NED)."""
        return self._sp


def _finite_tuple(v: Sequence[float] | None, n: int) -> tuple[float, ...] | None:
    if v is None:
        return None
    try:
        items = [float(x) for x in v]
    except (TypeError, ValueError):
        return None
    if len(items) != n or not all(math.isfinite(x) for x in items):
        return None
    return tuple(items)
