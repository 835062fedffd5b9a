"""The flight-log writer: an MCAP file of JSON messages with jsonschema schemas.

    with FlightLogWriter("flight-logs/run.mcap") as log:
        log.write_mission(mission, text, file="missions/x.yaml")
        log.phase_change(t, "takeoff")
        log.tasks(t, step, "execute", [TaskRecord(...), ...])
        ...
        log.close(success=True, reason="mission complete", steps=step)   # writes /summary

Times are passed by the caller in seconds (the sim clock when there is one) and become the MCAP
log and publish times in nanoseconds. Every topic has its own sequence counter (from 1).

Crash safety: the writer finishes the current chunk and flushes it to the file when the chunk
holds 0.5 s of log time or was opened 0.5 s of wall time ago, whichever comes first, and a
background thread flushes a stale chunk even when no message arrives; a crash therefore loses at
most the last 0.5 s (well within the one second the issue allows). :mod:`companion.flightlog.reader`
recovers every complete chunk of a file cut short.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.writer import CompressionType, Writer

from companion.errors import CompanionError
from companion.events import EventCode, failsafe_code, phase_code
from companion.flightlog.schemas import FOXGLOVE_LOG_LEVELS, TOPICS

__all__ = ["FlightLogWriter", "TaskRecord", "Transform", "LogWriteError", "LIBRARY", "FLUSH_PERIOD_S"]

#: The writer's library string in the MCAP header (the reader uses it to trust the topic order);
#: the number is the log format's version: 2 added the ``code`` of every ``/events`` record.
LIBRARY = "companion.flightlog/2"
#: Versions written with the same channel order (a reader may name their channels by it).
SAME_CHANNEL_ORDER = ("companion.flightlog/1", LIBRARY)
#: At most this much log time or wall time is buffered before a chunk is written (s).
FLUSH_PERIOD_S = 0.5


class LogWriteError(CompanionError, ValueError):
    """A value given to the writer cannot be logged (NaN, wrong shape); the message says which."""


@dataclass
class TaskRecord:
    """One task at one control step, as logged on ``/tasks`` (see docs/log-format.md)."""

    name: str
    type: str
    role: str
    cooperation: str
    priority: int
    value: Sequence[float]
    desired: Sequence[float]
    error: Sequence[float]
    active: bool = True


@dataclass
class Transform:
    """A frame in its parent: translation (m) and rotation quaternion (w, x, y, z)."""

    parent: str
    child: str
    translation: Sequence[float]
    quaternion_wxyz: Sequence[float] = field(default_factory=lambda: (1.0, 0.0, 0.0, 0.0))


def _ns(t: float) -> int:
    if not (isinstance(t, int | float) and math.isfinite(t)) or t < 0:
        raise LogWriteError(f"log time must be a finite number of seconds >= 0, got {t!r}")
    return int(round(t * 1e9))


def _floats(name: str, v: Any, n: int | None = None) -> list[float]:
    # fast path for the flat lists the control loop passes (called ~30 times a control step)
    out: list[float] | None = None
    if isinstance(v, list | tuple):
        try:
            out = [float(x) for x in v]
        except (TypeError, ValueError):
            out = None
    if out is None:
        out = np.asarray(v, dtype=float).reshape(-1).tolist()
    if n is not None and len(out) != n:
        raise LogWriteError(f"field {name!r} needs {n} numbers, got {len(out)}")
    if not all(map(math.isfinite, out)):
        raise LogWriteError(f"field {name!r} must be finite, got {out}")
    return out


def _as_list(v: Any) -> Any:
    """A task value as a JSON-able list (numpy arrays and tuples included), unchecked: the
    finiteness check is :meth:`FlightLogWriter.write`'s."""
    if isinstance(v, np.ndarray):
        return v.reshape(-1).tolist()
    return list(v)


