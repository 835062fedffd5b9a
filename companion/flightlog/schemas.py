"""Topics of the flight log and their JSON schemas (message encoding ``json``, schema encoding
``jsonschema``). docs/log-format.md documents the same table for readers of the files.

Two schemas are Foxglove's own, so its panels recognise them: ``foxglove.FrameTransform`` (the 3D
panel) and ``foxglove.Log`` (the log panel). They follow Foxglove's published message definitions
(https://docs.foxglove.dev/docs/visualization/message-schemas/frame-transform and .../log):
``timestamp`` is ``{sec, nsec}``, vectors ``{x, y, z}``, quaternions ``{x, y, z, w}``.
"""

from __future__ import annotations

from typing import Any

from companion.events import EventCode

__all__ = ["TOPICS", "TopicSpec", "FOXGLOVE_LOG_LEVELS", "schema_for"]

_num = {"type": "number"}
_int = {"type": "integer"}


def _vec(n: int, desc: str) -> dict[str, Any]:
    return {"type": "array", "items": _num, "minItems": n, "maxItems": n, "description": desc}


def _floats(desc: str) -> dict[str, Any]:
    return {"type": "array", "items": _num, "description": desc}


def _obj(props: dict[str, Any], desc: str = "", required: list[str] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props}
    if desc:
        out["description"] = desc
    out["required"] = list(props) if required is None else required
    return out


_T = {"type": "number", "description": "log time, s (sim clock when there is one)"}

_ARM = _obj(
    {
        "position": _floats("joint positions, rad, in URDF order"),
        "velocity": _floats("joint velocities, rad/s, in URDF order"),
    }
)
_JOINTS = _obj({"left": _ARM, "right": _ARM}, "arm joint states")

_TIME = _obj(
    {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
    "timestamp",
)

#: foxglove.FrameTransform, as published by Foxglove.
FRAME_TRANSFORM: dict[str, Any] = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space",
    "$comment": "Generated from Foxglove's published FrameTransform definition",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of transform"},
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": {
            "type": "object",
            "title": "foxglove.Vector3",
            "description": "Translation component of the transform (m)",
            "properties": {"x": _num, "y": _num, "z": _num},
            "required": ["x", "y", "z"],
        },
        "rotation": {
            "type": "object",
            "title": "foxglove.Quaternion",
            "description": "Rotation component of the transform",
            "properties": {"x": _num, "y": _num, "z": _num, "w": _num},
            "required": ["x", "y", "z", "w"],
        },
    },
    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
}

#: foxglove.Log levels (foxglove.LogLevel enum).
FOXGLOVE_LOG_LEVELS: dict[str, int] = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}

#: foxglove.Log, as published by Foxglove, plus the companion's ``code`` (an extra field: Foxglove's
#: log panel shows the others and ignores it).
LOG: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "$comment": "Generated from Foxglove's published Log definition",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of log message"},
        "level": {
            "type": "integer",
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [{"title": k, "const": v} for k, v in FOXGLOVE_LOG_LEVELS.items()],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
        "code": {
            "type": "string",
            "enum": [c.value for c in EventCode],
            "description": "the companion's stable event code (companion/events.py, docs/log-format.md); "
            "match it, not the message",
        },
    },
    "required": ["timestamp", "level", "message", "name", "file", "line", "code"],
}

_TASK = _obj(
    {
        "name": {"type": "string"},
        "type": {"type": "string", "description": "task type (joint_limit, global_pose, ...)"},
        "role": {"enum": ["safety", "operational", "optimization"]},
        "cooperation": {"enum": ["tight", "loose", "none"]},
        "priority": {"type": "integer", "minimum": 1, "description": "1 is the highest"},
        "value": _floats("sigma, in the task's units (m, rad, unitless)"),
        "desired": _floats("sigma_d (the safety threshold for an active set-based task)"),
        "error": _floats("sigma_tilde = f_e(sigma_d, sigma) (eq. 3)"),
        "active": {"type": "boolean", "description": "in the hierarchy this step (always true for equality tasks)"},
    }
)


class TopicSpec:
    """A topic: its name, schema name, JSON schema and a one-line description."""

    def __init__(self, topic: str, schema_name: str, schema: dict[str, Any], description: str) -> None:
        self.topic = topic
        self.schema_name = schema_name
        self.schema = schema
        self.description = description


def _companion(name: str, props: dict[str, Any], desc: str, required: list[str] | None = None) -> dict[str, Any]:
    s = _obj(props, desc, required)
    s["title"] = name
    return s


