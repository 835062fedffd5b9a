"""A VICON-like motion-capture emulator: the vehicle pose from the simulation, as the paper's
experimental setup measures it.

Samples are captured at ``rate_hz`` of sim time from the ground truth, perturbed by white noise
(position [m] and a small random rotation [rad]), lost with probability ``dropout_prob`` or
during scheduled blackouts, and released ``latency_s`` of sim time after capture. Each captured
sample takes a sequence number even when lost, so a consumer sees dropouts as gaps in ``seq``.

Payload on ``{ns}/mocap/pose`` (docs/interfaces.md)::

    {"seq": int, "stamp": capture sim time [s], "position_ned": [x, y, z] m,
     "quaternion_wxyz": [w, x, y, z] (body FRD in NED)}
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vehicle_sim.errors import VehicleSimError


class MocapConfigError(VehicleSimError, ValueError):
    """A motion-capture option is out of range; the message names it."""


@dataclass(frozen=True)
class MocapConfig:
    """Motion-capture emulator settings.

    rate_hz: capture rate [Hz of sim time]; noise_m: position noise standard deviation [m];
    noise_rad: attitude noise standard deviation [rad] (per axis, as a small rotation);
    latency_s: capture-to-publication delay [s of sim time]; dropout_prob: probability that a
    sample is lost [0..1]; blackouts: (start_s, duration_s) sim-time windows without samples.
    """

    rate_hz: float = 100.0
    noise_m: float = 0.0005
    noise_rad: float = 0.001
    latency_s: float = 0.005
    dropout_prob: float = 0.0
    blackouts: tuple[tuple[float, float], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        def check(name: str, value: float, ok: bool, allowed: str) -> None:
            if not (math.isfinite(value) and ok):
                raise MocapConfigError(f"--mocap-{name} {value!r} is invalid: {allowed}")

        check("rate-hz", self.rate_hz, self.rate_hz > 0 and self.rate_hz <= 1000,
              "expected 0 < rate <= 1000 Hz")
        check("noise-m", self.noise_m, self.noise_m >= 0, "expected >= 0 m")
        check("noise-rad", self.noise_rad, self.noise_rad >= 0, "expected >= 0 rad")
        check("latency-s", self.latency_s, self.latency_s >= 0, "expected >= 0 s")
        check("dropout-prob", self.dropout_prob, 0 <= self.dropout_prob <= 1,
              "expected a probability in [0, 1]")
        for start, duration in self.blackouts:
            check("blackout", start, start >= 0, "start must be >= 0 s")
            check("blackout", duration, duration > 0, "duration must be > 0 s")


def parse_blackout(text: str) -> tuple[float, float]:
    """Parse ``START_S:DURATION_S`` (e.g. ``12.5:2``) into (start_s, duration_s)."""
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        start, duration = float(parts[0]), float(parts[1])
    except ValueError:
        raise MocapConfigError(
            f"--mocap-blackout {text!r} is invalid: expected START_S:DURATION_S, e.g. 10:2.5"
        ) from None
    if not (math.isfinite(start) and math.isfinite(duration) and start >= 0 and duration > 0):
        raise MocapConfigError(
            f"--mocap-blackout {text!r} is invalid: START_S >= 0 and DURATION_S > 0 required"
        )
    return start, duration


class MocapEmulator:
    """Captures, perturbs, delays and drops pose samples (see the module docstring).

    Args:
        config: the settings.
        rng: the random generator for noise and dropouts (seeded by the caller).
    """

    def __init__(self, config: MocapConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._period_s = 1.0 / config.rate_hz
        # Capture k (seq k) is due at k / rate; sim time 0 is never observed (the loop captures
        # after stepping), so the first capture is seq 1 at 1 / rate.
        self._next_capture_s = self._period_s
        self._pending: deque[dict[str, Any]] = deque()
        self.seq = 1
        self.captured = 0
        self.dropped = 0
        self.blacked_out = 0

    def capture_due(self, sim_time_s: float) -> bool:
        return sim_time_s + 1e-9 >= self._next_capture_s

    def in_blackout(self, sim_time_s: float) -> bool:
        return any(s <= sim_time_s < s + d for s, d in self.config.blackouts)

    def capture(
        self,
        sim_time_s: float,
        position_ned: Sequence[float],
        quaternion_wxyz: Sequence[float],
    ) -> None:
        """Capture one sample of the true pose at ``sim_time_s`` (call when capture_due)."""
        self._next_capture_s += self._period_s
        if self._next_capture_s <= sim_time_s:
            self._next_capture_s = sim_time_s + self._period_s
        seq = self.seq
        self.seq += 1
        self.captured += 1
        stamp = round(sim_time_s, 9)  # the published stamp; the blackout test uses the same
        if self.in_blackout(stamp):
            self.blacked_out += 1
            return
        if self.config.dropout_prob > 0 and self._rng.random() < self.config.dropout_prob:
            self.dropped += 1
            return
        # plain floats (no numpy arithmetic: the same doubles, a fraction of the cost; the noise
        # draws are the same Generator calls)
        px, py, pz = (float(v) for v in position_ned)
        qw, qx, qy, qz = (float(v) for v in quaternion_wxyz)
        if self.config.noise_m > 0:
            dp = self._rng.normal(0.0, self.config.noise_m, 3).tolist()
            px, py, pz = px + dp[0], py + dp[1], pz + dp[2]
        if self.config.noise_rad > 0:
            tx, ty, tz = self._rng.normal(0.0, self.config.noise_rad, 3).tolist()
            angle = math.sqrt(tx * tx + ty * ty + tz * tz)
            if angle > 0:
                c, sn = math.cos(angle / 2), math.sin(angle / 2)
                bw, bx, by, bz = c, sn * (tx / angle), sn * (ty / angle), sn * (tz / angle)
                # q * dq: a perturbation in the body frame (aerial_interfaces.frames.quat_multiply)
                qw, qx, qy, qz = (qw * bw - qx * bx - qy * by - qz * bz,
                                  qw * bx + qx * bw + qy * bz - qz * by,
                                  qw * by - qx * bz + qy * bw + qz * bx,
                                  qw * bz + qx * by - qy * bx + qz * bw)
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz) or math.nan
        qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
        if qw < 0:
            qw, qx, qy, qz = -qw, -qx, -qy, -qz  # one hemisphere, as VICON reports
        self._pending.append(
            {
                "seq": seq,
                "stamp": stamp,
                "position_ned": [px, py, pz],
                "quaternion_wxyz": [qw, qx, qy, qz],
            }
        )

    def pop_ready(self, sim_time_s: float) -> list[dict[str, Any]]:
        """Samples whose latency has elapsed at ``sim_time_s``, oldest first."""
        out = []
        while self._pending and self._pending[0]["stamp"] + self.config.latency_s <= sim_time_s + 1e-9:
            out.append(self._pending.popleft())
        return out
