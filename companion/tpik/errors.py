"""The exceptions of ``companion.tpik``: every one derives from :class:`TpikError`.

Catch ``TpikError`` to catch any rejection by the library (a bad task, system, configuration or
evaluation); each subclass is also a ``ValueError``, since each names a bad input (the field and
the value), like mink's ``MinkError`` family.
"""

from __future__ import annotations

__all__ = ["TpikError", "TaskError", "SystemConfigError", "ConfigurationError", "ModelError"]


class TpikError(Exception):
    """Base class of every exception raised by ``companion.tpik``."""


class TaskError(TpikError, ValueError):
    """Bad task definition, evaluation or hierarchy; the message names the task and the field."""


class SystemConfigError(TpikError, ValueError):
    """Bad multi-robot system definition or use (agents, controlled variables, eq. 4)."""


class ConfigurationError(TpikError, ValueError):
    """Bad use of a robot configuration: unknown frame or joint name, bad state vector."""


ModelError = ConfigurationError
"""The name the robot models (``companion.models``) raise it under."""
