"""Mission files: the demo validates; malformed missions each give their clear error (file, line,
field, what is allowed); the CLI exits 0 / 2 without a traceback; the JSON Schema is current."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from companion.cli import app
from companion.missions import (
    build_reference,
    check_mission_text,
    load_mission,
    load_mission_text,
    summarize,
)
from companion.missions.cli import mission_json_schema
from companion.missions.loader import MissionError

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "missions" / "takeoff_arms_land.yaml"
DEMO_TEXT = DEMO.read_text()
FILE = "missions/x.yaml"


def line_of(text: str, needle: str, nth: int = 0) -> int:
    """1-based line of the nth occurrence of ``needle`` in ``text``."""
    idx = -1
    for _ in range(nth + 1):
        idx = text.index(needle, idx + 1)
    return text.count("\n", 0, idx) + 1


def test_demo_mission_validates_with_table1_priorities() -> None:
    m = load_mission(DEMO)
    assert m.platform == "aerial_dual_arm"
    assert m.connection.mavlink_url == "udpin://0.0.0.0:14540"
    assert (m.rates.control_hz, m.rates.setpoint_hz) == (100.0, 50.0)
    h = m.hierarchy()
    assert [t.type for t in h] == ["joint_limit"] * 8 + ["ee_position"]
    lines = summarize(m)
    assert any(re.match(r"\s+3\s+left_elbow_pitch_limit\s+joint_limit\s+safety\s+none", x) for x in lines)
    assert any(re.match(r"\s+6\s+left_ee_path\s+ee_position\s+operational\s+none", x) for x in lines)
    assert [p.type for p in m.phases] == ["takeoff", "move_to_start", "execute", "hold", "land"]
    assert m.phases[0].altitude_m == 1.5
    ref = build_reference(m, m.task("left_ee_path"))
    assert ref is not None and ref.frame == "left_arm_base"
    np.testing.assert_allclose(ref.evaluate(3.0).position, [0.15, 0.0, 0.10])
    np.testing.assert_allclose(ref.evaluate(9.0).velocity, 0.0, atol=1e-12)


def test_defaults_and_priority_override() -> None:
    text = DEMO_TEXT.replace("    ee: left\n", "    ee: left\n    priority: 2\n")
    m = load_mission_text(text, FILE)
    assert [t.name for t in m.hierarchy()][0] == "left_ee_path"
    minimal = """
name: m
platform: aerial_dual_arm
tasks:
  - {type: center_of_mass, name: com}
phases:
  - {type: takeoff, altitude_m: 1}
  - {type: execute, duration_s: 1}
  - {type: land}
"""
    m = load_mission_text(minimal, FILE)
    assert m.connection.mavlink_url == "udpin://0.0.0.0:14540" and m.connection.namespace == "uav1"
    assert (m.rates.control_hz, m.rates.setpoint_hz) == (100.0, 50.0)
    assert m.hierarchy()[0].name == "com"
    from companion.missions import task_priority

    assert task_priority(m.tasks[0]) == 7  # optimization, tight (Table 1)


MOVO = """
name: movo_demo
platform: movo
initial:
  base: {position_m: [0, 0, 0.2], yaw_deg: 0}
  joints: {left_joint_2: 4.85}
weights: {base: [10, 10, 10, 10], left_arm: 1, right_arm: 1}
tasks:
  - {type: joint_limit, name: l2, joint: left_joint_2, gain: 1.5,
     thresholds: {lower_safety: 0.9, lower_activation: 1.0, upper_activation: 5.3, upper_safety: 5.4}}
  - {type: virtual_wall, name: lwall_z, arm: left, p1: [0, 0, 0.6], p2: [1, 0, 0.6], p3: [0, 1, 0.6], gain: 1.2,
     thresholds: {upper_activation: -0.05, upper_safety: 0.0}}
  - {type: relative_pose, name: rel, reference: initial, gains: {position: 3, orientation: 4}}
  - type: global_pose
    name: glob
    ee: left
    reference: {frame: world_nwu, position: [-0.5, 0.15, 0.85], orientation: {quaternion_wxyz: [0, -0.7071, 0.7071, 0]}}
    gains: {position: 0.3, orientation: 0.7}
  - {type: base_optimization, name: base_opt, desired_position_m: [-0.7, 0], desired_orientation_deg: [0], gain: 0.8}
