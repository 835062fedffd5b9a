"""benchmarks/goals.py: the issue-11 goals every benchmark's JSON reports."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

_spec = importlib.util.spec_from_file_location("bench_goals", Path(__file__).resolve().parents[1] / "benchmarks" / "goals.py")
assert _spec is not None and _spec.loader is not None
goals = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(goals)


def test_each_goal_is_judged_and_all_must_hold() -> None:
    r = goals.judge({"ratio": 0.30, "scaling": 1.05, "rtf": 60.0},
                    {"ratio": ("<=", 0.25), "scaling": ("<=", 1.5), "rtf": (">=", 60.0)})
    assert r["goals"]["ratio"] == {"goal": "<= 0.25", "measured": 0.30, "met": False}
    assert r["goals"]["scaling"]["met"] is True
    assert r["goals"]["rtf"]["met"] is True  # the bound itself meets >=
    assert r["goals_met"] is False
    assert goals.judge({"rtf": 61.0}, {"rtf": (">=", 60.0)})["goals_met"] is True


def test_missing_or_non_finite_values_never_meet_a_goal() -> None:
    r = goals.judge({"nan": math.nan, "inf": math.inf, "flag": True},
                    {"nan": ("<", 1.0), "inf": (">=", 0.0), "flag": ("==", 1), "absent": ("==", 0)})
    assert [g["met"] for g in r["goals"].values()] == [False, False, False, False]
    assert r["goals"]["absent"]["measured"] is None
