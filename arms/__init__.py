"""The dual-arm servo emulator: what stands in for the two arms' servos on the Zenoh bus.

The arm bus protocol, the Zenoh plumbing, the lockstep turn protocol and the arm URDF it serves
live in :mod:`aerial_interfaces`, which the companion and the simulator read as well; this package
is only the emulator, and nothing outside it imports it.
"""

from arms.errors import ArmsError

__all__ = ["ArmsError"]
