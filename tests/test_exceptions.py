"""One base exception per package, like mink's ``MinkError``: every exception class a package
defines derives from its base, so ``except CompanionError`` (``ArmsError``, ``InterfaceError``)
catches whatever that package raises of its own. The IK library ``companion.tpik`` imports
nothing from the rest of the companion and has its own base, ``TpikError``.

The check imports every module of the package and looks at the classes defined there (not the
ones imported from elsewhere), private ones included.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import aerial_interfaces
import arms
import companion
from aerial_interfaces.errors import InterfaceError
from arms.errors import ArmsError
from companion.errors import CompanionError

BASES: dict[str, type[Exception]] = {
    "companion": CompanionError,
    "arms": ArmsError,
    "aerial_interfaces": InterfaceError,
}
SKIP = {"companion": ("companion.tpik",)}  # has its own base, TpikError


def _modules(package: str) -> list[str]:
    root = importlib.import_module(package)
    names = [package]
    names += [m.name for m in pkgutil.walk_packages(root.__path__, package + ".")]
    return [n for n in names if not any(n == s or n.startswith(s + ".") for s in SKIP.get(package, ()))]


def _exceptions_defined_in(module_name: str) -> list[type[BaseException]]:
    module = importlib.import_module(module_name)
    return [
        obj
        for obj in vars(module).values()
        if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == module_name
    ]


@pytest.mark.parametrize("package", sorted(BASES))
def test_every_exception_of_a_package_derives_from_its_base(package: str) -> None:
    base = BASES[package]
    offenders = [
        f"{module}.{exc.__qualname__} ({', '.join(b.__name__ for b in exc.__bases__)})"
        for module in _modules(package)
        for exc in _exceptions_defined_in(module)
        if not issubclass(exc, base)
    ]
    assert offenders == [], f"not derived from {base.__name__}: {offenders}"


def test_the_walk_sees_the_exceptions_it_checks() -> None:
    """The walk finds the known exceptions (a walk that finds nothing would pass vacuously)."""
    found = {exc.__name__ for package in BASES for m in _modules(package) for exc in _exceptions_defined_in(m)}
    assert {"MissionError", "LinkError", "CommandDenied", "LogReadError", "TrajectoryError"} <= found
    assert {"BusConfigError", "PayloadError", "UrdfError", "UnknownModeError", "SigningKeyError"} <= found
    assert {"CompanionError", "ArmsError", "InterfaceError"} <= found


def test_the_bases_are_exported_and_the_builtin_second_bases_are_kept() -> None:
    assert companion.CompanionError is CompanionError
    assert arms.ArmsError is ArmsError
    assert aerial_interfaces.InterfaceError is InterfaceError
    # callers that catch the built-in still do
    from aerial_interfaces.bus import BusConfigError
    from companion.link import LinkError
    from companion.missions import MissionError

    assert issubclass(MissionError, ValueError) and issubclass(BusConfigError, ValueError)
    assert issubclass(LinkError, RuntimeError)


def test_tpik_has_its_own_base() -> None:
    tpik_errors = importlib.import_module("companion.tpik.errors")
    tpik_base = tpik_errors.TpikError
    assert issubclass(tpik_base, Exception)
    assert issubclass(tpik_errors.TaskError, tpik_base)
