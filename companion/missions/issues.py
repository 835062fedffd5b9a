"""What validating a mission reports: a :class:`MissionIssue` per problem, and the
:class:`MissionError` that :func:`companion.missions.load_mission` raises with all of them.

Every issue reads like ``missions/x.yaml:12: tasks[3].thresholds.lower_activation: must be above
lower_safety (-1.4), got -1.6``: file, 1-based line, field path, what is wrong and what is allowed.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.errors import CompanionError

__all__ = ["MissionError", "MissionIssue"]


@dataclass(frozen=True)
class MissionIssue:
    """One problem in a mission file: where it is and what is allowed."""

    file: str
    line: int
    path: str
    message: str

    def __str__(self) -> str:
        where = f"{self.path}: " if self.path else ""
        return f"{self.file}:{self.line}: {where}{self.message}"


class MissionError(CompanionError, ValueError):
    """A mission does not validate; ``issues`` lists every problem found."""

    def __init__(self, issues: list[MissionIssue]) -> None:
        self.issues = issues
        super().__init__("\n".join(str(i) for i in issues))
