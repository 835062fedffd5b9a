"""Faults survived (issue 7), end to end with the three real processes (arms-emulator,
vehicle-sim, `companion run`/`companion sim`), each outcome asserted and its times measured:

* the companion killed with SIGKILL mid-flight: the simulator's own offboard-loss failsafe holds
  (COM_OF_LOSS_T after the last setpoint) and then lands (COM_FAIL_ACT_T later, COM_OBL_RC_ACT = 4)
  as PX4 would, watched on the GCS link by a pymavlink listener of the test; a restarted
  companion without --resume sees the armed vehicle and refuses (exit 1, nothing that flies or
  changes the mode is sent: every frame it sends is decoded by the relay); with --resume it
  takes control (OFFBOARD);
* the MAVLink link through a lossy relay: 20 % loss in execute (the mission goes on), a 3 s
  blackout in hold (link_lost within the link timeout, arms frozen, hold, land after 2 s without
  recovery, link_regained when it returns); in the same flight 0.3 s motion-capture dropouts
  (the estimate coasts, degraded, no failsafe);
* one servo sticks in execute: arms_diverging within 200 ms of the joint being unable to follow
  (plus the supervisor's confirmation step and the state period), hold, land.

The 3 s mocap blackout, the killed arm emulator and a 4 s link blackout are in tests/e2e.
"""

from __future__ import annotations

import json
import math
import signal
import socket
import struct
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav2

from aerial_interfaces.bus import Clock, Keys, PayloadError, open_session
from aerial_interfaces.px4_modes import mode_name
from companion.events import EventCode
from companion.flightlog import read_log
from tests.e2e.stack import LossyRelay, Stack
from tests.e2e.test_companion_e2e import _in_phase, assert_landed_disarmed, codes, events, phases
from tests.support.ports import free_port
from tests.support.processes import REPO

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

DEMO = REPO / "missions" / "takeoff_arms_land.yaml"
CONTROL_DT_S = 0.01
LINK_TIMEOUT_S = 1.5  # companion's link timeout (sim s in lockstep), AerialOptions.link_timeout_s
RECOVER_TIMEOUT_S = 2.0  # supervisor: hold this long (sim s), then land
DIVERGENCE_RAD = 0.15  # ArmClient.divergence_threshold_rad
DIVERGENCE_TIME_S = 0.2  # ArmClient.divergence_time_s

#: Commands that fly the vehicle or change its mode (MAV_CMD numbers).
FLYING_COMMANDS = {176: "DO_SET_MODE", 400: "COMPONENT_ARM_DISARM", 21: "NAV_LAND", 22: "NAV_TAKEOFF",
                   20: "NAV_RETURN_TO_LAUNCH", 300: "MISSION_START", 92: "NAV_GUIDED_ENABLE", 17: "NAV_LOITER_UNLIM"}
