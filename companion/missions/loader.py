"""Load and validate a mission file, with errors that name the file, the line and the field.

    mission = load_mission("missions/takeoff_arms_land.yaml")   # raises MissionError
    issues = check_mission_text(text, "x.yaml")                  # a list, empty when valid

Every :class:`MissionIssue` reads like ``missions/x.yaml:12: tasks[3].thresholds.lower_activation:
must be above lower_safety (-1.4), got -1.6``. Validation runs in two passes: the structure
(pydantic, :mod:`companion.missions.schema`: types, ranges, unknown keys with the allowed ones
listed), then the semantics that need the whole mission and the robot model (threshold order,
joint names and ranges from the platform's URDF, references to trajectories and their frames,
phase order and reachability, success criteria, connection strings).
"""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from aerial_interfaces.description import UrdfError, dual_arm_urdf_path, urdf_joints
from companion.missions import schema as S
from companion.missions.trajectories import (
    CircleTrajectory,
    ConstantPose,
    Trajectory,
    TrajectoryError,
    WaypointTrajectory,
)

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

Path_ = tuple[str | int, ...]
_ALLOWED_URLS = "udpin://HOST:PORT, udpout://HOST:PORT, tcpout://HOST:PORT, tcpin://HOST:PORT, serial:///dev/ttyUSB0:BAUD"


@dataclass(frozen=True)
class MissionIssue:
    """One problem in a mission file: where it is and what is allowed."""

    file: str
    line: int
    path: str
    message: str

    def __str__(self) -> str:
        where = f"{self.path}: " if self.path else ""
        return f"{self.file}:{self.line}: {where}{self.message}"


class MissionError(ValueError):
    """A mission does not validate; ``issues`` lists every problem found."""

    def __init__(self, issues: list[MissionIssue]) -> None:
        self.issues = issues
        super().__init__("\n".join(str(i) for i in issues))


# --------------------------------------------------------------------------- robot models
@dataclass(frozen=True)
class JointInfo:
    """A movable joint of the URDF: its range (rad or m) and which block it belongs to."""

    name: str
    lower: float
    upper: float
    side: str | None  # "left", "right", or None (base / torso)


@dataclass(frozen=True)
class PlatformModel:
    """What the validator needs from a platform's URDF."""

    platform: str
    urdf_path: Path
    joints: dict[str, JointInfo]

    def arm_joints(self, side: str) -> list[str]:
        return [j.name for j in self.joints.values() if j.side == side]


def _parse_urdf(platform: str, path: Path) -> PlatformModel:
    joints = {j.name: JointInfo(j.name, j.lower_rad, j.upper_rad, j.side) for j in urdf_joints(path)}
    return PlatformModel(platform, path, joints)


def _movo_model() -> PlatformModel:
    """The Movo's joints from companion.models.movo (its kinematics are built from a DH table,
    with no URDF): left_joint_1..7 and right_joint_1..7, limits in rad (continuous: infinite)."""
    from companion.models import movo

    joints: dict[str, JointInfo] = {}
    for side in ("left", "right"):
        for i, lim in enumerate(movo.JACO2_LIMITS_DEG, start=1):
            lo, hi = (-math.inf, math.inf) if lim is None else (math.radians(lim[0]), math.radians(lim[1]))
            joints[f"{side}_joint_{i}"] = JointInfo(f"{side}_joint_{i}", lo, hi, side)
    return PlatformModel("movo", Path(movo.__file__), joints)


def platform_model(platform: str, urdf_path: str | Path | None = None) -> PlatformModel:
    """The joints of ``platform``: the aerial dual arm from aerial_interfaces/urdf/dual_arm.urdf, the Movo from
    companion.models.movo; or from the URDF at ``urdf_path`` when given."""
    if urdf_path is not None:
        return _parse_urdf(platform, Path(urdf_path))
    if platform == "aerial_dual_arm":
        return _parse_urdf(platform, dual_arm_urdf_path())
    return _movo_model()


# --------------------------------------------------------------------------- YAML with lines
class _Dup(Exception):
    def __init__(self, key: str, line: int, first: int) -> None:
        self.key, self.line, self.first = key, line, first


