"""A lighter MAVLink 2 packer for the streamed telemetry, byte-identical to pymavlink's.

pymavlink's ``MAVLink_message.pack`` builds a header object, a bytearray, a CRC object and two
small structs per frame (~10 us); here a frame is one ``Struct.pack`` of the payload with the
message class's own precompiled ``unpacker`` (its wire-order format), the MAVLink 2 trailing-zero
truncation, one precompiled header struct and one CRC-16/MCRF4XX call (pymavlink's ``fastcrc``
one) over header, payload and the class's ``crc_extra``, as the MAVLink 2 specification
(https://mavlink.io/en/guide/serialization.html) and pymavlink's ``_pack`` do.

Only unsigned frames of purely numeric messages take this path (:func:`fast_packable`); signed
frames and messages with char[] fields keep pymavlink's packer.
tests/vehicle_sim/test_mavlink_pack.py compares the bytes with pymavlink's for every message of
:data:`FAST_MESSAGE_IDS` over seeded random field values.
"""

from __future__ import annotations

import operator
import struct

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["FAST_MESSAGE_IDS", "fast_packable", "pack_unsigned"]

#: The streamed telemetry of vehicle_sim.mavlink_telemetry.ONBOARD_RATES_HZ / GCS_RATES_HZ.
FAST_MESSAGE_IDS = frozenset({
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    mavlink.MAVLINK_MSG_ID_VFR_HUD,
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
    mavlink.MAVLINK_MSG_ID_TIMESYNC,
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_ALTITUDE,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
    mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink.MAVLINK_MSG_ID_ODOMETRY,
})

_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id lo, id hi
_CRC = struct.Struct("<H")
_mcrf4xx = mavlink.mcrf4xx  # fastcrc's CRC-16/MCRF4XX, or None (then pymavlink's x25crc)


def _crc16(buf: bytes) -> int:
    if _mcrf4xx is not None:
        return _mcrf4xx(buf, 0xFFFF)
    return mavlink.x25crc(buf).crc


class _Spec:
    """What packing one message class needs: its wire-order fields and precompiled structs."""

    __slots__ = ("get", "arrays", "payload", "crc_extra", "id_lo", "id_hi")

    def __init__(self, cls: type) -> None:
        #: the field values in wire order, one C call
        self.get = operator.attrgetter(*cls.ordered_fieldnames)
        #: (wire index, length) of the array fields (flattened, elements 0..n-1 as pymavlink)
        self.arrays = tuple((i, n) for i, n in enumerate(cls.array_lengths) if n)
        self.payload = cls.unpacker
        self.crc_extra = bytes((cls.crc_extra,))
        self.id_lo = cls.id & 0xFFFF
        self.id_hi = cls.id >> 16


def _numeric(cls: type) -> bool:
    return not any(t.startswith("char") for t in cls.fieldtypes)


_SPECS: dict[type, _Spec] = {
    cls: _Spec(cls)
    for cls in mavlink.mavlink_map.values()
    if cls.id in FAST_MESSAGE_IDS and _numeric(cls)
}


def fast_packable(msg: mavlink.MAVLink_message) -> bool:
    """True if :func:`pack_unsigned` packs this message (a numeric message of the fast set)."""
    return type(msg) in _SPECS


def pack_unsigned(msg: mavlink.MAVLink_message, seq: int, src_system: int,
                  src_component: int) -> bytes:
    """The unsigned MAVLink 2 frame of ``msg`` with header sequence ``seq``; the bytes
    ``msg.pack(mav)`` gives for an unsigned ``mav`` with that seq and source.

    Raises what pymavlink raises on a bad field (struct.error out of range, IndexError on a
    short array, KeyError if the message is not :func:`fast_packable`).
    """
    spec = _SPECS[type(msg)]
    values = spec.get(msg)
    if spec.arrays:
        flat: list = []
        start = 0
        for i, n in spec.arrays:
            flat.extend(values[start:i])
            v = values[i]
            flat.extend([v[k] for k in range(n)])  # as pymavlink: elements 0..n-1
            start = i + 1
        flat.extend(values[start:])
        values = flat
    payload = spec.payload.pack(*values)
    # MAVLink 2 truncates trailing zero bytes of the payload, keeping at least one
    payload = payload.rstrip(b"\x00") or payload[:1]
    header = _HEADER.pack(253, len(payload), 0, 0, seq, src_system, src_component,
                          spec.id_lo, spec.id_hi)
    body = header[1:] + payload
    return header[:1] + body + _CRC.pack(_crc16(body + spec.crc_extra))
