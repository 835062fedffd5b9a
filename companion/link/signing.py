"""MAVLink 2 signature checking as the reference C library does it (``mavlink_signature_check``)."""

from __future__ import annotations

import hashlib
import hmac

from aerial_interfaces.signing_key import NEW_STREAM_WINDOW
from companion.link._mav import mavlink

__all__ = ["VerifyingMAVLink"]


class VerifyingMAVLink(mavlink.MAVLink):
    """pymavlink's MAVLink 2 codec whose ``check_signature`` follows the reference C library
    (``mavlink_signature_check``): the 48-bit signature is compared *first*, and only a correctly
    signed frame may create a stream or move its timestamp. pymavlink's own check records the
    timestamp before comparing the signature, so a single forged frame with a far-future
    timestamp would make every later genuine frame of that (link id, system, component) stream
    look replayed: a denial of service by anyone on the link. The rules are the signing
    specification's: a known stream's timestamp must grow strictly; a new stream may be at most
    one minute (6,000,000 x 10 us) behind our timestamp. Configure it with mavutil's
    ``setup_signing`` (``MavlinkConnection`` does when given a ``SigningConfig``).
    """

    def check_signature(self, msgbuf, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803 - pymavlink's names
        signing = self.signing
        if signing.secret_key is None:
            return False
        buf = bytes(msgbuf)
        if len(buf) < 12 + 13:
            return False
        expected = hashlib.sha256(signing.secret_key + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, buf[-6:]):
            return False
        stamp = int.from_bytes(buf[-12:-6], "little")
        stream = (buf[-13], srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None and stamp <= last:
            return False
        if last is None and stamp + NEW_STREAM_WINDOW < signing.timestamp:
            return False
        signing.stream_timestamps[stream] = stamp
        signing.timestamp = max(signing.timestamp, stamp)
        return True