def _compose(text: str) -> tuple[Any, dict[Path_, int]]:
    """Parse YAML into plain Python data and the line (1-based) of every key and list item."""
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        lines: dict[Path_, int] = {(): 1}

        def build(n: yaml.Node, path: Path_) -> Any:
            if isinstance(n, yaml.MappingNode):
                explicit = {id(kn) for kn, _ in n.value if kn.tag != "tag:yaml.org,2002:merge"}
                loader.flatten_mapping(n)  # YAML merge keys (<<: *anchor), as safe_load does
                out: dict[Any, Any] = {}
                from_merge: set[Any] = set()
                for kn, vn in n.value:
                    key = loader.construct_object(kn, deep=True)
                    if not isinstance(key, str | int | float | bool) or key is None:
                        key = str(key)
                    if key in out and key not in from_merge:
                        # two explicit keys (merged ones come first and are overridden, as in PyYAML)
                        raise _Dup(_fmt_path(path + (key,)), kn.start_mark.line + 1, lines[path + (key,)])
                    from_merge.discard(key)
                    if id(kn) not in explicit:
                        from_merge.add(key)
                    lines[path + (key,)] = kn.start_mark.line + 1
                    out[key] = build(vn, path + (key,))
                return out
            if isinstance(n, yaml.SequenceNode):
                items = []
                for i, item in enumerate(n.value):
                    lines[path + (i,)] = item.start_mark.line + 1
                    items.append(build(item, path + (i,)))
                return items
            return loader.construct_object(n, deep=True)

        data = None if node is None else build(node, ())
        return data, lines
    finally:
        loader.dispose()


def _fmt_path(path: Iterable[str | int]) -> str:
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out


def _line_of(lines: dict[Path_, int], path: Path_) -> int:
    for k in range(len(path), -1, -1):
        if path[:k] in lines:
            return lines[path[:k]]
    return 1


# --------------------------------------------------------------------------- pydantic errors
def _unwrap(tp: Any) -> Any:
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _tags(tp: Any) -> list[str]:
    if typing.get_origin(tp) is typing.Annotated:
        return [m.tag for m in typing.get_args(tp)[1:] if hasattr(m, "tag")]
    return []


def _step(tp: Any, elem: Any) -> Any:
    """The type reached from ``tp`` by one element of a pydantic error location."""
    tp = _unwrap(tp)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        members = [m for m in typing.get_args(tp) if m is not type(None)]
        for m in members:
            base = _unwrap(m)
            if elem in _tags(m):
                return m
            if isinstance(base, type) and issubclass(base, BaseModel) and "type" in base.model_fields:
                lit = typing.get_args(base.model_fields["type"].annotation)
                if elem in lit:
                    return base
        # An Optional[...] steps into its only member.
        if len(members) == 1:
            return _step(members[0], elem)
        return tp
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        if isinstance(elem, str) and elem in tp.model_fields:
            return tp.model_fields[elem].annotation
        return tp
    if origin in (list, tuple) and isinstance(elem, int):
        return typing.get_args(tp)[0]
    if origin is dict:
        return typing.get_args(tp)[1]
    return tp


def _model_fields_at(loc: tuple[Any, ...]) -> list[str] | None:
    tp: Any = S.Mission
    for e in loc:
        tp = _step(tp, e)
    base = _unwrap(tp)
    if typing.get_origin(base) in (typing.Union, types.UnionType):
        ms = [_unwrap(m) for m in typing.get_args(base) if m is not type(None)]
        if len(ms) == 1:
            base = ms[0]
    if isinstance(base, type) and issubclass(base, BaseModel):
        return list(base.model_fields)
    return None


def _union_tags_at(loc: tuple[Any, ...]) -> list[str]:
    tp: Any = S.Mission
    for e in loc:
        tp = _step(tp, e)
    base = _unwrap(tp)
    out: list[str] = []
    for m in typing.get_args(base):
        mm = _unwrap(m)
        if isinstance(mm, type) and issubclass(mm, BaseModel) and "type" in mm.model_fields:
            out.extend(typing.get_args(mm.model_fields["type"].annotation))
    return out


def _data_path(data: Any, loc: tuple[Any, ...], missing: bool) -> Path_:
    """Turn a pydantic location (which includes union tags) into a path in the data."""
    path: list[str | int] = []
    cur = data
    for i, e in enumerate(loc):
        if isinstance(cur, dict) and e in cur:
            path.append(e)
            cur = cur[e]
        elif isinstance(cur, list) and isinstance(e, int) and 0 <= e < len(cur):
            path.append(e)
            cur = cur[e]
        elif missing and i == len(loc) - 1 and isinstance(cur, dict):
            path.append(e)
        # else: a union tag, which has no counterpart in the data
    return tuple(path)


