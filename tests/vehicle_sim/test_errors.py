"""One base exception for the simulator: every exception class vehicle_sim defines derives from
``VehicleSimError`` (and keeps its builtin base, so ``except ValueError`` still works).

The check imports every module of vehicle_sim and looks at the classes defined there (not the
ones imported from elsewhere), private ones included.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import vehicle_sim
from vehicle_sim.commander import SetpointError
from vehicle_sim.errors import VehicleSimError
from vehicle_sim.mocap import MocapConfigError
from vehicle_sim.params import ParamError, ParamStore

#: Not yet derived (none left): the list can only shrink.
PENDING: set[str] = set()


def _modules() -> list[str]:
    return ["vehicle_sim"] + [
        m.name for m in pkgutil.walk_packages(vehicle_sim.__path__, "vehicle_sim.")
    ]


def _exceptions() -> dict[str, type[BaseException]]:
    out = {}
    for name in _modules():
        module = importlib.import_module(name)
        for obj in vars(module).values():
            if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == name:
                out[f"{name}.{obj.__qualname__}"] = obj
    return out


def test_every_exception_derives_from_vehicle_sim_error() -> None:
    found = _exceptions()
    assert {"vehicle_sim.errors.VehicleSimError", "vehicle_sim.params.ParamError",
            "vehicle_sim.mocap.MocapConfigError",
            "vehicle_sim.commander.interface.SetpointError"} <= set(found)
    offenders = sorted(name for name, exc in found.items() if not issubclass(exc, VehicleSimError))
    assert offenders == sorted(PENDING & set(found)), f"not derived from VehicleSimError: {offenders}"
    assert PENDING <= set(found), "a pending class is gone: remove it from PENDING"


@pytest.mark.parametrize(("exc", "builtin"), [
    (ParamError, ValueError), (MocapConfigError, ValueError), (SetpointError, ValueError),
])
def test_the_builtin_base_is_kept(exc: type[Exception], builtin: type[Exception]) -> None:
    assert issubclass(exc, VehicleSimError) and issubclass(exc, builtin)


def test_a_rejected_parameter_is_caught_as_vehicle_sim_error() -> None:
    params = ParamStore()
    with pytest.raises(VehicleSimError, match="MPC_XY_P"):
        params.set("MPC_XY_P", float("nan"))
