"""The simulator's one base exception.

Every exception class vehicle_sim defines derives from :class:`VehicleSimError`, so code that must
catch "anything the simulator refused" has one name to catch (mink's ``MinkError``, MAVSDK's one
error class per plugin). Each subclass also keeps the builtin base it has always had
(``ValueError`` for a bad value), so ``except ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = ["VehicleSimError"]


class VehicleSimError(Exception):
    """Base of every exception raised by a vehicle_sim class (parameters, setpoints, options)."""