FLYING_MESSAGES = {"SET_MODE", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
                   "SET_ATTITUDE_TARGET", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE", "MISSION_ITEM_INT"}


def wait_until(pred, timeout_s: float, what: str, interval_s: float = 0.05) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(interval_s)
    assert pred(), f"timed out after {timeout_s:.0f} s waiting for {what}"


def wait_phase(log_path: Path, phase: str, proc: subprocess.Popen[Any] | None = None, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not _in_phase(log_path, phase):
        assert proc is None or proc.poll() is None, f"the companion exited ({proc.returncode}) before {phase}"
        time.sleep(0.25)
    assert _in_phase(log_path, phase), f"the mission never reached {phase}"


class RecordingRelay(LossyRelay):
    """The lossy relay, also decoding every frame the companion sends (tagged with ``tag``)."""

    def __init__(self, companion_port: int, **kw: Any) -> None:
        self.tag = ""
        self.sent: list[tuple[str, float, str, int | None]] = []  # (tag, wall s, type, command)
        self._parser = mav2.MAVLink(None)
        self._parser.robust_parsing = True
        super().__init__(companion_port, **kw)

    def on_companion_datagram(self, data: bytes) -> None:
        now = time.monotonic()
        for m in self._parser.parse_buffer(data) or []:
            self.sent.append((self.tag, now, m.get_type(), getattr(m, "command", None)))

    def frames(self, tag: str) -> list[tuple[str, float, str, int | None]]:
        return [f for f in self.sent if f[0] == tag]


class GcsListener:
    """A ground station of the test on the simulator's GCS link (pymavlink): heartbeats (mode,
    armed), EXTENDED_SYS_STATE (landed state), STATUSTEXT, each stamped with the sim time of the
    newest ``time_boot_ms`` received (sim milliseconds) and the wall time; PARAM_SET."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        self.t_sim = math.nan
        self.clock: list[tuple[float, float]] = []  # (wall s, sim s)
        self.modes: list[tuple[float, float, str, bool]] = []  # changes: (sim s, wall s, mode, armed)
        self.texts: list[tuple[float, float, str]] = []
        self.landed: list[tuple[float, float, int]] = []  # changes of landed_state
        self.params: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None or m.get_srcSystem() != 1:
                continue
            now = time.monotonic()
            kind = m.get_type()
            if hasattr(m, "time_boot_ms"):
                self.t_sim = m.time_boot_ms / 1000.0
                self.clock.append((now, self.t_sim))
            if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                entry = (self.t_sim, now, mode_name(m.custom_mode), bool(m.base_mode & 128))
                if not self.modes or self.modes[-1][2:] != entry[2:]:
                    self.modes.append(entry)
            elif kind == "STATUSTEXT":
                self.texts.append((self.t_sim, now, m.text))
            elif kind == "EXTENDED_SYS_STATE":
                if not self.landed or self.landed[-1][2] != m.landed_state:
                    self.landed.append((self.t_sim, now, m.landed_state))
            elif kind == "PARAM_VALUE":
                self.params[m.param_id] = m.param_value

    @property
    def mode(self) -> tuple[str, bool] | None:
        return self.modes[-1][2:] if self.modes else None

    def sim_at(self, wall_s: float) -> float:
        """Sim time at a wall time (interpolated between the stamped messages)."""
        c = np.array(self.clock)
        return float(np.interp(wall_s, c[:, 0], c[:, 1]))

    def text_time(self, text: str, after_wall_s: float = 0.0) -> float | None:
        for t, w, s in self.texts:
            if w >= after_wall_s and text in s:
                return t
        return None

    def set_param_int(self, name: str, value: int) -> None:
        as_float = struct.unpack("<f", struct.pack("<i", value))[0]  # PX4 sends INT32 bytewise
        self.params.pop(name, None)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            self.conn.mav.param_set_send(1, 1, name.encode(), as_float, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
            t_try = time.monotonic() + 1.0
            while time.monotonic() < t_try:
                if name in self.params:
                    got = struct.unpack("<i", struct.pack("<f", self.params[name]))[0]
                    assert got == value, f"{name}: the simulator answered {got}, asked {value}"
                    return
                time.sleep(0.02)
        raise AssertionError(f"PARAM_SET {name}: no PARAM_VALUE from the simulator")

    def set_param_float(self, name: str, value: float) -> None:
        self.params.pop(name, None)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            self.conn.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            t_try = time.monotonic() + 1.0
            while time.monotonic() < t_try:
                if name in self.params:
                    np.testing.assert_allclose(self.params[name], value, rtol=1e-6)
                    return
                time.sleep(0.02)
        raise AssertionError(f"PARAM_SET {name}: no PARAM_VALUE from the simulator")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.conn.close()


def popen(argv: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)


@contextmanager
def gcs_stack(tmp_path: Path, *, lockstep: bool = True) -> Iterator[tuple[Stack, RecordingRelay, GcsListener, list[subprocess.Popen[str]]]]:
    """arms-emulator and vehicle-sim (its API link through a RecordingRelay, its GCS link to a
    GcsListener that has heard it); the companions the test appends to the list are killed (after
    SIGCONT, should it have stopped one) when it ends, then the rest is closed. In lockstep (the
    default, see Stack.lockstep) a killed companion is left behind at once (its liveliness token
    goes with it), so the failsafe times in sim time are PX4's; free-running (``lockstep=False``)
    the simulator runs in real time (--speed 1) on the wall clock, whatever the companion does."""
    stack = Stack(tmp_path, lockstep=lockstep)
    relay = RecordingRelay(stack.api_remote)
    gcs_local, gcs_remote = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    gcs: GcsListener | None = None
    procs: list[subprocess.Popen[str]] = []
    try:
        stack.start_arms()
        stack.start_sim(relay.vehicle_port, gcs_ports=(gcs_local, gcs_remote))
        gcs = GcsListener(gcs_remote)
        wait_until(lambda: gcs.mode is not None, 60, "the simulator's heartbeat on the GCS link")
        yield stack, relay, gcs, procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.kill()
                p.wait(timeout=10)
        if gcs is not None:
            gcs.close()
        relay.close()
        stack.close()


# ---------------------------------------------------------------------------------------------
def test_companion_sigkill_sim_failsafe_restart_and_resume(tmp_path: Path) -> None:
    with gcs_stack(tmp_path) as (stack, relay, gcs, procs):
        # while the companion restarts the vehicle must keep holding: 5 = Hold (no timed action)
        gcs.set_param_int("COM_OBL_RC_ACT", 5)

        # --- A: fly, kill it with SIGKILL in execute
        log_a = tmp_path / "a.mcap"
        relay.tag = "A"
        a = popen(stack.companion_argv(DEMO, log_a))
        procs.append(a)
        wait_phase(log_a, "execute", a)
        time.sleep(1.0)
        assert gcs.mode == ("OFFBOARD", True), gcs.modes
        a.send_signal(signal.SIGKILL)
        a.wait(timeout=10)
        kill_wall = time.monotonic()
        relay.tag = "after-kill"
        wait_until(lambda: gcs.text_time("Offboard signal lost", kill_wall) is not None, 30,
                   "the simulator's offboard-loss failsafe")
        last_sp_a = max(w for tag, w, kind, _ in relay.frames("A") if kind == "SET_POSITION_TARGET_LOCAL_NED")
        hold_delay_a = gcs.text_time("Offboard signal lost", kill_wall) - gcs.sim_at(last_sp_a)
        wait_until(lambda: gcs.mode == ("AUTO.LOITER", True), 20, "AUTO.LOITER after the offboard loss")

        # --- B: restarted without --resume: sees the armed vehicle, refuses, changes nothing
        log_b = tmp_path / "b.mcap"
        relay.tag = "B"
        modes_before_b = len(gcs.modes)
        b = subprocess.run(stack.companion_argv(DEMO, log_b), capture_output=True, text=True, timeout=120, cwd=REPO)
        relay.tag = "between"
        assert b.returncode == 1, b.stdout + b.stderr
        assert "Traceback" not in b.stderr
        assert "already armed (AUTO.LOITER)" in b.stdout and "--resume" in b.stdout, b.stdout
        log = read_log(log_b)
        assert any(m["armed"] and m["mode"] == "AUTO.LOITER" for m in log.topic("/mavlink/heartbeat").messages)
        assert "takeoff" not in phases(log)
        sent_b = relay.frames("B")
        kinds_b = {k for _, _, k, _ in sent_b}
        # it heard the vehicle through the relay (its log has the heartbeats above); what it sent:
        assert not kinds_b & FLYING_MESSAGES, kinds_b & FLYING_MESSAGES
        commands_b = {c for _, _, k, c in sent_b if k in ("COMMAND_LONG", "COMMAND_INT")}
        assert not commands_b & set(FLYING_COMMANDS), {FLYING_COMMANDS[c] for c in commands_b & set(FLYING_COMMANDS)}
        assert gcs.modes[modes_before_b:] == [] and gcs.mode == ("AUTO.LOITER", True), gcs.modes

        # --- C: --resume takes control (OFFBOARD), then is killed too: hold, then land
        log_c = tmp_path / "c.mcap"
        relay.tag = "C"
        c = popen([*stack.companion_argv(DEMO, log_c), "--resume"])
        procs.append(c)
        wait_until(lambda: gcs.mode == ("OFFBOARD", True) or c.poll() is not None, 90, "OFFBOARD under --resume")
        assert c.poll() is None, c.communicate()
        assert gcs.mode == ("OFFBOARD", True)
        assert any(cmd == 176 for _, _, k, cmd in relay.frames("C") if k == "COMMAND_LONG")
        gcs.set_param_int("COM_OBL_RC_ACT", 4)  # Land
        gcs.set_param_float("COM_FAIL_ACT_T", 3.0)
        time.sleep(1.0)
        assert c.poll() is None, c.communicate()
        c.send_signal(signal.SIGKILL)
        c.wait(timeout=10)
        kill_c = time.monotonic()
        relay.tag = "after-kill-c"
        wait_until(lambda: gcs.mode == ("AUTO.LAND", False) or (gcs.mode is not None and not gcs.mode[1]), 90,
                   "landing and disarming by the simulator's failsafe")
        t_lost = gcs.text_time("Offboard signal lost", kill_c)
        t_land = gcs.text_time("Failsafe: Land", kill_c)
        last_sp_c = max(w for tag, w, kind, _ in relay.frames("C") if kind == "SET_POSITION_TARGET_LOCAL_NED")
        t_ground = next(t for t, w, s in gcs.landed if w >= kill_c and s == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND)
        t_disarm = next(t for t, w, mode, armed in gcs.modes if w >= kill_c and not armed)
        assert t_lost is not None and t_land is not None, gcs.texts
        hold_delay_c = t_lost - gcs.sim_at(last_sp_c)
        land_delay = t_land - t_lost
        modes_after = [m for t, w, m, armed in gcs.modes if w >= kill_c]
        print(f"\nSIGKILL A: offboard-loss hold {hold_delay_a:.2f} s after its last setpoint (COM_OF_LOSS_T 1 s); "
              f"B refused in {b.stdout.strip().splitlines()[0][:90]!r}, sent {sorted(kinds_b)}; "
              f"C (--resume) in OFFBOARD, SIGKILL: hold {hold_delay_c:.2f} s after the last setpoint, "
              f"land {land_delay:.2f} s later (COM_FAIL_ACT_T 3 s), on the ground {t_ground - t_land:.2f} s and "
              f"disarmed {t_disarm - t_land:.2f} s after the land (sim s); modes {modes_after}")
        for d in (hold_delay_a, hold_delay_c):
            assert 0.9 <= d <= 1.6, d  # COM_OF_LOSS_T = 1 s, resolution of the sim stamps ~0.07 s
        assert 2.9 <= land_delay <= 3.3, land_delay
        assert modes_after[:2] == ["AUTO.LOITER", "AUTO.LAND"], modes_after
        assert t_lost < t_land < t_ground < t_disarm
        log = read_log(log_c)
        assert EventCode.VEHICLE_RESUME_TAKEOVER in codes(log), events(log)
        assert "takeoff" not in phases(log)


# ---------------------------------------------------------------------------------------------
def test_link_loss_and_short_mocap_dropouts(tmp_path: Path) -> None:
    """In lockstep (--speed max): 20 % MAVLink loss through execute, 0.3 s mocap dropouts, then a
    blackout of 4 s of sim time in hold. Each side of the link waits for a frame the other
    announced for at most the 50 ms grace, so lost frames slow the simulation down and change
    nothing else."""
    _link_flight(tmp_path)


def _link_flight(tmp_path: Path) -> None:
    mission = tmp_path / "long_hold.yaml"
    text = DEMO.read_text()
    assert "{type: hold, duration_s: 3}" in text
    mission.write_text(text.replace("{type: hold, duration_s: 3}", "{type: hold, duration_s: 12}"))
    blackouts = [16.0 + 1.5 * i for i in range(8)]  # 0.3 s mocap dropouts every 1.5 s of sim time
    stack = Stack(tmp_path, sim_args=[f"--mocap-blackout={t}:0.3" for t in blackouts])
    relay = LossyRelay(stack.api_remote, seed=7)
    # The 20 % loss takes every datagram but the vehicle's 1 Hz heartbeats: one lost heartbeat is
    # a 2 s silence, past the 1.5 s link timeout, and three in a row (0.8 % a second) land the
    # vehicle before the blackout this flight is for (seen in a fresh clone). The heartbeat
    # silences themselves are the blackout's case, below, and tests/e2e's.
    relay.spare_heartbeats = True
    log_path = tmp_path / "link.mcap"
    session = None
    comp: subprocess.Popen[str] | None = None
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
        comp = popen(stack.companion_argv(mission, log_path))
        wait_phase(log_path, "execute", comp)
        fwd0, drop0 = relay.forwarded, relay.dropped
        relay.loss = 0.2
        t_loss0 = clock.now()
        wait_phase(log_path, "hold", comp)
        relay.loss = 0.0
        t_loss1 = clock.now()
        lossy = (relay.forwarded - fwd0, relay.dropped - drop0)
        wait_until(lambda: clock.now() - t_loss1 >= 0.5, 30, "0.5 s of sim time in hold")
        t_black0 = clock.now()
        relay.blackout = True
        # 4 s of sim time: link loss (1.5 s), then 2 s of hold before the landing
        wait_until(lambda: clock.now() - t_black0 >= 4.0, 60, "4 s of sim time in the blackout")
        relay.blackout = False
        t_black1 = clock.now()
        out, err = comp.communicate(timeout=240)
        assert comp.returncode == 1, out + err
        assert "Traceback" not in err
        log = read_log(log_path)
        ev = log.topic("/events")
        evs = list(zip(ev.times_s, ev.messages, strict=True))

        # 20 % loss through execute: the mission goes on (no landing, execute completed, tracking held)
        lost_frac = lossy[1] / max(1, sum(lossy))
        link_lost_in_loss = [t for t, m in evs if m["code"] == EventCode.LINK_LOST and t_loss0 <= t <= t_loss1]
        # heartbeat silences longer than the link timeout, in sim time, as the companion heard them
        hb_t = log.topic("/mavlink/heartbeat").times_s
        silences = int(np.sum((np.diff(hb_t) > LINK_TIMEOUT_S) & (hb_t[:-1] >= t_loss0 - LINK_TIMEOUT_S) & (hb_t[:-1] <= t_loss1)))
        assert 0.15 < lost_frac < 0.25, lossy
        ph = phases(log)
        assert ph.index("execute") < ph.index("hold") < ph.index("failsafe_land"), ph
        assert not any(m["code"] == EventCode.PHASE_FAILSAFE_LAND for t, m in evs if t < t_black0)
        tasks = log.topic("/tasks")
        t_exec = next(t for t, m in evs if m["code"] == EventCode.PHASE_EXECUTE)
        t_hold = next(t for t, m in evs if m["code"] == EventCode.PHASE_HOLD)
        err_norm = np.array([np.linalg.norm(next(x["error"] for x in m["tasks"] if x["name"] == "left_ee_path"))
                             for m in tasks.messages])
        tt = tasks.times_s
        in_exec = (tt > t_exec + 0.5) & (tt < t_hold)
        assert in_exec.sum() > 100
        assert err_norm[in_exec].max() < 0.05, err_norm[in_exec].max()

        # 0.3 s mocap dropouts in execute: degraded (coasting), no mocap failsafe
        est = log.topic("/state/estimate")
        te = est.times_s
        degraded = np.array([bool(m["degraded"]) for m in est.messages])
        in_exec_drops = [t for t in blackouts if t_exec <= t and t + 0.3 <= t_hold]
        assert in_exec_drops, (blackouts, t_exec, t_hold)
        coasted, recovered_fast = [], []
        for t0 in in_exec_drops:
            during = (te > t0 + 0.15) & (te < t0 + 0.3)
            soon = (te > t0 + 0.6) & (te < t0 + 0.9)
            before_next = (te > t0 + 0.6) & (te < t0 + 1.45)  # the next dropout starts at t0 + 1.5
            assert during.any() and soon.any(), (t0, te[(te > t0) & (te < t0 + 1.0)])
            near = [(round(t, 3), m["message"]) for t, m in evs if t0 - 0.2 <= t <= t0 + 1.5]
            assert degraded[during].any(), f"no coasting in the dropout at {t0} s; events {near}"
            assert not degraded[before_next].all(), f"still degraded after the dropout at {t0} s; events {near}"
            coasted.append(t0)
            recovered_fast += [t0] if not degraded[soon].all() else []
        assert coasted == in_exec_drops, (in_exec_drops, coasted)
        # recovered within 0.3-0.6 s of mocap returning (0.1 s latency + degraded_after_s) in
        # most: the 20 % MAVLink loss of this flight also takes IMU and attitude frames, and
        # which ones it takes depends on how the relay interleaves the two directions (wall time)
        assert len(recovered_fast) * 2 >= len(coasted), (coasted, recovered_fast)
        mocap_lost = {EventCode.ESTIMATION_MOCAP_LOST, EventCode.FAILSAFE_MOCAP_LOST}
        assert not any(m["code"] in mocap_lost for _, m in evs), [m["message"] for _, m in evs if "mocap" in m["message"]]

        # 3 s blackout: link_lost within the timeout, failsafe, frozen arms, land after 2 s, regained
        t_ll = next(t for t, m in evs if m["code"] == EventCode.LINK_LOST and t >= t_black0)
        t_fs = next(t for t, m in evs if m["code"] == EventCode.FAILSAFE_LINK_LOST and t >= t_black0)
        t_fl = next(t for t, m in evs if m["code"] == EventCode.PHASE_FAILSAFE_LAND and t >= t_black0)
        t_rg = next(t for t, m in evs if m["code"] == EventCode.LINK_REGAINED and t >= t_black0)
        detect_s = t_ll - t_black0
        sp = log.topic("/setpoint/joints")
        ts = sp.times_s
        frozen = (ts > t_fs) & (ts < t_black1)
        q = np.array([m["left"]["position"] + m["right"]["position"] for m in sp.messages])
        print(f"\n20 % loss in execute: {lossy[1]} of {sum(lossy)} datagrams dropped ({lost_frac:.1%}), "
              f"link_lost events {len(link_lost_in_loss)} (heartbeat silences over {LINK_TIMEOUT_S} s as "
              f"heard {silences}), execute completed, left_ee_path max error "
              f"{err_norm[in_exec].max() * 1000:.1f} mm; mocap dropouts of 0.3 s in execute: {len(coasted)} of "
              f"{len(in_exec_drops)} seen coasting ({len(recovered_fast)} clear within 0.6 s of its end), no mocap failsafe; 3 s blackout: link_lost {detect_s:.2f} s "
              f"after its start (timeout {LINK_TIMEOUT_S} s after the last heartbeat), failsafe_land {t_fl - t_fs:.2f} s after the "
              f"failsafe, link_regained {t_rg - t_black1:+.2f} s from the blackout end, arms frozen over "
              f"{frozen.sum()} joint setpoints")
        # at 20 % loss two heartbeats in a row are lost about once in 25 s: each link_lost answers a
        # silence the relay made (never more; fewer if the simulation ran slower than real time)
        assert len(link_lost_in_loss) <= silences, (link_lost_in_loss, silences)
        # the last heartbeat through came at most 1 s (its period) before the blackout (0.1 s of
        # slack for the test's view of the clock)
        assert LINK_TIMEOUT_S - 1.0 - 0.1 <= detect_s <= LINK_TIMEOUT_S + 0.1, detect_s
        assert t_ll <= t_fs <= t_ll + 3 * CONTROL_DT_S + 1e-6
        assert frozen.sum() > 10
        np.testing.assert_array_equal(np.ptp(q[frozen], axis=0), np.zeros(8))
        np.testing.assert_allclose(t_fl - t_fs, RECOVER_TIMEOUT_S, atol=0.15)
        assert t_black1 - 0.1 <= t_rg <= t_black1 + 1.0 + 0.1, (t_rg, t_black1)  # the next heartbeat
        assert any(m["code"] == EventCode.FAILSAFE_LAND_CONFIRMED for t, m in evs if t >= t_rg)
        assert_landed_disarmed(log)
    finally:
        if comp is not None and comp.poll() is None:
            comp.kill()
            comp.wait(timeout=10)
        if session is not None:
            session.close()
        relay.close()
        stack.close()


# ---------------------------------------------------------------------------------------------
def test_stuck_servo_is_detected_and_fails_safe(tmp_path: Path) -> None:
    """The left elbow (left:3, which the demo's end-effector path moves by ~1.3 rad on its way
    out, over the first 3 s of execute) jams 12 s after the first lockstep tick, 1 s into execute
    (which starts at 10.97 s of sim time in every run: in lockstep the jam's time is sim time,
    counted from the first tick, whatever the start-up took); the failsafe event names its phase."""
    log_path = tmp_path / "stuck.mcap"
    mission = DEMO
    jam_s = 12.0
    stack = Stack(tmp_path,
                  arms_args=["--stuck-joint=left:3", f"--stuck-after-s={jam_s}"])
    try:
        stack.start_arms()
        stack.start_sim()
        proc = subprocess.run(stack.companion_argv(mission, log_path), capture_output=True, text=True, timeout=240, cwd=REPO)
    finally:
        stack.close()
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    log = read_log(log_path)
    ev = log.topic("/events")
    evs = list(zip(ev.times_s, ev.messages, strict=True))
    t_exec = next(t for t, m in evs if m["code"] == EventCode.PHASE_EXECUTE)
    # commanded (zero-order hold of /setpoint/joints) vs measured (/state/joints) elbow
    sp, st = log.topic("/setpoint/joints"), log.topic("/state/joints")
    ts = sp.times_s
    cmd = np.array([m["left"]["position"][3] for m in sp.messages])
    tm = st.times_s
    meas = np.array([m["left"]["position"][3] if m["left"]["position"] else np.nan for m in st.messages])
    idx = np.searchsorted(ts, tm, side="right") - 1
    ok = idx >= 0
    diff = np.abs(cmd[idx[ok]] - meas[ok])
    t_diff = tm[ok]
    i_fs = next(i for i, (t, m) in enumerate(evs) if m["code"] == EventCode.FAILSAFE_ARMS_DIVERGING)
    fs = evs[i_fs]
    t_fs = fs[0]
    # raised in execute: the last phase event before it
    assert [m["code"] for _, m in evs[:i_fs] if m["code"].startswith("phase.")][-1] == EventCode.PHASE_EXECUTE, fs
    assert "diverging joints [3]" in fs[1]["message"], fs  # the stuck elbow, named in the log (the detail)
    # the joint became unable to follow where the final run of |commanded - measured| >= the
    # divergence threshold before the failsafe began
    before = t_diff <= t_fs
    below = np.flatnonzero(before & (diff < DIVERGENCE_RAD))
    first = int(below[-1]) + 1 if below.size else 0
    t_exceed = float(t_diff[first])
    t_fl = next(t for t, m in evs if m["code"] == EventCode.PHASE_FAILSAFE_LAND)
    failsafes = [m["code"].removeprefix("failsafe.") for t, m in evs if m["code"].startswith("failsafe.")]
    print(f"\nstuck left elbow ({jam_s} s after the emulator's start; execute from {t_exec:.2f} s): commanded and measured first {DIVERGENCE_RAD} rad apart at {t_exceed:.3f} s, "
          f"arms_diverging at {t_fs:.3f} s ({(t_fs - t_exceed) * 1000:.0f} ms later; bound "
          f"{DIVERGENCE_TIME_S * 1000:.0f} ms + confirmation step + state period), failsafe_land "
          f"{t_fl - t_fs:.2f} s after; failsafes {failsafes}")
    # the log samples the arm states at the loop's rate, the ArmClient judges every state as it
    # arrives: on a starved machine the log may show the divergence a little after the failsafe
    # (seen once with two suites running at once: 9 ms after), never long after
    assert t_exceed < t_fs + 0.1, (t_exceed, t_fs)
    # 200 ms of divergence, then the supervisor's 2-step confirmation as the loop actually ran
    # (its step period is 10 ms, longer when a loaded machine makes it late), and one 10 ms
    # arm-state period between the joint falling behind and the state that shows it
    tt = log.topic("/timing").times_s
    near = tt[(tt > t_exceed + DIVERGENCE_TIME_S - 0.1) & (tt <= t_fs + 1e-6)]
    step_s = max(CONTROL_DT_S, float(np.max(np.diff(near)))) if near.size > 1 else CONTROL_DT_S
    bound_s = DIVERGENCE_TIME_S + 2 * step_s + 0.01 + 0.005
    print(f"detection bound as flown: {bound_s * 1000:.0f} ms (longest loop step near it {step_s * 1000:.0f} ms)")
    assert t_fs - t_exceed <= bound_s, (t_fs - t_exceed, bound_s)
    assert failsafes.count("arms_diverging") == 1, failsafes  # latched: no hold/resume cycle
    assert failsafes[-1] == "arms_diverging", failsafes
    np.testing.assert_allclose(t_fl - t_fs, RECOVER_TIMEOUT_S, atol=0.15)
    assert_landed_disarmed(log)
    assert "arms_diverging" in proc.stdout


# ---------------------------------------------------------------------------------------------
def test_ground_station_takes_the_vehicle_and_the_companion_stands_down(tmp_path: Path) -> None:
    """In execute a ground station switches the vehicle to Hold (AUTO.LOITER, as QGroundControl's
    Hold button or a pilot's switch would): the companion notices within a heartbeat, freezes the
    arms, logs it, stops commanding and exits 1; it never lands, nor re-enters OFFBOARD over it."""
    log_path = tmp_path / "takeover.mcap"
    with gcs_stack(tmp_path) as (stack, relay, gcs, procs):
        relay.tag = "flying"
        comp = popen(stack.companion_argv(DEMO, log_path))
        procs.append(comp)
        wait_phase(log_path, "execute", comp)
        assert gcs.mode == ("OFFBOARD", True), gcs.modes
        relay.tag = "takeover"
        # PX4 AUTO.LOITER: main mode 4 (AUTO), sub mode 3 (LOITER)
        gcs.conn.mav.command_long_send(1, 1, mav2.MAV_CMD_DO_SET_MODE, 0,
                                       mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, 0, 0, 0, 0)
        wait_until(lambda: gcs.mode == ("AUTO.LOITER", True), 20, "the ground station's Hold")
        t_switch = time.monotonic()
        out, err = comp.communicate(timeout=60)
        relay.tag = "after"
        assert comp.returncode == 1, out + err
        assert "Traceback" not in err
        assert "left OFFBOARD for AUTO.LOITER without the companion asking" in out, out
        # what it sent after the switch: no mode change, no landing, no arming
        commands = {c for _, _, k, c in relay.frames("takeover") if k in ("COMMAND_LONG", "COMMAND_INT")}
        assert not commands & set(FLYING_COMMANDS), {FLYING_COMMANDS[c] for c in commands & set(FLYING_COMMANDS)}
        time.sleep(2.0)
        assert gcs.mode == ("AUTO.LOITER", True), gcs.modes  # still the ground station's, in the air
        assert gcs.modes[-1][1] < t_switch + 0.5, gcs.modes  # no mode change after the switch
        log = read_log(log_path)
        evs = events(log)
        stand = [m["message"] for m in log.topic("/events").messages if m["code"] == EventCode.OFFBOARD_TAKEN_OVER]
        assert stand and "AUTO.LOITER" in stand[0], evs  # the mode it left for, named
        assert "land" not in phases(log) and "failsafe_land" not in phases(log), phases(log)
        assert log.summary is not None and not log.summary["success"], log.summary


# ---------------------------------------------------------------------------------------------
def test_companion_stall_past_the_offboard_timeout_takes_offboard_back(tmp_path: Path) -> None:
    """Free-running (one of the smoke set: the simulator in real time on the wall clock, as a real
    vehicle goes on without its companion). The companion's process stops (SIGSTOP, as a stalled
    on-board computer) for 1.4 s of sim time in execute, past PX4's COM_OF_LOSS_T (1 s): the vehicle holds by itself. That hold is
    the companion's own doing, not a takeover: once it runs again it fails safe and takes OFFBOARD
    back, either through `offboard_lost` (its setpoint stream paused) or through the mocap, arm
    or link staleness failsafe that the same stall raises, whichever it sees first, and flies the mission
    to its landing (exit 1). It never stands down."""
    log_path = tmp_path / "stall.mcap"
    with gcs_stack(tmp_path, lockstep=False) as (stack, relay, gcs, procs):
        comp = popen(stack.companion_argv(DEMO, log_path))
        procs.append(comp)
        wait_phase(log_path, "execute", comp)
        assert gcs.mode == ("OFFBOARD", True), gcs.modes
        comp.send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()
        wait_until(lambda: gcs.mode == ("AUTO.LOITER", True), 10, "PX4's offboard-loss hold")
        time.sleep(max(0.0, 1.4 / float(stack.speed) - (time.monotonic() - t_stop)))  # 1.4 s of sim time
        comp.send_signal(signal.SIGCONT)
        t_cont = time.monotonic()
        while gcs.mode != ("OFFBOARD", True) and comp.poll() is None and time.monotonic() - t_cont < 20:
            time.sleep(0.05)
        if gcs.mode != ("OFFBOARD", True):
            comp.kill()
            out, err = comp.communicate(timeout=30)
            pytest.fail("no OFFBOARD again within 20 s: modes " + repr(gcs.modes[-6:]) + "\n" + "\n".join(events(read_log(log_path)))
                        + "\n" + out[-2000:] + err[-2000:])
        out, err = comp.communicate(timeout=180)
        assert comp.returncode == 1, out + err
        assert "Traceback" not in err
        log = read_log(log_path)
        evs, cs = events(log), codes(log)
        assert EventCode.OFFBOARD_TAKEN_OVER not in cs, evs
        lost = [c for c in cs if c == EventCode.FAILSAFE_OFFBOARD_LOST]
        # the stall also silences everything the companion hears: the mocap, the arm states and
        # (1.4 s plus up to a 1 s heartbeat period over the 1.5 s link timeout) the heartbeats
        stale = [c for c in cs if c in (EventCode.FAILSAFE_MOCAP_LOST, EventCode.FAILSAFE_ARMS_STALE,
                                        EventCode.FAILSAFE_LINK_LOST)]
        assert lost or stale, "\n".join(evs)
        again = [c for c in cs if c in (EventCode.HOLD_CLEARED, EventCode.OFFBOARD_RETAKEN)]
        assert again, "\n".join(evs)
        print(f"\nstall of 1.4 s (sim): recovered through {'offboard_lost' if lost else stale[0]}")
        assert "land" in phases(log), phases(log)  # the mission went on to its own landing
        assert_landed_disarmed(log)


# ---------------------------------------------------------------------------------------------
def test_companion_stopped_in_lockstep_stops_the_clock_and_nothing_fails(tmp_path: Path) -> None:
    """In lockstep the same stall (SIGSTOP for 2 s of wall time, in execute) stops sim time: the
    simulator waits at the tick the companion has not acknowledged (its peer timeout is 10 s), so
    PX4's offboard-loss timer, the mocap and the arm states see no gap. Once it runs again the
    mission goes on as if nothing happened: exit 0, no failsafe, every control step 10 ms after
    the one before."""
    log_path = tmp_path / "stopped.mcap"
    with gcs_stack(tmp_path) as (stack, relay, gcs, procs):
        keys = Keys(stack.namespace)
        ticks: list[float] = []  # the sim times the clock samples carry, as published
        session = open_session(connect=[stack.endpoint])
        try:
            def on_clock(sample: Any) -> None:
                ticks.append(float(json.loads(sample.payload.to_bytes())["sim_time_s"]))

            session.declare_subscriber(keys.clock, on_clock)
            comp = popen(stack.companion_argv(DEMO, log_path))
            procs.append(comp)
            wait_phase(log_path, "execute", comp)
            comp.send_signal(signal.SIGSTOP)
            time.sleep(0.2)  # what was in flight when it stopped
            t_stop, n_stop = max(ticks), len(ticks)
            time.sleep(2.0)
            t_cont, n_cont = max(ticks), len(ticks)
            comp.send_signal(signal.SIGCONT)
            out, err = comp.communicate(timeout=180)
        finally:
            session.close()
        print(f"\nSIGSTOP for 2 s of wall time in lockstep: sim time went from {t_stop:.3f} s to {t_cont:.3f} s; "
              f"{out.strip().splitlines()[-1] if out.strip() else ''}")
        assert n_cont > n_stop  # the simulator was alive (held samples) all along
        assert t_cont == t_stop, (t_stop, t_cont)
        assert comp.returncode == 0, out + err
        assert "Traceback" not in err
        log = read_log(log_path)
        assert not [c for c in codes(log) if c.startswith("failsafe.")], events(log)
        assert gcs.text_time("Offboard signal lost") is None, gcs.texts
        tasks = log.topic("/tasks").messages
        np.testing.assert_allclose(np.diff([m["t"] for m in tasks]), CONTROL_DT_S, atol=1e-9)
        assert_landed_disarmed(log)
