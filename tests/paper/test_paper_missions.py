"""The paper's four experiments (sections 6.4, 6.5, 7.1, 7.2) as missions, run with
`companion sim` as a subprocess and judged on their flight logs.

The aerial missions fly through the whole stack (vehicle-sim and arms-emulator as processes,
MAVLink over UDP, Zenoh) in deterministic lockstep (`companion sim`'s default) at --speed max, so
every run of a mission gives the same log whatever the machine's load; the Movo ones run on the in-process kinematic simulation
of `companion sim`. Every claim of the paper's sections 6-7 that the simulation reproduces is
checked with a number; the README's "Reproducing the paper" table gives the measured values and
the claims it does not reproduce, with the reason. `companion log plot` runs on every log.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from companion.cli import app as cli_app
from companion.control.records import SAFETY_TOLERANCE
from companion.events import EventCode
from companion.flightlog.plot import fov_misalignment_deg
from companion.missions.loader import load_mission_text

from .logcheck import MissionLog, load, nominal_mask

ROOT = Path(__file__).resolve().parents[2]
COMPANION = [sys.executable, "-m", "companion.cli"]
AERIAL_SPEED = "max"
#: Wall-time limit on one `companion sim` run (lockstep at --speed max runs ~2x on this machine,
#: ~1x with a busy loop on one of its two cores: an 86 s mission takes under 100 s).
SIM_TIMEOUT_S = 280

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

#: Overshoot past a safety threshold the discrete loop may show (rad or m): at most one control
#: step of the fastest set-based rate, as the control loop's own failsafe check allows
#: (companion.control.records.SAFETY_TOLERANCE = 0.02). The IK values are judged on it; the
#: Movo's kinematic plant and the IK agree exactly, so there the bound is 1e-3.
AERIAL_SAFETY_TOL = SAFETY_TOLERANCE
MOVO_SAFETY_TOL = 1e-3


def _companion_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("companion")
    return [str(exe)] if exe.exists() else COMPANION


def _sim(mission: str, out: Path, *, speed: float | str | None) -> tuple[subprocess.CompletedProcess[str], Path]:
    log = out / f"{Path(mission).stem}.mcap"
    cmd = _companion_cmd() + ["sim", str(ROOT / "missions" / mission), "--log", str(log), "--no-live"]
    if speed is not None:
        cmd += ["--speed", str(speed)]
    # A new session, so that a timeout kills `companion sim` *and* the vehicle-sim and
    # arms-emulator it started (a plain kill would orphan them).
    popen = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=out, start_new_session=True)
    try:
        stdout, stderr = popen.communicate(timeout=SIM_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(popen.pid, signal.SIGKILL)
        stdout, stderr = popen.communicate()
        pytest.fail(f"companion sim {mission} did not finish in {SIM_TIMEOUT_S} s\n{stdout}\n{stderr[-3000:]}")
    proc = subprocess.CompletedProcess(cmd, popen.returncode, stdout, stderr)
    assert log.exists(), f"no log written; stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc, log


class Run:
    def __init__(self, proc: subprocess.CompletedProcess[str], log_path: Path) -> None:
        self.proc = proc
        self.log_path = log_path
        self.log: MissionLog = load(log_path)

    def explain(self) -> str:
        return f"companion sim exit {self.proc.returncode}\n{self.proc.stdout}\n{self.proc.stderr[-3000:]}"


def _run(tmp_path_factory: pytest.TempPathFactory, mission: str, speed: float | str | None) -> Run:
    """Run the mission once (in lockstep a loaded machine only slows it down: a failure is a bug)."""
    out = tmp_path_factory.mktemp(Path(mission).stem)
    proc, log = _sim(mission, out, speed=speed)
    return Run(proc, log)


@pytest.fixture(scope="module")
def aerial1(tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run(tmp_path_factory, "aerial_case1.yaml", AERIAL_SPEED)


@pytest.fixture(scope="module")
def aerial2(tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run(tmp_path_factory, "aerial_case2.yaml", AERIAL_SPEED)


@pytest.fixture(scope="module")
def movo1(tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run(tmp_path_factory, "movo_case1.yaml", None)


@pytest.fixture(scope="module")
def movo2(tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run(tmp_path_factory, "movo_case2.yaml", None)


# --------------------------------------------------------------------------- shared judgements
def _execute(run: Run) -> tuple[float, float]:
    return run.log.t_exec0_s, run.log.t_exec1_s


def assert_flown(run: Run) -> None:
    """The aerial run succeeded (exit 0, no failsafe) and flew the whole mission (landed, log
    complete, every execute step, each one control period after the one before)."""
    proc = run.proc
    assert proc.returncode == 0, run.explain()
    assert "failsafes:" not in proc.stdout, run.explain()
    assert "deadline misses 0" in proc.stdout, run.explain()
    codes = [m.get("code", "") for m in run.log.log.topic("/events").messages]
    assert EventCode.VEHICLE_LANDED in codes, "the vehicle did not land and disarm"
    assert_completed(run)
    # lockstep: execute ran its exact number of steps, each one control period after the last
    tasks = [m for m in run.log.log.topic("/tasks").messages if m["phase"] == "execute"]
    mission = load_mission_text(run.log.log.mission["text"], str(run.log_path))
    hz = mission.rates.control_hz
    duration = sum(p.duration_s for p in mission.phases if p.type == "execute")
    assert len(tasks) == round(duration * hz), (len(tasks), duration * hz)
    np.testing.assert_allclose(np.diff([m["t"] for m in tasks]), 1.0 / hz, atol=1e-9)


def assert_completed(run: Run) -> None:
    summary = run.log.log.summary
    assert summary is not None, "the log has no /summary: the run was cut short\n" + run.explain()
    phases = [m["phase"] for m in run.log.log.topic("/tasks").messages]
    n_exec = phases.count("execute")
    mission = load_mission_text(run.log.log.mission["text"], str(run.log_path))
    hz = mission.rates.control_hz
    duration = sum(p.duration_s for p in mission.phases if p.type == "execute")
    # every step of the execution ran (a failsafe hold logs steps without advancing the phase)
    assert n_exec >= round(duration * hz), f"execute ran {n_exec} steps, expected {duration * hz:.0f}"
    assert summary.get("steps", n_exec) >= round(duration * hz)


def assert_safety_never_passed(run: Run, tol: float) -> dict[str, float]:
    """Every set-based task, every step: value inside its safety thresholds (tol for the
    discrete overshoot). Returns the smallest margin per task."""
    out = {}
    for s in run.log.safety():
        m = run.log.margin(s.name)
        out[s.name] = float(m.min())
        assert m.min() >= -tol, f"{s.name} passed its safety threshold by {-m.min():.4f} at t = {s.t_s[np.argmin(m)]:.2f} s"
    return out


def assert_truth_joints_safe(run: Run, tol: float) -> float:
    """Joint limits judged on the servo states the simulator reports (/truth)."""
    margins = run.log.truth_joint_margins()
    assert len(margins) == 8, f"expected /truth joint states for the 8 joints, got {sorted(margins)}"
    smallest = min(float(m.min()) for m in margins.values())
    for name, m in margins.items():
        assert m.size > 100, f"{name}: only {m.size} /truth samples"
        assert m.min() >= -tol, f"{name}: servo state past its safety threshold by {-m.min():.4f} rad (ground truth)"
    return smallest


def _final(series: np.ndarray, t: np.ndarray, t_end: float, last_s: float = 2.0) -> np.ndarray:
    return series[(t >= t_end - last_s) & (t <= t_end)]


FIGURE_NAMES = ("ee_paths", "joints", "set_tasks", "optimization", "pose_errors")


def figure_kinds(pngs: list[Path], stem: str) -> set[str]:
    """The figure kinds of `companion log plot`'s <stem>_<figure>.png files."""
    return {p.stem.removeprefix(stem + "_") for p in pngs}


