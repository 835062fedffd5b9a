"""Semantic checks: what needs the whole mission and the robot model, after the structure is valid.

    issues = check_semantics("x.yaml", lines, mission, platform_model(mission.platform))

The checks: connection strings (MAVLink URL, Zenoh endpoint and namespace); rates (setpoints
above PX4's 2 Hz offboard proof of life); trajectories (waypoint times, orientations, circle
planes, that they build); tasks (unique names, safety tasks set-based, threshold order
lower safety < lower activation <= upper activation < upper safety, joint names and ranges
from the platform's URDF, references to trajectories in the frame the task needs, a
non-degenerate virtual wall, eq. 24; base-optimization components, eq. 46 and section 6.4);
weights; initial joints within range; phase order (takeoff ... land, reachability); success
criteria naming existing tasks. Each issue names the line and the allowed values. ``model``
None (the robot model could not be read) skips the joint checks.
"""

from __future__ import annotations

import math
from typing import Any

from companion.missions import schema as S
from companion.missions.issues import MissionIssue
from companion.missions.platforms import PlatformModel
from companion.missions.references import build_trajectory
from companion.missions.trajectories import TrajectoryError
from companion.missions.yaml_lines import DataPath, fmt_path, line_of

__all__ = ["ALLOWED_LINK_URLS", "SemanticChecker", "check_semantics"]

ALLOWED_LINK_URLS = (
    "udpin://HOST:PORT, udpout://HOST:PORT, tcpout://HOST:PORT, tcpin://HOST:PORT, serial:///dev/ttyUSB0:BAUD"
)


def check_semantics(
    file: str, lines: dict[DataPath, int], mission: S.Mission, model: PlatformModel | None
) -> list[MissionIssue]:
    """Every semantic issue of a structurally valid ``mission`` read from ``file`` (unsorted)."""
    return SemanticChecker(file, lines, mission, model).run()


