"""The companion end to end with the three real processes (issue 5, "What must be shown"):
a mission takes off, executes in OFFBOARD, lands and disarms, exits 0, and its log has every
topic; the estimator against ground truth; link loss, mocap loss and stale arms each trigger
their failsafe; a bad mission gets its clear error and nothing flies."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerial_interfaces.bus import Clock, Keys, PayloadError, open_session
from companion.events import EventCode
from companion.flightlog import read_log
from companion.flightlog.reader import _decode_chunk, _resync
from companion.flightlog.schemas import schema_for
from tests.support.processes import BIN, REPO, stop_session

from .stack import LossyRelay, Stack

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

DEMO = REPO / "missions" / "takeoff_arms_land.yaml"
SPEED = 1.0  # the free-running smoke test's pace: real time, as on a vehicle
TOPICS = ["/tasks", "/state/estimate", "/state/joints", "/setpoint/vehicle", "/setpoint/joints",
          "/mavlink/heartbeat", "/events", "/truth", "/tf", "/mission", "/summary"]


def events(log) -> list[str]:
    """The messages of ``/events`` (for people: assertions match the codes)."""
    return [m["message"] for m in log.topic("/events").messages]


def codes(log) -> list[str]:
    """The codes of ``/events``, in order (companion/events.py, docs/log-format.md)."""
    return [m["code"] for m in log.topic("/events").messages]


def phases(log) -> list[str]:
    return [c.removeprefix("phase.") for c in codes(log) if c.startswith("phase.")]


def assert_event_codes(log) -> None:
    """Every ``/events`` record of the flight has a code of :class:`EventCode` and matches the
    ``/events`` schema (the code's enum included)."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema_for("/events").schema)
    for m in log.topic("/events").messages:
        assert m.get("code") in set(EventCode), m
        validator.validate(m)


def run_companion(argv: list[str], timeout_s: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, cwd=REPO)


def assert_landed_disarmed(log) -> None:
    hb = log.topic("/mavlink/heartbeat").messages
    assert hb, "no heartbeat logged"
    assert hb[-1]["armed"] is False, hb[-1]
    assert any(m["mode"] == "AUTO.LAND" for m in hb), {m["mode"] for m in hb}


#: One control period (the missions' 100 Hz loop), the step of a lockstep companion's clock [sim s].
CONTROL_DT_S = 0.01


def test_demo_mission_end_to_end(tmp_path: Path) -> None:
    """The free-running smoke test (--no-lockstep: the simulator paced on the wall clock in real
    time, the companion keeping up as it can, as on a vehicle), flown once and judged in full.

    Free-running, a machine loaded enough to hold a process for 200 ms of wall time makes the arm
    states or the mocap stale, and the stack must then do what it does on a vehicle: hold, and
    resume once the data is fresh again. So the run either succeeds, or fails only because it
    raised such staleness failsafes, each of which it cleared (the mission flew every phase to
    its own landing). Any other outcome fails the test; the lockstep tests, where the machine's
    load changes nothing, require success."""
    log_path = tmp_path / "demo.mcap"
    proc = run_companion([str(BIN / "companion"), "sim", str(DEMO), "--no-lockstep", "--speed", str(SPEED),
                          "--log", str(log_path), "--no-live"])
    assert "Traceback" not in proc.stderr
    if proc.returncode != 0:
        log = read_log(log_path)
        kinds = failsafe_kinds(log)
        cleared = [m["message"] for m in log.topic("/events").messages
                   if m["code"] in (EventCode.HOLD_CLEARED, EventCode.OFFBOARD_RETAKEN)]
        print(f"\nfree-running on a loaded machine: staleness failsafes {kinds}, {len(cleared)} cleared")
        assert proc.returncode == 1 and kinds and set(kinds) <= {"arms_stale", "mocap_lost"}, proc.stdout + proc.stderr
        assert len(cleared) == len(kinds), (kinds, cleared)
    assert "lockstep" not in proc.stdout.splitlines()[0], proc.stdout
    log = read_log(log_path)
    for topic in TOPICS:
        assert len(log.topic(topic)) > 0, f"{topic} missing from the log"
    assert phases(log) == ["preflight", "takeoff", "move_to_start", "execute", "hold", "land", "done"]
    modes = {m["mode"] for m in log.topic("/mavlink/heartbeat").messages}
    assert {"AUTO.TAKEOFF", "OFFBOARD", "AUTO.LAND"} <= modes, modes
    assert_landed_disarmed(log)
    summary = log.topic("/summary").messages[-1]
    assert summary["success"] is (proc.returncode == 0), summary
    # every per-step topic: one message per step, no sequence gaps
    seq = log.topic("/tasks").sequence
    assert seq == list(range(seq[0], seq[0] + len(seq)))
    # /tasks carries every task of the hierarchy with the documented fields
    first = log.topic("/tasks").messages[0]
    assert {t["name"] for t in first["tasks"]} >= {"left_ee_path", "left_shoulder_roll_limit"}
    assert set(first["tasks"][0]) >= {"name", "type", "role", "cooperation", "priority", "value", "desired", "error", "active"}
    # no NaN ever left the companion
    for topic in ("/setpoint/vehicle", "/setpoint/joints"):
        for m in log.topic(topic).messages:
            flat = np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in _numbers(m)])
            assert np.all(np.isfinite(flat))
    # the estimator against the simulator's ground truth, in flight
    est = log.topic("/state/estimate")
    truth = log.topic("/truth")
    te, tt = est.times_s, truth.times_s
    pe = np.array([m["position_ned"] for m in est.messages])
    pt = np.array([m["position_ned"] for m in truth.messages])
    airborne = pt[:, 2] < -0.5
    err = np.linalg.norm(np.stack([np.interp(tt, te, pe[:, i]) for i in range(3)], axis=1) - pt, axis=1)[airborne]
    rms, p99 = float(np.sqrt(np.mean(err**2))), float(np.percentile(err, 99))
    print(f"\nestimate vs ground truth in flight: RMS {rms * 1000:.1f} mm, p99 {p99 * 1000:.1f} mm, max {err.max() * 1000:.1f} mm "
          f"over {err.size} samples")
    assert rms < 0.03 and p99 < 0.08


