"""The run log: one set of channels (hil.log.channels) feeding two sinks through one foxglove-sdk Context,
the MCAP file and, with ``live=True``, a Foxglove WebSocket server on 127.0.0.1.

Messages carry sim time: log_time = the message's timestamp = the engine's integer ns since the start of
the run (Foxglove shows it as a time after 1970-01-01 00:00). So two runs with the same seed write the
same messages. The file is chunked and zstd-compressed and is finalised when the context manager exits,
also on an exception or Ctrl-C; a process killed hard loses at most the chunk being written.

With ``background=True`` (a file, no live view) the messages are checked here and encoded and written by a
second process (hil.log.background): the same file, and the simulation loop's core spends no time on JSON.

A *derived* message (``RunLog.derive``, ``RunLog.derived``) is one whose content only the log needs and that
is computed from a few numbers (the frame tree from the joint angles, an index from them): the loop hands the
log those numbers, and the function registered for the channel makes the message where the file is written,
in the writer process with ``background=True`` (it starts as a fork of the parent: the same function objects
and what they close over), in-process otherwise. The same function, so the same message.
"""

from __future__ import annotations

import importlib.metadata
import json
import platform
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from hil.frames import Pose
from hil.log import schemas
from hil.log.background import BackgroundWriter, flat_edges, flat_joints, flat_pose, flat_wrench
from hil.log.background import available as background_available
from hil.log.background import forks as background_forks
from hil.log.channels import FRAME_PARENT, HIL_CHANNELS, ChannelSpec, channel_table
from hil.log.json_text import NonFiniteError

CHUNK_SIZE = 512 * 1024
# one encoder for every message: json.dumps with non-default options builds a new JSONEncoder per call
_encode_json = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode
PACKAGES = (
    "vms-hil",
    "numpy",
    "scipy",
    "pydantic",
    "pin",
    "fmpy",
    "mcap",
    "foxglove-sdk",
    "python-can",
    "pymavlink",
    "pymunk",
)


def open_channels(
    specs: Sequence[tuple[str, dict[str, Any], Mapping[str, str]]],
) -> tuple[foxglove.Context, dict[str, foxglove.Channel]]:
    """A foxglove-sdk Context with one channel per (topic, JSON Schema, metadata), in that order."""
    context = foxglove.Context()
    channels = {
        topic: foxglove.Channel(topic, schema=schema, context=context, metadata=dict(metadata))
        for topic, schema, metadata in specs
    }
    return context, channels


def open_mcap_file(
    path: Path, context: foxglove.Context, compression: str, chunk_size: int, overwrite: bool
) -> Any:
    """The SDK's MCAP writer of ``context``'s channels: chunked, ``compression`` ('zstd' or 'lz4')."""
    codec = MCAPCompression.Zstd if compression == "zstd" else MCAPCompression.Lz4
    options = MCAPWriteOptions(compression=codec, chunk_size=chunk_size, profile="")
    try:
        return foxglove.open_mcap(path, context=context, allow_overwrite=overwrite, writer_options=options)
    except Exception as exc:  # the SDK raises a bare error type for an existing file
        raise FileExistsError(f"cannot create log {path}: {exc}") from None


Derive = Callable[..., Any]
"""A derived message's function: the arguments given to ``RunLog.derived`` -> the message's body for its
channel's schema (what the channel's RunLog method takes after the topic and time: the edges of a frame tree,
(frame_id, pose), (frame_id, wrench), (names, position, velocity, effort), a hil.Scalars mapping, or a
message mapping), or None: no message at this call."""

# kind -> (the in-process JSON encoder, its arguments as atoms for the background writer)
_ENCODERS: dict[str, tuple[Callable[..., str], Callable[..., tuple[list[Any], bool]]]] = {
    "tf": (schemas.frame_transforms_json, flat_edges),
    "pose": (schemas.pose_in_frame_json, flat_pose),
    "wrench": (schemas.wrench_json, flat_wrench),
    "joints": (schemas.joint_state_json, flat_joints),
}