class SemanticChecker:
    """The semantic checks of one mission; :meth:`run` runs them all and returns the issues."""

    def __init__(self, file: str, lines: dict[DataPath, int], mission: S.Mission, model: PlatformModel | None) -> None:
        self.file = file
        self.lines = lines
        self.m = mission
        self.model = model
        self.issues: list[MissionIssue] = []

    def err(self, path: DataPath, message: str) -> None:
        self.issues.append(MissionIssue(self.file, line_of(self.lines, path), fmt_path(path), message))

    # ---------------------------------------------------------------- run all
    def run(self) -> list[MissionIssue]:
        self.connection()
        self.rates()
        self.trajectories()
        self.tasks()
        self.weights()
        self.initial()
        self.ik()
        self.phases()
        self.success()
        return self.issues

    def connection(self) -> None:
        from aerial_interfaces.bus import BusConfigError, validate_endpoint, validate_namespace

        c = self.m.connection
        try:
            from companion.link.url import LinkUrlError, parse_link_url

            parse_link_url(c.mavlink_url)
        except LinkUrlError as e:
            self.err(("connection", "mavlink_url"), f"{e.reason}; allowed forms: {ALLOWED_LINK_URLS}, got {c.mavlink_url!r}")
        if c.zenoh_connect is not None:
            try:
                validate_endpoint(c.zenoh_connect, "zenoh_connect")
            except BusConfigError as e:
                self.err(("connection", "zenoh_connect"), str(e).removeprefix("zenoh_connect "))
        try:
            validate_namespace(c.namespace)
        except BusConfigError:
            self.err(
                ("connection", "namespace"),
                f"must be letters, digits, '_' or '-', optionally separated by '/', got {c.namespace!r}",
            )

    def rates(self) -> None:
        r = self.m.rates
        if not r.setpoint_hz > 2.0:
            self.err(("rates", "setpoint_hz"), f"must be above 2 Hz (PX4 offboard proof of life), got {r.setpoint_hz:g}")
        if r.setpoint_hz > r.control_hz:
            self.err(
                ("rates", "setpoint_hz"),
                f"must not exceed control_hz ({r.control_hz:g}), got {r.setpoint_hz:g}",
            )

    # ---------------------------------------------------------------- trajectories
    def trajectories(self) -> None:
        for name, tr in self.m.trajectories.items():
            base: DataPath = ("trajectories", name)
            if name == "initial":
                self.err(base, "'initial' is a reserved reference keyword; choose another name")
            if isinstance(tr, S.WaypointsTrajectorySpec):
                wps = tr.waypoints
                for i in range(1, len(wps)):
                    if not wps[i].t_s > wps[i - 1].t_s:
                        self.err(
                            base + ("waypoints", i, "t_s"),
                            f"must be after the previous waypoint's ({wps[i - 1].t_s:g} s), got {wps[i].t_s:g}",
                        )
                with_ori = [w.orientation is not None for w in wps]
                if any(with_ori) and not all(with_ori):
                    i = with_ori.index(not with_ori[0])
                    self.err(
                        base + ("waypoints", i, "orientation"),
                        "give an orientation on every waypoint or on none "
                        f"(waypoint 0 {'has' if with_ori[0] else 'has none'})",
                    )
                if tr.blend_s is not None and tr.interpolation != "linear_blend":
                    self.err(base + ("blend_s",), "only allowed with interpolation: linear_blend")
            else:
                if (tr.plane is None) == (tr.axis is None):
                    self.err(base, "give exactly one of plane (xy, yz, zx, xz) or axis [x, y, z]")
                elif tr.axis is not None and math.hypot(*tr.axis) < 1e-9:
                    self.err(base + ("axis",), "must not be the zero vector")
                if tr.period_s == 0:
                    self.err(base + ("period_s",), "must be non-zero (negative runs backwards), got 0")
            if not self.issues_at(base):
                try:
                    build_trajectory(tr)
                except TrajectoryError as e:
                    field, _, rest = str(e).partition(": ")
                    self.err(base + (field,) if field == "blend_s" else base, rest or str(e))

    def issues_at(self, path: DataPath) -> bool:
        p = fmt_path(path)
        return any(i.path == p or i.path.startswith(p + ".") or i.path.startswith(p + "[") for i in self.issues)

    # ---------------------------------------------------------------- tasks
    def tasks(self) -> None:
        seen: dict[str, int] = {}
        for i, t in enumerate(self.m.tasks):
            base: DataPath = ("tasks", i)
            if t.name in seen:
                self.err(base + ("name",), f"duplicate task name {t.name!r} (first used by tasks[{seen[t.name]}])")
            else:
                seen[t.name] = i
            if t.role == "safety" and t.type not in S.SET_BASED_TYPES:
                self.err(
                    base + ("role",),
                    f"safety tasks must be set-based ({', '.join(sorted(S.SET_BASED_TYPES))}); "
                    f"a {t.type} task may be operational or optimization",
                )
            if t.type in S.SET_BASED_TYPES:
                self.thresholds(base, t)
            check = getattr(self, f"task_{t.type}", None)
            if check is not None:
                check(base, t)

    def thresholds(self, base: DataPath, t: Any) -> None:
        th: S.Thresholds = t.thresholds
        p = base + ("thresholds",)
        ls, la, ua, us = th.lower_safety, th.lower_activation, th.upper_activation, th.upper_safety
        if (ls is None) != (la is None):
            missing = "lower_activation" if la is None else "lower_safety"
            self.err(p + (missing,), "required: a side needs both its safety and activation thresholds")
            return
        if (us is None) != (ua is None):
            missing = "upper_activation" if ua is None else "upper_safety"
            self.err(p + (missing,), "required: a side needs both its safety and activation thresholds")
            return
        if ls is None and us is None:
            self.err(p, "a set-based task needs at least one side: lower_safety and lower_activation, "
                        "or upper_activation and upper_safety")
            return
        if ls is not None and la is not None and not ls < la:
            self.err(p + ("lower_activation",), f"must be above lower_safety ({ls:g}), got {la:g}")
        if us is not None and ua is not None and not ua < us:
            self.err(p + ("upper_activation",), f"must be below upper_safety ({us:g}), got {ua:g}")
        if la is not None and ua is not None and not la <= ua:
            self.err(p + ("upper_activation",), f"must not be below lower_activation ({la:g}), got {ua:g}")

    def task_joint_limit(self, base: DataPath, t: S.JointLimitTask) -> None:
        if self.model is None:
            return
        j = self.model.joints.get(t.joint)
        if j is None or j.side is None:
            arm = [n for n, ji in self.model.joints.items() if ji.side is not None]
            self.err(base + ("joint",), f"unknown arm joint {t.joint!r} in {self.model.urdf_path.name}; "
                                         f"allowed: {', '.join(arm)}")
            return
        th = t.thresholds
        p = base + ("thresholds",)
        if th.lower_safety is not None and th.lower_safety < j.lower - 1e-9:
            self.err(p + ("lower_safety",), f"must be within the range of joint {j.name} "
                                            f"[{j.lower:g}, {j.upper:g}] rad, got {th.lower_safety:g}")
        if th.upper_safety is not None and th.upper_safety > j.upper + 1e-9:
            self.err(p + ("upper_safety",), f"must be within the range of joint {j.name} "
                                            f"[{j.lower:g}, {j.upper:g}] rad, got {th.upper_safety:g}")

    def task_virtual_wall(self, base: DataPath, t: S.VirtualWallTask) -> None:
        a = [t.p2[k] - t.p1[k] for k in range(3)]
        b = [t.p3[k] - t.p1[k] for k in range(3)]
        n = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
        if math.hypot(*n) < 1e-9:
            self.err(base + ("p3",), "p1, p2 and p3 must not be collinear: they define the wall's plane (eq. 24)")

    def _reference(self, base: DataPath, t: Any, *, need_orientation: bool, frames: tuple[str, ...] | None) -> None:
        ref = t.reference
        p = base + ("reference",)
        if isinstance(ref, str):
            if ref == "initial":
                return
            tr = self.m.trajectories.get(ref)
            if tr is None:
                names = ", ".join(["initial", *self.m.trajectories]) or "initial"
                self.err(p, f"unknown trajectory {ref!r}; allowed: {names}")
                return
            frame = tr.frame
            has_ori = (
                tr.orientation is not None
                if isinstance(tr, S.CircleTrajectorySpec)
                else tr.waypoints[0].orientation is not None
            )
            where = f"trajectory {ref!r}"
        else:
            frame = ref.frame
            has_ori = ref.orientation is not None
            where = "the constant reference"
        if frames is not None and frame not in frames:
            self.err(p, f"{where} is in frame {frame!r}; a {t.type} task needs {' or '.join(frames)}")
        if need_orientation and not has_ori:
            self.err(p, f"{where} has no orientation; a {t.type} task needs one (quaternion_wxyz or rpy_deg)")

    def task_global_pose(self, base: DataPath, t: S.GlobalPoseTask) -> None:
        self._reference(base, t, need_orientation=True, frames=S.WORLD_FRAMES)

    def task_arm_pose(self, base: DataPath, t: S.ArmPoseTask) -> None:
        self._reference(base, t, need_orientation=True, frames=(f"{t.ee}_arm_base",))

    def task_ee_position(self, base: DataPath, t: S.EePositionTask) -> None:
        self._reference(base, t, need_orientation=False, frames=(*S.WORLD_FRAMES, f"{t.ee}_arm_base"))
        self._gain_len(base + ("gain",), t.gain, 3)

    def task_relative_pose(self, base: DataPath, t: S.RelativePoseTask) -> None:
        if isinstance(t.reference, str) and t.reference != "initial":
            self.err(base + ("reference",), f"must be 'initial' or a constant pose, got {t.reference!r}")
        elif not isinstance(t.reference, str):
            self._reference(base, t, need_orientation=True, frames=("left_arm_base",))

    def task_field_of_view(self, base: DataPath, t: S.FieldOfViewTask) -> None:
        if t.camera == t.target:
            self.err(base + ("target",), f"must be the other end effector than camera ({t.camera!r}), got {t.target!r}")
        if math.hypot(*t.axis) < 1e-9:
            self.err(base + ("axis",), "must not be the zero vector")
        self._gain_len(base + ("gain",), t.gain, 3)

    def task_base_optimization(self, base: DataPath, t: S.BaseOptimizationTask) -> None:
        if len(t.desired_position_m) != len(t.select_position):
            self.err(base + ("desired_position_m",),
                     f"needs one value per select_position entry ({len(t.select_position)}), got {len(t.desired_position_m)}")
        if len(t.desired_orientation_deg) != len(t.select_orientation):
            self.err(base + ("desired_orientation_deg",),
                     f"needs one value per select_orientation entry ({len(t.select_orientation)}), "
                     f"got {len(t.desired_orientation_deg)}")
        for k, name in enumerate(t.select_position):
            if name in t.select_position[:k]:
                self.err(base + ("select_position", k), f"{name!r} is selected twice")
        for k, name in enumerate(t.select_orientation):
            if name in t.select_orientation[:k]:
                self.err(base + ("select_orientation", k), f"{name!r} is selected twice")
        if not t.select_position and not t.select_orientation:
            self.err(base + ("select_position",), "select at least one component (eq. 46)")
        if self.m.platform == "aerial_dual_arm":
            for k, name in enumerate(t.select_orientation):
                if name in ("roll", "pitch"):
                    self.err(base + ("select_orientation", k),
                             f"{name} of the aerial platform is not controllable (section 6.4); allowed: yaw")
        self._gain_len(base + ("gain",), t.gain, len(t.select_position) + len(t.select_orientation))

    def _gain_len(self, path: DataPath, gain: Any, n: int) -> None:
        if isinstance(gain, list) and len(gain) != n:
            self.err(path, f"needs 1 or {n} values, got {len(gain)}")

    # ---------------------------------------------------------------- weights, initial
    def weights(self) -> None:
        w = self.m.weights
        self._gain_len(("weights", "base"), w.base, 4)
        if self.model is not None:
            for side in ("left", "right"):
                self._gain_len(("weights", f"{side}_arm"), getattr(w, f"{side}_arm"), len(self.model.arm_joints(side)))

    def initial(self) -> None:
        ini = self.m.initial
        if self.m.platform == "movo" and ini.base is None:
            self.err(("initial", "base") if ("initial",) in self.lines else ("initial",),
                     "required field is missing: the movo needs its initial base pose (position_m, yaw_deg)")
        if self.m.platform == "aerial_dual_arm" and ini.base is not None:
            self.err(("initial", "base"), "not allowed on aerial_dual_arm: the vehicle starts where it is "
                                          "and flies with takeoff and move_to_start")
        if self.model is None:
            return
        for name, q in ini.joints.items():
            j = self.model.joints.get(name)
            if j is None:
                self.err(("initial", "joints", name),
                         f"unknown joint {name!r}; allowed: {', '.join(self.model.joints)}")
            elif not j.lower - 1e-9 <= q <= j.upper + 1e-9:
                self.err(("initial", "joints", name), f"must be within the joint's range [{j.lower:g}, {j.upper:g}], got {q:g}")

    def ik(self) -> None:
        if self.m.platform == "movo" and self.m.ik.vehicle_pose != "measured":
            self.err(("ik", "vehicle_pose"), "applies to aerial_dual_arm only: the movo's base is not a "
                                             "separate vehicle with its own tracking loop; allowed: measured")

    # ---------------------------------------------------------------- phases
    def phases(self) -> None:
        ph = self.m.phases
        if self.m.platform == "movo":
            for i, p in enumerate(ph):
                if p.type not in ("execute", "hold"):
                    self.err(("phases", i, "type"),
                             f"{p.type!r} is not a phase of the movo platform (a ground robot); allowed: execute, hold")
        else:
            airborne = False
            landed_at: int | None = None
            for i, p in enumerate(ph):
                path: DataPath = ("phases", i, "type")
                if landed_at is not None:
                    self.err(path, f"nothing may follow land (phases[{landed_at}]); got {p.type!r}")
                    continue
                if p.type == "takeoff":
                    if airborne:
                        self.err(path, "the vehicle is already in the air: only one takeoff before a land")
                    airborne = True
                elif p.type == "land":
                    if not airborne:
                        self.err(path, "land needs the vehicle in the air: put a takeoff phase before it")
                    landed_at = i
                elif not airborne:
                    self.err(path, f"{p.type} needs the vehicle in the air: put a takeoff phase before it")
                    airborne = True  # report once
                if p.type == "move_to_start" and p.position_ned[2] >= 0.0:
                    self.err(("phases", i, "position_ned"),
                             f"z is down in NED: the start must be above the ground (z < 0), got z = {p.position_ned[2]:g}")
            if landed_at is None:
                self.err(("phases",), "an aerial mission must end with a land phase")
        if not any(p.type == "execute" for p in ph):
            self.err(("phases",), "needs at least one execute phase (the one that runs the tasks)")

    def success(self) -> None:
        names = [t.name for t in self.m.tasks]
        total = self.m.execute_duration_s()
        for i, c in enumerate(self.m.success.tracking):
            if c.task not in names:
                self.err(("success", "tracking", i, "task"), f"unknown task {c.task!r}; allowed: {', '.join(names)}")
            if c.after_s >= total > 0:
                self.err(("success", "tracking", i, "after_s"),
                         f"must be before the end of execution ({total:g} s), got {c.after_s:g}")