def _numbers(m: dict) -> list:
    out = []
    for v in m.values():
        if isinstance(v, dict):
            out.extend(_numbers(v))
        elif isinstance(v, list | float | int) and not isinstance(v, bool):
            out.append(v)
    return out


def test_mocap_loss_fails_safe(tmp_path: Path) -> None:
    """3 s without motion capture in the execute phase (lockstep, --speed max): hold, then land;
    the run fails, with mocap_lost as its one failsafe."""
    log_path = tmp_path / "mocap.mcap"
    proc = run_companion([str(BIN / "companion"), "sim", str(DEMO), "--speed", "max", "--log", str(log_path),
                          "--no-live", "--sim-arg=--mocap-blackout=12:3"])
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    log = read_log(log_path)
    assert EventCode.FAILSAFE_MOCAP_LOST in codes(log), events(log)
    assert failsafe_kinds(log) == ["mocap_lost"], events(log)
    assert "failsafe_land" in phases(log)
    assert_landed_disarmed(log)
    assert "mocap_lost" in proc.stdout
    # The hold request (AUTO.LOITER, confirmed by a 1 Hz heartbeat) does not stop the loop: the
    # frozen arms are commanded at every tick all through the hold (in lockstep a loop step that
    # waited would show as a gap of more than one control period, however long it took).
    ev = log.topic("/events")
    t_hold = next(t for t, m in zip(ev.times_s, ev.messages, strict=True) if m["code"] == EventCode.HOLD_STARTED)
    t_held = next(t for t, m in zip(ev.times_s, ev.messages, strict=True) if m["code"] == EventCode.HOLD_CONFIRMED)
    t_land = next(t for t, m in zip(ev.times_s, ev.messages, strict=True)
                  if m["code"] == EventCode.PHASE_FAILSAFE_LAND)
    sp = log.topic("/setpoint/joints").times_s
    during = sp[(sp >= t_hold) & (sp <= t_land)]
    assert t_hold < t_held < t_land and during.size > 50, (t_hold, t_held, t_land, during.size)
    assert float(np.max(np.diff(during))) <= CONTROL_DT_S + 1e-6, float(np.max(np.diff(during)))
    # the blackout starts at 12 s (stamps >= 12 s are lost; the last sample, stamped 11.99 s, comes
    # 5 ms later): mocap_lost when its age passes the estimator's timeout, in sim time
    t_lost = next(t for t, m in zip(ev.times_s, ev.messages, strict=True)
                  if m["code"] == EventCode.FAILSAFE_MOCAP_LOST)
    print(f"\nmocap blackout 12-15 s: failsafe mocap_lost at {t_lost:.3f} s, hold at {t_hold:.3f} s, "
          f"AUTO.LOITER confirmed at {t_held:.3f} s, failsafe_land at {t_land:.3f} s; "
          f"{during.size} joint setpoints in between, largest gap {np.max(np.diff(during)) * 1000:.3f} ms")
    assert 12.0 < t_lost < 13.0, t_lost


