"""Smart-servo model of one arm: four position-controlled joints with realistic response.

Each joint is what a smart servo (Dynamixel-class) does behind its "goal position" register:

* a position loop that turns the position error into a speed demand, ``kp * e``, bounded by the
  braking curve ``sqrt(2 a_max |e|)`` (so the joint stops at the reference without overshoot)
  and by the joint's speed rating ``v_max`` (the URDF ``velocity`` limit), plus the optional
  velocity feed-forward ``v_ff``; the error is the one predicted a lag ahead,
  ``e = q_ref - q - (v - v_ff) * tau``, so the braking starts in time despite the lag;
* a motor that follows that speed demand with a first-order lag (time constant ``tau``) and an
  acceleration bound ``a_max`` (the torque limit);
* the servo's angle limits at the URDF limits (Table 2): the reference is clamped to them (and
  the clamp is reported), and the speed demand never exceeds what can be braked before a stop,
  so a feed-forward cannot slam the joint into it; behind them the mechanical stops, which the
  joint never passes whatever is commanded;
* an encoder of finite resolution (4096 counts per turn) and a speed reading quantized like a
  Dynamixel's (0.229 rpm);
* a stuck-joint fault: the joint is jammed where it is (speed 0, load saturating).

Integration is explicit at ``substep_s`` (1 ms), so the response does not depend on how often the
caller steps the model (the emulator steps it on the sim clock at any ``--speed``).

Transport latency and the watchdog belong to the bus side; they live in :mod:`arms.emulator`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from aerial_interfaces.arm_protocol import N_JOINTS, JointLimit

__all__ = ["ServoChain", "ServoParams"]


@dataclass(frozen=True)
class ServoParams:
    """Parameters of the servo model, identical for every joint (speed limits come from the URDF)."""

    position_gain_1_s: float = 25.0
    """Position-loop gain kp [1/s]: speed demand per unit of position error."""
    velocity_time_constant_s: float = 0.015
    """Lag of the motor speed behind the demand, tau [s]."""
    max_acceleration_rad_s2: float = 20.0
    """Acceleration bound a_max [rad/s^2] (the servo's torque limit on the arm's inertia)."""
    encoder_resolution_rad: float = 2.0 * math.pi / 4096.0
    """Position reading resolution [rad] (12-bit magnetic encoder)."""
    velocity_resolution_rad_s: float = 0.229 * 2.0 * math.pi / 60.0
    """Speed reading resolution [rad/s] (0.229 rpm)."""
    latency_s: float = 0.002
    """Command transport latency on the servo bus [s] (USB adapter plus half-duplex bus)."""
    substep_s: float = 0.001
    """Integration step of the model [s]."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (isinstance(value, (int, float)) and math.isfinite(value)) or value < 0:
                raise ValueError(f"ServoParams.{name} must be a finite non-negative number, got {value!r}")
        for name in ("position_gain_1_s", "velocity_time_constant_s", "max_acceleration_rad_s2", "substep_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"ServoParams.{name} must be positive, got {getattr(self, name)!r}")
        if self.substep_s > self.velocity_time_constant_s:
            raise ValueError(
                f"ServoParams.substep_s ({self.substep_s}) must not exceed velocity_time_constant_s "
                f"({self.velocity_time_constant_s}) or the explicit integration is unstable"
            )

    def to_json(self) -> dict[str, float]:
        return asdict(self)


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _quantize(x: float, resolution: float) -> float:
    if resolution <= 0:
        return x
    return round(x / resolution) * resolution


def _same_zero(a: float, b: float) -> bool:
    """Equal floats that are also bit-identical: tells 0.0 from -0.0 (the sign reaches the payload)."""
    return a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b)


