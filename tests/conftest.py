"""Suite-wide collection rules.

`make test` runs the suite on two pytest-xdist workers (``-n 2 --dist loadgroup``). Tests that
share a module- or session-scoped fixture (a flight of a paper mission judged by several tests, a
simulator started once for a module) are kept on one worker, so the fixture is built once; every
other test goes to whichever worker is free. In lockstep the stack's flights do not depend on how
the machine schedules them, so two at once only make each slower.

The modules with a ``slow`` or ``e2e`` test run first (each module kept whole, in its own order, so
a module-scoped fixture is built once): the workers share the long flights from the start, and
the many short tests fill the end instead of one worker finishing a 60 s flight alone.
"""

from __future__ import annotations

import pytest


def _module(item: pytest.Item) -> str:
    return item.nodeid.split("::", 1)[0]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    slow_modules = {_module(i) for i in items if i.get_closest_marker("slow") or i.get_closest_marker("e2e")}
    items.sort(key=lambda i: _module(i) not in slow_modules)  # stable: each module stays in order
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        shared = any(d.scope in ("module", "package", "session")
                     for defs in info.name2fixturedefs.values() for d in defs)
        if shared:
            item.add_marker(pytest.mark.xdist_group(_module(item)))