def failsafe_kinds(log) -> list[str]:
    """The failsafes the supervisor raised, in order (codes ``failsafe.<kind>``; not the hold,
    landing or OFFBOARD events that answered them)."""
    return [c.removeprefix("failsafe.") for c in codes(log) if c.startswith("failsafe.")]


def test_stale_arms_fail_safe(tmp_path: Path) -> None:
    """The arm emulator dies (SIGKILL) mid-flight: the simulation leaves it behind at once (its
    liveliness token is gone) and goes on; the arms' states go stale, the companion holds then
    lands (exit 1), and arms_stale is its one failsafe."""
    stack = Stack(tmp_path)
    log_path = tmp_path / "arms.mcap"
    try:
        stack.start_arms()
        stack.start_sim()
        comp = subprocess.Popen(stack.companion_argv(DEMO, log_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
        # wait for the execute phase in the log being written, then kill the emulator
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _in_phase(log_path, "execute"):
            time.sleep(0.2)
        assert _in_phase(log_path, "execute"), "the mission never reached execute"
        stop_session(stack.arms, 9)
        out, err = comp.communicate(timeout=240)
        assert comp.returncode == 1, out + err
        assert "Traceback" not in err
        log = read_log(log_path)
        assert EventCode.FAILSAFE_ARMS_STALE in codes(log), events(log)
        assert failsafe_kinds(log) == ["arms_stale"], events(log)
        assert_landed_disarmed(log)
    finally:
        stack.close()


def test_link_loss_fails_safe(tmp_path: Path) -> None:
    """A MAVLink blackout of 4 s of sim time in execute (lockstep, --speed max; the relay drops
    everything both ways, so each side stops waiting for the other's frames after the 50 ms wall
    grace and the simulation goes on): link loss declared 1.5 s of sim time after the last
    heartbeat that came through, the link_lost failsafe runs, the vehicle lands."""
    stack = Stack(tmp_path)
    log_path = tmp_path / "link.mcap"
    relay = LossyRelay(stack.api_remote)
    session = None
    try:
        stack.start_arms()
        stack.start_sim(remote_port=relay.vehicle_port)
        clock, keys = Clock(), Keys(stack.namespace)
        session = open_session(connect=[stack.endpoint])

        def on_clock(sample: Any) -> None:
            try:
                clock.on_clock_sample(sample.payload.to_bytes(), keys.clock)
            except PayloadError:
                pass

        session.declare_subscriber(keys.clock, on_clock)
        comp = subprocess.Popen(stack.companion_argv(DEMO, log_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _in_phase(log_path, "execute"):
            time.sleep(0.2)
        assert _in_phase(log_path, "execute")
        relay.blackout = True
        t_black0 = clock.now()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and clock.now() - t_black0 < 4.0:
            time.sleep(0.01)
        relay.blackout = False
        t_black1 = clock.now()
        assert t_black1 - t_black0 >= 4.0, (t_black0, t_black1)
        out, err = comp.communicate(timeout=240)
        assert comp.returncode == 1, out + err
        log = read_log(log_path)
        ev = log.topic("/events")
        evs = list(zip(ev.times_s, ev.messages, strict=True))
        t_ll = next(t for t, m in evs if m["code"] == EventCode.LINK_LOST and t >= t_black0)
        t_fs = next(t for t, m in evs if m["code"] == EventCode.FAILSAFE_LINK_LOST and t >= t_black0)
        print(f"\nblackout {t_black0:.2f}-{t_black1:.2f} s (sim): link_lost {t_ll - t_black0:.2f} s after its start, "
              f"failsafe at {t_fs:.2f} s; relay: forwarded {relay.forwarded}, dropped {relay.dropped}")
        # the last heartbeat through came at most 1 s (its period) before the blackout; the link
        # is lost 1.5 s of sim time after it (0.1 s of slack for the test's view of the clock)
        assert 0.5 - 0.1 <= t_ll - t_black0 <= 1.5 + 0.1, (t_ll, t_black0)
        assert t_ll <= t_fs <= t_ll + 3 * CONTROL_DT_S + 1e-6, (t_ll, t_fs)
        assert failsafe_kinds(log) == ["link_lost"], [m["message"] for _, m in evs]
        assert_landed_disarmed(log)
    finally:
        if session is not None:
            session.close()
        relay.close()
        stack.close()


def _in_phase(log_path: Path, phase: str) -> bool:
    """Whether the log being written has reached ``phase``: its chunks are decompressed and the
    raw message bytes searched for the phase event's code, nothing decoded. (``read_log`` of the whole
    growing log, every 0.25 s, held this process's GIL ~0.45 s a call and starved the tests'
    UDP relay thread beside it: datagrams seconds late, a link lost that no test had cut.)"""
    if not log_path.exists() or log_path.stat().st_size < 1000:
        return False
    data = log_path.read_bytes()
    want = f'"code":"{EventCode(f"phase.{phase}")}"'.encode()
    pos = _resync(data, 0)
    while pos is not None:
        got = _decode_chunk(data, pos)
        if got is None:
            pos = _resync(data, pos + 1)
            continue
        records, end = got
        for r in records:
            raw = getattr(r, "data", None)
            if raw is None:
                continue
            if bytes(raw).find(want) >= 0:
                return True
        pos = _resync(data, end)
    return False


def test_bad_mission_is_refused_and_nothing_flies(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(DEMO.read_text().replace("altitude_m: 1.5", "altitude_m: -1.5"))
    proc = run_companion([str(BIN / "companion"), "sim", str(bad), "--no-live", "--log", str(tmp_path / "x.mcap")], timeout_s=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert f"{bad}:" in proc.stderr and "altitude_m" in proc.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_lockstep_at_speed_10_flies_without_starving_the_loop(tmp_path: Path) -> None:
    """`companion sim --speed 10` (lockstep, the default): on this 2-core machine the stack cannot
    run 10x (it needs ~3 cores); the simulation waits for the companion and the emulator, so 10 is
    an upper bound: the mission succeeds with no failsafe, every control step one 10 ms tick after
    the one before, and the simulation ran as fast as the peers allowed (printed)."""
    log_path = tmp_path / "lockstep.mcap"
    proc = run_companion([str(BIN / "companion"), "sim", str(DEMO), "--speed", "10", "--log",
                          str(log_path), "--no-live"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "lockstep" in proc.stdout
    log = read_log(log_path)
    assert not failsafe_kinds(log), events(log)
    assert phases(log) == ["preflight", "takeoff", "move_to_start", "execute", "hold", "land", "done"]
    assert_event_codes(log)
    assert_landed_disarmed(log)
    steps = np.array([m["t"] for m in log.topic("/tasks").messages])
    np.testing.assert_allclose(np.diff(steps), CONTROL_DT_S, atol=1e-6)
    summary = next(line for line in proc.stdout.splitlines() if line.startswith("steps:"))
    assert "deadline misses 0" in summary, summary
    print(f"\n--speed 10 (lockstep): {summary}")


#: vehicle-sim --estimator-ready-s of the boot test [sim s]
ESTIMATOR_READY_S = 3.0


def test_a_vehicle_just_booted_is_armed_once_its_pre_arm_checks_pass(tmp_path: Path) -> None:
    """The companion is up before the simulator (lockstep, --speed max): the simulator, told to
    expect it (--lockstep-peers), waits at t = 0 for its ack; the companion, which waits for a
    vehicle before its loop starts, takes the ticks from the first one. The vehicle's estimator
    takes 3 s to align (--estimator-ready-s 3, a PX4 whose EKF2 is slow to start): the companion
    is ready to arm before that, when PX4 (and vehicle-sim) refuse to arm ("Preflight Fail: ekf2
    not ready"). It waits for the pre-arm bit of
    SYS_STATUS (MAVSDK's health.is_armable), then arms: no refusal, it takes off and flies on in
    OFFBOARD (where the test ends it), commanding the arms at every tick all through the OFFBOARD
    request (a blocking request left 141 ms of sim time without joint setpoints here, 1.1 s in the
    demo at 1x): the largest /setpoint/joints gap is one control period."""
    stack = Stack(tmp_path, sim_args=[f"--estimator-ready-s={ESTIMATOR_READY_S:g}"])
    log_path = tmp_path / "boot.mcap"
    comp = None
    try:
        stack.start_arms()
        comp = subprocess.Popen(stack.companion_argv(DEMO, log_path), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=REPO)
        time.sleep(3.0)  # the companion waits for a vehicle heartbeat
        assert comp.poll() is None, comp.communicate()
        stack.start_sim()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _in_phase(log_path, "move_to_start") and comp.poll() is None:
            time.sleep(0.25)  # armed, took off and in OFFBOARD: what this test is about is done
        assert comp.poll() is None, comp.communicate()
    finally:
        if comp is not None and comp.poll() is None:
            comp.kill()  # the log survives (tests/reliability/test_durability.py)
            comp.wait(timeout=10)
        stack.close()
    log = read_log(log_path)
    ev = log.topic("/events")
    evs = list(zip(ev.times_s, ev.messages, strict=True))
    # in lockstep from its first step (it waited for the vehicle, then took the simulator's ticks)
    steps = np.array([m["t"] for m in log.topic("/tasks").messages])
    np.testing.assert_allclose(np.diff(steps), CONTROL_DT_S, atol=1e-9)
    waiting = [t for t, m in evs if m["code"] == EventCode.VEHICLE_PREARM_WAITING]
    passed = [(t, m["message"]) for t, m in evs if m["code"] == EventCode.VEHICLE_PREARM_PASSED]
    # PX4's own words, in the STATUSTEXT the event carries
    armed = next(t for t, m in evs
                 if m["code"] == EventCode.AUTOPILOT_STATUSTEXT and "Armed by external command" in m["message"])
    print(f"\nheard at sim {waiting[0] if waiting else float('nan'):.2f} s; {passed[0][1] if passed else 'no wait'}; "
          f"armed at {armed:.2f} s")
    assert waiting and passed and waiting[0] < ESTIMATOR_READY_S <= passed[0][0] <= armed, evs[:12]
    # the pre-arm bit comes with the first SYS_STATUS (1 Hz) after the estimator is ready
    assert ESTIMATOR_READY_S <= armed <= ESTIMATOR_READY_S + 1.1, armed
    assert not any("Arming denied" in m["message"] or "Preflight Fail" in m["message"] for _, m in evs)
    t_off = next(t for t, m in evs if m["code"] == EventCode.OFFBOARD_ENTERED)
    sp = log.topic("/setpoint/joints").times_s
    around = sp[(sp >= armed) & (sp <= t_off + 0.5)]
    assert around.size > 100, around.size
    gap = float(np.max(np.diff(around)))
    print(f"largest /setpoint/joints gap from arming to OFFBOARD: {gap * 1000:.3f} ms of sim time")
    assert gap <= CONTROL_DT_S + 1e-6, gap
