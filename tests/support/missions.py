"""Missions the tests fly that are variants of the repository's."""

from __future__ import annotations

from pathlib import Path

from tests.support.processes import REPO

#: missions/takeoff_arms_land.yaml with a shorter execute (4 s, not 10 s) and hold (1 s, not 3 s):
#: the same flight through every phase, 8 s of sim time less (30 s instead of 38 s).
SHORTER_PHASES = (("{type: execute, duration_s: 10}", "{type: execute, duration_s: 4}"),
                  ("{type: hold, duration_s: 3}", "{type: hold, duration_s: 1}"))


def short_takeoff_arms_land(directory: Path) -> Path:
    """Write the shorter takeoff_arms_land (SHORTER_PHASES) into ``directory``; its path."""
    text = (REPO / "missions" / "takeoff_arms_land.yaml").read_text()
    for long, short in SHORTER_PHASES:
        assert text.count(long) == 1, long
        text = text.replace(long, short)
    mission = directory / "takeoff_arms_land_short.yaml"
    mission.write_text(text)
    return mission