def _non_finite_path(obj: Any, path: str = "") -> str | None:
    """Where the first NaN or infinity in a message is (``tasks[2].error[0]``), or None."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else (path or "<value>")
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            found = _non_finite_path(v, f"{path}.{k}" if path else str(k))
            if found:
                return found
    elif isinstance(obj, list | tuple | np.ndarray):
        for i, v in enumerate(obj):
            found = _non_finite_path(float(v) if isinstance(v, np.floating) else v, f"{path}[{i}]")
            if found:
                return found
    return None


_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def _stamp(t: float) -> dict[str, int]:
    ns = _ns(t)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _arm(name: str, a: Mapping[str, Any]) -> dict[str, list[float]]:
    return {
        "position": _floats(f"{name}.position", a.get("position", [])),
        "velocity": _floats(f"{name}.velocity", a.get("velocity", [])),
    }


class FlightLogWriter:
    """Writes a flight log (see the module docstring and docs/log-format.md).

    Args:
        path: the .mcap file (parent directories are created).
        flush_period_s: bound on buffered log time and wall time (s), default 0.5.
        background_flush: run a thread that flushes a stale chunk when messages stop coming.
        wall_clock: monotonic clock (s), injectable for tests.
        compression: "zstd" (default) or "none".
    """

    def __init__(
        self,
        path: str | Path,
        *,
        flush_period_s: float = FLUSH_PERIOD_S,
        background_flush: bool = True,
        wall_clock: Callable[[], float] = time.monotonic,
        compression: str = "zstd",
    ) -> None:
        if not (0 < flush_period_s <= 1.0):
            raise LogWriteError(f"flush_period_s must be in (0, 1] s, got {flush_period_s}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        comp = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}.get(compression)
        if comp is None:
            raise LogWriteError(f"compression must be 'zstd' or 'none', got {compression!r}")
        self._w = Writer(self._file, chunk_size=4 * 1024 * 1024, compression=comp)
        self._w.start(profile="", library=LIBRARY)
        self._lock = threading.RLock()
        self._flush_period = float(flush_period_s)
        self._clock = wall_clock
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        # Channels in a fixed order, so a reader can name them even if their records are lost.
        for topic, spec in TOPICS.items():
            sid = self._w.register_schema(spec.schema_name, "jsonschema", json.dumps(spec.schema).encode())
            self._channels[topic] = self._w.register_channel(topic, "json", sid, {"schema": spec.schema_name})
            self._seq[topic] = 0
        self._file.flush()  # the header is on disk from the start
        self._chunk_t0: float | None = None  # log time of the first buffered message
        self._chunk_wall0: float | None = None
        self._last_t = 0.0
        self._closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if background_flush:
            self._thread = threading.Thread(target=self._flusher, name="flightlog-flush", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------------ plumbing
    def _flusher(self) -> None:
        # Polled every period/4 and flushed at 3/4 of the period, a chunk is never older than the
        # period when it reaches the file.
        while not self._stop.wait(self._flush_period / 4):
            self.flush_if_due(0.75 * self._flush_period)

    def flush_if_due(self, max_age_s: float | None = None) -> bool:
        """Flush the buffered chunk if it was opened ``max_age_s`` (default: the flush period) of
        wall time ago; True if it did."""
        age = self._flush_period if max_age_s is None else max_age_s
        with self._lock:
            if self._closed or self._chunk_wall0 is None:
                return False
            if self._clock() - self._chunk_wall0 >= age:
                self._flush()
                return True
            return False

    def _flush(self) -> None:
        self._w.flush()
        self._chunk_t0 = None
        self._chunk_wall0 = None

    def flush(self) -> None:
        """Write the buffered chunk to the file now."""
        with self._lock:
            if not self._closed:
                self._flush()

    def write(self, topic: str, t: float, message: dict[str, Any]) -> None:
        """Write one JSON message on ``topic`` at log time ``t`` (s). Prefer the typed methods."""
        if topic not in self._channels:
            raise LogWriteError(f"unknown topic {topic!r}; topics: {', '.join(self._channels)}")
        ns = _ns(t)
        # orjson encodes a control step's messages ~10x faster than json (the /tasks message is
        # the loop's largest cost after the IK); it writes NaN and infinities as null, so a null
        # in the output sends the message down the strict path, which refuses non-finite numbers
        # and names the field (a message with a legitimate None passes there too).
        try:
            data = orjson.dumps(message, option=_ORJSON_OPTIONS)
        except TypeError as e:
            raise LogWriteError(f"topic {topic}: message is not JSON: {e}") from None
        if b"null" in data:
            where = _non_finite_path(message)
            if where is not None:
                raise LogWriteError(f"topic {topic}: field {where!r} must be finite") from None
            try:
                data = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
            except (TypeError, ValueError) as e:
                raise LogWriteError(f"topic {topic}: message is not finite JSON: {e}") from None
        with self._lock:
            if self._closed:
                raise LogWriteError(f"the log {self.path} is closed")
            # A chunk that already holds a flush period of log time is written first.
            if self._chunk_t0 is not None and t - self._chunk_t0 >= self._flush_period:
                self._flush()
            self._seq[topic] += 1
            self._w.add_message(self._channels[topic], ns, data, ns, self._seq[topic])
            self.counts[topic] = self.counts.get(topic, 0) + 1
            self._last_t = max(self._last_t, float(t))
            if self._chunk_t0 is None:
                self._chunk_t0 = float(t)
                self._chunk_wall0 = self._clock()
            elif self._clock() - (self._chunk_wall0 or 0.0) >= self._flush_period:
                self._flush()

    # ------------------------------------------------------------------ typed topics
    def write_mission(
        self,
        mission: Any,
        text: str,
        *,
        file: str = "",
        t: float = 0.0,
        metadata: Mapping[str, str] | None = None,
    ) -> None:
        """``/mission``: the mission text, its hierarchy (with thresholds) and phases, once."""
        from companion.missions.loader import platform_model
        from companion.missions.schema import task_cooperation, task_frame, task_priority, task_role

        try:
            model = platform_model(mission.platform)
        except (OSError, ImportError, ValueError):
            model = None
        hierarchy = []
        for task in mission.hierarchy():
            entry: dict[str, Any] = {
                "name": task.name,
                "type": task.type,
                "role": task_role(task).name.lower(),
                "cooperation": task_cooperation(task, mission.trajectories).name.lower(),
                "priority": task_priority(task, mission.trajectories),
            }
            th = getattr(task, "thresholds", None)
            if th is not None:
                entry["thresholds"] = th.model_dump()
            if task.type == "joint_limit":
                entry["joint"] = task.joint
                if model is not None and task.joint in model.joints:
                    j = model.joints[task.joint]
                    entry["joint_range"] = [j.lower, j.upper]
            if task.type == "virtual_wall":
                entry["arm"] = task.arm
            ref = getattr(task, "reference", None)
            if isinstance(ref, str):
                entry["reference"] = ref
            frame = task_frame(task, mission.trajectories)
            if frame is not None:
                entry["frame"] = frame
            hierarchy.append(entry)
        msg = {
            "t": float(t),
            "name": mission.name,
            "platform": mission.platform,
            "file": file,
            "sha256": hashlib.sha256(text.encode()).hexdigest(),
            "text": text,
            "hierarchy": hierarchy,
            "phases": [p.model_dump() for p in mission.phases],
            "metadata": dict(metadata or {}),
        }
        self.write("/mission", t, msg)
        with self._lock:
            self._w.add_metadata("mission", {"name": mission.name, "platform": mission.platform, "file": file})
        self.flush()

    def tasks(self, t: float, step: int, phase: str, tasks: Iterable[TaskRecord | Mapping[str, Any]]) -> None:
        """``/tasks``: every task of the hierarchy at control step ``step``."""
        out = []
        for rec in tasks:
            r = rec if isinstance(rec, Mapping) else rec.__dict__
            out.append(
                {
                    "name": str(r["name"]),
                    "type": str(r["type"]),
                    "role": str(r["role"]),
                    "cooperation": str(r["cooperation"]),
                    "priority": int(r["priority"]),
                    "value": _as_list(r["value"]),
                    "desired": _as_list(r["desired"]),
                    "error": _as_list(r["error"]),
                    "active": bool(r.get("active", True)),
                }
            )
        msg = {"t": float(t), "step": int(step), "phase": str(phase), "tasks": out}
        try:
            self.write("/tasks", t, msg)
        except LogWriteError:
            for task in out:  # name the task and field (slow path, only on a bad value)
                for key in ("value", "desired", "error"):
                    _floats(f"{task['name']}.{key}", task[key])
            raise

    def state_estimate(
        self, t: float, position_ned: Any, velocity_ned: Any, quaternion_wxyz: Any, degraded: bool
    ) -> None:
        """``/state/estimate``: position (m) and velocity (m/s) NED, attitude FRD in NED."""
        self.write(
            "/state/estimate",
            t,
            {
                "t": float(t),
                "position_ned": _floats("position_ned", position_ned, 3),
                "velocity_ned": _floats("velocity_ned", velocity_ned, 3),
                "quaternion_wxyz": _floats("quaternion_wxyz", quaternion_wxyz, 4),
                "degraded": bool(degraded),
            },
        )

    def state_joints(self, t: float, left: Mapping[str, Any], right: Mapping[str, Any]) -> None:
        """``/state/joints``: ``left``/``right`` are ``{"position": rad, "velocity": rad/s}``."""
        self.write("/state/joints", t, {"t": float(t), "left": _arm("left", left), "right": _arm("right", right)})

    def setpoint_vehicle(self, t: float, position_ned: Any, velocity_ned: Any, yaw_rad: float) -> None:
        """``/setpoint/vehicle``: the LOCAL_NED setpoint sent to the autopilot."""
        self.write(
            "/setpoint/vehicle",
            t,
            {
                "t": float(t),
                "position_ned": _floats("position_ned", position_ned, 3),
                "velocity_ned": _floats("velocity_ned", velocity_ned, 3),
                "yaw": _floats("yaw", [yaw_rad], 1)[0],
            },
        )

    def setpoint_joints(self, t: float, left: Mapping[str, Any], right: Mapping[str, Any]) -> None:
        """``/setpoint/joints``: joint references sent to the arms, as ``state_joints``."""
        self.write("/setpoint/joints", t, {"t": float(t), "left": _arm("left", left), "right": _arm("right", right)})

    def heartbeat(
        self, t: float, *, custom_mode: int, base_mode: int, mode: str, armed: bool, system_status: int
    ) -> None:
        """``/mavlink/heartbeat``: the vehicle's HEARTBEAT with the PX4 mode name."""
        self.write(
            "/mavlink/heartbeat",
            t,
            {
                "t": float(t),
                "custom_mode": int(custom_mode),
                "base_mode": int(base_mode),
                "mode": str(mode),
                "armed": bool(armed),
                "system_status": int(system_status),
            },
        )

    def event(
        self, t: float, message: str, *, code: EventCode | str, level: str = "INFO", name: str = "companion",
        file: str = "", line: int = 0,
    ) -> None:
        """``/events`` as foxglove.Log, with the companion's ``code`` (:class:`companion.events.EventCode`,
        what readers match) beside the human-readable ``message``. ``level``: DEBUG, INFO, WARNING,
        ERROR, FATAL."""
        lv = FOXGLOVE_LOG_LEVELS.get(level.upper())
        if lv is None:
            raise LogWriteError(f"level must be one of {', '.join(FOXGLOVE_LOG_LEVELS)}, got {level!r}")
        try:
            code = EventCode(code)
        except ValueError:
            raise LogWriteError(f"unknown event code {code!r} (see companion/events.py)") from None
        self.write(
            "/events",
            t,
            {"timestamp": _stamp(t), "level": lv, "message": str(message), "name": name, "file": file,
             "line": int(line), "code": code.value},
        )

    def phase_change(self, t: float, phase: str, detail: str = "") -> None:
        """An event ``phase <name>`` (code ``phase.<name>``, name ``companion.phase``)."""
        try:
            code = phase_code(phase)
        except ValueError as exc:
            raise LogWriteError(str(exc)) from None
        self.event(t, f"phase {phase}" + (f": {detail}" if detail else ""), code=code, name="companion.phase")

    def task_activation(self, t: float, task: str, active: bool) -> None:
        """An event ``task <name> activated|deactivated`` (code ``task.activated|deactivated``,
        name ``companion.task``)."""
        self.event(t, f"task {task} {'activated' if active else 'deactivated'}",
                   code=EventCode.TASK_ACTIVATED if active else EventCode.TASK_DEACTIVATED, name="companion.task")

    def failsafe(self, t: float, kind: str, detail: str = "") -> None:
        """A failsafe event (code ``failsafe.<kind>``, level WARNING, name ``companion.failsafe``):
        ``failsafe <kind>: detail``."""
        try:
            code = failsafe_code(kind)
        except ValueError as exc:
            raise LogWriteError(str(exc)) from None
        self.event(t, f"failsafe {kind}" + (f": {detail}" if detail else ""), code=code, level="WARNING",
                   name="companion.failsafe")

    def truth(
        self,
        t: float,
        position_ned: Any,
        velocity_ned: Any,
        quaternion_wxyz: Any,
        joints: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        """``/truth``: simulator ground truth (HIL_STATE_QUATERNION) and arm servo states."""
        msg: dict[str, Any] = {
            "t": float(t),
            "position_ned": _floats("position_ned", position_ned, 3),
            "velocity_ned": _floats("velocity_ned", velocity_ned, 3),
            "quaternion_wxyz": _floats("quaternion_wxyz", quaternion_wxyz, 4),
        }
        if joints is not None:
            msg["joints"] = {s: _arm(s, joints[s]) for s in ("left", "right")}
        self.write("/truth", t, msg)

    def transforms(self, t: float, transforms: Iterable[Transform]) -> None:
        """``/tf``: one foxglove.FrameTransform per frame (translation m, rotation x, y, z, w)."""
        stamp = _stamp(t)
        for tr in transforms:
            p = _floats(f"{tr.child}.translation", tr.translation, 3)
            q = _floats(f"{tr.child}.quaternion_wxyz", tr.quaternion_wxyz, 4)
            self.write(
                "/tf",
                t,
                {
                    "timestamp": stamp,
                    "parent_frame_id": tr.parent,
                    "child_frame_id": tr.child,
                    "translation": {"x": p[0], "y": p[1], "z": p[2]},
                    "rotation": {"x": q[1], "y": q[2], "z": q[3], "w": q[0]},
                },
            )

    # ------------------------------------------------------------------ end
    def close(self, *, success: bool = True, reason: str = "", steps: int = 0, t: float | None = None) -> None:
        """Write ``/summary`` and finish the file (summary section and footer). Idempotent."""
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            te = self._last_t if t is None else float(t)
            counts = dict(self.counts)
            counts["/summary"] = counts.get("/summary", 0) + 1
            self.write(
                "/summary",
                te,
                {"t": te, "steps": int(steps), "success": bool(success), "reason": str(reason), "message_counts": counts},
            )
            self._w.finish()
            self._file.close()
            self._closed = True

    def abandon(self) -> None:
        """Flush what is buffered and close the file without a summary (as a crash would leave it,
        minus the lost chunk); for tests and emergency exits."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            if not self._closed:
                self._w.flush()
                self._file.close()
                self._closed = True

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.close(success=False, reason=f"exception: {exc_type.__name__}: {exc}")
