"""The base exception of the arm emulator: every exception ``arms`` defines derives from
:class:`ArmsError`, like mink's ``MinkError``. Errors in the bus messages it decodes are
``aerial_interfaces.errors.InterfaceError`` (the shared package's base), not this one.
"""

from __future__ import annotations

__all__ = ["ArmsError"]


class ArmsError(Exception):
    """Base class of every exception raised by the dual-arm servo emulator (``arms``)."""
