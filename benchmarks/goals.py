"""The throughput goals of issue 11 ("The whole stack at 10x real time on two cores"), judged in
every benchmark's JSON the same way: ``"goals": {name: {"goal": "<= 0.25", "measured": x,
"met": bool}}`` and ``"goals_met"`` (all of them). A benchmark prints its goals whether or not
they are met; what is measured never depends on them.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from typing import Any

__all__ = ["judge"]

_OPS = {"<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt, "==": operator.eq}


def judge(measured: Mapping[str, Any], goals: Mapping[str, tuple[str, float]]) -> dict[str, Any]:
    """``{"goals": ..., "goals_met": ...}`` for the measured values named in ``goals``
    (``name: (op, bound)``, op one of <=, <, >=, >, ==). A value that is missing or not a finite
    number does not meet its goal."""
    out: dict[str, Any] = {}
    for name, (op, bound) in goals.items():
        value = measured.get(name)
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
              and _OPS[op](value, bound))
        out[name] = {"goal": f"{op} {bound:g}", "measured": value, "met": bool(ok)}
    return {"goals": out, "goals_met": all(g["met"] for g in out.values())}
