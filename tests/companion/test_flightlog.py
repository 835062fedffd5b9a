"""Flight logs: written with the writer, read back, info numbers exact; crash safety (chunks of at
most 0.5 s); truncated and corrupted files recover what decodes with a clear message; every
message validates against its schema; the Foxglove schemas are Foxglove's."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.events import EventCode
from companion.flightlog import FlightLogWriter, LogReadError, LogWriteError, read_log
from companion.flightlog.info import log_info
from companion.flightlog.schemas import FOXGLOVE_LOG_LEVELS, TOPICS
from tests.companion.test_flightlog_fixture import DT, STEPS, TRUTH_OFFSET, UPPER_SAFETY, make_log


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("log") / "synth.mcap"
    return path, make_log(path)


def _rising(active: np.ndarray) -> int:
    n, prev = 0, False
    for a in active:
        if a and not prev:
            n += 1
        prev = bool(a)
    return n


def test_info_numbers_are_exact(synth: tuple[Path, dict]) -> None:
    path, truth = synth
    log = read_log(path)
    assert log.recovery.clean and log.complete
    info = log_info(log)
    counts = {t.topic: t.count for t in info.topics}
    n_toggles = int(np.sum(truth["active"][1:] != truth["active"][:-1]))
    assert counts == {
        "/mission": 1, "/tasks": STEPS, "/state/estimate": STEPS, "/state/joints": STEPS,
        "/setpoint/vehicle": STEPS // 2, "/mavlink/heartbeat": STEPS // 100, "/tf": 2 * STEPS // 10,
        "/events": 3 + n_toggles + 1, "/summary": 1, "/truth": STEPS // 2,
    }
    rates = {t.topic: t for t in info.topics}
    np.testing.assert_allclose(rates["/tasks"].rate_hz, 100.0, rtol=1e-9)
    np.testing.assert_allclose(rates["/setpoint/vehicle"].rate_hz, 50.0, rtol=1e-9)
    np.testing.assert_allclose(rates["/mavlink/heartbeat"].rate_hz, 1.0, rtol=1e-9)
    np.testing.assert_allclose(rates["/tasks"].max_gap_s, DT, rtol=1e-6)
    assert rates["/tasks"].gaps == 0
    np.testing.assert_allclose(info.duration_s, (STEPS - 1) * DT, rtol=1e-9)
    assert info.mission == "takeoff_arms_land" and info.platform == "aerial_dual_arm"
    assert [(p["phase"], round(p["start_s"], 9)) for p in info.phases] == [("takeoff", 0.0), ("execute", 2.0), ("land", 8.0)]
    tasks = {t.name: t for t in info.tasks}
    jl = tasks["left_elbow_pitch_limit"]
    assert jl.activations == _rising(truth["active"]) == 3
    np.testing.assert_allclose(jl.time_active_s, truth["active"].sum() * DT, rtol=1e-6)
    k = int(np.argmax(truth["q"]))
    np.testing.assert_allclose(jl.min_safety_margin, UPPER_SAFETY - truth["q"][k], rtol=1e-12)
    np.testing.assert_allclose(jl.min_safety_margin_t_s, truth["t"][k], atol=1e-9)
    assert info.smallest_safety_margin["task"] == "left_elbow_pitch_limit"
    ee = tasks["left_ee_path"]
    norms = np.linalg.norm(truth["err"], axis=1)
    np.testing.assert_allclose(ee.max_error_norm, norms.max(), rtol=1e-12)
    np.testing.assert_allclose(ee.max_error_t_s, truth["t"][int(np.argmax(norms))], atol=1e-9)
    np.testing.assert_allclose(ee.final_error_norm, norms[-1], rtol=1e-12)
    assert ee.activations is None and ee.priority == 6
    np.testing.assert_allclose(ee.max_position_error_m, norms.max(), rtol=1e-12)  # ee_position: all 3 are position
    assert [f["t_s"] for f in info.failsafes] == [5.0]
    assert info.failsafes[0]["code"] == EventCode.FAILSAFE_MOCAP_LOST
    assert info.complete and info.result["success"] is True and info.result["steps"] == STEPS
    # ground truth: the elbow of /truth (every other step) is TRUTH_OFFSET above the measured one
    q_truth = truth["q"][::2] + TRUTH_OFFSET
    np.testing.assert_allclose(jl.min_safety_margin_truth, UPPER_SAFETY - q_truth.max(), rtol=1e-12)
    # success criteria of the demo mission: left_ee_path within 0.05 after 0.5 s of execution
    track, safety = info.criteria
    sel = (truth["t"] >= 2.5 - 1e-9) & (truth["t"] <= 8.0 + 1e-9)  # execute: 2 .. 8 s
    np.testing.assert_allclose(track["value"], norms[sel].max(), rtol=1e-12)
    assert track["passed"] and track["bound"] == 0.05
    np.testing.assert_allclose(safety["value"], UPPER_SAFETY - q_truth.max(), rtol=1e-12)
    assert safety["task"] == "left_elbow_pitch_limit (truth)" and safety["passed"]


def test_sequences_per_channel_and_exact_round_trip(synth: tuple[Path, dict]) -> None:
    path, truth = synth
    log = read_log(path)
    for name, td in log.topics.items():
        assert td.sequence == list(range(1, len(td) + 1)), name
    tasks = log.topic("/tasks").messages
    assert [m["step"] for m in tasks] == list(range(STEPS))
    got = np.array([m["tasks"][1]["value"] for m in tasks])
    np.testing.assert_array_equal(got, truth["value"])  # JSON floats round-trip exactly
    np.testing.assert_array_equal(log.topic("/tasks").times_s, np.round(truth["t"] * 1e9) / 1e9)
    mission = log.mission
    assert mission["text"].startswith("# yaml-language-server")
    jl = next(e for e in mission["hierarchy"] if e["name"] == "left_elbow_pitch_limit")
    assert jl["thresholds"]["upper_safety"] == UPPER_SAFETY and jl["joint_range"] == [-2.356194, 2.356194]
    ee = next(e for e in mission["hierarchy"] if e["name"] == "left_ee_path")
    assert ee["frame"] == "left_arm_base" and ee["reference"] == "left_path"
    assert log.summary["message_counts"]["/tasks"] == STEPS


def test_every_message_validates_against_its_schema(synth: tuple[Path, dict]) -> None:
    path, _ = synth
    log = read_log(path)
    for name, td in log.topics.items():
        schema = TOPICS[name].schema
        jsonschema.Draft202012Validator.check_schema(schema)
        v = jsonschema.Draft202012Validator(schema)
        stride = max(1, len(td.messages) // 100)  # 100+ messages of every topic, first and last included
        for m in [*td.messages[::stride], td.messages[-1]]:
            v.validate(m)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"t": 0.0, "step": 0, "phase": "x", "tasks": [{"name": "a"}]}, TOPICS["/tasks"].schema)


def test_foxglove_schemas_match_the_foxglove_sdk(synth: tuple[Path, dict]) -> None:
    import foxglove.messages as fm

    assert TOPICS["/tf"].schema_name == "foxglove.FrameTransform"
    assert TOPICS["/events"].schema_name == "foxglove.Log"
    ft = TOPICS["/tf"].schema
    assert set(ft["properties"]) == {"timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"}
    assert set(ft["properties"]["timestamp"]["properties"]) == {"sec", "nsec"}
    assert set(ft["properties"]["translation"]["properties"]) == {"x", "y", "z"}
    assert set(ft["properties"]["rotation"]["properties"]) == {"x", "y", "z", "w"}
    lg = TOPICS["/events"].schema
    # Foxglove's fields, plus the companion's event code (docs/log-format.md)
    assert set(lg["properties"]) == {"timestamp", "level", "message", "name", "file", "line", "code"}
    assert {k.upper(): int(getattr(fm.LogLevel, k.capitalize())) for k in FOXGLOVE_LOG_LEVELS} == FOXGLOVE_LOG_LEVELS
    log = read_log(synth[0])
    # The logged JSON builds the SDK's own messages (unknown field names raise TypeError), and the
    # SDK's field list is exactly ours.
    m = log.topic("/tf").messages[3]
    obj = fm.FrameTransform(
        timestamp=fm.Timestamp(**m["timestamp"]), parent_frame_id=m["parent_frame_id"],
        child_frame_id=m["child_frame_id"], translation=fm.Vector3(**m["translation"]),
        rotation=fm.Quaternion(**m["rotation"]),
    )
    assert set(re.findall(r"(\w+)=", repr(obj).split("(", 1)[1])) >= set(ft["properties"])
    top = set(re.findall(r"(?:^|, )(\w+)=", repr(obj)[len("FrameTransform("):]))
    assert top == set(ft["properties"])
    e = {k: v for k, v in log.topic("/events").messages[0].items() if k != "code"}
    lobj = fm.Log(**{**e, "timestamp": fm.Timestamp(**e["timestamp"]), "level": fm.LogLevel.Info})
    assert set(re.findall(r"(?:^|, )(\w+)=", repr(lobj)[len("Log("):])) == set(lg["properties"]) - {"code"}
    assert e["level"] == int(fm.LogLevel.Info)
    for name in ("foxglove.FrameTransform", "foxglove.Log"):
        cls = getattr(fm, name.split(".")[1])
        assert cls.get_schema().name == name
        for field in TOPICS["/tf" if "Frame" in name else "/events"].schema["properties"]:
            assert field == "code" or field.encode() in cls.get_schema().data


def test_writer_rejects_non_finite_values(tmp_path: Path) -> None:
    w = FlightLogWriter(tmp_path / "x.mcap", background_flush=False)
    with pytest.raises(LogWriteError, match="field 'position_ned' must be finite"):
        w.state_estimate(0.0, [0, float("nan"), 0], [0, 0, 0], [1, 0, 0, 0], False)
    with pytest.raises(LogWriteError, match="field 'quaternion_wxyz' needs 4 numbers, got 3"):
        w.state_estimate(0.0, [0, 0, 0], [0, 0, 0], [1, 0, 0], False)
    with pytest.raises(LogWriteError, match="unknown topic '/nope'"):
        w.write("/nope", 0.0, {})
    with pytest.raises(LogWriteError, match="level must be one of"):
        w.event(0.0, "x", code=EventCode.VEHICLE_STATE, level="LOUD")
    with pytest.raises(LogWriteError, match="unknown event code 'no.such_code'"):
        w.event(0.0, "x", code="no.such_code")
    w.close()
    assert read_log(tmp_path / "x.mcap").complete


def _crash_copy(src: Path, dst: Path) -> Path:
    dst.write_bytes(src.read_bytes())
    return dst


def test_a_crash_loses_at_most_half_a_second_of_log_time(tmp_path: Path) -> None:
    clock = [0.0]
    path = tmp_path / "crash.mcap"
    w = FlightLogWriter(path, background_flush=False, wall_clock=lambda: clock[0])
    for k in range(1234):
        w.state_estimate(k * DT, [0, 0, 0], [0, 0, 0], [1, 0, 0, 0], False)
        # The file on disk, as a crash now would leave it:
        if k in (10, 333, 777, 1233):
            log = read_log(_crash_copy(path, tmp_path / "copy.mcap"))
            got = log.topic("/state/estimate").times_s
            last = got[-1] if len(got) else 0.0
            assert k * DT - last <= 0.5 + 1e-9, (k, last)
            np.testing.assert_allclose(got, np.arange(len(got)) * DT, atol=1e-9)
    w.close()


def test_wall_clock_flush_when_log_time_stands_still(tmp_path: Path) -> None:
    clock = [0.0]
    path = tmp_path / "wall.mcap"
    w = FlightLogWriter(path, background_flush=False, wall_clock=lambda: clock[0])
    w.event(1.0, "first", code=EventCode.VEHICLE_STATE)
    assert len(read_log(_crash_copy(path, tmp_path / "c.mcap")).topic("/events")) == 0  # still buffered
    clock[0] = 0.6
    assert w.flush_if_due()
    assert len(read_log(_crash_copy(path, tmp_path / "c.mcap")).topic("/events")) == 1
    w.close()


def test_background_thread_flushes_without_new_messages(tmp_path: Path) -> None:
    path = tmp_path / "bg.mcap"
    w = FlightLogWriter(path)
    try:
        w.event(0.0, "hello", code=EventCode.VEHICLE_STATE)
        deadline = time.monotonic() + 20.0
        n = 0
        while time.monotonic() < deadline:
            n = len(read_log(_crash_copy(path, tmp_path / "c.mcap")).topic("/events"))
            if n:
                break
            time.sleep(0.1)
        assert n == 1
    finally:
        w.close()


@pytest.mark.parametrize("fraction", [0.07, 0.3, 0.55, 0.8, 0.999])
def test_truncated_log_recovers_a_prefix(synth: tuple[Path, dict], tmp_path: Path, fraction: float) -> None:
    path, truth = synth
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    log = read_log(cut)
    assert not log.recovery.clean and log.recovery.truncated
    assert "cut short" in log.recovery.describe() or "without its footer" in log.recovery.describe()
    steps = [m["step"] for m in log.topic("/tasks").messages]
    assert steps == list(range(len(steps)))  # a prefix, nothing invented
    np.testing.assert_array_equal(
        np.array([m["tasks"][1]["value"] for m in log.topic("/tasks").messages]).reshape(-1, 3),
        truth["value"][: len(steps)],
    )
    info = log_info(log)
    if fraction < 0.99:
        assert not info.complete and log.summary is None
        assert len(steps) < STEPS
    if fraction >= 0.3:
        assert len(steps) > 0.5 * fraction * STEPS  # most of what was written before the cut


def test_corrupted_chunk_is_skipped_and_reported(synth: tuple[Path, dict], tmp_path: Path) -> None:
    path, truth = synth
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = read_log(bad)
    rec = log.recovery
    assert not rec.clean and not rec.truncated and log.complete
    assert len(rec.lost) == 1 and "CRC" in rec.lost[0].reason
    lost = rec.lost[0]
    steps = np.array([m["step"] for m in log.topic("/tasks").messages])
    missing = sorted(set(range(STEPS)) - set(steps.tolist()))
    assert 0 < len(missing) <= 0.5 / DT + 1  # one chunk: at most 0.5 s
    assert missing == list(range(missing[0], missing[-1] + 1))
    np.testing.assert_allclose([lost.t_start_s, lost.t_end_s], [missing[0] * DT, missing[-1] * DT], atol=1e-9)
    assert re.search(r"messages from t = \d+\.\d{3} s to \d+\.\d{3} s lost", rec.describe())


def test_damaged_record_header_resynchronises(synth: tuple[Path, dict], tmp_path: Path) -> None:
    path, _ = synth
    data = bytearray(path.read_bytes())
    # Destroy the opcode and length of the third chunk record: the scan must find the next chunk.
    pos = 0
    seen = 0
    p = 8
    while True:  # walk records to find the start of the 3rd chunk
        op = data[p]
        length = int.from_bytes(data[p + 1 : p + 9], "little")
        if op == 6:
            seen += 1
            if seen == 3:
                pos = p
                break
        p += 9 + length
    data[pos : pos + 9] = b"\xee" * 9
    bad = tmp_path / "hdr.mcap"
    # Without its footer the file cannot be read through the index: the scan meets the damage.
    bad.write_bytes(bytes(data[:-200]))
    log = read_log(bad)
    assert any("resynchronised" in s.reason for s in log.recovery.lost)
    steps = [m["step"] for m in log.topic("/tasks").messages]
    assert steps[-1] == STEPS - 1 and len(steps) >= STEPS - 0.5 / DT - 1
    missing = sorted(set(range(STEPS)) - set(steps))
    assert missing and missing == list(range(missing[0], missing[-1] + 1))


def test_not_a_log_gives_a_clear_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(LogReadError, match="not an MCAP file"):
        read_log(junk)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogReadError, match="empty"):
        read_log(empty)
    with pytest.raises(LogReadError, match="cannot read"):
        read_log(tmp_path / "missing.mcap")


def test_log_info_json_is_serialisable(synth: tuple[Path, dict]) -> None:
    d = log_info(read_log(synth[0])).to_dict()
    assert json.loads(json.dumps(d))["tasks"][0]["name"] == "left_elbow_pitch_limit"


def test_success_criteria_fail_past_a_safety_threshold_and_on_tracking(tmp_path: Path) -> None:
    from companion.flightlog import TaskRecord
    from companion.flightlog.info import format_info
    from companion.missions import load_mission
    from tests.companion.test_flightlog_fixture import MISSION

    path = tmp_path / "fail.mcap"
    w = FlightLogWriter(path, background_flush=False)
    w.write_mission(load_mission(MISSION), MISSION.read_text(), file=str(MISSION))
    w.phase_change(0.0, "execute")
    for k in range(200):
        t = k * DT
        q = 2.0 + 0.3 * k / 199  # ends at 2.3 rad, past upper_safety 2.23
        e = 0.1 if k == 150 else 0.0  # one tracking error above the 0.05 bound, after 0.5 s
        w.tasks(t, k, "execute", [
            TaskRecord("left_elbow_pitch_limit", "joint_limit", "safety", "none", 3, [q], [q], [0.0], q > 2.13),
            TaskRecord("left_ee_path", "ee_position", "operational", "none", 6, [0, 0, 0], [e, 0, 0], [e, 0, 0]),
        ])
    w.close(success=False, reason="safety violation", steps=200)
    info = log_info(read_log(path))
    track, safety = info.criteria
    assert not track["passed"] and track["value"] == pytest.approx(0.1)
    assert not safety["passed"] and safety["value"] == pytest.approx(2.23 - 2.3)
    text = format_info(info)
    assert "FAIL  tracking left_ee_path" in text and "FAIL  safety thresholds respected" in text
    assert "(PAST THE SAFETY THRESHOLD)" in text and "result: FAILED: safety violation" in text


def test_an_mcap_of_another_encoding_says_what_it_dropped(tmp_path: Path) -> None:
    import foxglove
    import foxglove.messages as fm

    path = tmp_path / "protobuf.mcap"
    w = foxglove.open_mcap(str(path), allow_overwrite=True)
    ch = foxglove.channels.LogChannel("/log")
    for i in range(5):
        ch.log(fm.Log(message=f"m{i}", level=fm.LogLevel.Info))
    w.close()
    log = read_log(path)
    assert not log.recovery.clean and log.recovery.undecodable_messages == 5
    assert "5 message(s) were not JSON objects" in log.recovery.describe()
    info = log_info(log)
    assert info.topics == [] and not info.complete


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.0, 1.0), start=st.floats(0.0, 1.0), width=st.integers(1, 400), fill=st.integers(0, 255))
def test_any_damage_recovers_only_true_messages(synth: tuple[Path, dict], tmp_path: Path, cut: float,
                                                start: float, width: int, fill: int) -> None:
    """Cut anywhere and overwrite any span: reading never raises anything but LogReadError, and
    every recovered /tasks message is one that was written, at its own time."""
    path, truth = synth
    data = bytearray(path.read_bytes())
    a = int(start * len(data))
    data[a : a + width] = bytes([fill]) * len(data[a : a + width])
    data = data[: max(1, int(cut * len(data)))]
    bad = tmp_path / "fuzz.mcap"
    bad.write_bytes(bytes(data))
    try:
        log = read_log(bad)
    except LogReadError:
        return
    td = log.topic("/tasks")
    for lt, m in zip(td.log_time_ns, td.messages, strict=True):
        k = m["step"]
        assert lt == round(truth["t"][k] * 1e9)
        np.testing.assert_array_equal(m["tasks"][1]["value"], truth["value"][k])
    log_info(log)  # and the summary can always be computed