class RunLog:
    """Context manager writing one run. ``path=None`` with ``live=True`` serves without a file.

    ``background=True`` (a file and no live view) has the file encoded and written by a second process
    (hil.log.background): the same messages, checked here with the same errors.
    """

    def __init__(
        self,
        path: str | Path | None,
        channels: Sequence[ChannelSpec] = HIL_CHANNELS,
        *,
        live: bool = False,
        live_host: str = "127.0.0.1",
        live_port: int = 8765,
        overwrite: bool = False,
        compression: str = "zstd",
        chunk_size: int = CHUNK_SIZE,
        background: bool = False,
    ) -> None:
        if path is None and not live:
            raise ValueError("RunLog needs a path, live=True, or both")
        if background and (path is None or live):
            raise ValueError("background: needs a path and live=False (the live view is served in-process)")
        if compression not in ("zstd", "lz4"):
            raise ValueError(f"compression must be 'zstd' or 'lz4', got {compression!r}")
        self.path = Path(path) if path is not None else None
        self.specs = channel_table(channels)
        self._schema_names = {topic: spec.schema_name for topic, spec in self.specs.items()}
        self._scalar_fields = {
            topic: frozenset(spec.schema["properties"]) - {"timestamp"}
            for topic, spec in self.specs.items()
            if spec.schema_name == "hil.Scalars"
        }
        self.live = live
        self.live_host = live_host
        self.live_port_requested = live_port
        self.overwrite = overwrite
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.background = background
        self._context: foxglove.Context | None = None
        self._channels: dict[str, foxglove.Channel] = {}
        self._writer: Any = None
        self._worker: BackgroundWriter | None = None
        self.writer_cpu_s: float | None = None  # the background writer's CPU time, once closed
        self._server: Any = None
        self._derived: dict[str, Derive] = {}
        self._derived_in_worker = False  # the background writer calls the derived functions (it forks)
        self.counts: dict[str, int] = {}
        """Messages written, by topic (a derived channel's in the background: once closed, as the writer
        process decides which it writes)."""

    # --- lifecycle -----------------------------------------------------------------------------------------
    def __enter__(self) -> RunLog:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def open(self) -> None:
        """Create the channels and start the sinks."""
        specs = [(topic, spec.schema, spec.metadata) for topic, spec in self.specs.items()]
        self.counts = dict.fromkeys(self.specs, 0)
        if self.background and background_available():  # else in-process: the same file
            assert self.path is not None
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._derived_in_worker = background_forks()
            derived = self._derived if self._derived_in_worker else None
            self._worker = BackgroundWriter(
                self.path, specs, self.compression, self.chunk_size, self.overwrite, derived=derived
            )
            return
        self._context, self._channels = open_channels(specs)
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = open_mcap_file(
                self.path, self._context, self.compression, self.chunk_size, self.overwrite
            )
        if self.live:
            self._server = foxglove.start_server(
                name="vms-hil", host=self.live_host, port=self.live_port_requested, context=self._context
            )

    def close(self) -> None:
        """Finalise the file (summary, indexes, footer) and stop the live server. Idempotent."""
        if self._worker is not None:
            worker, self._worker = self._worker, None
            worker.close()
            self.writer_cpu_s = worker.worker_cpu_s
            for topic, count in worker.derived_counts.items():
                self.counts[topic] += count
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()
        if self._server is not None:
            server, self._server = self._server, None
            server.stop()
        for ch in self._channels.values():
            ch.close()
        self._channels = {}

    @property
    def live_port(self) -> int | None:
        """The port the live server listens on (useful with live_port=0)."""
        return None if self._server is None else int(self._server.port)

    @classmethod
    def through(cls, sink: Any, channels: Sequence[ChannelSpec], derived: Mapping[str, Derive]) -> RunLog:
        """A log whose records go to ``sink`` (BackgroundWriter's ``message(kind, topic, t_ns, atoms)``):
        the writer process writes the derived messages with these very methods (the same checks and
        atoms as the parent's), its sink encoding them at once (hil.log.background.serve)."""
        log = cls(Path(), channels, background=True)  # the path is the sink's
        log._worker = sink
        log._derived = dict(derived)
        log.counts = dict.fromkeys(log.specs, 0)
        return log

    # --- derived messages ----------------------------------------------------------------------------------
    def derive(self, topic: str, function: Derive) -> None:
        """Have ``function`` (Derive) make ``topic``'s messages from the arguments of ``derived``.

        Registered before ``open``: the background writer is a fork of this process made at ``open``, so it
        holds the same function and what the function closes over, as they were then. So a function may
        close over what stays fixed during the run (a kinematic model, weights, fixed frames), and takes
        whatever changes as its arguments. (A writer that is not forked, spawned off Linux, does not hold
        the function: ``derived`` calls it in this process.)"""
        if self._context is not None or self._worker is not None:
            raise RuntimeError(f"derive({topic!r}): a derived channel is registered before the log is opened")
        if topic not in self.specs:
            raise KeyError(f"no channel {topic!r} in this log (have: {', '.join(self.specs)})")
        self._derived[topic] = function

    def derived(self, topic: str, t_ns: int, *args: Any) -> None:
        """Log ``function(*args)`` on ``topic`` at t_ns, ``function`` its ``derive``'d function (no message
        where it returns None).

        With the background writer, ``args`` (plain values: numbers, strings; they are pickled) cross to the
        writer process, which calls the function and writes its message through the channel's method: a
        bad message (or the function's exception) is then the writer's error, raised by ``close`` with the
        writer's traceback, not an error here; in-process, both are raised here. (A writer that is not a fork
        of this process, hil.log.background.forks, does not hold the function: it is called here, and its
        message shipped.)"""
        if topic not in self._derived:
            raise KeyError(f"no derived channel {topic!r} in this log (derive it before opening the log)")
        if self._worker is not None and self._derived_in_worker:
            self._worker.message("derived", topic, int(t_ns), args)
        else:  # in-process, or a writer that does not hold the function (spawned): its message is shipped
            self.write_derived(topic, t_ns, args)

    def write_derived(self, topic: str, t_ns: int, args: Sequence[Any]) -> None:
        """Call ``topic``'s derived function on ``args`` and write its message (if any) through the method of
        the channel's schema: where the file is written (in-process, or in the writer process)."""
        body = self._derived[topic](*args)
        if body is None:
            return
        name = self._schema_names[topic]
        if name == "hil.Scalars":
            self.scalars(topic, t_ns, body)
        elif name == schemas.FRAME_TRANSFORMS["title"]:
            self.transforms(t_ns, body, topic)
        elif name == schemas.POSE_IN_FRAME["title"]:
            self.pose(topic, t_ns, *body)
        elif name == schemas.WRENCH["title"]:
            self.wrench(topic, t_ns, *body)
        elif name == schemas.JOINT_STATE["title"]:
            self.joints(topic, t_ns, *body)
        else:  # a message in the channel's schema
            self.write(topic, t_ns, body)

    # --- records -------------------------------------------------------------------------------------------
    def write(self, topic: str, t_ns: int, message: Mapping[str, Any]) -> None:
        """Log one message (already in the channel's schema) at sim time t_ns."""
        try:
            text = _encode_json(message)
        except ValueError:
            raise ValueError(f"{topic}: NaN or inf in a message at t = {t_ns} ns") from None
        self._log(topic, t_ns, text)

    def _log(self, topic: str, t_ns: int, text: str) -> None:
        if topic not in self.specs:
            raise KeyError(f"no channel {topic!r} in this log (have: {', '.join(self.specs)})")
        if self._worker is not None:
            self._worker.message("text", topic, int(t_ns), [text])
        else:
            self._channels[topic].log(text.encode(), log_time=int(t_ns))
        self.counts[topic] += 1

    def _log_encoded(self, topic: str, schema: dict[str, Any], t_ns: int, kind: str, *args: Any) -> None:
        """Log the JSON text ``encode(t_ns, *args)``, ``encode`` being the hil.log.schemas ``*_json`` encoder
        of ``kind`` (a message of ``schema``).

        In the background: ``flat(*args)`` (hil.log.background) gives the atoms of ``args`` and whether their
        numbers are finite, and the worker calls the same encoder on them (hil.log.background.encode)."""
        self._check_schema(topic, schema)
        encode, flat = _ENCODERS[kind]
        if self._worker is not None:
            atoms, ok = flat(*args)
            if not ok:
                raise ValueError(f"{topic}: NaN or inf in a message at t = {t_ns} ns")
            self._worker.message(kind, topic, int(t_ns), atoms)
            self.counts[topic] += 1
            return
        try:
            text = encode(t_ns, *args)
        except NonFiniteError:
            raise ValueError(f"{topic}: NaN or inf in a message at t = {t_ns} ns") from None
        self._log(topic, t_ns, text)

    def _check_schema(self, topic: str, schema: dict[str, Any]) -> None:
        name = self._schema_names.get(topic)
        if name != schema["title"]:
            if name is None:
                raise KeyError(f"no channel {topic!r} in this log (have: {', '.join(self.specs)})")
            raise TypeError(f"channel {topic!r} carries {name}, not {schema['title']}")

    def transforms(
        self, t_ns: int, edges: Sequence[tuple[str, str, schemas.Transform]], topic: str = "/tf"
    ) -> None:
        """Log (parent, child, pose of child in parent) edges as one foxglove.FrameTransforms message; a
        pose is a Pose or a homogeneous matrix's rows (schemas.Transform).

        A child frame of the project's tree must keep its parent (FRAME_PARENT); frames outside it are free.
        """
        for parent, child, _ in edges:
            expected = FRAME_PARENT.get(child)
            if expected is not None and expected != parent:
                raise ValueError(f"frame {child!r} has parent {expected!r} in the frame tree, not {parent!r}")
        self._log_encoded(topic, schemas.FRAME_TRANSFORMS, t_ns, "tf", edges)

    def pose(self, topic: str, t_ns: int, frame_id: str, pose: Pose) -> None:
        self._log_encoded(topic, schemas.POSE_IN_FRAME, t_ns, "pose", frame_id, pose)

    def wrench(self, topic: str, t_ns: int, frame_id: str, wrench: Any) -> None:
        """wrench: 6-vector [f; tau] in the axes of frame_id."""
        self._log_encoded(topic, schemas.WRENCH, t_ns, "wrench", frame_id, wrench)

    def joints(
        self, topic: str, t_ns: int, names: Sequence[str], position: Any, velocity: Any = (), effort: Any = ()
    ) -> None:
        self._log_encoded(topic, schemas.JOINT_STATE, t_ns, "joints", names, position, velocity, effort)

    def scalars(self, topic: str, t_ns: int, values: Mapping[str, Any]) -> None:
        """Named numbers on a hil.Scalars channel; names must be the channel's fields."""
        fields = self._scalar_fields.get(topic)
        if fields is None:
            raise KeyError(f"no hil.Scalars channel {topic!r} in this log")
        if not values.keys() <= fields:
            raise KeyError(f"channel {topic!r} has no fields {sorted(values.keys() - fields)}")
        if self._worker is not None:  # NaN and inf are written as null: nothing to check
            # the count, the names, the numbers (hil.log.background.encode)
            self._worker.message(
                "scalars", topic, int(t_ns), [len(values), *values, *map(float, values.values())]
            )
            self.counts[topic] += 1
        else:
            self._log(topic, t_ns, schemas.scalars_json(t_ns, values))

    def timing(self, summaries: Sequence[Any], topic: str = "/engine/timing") -> None:
        """Engine timing windows (hil.engine.ComponentTiming), one hil.ComponentTiming message each, at the
        window's end (``Scheduler(timing_observers=[log.timing_observer])`` calls it)."""
        self._check_schema(topic, schemas.COMPONENT_TIMING)
        for summary in summaries:
            self.write(topic, summary.end_ns, schemas.component_timing_msg(summary))

    def timing_observer(self, t_ns: int, summaries: Sequence[Any]) -> None:
        """The scheduler's TimingObserver signature: (window end, summaries)."""
        self.timing(summaries)

    def timing_totals(self, totals: Sequence[Any]) -> None:
        """The run's per-component timing totals (hil.engine.ComponentTiming over [0, end)) as the
        'timing' metadata record: component -> its JSON object."""
        self.metadata("timing", {t.component: t.to_dict() for t in totals})

    def event(self, t_ns: int, message: str, level: str = "info", topic: str = "/events") -> None:
        self._check_schema(topic, schemas.LOG)
        self.write(topic, t_ns, schemas.log_msg(t_ns, level, message))

    # --- file-only records ---------------------------------------------------------------------------------
    def metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """A metadata record (string key -> string value; other values are JSON-encoded)."""
        record = {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in values.items()}
        if self._worker is not None:
            self._worker.metadata(name, record)
        elif self._writer is not None:
            self._writer.write_metadata(name, record)

    def attach(
        self, name: str, data: bytes, media_type: str = "application/octet-stream", t_ns: int = 0
    ) -> None:
        if self._worker is not None:
            self._worker.attach(t_ns, time.time_ns(), name, media_type, data)
        elif self._writer is not None:
            self._writer.attach(
                log_time=t_ns, create_time=time.time_ns(), name=name, media_type=media_type, data=data
            )


