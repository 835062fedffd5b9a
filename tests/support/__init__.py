"""What the tests share: free loopback ports (:mod:`.ports`), the real processes they start and
stop (:mod:`.processes`) and a PX4-like MAVLink fake (:mod:`.mini_px4`).

Test code only: nothing in the installed packages (``companion``, ``vehicle_sim``, ``arms``,
``aerial_interfaces``) imports from here.
"""
