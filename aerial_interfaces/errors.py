"""The base exception of the shared interfaces: every exception :mod:`aerial_interfaces`
defines derives from :class:`InterfaceError`, like mink's ``MinkError``.

Each subclass is also a ``ValueError`` (each names a bad input: a bus endpoint or payload, a
PX4 mode, a signing key, a URDF), so callers that catch ``ValueError`` still do:

* ``aerial_interfaces.bus.BusConfigError``, ``aerial_interfaces.bus.PayloadError``
  (and ``aerial_interfaces.arm_protocol.CommandRejected``);
* ``aerial_interfaces.px4_modes.UnknownModeError``;
* ``aerial_interfaces.signing_key.SigningKeyError``;
* ``aerial_interfaces.description.UrdfError``.
"""

from __future__ import annotations

__all__ = ["InterfaceError"]


class InterfaceError(Exception):
    """Base class of every exception raised by ``aerial_interfaces``."""