TOPICS: dict[str, TopicSpec] = {
    spec.topic: spec
    for spec in [
        TopicSpec(
            "/mission",
            "companion.Mission",
            _companion(
                "companion.Mission",
                {
                    "t": _T,
                    "name": {"type": "string"},
                    "platform": {"type": "string"},
                    "file": {"type": "string", "description": "path of the mission file"},
                    "sha256": {"type": "string"},
                    "text": {"type": "string", "description": "the mission YAML, verbatim"},
                    "hierarchy": {
                        "type": "array",
                        "description": "tasks by priority, with thresholds of set-based tasks",
                        "items": {"type": "object"},
                    },
                    "phases": {"type": "array", "items": {"type": "object"}},
                    "metadata": {"type": "object", "description": "free key/values (versions, host, command)"},
                },
                "the mission, once at the start",
                ["t", "name", "platform", "text"],
            ),
            "the mission text and its task hierarchy, once",
        ),
        TopicSpec(
            "/tasks",
            "companion.Tasks",
            _companion(
                "companion.Tasks",
                {
                    "t": _T,
                    "step": {"type": "integer", "minimum": 0, "description": "control step"},
                    "phase": {"type": "string"},
                    "tasks": {"type": "array", "items": _TASK},
                },
                "every task of the hierarchy, once per control step",
            ),
            "task values, references, errors and activation, every control step",
        ),
        TopicSpec(
            "/state/estimate",
            "companion.StateEstimate",
            _companion(
                "companion.StateEstimate",
                {
                    "t": _T,
                    "position_ned": _vec(3, "m, local NED"),
                    "velocity_ned": _vec(3, "m/s, local NED"),
                    "quaternion_wxyz": _vec(4, "attitude of body FRD in NED"),
                    "degraded": {"type": "boolean", "description": "mocap missing: coasting on the IMU"},
                },
                "the fused vehicle state",
            ),
            "fused vehicle state",
        ),
        TopicSpec(
            "/state/joints",
            "companion.Joints",
            _companion("companion.Joints", {"t": _T, "left": _ARM, "right": _ARM}, "measured arm joint states"),
            "measured arm joint states",
        ),
        TopicSpec(
            "/setpoint/vehicle",
            "companion.VehicleSetpoint",
            _companion(
                "companion.VehicleSetpoint",
                {
                    "t": _T,
                    "position_ned": _vec(3, "m, local NED"),
                    "velocity_ned": _vec(3, "m/s, local NED (feed-forward)"),
                    "yaw": {"type": "number", "description": "rad, NED (0 north, positive clockwise from above)"},
                },
                "SET_POSITION_TARGET_LOCAL_NED sent to the autopilot",
            ),
            "vehicle setpoint sent to the autopilot",
        ),
        TopicSpec(
            "/setpoint/joints",
            "companion.Joints",
            _companion("companion.Joints", {"t": _T, "left": _ARM, "right": _ARM}, "joint references sent to the arms"),
            "joint references sent to the arms",
        ),
        TopicSpec(
            "/mavlink/heartbeat",
            "companion.Heartbeat",
            _companion(
                "companion.Heartbeat",
                {
                    "t": _T,
                    "custom_mode": _int,
                    "base_mode": _int,
                    "mode": {"type": "string", "description": "as PX4 names it: OFFBOARD, AUTO.LAND, ..."},
                    "armed": {"type": "boolean"},
                    "system_status": {"type": "integer", "description": "MAV_STATE"},
                },
                "the vehicle's HEARTBEAT",
            ),
            "vehicle heartbeats",
        ),
        TopicSpec("/events", "foxglove.Log", LOG, "phase changes, task activations, failsafes (foxglove.Log)"),
        TopicSpec(
            "/truth",
            "companion.Truth",
            _companion(
                "companion.Truth",
                {
                    "t": _T,
                    "position_ned": _vec(3, "m, local NED"),
                    "velocity_ned": _vec(3, "m/s, local NED"),
                    "quaternion_wxyz": _vec(4, "attitude of body FRD in NED"),
                    "joints": _JOINTS,
                },
                "simulator ground truth (HIL_STATE_QUATERNION and the arm servo states)",
                ["t", "position_ned", "velocity_ned", "quaternion_wxyz"],
            ),
            "simulator ground truth",
        ),
        TopicSpec("/tf", "foxglove.FrameTransform", FRAME_TRANSFORM, "frames for Foxglove's 3D panel"),
        TopicSpec(
            "/timing",
            "companion.Timing",
            _companion(
                "companion.Timing",
                {
                    "t": _T,
                    "step": {"type": "integer", "minimum": 0, "description": "control step (as /tasks)"},
                    "mocap_seq": {"type": "integer", "description": "seq of the newest mocap sample fused (-1 none)"},
                    "mocap_to_setpoint_ms": {
                        "type": "number",
                        "description": "wall ms from that sample's arrival at the companion to the setpoint built "
                        "from it leaving on the MAVLink socket (-1 when the step used an older sample)",
                    },
                    "step_ms": {"type": "number", "description": "wall ms of the step's computation (estimate, IK, sends)"},
                    "step_cpu_ms": {"type": "number", "description": "CPU ms the control thread spent in the step "
                                    "(step_ms minus this: waiting for the GIL, the CPU or the network)"},
                    "late_ms": {"type": "number", "description": "wall ms the step started after its tick"},
                },
                "timing of one control step",
            ),
            "control-loop timing (latency, compute time, lateness) per step",
        ),
        TopicSpec(
            "/summary",
            "companion.Summary",
            _companion(
                "companion.Summary",
                {
                    "t": _T,
                    "steps": {"type": "integer", "minimum": 0},
                    "success": {"type": "boolean"},
                    "reason": {"type": "string"},
                    "message_counts": {"type": "object", "additionalProperties": _int},
                },
                "written once when the run ends cleanly",
            ),
            "end of run (absent when the log was cut short)",
        ),
    ]
}


def schema_for(topic: str) -> TopicSpec:
    """The spec of a known topic (KeyError lists the topics)."""
    try:
        return TOPICS[topic]
    except KeyError:
        raise KeyError(f"unknown topic {topic!r}; topics: {', '.join(TOPICS)}") from None
