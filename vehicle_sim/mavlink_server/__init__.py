"""The MAVLink 2 endpoint of the simulator, served as PX4 SITL serves it.

One concept per module, as PX4's ``src/modules/mavlink/`` splits it:

==========================  ========================================================================
module                      what it holds
==========================  ========================================================================
:mod:`.links`               the UDP links (sockets, peers, encoder, stream schedule), PX4 SITL's ports
:mod:`.receiver`            **the MAVLink receive path**: datagram -> frames -> gate (signing) ->
                            CRC and decode -> dispatch to a handler (``mavlink_receiver.cpp``)
:mod:`.commands`            COMMAND_LONG / COMMAND_INT / SET_MODE -> commander, COMMAND_ACK
:mod:`.parameters`          the PARAM_* protocol (``mavlink_parameters.cpp``)
:mod:`.offboard`            SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET -> commander
:mod:`.vision`              VISION_POSITION_ESTIMATE / ODOMETRY -> the estimator (EKF2 ext. vision)
:mod:`.streams`             the transmit path: telemetry streams when due
:mod:`.reporting`           drop/refusal counters and STATUSTEXTs (rate-limited)
:mod:`.endpoint`            :class:`MavlinkServer`, which wires them together
==========================  ========================================================================

The frame level (candidate frames, CRC, the gate) is :mod:`vehicle_sim.mavlink_frames`, signing
:mod:`vehicle_sim.mavlink_signing`, the messages sent :mod:`vehicle_sim.mavlink_telemetry`.

Every malformed, foreign or non-finite input is dropped and counted in
:attr:`MavlinkServer.stats`, or refused with a COMMAND_ACK / STATUSTEXT in PX4's words; no
handler exception escapes.
"""

from __future__ import annotations

from vehicle_sim.mavlink_server.commands import FORCE_MAGIC, INT32_MAX, MAX_STREAM_RATE_HZ
from vehicle_sim.mavlink_server.endpoint import MavlinkServer
from vehicle_sim.mavlink_server.links import COMPONENT_ID, SYSTEM_ID, LinkConfig, default_links
from vehicle_sim.mavlink_server.parameters import encode_param_set_value, param_value_to_python

__all__ = [
    "COMPONENT_ID",
    "FORCE_MAGIC",
    "INT32_MAX",
    "MAX_STREAM_RATE_HZ",
    "SYSTEM_ID",
    "LinkConfig",
    "MavlinkServer",
    "default_links",
    "encode_param_set_value",
    "param_value_to_python",
]
