"""Issue 7: packaging, security, faults survived and bad input, against the real processes.

Their free ports (:mod:`tests.support.ports`) and :class:`~tests.support.processes.Proc` (a console
script run as its own process until it prints its ``ready`` line, killed in teardown, even on
failure) are in :mod:`tests.support`; unique Zenoh namespaces are here.
"""

from __future__ import annotations

import uuid


def unique_namespace(prefix: str = "rel") -> str:
    return f"{prefix}{uuid.uuid4().hex[:10]}"
