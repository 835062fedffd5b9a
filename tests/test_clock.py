"""The sim clock every process shares (aerial_interfaces.bus.Clock): smooth, monotonic, follows restarts."""

import json
import time

from aerial_interfaces.bus import Clock


def sample(t: float, speed: float = 1.0) -> bytes:
    return json.dumps({"sim_time_s": t, "speed": speed, "seq": 0}).encode()


def test_never_goes_backwards_between_samples():
    c = Clock()
    c.on_clock_sample(sample(10.0))
    time.sleep(0.05)
    ahead = c.now()
    assert 10.0 < ahead <= 10.02 + 1e-9  # extrapolation is capped at one period
    c.on_clock_sample(sample(10.01))  # behind what now() already returned
    assert c.now() >= ahead
    c.on_clock_sample(sample(9.995))  # a reordered sample is ignored
    assert c.now() >= ahead


def test_follows_a_restarted_simulator_and_reports_speed():
    c = Clock()
    assert not c.is_sim and c.speed == 1.0
    c.on_clock_sample(sample(100.0, speed=4.0))
    assert c.is_sim and c.speed == 4.0
    c.on_clock_sample(sample(0.5, speed=4.0))  # more than restart_jump_s behind: a restart
    assert 0.5 <= c.now() < 0.6