phases:
  - {type: execute, duration_s: 30}
"""


def test_movo_mission_validates_against_the_movo_model() -> None:
    m = load_mission_text(MOVO, "missions/movo.yaml")
    from companion.missions import task_cooperation, task_priority

    got = {t.name: (task_priority(t), task_cooperation(t).name) for t in m.tasks}
    assert got == {"l2": (3, "NONE"), "lwall_z": (3, "NONE"), "rel": (4, "TIGHT"), "glob": (4, "TIGHT"),
                   "base_opt": (8, "LOOSE")}


Mutation = Callable[[str], str]


def sub(old: str, new: str, count: int = 1) -> Mutation:
    def f(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, count)

    return f


# (id, base text, mutation, needle whose line the error must name, path, message regex)
CASES: list[tuple[str, str, Mutation, str, str, str]] = [
    ("threshold_order", DEMO_TEXT,
     sub("lower_safety: -1.45, lower_activation: -1.35", "lower_safety: -1.4, lower_activation: -1.6"),
     "thresholds: {lower_safety: -1.4", "tasks[0].thresholds.lower_activation",
     r"must be above lower_safety \(-1.4\), got -1.6"),
    ("upper_threshold_order", DEMO_TEXT, sub("upper_activation: 1.87, upper_safety: 1.97", "upper_activation: 1.99, upper_safety: 1.97"),
     "upper_activation: 1.99", "tasks[1].thresholds.upper_activation", r"must be below upper_safety \(1.97\), got 1.99"),
    ("threshold_outside_urdf", DEMO_TEXT, sub("upper_activation: 2.13, upper_safety: 2.23}}", "upper_activation: 2.13, upper_safety: 2.5}}"),
     "upper_safety: 2.5", "tasks[3].thresholds.upper_safety",
     r"within the range of joint left_elbow_pitch \[-2.35619, 2.35619\] rad, got 2.5"),
    ("one_sided_half", DEMO_TEXT, sub("{lower_safety: -1.45, lower_activation: -1.35, upper_activation: 1.35, upper_safety: 1.45}", "{lower_safety: -1.45, upper_activation: 1.35, upper_safety: 1.45}"),
     "{lower_safety: -1.45, upper_activation", "tasks[0].thresholds.lower_activation", r"a side needs both"),
    ("unknown_joint", DEMO_TEXT, sub("joint: left_elbow_pitch,", "joint: left_elbow,"),
     "joint: left_elbow,", "tasks[3].joint", r"unknown arm joint 'left_elbow' .*allowed: left_shoulder_pitch, .*left_elbow_pitch"),
    ("unknown_key", DEMO_TEXT, sub("    ee: left\n", "    ee: left\n    eee: 3\n"),
     "eee: 3", "tasks[8].eee", r"unknown key 'eee'; allowed keys: name, role, priority, description, type, ee, reference, gain"),
    ("unknown_top_key", DEMO_TEXT, sub("platform: aerial_dual_arm", "platform: aerial_dual_arm\nvehicle: hexa"),
     "vehicle: hexa", "vehicle", r"unknown key 'vehicle'; allowed keys: name, description, source, platform, connection"),
    ("unknown_task_type", DEMO_TEXT, sub("type: ee_position", "type: ee_pos"),
     "type: ee_pos", "tasks[8].type", r"unknown type 'ee_pos'; allowed: 'joint_limit', 'virtual_wall'"),
    ("missing_thresholds", DEMO_TEXT, sub(", gain: 2,\n     thresholds: {lower_safety: -1.45, lower_activation: -1.35, upper_activation: 1.35, upper_safety: 1.45}}", ", gain: 2}"),
     "- {type: joint_limit, name: left_shoulder_pitch_limit", "tasks[0].thresholds", r"required field is missing"),
    ("bad_platform", DEMO_TEXT, sub("platform: aerial_dual_arm", "platform: quadrotor"),
     "platform: quadrotor", "platform", r"must be 'aerial_dual_arm' or 'movo', got 'quadrotor'"),
    ("negative_duration", DEMO_TEXT, sub("duration_s: 10", "duration_s: -1"),
     "duration_s: -1", "phases[2].duration_s", r"must be greater than 0, got -1"),
    ("execute_before_takeoff", DEMO_TEXT, sub("  - {type: takeoff, altitude_m: 1.5}\n", ""),
     "type: move_to_start", "phases[0].type", r"move_to_start needs the vehicle in the air: put a takeoff phase before it"),
    ("phase_after_land", DEMO_TEXT, sub("  - {type: land}\n", "  - {type: land}\n  - {type: hold, duration_s: 1}\n"),
     "{type: hold, duration_s: 1}", "phases[5].type", r"nothing may follow land \(phases\[4\]\); got 'hold'"),
    ("no_land", DEMO_TEXT, sub("  - {type: land}\n", ""),
     "phases:", "phases", r"an aerial mission must end with a land phase"),
    ("unknown_trajectory", DEMO_TEXT, sub("reference: left_path", "reference: right_path"),
     "reference: right_path", "tasks[8].reference", r"unknown trajectory 'right_path'; allowed: initial, left_path"),
    ("gain_length", DEMO_TEXT, sub("    gain: 2\n\ntraj", "    gain: [1, 2]\n\ntraj"),
     "gain: [1, 2]", "tasks[8].gain", r"needs 1 or 3 values, got 2"),
    ("zero_gain", DEMO_TEXT, sub("    gain: 2\n\ntraj", "    gain: 0\n\ntraj"),
     "gain: 0", "tasks[8].gain", r"must be greater than 0, got 0"),
    ("waypoint_times", DEMO_TEXT, sub("{t_s: 6.0,", "{t_s: 2.0,"),
     "{t_s: 2.0,", "trajectories.left_path.waypoints[2].t_s", r"must be after the previous waypoint's \(3 s\), got 2"),
    ("duplicate_key", DEMO_TEXT, sub("platform: aerial_dual_arm", "platform: aerial_dual_arm\nplatform: movo"),
     "platform: movo", "platform", r"duplicate key \(first at line \d+\)"),
    ("yaml_syntax", DEMO_TEXT, sub("name: takeoff_arms_land", "name: [takeoff"),
     "description: >", "", r"YAML syntax error: expected ',' or '\]', but got ':'"),
    ("bad_url", DEMO_TEXT, sub("udpin://0.0.0.0:14540", "udp:/x"),
     "mavlink_url: udp:/x", "connection.mavlink_url", r"it has no scheme .*allowed forms: udpin://HOST:PORT, .*got 'udp:/x'"),
    ("orientation_both", DEMO_TEXT, sub("{t_s: 0.0, position: [0.0, 0.0, 0.0]}", "{t_s: 0.0, position: [0.0, 0.0, 0.0], orientation: {rpy_deg: [0, 0, 0], quaternion_wxyz: [1, 0, 0, 0]}}"),
     "{t_s: 0.0, position", "trajectories.left_path.waypoints[0].orientation", r"give exactly one of quaternion_wxyz or rpy_deg"),
    ("safety_role_on_equality", DEMO_TEXT, sub("    ee: left\n", "    ee: left\n    role: safety\n"),
     "role: safety", "tasks[8].role", r"safety tasks must be set-based \(joint_limit, virtual_wall\)"),
    ("duplicate_task_name", DEMO_TEXT, sub("name: left_shoulder_roll_limit", "name: left_shoulder_pitch_limit"),
     "name: left_shoulder_pitch_limit, joint: left_shoulder_roll", "tasks[1].name", r"duplicate task name 'left_shoulder_pitch_limit' \(first used by tasks\[0\]\)"),
    ("ned_start_underground", DEMO_TEXT, sub("position_ned: [0.0, 0.0, -1.5]", "position_ned: [0.0, 0.0, 1.5]"),
     "position_ned: [0.0, 0.0, 1.5]", "phases[1].position_ned", r"z is down in NED.*got z = 1.5"),
    ("success_unknown_task", DEMO_TEXT, sub("{task: left_ee_path,", "{task: left_ee,"),
     "{task: left_ee,", "success.tracking[0].task", r"unknown task 'left_ee'; allowed: left_shoulder_pitch_limit"),
    ("setpoint_rate", DEMO_TEXT, sub("setpoint_hz: 50", "setpoint_hz: 1"),
     "setpoint_hz: 1", "rates.setpoint_hz", r"must be above 2 Hz"),
    ("movo_takeoff", MOVO, sub("  - {type: execute, duration_s: 30}", "  - {type: takeoff, altitude_m: 1}\n  - {type: execute, duration_s: 30}"),
     "type: takeoff", "phases[0].type", r"'takeoff' is not a phase of the movo platform .*allowed: execute, hold"),
    ("movo_no_base", MOVO, sub("  base: {position_m: [0, 0, 0.2], yaw_deg: 0}\n", ""),
     "initial:", "initial.base", r"required field is missing: the movo needs its initial base pose"),
    ("movo_vehicle_pose", MOVO, sub("weights: {base:", "ik: {vehicle_pose: reference}\nweights: {base:"),
     "ik: {vehicle_pose: reference}", "ik.vehicle_pose", r"applies to aerial_dual_arm only.*allowed: measured"),
    ("vehicle_pose_value", DEMO_TEXT, sub("\nweights:", "\nik: {vehicle_pose: setpoint}\nweights:"),
     "ik: {vehicle_pose: setpoint}", "ik.vehicle_pose", r"must be 'measured' or 'reference', got 'setpoint'"),
    ("movo_weights", MOVO, sub("left_arm: 1,", "left_arm: [1, 1, 1, 1],"),
     "weights:", "weights.left_arm", r"needs 1 or 7 values, got 4"),
    ("relative_pose_trajectory", MOVO, sub("reference: initial,", "reference: some_path,"),
     "reference: some_path", "tasks[2].reference", r"must be 'initial' or a constant pose, got 'some_path'"),
    ("global_pose_frame", MOVO, sub("reference: {frame: world_nwu,", "reference: {frame: left_arm_base,"),
     "reference: {frame: left_arm_base", "tasks[3].reference", r"is in frame 'left_arm_base'; a global_pose task needs world_ned or world_nwu"),
    ("collinear_wall", MOVO, sub("p3: [0, 1, 0.6]", "p3: [2, 0, 0.6]"),
     "p3: [2, 0, 0.6]", "tasks[1].p3", r"must not be collinear"),
    ("base_opt_lengths", MOVO, sub("desired_position_m: [-0.7, 0]", "desired_position_m: [-0.7]"),
     "desired_position_m", "tasks[4].desired_position_m", r"needs one value per select_position entry \(2\), got 1"),
]


@pytest.mark.parametrize(("case", "base", "mutate", "needle", "path", "message"), CASES, ids=[c[0] for c in CASES])
def test_malformed_mission_gives_a_clear_error(
    case: str, base: str, mutate: Mutation, needle: str, path: str, message: str
) -> None:
    text = mutate(base)
    mission, issues = check_mission_text(text, FILE)
    assert mission is None, f"{case}: the mission validated"
    want_line = line_of(text, needle)
    hits = [i for i in issues if i.path == path and re.search(message, i.message)]
    assert hits, f"{case}: no issue at {path!r} matching {message!r}; got:\n" + "\n".join(map(str, issues))
    assert hits[0].line == want_line, f"{case}: line {hits[0].line}, expected {want_line}: {hits[0]}"
    s = str(hits[0])
    assert s.startswith(f"{FILE}:{want_line}: ")
    with pytest.raises(MissionError) as ei:
        load_mission_text(text, FILE)
    assert s in str(ei.value)


def test_at_least_thirty_malformed_cases() -> None:
    assert len(CASES) >= 30


def test_cli_check_valid_and_invalid(tmp_path: Path) -> None:
    runner = CliRunner()
    r = runner.invoke(app, ["mission", "check", str(DEMO)])
    assert r.exit_code == 0, r.output
    assert "platform aerial_dual_arm" in r.output and "left_ee_path" in r.output and "valid" in r.output
    assert re.search(r"execute\s+10 s", r.output) and re.search(r"takeoff\s+to 1.5 m", r.output)
    bad = tmp_path / "bad.yaml"
    bad.write_text(DEMO_TEXT.replace("duration_s: 10", "duration_s: 0"))
    r = runner.invoke(app, ["mission", "check", str(bad)])
    assert r.exit_code == 2
    assert f"{bad}:{line_of(bad.read_text(), 'duration_s: 0')}: phases[2].duration_s: must be greater than 0" in r.output


def test_cli_check_subprocess_exit_codes(tmp_path: Path) -> None:
    exe = [str(Path(sys.executable).parent / "companion")]
    ok = subprocess.run([*exe, "mission", "check", str(DEMO)], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text(DEMO_TEXT.replace("joint: left_elbow_pitch,", "joint: elbow,"))
    r = subprocess.run([*exe, "mission", "check", str(bad)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr + r.stdout
    assert re.search(rf"{re.escape(str(bad))}:\d+: tasks\[3\]\.joint: unknown arm joint 'elbow'", r.stderr)
    missing = CliRunner().invoke(app, ["mission", "check", str(tmp_path / "nope.yaml")])
    assert missing.exit_code == 2 and "cannot read the file" in missing.output


def test_json_schema_is_exported_current_and_accepts_the_demo() -> None:
    r = CliRunner().invoke(app, ["mission", "schema"])
    assert r.exit_code == 0
    schema = json.loads(r.output)
    assert schema == mission_json_schema()
    committed = json.loads((REPO / "missions" / "mission.schema.json").read_text())
    assert committed == schema, "run: companion mission schema -o missions/mission.schema.json"
    assert DEMO_TEXT.splitlines()[0] == "# yaml-language-server: $schema=mission.schema.json"
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(yaml.safe_load(DEMO_TEXT), schema)
    bad = yaml.safe_load(DEMO_TEXT)
    bad["tasks"][0]["bogus"] = 1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


AERIAL_CASE1_LIKE = """
name: aerial_case1_like
platform: aerial_dual_arm
source: "section 6.4, Table 4 gains"
weights: {base: [10, 10, 10, 10], left_arm: [1, 1, 1, 1], right_arm: 1}
tasks:
  - {type: joint_limit, name: r_yaw, joint: right_shoulder_yaw, gain: 2,
     thresholds: {lower_safety: -1.4, lower_activation: -1.3, upper_activation: 1.3, upper_safety: 1.4}}
  - {type: virtual_wall, name: wall_l_mid, arm: left, p1: [0, -0.15, 0], p2: [1, -0.15, 0], p3: [0, -0.15, 1],
     gain: 2.5, thresholds: {upper_activation: -0.06, upper_safety: -0.04}}
  - {type: virtual_wall, name: wall_l_body, arm: left, p1: [0, 0, 0.05], p2: [0, 1, 0.05], p3: [1, 0, 0.05],
     gain: 2.5, thresholds: {lower_safety: 0.0, lower_activation: 0.03}}
  - type: global_pose
    name: left_global
    ee: left
    reference: left_path
    gains: {position: 35, orientation: 7}
  - {type: field_of_view, name: camera, camera: right, target: left, gain: 0.6}
  - {type: center_of_mass, name: com, gain: 1}
  - {type: manipulability, name: manip, gain: 20}
