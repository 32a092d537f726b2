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

import functools
import math
import struct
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
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method: ``quaternion``).

    R: a 3x3 array, or its rows as sequences of floats (what ``ndarray.tolist()`` gives; a 3x4 or 4x4
    homogeneous matrix's rows also do, the translation column is ignored). Tested against scipy.
    """
    rows = R.tolist() if isinstance(R, np.ndarray) else R
    (m00, m01, m02, *_), (m10, m11, m12, *_), (m20, m21, m22, *_) = rows[0], rows[1], rows[2]
    return quaternion(m00, m01, m02, m10, m11, m12, m20, m21, m22)


def quaternion(
    m00: float, m01: float, m02: float, m10: float, m11: float, m12: float, m20: float, m21: float, m22: float
) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of the rotation matrix of entries m<row><column> (Python floats).

    Shepperd's method written out on Python floats instead of scipy's Rotation because the log converts a
    frame tree every control tick (Rotation.from_matrix costs ~20 us a call, indexing a numpy array element by
    element ~0.4 us a read). Squares are ``x ** 2`` (libm's pow, as the log always wrote them: x * x may
    round differently), the sums in this order.
    """
    trace = m00 + m11 + m22
    if trace >= max(m00, m11, m22):
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        x, y, z, w = (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        x, y, z, w = 0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        x, y, z, w = (m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        x, y, z, w = (m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x**2 + y**2 + z**2 + w**2)
    return (x / n, y / n, z / n, w / n)


def floats(v: Any) -> list[float]:
    """A vector as Python floats: one ``tolist`` for a float64 array (no per-element numpy scalar)."""
    if isinstance(v, np.ndarray) and v.dtype == np.float64:
        return v.tolist()
    return list(map(float, v))


Transform = Pose | Sequence[Sequence[float]]
"""A frame tree edge's pose: a Pose, or a 4x4 (or 3x4) homogeneous matrix as rows of floats, e.g.
``pinocchio.SE3.homogeneous.tolist()`` (one call instead of a Pose and two arrays per edge)."""

TransformNumbers = Sequence[float]
"""A Transform as 12 numbers: the top three rows of its homogeneous matrix, row after row
(R00 R01 R02 x R10 R11 R12 y R20 R21 R22 z). The form the encoders work on, and the background writer
ships (hil.log.background)."""


def transform_numbers(pose: Transform) -> list[float]:
    """A Transform's 12 numbers (TransformNumbers), as the Pose's arrays or the rows hold them (Python floats
    for float64 arrays and ``tolist`` rows; the encoders take each as ``float``)."""
    if isinstance(pose, Pose):
        p = floats(pose.position)
        r0, r1, r2 = np.asarray(pose.rotation).tolist()
        return [*r0, p[0], *r1, p[1], *r2, p[2]]
    return [*pose[0][:4], *pose[1][:4], *pose[2][:4]]


# Messages of a fixed layout are written as JSON text filled into their schema's template (hil.log.json_text);
# a non-finite number raises json_text.NonFiniteError. A frame tree edge's and a pose's template is cut in
# three (json_text.template_parts): the timestamp (once per message), the frame names, the numbers.
_FRAME_TRANSFORMS = json_text.template(FRAME_TRANSFORMS)
_EDGE_STAMP, _EDGE_NAMES, _EDGE_NUMBERS = json_text.template_parts(
    FRAME_TRANSFORM, "parent_frame_id", "translation"
)
_POSE_STAMP, _POSE_FRAME, _POSE_NUMBERS = json_text.template_parts(POSE_IN_FRAME, "frame_id", "pose")
_WRENCH = json_text.template(WRENCH)
_JOINT_STATE = json_text.template(JOINT_STATE)

# The numbers' text of the transforms seen last, by the bits of their 12 numbers and the template: six of the
# main job's fifteen frame tree edges are fixed (mount, ft sensor, tcp, contact, camera, valve) and the
# vehicle's moves at a quarter of the tree's rate, so about a third of a run's transforms repeat a text.
# Keyed by the bits (struct), not by the floats: -0.0 == 0.0 but their text differs. Emptied when full.
_NUMBERS_CACHE_SIZE = 1024
_numbers_cache: dict[tuple[str, bytes], str] = {}
_pack_numbers = struct.Struct("12d").pack


def _numbers_text(template: str, numbers: TransformNumbers) -> str:
    """``template % (x, y, z, qx, qy, qz, qw)`` of a transform's 12 numbers, each taken as ``float`` (the
    translation and the ``quaternion`` of the rotation), finite; the text is computed once for numbers of
    the same bits (``struct`` packs each number as ``float`` gives it: the key determines the text)."""
    key = (template, _pack_numbers(*numbers))
    text = _numbers_cache.get(key)
    if text is None:
        m00, m01, m02, x, m10, m11, m12, y, m20, m21, m22, z = map(float, numbers)
        texts = json_text.texts((x, y, z, *quaternion(m00, m01, m02, m10, m11, m12, m20, m21, m22)))
        text = template % texts
        if len(_numbers_cache) >= _NUMBERS_CACHE_SIZE:
            _numbers_cache.clear()
        _numbers_cache[key] = text
    return text


@functools.lru_cache(maxsize=1024)
def _edge_names(parent: str, child: str) -> str:
    return _EDGE_NAMES % (json_text.string(parent), json_text.string(child))


def frame_transforms_json(t_ns: int, edges: Sequence[tuple[str, str, Transform]]) -> str:
    """foxglove.FrameTransforms of (parent, child, pose of child in parent) edges, all stamped t_ns."""
    return frame_transforms_numbers_json(
        t_ns, [(parent, child, transform_numbers(pose)) for parent, child, pose in edges]
    )


def frame_transforms_numbers_json(t_ns: int, edges: Sequence[tuple[str, str, TransformNumbers]]) -> str:
    """``frame_transforms_json`` of edges whose poses are given as their TransformNumbers."""
    stamp = _EDGE_STAMP % divmod(int(t_ns), 1_000_000_000)
    transforms = ",".join(
        stamp + _edge_names(parent, child) + _numbers_text(_EDGE_NUMBERS, numbers)
        for parent, child, numbers in edges
    )
    return _FRAME_TRANSFORMS % f"[{transforms}]"


def pose_in_frame_json(t_ns: int, frame_id: str, pose: Transform) -> str:
    """foxglove.PoseInFrame."""
    return pose_in_frame_numbers_json(t_ns, frame_id, transform_numbers(pose))


def pose_in_frame_numbers_json(t_ns: int, frame_id: str, numbers: TransformNumbers) -> str:
    """``pose_in_frame_json`` of a pose given as its TransformNumbers."""
    return (
        _POSE_STAMP % divmod(int(t_ns), 1_000_000_000)
        + _POSE_FRAME % json_text.string(frame_id)
        + _numbers_text(_POSE_NUMBERS, numbers)
    )


def wrench_json(t_ns: int, frame_id: str, wrench: Any) -> str:
    """hil.Wrench of a 6-vector [f; tau] (the project's order)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return _WRENCH % (sec, nsec, json_text.string(frame_id), *json_text.texts(floats(wrench)[:6]))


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
    return scalars_fields_json(t_ns, tuple(values), list(values.values()))


def scalars_fields_json(t_ns: int, names: Sequence[str], values: Sequence[Any]) -> str:
    """``scalars_json`` of the fields ``names`` with the numbers ``values`` (each taken as ``float``)."""
    numbers = list(map(float, values))
    try:
        texts: Sequence[str] = json_text.texts(numbers)
    except json_text.NonFiniteError:
        texts = [_number_json(v) for v in numbers]
    return _scalars_template(tuple(names)) % (*divmod(int(t_ns), 1_000_000_000), *texts)


@functools.lru_cache(maxsize=256)
def _scalars_template(names: tuple[str, ...]) -> str:
    """The printf template of a hil.Scalars message of these fields (a channel's fields come in the same
    order at every message): the timestamp's %d, then a %s per number."""
    fields = "".join(f",{json_text.string(name).replace('%', '%%')}:%s" for name in names)
    return '{"timestamp":' + json_text.template(TIME) + fields + "}"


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
