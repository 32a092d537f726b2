"""Message schemas of the log, as JSON Schema, and the encoders that turn project types into messages.

Foxglove recognises its well-known schemas by name in any encoding; we use the JSON encoding (schema
encoding "jsonschema", message encoding "json"), which Foxglove, the mcap CLI and any JSON reader decode with
no generated code (the protobuf runtime is not a dependency of this project). The JSON layout of the
well-known types follows Foxglove's published JSON schemas: time as {sec, nsec}, Vector3 {x, y, z},
Quaternion {x, y, z, w}. Types Foxglove has no schema for (wrench, named scalars, joint state) are ours,
named ``hil.*``.

The encoders of the messages logged at the control rate (``*_json``: frame tree, poses, wrenches, joint
states, scalars) return the message's JSON text directly, filled into a template compiled from its schema
(hil.log.json_text); the rare ones (``*_msg``: events, timing windows) return a dict for ``RunLog.write``.
Both give the text ``json.dumps(message, separators=(",", ":"), allow_nan=False)`` gives.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hil.frames import Pose
from hil.log import json_text

JsonSchema = dict[str, Any]
Message = dict[str, Any]

NUMBER = {"type": "number"}


def _object(title: str | None, properties: Mapping[str, Any], description: str = "") -> JsonSchema:
    schema: JsonSchema = {"type": "object", "properties": dict(properties), "required": list(properties)}
    if title:
        schema["title"] = title
    if description:
        schema["description"] = description
    return schema


TIME = _object("time", {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}})
VECTOR3 = _object("foxglove.Vector3", {"x": NUMBER, "y": NUMBER, "z": NUMBER})
QUATERNION = _object("foxglove.Quaternion", {"x": NUMBER, "y": NUMBER, "z": NUMBER, "w": NUMBER})
POSE = _object("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
FRAME_TRANSFORM = _object(
    "foxglove.FrameTransform",
    {
        "timestamp": TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": VECTOR3,
        "rotation": QUATERNION,
    },
    "Pose of the child frame in the parent frame",
)
FRAME_TRANSFORMS = _object(
    "foxglove.FrameTransforms", {"transforms": {"type": "array", "items": FRAME_TRANSFORM}}
)
POSE_IN_FRAME = _object(
    "foxglove.PoseInFrame", {"timestamp": TIME, "frame_id": {"type": "string"}, "pose": POSE}
)
LOG = _object(
    "foxglove.Log",
    {
        "timestamp": TIME,
        "level": {"type": "integer", "minimum": 0, "maximum": 5},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
    "Levels: 1 debug, 2 info, 3 warning, 4 error, 5 fatal",
)
WRENCH = _object(
    "hil.Wrench",
    {"timestamp": TIME, "frame_id": {"type": "string"}, "force": VECTOR3, "torque": VECTOR3},
    "Force (N) and torque (N m) in the axes of frame_id",
)
JOINT_STATE = _object(
    "hil.JointState",
    {
        "timestamp": TIME,
        "name": {"type": "array", "items": {"type": "string"}},
        "position": {"type": "array", "items": NUMBER},
        "velocity": {"type": "array", "items": NUMBER},
        "effort": {"type": "array", "items": NUMBER},
    },
    "Joint positions (rad), velocities (rad/s), efforts (N m), as sensor_msgs/JointState",
)

NULLABLE_NUMBER = {"type": ["number", "null"]}
COUNT = {"type": "integer", "minimum": 0}
COMPONENT_TIMING = _object(
    "hil.ComponentTiming",
    {
        "timestamp": TIME,
        "component": {"type": "string"},
        "window_start": TIME,
        "count": COUNT,
        "step_median_us": NULLABLE_NUMBER,
        "step_p99_us": NULLABLE_NUMBER,
        "step_max_us": NULLABLE_NUMBER,
        "step_mean_us": NULLABLE_NUMBER,
        "lateness_p50_us": NULLABLE_NUMBER,
        "lateness_p99_us": NULLABLE_NUMBER,
        "lateness_max_us": NULLABLE_NUMBER,
        "overruns": COUNT,
        "skipped": COUNT,
    },
    "One engine component over the window [window_start, timestamp) of sim time: steps started (count), "
    "step duration median/p99/max (us, wall clock), wake-up lateness p50/p99/max of its instants (us, real "
    "time only, else null), deadline misses (overruns) and dropped triggers (skipped) in the window",
)


def scalars_schema(fields: Sequence[str], units: Mapping[str, str] | None = None) -> JsonSchema:
    """hil.Scalars: a timestamp and named numbers (NaN and inf are written as null)."""
    units = units or {}
    props: dict[str, Any] = {"timestamp": TIME}
    for f in fields:
        props[f] = {"type": ["number", "null"], **({"description": units[f]} if f in units else {})}
    return _object("hil.Scalars", props)


# --- encoders ----------------------------------------------------------------------------------------------
def time_msg(t_ns: int) -> Message:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def quat_xyzw(R: np.ndarray | Sequence[Sequence[float]]) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method).

    R: a 3x3 array, or its rows as sequences of floats (what ``ndarray.tolist()`` gives; a 3x4 or 4x4
    homogeneous matrix's rows also do, the translation column is ignored). Written out on Python floats
    instead of scipy's Rotation because the log converts a frame tree every control tick (Rotation.from_matrix
    costs ~20 us a call, indexing a numpy array element by element ~0.4 us a read); tested against scipy.
    """
    rows = R.tolist() if isinstance(R, np.ndarray) else R
    (m00, m01, m02, *_), (m10, m11, m12, *_), (m20, m21, m22, *_) = rows[0], rows[1], rows[2]
    trace = m00 + m11 + m22
    if trace >= max(m00, m11, m22):
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        q = ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        q = ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)
    if q[3] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    n = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def floats(v: Any) -> list[float]:
    """A vector as Python floats: one ``tolist`` for a float64 array (no per-element numpy scalar)."""
    if isinstance(v, np.ndarray) and v.dtype == np.float64:
        return v.tolist()
    return [float(x) for x in v]