trajectories:
  left_path:
    type: waypoints
    frame: world_ned
    relative: true
    interpolation: linear_blend
    blend_s: 1.0
    waypoints:
      - {t_s: 0, position: [0, 0, 0], orientation: {rpy_deg: [0, 0, 0]}}
      - {t_s: 10, position: [0.1, 0.1, 0], orientation: {rpy_deg: [0, 10, 0]}}
      - {t_s: 20, position: [0.1, -0.1, -0.05], orientation: {rpy_deg: [0, 0, 0]}}
  loop:
    type: circle
    frame: world_ned
    center: [0.4, 0.15, -1.7]
    radius_m: 0.08
    plane: yz
    period_s: 10
    ramp_s: 2
    orientation: {quaternion_wxyz: [1, 0, 0, 0]}
phases:
  - {type: takeoff, altitude_m: 1.5}
  - {type: move_to_start, position_ned: [0, 0, -1.5], yaw_deg: 90, max_speed_m_s: 0.3}
  - {type: hold, duration_s: 2}
  - {type: execute, duration_s: 25}
  - {type: hold, duration_s: 2}
  - {type: land}
success:
  tracking: [{task: left_global, max_error_norm: 0.05, after_s: 3}]
"""


def test_a_paper_style_aerial_hierarchy_validates_in_table1_order() -> None:
    m = load_mission_text(AERIAL_CASE1_LIKE, "missions/case1.yaml")
    from companion.missions import task_cooperation, task_priority

    order = [(t.name, task_priority(t), task_cooperation(t).name.lower()) for t in m.hierarchy()]
    assert order == [
        ("r_yaw", 3, "none"), ("wall_l_mid", 3, "none"), ("wall_l_body", 3, "none"),
        ("left_global", 4, "tight"), ("camera", 5, "loose"), ("com", 7, "tight"), ("manip", 7, "tight"),
    ]
    ref = build_reference(m, m.task("left_global"))
    s = ref.evaluate(10.0)
    np.testing.assert_allclose(s.quaternion_wxyz, [np.cos(np.radians(5)), 0, np.sin(np.radians(5)), 0], atol=1e-12)
    assert m.execute_duration_s() == 25.0
    from companion.missions import build_trajectory

    loop = build_trajectory(m.trajectories["loop"])
    np.testing.assert_allclose(np.linalg.norm(loop.evaluate(7.0).position - [0.4, 0.15, -1.7]), 0.08)


_finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(ls=_finite, la=_finite, ua=_finite, us=_finite)
def test_threshold_order_rule_over_the_whole_space(ls: float, la: float, ua: float, us: float) -> None:
    """A joint-limit task validates iff lower_safety < lower_activation <= upper_activation <
    upper_safety and the safety thresholds lie within the joint's range (elbow: +-2.356194)."""
    th = f"{{lower_safety: {ls!r}, lower_activation: {la!r}, upper_activation: {ua!r}, upper_safety: {us!r}}}"
    text = f"""
name: m
platform: aerial_dual_arm
tasks:
  - type: joint_limit
    name: elbow
    joint: left_elbow_pitch
    thresholds: {th}
phases:
  - {{type: takeoff, altitude_m: 1}}
  - {{type: execute, duration_s: 1}}
  - {{type: land}}
"""
    ok = ls < la <= ua < us and ls >= -2.356194 and us <= 2.356194
    mission, issues = check_mission_text(text, FILE)
    assert (mission is not None) == ok, [str(i) for i in issues]
    for i in issues:
        assert i.path.startswith("tasks[0].thresholds.") and i.line == 8