def package_versions(names: Sequence[str] = PACKAGES) -> dict[str, str]:
    """Installed versions of the packages a run depends on ('not installed' if absent)."""
    out = {"python": platform.python_version()}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def git_revision(where: Path | None = None) -> dict[str, str]:
    """The git revision of the source tree (and whether it has uncommitted changes), or {} outside git."""
    where = where or Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=2
        )
        if rev.returncode != 0:
            return {}
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=2,
        )
    except (OSError, subprocess.TimeoutExpired):
        return {}
    return {"revision": rev.stdout.strip(), "dirty": "true" if dirty.stdout.strip() else "false"}


def flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Nested mapping -> dotted keys with JSON-encoded leaf values (the 'parameters' metadata record)."""
    out: dict[str, str] = {}
    for key, value in values.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, dotted + "."))
        else:
            out[dotted] = json.dumps(value)
    return out


def write_run_header(log: RunLog, scenario: Any) -> None:
    """The metadata records and attachment every run log carries.

    scenario: a hil.scenario.Scenario (duck-typed here so the log does not depend on the schema).
    Records: 'scenario' (name, seed, duration, source), 'versions', 'parameters' (every scenario key,
    dotted, JSON values), 'git' (where there is a repository); attachment: the scenario file.
    """
    source = scenario.source_path
    log.metadata(
        "scenario",
        {
            "name": scenario.name,
            "seed": str(scenario.seed),
            "duration_s": repr(scenario.duration_s),
            "source": str(source or "built-in"),
            "description": scenario.description,
        },
    )
    log.metadata("versions", package_versions())
    log.metadata("parameters", flatten(scenario.model_dump(mode="json")))
    git = git_revision()
    if git:
        log.metadata("git", git)
    if scenario.source_text:
        name = source.name if source is not None else f"{scenario.name}.toml"
        log.attach(name, scenario.source_text.encode(), media_type="application/toml")


def write_run_result(log: RunLog, result: Mapping[str, Any]) -> None:
    """The 'result' metadata record at the end of a run: times, RTF, step and overrun counts, lateness."""
    log.metadata("result", flatten(result))
