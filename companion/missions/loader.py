"""Load and validate a mission file, with errors that name the file, the line and the field.

    mission = load_mission("missions/takeoff_arms_land.yaml")   # raises MissionError
    mission, issues = check_mission_text(text, "x.yaml")        # issues: a list, empty when valid

Every :class:`MissionIssue` reads like ``missions/x.yaml:12: tasks[3].thresholds.lower_activation:
must be above lower_safety (-1.4), got -1.6``. Validation runs in three steps, one module each:

1. :mod:`companion.missions.yaml_lines`: the YAML, with the line of every key, duplicate keys refused;
2. the structure (pydantic, :mod:`companion.missions.schema`: types, ranges, unknown keys), its errors
   translated to issues with the allowed keys and values by :mod:`companion.missions.translate`;
3. :mod:`companion.missions.semantics`: what needs the whole mission and the robot model
   (:mod:`companion.missions.platforms`): threshold order, joint names and ranges from the URDF,
   references to trajectories and their frames, phase order, success criteria, connection strings.

The reference trajectories are built by :mod:`companion.missions.references` and the summary by
:mod:`companion.missions.summary`; their names are importable from here too, as before the split.
"""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import ValidationError

from aerial_interfaces.description import UrdfError
from companion.missions import schema as S
from companion.missions.issues import MissionError, MissionIssue
from companion.missions.platforms import JointInfo, PlatformModel, platform_model
from companion.missions.references import build_reference, build_trajectory
from companion.missions.semantics import check_semantics
from companion.missions.summary import summarize
from companion.missions.translate import structure_issues
from companion.missions.yaml_lines import DuplicateKeyError, compose_with_lines, line_of

__all__ = [
    "MissionError",
    "MissionIssue",
    "JointInfo",
    "PlatformModel",
    "platform_model",
    "load_mission",
    "load_mission_text",
    "check_mission_text",
    "build_trajectory",
    "build_reference",
    "summarize",
]


def check_mission_text(
    text: str, file: str = "<mission>", *, urdf_path: str | Path | None = None
) -> tuple[S.Mission | None, list[MissionIssue]]:
    """Validate mission text. Returns the mission (None if invalid) and every issue found."""
    try:
        data, lines = compose_with_lines(text)
    except DuplicateKeyError as d:
        return None, [MissionIssue(file, d.line, d.key, f"duplicate key (first at line {d.first})")]
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line = mark.line + 1 if mark is not None else 1
        return None, [MissionIssue(file, line, "", f"YAML syntax error: {e.problem or e}")]
    except yaml.YAMLError as e:
        return None, [MissionIssue(file, 1, "", f"YAML error: {e}")]
    if data is None:
        return None, [MissionIssue(file, 1, "", "the file is empty: a mission needs name, platform, tasks and phases")]
    if not isinstance(data, dict):
        return None, [MissionIssue(file, 1, "", f"a mission is a YAML mapping (name:, platform:, tasks:, phases: ...), got {type(data).__name__}")]
    # Top-level keys starting with "x-" are extensions for YAML anchors (as in docker compose).
    data = {k: v for k, v in data.items() if not (isinstance(k, str) and k.startswith("x-"))}
    try:
        mission = S.Mission.model_validate(data)
    except ValidationError as e:
        return None, structure_issues(e, data, lines, file)
    model: PlatformModel | None = None
    issues: list[MissionIssue] = []
    try:
        model = platform_model(mission.platform, urdf_path)
    except (OSError, UrdfError, ImportError) as e:
        issues.append(MissionIssue(file, line_of(lines, ("platform",)), "platform",
                                   f"cannot read the {mission.platform} robot model: {e}"))
    issues += check_semantics(file, lines, mission, model)
    issues.sort(key=lambda i: i.line)
    return (None if issues else mission), issues


def load_mission_text(text: str, file: str = "<mission>", *, urdf_path: str | Path | None = None) -> S.Mission:
    """Validate mission text; raise :class:`MissionError` listing every issue."""
    mission, issues = check_mission_text(text, file, urdf_path=urdf_path)
    if issues or mission is None:
        raise MissionError(issues)
    return mission


def load_mission(path: str | Path, *, urdf_path: str | Path | None = None) -> S.Mission:
    """Load and validate a mission file; raise :class:`MissionError` (file, line, field, message)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise MissionError([MissionIssue(str(path), 0, "", f"cannot read the file: {e}")]) from None
    return load_mission_text(text, str(path), urdf_path=urdf_path)
