"""The base exception of the companion: every exception it defines derives from
:class:`CompanionError`, like mink's ``MinkError``.

    try:
        mission = load_mission(path)
        ...
    except CompanionError as e:     # a mission, link, command, log or trajectory error
        ...

Each subclass keeps its second, built-in base (``ValueError`` for a bad input: a mission, a
URL, a log file; ``RuntimeError`` for a failure at run time: the link, a command), so callers
that catch those still do. The IK library :mod:`companion.tpik` imports nothing from the rest
of the companion and has its own base, ``companion.tpik.errors.TpikError``.
"""

from __future__ import annotations

__all__ = ["CompanionError"]


class CompanionError(Exception):
    """Base class of every exception raised by the companion (outside ``companion.tpik``)."""
