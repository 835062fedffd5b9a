"""The emulator's fast paths give exactly what the plain code gives.

``ServoChain.step`` (inlined, with its fixed-point and jammed-joint shortcuts) against
``ServoChain.step_reference`` (the model as first written), bit for bit; and the emulator's
hand-written state payload against ``ArmState.encode()``, byte for byte.
"""

from __future__ import annotations

import json
import random
import struct

import pytest

from aerial_interfaces.arm_protocol import HOME_POSITION_RAD, decode_state, joint_limits
from aerial_interfaces.bus import open_session
from arms.emulator import ArmEmulator, EmulatorConfig, StuckJoint
from arms.servo import ServoChain, ServoParams

from .payloads import BAD_PAYLOADS

_BAD = [payload for payloads in BAD_PAYLOADS.values() for payload in payloads]


def _bits(chain: ServoChain) -> list[bytes]:
    return [struct.pack("<d", x) for x in (*chain._q, *chain._v, *chain._a_demand)]


@pytest.mark.slow
def test_fast_step_is_bit_identical_to_the_reference_model():
    rng = random.Random(1)
    for trial in range(150):
        side = rng.choice(["left", "right"])
        lim = joint_limits(side)
        fast = ServoChain(lim, ServoParams(), HOME_POSITION_RAD[side])
        ref = ServoChain(lim, ServoParams(), HOME_POSITION_RAD[side])
        for k in range(150):
            r = rng.random()
            if r < 0.1:  # anywhere, past the stops too, with or without feed-forward
                pos = [rng.uniform(lm.lower_rad - 0.5, lm.upper_rad + 0.5) for lm in lim]
                vel = [rng.uniform(-5, 5) for _ in lim] if rng.random() < 0.5 else None
                for c in (fast, ref):
                    c.set_reference(pos, vel)
            elif r < 0.12:
                for c in (fast, ref):
                    c.hold()
            elif r < 0.13:
                index, stuck = rng.randrange(4), rng.random() < 0.7
                for c in (fast, ref):
                    c.set_stuck(index, stuck)
            elif r < 0.15:  # onto the stops
                pos = [lm.upper_rad if rng.random() < 0.5 else lm.lower_rad for lm in lim]
                for c in (fast, ref):
                    c.set_reference(pos, [0.0] * 4)
            dt = rng.choice([0.0, 0.0004, 0.001, 0.002, 0.0099, 0.01, 0.012, 0.05, rng.uniform(0, 0.1), 1.0])
            fast.step(dt)
            ref.step_reference(dt)
            assert _bits(fast) == _bits(ref), (trial, k)


def test_state_payload_is_byte_identical_to_the_dataclass_encoding():
    session = open_session()
    config = EmulatorConfig(namespace="fastpath", stuck_joints=(StuckJoint("left", 2),), stuck_after_s=1.0)
    emu = ArmEmulator(session, config)
    try:
        rng = random.Random(2)
        arm = emu._arms["left"]
        t = arm.t
        seq = 0
        home = list(HOME_POSITION_RAD["left"])
        seen_errors = 0
        for k in range(600):
            if k == 300:  # the status says "sim" from now on
                emu._clock.on_clock_sample(b'{"sim_time_s": 5.0, "speed": 4.0}')
            r = rng.random()
            if r < 0.6:
                pos = [h + rng.uniform(-3, 3) for h in home]
                payload = {"seq": seq, "stamp": t, "position": pos}
                if rng.random() < 0.5:
                    payload["velocity"] = [rng.uniform(-4, 4) for _ in pos]
                seq = max(0, seq + rng.choice([1, 1, 1, 0, -1]))  # some stale ones
                arm.in_flight.append((t + rng.uniform(0, 0.01), json.dumps(payload).encode()))
            elif r < 0.7:
                arm.in_flight.append((t, rng.choice(_BAD)))
            elif r < 0.72:
                arm.in_flight.append((t, b'{"seq": "\xc3\xa9\\u00e9\\n"}'))  # a non-ASCII error message
            t += rng.choice([0.01, 0.01, 0.003, 0.3])  # 0.3 s: the watchdog trips
            emu._advance(arm, t)
            fast = emu._encode_state(arm)
            arm.state_seq -= 1
            assert fast == emu._state(arm).encode(), k
            decode_state(fast)
            seen_errors += arm.last_error is not None
        counters = arm.counters
        assert counters["accepted"] > 100 and counters["stale_seq"] > 10 and counters["malformed"] > 10
        assert counters["clamped"] > 10 and seen_errors
    finally:
        emu.close()
        session.close()