class ServoChain:
    """The four servos of one arm. Not thread-safe: the owner serializes the calls.

    Positions in rad, speeds in rad/s, time in s, lists in :data:`aerial_interfaces.arm_protocol.JOINT_NAMES` order.
    """

    def __init__(
        self,
        limits: Sequence[JointLimit],
        params: ServoParams,
        initial_position_rad: Sequence[float],
    ) -> None:
        if len(limits) != N_JOINTS or len(initial_position_rad) != N_JOINTS:
            raise ValueError(f"a servo chain has {N_JOINTS} joints: got {len(limits)} limits, {len(initial_position_rad)} positions")
        self.limits = tuple(limits)
        self.params = params
        self._lower = [lim.lower_rad for lim in self.limits]
        self._upper = [lim.upper_rad for lim in self.limits]
        self._vmax = [lim.velocity_rad_s for lim in self.limits]
        self._q = [_clip(float(q), lo, hi) for q, lo, hi in zip(initial_position_rad, self._lower, self._upper, strict=True)]
        self._v = [0.0] * N_JOINTS
        self._a_demand = [0.0] * N_JOINTS
        self._ref = list(self._q)
        self._vff = [0.0] * N_JOINTS
        self._clamped = [False] * N_JOINTS
        self._stuck = [False] * N_JOINTS

    # ------------------------------------------------------------------ commands
    def set_reference(
        self, position_rad: Sequence[float], velocity_rad_s: Sequence[float] | None = None
    ) -> tuple[bool, ...]:
        """Apply a goal (finite values, validated upstream); clamp it at the stops and speed limits.

        Returns, per joint, whether the reference or the feed-forward had to be clamped.
        """
        vff = velocity_rad_s if velocity_rad_s is not None else (0.0,) * N_JOINTS
        clamped = []
        for i in range(N_JOINTS):
            q = _clip(float(position_rad[i]), self._lower[i], self._upper[i])
            v = _clip(float(vff[i]), -self._vmax[i], self._vmax[i])
            clamped.append(q != float(position_rad[i]) or v != float(vff[i]))
            self._ref[i] = q
            self._vff[i] = v
        self._clamped = clamped
        return tuple(clamped)

    def hold(self) -> None:
        """Hold position: stop as fast as the acceleration bound allows, where the joint stops."""
        a_max = self.params.max_acceleration_rad_s2
        for i in range(N_JOINTS):
            stop = self._q[i] + self._v[i] * abs(self._v[i]) / (2.0 * a_max)
            self._ref[i] = _clip(stop, self._lower[i], self._upper[i])
            self._vff[i] = 0.0
        self._clamped = [False] * N_JOINTS

    def set_stuck(self, index: int, stuck: bool = True) -> None:
        """Jam (or free) joint ``index``: it stays where it is whatever is commanded."""
        if not 0 <= index < N_JOINTS:
            raise ValueError(f"joint index {index} is out of range 0..{N_JOINTS - 1}")
        self._stuck[index] = stuck
        if stuck:
            self._v[index] = 0.0

    # ------------------------------------------------------------------ dynamics
    def step(self, duration_s: float) -> None:
        """Advance the model by ``duration_s`` [s] in substeps of ``params.substep_s``.

        Same arithmetic, in the same order, as :meth:`step_reference` (bit-identical results), but
        with the helpers inlined, and two exact shortcuts: a jammed joint's substeps are all equal
        (it does not move, so its demand is the same every substep), and once a substep leaves a
        joint's state bit-for-bit unchanged (a fixed point: holding exactly on its reference) every
        later substep would too.
        """
        if not math.isfinite(duration_s) or duration_s < 0:
            raise ValueError(f"step duration must be a finite non-negative number of seconds, got {duration_s!r}")
        p = self.params
        n = math.ceil(duration_s / p.substep_s - 1e-9)
        if n <= 0:
            return
        h = duration_s / n
        kp, tau, a_max = p.position_gain_1_s, p.velocity_time_constant_s, p.max_acceleration_rad_s2
        two_a = 2.0 * a_max  # 2.0 * a_max * x == two_a * x: Python multiplies left to right
        neg_a = -a_max
        sqrt, copysign = math.sqrt, math.copysign
        q, v, ref, vff = self._q, self._v, self._ref, self._vff
        for i in range(N_JOINTS):
            lo, hi, vmax = self._lower[i], self._upper[i], self._vmax[i]
            qi, vi, ri, fi = q[i], v[i], ref[i], vff[i]
            neg_vmax = -vmax
            stuck = self._stuck[i]
            a_dem = 0.0
            for _ in range(1 if stuck else n):
                # error predicted one lag ahead (the speed lags its demand by tau): brakes in time
                e = ri - qi - (vi - fi) * tau
                mag = abs(e)
                x = kp * mag
                y = sqrt(two_a * mag)
                v_des = copysign(y if y < x else x, e) + fi  # min(kp |e|, sqrt(2 a_max |e|))
                v_des = neg_vmax if v_des < neg_vmax else vmax if v_des > vmax else v_des
                # firmware angle limits: never demand more speed than can be braked before a stop
                # (the feed-forward could otherwise drive the joint into it)
                vt = vi * tau
                room_hi = hi - qi - vt
                room_lo = qi + vt - lo
                y = sqrt(two_a * room_hi) if room_hi > 0 else 0.0
                if y < v_des:
                    v_des = y
                y = -sqrt(two_a * room_lo) if room_lo > 0 else 0.0
                if y > v_des:
                    v_des = y
                a_dem = (v_des - vi) / tau
                if stuck:
                    break
                a = neg_a if a_dem < neg_a else a_max if a_dem > a_max else a_dem
                v_new = vi + a * h
                q_new = qi + v_new * h
                if q_new >= hi:
                    q_new = hi
                    if v_new > 0.0:
                        v_new = 0.0  # min(v, 0.0)
                elif q_new <= lo:
                    q_new = lo
                    if v_new < 0.0:
                        v_new = 0.0  # max(v, 0.0)
                if q_new == qi and v_new == vi and _same_zero(q_new, qi) and _same_zero(v_new, vi):
                    break  # a fixed point: the remaining substeps change nothing
                qi, vi = q_new, v_new
            q[i], v[i] = qi, (0.0 if stuck else vi)
            self._a_demand[i] = a_dem

    def step_reference(self, duration_s: float) -> None:
        """The model as first written (plain loop, every substep): the reference :meth:`step` must match."""
        if not math.isfinite(duration_s) or duration_s < 0:
            raise ValueError(f"step duration must be a finite non-negative number of seconds, got {duration_s!r}")
        p = self.params
        n = math.ceil(duration_s / p.substep_s - 1e-9)
        if n <= 0:
            return
        h = duration_s / n
        kp, tau, a_max = p.position_gain_1_s, p.velocity_time_constant_s, p.max_acceleration_rad_s2
        q, v, ref, vff = self._q, self._v, self._ref, self._vff
        for i in range(N_JOINTS):
            lo, hi, vmax = self._lower[i], self._upper[i], self._vmax[i]
            qi, vi, ri, fi = q[i], v[i], ref[i], vff[i]
            stuck = self._stuck[i]
            a_dem = 0.0
            for _ in range(n):
                e = ri - qi - (vi - fi) * tau
                mag = abs(e)
                v_fb = math.copysign(min(kp * mag, math.sqrt(2.0 * a_max * mag)), e)
                v_des = _clip(v_fb + fi, -vmax, vmax)
                room_hi = hi - qi - vi * tau
                room_lo = qi + vi * tau - lo
                v_des = min(v_des, math.sqrt(2.0 * a_max * room_hi) if room_hi > 0 else 0.0)
                v_des = max(v_des, -math.sqrt(2.0 * a_max * room_lo) if room_lo > 0 else 0.0)
                a_dem = (v_des - vi) / tau
                if stuck:
                    continue
                vi += _clip(a_dem, -a_max, a_max) * h
                qi += vi * h
                if qi >= hi:
                    qi = hi
                    vi = min(vi, 0.0)
                elif qi <= lo:
                    qi = lo
                    vi = max(vi, 0.0)
            q[i], v[i] = qi, (0.0 if stuck else vi)
            self._a_demand[i] = a_dem

    # ------------------------------------------------------------------ readings
    @property
    def true_position_rad(self) -> tuple[float, ...]:
        """Exact model position (not quantized) [rad]."""
        return tuple(self._q)

    @property
    def true_velocity_rad_s(self) -> tuple[float, ...]:
        return tuple(self._v)

    @property
    def reference_rad(self) -> tuple[float, ...]:
        return tuple(self._ref)

    @property
    def clamped(self) -> tuple[bool, ...]:
        return tuple(self._clamped)

    @property
    def at_stop(self) -> tuple[bool, ...]:
        """Per joint: resting on (within half an encoder count of) a mechanical stop."""
        tol = 0.5 * self.params.encoder_resolution_rad
        return tuple(q <= lo + tol or q >= hi - tol for q, lo, hi in zip(self._q, self._lower, self._upper, strict=True))

    def measured_position_rad(self) -> tuple[float, ...]:
        """Encoder reading [rad]: quantized, and never outside the stops."""
        res = self.params.encoder_resolution_rad
        return tuple(
            _clip(_quantize(q, res), lo, hi) for q, lo, hi in zip(self._q, self._lower, self._upper, strict=True)
        )

    def measured_velocity_rad_s(self) -> tuple[float, ...]:
        """Speed reading [rad/s], quantized."""
        res = self.params.velocity_resolution_rad_s
        return tuple(_quantize(v, res) for v in self._v)

    def load(self) -> tuple[float, ...]:
        """Signed fraction of the maximum torque being applied (-1..1).

        Estimated from the acceleration the speed loop demands over the acceleration bound: 1 while
        the servo accelerates at its limit or pushes against a jam, about 0 when it holds or cruises.
        Gravity is not modelled (the emulator does not know the vehicle's attitude).
        """
        a_max = self.params.max_acceleration_rad_s2
        return tuple(round(_clip(a / a_max, -1.0, 1.0), 4) for a in self._a_demand)
