"""The state estimator on a synthetic flight with seeded noise, IMU bias, mocap latency and
dropouts: error bounds against the truth, latency compensation, degraded/lost flags, bad samples."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aerial_interfaces.frames import euler_zyx_to_quat, quat_to_matrix
from companion.estimation import EstimatorConfig, MocapSample, StateEstimator, parse_mocap_payload

G = 9.80665
W = 1.0  # rad/s of the horizontal circle
BIAS_FRD = np.array([0.08, -0.05, 0.12])
LATENCY_S = 0.025


def truth(t: float):
    """Position, velocity, acceleration (NED), Euler angles and their rates at t."""
    p = np.array([1.5 * math.cos(W * t), 1.5 * math.sin(W * t), -2.0 + 0.3 * math.sin(2 * W * t)])
    v = np.array([-1.5 * W * math.sin(W * t), 1.5 * W * math.cos(W * t), 0.6 * W * math.cos(2 * W * t)])
    a = np.array([-1.5 * W**2 * math.cos(W * t), -1.5 * W**2 * math.sin(W * t),
                  -1.2 * W**2 * math.sin(2 * W * t)])
    rpy = np.array([0.1 * math.sin(1.3 * t), 0.08 * math.cos(0.9 * t), 0.5 * t])
    rpy_dot = np.array([0.13 * math.cos(1.3 * t), -0.072 * math.sin(0.9 * t), 0.5])
    return p, v, a, rpy, rpy_dot


def body_rates(rpy, rpy_dot):
    r, p, _ = rpy
    dr, dp, dy = rpy_dot
    return np.array([dr - dy * math.sin(p),
                     dp * math.cos(r) + dy * math.sin(r) * math.cos(p),
                     -dp * math.sin(r) + dy * math.cos(r) * math.cos(p)])


def mocap_payload(seq, stamp, pos, q):
    return json.dumps({"seq": seq, "stamp": stamp, "position_ned": list(map(float, pos)),
                       "quaternion_wxyz": list(map(float, q))}).encode()


def fly(config=None, *, seed=1, duration_s=6.0, dropouts=(), extra_payloads=(), latency_s=LATENCY_S):
    """Run the estimator over a synthetic flight; events in arrival order. Returns per-tick
    arrays: time, position error, velocity error, estimates."""
    rng = np.random.default_rng(seed)
    events = []  # (arrival_s, order, kind, data)
    for k in range(int(duration_s * 50)):  # HIGHRES_IMU at 50 Hz
        t = k * 0.02
        _, _, a, rpy, _ = truth(t)
        R = quat_to_matrix(euler_zyx_to_quat(*rpy))
        f = R.T @ (a - np.array([0.0, 0.0, G])) + BIAS_FRD + rng.normal(0, 0.05, 3)
        events.append((t + 0.002, 1, "imu", f))
    for k in range(int(duration_s * 100)):  # ATTITUDE at 100 Hz
        t = k * 0.01 + 0.003
        _, _, _, rpy, rpy_dot = truth(t)
        events.append((t + 0.001, 2, "att", (rpy + rng.normal(0, 0.002, 3), body_rates(rpy, rpy_dot))))
    seq = 0
    for k in range(int(duration_s * 100)):  # mocap at 100 Hz, captured at t, arriving later
        t = k * 0.01 + 0.001
        if any(a <= t < b for a, b in dropouts):
            continue
        p, _, _, rpy, _ = truth(t)
        pos = p + rng.normal(0, 0.002, 3)
        arrival = t + latency_s + rng.uniform(0, 0.004)
        events.append((arrival, 3, "mocap", mocap_payload(seq, t, pos, euler_zyx_to_quat(*rpy))))
        seq += 1
    for arrival, payload in extra_payloads:
        events.append((arrival, 4, "mocap", payload))
    for k in range(int(duration_s * 100)):  # the control loop at 100 Hz
        events.append((k * 0.01 + 0.005, 5, "tick", None))
    events.sort(key=lambda e: (e[0], e[1]))
    est = StateEstimator(config)
    out = {"t": [], "pos_err": [], "vel_err": [], "est": [], "age": []}
    for arrival, _, kind, data in events:
        if kind == "imu":
            est.add_imu(data, t_s=arrival)
        elif kind == "att":
            rpy, rates = data
            est.add_attitude(*rpy, *rates, t_s=arrival)
        elif kind == "mocap":
            est.add_mocap_payload(data, received_s=arrival)
        else:
            e = est.estimate(now_s=arrival)
            if not e.valid:
                continue
            p, v, _, _, _ = truth(arrival)
            out["t"].append(arrival)
            out["pos_err"].append(np.linalg.norm(np.array(e.position_ned) - p))
            out["vel_err"].append(np.linalg.norm(np.array(e.velocity_ned) - v))
            out["est"].append(e)
            out["age"].append(e.mocap_age_s)
    for key in ("t", "pos_err", "vel_err", "age"):
        out[key] = np.asarray(out[key])
    out["stats"] = est.stats()
    return out


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_error_bounds_and_attitude():
    out = fly()
    settled = out["t"] > 1.0
    pos_rms, vel_rms = rms(out["pos_err"][settled]), rms(out["vel_err"][settled])
    print(f"\nestimator vs truth (25 ms mocap latency): position RMS {pos_rms * 1000:.2f} mm, "
          f"max {out['pos_err'][settled].max() * 1000:.2f} mm; velocity RMS {vel_rms:.4f} m/s")
    assert pos_rms < 0.004
    assert vel_rms < 0.05
    last = out["est"][-1]
    # The accelerometer bias is learnt (body FRD).
    np.testing.assert_allclose(last.accel_bias_frd_m_s2, BIAS_FRD, atol=0.03)
    # Attitude from the autopilot's ATTITUDE, Euler rates recovered from the body rates.
    _, _, _, rpy, rpy_dot = truth(last.time_s)
    np.testing.assert_allclose([last.roll_rad, last.pitch_rad], rpy[:2], atol=0.01)
    np.testing.assert_allclose([last.roll_rate_rad_s, last.pitch_rate_rad_s, last.yaw_rate_rad_s],
                               rpy_dot, atol=0.01)
    assert last.attitude_source == "autopilot" and not last.degraded and not last.mocap_lost
    assert out["stats"].mocap_accepted == 600 and out["stats"].mocap_malformed == 0


def test_latency_compensation_reduces_the_lag_error():
    on = fly(EstimatorConfig(compensate_latency=True), latency_s=0.04)
    off = fly(EstimatorConfig(compensate_latency=False), latency_s=0.04)
    s_on, s_off = on["t"] > 1.0, off["t"] > 1.0
    e_on, e_off = rms(on["pos_err"][s_on]), rms(off["pos_err"][s_off])
    v_on, v_off = rms(on["vel_err"][s_on]), rms(off["vel_err"][s_off])
    print(f"\n40 ms latency: position RMS {e_on * 1000:.2f} mm compensated vs {e_off * 1000:.2f} mm "
          f"not; velocity RMS {v_on:.4f} vs {v_off:.4f} m/s")
    # Uncompensated, the estimate trails by about speed x latency (1.6 m/s x 40 ms).
    assert e_off > 0.03
    assert e_on < e_off / 5


def test_coasting_through_a_dropout_and_the_flags():
    out = fly(dropouts=[(3.0, 3.3), (4.5, 5.3)], duration_s=6.0)
    t, est = out["t"], out["est"]
    degraded = np.array([e.degraded for e in est])
    lost = np.array([e.mocap_lost for e in est])
    last_before_first = 2.991  # capture time of the last sample before the first dropout
    # Coasting on the IMU through 0.3 s without mocap stays within 2 cm.
    coast = (t >= 3.0) & (t <= 3.35)
    print(f"\n0.3 s mocap dropout: max position error {out['pos_err'][coast].max() * 1000:.2f} mm while coasting")
    assert out["pos_err"][coast].max() < 0.02
    # Degraded exactly once the newest sample is older than 0.1 s; never lost in 0.3 s.
    first_deg = t[np.argmax(degraded & (t > 2.5))]
    assert 0.1 < first_deg - last_before_first <= 0.1 + 0.011
    np.testing.assert_array_equal(degraded[(t > 1.0)], out["age"][(t > 1.0)] > 0.1)
    assert not lost[(t > 1.0) & (t < 4.5)].any()
    # The long dropout: lost once the age passes 0.5 s, recovered when samples return.
    first_lost = t[np.argmax(lost)]
    assert 0.5 < first_lost - 4.491 <= 0.5 + 0.011
    np.testing.assert_array_equal(lost[t > 1.0], out["age"][t > 1.0] > 0.5)
    after = t > 5.5
    assert not degraded[after].any() and not lost[after].any()
    assert out["pos_err"][after].max() < 0.01


def test_bad_samples_are_dropped_and_counted():
    bad = [
        (2.0, b"not json"),
        (2.01, b"[1, 2, 3]"),
        (2.02, json.dumps({"seq": 10_000, "stamp": 2.0, "position_ned": [0, 0]}).encode()),
        (2.03, b'{"seq": 10001, "stamp": 2.0, "position_ned": [NaN, 0, 0], "quaternion_wxyz": [1, 0, 0, 0]}'),
        (2.04, json.dumps({"seq": "7", "stamp": 2.0, "position_ned": [0, 0, 0],
                           "quaternion_wxyz": [1, 0, 0, 0]}).encode()),
        (2.05, json.dumps({"seq": 10002, "stamp": 2.0, "position_ned": [0, 0, 0],
                           "quaternion_wxyz": [2, 0, 0, 0]}).encode()),
        (2.06, mocap_payload(3, 0.5, [0, 0, 0], [1, 0, 0, 0])),  # out of order (old seq)
    ]
    out = fly(extra_payloads=bad)
    st = out["stats"]
    assert st.mocap_malformed == 6
    assert st.mocap_out_of_order == 1
    assert st.mocap_accepted == 600
    assert rms(out["pos_err"][out["t"] > 1.0]) < 0.004


def test_outliers_rejected_and_exact_payload_errors():
    est = StateEstimator()
    for k in range(20):
        est.add_imu((0.0, 0.0, -G), t_s=k * 0.01)
        est.add_attitude(0.0, 0.0, 0.0, t_s=k * 0.01)
        ok = est.add_mocap_payload(mocap_payload(k, k * 0.01, [1.0, 2.0, -3.0], [1, 0, 0, 0]),
                                   received_s=k * 0.01 + 0.02)
        assert ok
    # a 1 m jump is not believed
    assert not est.add_mocap_payload(mocap_payload(20, 0.2, [2.0, 2.0, -3.0], [1, 0, 0, 0]), received_s=0.22)
    assert est.stats().mocap_outliers == 1
    e = est.estimate(now_s=0.21)
    np.testing.assert_allclose(e.position_ned, [1.0, 2.0, -3.0], atol=1e-3)
    with pytest.raises(ValueError, match=r"mocap/pose: field 'position_ned' must be a list of 3 numbers"):
        parse_mocap_payload(b'{"seq": 1, "stamp": 0.0, "position_ned": [1], "quaternion_wxyz": [1,0,0,0]}')
    with pytest.raises(ValueError, match=r"mocap/pose: field 'stamp' must be a number, got None"):
        parse_mocap_payload(b'{"seq": 1, "position_ned": [1, 2, 3], "quaternion_wxyz": [1,0,0,0]}')
    with pytest.raises(ValueError, match=r"EstimatorConfig.mocap_timeout_s must be a positive number, got -1"):
        EstimatorConfig(mocap_timeout_s=-1)
    with pytest.raises(ValueError, match=r"degraded_after_s \(0.6\) must be below mocap_timeout_s \(0.5\)"):
        EstimatorConfig(degraded_after_s=0.6)


def test_no_mocap_yet_is_lost_and_events_reported():
    events = []
    est = StateEstimator(on_event=lambda k, m, lvl: events.append(k))
    e = est.estimate(now_s=1.0)
    assert not e.valid and e.degraded and e.mocap_lost and math.isinf(e.mocap_age_s)
    est.add_attitude(0.0, 0.0, 0.0, t_s=1.0)
    est.add_imu((0.0, 0.0, -G), t_s=1.0)
    est.add_mocap_payload(mocap_payload(0, 1.0, [0, 0, -1], [1, 0, 0, 0]), received_s=1.02)
    est.add_imu((0.0, 0.0, -G), t_s=1.02)
    e = est.estimate(now_s=1.03)
    assert e.valid and not e.degraded and not e.mocap_lost
    assert events == ["estimate_degraded", "mocap_lost", "estimator_init", "estimate_recovered",
                      "mocap_regained"]


def test_a_time_base_jump_reinitialises_instead_of_corrupting_the_estimate():
    """Mocap on the sim clock arrives first, then IMU samples stamped on the wall clock (the sim
    clock not heard yet), then everything on the sim clock: the filter must not predict across
    the 7000 s jump (it did: the estimate went thousands of metres off)."""
    from companion.estimation import MocapSample, StateEstimator

    est = StateEstimator()
    est.add_attitude(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, t_s=0.5)
    est.add_mocap(MocapSample(1, 0.5, (1.0, 2.0, -3.0), (1.0, 0.0, 0.0, 0.0)), received_s=0.5)
    est.add_attitude(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, t_s=7000.0)
    est.add_imu((0.0, 0.0, -9.81), t_s=7000.0)  # wall-clock stamp
    for k in range(1, 60):  # back on the sim clock
        t = 0.5 + 0.01 * k
        est.add_attitude(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, t_s=t)
        est.add_imu((0.0, 0.0, -9.81), t_s=t)
        est.add_mocap(MocapSample(1 + k, t, (1.0, 2.0, -3.0), (1.0, 0.0, 0.0, 0.0)), received_s=t)
    e = est.estimate(1.09)
    np.testing.assert_allclose(e.position_ned, (1.0, 2.0, -3.0), atol=0.01)
    assert not e.degraded
    stats = est.stats()
    assert stats.reinitialisations >= 1
    assert stats.imu_dropped == 0  # without the reset every later IMU sample was dropped as out of order


def test_imu_behind_a_mocap_sample_stamped_ahead_is_held_not_dropped():
    """Under load the sim clock reaches the companion after the mocap sample stamped on it: the
    mocap node is then newer than the IMU samples that follow. They are held from that node on
    (the estimate keeps its IMU, not "no IMU"); only one older than the input held is dropped."""
    est = StateEstimator(EstimatorConfig())
    est.add_attitude(0.0, 0.0, 0.0, t_s=0.0)
    est.add_imu([0.0, 0.0, -9.80665], t_s=0.0)
    assert est.add_mocap(MocapSample(0, 0.0, (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0)), received_s=0.0)
    assert est.add_mocap(MocapSample(1, 0.05, (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0)), received_s=0.05)
    est.add_attitude(0.0, 0.0, 0.0, t_s=0.03)
    assert est.add_imu([1.0, 0.0, -9.80665], t_s=0.03)  # behind the mocap node at 0.05 s: held
    assert not est.add_imu([0.0, 0.0, -9.80665], t_s=0.02)  # older than the input held: dropped
    e = est.estimate(0.1)
    assert e.imu_ok and not e.degraded
    assert est.stats().imu_samples == 2 and est.stats().imu_dropped == 1
    assert e.velocity_ned[0] > 0.0  # the held 1 m/s^2 forward drives the prediction past 0.05 s
