"""The layering rules of the tree, checked on every import statement (those inside functions too).

* ``aerial_interfaces`` (what the processes agree on) imports none of the three process packages;
* ``companion`` imports nothing from ``vehicle_sim`` or ``arms`` (a real aircraft carries neither);
* ``vehicle_sim`` imports nothing from ``companion`` or ``arms``;
* ``arms`` imports nothing from ``companion`` or ``vehicle_sim``;
* ``companion.tpik`` (the IK library) imports nothing from the rest of ``companion``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FORBIDDEN: dict[str, tuple[str, ...]] = {
    "aerial_interfaces": ("companion", "vehicle_sim", "arms"),
    "companion": ("vehicle_sim", "arms"),
    "vehicle_sim": ("companion", "arms"),
    "arms": ("companion", "vehicle_sim"),
}


def _imports(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in ``path``, a module of ``package``; relative
    imports are resolved against it."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((node.lineno, module))
            # `from companion import tpik` names a submodule: judge it as one
            out += [(node.lineno, f"{module}.{alias.name}") for alias in node.names]
    return out


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _package_of(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])


def _violations(paths: list[Path], package_of, forbidden: tuple[str, ...]) -> list[str]:
    bad = []
    for path in paths:
        for line, module in _imports(path, package_of(path)):
            if module.split(".")[0] in forbidden:
                bad.append(f"{path.name}:{line} imports {module}" if not path.is_relative_to(ROOT)
                           else f"{path.relative_to(ROOT)}:{line} imports {module}")
    return bad


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_process_packages_import_only_the_shared_one(package: str) -> None:
    assert _modules(package), f"no modules found under {package}/"
    assert _violations(_modules(package), _package_of, FORBIDDEN[package]) == []


def test_tpik_imports_nothing_from_the_rest_of_companion() -> None:
    bad = []
    for path in _modules("companion/tpik"):
        for line, module in _imports(path, _package_of(path)):
            if module.split(".")[0] == "companion" and not module.startswith("companion.tpik"):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert bad == []


def test_the_scan_sees_imports_inside_functions_and_relative_ones(tmp_path: Path) -> None:
    """The checker reports a lazy import and a relative one; a scan that missed them could not fail."""
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from arms.servo import Servo\n    import vehicle_sim.physics\n"
                     "from .. import arms\n")
    found = _violations([probe], lambda _p: "companion.control", FORBIDDEN["companion"])
    assert found == ["probe.py:2 imports arms.servo", "probe.py:3 imports vehicle_sim.physics"] or \
        set(found) >= {"probe.py:2 imports arms.servo", "probe.py:3 imports vehicle_sim.physics"}
