"""vehicle_sim.mocap.MocapEmulator in plain floats against the numpy computation it replaced
(kept here verbatim): the same samples, bit for bit, from the same seeded Generator."""

from __future__ import annotations

import math

import numpy as np

from aerial_interfaces.frames import quat_multiply
from vehicle_sim.mocap import MocapConfig, MocapEmulator


def _reference_sample(rng: np.random.Generator, cfg: MocapConfig, position_ned, quaternion_wxyz):
    p = np.asarray(position_ned, dtype=float)
    q = np.asarray(quaternion_wxyz, dtype=float)
    if cfg.noise_m > 0:
        p = p + rng.normal(0.0, cfg.noise_m, 3)
    if cfg.noise_rad > 0:
        dtheta = rng.normal(0.0, cfg.noise_rad, 3)
        angle = float(np.linalg.norm(dtheta))
        if angle > 0:
            axis = dtheta / angle
            dq = np.concatenate(([math.cos(angle / 2)], math.sin(angle / 2) * axis))
            q = quat_multiply(q, dq)
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return [float(v) for v in p], [float(v) for v in q]


def test_samples_are_bit_identical_to_the_numpy_reference() -> None:
    src = np.random.default_rng(7)
    for cfg in (MocapConfig(), MocapConfig(noise_m=0.01, noise_rad=0.05, latency_s=0.0),
                MocapConfig(noise_m=0.0, noise_rad=0.0, latency_s=0.0)):
        emu = MocapEmulator(cfg, np.random.default_rng(11))
        ref_rng = np.random.default_rng(11)
        t = 0.0
        for _ in range(3000):
            t += 1.0 / cfg.rate_hz
            pos = tuple(float(v) for v in src.normal(0.0, 5.0, 3))
            q = src.normal(size=4)
            q = tuple(float(v) for v in q / np.linalg.norm(q))
            assert emu.capture_due(t)
            emu.capture(t, pos, q)
            ready = emu.pop_ready(t + cfg.latency_s)
            assert len(ready) == 1
            p_ref, q_ref = _reference_sample(ref_rng, cfg, pos, q)
            assert ready[0]["position_ned"] == p_ref
            assert ready[0]["quaternion_wxyz"] == q_ref
