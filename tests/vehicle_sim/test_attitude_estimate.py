"""The EKF2 stand-in's attitude error (vehicle_sim.sensors.Estimator): a smooth, bounded error,
as an EKF's is (gyro integration, slow tilt corrections), not a fresh draw at every sample."""

from __future__ import annotations

import math

import numpy as np

from vehicle_sim.control import quat_conj, quat_mul
from vehicle_sim.params import ParamStore
from vehicle_sim.sensors import Estimator, NoiseSource

DT_S = 1.0 / 500.0  # the rate loop


def _errors(seed: int, seconds: float, q_true: tuple = (1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """Small-angle attitude error (rad, per body axis) of the estimate at every rate-loop tick."""
    est = Estimator(ParamStore(), NoiseSource(np.random.default_rng(seed)))
    out = []
    for _ in range(int(seconds / DT_S)):
        est.update_attitude(q_true, (0.0, 0.0, 0.0), DT_S)
        d = quat_mul(quat_conj(q_true), est.quaternion_wxyz)
        out.append([2.0 * d[1], 2.0 * d[2], 2.0 * d[3]])
    return np.asarray(out)


def test_attitude_error_is_a_gauss_markov_process() -> None:
    # many short independent runs: the stationary sigma from the first sample of each, the
    # one-second autocorrelation from the pairs
    sigma = Estimator.ATT_NOISE_RAD
    starts, pairs = [], []
    for seed in range(400):
        e = _errors(seed, 1.0 + DT_S)
        starts.append(e[0])
        pairs.append((e[0], e[-1]))
    starts_a = np.asarray(starts)
    np.testing.assert_allclose(starts_a.std(axis=0), sigma, rtol=0.12)
    a = np.asarray([p[0] for p in pairs]).ravel()
    b = np.asarray([p[1] for p in pairs]).ravel()
    rho = float(np.corrcoef(a, b)[0, 1])
    np.testing.assert_allclose(rho, math.exp(-1.0 / Estimator.ATT_ERR_TAU_S), atol=0.03)


def test_attitude_error_is_smooth_sample_to_sample() -> None:
    e = _errors(3, 4.0)
    step = np.abs(np.diff(e, axis=0)).max()
    # a white error would jump by ~sigma between samples; this one by the process increment
    assert step < 6 * Estimator.ATT_NOISE_RAD * math.sqrt(2 * DT_S / Estimator.ATT_ERR_TAU_S)
    assert np.abs(e).max() < 5 * Estimator.ATT_NOISE_RAD


def test_attitude_error_is_seeded() -> None:
    np.testing.assert_array_equal(_errors(11, 0.5), _errors(11, 0.5))
    assert not np.array_equal(_errors(11, 0.5), _errors(12, 0.5))


def test_attitude_error_rotates_any_true_attitude() -> None:
    s, c = math.sin(0.4), math.cos(0.4)
    q = (c, 0.0, s, 0.0)  # pitched 0.8 rad
    e = _errors(5, 0.2, q)
    assert np.abs(e).max() < 5 * Estimator.ATT_NOISE_RAD
