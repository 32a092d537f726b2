"""JSON text of fixed-layout messages, filled into a template compiled from the message's JSON Schema.

``json.dumps`` of a message dict builds a dict per object and encodes every key at every message; a 12 s run
logs ~18,000 messages, most of them of a fixed layout (foxglove.FrameTransform, foxglove.PoseInFrame,
hil.Wrench, hil.JointState). The schema stays the one definition of the layout: ``template`` turns it into a
printf template with the keys in the schema's property order, and an encoder fills in the leaves in that
order. The text is what ``json.dumps(message, separators=(",", ":"), allow_nan=False)`` gives for the same
message as a dict (tests/hil/log/test_log_encoding.py checks it byte for byte). A number's text is its
``float.__repr__`` (what json writes), a row at a time by ``texts`` and ``numbers``.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Iterable, Sequence
from typing import Any


class NonFiniteError(ValueError):
    """A NaN or an infinity where JSON has no number."""


__all__ = [
    "NonFiniteError",
    "check_finite",
    "numbers",
    "string",
    "strings",
    "template",
    "template_parts",
    "texts",
]


def template(schema: dict[str, Any]) -> str:
    """A printf template of the JSON text of a message of ``schema`` (an object of objects and leaves).

    Leaves, in the schema's property order: a number is ``%s``, filled with its text from ``texts`` (or a
    finite Python float itself: ``%s`` of a float is its repr, JSON's number as json writes it), an integer
    ``%d``, a string or an array ``%s`` (JSON text from ``string``, ``numbers`` or ``strings``).
    """
    kind = schema.get("type")
    if kind == "object":
        props = schema["properties"].items()
        fields = [f"{json.dumps(k).replace('%', '%%')}:{template(v)}" for k, v in props]
        return "{" + ",".join(fields) + "}"
    if kind == "number":
        return "%s"
    if kind == "integer":
        return "%d"
    if kind in ("string", "array"):
        return "%s"
    raise ValueError(f"schema: no fixed JSON layout for a leaf of type {kind!r}")


def template_parts(schema: dict[str, Any], *keys: str) -> list[str]:
    """``template(schema)`` cut before each of the object's properties ``keys`` (in the schema's order):
    ``"".join(template_parts(schema, *keys)) == template(schema)``.

    A message's parts can then be filled separately: the timestamp once for a whole frame tree, the frame
    names once per edge, a transform's numbers once for as long as they stay the same (hil.log.schemas).
    """
    if schema.get("type") != "object":
        raise ValueError("schema: template_parts cuts an object's properties")
    names = list(schema["properties"])
    cuts = [names.index(key) for key in keys]  # a ValueError for a key the schema does not have
    if cuts != sorted(set(cuts)) or 0 in cuts:
        raise ValueError(f"keys: {keys} are not later properties of the schema in its order")
    fields = [f"{json.dumps(k).replace('%', '%%')}:{template(v)}" for k, v in schema["properties"].items()]
    bounds = [0, *cuts, len(fields)]
    parts = [",".join(fields[a:b]) + "," for a, b in zip(bounds, bounds[1:], strict=False)]
    parts[0] = "{" + parts[0]
    parts[-1] = parts[-1][:-1] + "}"
    return parts


@functools.lru_cache(maxsize=1024)
def string(text: str) -> str:
    """A JSON string (frame ids and names repeat: each is encoded once)."""
    return json.dumps(text)


def check_finite(values: Iterable[float]) -> None:
    """NonFiniteError if one of ``values`` is NaN or infinite (JSON has no such number)."""
    if not all(map(math.isfinite, values)):
        raise NonFiniteError("NaN or inf in a message")


def texts(values: Sequence[float]) -> tuple[str, ...]:
    """The JSON texts of finite Python floats: ``tuple(map(float.__repr__, values))``; NonFiniteError if one
    is NaN or infinite."""
    check_finite(values)
    return tuple(map(float.__repr__, values))


def numbers(values: Sequence[float]) -> str:
    """A JSON array of finite Python floats; NonFiniteError if one is NaN or infinite."""
    check_finite(values)
    return "[" + ",".join(map(float.__repr__, values)) + "]"


def strings(values: Sequence[str]) -> str:
    """A JSON array of strings (a joint state's names repeat: each tuple of names is encoded once)."""
    return _strings(tuple(values))


@functools.lru_cache(maxsize=256)
def _strings(values: tuple[str, ...]) -> str:
    return "[" + ",".join(map(string, values)) + "]"