def test_yaml_anchors_merge_keys_and_extension_keys() -> None:
    text = """
name: m
platform: aerial_dual_arm
x-limits: &pitch {lower_safety: -1.45, lower_activation: -1.35, upper_activation: 1.35, upper_safety: 1.45}
tasks:
  - &jl {type: joint_limit, name: a, joint: left_shoulder_pitch, gain: 2, thresholds: *pitch}
  - {<<: *jl, name: b, joint: right_shoulder_pitch}
  - {<<: *jl, name: c, joint: right_elbow, gain: 3}
phases:
  - {type: takeoff, altitude_m: 1}
  - {type: execute, duration_s: 1}
  - {type: land}
"""
    m, issues = check_mission_text(text, FILE)
    assert m is None and [(i.path, i.line) for i in issues] == [("tasks[2].joint", 8)]
    m = load_mission_text(text.replace("right_elbow,", "right_elbow_pitch,"), FILE)
    assert [(t.name, t.joint, t.gain) for t in m.tasks] == [
        ("a", "left_shoulder_pitch", 2.0), ("b", "right_shoulder_pitch", 2.0), ("c", "right_elbow_pitch", 3.0)]
    assert m.tasks[2].thresholds.upper_safety == 1.45
    jsonschema.validate(yaml.safe_load(text), mission_json_schema())


@pytest.mark.parametrize("path", sorted((REPO / "missions").glob("*.yaml")), ids=lambda p: p.name)
def test_every_committed_mission_validates(path: Path) -> None:
    """Every mission in missions/ validates, names its source and builds every reference."""
    m = load_mission(path)
    assert m.source.strip(), f"{path.name}: say where the numbers come from (source:)"
    for task in m.tasks:
        ref = build_reference(m, task)
        if ref is not None:
            s = ref.evaluate(0.5 * m.execute_duration_s())
            assert np.all(np.isfinite(s.position))