def _short(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def _translate(err: dict[str, Any], data: Any) -> tuple[Path_, str]:
    kind = err["type"]
    loc = tuple(err["loc"])
    path = _data_path(data, loc, missing=(kind == "missing"))
    ctx = err.get("ctx") or {}
    if kind == "missing":
        return path, "required field is missing"
    if kind == "extra_forbidden":
        allowed = _model_fields_at(loc[:-1]) or []
        return path, f"unknown key {str(loc[-1])!r}; allowed keys: {', '.join(allowed)}"
    if kind == "union_tag_invalid":
        exp = ctx.get("expected_tags", "")
        return path + ("type",), f"unknown type {ctx.get('tag')!r}; allowed: {exp}"
    if kind == "union_tag_not_found":
        tags = _union_tags_at(loc)
        return path + ("type",), "required field is missing; allowed: " + ", ".join(
            repr(t) for t in tags
        )
    msg = str(err.get("msg", "invalid"))
    msg = msg.removeprefix("Value error, ")
    if msg.startswith("Input should be"):
        msg = "must be" + msg[len("Input should be") :]
    return path, f"{msg}, got {_short(err.get('input'))}"


# --------------------------------------------------------------------------- semantics
class _Checker:
    def __init__(self, file: str, lines: dict[Path_, int], mission: S.Mission, model: PlatformModel | None) -> None:
        self.file = file
        self.lines = lines
        self.m = mission
        self.model = model
        self.issues: list[MissionIssue] = []

    def err(self, path: Path_, message: str) -> None:
        self.issues.append(MissionIssue(self.file, _line_of(self.lines, path), _fmt_path(path), message))

    # ---------------------------------------------------------------- run all
    def run(self) -> list[MissionIssue]:
        self.connection()
        self.rates()
        self.trajectories()
        self.tasks()
        self.weights()
        self.initial()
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
            self.err(("connection", "mavlink_url"), f"{e.reason}; allowed forms: {_ALLOWED_URLS}, got {c.mavlink_url!r}")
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
            base: Path_ = ("trajectories", name)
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

    def issues_at(self, path: Path_) -> bool:
        p = _fmt_path(path)
        return any(i.path == p or i.path.startswith(p + ".") or i.path.startswith(p + "[") for i in self.issues)

    # ---------------------------------------------------------------- tasks
    def tasks(self) -> None:
        seen: dict[str, int] = {}
        for i, t in enumerate(self.m.tasks):
            base: Path_ = ("tasks", i)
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

    def thresholds(self, base: Path_, t: Any) -> None:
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

    def task_joint_limit(self, base: Path_, t: S.JointLimitTask) -> None:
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

    def task_virtual_wall(self, base: Path_, t: S.VirtualWallTask) -> None:
        a = [t.p2[k] - t.p1[k] for k in range(3)]
        b = [t.p3[k] - t.p1[k] for k in range(3)]
        n = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
        if math.hypot(*n) < 1e-9:
            self.err(base + ("p3",), "p1, p2 and p3 must not be collinear: they define the wall's plane (eq. 24)")

    def _reference(self, base: Path_, t: Any, *, need_orientation: bool, frames: tuple[str, ...] | None) -> None:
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

    def task_global_pose(self, base: Path_, t: S.GlobalPoseTask) -> None:
        self._reference(base, t, need_orientation=True, frames=S.WORLD_FRAMES)

    def task_arm_pose(self, base: Path_, t: S.ArmPoseTask) -> None:
        self._reference(base, t, need_orientation=True, frames=(f"{t.ee}_arm_base",))

    def task_ee_position(self, base: Path_, t: S.EePositionTask) -> None:
        self._reference(base, t, need_orientation=False, frames=(*S.WORLD_FRAMES, f"{t.ee}_arm_base"))
        self._gain_len(base + ("gain",), t.gain, 3)

    def task_relative_pose(self, base: Path_, t: S.RelativePoseTask) -> None:
        if isinstance(t.reference, str) and t.reference != "initial":
            self.err(base + ("reference",), f"must be 'initial' or a constant pose, got {t.reference!r}")
        elif not isinstance(t.reference, str):
            self._reference(base, t, need_orientation=True, frames=("left_arm_base",))

    def task_field_of_view(self, base: Path_, t: S.FieldOfViewTask) -> None:
        if t.camera == t.target:
            self.err(base + ("target",), f"must be the other end effector than camera ({t.camera!r}), got {t.target!r}")
        if math.hypot(*t.axis) < 1e-9:
            self.err(base + ("axis",), "must not be the zero vector")
        self._gain_len(base + ("gain",), t.gain, 3)

    def task_base_optimization(self, base: Path_, t: S.BaseOptimizationTask) -> None:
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

    def _gain_len(self, path: Path_, gain: Any, n: int) -> None:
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
                path: Path_ = ("phases", i, "type")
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


# --------------------------------------------------------------------------- public API
def check_mission_text(
    text: str, file: str = "<mission>", *, urdf_path: str | Path | None = None
) -> tuple[S.Mission | None, list[MissionIssue]]:
    """Validate mission text. Returns the mission (None if invalid) and every issue found."""
    try:
        data, lines = _compose(text)
    except _Dup as d:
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
        issues = []
        for err in e.errors():
            path, msg = _translate(dict(err), data)
            issues.append(MissionIssue(file, _line_of(lines, path), _fmt_path(path), msg))
        issues.sort(key=lambda i: i.line)
        return None, issues
    model: PlatformModel | None = None
    issues: list[MissionIssue] = []
    try:
        model = platform_model(mission.platform, urdf_path)
    except (OSError, UrdfError, ImportError) as e:
        issues.append(MissionIssue(file, _line_of(lines, ("platform",)), "platform",
                                   f"cannot read the {mission.platform} robot model: {e}"))
    issues += _Checker(file, lines, mission, model).run()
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


def build_trajectory(spec: S.WaypointsTrajectorySpec | S.CircleTrajectorySpec) -> Trajectory:
    """The evaluable trajectory of a spec (times from the start of execution, in ``spec.frame``).

    For ``relative: true`` wrap the result in :class:`~companion.missions.trajectories.AnchoredTrajectory`
    with the task's value when execution starts.
    """
    if isinstance(spec, S.WaypointsTrajectorySpec):
        quats = None
        if spec.waypoints[0].orientation is not None:
            quats = [w.orientation.as_quaternion_wxyz() for w in spec.waypoints if w.orientation]
        return WaypointTrajectory(
            [w.t_s for w in spec.waypoints],
            [w.position for w in spec.waypoints],
            quats,
            interpolation=spec.interpolation,
            blend_s=spec.blend_s,
            frame=spec.frame,
        )
    return CircleTrajectory(
        spec.center,
        spec.radius_m,
        spec.period_s,
        start_angle_rad=math.radians(spec.start_angle_deg),
        plane=spec.plane,
        axis=spec.axis,
        start_s=spec.start_s,
        ramp_s=spec.ramp_s,
        quaternion_wxyz=None if spec.orientation is None else spec.orientation.as_quaternion_wxyz(),
        frame=spec.frame,
    )


def build_reference(mission: S.Mission, task: Any) -> Trajectory | None:
    """The reference trajectory of a task: a trajectory, a constant, or None for ``initial``
    (the loop then holds the task's value at the start of execution) and for tasks without one."""
    ref = getattr(task, "reference", None)
    if ref is None or ref == "initial":
        return None
    if isinstance(ref, S.ConstantReference):
        q = None if ref.orientation is None else ref.orientation.as_quaternion_wxyz()
        return ConstantPose(ref.position, q, frame=ref.frame)
    return build_trajectory(mission.trajectories[ref])


def summarize(mission: S.Mission) -> list[str]:
    """Human-readable summary lines: platform, tasks (role, cooperation, priority), phases."""
    from companion.missions.schema import task_cooperation, task_priority, task_role

    out = [f"mission {mission.name}: platform {mission.platform}"]
    if mission.description:
        out.append(f"  {mission.description.strip().splitlines()[0]}")
    if mission.platform == "aerial_dual_arm":
        out.append(
            f"  rates: control {mission.rates.control_hz:g} Hz, setpoints {mission.rates.setpoint_hz:g} Hz; "
            f"mavlink {mission.connection.mavlink_url}, namespace {mission.connection.namespace}"
        )
    else:
        out.append(f"  rates: control {mission.rates.control_hz:g} Hz (in-process kinematic simulation)")
    out.append(f"  tasks ({len(mission.tasks)}), by priority (role, cooperation; * priority set in the file, else Table 1):")
    for t in mission.hierarchy():
        prio = f"{task_priority(t, mission.trajectories)}{'*' if t.priority is not None else ' '}"
        out.append(
            f"    {prio:>3}  {t.name:<28} {t.type:<17} "
            f"{task_role(t).name.lower():<12} {task_cooperation(t, mission.trajectories).name.lower()}"
        )
    out.append("  phases:")
    total = 0.0
    for i, p in enumerate(mission.phases):
        if p.type == "takeoff":
            detail = f"to {p.altitude_m:g} m"
        elif p.type == "move_to_start":
            detail = f"to NED {p.position_ned} yaw {p.yaw_deg:g} deg at <= {p.max_speed_m_s:g} m/s"
        elif p.type in ("execute", "hold"):
            detail = f"{p.duration_s:g} s"
            total += p.duration_s
        else:
            detail = ""
        out.append(f"    {i}  {p.type:<14} {detail}")
    out.append(f"  timed phases: {total:g} s")
    if mission.trajectories:
        out.append("  trajectories: " + ", ".join(
            f"{n} ({t.type}, {t.frame}{', relative' if t.relative else ''})" for n, t in mission.trajectories.items()))
    return out
