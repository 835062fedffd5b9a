"""The ``/events`` codes (companion/events.py) are the API of the flight log's events: every code
is documented in docs/log-format.md, the schema holds exactly them, every kind of event the
companion's sources emit has one, and every event of a short run carries one."""

from __future__ import annotations

import re
from pathlib import Path
from typing import get_args

import jsonschema
import pytest

from companion.control.supervisor import Failsafe
from companion.events import (
    ESTIMATION_EVENT_CODES,
    LINK_EVENT_CODES,
    EventCode,
    estimation_code,
    failsafe_code,
    link_code,
    phase_code,
)
from companion.flightlog import FlightLogWriter, LogWriteError, read_log
from companion.flightlog.schemas import schema_for
from companion.missions import schema as S

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "log-format.md"


def _documented_codes() -> list[str]:
    """The first column of the table under "#### Event codes" in docs/log-format.md."""
    text = DOC.read_text()
    section = text.split("#### Event codes", 1)[1].split("\n#", 1)[0]
    return re.findall(r"^\| `([a-z_]+\.[a-z_]+)` \|", section, flags=re.MULTILINE)


def test_every_code_is_documented_once_and_nothing_else() -> None:
    documented = _documented_codes()
    assert len(documented) == len(set(documented)), [c for c in documented if documented.count(c) > 1]
    assert set(documented) == {c.value for c in EventCode}, (
        f"undocumented: {sorted({c.value for c in EventCode} - set(documented))}; "
        f"documented but not in EventCode: {sorted(set(documented) - {c.value for c in EventCode})}")


def test_codes_are_dotted_snake_case_and_unique() -> None:
    values = [c.value for c in EventCode]
    assert len(values) == len(set(values))
    assert all(re.fullmatch(r"[a-z]+(_[a-z]+)*\.[a-z]+(_[a-z]+)*", v) for v in values), values


def test_the_events_schema_requires_a_code_of_the_enum() -> None:
    schema = schema_for("/events").schema
    assert "code" in schema["required"]
    assert schema["properties"]["code"]["enum"] == [c.value for c in EventCode]
    ok = {"timestamp": {"sec": 1, "nsec": 0}, "level": 2, "message": "phase done", "name": "companion.phase",
          "file": "", "line": 0, "code": "phase.done"}
    jsonschema.validate(ok, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**ok, "code": "phase.nope"}, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({k: v for k, v in ok.items() if k != "code"}, schema)


def _source_kinds(pattern: str, root: Path) -> set[str]:
    kinds: set[str] = set()
    for path in ([root] if root.is_file() else root.rglob("*.py")):
        kinds |= set(re.findall(pattern, path.read_text()))
    return kinds


def test_every_link_and_estimator_event_kind_has_a_code() -> None:
    """The kinds emitted in the sources (``emit_event("kind", ...)``, the estimator's
    ``_emit("kind", ...)``) all map to a code, and every mapped kind is still emitted."""
    link = _source_kinds(r'emit_event\(\s*"(\w+)"', REPO / "companion")
    est = _source_kinds(r'_emit\(\s*"(\w+)"', REPO / "companion" / "estimation.py")
    assert link and est
    assert link == set(LINK_EVENT_CODES), (sorted(link - set(LINK_EVENT_CODES)), sorted(set(LINK_EVENT_CODES) - link))
    assert est == set(ESTIMATION_EVENT_CODES), (sorted(est), sorted(ESTIMATION_EVENT_CODES))
    assert {link_code(k) for k in link} | {estimation_code(k) for k in est} == {
        c for c in EventCode if c.value.startswith(("link.", "estimation."))}
    with pytest.raises(ValueError, match="no event code for the link event 'nope'"):
        link_code("nope")


def test_every_phase_and_failsafe_has_a_code() -> None:
    """The mission's phase types, the control loop's own phases (``_set_phase("...")`` in
    companion/control/aerial.py) and every Failsafe (plus PX4's offboard-loss hold) have a code."""
    mission_phases = {get_args(cls.model_fields["type"].annotation)[0]
                      for cls in (S.TakeoffPhase, S.MoveToStartPhase, S.ExecutePhase, S.HoldPhase, S.LandPhase)}
    loop_phases = set(re.findall(r'_set_phase\(\s*"(\w+)"', (REPO / "companion/control/aerial.py").read_text()))
    phases = mission_phases | loop_phases | {"execute", "hold"}  # _run_ik's names
    assert {phase_code(p) for p in phases} == {c for c in EventCode if c.value.startswith("phase.")}
    kinds = {f.value for f in Failsafe} | {"offboard_lost"}
    assert {failsafe_code(k) for k in kinds} == {c for c in EventCode if c.value.startswith("failsafe.")}
    with pytest.raises(ValueError, match="no event code for phase 'nope'"):
        phase_code("nope")


def test_the_writer_refuses_an_unknown_code_or_phase(tmp_path: Path) -> None:
    w = FlightLogWriter(tmp_path / "x.mcap", background_flush=False)
    with pytest.raises(LogWriteError, match="unknown event code 'phase.nope'"):
        w.event(0.0, "x", code="phase.nope")
    with pytest.raises(LogWriteError, match="no event code for phase 'nope'"):
        w.phase_change(0.0, "nope")
    with pytest.raises(LogWriteError, match="no event code for failsafe 'nope'"):
        w.failsafe(0.0, "nope")
    w.close()
    assert len(read_log(tmp_path / "x.mcap").topic("/events")) == 0


def test_every_event_of_a_short_run_has_a_code(tmp_path: Path) -> None:
    """A short kinematic run (`companion run` of movo_case1, cut to 0.3 s of execute and hold):
    every ``/events`` record has a code of the enum and matches the schema, and the phases read
    from the codes are the mission's. (tests/e2e/test_companion_e2e.py checks the same on a full
    simulated flight, ``assert_event_codes``.)"""
    from companion.control.runner import run_movo_mission
    from companion.missions.loader import load_mission_text

    text = (REPO / "missions" / "movo_case1.yaml").read_text()
    mission = load_mission_text(text, "movo_case1.yaml")
    short = mission.model_copy(update={"phases": [p.model_copy(update={"duration_s": 0.3}) for p in mission.phases]})
    path = tmp_path / "run.mcap"
    run_movo_mission(short, text, "movo_case1.yaml", path)
    log = read_log(path)
    ev = log.topic("/events").messages
    assert ev
    validator = jsonschema.Draft202012Validator(schema_for("/events").schema)
    for m in ev:
        assert m["code"] in set(EventCode), m
        validator.validate(m)
    assert [m["code"].removeprefix("phase.") for m in ev if m["code"].startswith("phase.")] == [
        p.type for p in short.phases]
