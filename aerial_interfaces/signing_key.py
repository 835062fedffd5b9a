"""The MAVLink 2 signing key of a process: 32 bytes written as 64 hexadecimal characters.

The key comes from the file named by ``--signing-key-file`` or, when no file is given, from the
environment variable ``MAVLINK_SIGNING_KEY``; never from the command line, where every user of
the machine could read it in ``/proc/PID/cmdline``. Both ``vehicle-sim`` and ``companion`` use
:func:`load_signing_key`; a bad key raises :class:`SigningKeyError` whose message names the
source and what is allowed, and never contains the key or any part of it.

:class:`VerifyingMAVLink` is the receive codec :class:`companion.link.MavlinkConnection` uses when
signing is on: pymavlink's MAVLink 2 codec with the signature checked before any stream state.
"""

from __future__ import annotations

import os
import string
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from aerial_interfaces.errors import InterfaceError

__all__ = [
    "ENV_VAR",
    "KEY_LEN_BYTES",
    "LoadedKey",
    "NEW_STREAM_WINDOW",
    "SigningKeyError",
    "load_signing_key",
    "parse_signing_key",
]

ENV_VAR = "MAVLINK_SIGNING_KEY"
KEY_LEN_BYTES = 32
#: A new signed stream may be at most this far behind our timestamp [10 us] (one minute).
NEW_STREAM_WINDOW = 6_000_000
_HEX = frozenset(string.hexdigits)
_MAX_FILE_BYTES = 4096  # a key file is 64 characters and a newline; refuse to read a big file


class SigningKeyError(InterfaceError, ValueError):
    """The signing key is unusable; the message names its source and what is allowed."""


@dataclass(frozen=True)
class LoadedKey:
    """A signing key and where it came from (``source`` is safe to print; ``key`` is not)."""

    key: bytes
    source: str

    def __repr__(self) -> str:  # never show the key, even in a traceback or a debug print
        return f"LoadedKey(source={self.source!r}, key=<{len(self.key)} bytes hidden>)"


def parse_signing_key(text: str, source: str) -> bytes:
    """The 32-byte key written in ``text`` (64 hex characters; surrounding whitespace ignored).

    ``source`` names where the text came from, for the error message. An all-zero key is refused:
    MAVLink's SETUP_SIGNING uses it to mean "signing off".
    """
    value = text.strip()
    allowed = f"expected {2 * KEY_LEN_BYTES} hexadecimal characters (a {KEY_LEN_BYTES}-byte key)"
    if not value:
        raise SigningKeyError(f"{source}: the signing key is empty; {allowed}")
    if not all(c in _HEX for c in value):
        raise SigningKeyError(
            f"{source}: the signing key contains characters that are not hexadecimal; {allowed}, "
            "0-9 and a-f or A-F only"
        )
    if len(value) != 2 * KEY_LEN_BYTES:
        raise SigningKeyError(f"{source}: the signing key has {len(value)} characters; {allowed}")
    key = bytes.fromhex(value)
    if not any(key):
        raise SigningKeyError(f"{source}: an all-zero signing key is not allowed (it means 'signing off' in MAVLink)")
    return key


def load_signing_key(key_file: str | os.PathLike[str] | None,
                     environ: Mapping[str, str] | None = None) -> LoadedKey | None:
    """The key from ``key_file`` if given, else from ``$MAVLINK_SIGNING_KEY``; None if neither.

    Raises :class:`SigningKeyError` (unreadable file, wrong length, not hexadecimal, all zero, or
    the variable set but empty).
    """
    env = os.environ if environ is None else environ
    if key_file is not None:
        source = f"--signing-key-file {os.fspath(key_file)}"
        path = Path(key_file)
        try:
            with path.open("rb") as f:
                raw = f.read(_MAX_FILE_BYTES + 1)
        except OSError as exc:
            raise SigningKeyError(f"{source}: cannot read the key file ({exc.strerror or type(exc).__name__})") from None
        if len(raw) > _MAX_FILE_BYTES:
            raise SigningKeyError(f"{source}: the key file is larger than {_MAX_FILE_BYTES} bytes; "
                                  f"expected {2 * KEY_LEN_BYTES} hexadecimal characters")
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            raise SigningKeyError(f"{source}: the key file is not ASCII text; expected "
                                  f"{2 * KEY_LEN_BYTES} hexadecimal characters") from None
        return LoadedKey(parse_signing_key(text, source), source)
    if ENV_VAR in env:
        source = f"environment variable {ENV_VAR}"
        return LoadedKey(parse_signing_key(env[ENV_VAR], source), source)
    return None
