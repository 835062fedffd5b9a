"""The companion process: set-based task-priority IK (companion.tpik), robot models, estimation,
the MAVLink link, the Zenoh arm client, missions, the control loop, flight logs and the CLI.

Importing ``companion`` is cheap; heavy modules load on use.
"""

from companion.errors import CompanionError

__all__ = ["CompanionError", "__version__"]

__version__ = "0.1.0"
