"""The MAVLink parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET).

As PX4's ``src/modules/mavlink/mavlink_parameters.cpp``:

* INT32 parameters travel bytewise in the float field with MAV_PARAM_TYPE_INT32 (a PARAM_SET
  that declares REAL32 for an INT32 parameter is read as a float value, where PX4 would copy the
  bits); PARAM_REQUEST_LIST sends the parameters only, not PX4's leading ``_HASH_CHECK``, a few
  per update (:meth:`ParameterProtocol.send_queued`);
* PARAM_SET is answered with the (new or unchanged) value on every link; an unknown name gets
  "[pm] unknown param: NAME", a rejected value the :class:`vehicle_sim.params.ParamError` text;
* PARAM_REQUEST_READ of an unknown index says "[pm] unknown param ID: N"; of an unknown name,
  nothing (PX4 stays silent).
"""

from __future__ import annotations

from collections.abc import Sequence

from pymavlink.dialects.v20 import common as mavlink

from vehicle_sim import mavlink_telemetry as tm
from vehicle_sim.mavlink_server.links import COMPONENT_ID, SYSTEM_ID, Link
from vehicle_sim.mavlink_server.reporting import SEV_CRITICAL, SEV_INFO, Reporter
from vehicle_sim.params import ParamError

__all__ = ["ParameterProtocol", "encode_param_set_value", "param_value_to_python"]

M = mavlink

_INTEGER_TYPES = (
    M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT16,
    M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT32,
)
#: PARAM_VALUEs of a PARAM_REQUEST_LIST sent per link and update.
_LIST_BUDGET_PER_UPDATE = 10


def _for_us(msg) -> bool:
    return msg.target_system == SYSTEM_ID and msg.target_component in (0, COMPONENT_ID)


class ParameterProtocol:
    """Serves the vehicle's :class:`vehicle_sim.params.ParamStore` over MAVLink.

    Args:
        vehicle: the simulated vehicle (its ``params``).
        links: every link (a PARAM_SET is answered on all of them).
        reporter: counters and STATUSTEXTs.
    """

    def __init__(self, vehicle, links: Sequence[Link], reporter: Reporter) -> None:
        self.vehicle = vehicle
        self._links = links
        self._reporter = reporter
        self._counters = reporter.counters

    def param_value(self, name: str) -> mavlink.MAVLink_message:
        """The PARAM_VALUE of parameter name, encoded as PX4 encodes it."""
        params = self.vehicle.params
        value = params.get(name)
        if params.is_int(name):
            ptype, fval = M.MAV_PARAM_TYPE_INT32, tm.int32_as_float(int(value))
        else:
            ptype, fval = M.MAV_PARAM_TYPE_REAL32, float(value)
        return M.MAVLink_param_value_message(
            name.encode("ascii"), fval, ptype, len(params), params.index(name)
        )

    def send_queued(self, link: Link, budget: int = _LIST_BUDGET_PER_UPDATE) -> None:
        """Send up to budget PARAM_VALUEs of a pending PARAM_REQUEST_LIST on link."""
        names = None
        while link.param_queue and budget > 0:
            if names is None:
                names = self.vehicle.params.names()
            index = link.param_queue.popleft()
            if index < len(names):
                link.send(self.param_value(names[index]))
            budget -= 1

    def on_param_request_list(self, link: Link, msg, addr) -> None:
        if not _for_us(msg):
            self._counters["rx.other_target"] += 1
            return
        link.param_queue.clear()
        link.param_queue.extend(range(len(self.vehicle.params)))

    def on_param_request_read(self, link: Link, msg, addr) -> None:
        if not _for_us(msg):
            self._counters["rx.other_target"] += 1
            return
        params = self.vehicle.params
        if msg.param_index >= 0:
            names = params.names()
            if msg.param_index >= len(names):
                self._reporter.send_statustext(SEV_INFO,
                                               f"[pm] unknown param ID: {msg.param_index}")
                self._counters["rx.param_unknown"] += 1
                return
            link.send(self.param_value(names[msg.param_index]), to=addr)
            return
        name = str(msg.param_id)
        if name not in params:
            self._counters["rx.param_unknown"] += 1  # PX4 stays silent for an unknown name
            return
        link.send(self.param_value(name), to=addr)

    def on_param_set(self, link: Link, msg, addr) -> None:
        if not _for_us(msg):
            self._counters["rx.other_target"] += 1
            return
        params = self.vehicle.params
        name = str(msg.param_id)
        if name not in params:
            self._reporter.send_statustext(SEV_INFO, f"[pm] unknown param: {name}")
            self._counters["rx.param_unknown"] += 1
            return
        if msg.param_type in _INTEGER_TYPES:
            value: float = float(tm.float_as_int32(msg.param_value))  # bytewise, as PX4
        else:
            value = float(msg.param_value)
        try:
            params.set(name, value)
        except ParamError as exc:
            self._counters["rx.param_rejected"] += 1
            self._reporter.send_statustext(SEV_CRITICAL, f"[pm] {exc}")
        # PX4 answers every PARAM_SET with the (new or unchanged) value, on every link.
        reply = self.param_value(name)
        for each in self._links:
            each.send(reply)


def param_value_to_python(msg) -> float | int:
    """Decode a PARAM_VALUE as PX4 encodes it (INT32 bytewise); for clients and tests."""
    if msg.param_type == M.MAV_PARAM_TYPE_INT32:
        return tm.float_as_int32(msg.param_value)
    return float(msg.param_value)


def encode_param_set_value(value: float | int, is_int: bool) -> tuple[float, int]:
    """(param_value, param_type) for a PARAM_SET as PX4 expects it (INT32 bytewise)."""
    if is_int:
        return tm.int32_as_float(int(value)), M.MAV_PARAM_TYPE_INT32
    return float(value), M.MAV_PARAM_TYPE_REAL32
