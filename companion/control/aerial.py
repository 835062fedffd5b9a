"""The control loop of the aerial dual-arm manipulator (issue 5, "The control loop").

One process, as on the paper's on-board computer: it fuses motion capture and IMU into the
vehicle state (:mod:`companion.estimation`), runs the under-actuated set-based IK
(:mod:`companion.control.ik`), streams position/velocity/yaw setpoints to the autopilot over
MAVLink (:mod:`companion.link`) and joint references to the arms over Zenoh
(:mod:`companion.arm_client`), and records everything (:mod:`companion.flightlog`).

Phases, in the spirit of UAL's states (LANDED_DISARMED, LANDED_ARMED, TAKING_OFF, FLYING,
LANDING):

1. ``preflight``: wait for the vehicle's heartbeat, a valid estimate (mocap) and fresh arm states;
   the arms are held in their take-off pose (``aerial_interfaces.arm_protocol.HOME_POSITION_RAD``). A vehicle
   that is already armed is not flown (the companion never resumes a mission by itself).
2. ``takeoff``: arm, AUTO.TAKEOFF to the phase's altitude, wait until reached.
3. OFFBOARD: the setpoint stream starts at the current pose, then OFFBOARD is requested and
   confirmed by ACK and heartbeat (:meth:`companion.link.VehicleLink.start_offboard`).
4. ``move_to_start``: a straight line at ``max_speed_m_s`` to the start pose, while the arms move
   from the take-off pose to the mission's initial joints (joint-space minimum jerk).
5. ``execute``: the IK at ``rates.control_hz`` on the sim clock: tasks evaluated at the measured
   vehicle pose (position from the estimate, roll and pitch the uncontrolled variables of eq. 5
   with their measured rates) and at the commanded joint positions; the controlled velocity is
   integrated into the references (vehicle position within ``MAX_REFERENCE_LEAD_M`` of the
   measured one, so a slow vehicle does not wind the reference up). With the mission's
   ``ik.vehicle_pose: reference`` the tasks are evaluated on the references instead, the
   vehicle's as the joints' (position and yaw integrated, level): the IK is then the kinematic
   CLIK of eq. 3-5 on its own state, and the vehicle's tracking error is its autopilot's.
6. ``hold``: the references stay at their values at the end of execution.
7. ``land``: the arms return to the take-off pose, then AUTO.LAND; the run ends when PX4 has
   auto-disarmed.

Failsafes (:class:`companion.control.supervisor.Supervisor`): link lost, mocap lost, arm states
stale or diverging, a safety task past its safety threshold: the arms freeze where they are and
the vehicle holds (AUTO.LOITER); if the fault clears within the recover timeout the mission
resumes (OFFBOARD is requested again), otherwise the vehicle lands. Every failsafe is logged and
makes the run fail. PX4's own offboard-loss hold during a link loss counts as that hold.

Someone else's mode change (a pilot's switch to POSCTL, a ground station's AUTO.LOITER, PX4's
failsafe action AUTO.LAND or RTL) while the companion flies in OFFBOARD, or found when a failsafe
hold ends, is a takeover: the companion freezes the arms, logs it, stops commanding the vehicle
and ends the run (:class:`VehicleTakenOver`, exit 1). It never lands or re-enters OFFBOARD over a
pilot, as PX4 itself never re-enters OFFBOARD. The one exception is PX4's offboard-loss hold
(AUTO.LOITER) right after a pause of the companion's own setpoint stream longer than
``OFFBOARD_PAUSE_S`` (its process stalled): that is the companion's failsafe (``offboard_lost``,
the run fails), and OFFBOARD is requested again.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aerial_interfaces import frames
from aerial_interfaces.arm_protocol import HOME_POSITION_RAD
from aerial_interfaces.bus import Clock, Keys, open_session
from aerial_interfaces.lockstep import ARMS_EMULATOR_PEER
from companion.arm_client import ArmClient
from companion.control.flight import (
    OFFBOARD_PAUSE_S,
    Action,
    FlightPolicy,
    Resume,
    left_offboard_by_our_pause,
)
from companion.control.ik import MissionIk
from companion.control.records import SAFETY_TOLERANCE, safety_margins
from companion.control.runner import RunResult, StepRecorder
from companion.control.supervisor import Failsafe, Health
from companion.control.ticks import LOCKSTEP_STALL_S, LockstepTicks, TickClock
from companion.errors import CompanionError
from companion.estimation import EstimatorConfig, StateEstimate, StateEstimator
from companion.events import EventCode, estimation_code, link_code
from companion.flightlog import FlightLogWriter
from companion.link import CommandError, LinkError, LinkEvent, VehicleLink
from companion.link._mav import mavlink
from companion.link.connection import LinkState
from companion.link.requests import (
    ModeRequest,
    Request,
    RequestQueue,
    SequenceRequest,
    arm_request,
    land_request,
    message_interval_request,
    takeoff_request,
)
from companion.link.vehicle import CONTROL_STREAMS_HZ
from companion.link.vision import VisionForwarder
from companion.missions import schema as S
from companion.mocap_client import MocapClient

__all__ = ["AerialOptions", "AerialRunner", "MissionAborted", "VehicleTakenOver", "MAX_REFERENCE_LEAD_M",
           "OFFBOARD_PAUSE_S", "forward_vision", "left_offboard_by_our_pause"]

#: How far the integrated vehicle position reference may lead the measured position [m].
MAX_REFERENCE_LEAD_M = 0.25
SIDES = ("left", "right")


def forward_vision(mocap: MocapClient, vision: VisionForwarder) -> bool:
    """The loop's vision step, at every tick: forward the newest motion-capture sample to the
    autopilot as it was captured (position, attitude, capture stamp), never the fused estimate;
    that one holds PX4's own ATTITUDE, and EKF2 would fuse its own attitude back as vision.
    The forwarder sends each sample once, at most at its rate limit. Returns True if one was sent."""
    sample = mocap.latest_sample
    if sample is None:
        return False
    return vision.forward_mocap(sample.seq, sample.stamp, sample.position_ned, sample.quaternion_wxyz)


class MissionAborted(CompanionError, RuntimeError):
    """The mission could not go on (a refusal, a timeout); the message says why."""


class VehicleTakenOver(MissionAborted):
    """Someone else took the vehicle out of OFFBOARD: the companion stands down (no landing)."""


@dataclass
class AerialOptions:
    """Where and how to fly (the command line fills it; mission defaults otherwise)."""

    mavlink_url: str
    zenoh_connect: Sequence[str] = ()
    zenoh_listen: Sequence[str] = ()
    zenoh_config: str | None = None
    namespace: str = "uav1"
    link_timeout_s: float = 1.5
    mocap_timeout_s: float = 0.5
    recover_timeout_s: float = 2.0
    connect_timeout_s: float = 60.0
    phase_timeout_s: float = 90.0
    """Sim-time limit on take-off, move to start and landing."""
    signing: Any = None
    resume: bool = False
    """Take over a vehicle that is already flying (after a companion restart): skip the take-off
    and enter OFFBOARD at the current pose. Without it such a vehicle is left alone."""
    stop_event: threading.Event = field(default_factory=threading.Event)
    """Set it to stop the run (Ctrl-C): the vehicle is landed."""


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class AerialRunner:
    """Flies one mission (see the module docstring)."""

    def __init__(
        self,
        mission: S.Mission,
        mission_text: str,
        mission_path: str,
        log_path: Path,
        options: AerialOptions,
        *,
        on_status: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.mission = mission
        self._pose_from_reference = mission.ik.vehicle_pose == "reference"
        self.mission_text = mission_text
        self.mission_path = mission_path
        self.log_path = Path(log_path)
        self.opts = options
        self.on_status = on_status
        self.ik = MissionIk(mission)
        cfg = self.ik.config
        self.left_cols = cfg.arms["left_arm"].columns
        self.right_cols = cfg.arms["right_arm"].columns
        self.dt = 1.0 / mission.rates.control_hz
        self.phase = "preflight"
        self.failsafes: list[str] = []
        self.deadline_misses = 0
        self._hold_joints: dict[str, NDArray[np.float64]] | None = None

    # ------------------------------------------------------------------ plumbing
    def _event(self, code: EventCode, message: str, level: str = "INFO", name: str = "companion") -> None:
        """An ``/events`` record: its stable ``code`` (companion/events.py) and the message."""
        self.log.event(self._now(), message, code=code, level=level, name=name)

    def _now(self) -> float:
        return self.clock.now()

    def _status(self, **extra: Any) -> None:
        if self.on_status is not None:
            self.on_status({"phase": self.phase, "t": self._now(), **extra})

    def _check_stop(self) -> None:
        if self.opts.stop_event.is_set():
            raise MissionAborted("stopped by the operator")

    def _open(self) -> None:
        o = self.opts
        self.bus_clock = Clock()
        self.clock = TickClock(self.bus_clock)
        self.session = open_session(listen=o.zenoh_listen, connect=o.zenoh_connect, config_file=o.zenoh_config)
        keys = Keys(o.namespace)
        # the clock (and, against vehicle-sim --lockstep, the ticks) of {ns}/clock
        self.ticks = LockstepTicks(self.session, keys, self.bus_clock)
        # Against a simulator, wait for its clock so every log time is sim time (a real vehicle
        # publishes none: the wall clock is used after this short wait).
        deadline = time.monotonic() + 3.0
        while not self.bus_clock.is_sim and time.monotonic() < deadline:
            time.sleep(0.01)
        self.lockstep = self.bus_clock.lockstep
        if not self.lockstep:  # in lockstep the first tick sets it (sim time 0 when the stack is ready)
            self.clock.set(self.bus_clock.now())
        self.log = FlightLogWriter(self.log_path)
        self.log.write_mission(self.mission, self.mission_text, file=self.mission_path, t=0.0)
        est_cfg = EstimatorConfig(mocap_timeout_s=o.mocap_timeout_s)
        self.estimator = StateEstimator(
            est_cfg, clock=self.clock,
            on_event=lambda kind, msg, level: self._event(estimation_code(kind), f"{kind}: {msg}", level.upper(),
                                                          "companion.estimation"),
        )
        self._mocap_last: tuple[int, float] = (-1, 0.0)

        def on_mocap(seq: int, arrival_s: float, stamp_s: float) -> None:
            self._mocap_last = (seq, arrival_s)

        # Every input is *pumped*: queued by its own thread, taken by the loop at its tick, in a
        # fixed order (MAVLink, then mocap, then arm states), so what the loop sees never depends
        # on thread timing.
        self.mocap = MocapClient(self.session, self.estimator, self.clock, namespace=o.namespace,
                                 on_sample=on_mocap, pumped=True)
        self.arms = ArmClient(self.session, o.namespace, clock=self.clock, pumped=True)
        self.link = VehicleLink(
            o.mavlink_url,
            link_timeout_s=o.link_timeout_s,
            setpoint_rate_hz=self.mission.rates.setpoint_hz,
            signing=o.signing,
            on_event=self._on_link_event,
            time_source=self.clock.now,
        )
        self.link.start()
        self.requests = RequestQueue(self.link.connection, self.clock.now)
        conn = self.link.connection
        conn.subscribe("ATTITUDE", self._on_attitude)
        conn.subscribe("HIGHRES_IMU", self._on_imu)
        conn.subscribe("HEARTBEAT", self._on_heartbeat)
        conn.subscribe("HIL_STATE_QUATERNION", self._on_truth)
        self.link.telemetry.add_statustext_listener(
            lambda st: self._event(EventCode.AUTOPILOT_STATUSTEXT, f"autopilot: {st.text}",
                                   "WARNING" if st.severity <= 4 else "INFO", "px4")
        )
        self._truth_t = -1.0
        self._truth_new = False
        self._tick_t: float | None = None
        self._ended_tick_t: float | None = None  # the lockstep tick _end_tick has ended
        self._ended_sent: tuple[Any, dict[str, int]] | None = None  # what its ack named

    def _close(self) -> None:
        for closer in ("ticks", "link", "mocap", "arms"):
            obj = getattr(self, closer, None)
            if obj is not None:
                try:
                    obj.close()
                except Exception:  # noqa: BLE001 - closing best effort
                    pass
        if getattr(self, "session", None) is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass

    def _on_link_event(self, ev: LinkEvent) -> None:
        level = {"info": "INFO", "warning": "WARNING", "error": "ERROR"}.get(ev.level, "INFO")
        if getattr(self, "log", None) is not None:
            self._event(link_code(ev.kind), f"{ev.kind}: {ev.message}", level, "companion.link")

    def _on_heartbeat(self, msg: Any, _t: float) -> None:
        if msg.get_srcComponent() != 1 or getattr(self, "log", None) is None:
            return
        hb = self.link.telemetry.heartbeat
        if hb is None:
            return
        self.log.heartbeat(self._now(), custom_mode=hb.custom_mode, base_mode=hb.base_mode, mode=hb.mode,
                           armed=hb.armed, system_status=hb.system_status)

    def _on_attitude(self, msg: Any, _t: float) -> None:
        # stamped with the message's own time against a lockstep simulator (its time_boot_ms is
        # sim time), else on arrival (the autopilot's boot time is not the companion's clock)
        t = msg.time_boot_ms / 1000.0 if self.lockstep else self._now()
        self.estimator.add_attitude(msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                                    msg.yawspeed, t_s=t)

    def _on_imu(self, msg: Any, _t: float) -> None:
        t = msg.time_usec / 1e6 if self.lockstep else self._now()
        self.estimator.add_imu((msg.xacc, msg.yacc, msg.zacc), t_s=t)

    def _on_truth(self, _msg: Any, _t: float) -> None:
        self._truth_new = True

    def _log_truth(self) -> None:
        if not self._truth_new:
            return
        now = self._now()
        if now - self._truth_t < 0.02:  # 50 Hz is plenty for the log
            return
        self._truth_new = False
        gt = self.link.telemetry.ground_truth
        if gt is None or gt.position_ned is None:
            return
        self._truth_t = now
        joints = {}
        for side in SIDES:
            p = self.arms.joint_positions(side)
            v = self.arms.joint_velocities(side)
            joints[side] = {"position": [] if p is None else p.tolist(), "velocity": [] if v is None else v.tolist()}
        try:
            self.log.truth(now, gt.position_ned, gt.velocity_ned, gt.quaternion_wxyz, joints)
        except Exception:  # noqa: BLE001 - a bad truth sample must not stop the loop
            pass

    # ------------------------------------------------------------------ state
    def _estimate(self) -> StateEstimate:
        return self.estimator.estimate(self._now())

    def _state(self, est: StateEstimate, q_left: NDArray[np.float64], q_right: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The paper's state x (eq. 17, NWU/FLU) and the measured uncontrolled rates (eq. 5)."""
        p = frames.ned_to_nwu(est.position_ned)
        roll, pitch, yaw = frames.euler_ned_frd_to_nwu_flu(est.roll_rad, est.pitch_rad, est.yaw_rad)
        droll, dpitch, _ = frames.euler_ned_frd_to_nwu_flu(est.roll_rate_rad_s, est.pitch_rate_rad_s, est.yaw_rate_rad_s)
        x = np.concatenate([p, [roll, pitch, yaw], q_left, q_right])
        return x, np.array([droll, dpitch])

    def _ik_input(self, x: NDArray[np.float64], zeta_u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """What the IK is given, from the measured (x, zeta_u) of :meth:`_state`: those with
        ``ik.vehicle_pose: measured`` (the default); with ``reference`` the vehicle as the
        references have it, as the joints always are: position and yaw the integrated setpoints,
        level (roll, pitch and their rates zero), once the setpoints exist (from move_to_start)."""
        if not (self._pose_from_reference and hasattr(self, "_p_ref_nwu")):
            return x, zeta_u
        x_ref = x.copy()
        x_ref[0:3] = self._p_ref_nwu
        x_ref[3:6] = (0.0, 0.0, frames.yaw_ned_to_nwu(self._yaw_ref_ned))
        return x_ref, np.zeros_like(zeta_u)

    def _measured_joints(self, side: str) -> NDArray[np.float64] | None:
        return self.arms.joint_positions(side)

    def _health(self, est: StateEstimate, margin: float = math.inf, estimate_ok: bool = True) -> Health:
        hl, hr = self.arms.health("left"), self.arms.health("right")
        return Health(
            link_ok=self.link.link_ok,
            mocap_ok=est.valid and not est.mocap_lost,
            arms_fresh=not (hl.stale or hr.stale),
            arms_tracking=not (hl.diverging or hr.diverging),
            safety_ok=margin >= -SAFETY_TOLERANCE,
            estimate_ok=estimate_ok and bool(np.all(np.isfinite(est.position_ned))),
        )

    # ------------------------------------------------------------------ outputs
    def _send_joints(self, q_left: Sequence[float], q_right: Sequence[float], dq_left=None, dq_right=None) -> None:
        t = self._now()
        self.arms.send("left", q_left, dq_left)
        self.arms.send("right", q_right, dq_right)
        self._joints_sent = (q_left, q_right)
        z = [0.0] * 4
        self.log.setpoint_joints(
            t,
            {"position": list(q_left), "velocity": list(dq_left if dq_left is not None else z)},
            {"position": list(q_right), "velocity": list(dq_right if dq_right is not None else z)},
        )

    def _send_vehicle(self, position_ned: Sequence[float], velocity_ned: Sequence[float], yaw_ned_rad: float) -> None:
        if not self.link.offboard.set_setpoint(position_ned, yaw_ned_rad, velocity_ned=velocity_ned, send_immediately=True):
            raise MissionAborted("the offboard setpoint was refused (non-finite)")
        self._t_sent = time.monotonic()
        self.log.setpoint_vehicle(self._now(), position_ned, velocity_ned, yaw_ned_rad)

    def _log_state(self, est: StateEstimate) -> None:
        t = self._now()
        self.log.state_estimate(t, est.position_ned, est.velocity_ned, est.quaternion_wxyz, est.degraded)
        joints = {}
        for side in SIDES:
            p = self.arms.joint_positions(side)
            v = self.arms.joint_velocities(side)
            joints[side] = {"position": [] if p is None else p.tolist(), "velocity": [] if v is None else v.tolist()}
        self.log.state_joints(t, joints["left"], joints["right"])

    # ------------------------------------------------------------------ loop helpers
    def _pump(self, tick: Any = None) -> None:
        """Take what has arrived, in a fixed order: MAVLink, mocap, arm states; then the link's
        own duties (heartbeat, link-loss check) and the requests in flight. In lockstep, first
        wait for everything the tick announces (``aerial_interfaces.lockstep``)."""
        if tick is not None:
            self.link.connection.pump(tick.mavlink_seq.get("api"))
            self.mocap.pump(tick.mocap_seq)
            em = tick.acks.get(ARMS_EMULATOR_PEER)
            self.arms.pump(em.arm_state_seq if em is not None and em.arm_state_seq else None)
        else:
            self.link.connection.pump()
            self.mocap.pump()
            self.arms.pump()
        self._forward_vision()
        self.link.connection.service()
        self.requests.poll()

    def _forward_vision(self) -> None:
        forward_vision(self.mocap, self.link.vision)

    def _end_tick(self) -> None:
        """The tick's last output: keep PX4's offboard watchdog fed (the stream rate, in the
        loop's time), then, in lockstep, tell the simulator this tick is done and what it sent.

        Once per tick: a step that has sent everything it will send for its tick ends the tick
        at once (execute: right after the setpoint and the arm commands), and logs after that,
        while the simulator and the arm emulator get on with the next tick (the log is off the
        lockstep's critical path; its content and order are unchanged). The call at the next
        tick is then a no-op, unless something was sent in between (an error path after the
        step's end): then the tick is acknowledged again, naming it."""
        conn = self.link.connection
        if self.lockstep and self._tick_t is not None and self._ended_tick_t == self._tick_t:
            if (conn.last_sent_seq, self.arms.last_command_seq()) == self._ended_sent:
                return
        off = self.link.offboard
        if off.setpoint is not None:
            off.keep_alive()
        if self.lockstep and self._tick_t is not None:
            seq = conn.last_sent_seq
            arm_seqs = self.arms.last_command_seq()
            self.ticks.ack(self._tick_t,
                           mavlink=None if seq is None else (conn.system_id, conn.component_id, seq),
                           arm_command_seq=arm_seqs)
            self._ended_tick_t, self._ended_sent = self._tick_t, (seq, arm_seqs)
        # the simulator's ground truth pumped at this tick, logged once the tick's outputs are out
        self._log_truth()

    def _first_tick(self) -> float:
        """The loop's first tick (lockstep: the tick the simulator holds for it; else now). Only
        now, with the IK built and everything imported, does a lockstep loop join (its liveliness
        token, see LockstepTicks.join): a token declared at start-up held a running simulation
        for its 10 s peer timeout while a companion started."""
        if self.lockstep:
            self.ticks.join(self.dt)
            return self._lockstep_tick(-math.inf)
        t = self.bus_clock.now()
        self.clock.set(t)
        self._pump()
        return t + self.dt

    def _lockstep_tick(self, next_t: float) -> float:
        """Take lockstep ticks up to ``next_t`` (one per control period at the simulator's clock
        period); a simulator that stopped publishing gives ticks at its speed in wall time."""
        while True:
            # LOCKSTEP_STALL_S of silence the first time; once stalled, no more waiting per tick
            tick = self.ticks.next_tick(self._tick_t, stall_s=0.0 if self.clock.stalled else LOCKSTEP_STALL_S)
            if tick is None:  # no clock sample for a while: the simulator stopped
                self.clock.stalled = True
                t = self.clock.now() + self.dt
                time.sleep(self.dt / max(self.bus_clock.speed, 1e-6))
                self.clock.set(t)
                self._tick_t = None
                self._pump()
                return t + self.dt
            self.clock.stalled = False
            self._tick_t = tick.sim_time_s
            self.clock.set(tick.sim_time_s)
            self._pump(tick)
            if tick.sim_time_s >= next_t - 1e-9 or next_t == -math.inf:
                return tick.sim_time_s + self.dt
            self._end_tick()  # a tick between two control steps (control period > clock period)

    def _join_lockstep(self) -> bool:
        """A lockstep simulator's clock appeared after the loop started (the simulator came up
        later than the companion): from now on take its ticks. True when it switched."""
        if self.lockstep or not self.bus_clock.lockstep:
            return False
        self.lockstep = True
        self._event(EventCode.CLOCK_LOCKSTEP_JOINED, "the simulator runs in lockstep: the loop now takes its ticks")
        self.ticks.join(self.dt)
        tick = self.ticks.next_tick(None)
        if tick is not None:
            self.clock.rebase(tick.sim_time_s)
            self._tick_t = tick.sim_time_s
            self._pump(tick)
        return True

    def _tick(self, next_t: float) -> float:
        """End this tick and take the next control tick; count deadline misses (timer ticks)."""
        self._end_tick()
        if self._join_lockstep():
            return self._now() + self.dt
        if self.lockstep:
            return self._lockstep_tick(next_t)
        now = self.bus_clock.now()
        if now > next_t + self.dt:
            self.deadline_misses += 1
            t, nxt = now, now + self.dt
        else:
            t, nxt = self.clock.wait_bus(next_t), next_t + self.dt
        self.clock.set(t)
        self._pump()
        return nxt

    def _tick_mocap(self, next_t: float) -> float:
        """Like :meth:`_tick`, but (timer ticks) run as soon as a fresh mocap sample arrives within
        half a period of the tick, so the setpoint leaves right after the sample it is built from.
        In lockstep every tick is taken at its time: the same as :meth:`_tick`."""
        if self.lockstep or self.bus_clock.lockstep:
            return self._tick(next_t)
        self._end_tick()
        now = self.bus_clock.now()
        if now > next_t + self.dt:
            self.deadline_misses += 1
            self.clock.set(now)
            self._pump()
            return now + self.dt
        self.clock.wait_bus(next_t - 0.5 * self.dt)
        latest = next_t + 0.5 * self.dt
        speed = max(self.bus_clock.speed, 1e-6)
        triggered = False
        while True:
            remaining = latest - self.bus_clock.now()
            if remaining <= 0:
                break
            # woken by the mocap callback; the timeout only bounds the wait (wall time)
            if self.mocap.wait_for_sample(min(remaining / speed, 0.005)):
                triggered = True
                break
        t = self.bus_clock.now() if triggered else self.clock.wait_bus(next_t)
        self.clock.set(t)
        self._pump()
        if triggered:
            return max(t, next_t - 0.5 * self.dt) + self.dt
        return next_t + self.dt

    def _run_request(self, request: Request, each: Callable[[], None] | None = None) -> Request:
        """Start a command and tick (calling ``each`` at the control rate) until it is answered;
        raises its :class:`CommandError` when refused or unanswered."""
        self.requests.start(request)
        nxt = self._now()
        while not request.done:
            self._check_stop()
            if each is not None:
                each()
            nxt = self._tick(nxt)
        if request.error is not None:
            raise request.error
        return request

    def _wait(self, what: str, predicate: Callable[[], bool], timeout_s: float, each: Callable[[], None] | None = None) -> None:
        """Wait (sim time) for ``predicate``, calling ``each`` at the control rate."""
        t_end = self._now() + timeout_s
        # a wall-clock backstop only off lockstep (in lockstep a stopped simulator gives ticks at
        # its speed: the sim-time limit holds; a wall limit would make the outcome load-dependent)
        wall_end = math.inf if self.lockstep else time.monotonic() + timeout_s * 4 + 30
        nxt = self._now()
        while not predicate():
            self._check_stop()
            if self._now() > t_end or time.monotonic() > wall_end:
                raise MissionAborted(f"timed out waiting for {what} ({timeout_s:.0f} s)")
            if each is not None:
                each()
            nxt = self._tick(nxt)

    def _set_phase(self, name: str, detail: str = "") -> None:
        self.phase = name
        self.log.phase_change(self._now(), name, detail)
        self._status()

    # ------------------------------------------------------------------ failsafe
    def _log_new_failsafes(self, new: Sequence[Failsafe], est: StateEstimate, margin: float) -> None:
        for f in new:
            self.failsafes.append(f.value)
            self.log.failsafe(self._now(), f.value, f"phase {self.phase}; {self._fault_detail(f, est, margin)}")

    def _fault_detail(self, fault: Failsafe, est: StateEstimate, margin: float) -> str:
        """What the supervisor saw, in numbers, for the log (a flight-test engineer's first question)."""
        if fault is Failsafe.MOCAP_LOST:
            return f"newest mocap sample {est.mocap_age_s:.3f} s old (timeout {self.opts.mocap_timeout_s:g} s)"
        if fault in (Failsafe.ARMS_STALE, Failsafe.ARMS_DIVERGING):
            parts = []
            for side in SIDES:
                h = self.arms.health(side)
                age = "never" if h.state_age_s is None else f"{h.state_age_s:.3f} s old"
                parts.append(f"{side} state {age}, max error {h.max_error_rad:.3f} rad"
                             + (f", diverging joints {list(h.diverging_joints)}" if h.diverging_joints else ""))
            return "; ".join(parts)
        if fault is Failsafe.SAFETY_VIOLATION:
            return f"smallest safety margin {margin:.4f} (tolerance {SAFETY_TOLERANCE})"
        if fault is Failsafe.LINK_LOST:
            return f"no vehicle heartbeat for {self.opts.link_timeout_s:g} s"
        return "non-finite state estimate"

    def _freeze_arms(self) -> None:
        if self._hold_joints is None:
            self._hold_joints = {}
            for side in SIDES:
                m = self._measured_joints(side)
                self._hold_joints[side] = m.copy() if m is not None else np.asarray(self._q_cmd[side])
        try:
            self._send_joints(self._hold_joints["left"], self._hold_joints["right"])
        except ValueError:
            pass

    def _hold_vehicle(self) -> None:
        """Ask for AUTO.LOITER without blocking the loop: a request answered over the next ticks
        (ACK, then the heartbeat's confirmation, up to 2 s) while the loop keeps freezing the
        arms at the control rate; a refused request is asked again a second later."""
        req = self._hold_request
        if req is not None and req.done:
            self._hold_request = None
            if req.error is None:
                self._vehicle_holding = True
                self.policy.vehicle_holding()
                self._event(EventCode.HOLD_CONFIRMED, "failsafe: vehicle holding (AUTO.LOITER)", "WARNING",
                            "companion.failsafe")
            else:
                self._hold_retry_at = self._now() + 1.0
                self._event(EventCode.HOLD_REFUSED, f"failsafe: hold refused: {req.error}", "ERROR",
                            "companion.failsafe")
        if self._vehicle_holding or not self.link.link_ok or self._hold_request is not None:
            return
        if self._now() < self._hold_retry_at:
            return
        self.policy.asked_hold(self._now())  # our own mode change, not a takeover
        self._hold_request = self.requests.start(ModeRequest("AUTO.LOITER", confirm_timeout_s=2.0))

    def _cancel_hold_request(self) -> None:
        if self._hold_request is not None:
            self.requests.cancel(self._hold_request)
            self._hold_request = None

    def _enter_offboard_here(self, est: StateEstimate) -> None:
        """OFFBOARD at the estimated pose, the way PX4 wants it: the position reference restarts
        there, the stream sends that setpoint (zero velocity, the measured yaw) for a few ticks
        first, then the mode is requested and confirmed by ACK and heartbeat, while the loop keeps
        commanding the arms where they were; the companion flies the vehicle from then on."""
        pos = list(est.position_ned)
        self._p_ref_nwu = frames.ned_to_nwu(pos)
        self._send_vehicle(pos, [0.0, 0.0, 0.0], est.yaw_rad)
        nxt = self._now()
        for _ in range(5):  # stream first (at least 5 setpoints, the last one fresh)
            self._check_stop()
            self._hold_commanded_arms()
            self._send_vehicle(pos, [0.0, 0.0, 0.0], est.yaw_rad)
            nxt = self._tick(nxt)
        self._run_request(ModeRequest("OFFBOARD", confirm_timeout_s=3.0), self._hold_commanded_arms)
        self.policy.entered_offboard()

    def _hold_commanded_arms(self) -> None:
        """Command the arms where they were last commanded (re-sent at the control rate): the
        home pose at take-off, the frozen pose on a failsafe's resume."""
        if self._joints_sent is not None:
            self._send_joints(*self._joints_sent)

    def _resume(self, est: StateEstimate, how: Resume) -> None:
        """The fault cleared in time: give the vehicle back to the phase (re-issue the take-off,
        or OFFBOARD again from the current pose: PX4 never re-enters it by itself)."""
        req = self._hold_request
        if req is not None:
            # our AUTO.LOITER request is still out: wait for its answer (at most its 2 s
            # confirmation, the arms frozen meanwhile) instead of cancelling it, since a request
            # already sent may take effect after the resume (seen free-running under load: the
            # vehicle went to AUTO.LOITER after the take-off had resumed, and hovered there)
            nxt = self._now()
            while not req.done:
                self._check_stop()
                self._freeze_arms()
                nxt = self._tick(nxt)
            self._hold_request = None
            if req.error is None:
                self.policy.vehicle_holding()
                how = Resume.TAKEOFF_AGAIN if self.phase == "takeoff" else Resume.OFFBOARD_AGAIN
        self._hold_joints = None
        if how is Resume.TAKEOFF_AGAIN:
            self._run_request(takeoff_request(self._takeoff_alt_m), self._hold_home_arms)
        elif how is Resume.OFFBOARD_AGAIN:
            self._enter_offboard_here(est)
        else:  # the vehicle never left the phase's mode (no hold was confirmed)
            hb = self.link.telemetry.heartbeat
            if hb is not None and hb.mode == "OFFBOARD":
                self.policy.entered_offboard()
        self._vehicle_holding = False
        self._event(EventCode.HOLD_CLEARED, "failsafe cleared: mission resumes", "WARNING", "companion.failsafe")

    def _land_now(self, reason: str) -> None:
        """Land (AUTO.LAND) and wait for PX4's auto-disarm; the request is repeated while the
        vehicle is not landing (the link may be down: it is sent again once it returns)."""
        self._set_phase("failsafe_land", reason)
        self.policy.left_offboard()
        self._cancel_hold_request()
        tm = self.link.telemetry
        t_end = self._now() + self.opts.phase_timeout_s
        wall_end = math.inf if self.lockstep else time.monotonic() + self.opts.phase_timeout_s * 4 + 30
        nxt = self._now()
        next_request = self._now()
        pending: Request | None = None
        while self._now() < t_end and time.monotonic() < wall_end:
            hb = tm.heartbeat
            if hb is not None and not hb.armed:
                break
            if pending is not None and pending.done:
                if pending.error is None:
                    self._event(EventCode.FAILSAFE_LAND_CONFIRMED, "failsafe: landing (AUTO.LAND)", "WARNING",
                                "companion.failsafe")
                else:
                    self._event(EventCode.FAILSAFE_LAND_REFUSED, f"failsafe: land refused: {pending.error}",
                                "ERROR", "companion.failsafe")
                pending = None
            if (pending is None and self._now() >= next_request and (hb is None or hb.mode != "AUTO.LAND")
                    and self.link.link_ok):
                pending = self.requests.start(land_request())
                next_request = self._now() + 1.0
            if self._hold_joints is not None:
                self._freeze_arms()
            self._log_state(self._estimate())
            nxt = self._tick(nxt)

    def _stream_pause_s(self) -> float:
        """The longest pause of our setpoint stream in the last 3 s of the loop's time, the one
        still going on included: a loop that was stopped (SIGSTOP, a stall) judges PX4's hold in
        its first tick, before it has sent again, when the pause is not yet recorded; it read its
        own offboard-loss hold as a takeover and stood down (free-running, under load)."""
        off = self.link.offboard
        if off.setpoint is None:
            return 0.0
        pause = max(off.longest_pause_since(self._now() - 3.0), off.last_sent_age_s() or 0.0)
        if not self.lockstep:
            # free-running, the vehicle's time goes on while this process is stopped, and the
            # loop's clock may not show it yet in the first ticks after (its bus clock lags): the
            # pause in wall time, at the simulator's speed (1 on a real vehicle), counts too
            speed = max(self.bus_clock.speed, 1e-6) if self.bus_clock.is_sim else 1.0
            pause = max(pause, off.longest_wall_pause_since(time.monotonic() - 3.0 / speed) * speed)
        return pause

    def _stand_down(self, mode: str | None) -> None:
        self.policy.left_offboard()
        self._hold_joints = None
        self._freeze_arms()
        self._event(
            EventCode.OFFBOARD_TAKEN_OVER,
            f"the vehicle left OFFBOARD for {mode} without the companion asking (a pilot, a ground "
            "station or the autopilot's failsafe): the companion stops commanding it and does not take "
            "it back; the arms hold where they are", "ERROR", "companion.failsafe")
        raise VehicleTakenOver(f"the vehicle left OFFBOARD for {mode} without the companion asking; "
                               "the companion stopped commanding it")

    def _guarded(self, est: StateEstimate, margin: float = math.inf, estimate_ok: bool = True) -> bool:
        """Ask the flight policy (:class:`companion.control.flight.FlightPolicy`) what this tick
        may do; True when the step may command the mission, False while holding. Raises
        MissionAborted after landing, and VehicleTakenOver when the vehicle left OFFBOARD without
        the companion asking."""
        hb = self.link.telemetry.heartbeat
        decision = self.policy.step(
            self._now(), self._health(est, margin, estimate_ok), phase=self.phase,
            mode=None if hb is None else hb.mode, link_ok=self.link.link_ok,
            stream_pause_s=self._stream_pause_s())
        self._log_new_failsafes(decision.new_failsafes, est, margin)
        action = decision.action
        if action is Action.STAND_DOWN:
            self._stand_down(decision.mode)
        if action is Action.RETAKE_OFFBOARD:
            # PX4's own offboard-loss hold, caused by a pause in our setpoint stream (a stalled
            # process): a failsafe of ours, not a takeover; OFFBOARD is requested again at once
            pause_s = self._stream_pause_s()
            self.failsafes.append("offboard_lost")
            self.log.failsafe(self._now(), "offboard_lost",
                              f"phase {self.phase}; the setpoint stream paused {pause_s:.2f} s, past PX4's "
                              "offboard-loss timeout: the autopilot held; OFFBOARD requested again")
            self.policy.left_offboard()
            self._enter_offboard_here(self._estimate())
            self._event(EventCode.OFFBOARD_RETAKEN,
                        "failsafe cleared: OFFBOARD again after the autopilot's offboard-loss hold",
                        "WARNING", "companion.failsafe")
            return False
        if action is Action.RETAKE_OWN_HOLD:
            # a hold that is ours, seen after the failsafe cleared: our AUTO.LOITER request taking
            # effect late, or PX4's offboard-loss Hold of the link loss just ended (its heartbeat
            # came after the resume): not a takeover; OFFBOARD again
            self.policy.left_offboard()
            self._event(EventCode.OFFBOARD_OWN_HOLD_RETAKEN,
                        "the vehicle holds (AUTO.LOITER) after the failsafe cleared: our own hold request "
                        "or PX4's offboard-loss hold of the link loss; OFFBOARD requested again", "WARNING",
                        "companion.failsafe")
            self._enter_offboard_here(self._estimate())
            return False
        if action is Action.CONTINUE:
            return True
        if action is Action.RESUME:
            assert decision.resume is not None
            self._resume(est, decision.resume)
            return True
        if action is Action.HOLD:
            if decision.new_failsafes and not self._holding_announced:
                self._holding_announced = True
                self._event(EventCode.HOLD_STARTED,
                            f"failsafe: holding ({', '.join(f.value for f in self.policy.active)})", "WARNING",
                            "companion.failsafe")
            self._freeze_arms()
            self._hold_vehicle()
            return False
        self._land_now(", ".join(f.value for f in self.policy.active) or "failsafe")
        raise MissionAborted(f"failsafe: {', '.join(self.failsafes)}; vehicle landed")

    # ------------------------------------------------------------------ the mission
    def run(self) -> RunResult:
        wall0 = time.monotonic()
        self.policy = FlightPolicy(recover_timeout_s=self.opts.recover_timeout_s)
        self.supervisor = self.policy.supervisor
        self._vehicle_holding = False
        self._holding_announced = False
        self._hold_request: Request | None = None
        self._hold_retry_at = -math.inf
        self._q_cmd = {s: np.asarray(HOME_POSITION_RAD[s], dtype=float) for s in SIDES}
        self._joints_sent: tuple[Sequence[float], Sequence[float]] | None = None  # the last arm command
        self._last_mocap_seq_used = -2
        self._t_sent = 0.0
        self.log = None  # type: ignore[assignment]
        success, reason = False, "not started"
        self.recorder: StepRecorder | None = None
        try:
            self._open()
            self.recorder = StepRecorder(self.log, self.ik)
            self._fly()
            success, reason = self.recorder.check_success()
            if self.failsafes:
                success, reason = False, f"failsafes during the mission: {', '.join(self.failsafes)}"
        except MissionAborted as exc:
            success, reason = False, str(exc)
            if getattr(self, "log", None) is not None:
                self._event(EventCode.MISSION_ABORTED, f"mission aborted: {exc}", "ERROR")
                if self.opts.stop_event.is_set() and self.phase != "preflight":
                    self._try_land()  # Ctrl-C/SIGTERM in flight: land, as the console says
        except (LinkError, CommandError) as exc:
            success, reason = False, f"{type(exc).__name__}: {exc}"
            if getattr(self, "log", None) is not None:
                self._event(EventCode.MISSION_ABORTED, f"mission aborted: {reason}", "ERROR")
                self._try_land()
        except BaseException as exc:
            if getattr(self, "log", None) is not None:
                self._event(EventCode.MISSION_ABORTED, f"mission aborted: {exc!r}", "FATAL")
                self._try_land()
                self.log.close(success=False, reason=f"aborted: {exc!r}", steps=self.recorder.step if self.recorder else 0, t=self._now())
            self._close()
            raise
        steps = self.recorder.step if self.recorder else 0
        t_end = self._now() if getattr(self, "clock", None) else 0.0
        if getattr(self, "log", None) is not None:
            self._event(EventCode.MISSION_INPUTS, f"inputs: {self._input_stats()}")
            self._event(EventCode.MISSION_INTAKE_DROPS, f"intake drops: {self._intake_drops()}")
            self.log.close(success=success, reason=reason, steps=steps, t=t_end)
        self._close()
        rec = self.recorder
        return RunResult(
            success=success,
            reason=reason,
            log_path=self.log_path,
            steps=steps,
            sim_duration_s=t_end - getattr(self, "_t_start", t_end),
            wall_duration_s=time.monotonic() - wall0,
            failsafes=list(self.failsafes),
            min_safety_margin=rec.min_margin if rec else math.inf,
            max_tracking_error=rec.max_error if rec else {},
            final_errors=rec.final_error if rec else {},
            activations=rec.activations if rec else {},
            deadline_misses=self.deadline_misses,
            extra={"final_active": sorted(rec.active) if rec else []},
        )

    def _input_stats(self) -> str:
        """How the loop's inputs went: waits for announced data that gave up (lockstep)."""
        conn = self.link.connection
        return (f"lockstep {'on' if self.lockstep else 'off'}; MAVLink frames received {conn.stats().messages_received}, "
                f"waits for an announced frame expired {conn.sync_grace_expired}; mocap samples {self.mocap.received}, "
                f"waits expired {self.mocap.pump_waits_expired}; arm-state waits expired {self.arms.pump_waits_expired}")

    def _intake_drops(self) -> str:
        """The Zenoh payloads the companion's intakes dropped (its lockstep ticks, mocap and arm
        clients count in one :class:`aerial_interfaces.bus.IntakeDrops`, the one answered on
        ``{ns}/stats/companion/intake_drops``): ``<total> {intake: {reason: n}}`` as compact JSON,
        ``0 {}`` when nothing hostile or malformed came (a lockstep flight's log stays the same)."""
        ticks = getattr(self, "ticks", None)
        if ticks is None:
            return "0 {}"
        return f"{ticks.drops.total()} {json.dumps(ticks.drops.snapshot(), separators=(',', ':'))}"

    def _try_land(self) -> None:
        """On the way out (an abort, Ctrl-C in flight): ask for AUTO.LAND and give the answer up
        to a second of the loop's time."""
        try:
            hb = self.link.telemetry.heartbeat
            if hb is not None and hb.armed and self.link.link_ok:
                req = self.requests.start(land_request())
                t_end = self._now() + 1.0
                nxt = self._now()
                while not req.done and self._now() < t_end:
                    nxt = self._tick(nxt)
        except Exception:  # noqa: BLE001 - best effort on the way out
            pass

    def _request_streams(self) -> dict[str, str]:
        """The telemetry the loop reads, at its rates (SET_MESSAGE_INTERVAL, one after the other);
        a refusal is reported, not fatal: returns ``{message: reason}`` of the refused ones."""
        names = list(CONTROL_STREAMS_HZ)
        parts = [message_interval_request(int(getattr(mavlink, f"MAVLINK_MSG_ID_{n}")), CONTROL_STREAMS_HZ[n])
                 for n in names]
        seq = SequenceRequest("telemetry streams", parts, tolerate=lambda _r: True)
        self._run_request(seq, self._hold_home_arms if not self._joints_sent else self._hold_commanded_arms)
        refused = {}
        for part, err in seq.errors:
            name = names[parts.index(part)]
            refused[name] = str(err)
            self.link.connection.emit_event("stream_refused", f"{name} at {CONTROL_STREAMS_HZ[name]:g} Hz: {err}",
                                            "warning")
        return refused

    def _hold_home_arms(self) -> None:
        self._q_cmd = {s: np.asarray(HOME_POSITION_RAD[s], dtype=float) for s in SIDES}
        self._send_joints(self._q_cmd["left"], self._q_cmd["right"])

    def _fly(self) -> None:
        o = self.opts
        tm = self.link.telemetry
        self._first_tick()
        self._set_phase("preflight")
        try:
            self._wait("the vehicle's heartbeat", lambda: self.link.connection.state is not LinkState.CONNECTING,
                       o.connect_timeout_s)
        except MissionAborted as exc:
            raise MissionAborted(f"no vehicle heartbeat on {o.mavlink_url} within {o.connect_timeout_s:.0f} s") from exc
        self._t_start = self._now()
        refused = self._request_streams()
        if refused:
            self._event(EventCode.VEHICLE_STREAMS_NOT_SET,
                        f"telemetry streams not set: {', '.join(sorted(refused))} (the autopilot's rates stay)",
                        "WARNING")
        self._wait("the vehicle's telemetry", lambda: tm.heartbeat is not None and tm.attitude is not None, o.connect_timeout_s)
        hb = tm.heartbeat
        self._event(EventCode.VEHICLE_STATE, f"vehicle: {hb.mode}, {'armed' if hb.armed else 'disarmed'}")
        taking_over = False
        if hb.armed:
            if not o.resume:
                raise MissionAborted(
                    f"the vehicle is already armed ({hb.mode}): the companion does not take over a flying "
                    "vehicle by itself (use --resume to take control and fly the mission from its first "
                    "phase after take-off)"
                )
            taking_over = True
            self._event(EventCode.VEHICLE_RESUME_TAKEOVER, f"--resume: taking over the vehicle in {hb.mode}", "WARNING")
        hold_arms = self._hold_measured_arms if taking_over else self._hold_home_arms
        self._wait("a valid motion-capture estimate", lambda: self._estimate().valid and not self._estimate().mocap_lost,
                   o.connect_timeout_s, hold_arms)
        self._wait("fresh arm states", lambda: self.arms.health("left").ok and self.arms.health("right").ok,
                   o.connect_timeout_s, hold_arms)
        phases = list(self.mission.phases)
        if taking_over:
            phases = [p for p in phases if p.type != "takeoff"]
            self._hold_measured_arms()
            e = self._estimate()
            self._yaw_ref_ned = e.yaw_rad
            self._enter_offboard_here(e)
            self._event(EventCode.OFFBOARD_ENTERED, "OFFBOARD: the companion is in control (resumed)")
        for phase in phases:
            self._check_stop()
            getattr(self, f"_phase_{phase.type}")(phase)
        self._set_phase("done")

    def _wait_armable(self) -> None:
        """Before arming, wait for the vehicle's pre-arm checks to pass: SYS_STATUS's
        MAV_SYS_STATUS_PREARM_CHECK health bit (MAVSDK's ``health.is_armable``). A PX4 just booted
        refuses to arm for its first second or so ("Preflight Fail: ekf2 not ready"). An autopilot
        that does not report the bit (or sends no SYS_STATUS within 2 s) is armed at once; after
        ``connect_timeout_s`` it is armed anyway, so that its refusal names the failing check."""
        tm = self.link.telemetry
        bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        t0 = self._now()
        wall_end = math.inf if self.lockstep else time.monotonic() + self.opts.connect_timeout_s * 4 + 30
        said = False
        nxt = t0
        while True:
            s = tm.sys_status
            if s is not None and (not s.sensors_present & bit or s.prearm_ok):
                if said:
                    self._event(EventCode.VEHICLE_PREARM_PASSED, f"pre-arm checks passed after {self._now() - t0:.2f} s")
                return
            waited = self._now() - t0
            if (s is None and waited > 2.0) or waited > self.opts.connect_timeout_s or time.monotonic() > wall_end:
                return
            if s is not None and not said:
                said = True
                self._event(EventCode.VEHICLE_PREARM_WAITING,
                            "waiting for the vehicle's pre-arm checks (SYS_STATUS: not armable yet)")
            self._check_stop()
            self._hold_home_arms()
            nxt = self._tick(nxt)

    def _hold_measured_arms(self) -> None:
        for side in SIDES:
            m = self._measured_joints(side)
            if m is not None:
                self._q_cmd[side] = np.asarray(m, dtype=float)
        self._send_joints(self._q_cmd["left"], self._q_cmd["right"])

    # --- phases ---------------------------------------------------------------------------
    def _phase_takeoff(self, phase: S.TakeoffPhase) -> None:
        self._set_phase("takeoff", f"{phase.altitude_m} m")
        tm = self.link.telemetry
        self._hold_home_arms()
        self._wait_armable()
        self._run_request(arm_request(), self._hold_home_arms)
        self._wait("arming", lambda: tm.heartbeat.armed, 10.0, self._hold_home_arms)
        self._home_ned = np.array(self._estimate().position_ned)
        self._takeoff_alt_m = phase.altitude_m
        self._run_request(takeoff_request(phase.altitude_m), self._hold_home_arms)
        target_z = self._home_ned[2] - phase.altitude_m

        def reached() -> bool:
            e = self._estimate()
            return abs(e.position_ned[2] - target_z) < 0.15 and abs(e.velocity_ned[2]) < 0.2

        def each() -> None:
            e = self._estimate()
            self._log_state(e)
            if self._guarded(e):
                self._hold_home_arms()

        self._wait(f"take-off to {phase.altitude_m} m", reached, self.opts.phase_timeout_s, each)
        e = self._estimate()
        self._yaw_ref_ned = e.yaw_rad
        self._enter_offboard_here(e)
        self._event(EventCode.OFFBOARD_ENTERED, "OFFBOARD: the companion is in control")

    def _phase_move_to_start(self, phase: S.MoveToStartPhase) -> None:
        self._set_phase("move_to_start")
        e = self._estimate()
        start = np.array(e.position_ned)
        goal = np.array(phase.position_ned, dtype=float)
        yaw0, yaw1 = e.yaw_rad, math.radians(phase.yaw_deg)
        dyaw = frames.wrap_pi(yaw1 - yaw0)
        dist = float(np.linalg.norm(goal - start))
        # minimum-jerk line: peak speed 1.875 d / T must stay under max_speed
        t_move = max(1.875 * dist / phase.max_speed_m_s, abs(dyaw) / 0.5, 1.0)
        q0 = {s: np.asarray(self._q_cmd[s], dtype=float) for s in SIDES}
        q1 = {s: q0[s].copy() for s in SIDES}
        cfg = self.ik.config
        for name, value in self.mission.initial.joints.items():
            idx = cfg.state_index(name)
            if idx in range(self.left_cols.start, self.left_cols.stop):
                q1["left"][idx - self.left_cols.start] = value
            else:
                q1["right"][idx - self.right_cols.start] = value
        dq = max(float(np.max(np.abs(q1[s] - q0[s]))) for s in SIDES)
        t_arms = max(dq / 0.4 * 1.875, 1.0)
        total = max(t_move, t_arms) + 1.0
        t0 = self._now()
        nxt = t0
        while True:
            self._check_stop()
            now = self._now()
            tau = now - t0
            est = self._estimate()
            self._log_state(est)
            if self._guarded(est):
                s = _min_jerk(tau / t_move)
                ds = 0.0 if tau >= t_move else 30 * (tau / t_move) ** 2 * (1 - tau / t_move) ** 2 / t_move
                pos = start + (goal - start) * s
                vel = (goal - start) * ds
                yaw = frames.wrap_pi(yaw0 + dyaw * s)
                sa = _min_jerk(tau / t_arms)
                for side in SIDES:
                    self._q_cmd[side] = q0[side] + (q1[side] - q0[side]) * sa
                self._send_joints(self._q_cmd["left"], self._q_cmd["right"])
                self._send_vehicle(pos.tolist(), vel.tolist(), yaw)
                self._p_ref_nwu = frames.ned_to_nwu(pos)
                self._yaw_ref_ned = yaw
                if tau >= total:
                    break
            else:
                t0 += self.dt  # the move pauses while holding
            nxt = self._tick(nxt)

    def _phase_execute(self, phase: S.ExecutePhase) -> None:
        self._run_ik("execute", phase.duration_s, advance=True)

    def _phase_hold(self, phase: S.HoldPhase) -> None:
        self._run_ik("hold", phase.duration_s, advance=False)

    def _run_ik(self, name: str, duration_s: float, *, advance: bool) -> None:
        self._set_phase(name, f"{duration_s} s")
        ik = self.ik
        cfg = ik.config
        if not hasattr(self, "_t_exec"):
            est = self._estimate()
            x, _ = self._ik_input(*self._state(est, self._q_cmd["left"], self._q_cmd["right"]))
            ik.start_execution(x)
            self._t_exec = 0.0
        rec = self.recorder
        assert rec is not None
        i_yaw = cfg.state_index("yaw")
        t_phase = 0.0
        nxt = self._now()
        speed = max(self.clock.speed, 1e-6) if self.clock.is_sim else 1.0
        while t_phase < duration_s - 1e-9:
            self._check_stop()
            now = self._now()
            wall0 = time.monotonic()
            cpu0 = time.thread_time()
            late_ms = max(0.0, (now - (nxt - self.dt)) / speed * 1000.0)
            mocap_seq, mocap_arrival = self._mocap_last
            est = self._estimate()
            x, zeta_u = self._state(est, self._q_cmd["left"], self._q_cmd["right"])
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(zeta_u))):
                self._log_state(est)
                self._guarded(est, estimate_ok=False)  # holds, then lands
                nxt = self._tick(nxt)
                continue
            sol = ik.step(self._t_exec, *self._ik_input(x, zeta_u))
            margins = safety_margins(sol, ik.hierarchy.tasks)
            margin = min(margins.values(), default=math.inf)
            commanding = self._guarded(est, margin)
            if commanding:
                # first the outputs (latency), then the logs
                zeta = sol.zeta
                # integrate the controlled velocity into the references (eq. 5's zeta_c)
                v_nwu = zeta[0:3]
                self._p_ref_nwu = self._p_ref_nwu + v_nwu * self.dt
                lead = self._p_ref_nwu - x[0:3]
                n = float(np.linalg.norm(lead))
                if n > MAX_REFERENCE_LEAD_M:
                    self._p_ref_nwu = x[0:3] + lead * (MAX_REFERENCE_LEAD_M / n)
                yaw_rate_nwu = float(zeta[i_yaw])
                self._yaw_ref_ned = frames.wrap_pi(self._yaw_ref_ned - yaw_rate_nwu * self.dt)
                dq_l, dq_r = zeta[self.left_cols], zeta[self.right_cols]
                self._q_cmd["left"] = self._q_cmd["left"] + dq_l * self.dt
                self._q_cmd["right"] = self._q_cmd["right"] + dq_r * self.dt
                self._send_vehicle(
                    frames.nwu_to_ned(self._p_ref_nwu).tolist(), frames.nwu_to_ned(v_nwu).tolist(), self._yaw_ref_ned
                )
                self._send_joints(self._q_cmd["left"], self._q_cmd["right"], dq_l, dq_r)
                if advance:
                    self._t_exec += self.dt
                t_phase += self.dt
            self._end_tick()  # everything this tick sends is out: the logs follow, off the turn
            rec.record(now, self._t_exec, name, sol, margins)
            self._log_state(est)
            wall1 = time.monotonic()
            cpu1 = time.thread_time()
            fresh = mocap_seq != self._last_mocap_seq_used
            self._last_mocap_seq_used = mocap_seq
            self.log.write("/timing", now, {
                "t": now, "step": rec.step - 1, "mocap_seq": int(mocap_seq),
                "mocap_to_setpoint_ms": (self._t_sent - mocap_arrival) * 1000.0
                if fresh and mocap_seq >= 0 and self._t_sent >= mocap_arrival else -1.0,
                "step_ms": (wall1 - wall0) * 1000.0, "step_cpu_ms": (cpu1 - cpu0) * 1000.0, "late_ms": late_ms,
            })
            self._status(margin=rec.min_margin, active=list(sol.active))
            nxt = self._tick_mocap(nxt)

    def _phase_land(self, _phase: S.LandPhase) -> None:
        self._set_phase("land")
        tm = self.link.telemetry
        # arms back to the take-off/landing pose (section 6.2) while hovering
        q0 = {s: np.asarray(self._q_cmd[s], dtype=float) for s in SIDES}
        q1 = {s: np.asarray(HOME_POSITION_RAD[s], dtype=float) for s in SIDES}
        dq = max(float(np.max(np.abs(q1[s] - q0[s]))) for s in SIDES)
        t_arms = max(dq / 0.4 * 1.875, 1.0)
        e = self._estimate()
        hold_pos = frames.nwu_to_ned(self._p_ref_nwu).tolist() if hasattr(self, "_p_ref_nwu") else list(e.position_ned)
        t0 = self._now()
        nxt = t0
        while self._now() - t0 < t_arms + 0.5:
            self._check_stop()
            est = self._estimate()
            self._log_state(est)
            if self._guarded(est):
                sa = _min_jerk((self._now() - t0) / t_arms)
                for side in SIDES:
                    self._q_cmd[side] = q0[side] + (q1[side] - q0[side]) * sa
                self._send_joints(self._q_cmd["left"], self._q_cmd["right"])
                self._send_vehicle(hold_pos, [0.0, 0.0, 0.0], self._yaw_ref_ned)
            nxt = self._tick(nxt)
        self.policy.left_offboard()

        def each() -> None:
            est = self._estimate()
            self._log_state(est)
            self._send_joints(self._q_cmd["left"], self._q_cmd["right"])

        self._run_request(land_request(), each)
        self._wait("landing and auto-disarm", lambda: tm.heartbeat is not None and not tm.heartbeat.armed,
                   self.opts.phase_timeout_s, each)
        self._event(EventCode.VEHICLE_LANDED, "landed and disarmed")
