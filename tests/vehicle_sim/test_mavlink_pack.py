"""vehicle_sim.mavlink_pack against pymavlink: byte-identical frames for every fast-pathed
message, over seeded random field values (zeros included, so the MAVLink 2 trailing-zero
truncation is exercised), and every sequence number."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from vehicle_sim.mavlink_pack import FAST_MESSAGE_IDS, fast_packable, pack_unsigned

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1), "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1),
}


def _value(rng: np.random.Generator, ftype: str):
    if rng.random() < 0.3:  # zeros: trailing ones are truncated on the wire
        return 0.0 if ftype in ("float", "double") else 0
    if ftype in ("float", "double"):
        return float(rng.normal(0.0, 10.0 ** rng.integers(-3, 6)))
    lo, hi = _INT_RANGES[ftype]
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 else np.int64))


def _random_message(cls: type, rng: np.random.Generator) -> mavlink.MAVLink_message:
    kw = {}
    for name, ftype, n in zip(cls.fieldnames, cls.fieldtypes,
                              [cls.array_lengths[cls.ordered_fieldnames.index(f)]
                               for f in cls.fieldnames], strict=True):
        base = ftype.split("[")[0]
        kw[name] = [_value(rng, base) for _ in range(n)] if n else _value(rng, base)
    return cls(**kw)


_CLASSES = sorted((mavlink.mavlink_map[i] for i in FAST_MESSAGE_IDS), key=lambda c: c.id)


@pytest.mark.parametrize("cls", _CLASSES, ids=lambda c: c.msgname)
def test_frames_are_byte_identical_to_pymavlink(cls: type) -> None:
    rng = np.random.default_rng([20261222, cls.id])
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for k in range(2000):
        msg = _random_message(cls, rng)
        assert fast_packable(msg)
        mav.seq = k % 256
        mav.srcSystem = int(rng.integers(0, 256))
        mav.srcComponent = int(rng.integers(0, 256))
        fast = pack_unsigned(msg, mav.seq, mav.srcSystem, mav.srcComponent)
        assert fast == msg.pack(mav), (cls.msgname, k)


def test_an_all_zero_payload_keeps_one_byte() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mavlink.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert pack_unsigned(msg, 0, 1, 1) == msg.pack(mav)
    assert pack_unsigned(msg, 0, 1, 1)[1] == 1  # payload length


def test_out_of_range_fields_raise_as_pymavlink_does() -> None:
    msg = mavlink.MAVLink_sys_status_message(0, 0, 0, 70000, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    with pytest.raises(struct.error):
        pack_unsigned(msg, 0, 1, 1)
    with pytest.raises(struct.error):
        msg.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))


def test_text_messages_keep_pymavlink() -> None:
    assert not fast_packable(mavlink.MAVLink_statustext_message(6, b"hello", 0, 0))
