"""What the companion, the simulator and the arm emulator agree on, and nothing else.

A real aircraft carries the companion alone; it and the two simulated parts (``vehicle_sim``,
``arms``) meet only through the interfaces here, so none of the three imports another:

* :mod:`aerial_interfaces.frames`: NED/FRD and NWU/FLU frames, quaternions (w, x, y, z);
* :mod:`aerial_interfaces.px4_modes`: PX4's ``custom_mode`` table (main/sub modes, names);
* :mod:`aerial_interfaces.bus`: the Zenoh bus (session options, keys, sim clock, payload checks);
* :mod:`aerial_interfaces.arm_protocol`: the arm bus messages (command, state, info, limits);
* :mod:`aerial_interfaces.lockstep`: the lockstep turn protocol (clock samples and acks);
* :mod:`aerial_interfaces.signing_key`: the MAVLink 2 signing-key loader;
* :mod:`aerial_interfaces.description`: the dual-arm URDF and its one parser.

Every exception it defines derives from :class:`aerial_interfaces.errors.InterfaceError`. It imports
none of ``companion``, ``vehicle_sim`` and ``arms``.
"""

from aerial_interfaces.errors import InterfaceError

__all__ = ["InterfaceError"]