def plot_figures(run: Run, out: Path) -> list[Path]:
    """`companion log plot LOG --out DIR` (the Typer app, in process: it saves the interpreter
    start-up and imports of a subprocess)."""
    result = CliRunner().invoke(cli_app, ["log", "plot", str(run.log_path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    pngs = sorted(out.glob("*.png"))
    assert {str(p) for p in pngs} == {line.removeprefix("wrote ") for line in result.output.splitlines() if line.startswith("wrote ")}
    for p in pngs:
        assert p.stat().st_size > 10_000, f"{p} is suspiciously small"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{p} is not a PNG"
    return pngs


# --------------------------------------------------------------------------- aerial, section 6.4
def test_aerial_case1_completes_and_respects_safety(aerial1: Run) -> None:
    assert_flown(aerial1)
    margins = assert_safety_never_passed(aerial1, AERIAL_SAFETY_TOL)
    truth = assert_truth_joints_safe(aerial1, AERIAL_SAFETY_TOL)
    print(f"aerial case 1: smallest IK safety margin {min(margins.values()):.4f}, on /truth joints {truth:.4f} rad")


def test_aerial_case1_left_ee_follows_its_path(aerial1: Run) -> None:
    L = aerial1.log
    t0, t1 = _execute(aerial1)
    s = L["left_ee_global_pose"]
    w_all = s.window(t0 + 1.0, t1)
    w = w_all & nominal_mask(L, s.t_s)
    assert np.count_nonzero(w) > 0.5 * np.count_nonzero(w_all), "the stack ran degraded most of the time"
    pos_err = np.linalg.norm(s.error[w, 0:3], axis=1)
    ori_err = np.linalg.norm(s.error[w, 3:6], axis=1)
    all_err = np.linalg.norm(s.error[w_all, 0:3], axis=1)
    print(f"aerial case 1: left ee position error max {pos_err.max() * 1000:.1f} mm, "
          f"rms {np.sqrt(np.mean(pos_err**2)) * 1000:.1f} mm; orientation error max {ori_err.max():.4f} "
          f"(nominal {np.count_nonzero(w) / np.count_nonzero(w_all):.0%} of the time; over all times "
          f"{all_err.max() * 1000:.1f} mm)")
    assert pos_err.max() < 0.03, f"left ee position error up to {pos_err.max():.3f} m"
    assert ori_err.max() < 0.05
    # the path really moved it: at least 15 cm of travel of the desired position
    travel = np.linalg.norm(s.desired[w, 0:3] - s.desired[w][0, 0:3], axis=1).max()
    assert travel > 0.15


def test_aerial_case1_field_of_view_converges(aerial1: Run) -> None:
    L = aerial1.log
    t0, t1 = _execute(aerial1)
    s = L["right_camera_fov"]
    mis = fov_misalignment_deg(s.value, s.desired)
    final = _final(mis, s.t_s, t1)
    print(f"aerial case 1: FOV misalignment at start {mis[s.window(t0, t0 + 0.05)][0]:.2f} deg, "
          f"max {mis[s.window(t0, t1)].max():.2f} deg, last 2 s max {final.max():.3f} deg")
    assert final.max() < 2.0


def test_aerial_case1_right_arm_joint_limit_activates_and_holds(aerial1: Run) -> None:
    L = aerial1.log
    right = [s.name for s in L.by_type("joint_limit") if s.name.startswith("right_")]
    spans = {n: L.longest_active_span_s(n) for n in right}
    print("aerial case 1: longest activation of the right-arm joint limits (s):", {k: round(v, 2) for k, v in spans.items()})
    best = max(spans, key=spans.get)  # type: ignore[arg-type]
    assert spans[best] >= 5.0, spans
    # while held, the joint sits between its activation and safety thresholds
    s = L[best]
    th = L.thresholds(best)
    v = s.value[s.active, 0]
    assert np.all((v >= th["lower_safety"] - AERIAL_SAFETY_TOL) & (v <= th["upper_safety"] + AERIAL_SAFETY_TOL))
    assert np.all((v <= th["lower_activation"] + 1e-6) | (v >= th["upper_activation"] - 1e-6) | ~np.isfinite(v))


def test_aerial_case1_paper_activations(aerial1: Run) -> None:
    """Fig. 3: two joints of the right arm reach their limits and hold them; the virtual walls
    and the joint limits of the left arm never activate (judged on the log and on /truth)."""
    L = aerial1.log
    spans = {s.name: L.longest_active_span_s(s.name) for s in L.safety()}
    right = sorted(n for n, v in spans.items() if n.startswith("right_") and n.endswith("_limit") and v >= 5.0)
    never = [n for n in spans if n.startswith("left_") or n.startswith("wall_")]
    print("aerial case 1: right-arm limits held >= 5 s:", right, "; active among walls / left limits:",
          [n for n in never if spans[n] > 0])
    assert len(right) >= 2, spans
    assert all(spans[n] == 0.0 for n in never), {n: spans[n] for n in never}
    truth, t_truth = L.truth_joint_margins(), L.truth_times_s()
    for n in right:  # held on the servos too: the /truth joint sits at its safety threshold over
        # the last 3/4 of the longest hold (the servos settle onto it; after the execution the
        # arms go to the landing pose, so the log's last /truth sample says nothing of the hold)
        a, b = L.longest_active_window_s(n)
        w = (t_truth >= a + 0.25 * (b - a)) & (t_truth <= b)
        assert np.count_nonzero(w) >= 10, (n, a, b)
        assert np.abs(truth[n][w]).max() < AERIAL_SAFETY_TOL, (n, float(np.abs(truth[n][w]).max()))


def test_aerial_case1_optimization_tasks(aerial1: Run) -> None:
    L = aerial1.log
    t0, t1 = _execute(aerial1)
    com = L["center_of_mass"]
    c0 = com.value[com.window(t0, t0 + 0.05), 0][0]
    c1 = _final(com.value[:, 0], com.t_s, t1).mean()
    man = L["manipulability"]
    w0 = man.value[man.window(t0, t0 + 0.05), 0][0]
    w1 = _final(man.value[:, 0], man.t_s, t1).mean()
    print(f"aerial case 1: centre-of-mass misalignment {c0 * 1000:.1f} -> {c1 * 1000:.1f} mm; manipulability {w0:.4f} -> {w1:.4f}")
    assert c1 < 0.75 * c0  # measured 0.67
    assert w1 > w0


def test_aerial_case1_figures(aerial1: Run, tmp_path: Path) -> None:
    pngs = plot_figures(aerial1, tmp_path)
    kinds = figure_kinds(pngs, aerial1.log_path.stem)
    assert {"ee_paths", "joints", "set_tasks", "optimization", "pose_errors"} <= kinds, kinds


# --------------------------------------------------------------------------- aerial, section 6.5
def test_aerial_case2_completes_and_respects_safety(aerial2: Run) -> None:
    assert_flown(aerial2)
    margins = assert_safety_never_passed(aerial2, AERIAL_SAFETY_TOL)
    truth = assert_truth_joints_safe(aerial2, AERIAL_SAFETY_TOL)
    print(f"aerial case 2: smallest IK safety margin {min(margins.values()):.4f}, on /truth joints {truth:.4f} rad")


def test_aerial_case2_both_end_effectors_follow(aerial2: Run) -> None:
    """Both end effectors follow their paths: in the IK (its kinematic state: the mission runs
    with ik.vehicle_pose reference) and where they really went (/truth through the model)."""
    L = aerial2.log
    t0, t1 = _execute(aerial2)
    left = L["left_ee_global_pose"]
    w = left.window(t0 + 1.0, t1)
    lp = np.linalg.norm(left.error[w, 0:3], axis=1)
    right = L["right_ee_position"]
    wall = L["wall_between_arms_right"]
    free = right.window(t0 + 1.0, t1) & ~wall.active  # the wall above it takes over when active
    rp = np.linalg.norm(right.error[free], axis=1)
    # where the end effectors really were: the left in the world, the right in its arm base
    t, pw, _rw, pb = L.truth_ee("left")
    tw = (t >= t0 + 1.0) & (t <= t1)
    want = np.column_stack([np.interp(t[tw], left.t_s, left.desired[:, k]) for k in range(3)])
    true_left = np.linalg.norm(pw[tw] - want, axis=1)
    # the left path's largest displacement from its start, desired and achieved
    start = left.desired[left.window(t0, t0 + 0.05), 0:3][0]
    k = int(np.argmax(np.linalg.norm(want - start, axis=1)))
    reach = float(np.dot(pw[tw][k] - start, want[k] - start) / np.linalg.norm(want[k] - start) ** 2)
    t_r, _pw, _rw, pb_r = L.truth_ee("right")
    twr = (t_r >= t0 + 1.0) & (t_r <= t1) & (np.interp(t_r, wall.t_s, wall.active.astype(float)) == 0.0)
    want_r = np.column_stack([np.interp(t_r[twr], right.t_s, right.desired[:, k]) for k in range(3)])
    true_right = np.linalg.norm(pb_r[twr] - want_r, axis=1)
    lo = np.linalg.norm(left.error[w, 3:6], axis=1)
    print(f"aerial case 2: IK: left ee orientation error max {lo.max():.3f}, at the end "
          f"{np.linalg.norm(left.error[left.window(t0, t1), 3:6], axis=1)[-1]:.4f} (the path is judged on position, "
          f"as Fig. 4 plots it)")
    print(f"aerial case 2: IK: left ee position error max {lp.max() * 1000:.1f} mm; right ee max "
          f"{rp.max() * 1000:.1f} mm while its wall is inactive; "
          f"/truth: left ee {true_left.max() * 1000:.1f} mm max, {np.sqrt(np.mean(true_left ** 2)) * 1000:.1f} mm rms "
          f"(the vehicle's tracking error: the IK runs on its references), {reach:.0%} of the path's "
          f"{np.linalg.norm(want[k] - start) * 100:.1f} cm reached; right ee {true_right.max() * 1000:.1f} mm max "
          f"while its wall is inactive")
    assert lp.max() < 0.03
    assert rp.max() < 0.03  # from the end of its free motion on, its wall holds it (below)
    # the vehicle follows its references within a few centimetres, so the end effector does
    assert np.sqrt(np.mean(true_left ** 2)) < 0.05 and true_left.max() < 0.1
    assert 0.8 < reach < 1.2
    assert true_right.max() < 0.04  # a position in its arm base frame: the servos' lag only


def test_aerial_case2_ik_runs_on_the_references(aerial2: Run) -> None:
    """ik.vehicle_pose reference: each step's tasks are evaluated at the previous step's
    setpoints (the vehicle's integrated position and yaw, level; the commanded joints)."""
    from aerial_interfaces import frames
    from companion.models.aerial import AerialConfiguration

    L = aerial2.log
    assert "vehicle_pose: reference" in L.log.mission["text"]
    left = L["left_ee_global_pose"]
    veh = L.log.topic("/setpoint/vehicle").messages
    arms = L.log.topic("/setpoint/joints").messages
    tv = np.array([m["t"] for m in veh])
    ta = np.array([m["t"] for m in arms])
    cfg = AerialConfiguration()
    slot = cfg.frame_slot("left_ee")
    ex = np.nonzero(left.phase == "execute")[0]
    checked = 0
    for i in ex[10::97]:
        t_prev = left.t_s[i - 1]
        jv, ja = np.searchsorted(tv, t_prev, side="right") - 1, np.searchsorted(ta, t_prev, side="right") - 1
        assert tv[jv] == t_prev and ta[ja] == t_prev, (t_prev, tv[jv], ta[ja])
        x = np.asarray(AerialConfiguration.nominal_state(), dtype=float).copy()
        x[0:3] = frames.ned_to_nwu(veh[jv]["position_ned"])
        x[3:6] = [0.0, 0.0, frames.yaw_ned_to_nwu(veh[jv]["yaw"])]
        x[6:10] = arms[ja]["left"]["position"]
        x[10:14] = arms[ja]["right"]["position"]
        cfg.update(x)
        np.testing.assert_allclose(left.value[i, 0:3], cfg.frame_world_pose(slot)[0], atol=1e-9)
        checked += 1
    assert checked >= 20


def test_aerial_case2_flies_its_preview(aerial2: Run) -> None:
    """With ik.vehicle_pose reference the stack's IK is the kinematic model's: the flight's
    set-based activations are `companion mission preview`'s, step for step."""
    from companion.control.preview import preview_mission

    L = aerial2.log
    p = preview_mission(load_mission_text(L.log.mission["text"]))
    t0 = L.t_exec0_s
    for s in p.set_tasks:
        got = L[s.name]
        n_act = int(np.count_nonzero(np.diff(got.active.astype(int)) > 0) + int(got.active[0]))
        first = float(got.t_s[np.argmax(got.active)] - t0) if got.active.any() else None
        assert n_act == s.activations, (s, n_act)
        assert abs(L.longest_active_span_s(s.name) - s.longest_s) < 0.011, (s, L.longest_active_span_s(s.name))
        assert (first is None) == (s.first_s is None) and (first is None or abs(first - s.first_s) < 0.011), (s, first)


def test_aerial_case2_paper_activations(aerial2: Run) -> None:
    """Fig. 4: the walls between the arms activate for both end effectors and hold the minimum
    distance (3 cm); the third joint (shoulder yaw) of both arms activates; the centre of mass
    decreases until the walls activate, then rises; manipulability increases until the
    activation, then falls and converges (judged on the log, and the walls on /truth).

    "The activation" is the start of the walls' hold (the earlier of the two walls' longest
    activations)."""
    L = aerial2.log
    t0, t1 = _execute(aerial2)
    hold = math.inf
    for side in ("left", "right"):
        s = L[f"wall_between_arms_{side}"]
        span = L.longest_active_span_s(s.name)
        held = s.value[s.active, 0]
        a, b = L.longest_active_window_s(s.name)
        # on the servos: the end effector really at the wall (/truth through the model)
        t_truth, dist = L.truth_wall_distance(s.name)
        w = (t_truth >= a + 0.25 * (b - a)) & (t_truth <= b)
        dist = dist[w]
        print(f"aerial case 2: {s.name} held {span:.2f} s ({np.count_nonzero(np.diff(s.active.astype(int)) > 0)} "
              f"activations), from {a - t0:.1f} s of execution, distance {held.min() * 100:.2f}..{held.max() * 100:.2f} cm; "
              f"on /truth {dist.min() * 100:.2f}..{dist.max() * 100:.2f} cm over the last 3/4 of the hold")
        assert span >= 10.0, side
        assert s.active[s.window(t0, t1)][-1], f"{side}: released before the end"
        np.testing.assert_allclose(held[len(held) // 4:], L.thresholds(s.name)["lower_safety"], atol=0.005)
        assert np.count_nonzero(w) >= 10
        np.testing.assert_allclose(dist, L.thresholds(s.name)["lower_safety"], atol=0.005)
        hold = min(hold, a)
    spans = {side: L.longest_active_span_s(f"{side}_shoulder_yaw_limit") for side in ("left", "right")}
    print(f"aerial case 2: shoulder yaw limits active (longest) {spans}; other joint limits active: "
          f"{sorted(n for n in L.tasks if n.endswith('_limit') and 'shoulder_yaw' not in n and L[n].active.any())}")
    assert all(v > 0.0 for v in spans.values()), spans
    truth = L.truth_joint_margins()  # on the servos: each shoulder yaw reaches its limit too
    reached = {side: float(truth[f"{side}_shoulder_yaw_limit"].min()) for side in ("left", "right")}
    print(f"aerial case 2: /truth shoulder yaws' closest approach to their safety thresholds (rad): {reached}")
    assert all(0.0 - AERIAL_SAFETY_TOL <= v < 0.01 for v in reached.values()), reached
    com, man = L["center_of_mass"], L["manipulability"]
    c, w = com.value[:, 0], man.value[:, 0]
    before, after = com.window(t0, hold), com.window(hold, t1)
    c_min = float(c[after].min())
    c_end, w_end = _final(c, com.t_s, t1).mean(), _final(w, man.t_s, t1).mean()
    print(f"aerial case 2: centre of mass {c[before][0] * 1000:.0f} -> {c[before][-1] * 1000:.0f} mm at the walls' "
          f"activation ({hold - t0:.1f} s) -> {c_min * 1000:.0f} mm at its lowest ({com.t_s[after][np.argmin(c[after])] - t0:.1f} s) "
          f"-> {c_end * 1000:.0f} mm; manipulability {w[before][0]:.4f} -> {w[after][0]:.4f} at the activation "
          f"(lowest before it {w[before].min():.4f}), highest after {w[after].max():.4f} -> {w_end:.4f} "
          f"(last 2 s spread {np.ptp(_final(w, man.t_s, t1)):.1e})")
    assert c[before][-1] < c[before][0]  # decreases until the walls activate
    assert c_end > c_min + 0.005  # then rises, the walls holding
    assert w[after][0] > w[before][0]  # increases until the activation
    assert w_end < w[after][0]  # then falls
    assert np.ptp(_final(w, man.t_s, t1)) < 0.1 * abs(w_end)  # and converges


def test_aerial_case2_figures(aerial2: Run, tmp_path: Path) -> None:
    pngs = plot_figures(aerial2, tmp_path)
    kinds = figure_kinds(pngs, aerial2.log_path.stem)
    assert {"ee_paths", "joints", "set_tasks", "optimization", "pose_errors"} <= kinds, kinds


# --------------------------------------------------------------------------- Movo, section 7.1
def test_movo_case1(movo1: Run, tmp_path: Path) -> None:
    assert movo1.proc.returncode == 0, movo1.explain()
    assert_completed(movo1)
    margins = assert_safety_never_passed(movo1, MOVO_SAFETY_TOL)
    L = movo1.log
    t0, t1 = _execute(movo1)
    g = L["global_pose"].error_norm
    r = L["relative_pose"].error_norm
    t = L["global_pose"].t_s
    end_active = sorted(s.name for s in L.safety() if s.active[-1])
    print(f"movo case 1: global pose error {g[0]:.3f} -> {g[-1]:.2e}, relative pose error max {r.max():.2e}, "
          f"final {r[-1]:.2e}; safety tasks active at the end: {end_active}; smallest margin {min(margins.values()):.4f}")
    assert g[0] > 1.0  # a constant target far away (section 7: not a smooth trajectory)
    assert _final(g, t, t1, 10.0).max() < 1e-3
    assert r.max() < 0.01 and _final(r, t, t1, 10.0).max() < 1e-4
    assert len(end_active) >= 3, end_active  # the unnatural posture of Fig. 8a (four in Fig. 7)
    # as in Fig. 7, the wall in the x direction of the left arm base frame is among them
    assert any(n.startswith("wall_left_x_") for n in end_active), end_active
    # measured: right_joint_2_limit, wall_left_x_max, wall_right_x_max (the paper: right joints 2
    # and 4, right z wall, left x wall); each activated once, never released
    for name in end_active:
        assert np.count_nonzero(np.diff(L[name].active.astype(int)) != 0) <= 2, name
    for name in end_active:  # stuck at their safety thresholds
        assert abs(margins[name]) < 1e-3 and abs(L.margin(name)[-1]) < 1e-3, name
    kinds = figure_kinds(plot_figures(movo1, tmp_path), movo1.log_path.stem)
    assert {"joints", "set_tasks", "pose_errors"} <= kinds, kinds


# --------------------------------------------------------------------------- Movo, section 7.2
def test_movo_case2(movo2: Run, movo1: Run, tmp_path: Path) -> None:
    assert movo2.proc.returncode == 0, movo2.explain()
    assert_completed(movo2)
    assert_safety_never_passed(movo2, MOVO_SAFETY_TOL)
    L = movo2.log
    t0, t1 = _execute(movo2)
    t = L["base_optimization"].t_s
    o = L["base_optimization"].error_norm
    g = L["global_pose"].error_norm
    end_active = sorted(s.name for s in L.safety() if s.active[-1])
    walls_active = [n for n in end_active if n.startswith("wall_")]
    case1_active = sorted(s.name for s in movo1.log.safety() if s.active[-1])
    print(f"movo case 2: base optimization error {o.max():.3f} -> {o[-1]:.2e}; global pose error -> {g[-1]:.2e}; "
          f"safety tasks active at the end: {end_active} (case 1: {case1_active})")
    assert _final(o, t, t1, 10.0).max() < 1e-3
    assert _final(g, t, t1, 10.0).max() < 1e-3
    # the base optimization moves the base behind the tray: no wall is active at the end (in case
    # 1 two walls are), and fewer safety tasks are active than in case 1
    assert not walls_active
    assert len(end_active) < len(case1_active)
    # as the paper (Fig. 10): *every* safety task is inactive at the end, a natural posture
    # (measured: right_joint_2_limit is held from 3.5 s to 7.0 s, then released by the paper's rule)
    assert end_active == [], end_active
    assert any(L.longest_active_span_s(s.name) > 0.5 for s in L.safety()), "no safety task activated"
    kinds = figure_kinds(plot_figures(movo2, tmp_path), movo2.log_path.stem)
    assert {"joints", "set_tasks", "optimization", "pose_errors"} <= kinds, kinds


def test_aerial_case1_timing(aerial1: Run) -> None:
    """The speed achieved in lockstep at --speed max, measured (printed, never asserted: the
    machine is shared); the simulated duration is asserted."""
    out = aerial1.proc.stdout
    line = next(x for x in out.splitlines() if x.startswith("steps:"))
    sim_s = float(line.split("simulated")[1].split("s in")[0])
    wall_s = float(line.split("s in")[1].split("s wall")[0])
    print(f"aerial case 1 at --speed {AERIAL_SPEED}: simulated {sim_s:.1f} s in {wall_s:.1f} s wall "
          f"(ratio {sim_s / wall_s:.2f}; real time would be {sim_s:.1f} s)")
    assert math.isfinite(sim_s) and sim_s > 30.0