Transform = Pose | Sequence[Sequence[float]]
"""A frame tree edge's pose: a Pose, or a 4x4 (or 3x4) homogeneous matrix as rows of floats, e.g.
``pinocchio.SE3.homogeneous.tolist()`` (one call instead of a Pose and two arrays per edge)."""


def _translation_quaternion(pose: Transform) -> tuple[float, ...]:
    """(x, y, z, qx, qy, qz, qw) of a Transform, finite."""
    if isinstance(pose, Pose):
        values = (*floats(pose.position)[:3], *quat_xyzw(pose.rotation))
    else:
        values = (float(pose[0][3]), float(pose[1][3]), float(pose[2][3]), *quat_xyzw(pose))
    json_text.check_finite(values)
    return values


# Messages of a fixed layout are written as JSON text filled into their schema's template (hil.log.json_text);
# a non-finite number raises json_text.NonFiniteError.
_FRAME_TRANSFORMS = json_text.template(FRAME_TRANSFORMS)
_FRAME_TRANSFORM = json_text.template(FRAME_TRANSFORM)
_POSE_IN_FRAME = json_text.template(POSE_IN_FRAME)
_WRENCH = json_text.template(WRENCH)
_JOINT_STATE = json_text.template(JOINT_STATE)


def frame_transforms_json(t_ns: int, edges: Sequence[tuple[str, str, Transform]]) -> str:
    """foxglove.FrameTransforms of (parent, child, pose of child in parent) edges, all stamped t_ns."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    string = json_text.string
    transforms = ",".join(
        _FRAME_TRANSFORM % (sec, nsec, string(parent), string(child), *_translation_quaternion(pose))
        for parent, child, pose in edges
    )
    return _FRAME_TRANSFORMS % f"[{transforms}]"


def pose_in_frame_json(t_ns: int, frame_id: str, pose: Pose) -> str:
    """foxglove.PoseInFrame."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return _POSE_IN_FRAME % (sec, nsec, json_text.string(frame_id), *_translation_quaternion(pose))


def wrench_json(t_ns: int, frame_id: str, wrench: Any) -> str:
    """hil.Wrench of a 6-vector [f; tau] (the project's order)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    f = floats(wrench)[:6]
    json_text.check_finite(f)
    return _WRENCH % (sec, nsec, json_text.string(frame_id), *f)


def joint_state_json(
    t_ns: int, names: Sequence[str], position: Any, velocity: Any = (), effort: Any = ()
) -> str:
    """hil.JointState (sensor_msgs/JointState's fields)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    numbers = json_text.numbers
    return _JOINT_STATE % (
        sec,
        nsec,
        json_text.strings(names),
        numbers(floats(position)),
        numbers(floats(velocity)),
        numbers(floats(effort)),
    )


def _number_json(x: Any) -> str:
    v = float(x)
    return repr(v) if math.isfinite(v) else "null"


def scalars_json(t_ns: int, values: Mapping[str, Any]) -> str:
    """hil.Scalars: the timestamp, then the named numbers in the order given (NaN and inf as null)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    string = json_text.string
    fields = "".join(f",{string(k)}:{_number_json(v)}" for k, v in values.items())
    return f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}}{fields}}}'


def component_timing_msg(timing: Any) -> Message:
    """A hil.engine.ComponentTiming (duck-typed: the log does not import the engine) as hil.ComponentTiming,
    stamped at the window's end."""
    step = timing.step_us or {}
    late = timing.lateness_us or {}
    return {
        "timestamp": time_msg(timing.end_ns),
        "component": timing.component,
        "window_start": time_msg(timing.start_ns),
        "count": int(timing.count),
        "step_median_us": step.get("median"),
        "step_p99_us": step.get("p99"),
        "step_max_us": step.get("max"),
        "step_mean_us": step.get("mean"),
        "lateness_p50_us": late.get("p50"),
        "lateness_p99_us": late.get("p99"),
        "lateness_max_us": late.get("max"),
        "overruns": int(timing.overruns),
        "skipped": int(timing.skipped),
    }


LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def log_msg(t_ns: int, level: str, message: str, name: str = "hil") -> Message:
    return {
        "timestamp": time_msg(t_ns),
        "level": LOG_LEVELS[level],
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    }
