"""The run log's MCAP file written by a second process: the simulation loop hands it plain numbers.

A logged 12 s run spent as much CPU on its log as on the simulation, most of it Python: the JSON text of
~18,000 messages (~320,000 float reprs, ~27,000 quaternions) and the SDK's ``Channel.log``. The loop uses
one core and holds the GIL, so a thread cannot take that work; a process can. ``RunLog(path,
background=True)`` keeps everything that checks a message in the loop (its channel, schema, frame tree,
field names, NaN/inf: the same errors at the same call) and ships the message's numbers as Python floats,
batched and pickled, through a pipe to a child process (forked on Linux, as the engine's process workers:
it starts with every module imported, and ignores SIGINT). There the same encoders of hil.log.schemas make
the same JSON text and the same foxglove-sdk writer (same channels in the same order, same options) writes
the file: the log is the one the in-process writer gives, message for message.

A pump thread in the parent writes the pipe (it blocks in ``send_bytes`` outside the GIL), so the loop never
waits for the worker, and a Ctrl-C, which Python delivers to the main thread, never cuts a batch in half.
The child creates the file before the run starts (an error is raised by ``RunLog.open``) and finalises it at
the parent's end-of-log message (``RunLog.close``: at the end of the run, on an exception, on Ctrl-C) or
when the pipe closes (the parent died); ``close`` raises if the child failed, with its traceback.

A derived message (hil.log.writer.RunLog.derive) crosses as its function's arguments: the child, a fork made
after the functions were registered, calls its copy of the function and writes the message through a RunLog
of its own whose sink encodes at once (``RunLog.through``): the checks, atoms and encoders of the parent's
background path, so the same bytes. The loop then spends nothing on what only the log needs (the main job's
frame tree kinematics and directional index: ~0.45 s of its ~2 s, docs/perf.md).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import pickle
import queue
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from hil.engine.worker import close_inherited, default_start_method, may_have_children, wait_for_message
from hil.log import schemas

BATCH_ATOMS = 16384  # atoms per batch: the main job sends 39 batches (615 000 atoms, 4.3 MB pickled)
# the worker yields to the loop where the cores are busy (it catches up at the end); on an idle core it
# runs at once
WORKER_NICENESS = 5
OPEN_TIMEOUT_S = 60.0
CLOSE_TIMEOUT_S = 300.0  # the worker's backlog on a loaded machine; then it is killed


# --- the parent's side: numbers out of numpy, checked, flat -------------------------------------------------
# A batch is one flat list of atoms (str, int, float, ...): per message its kind, topic, t_ns, the number n of
# atoms that follow, and those n atoms. Floats and strings are not tracked by the cyclic garbage collector,
# so a batch held for ~500 messages is one tracked object; a list or tuple per message (held until the
# batch is sent) would trigger a collection every ~700 of them (~200 a run, ~0.14 s).
def finite(*rows: Sequence[float]) -> bool:
    """Whether every number of ``rows`` (sequences of Python floats) is finite: one C ``sum`` per row, and
    an element-wise check only when the total is not finite (an overflowing sum of finite numbers passes)."""
    total = 0.0
    for row in rows:
        total += sum(row)
    if total - total == 0.0:
        return True
    return all(math.isfinite(v) for row in rows for v in row)


def flat_transform(pose: schemas.Transform, out: list[Any]) -> float:
    """Append a Transform's 12 numbers (schemas.TransformNumbers: the encoders' form, so the worker builds no
    Pose and no rows) to ``out`` and return their sum (finite iff they are, but for an overflow)."""
    numbers = schemas.transform_numbers(pose)
    out += numbers
    return sum(numbers)  # a non-number raises here, at the call


def flat_edges(edges: Sequence[tuple[str, str, schemas.Transform]]) -> tuple[list[Any], bool]:
    """A frame tree's (parent, child, Transform) edges as atoms (their count, then parent, child and the
    transform's 12 numbers per edge) and whether their numbers are all finite (one total for the tree)."""
    out: list[Any] = [len(edges)]
    total = 0.0
    for parent, child, pose in edges:
        out += (parent, child)
        total += flat_transform(pose, out)
    return out, total - total == 0.0 or finite([v for v in out if isinstance(v, float)])


def flat_pose(frame_id: str, pose: schemas.Transform) -> tuple[list[Any], bool]:
    out: list[Any] = [frame_id]
    total = flat_transform(pose, out)
    return out, total - total == 0.0 or finite(out[1:])


def flat_wrench(frame_id: str, wrench: Any) -> tuple[list[Any], bool]:
    f = schemas.floats(wrench)[:6]
    return [frame_id, *f], finite(f)


def flat_joints(
    names: Sequence[str], position: Any, velocity: Any = (), effort: Any = ()
) -> tuple[list[Any], bool]:
    """Names, positions, velocities, efforts: each its length, then its atoms."""
    q, qd, tau = schemas.floats(position), schemas.floats(velocity), schemas.floats(effort)
    return [len(names), *names, len(q), *q, len(qd), *qd, len(tau), *tau], finite(q, qd, tau)


def _sequences(atoms: Sequence[Any], count: int) -> list[Sequence[Any]]:
    """``count`` length-prefixed sequences from ``atoms``."""
    out, i = [], 0
    for _ in range(count):
        n = atoms[i]
        out.append(atoms[i + 1 : i + 1 + n])
        i += 1 + n
    return out


def encode(kind: str, t_ns: int, atoms: Sequence[Any]) -> str:
    """The JSON text of one shipped message: the encoder of hil.log.schemas the in-process log calls, on the
    same values."""
    if kind == "tf":  # per edge: parent, child, 12 numbers
        edges = [(atoms[i], atoms[i + 1], atoms[i + 2 : i + 14]) for i in range(1, 1 + 14 * atoms[0], 14)]
        return schemas.frame_transforms_numbers_json(t_ns, edges)
    if kind == "pose":
        return schemas.pose_in_frame_numbers_json(t_ns, atoms[0], atoms[1:13])
    if kind == "wrench":
        return schemas.wrench_json(t_ns, atoms[0], atoms[1:])
    if kind == "joints":
        return schemas.joint_state_json(t_ns, *_sequences(atoms, 4))
    if kind == "scalars":
        n = atoms[0]  # the count, the names, the numbers
        return schemas.scalars_fields_json(t_ns, atoms[1 : 1 + n], atoms[1 + n :])
    if kind == "text":
        return str(atoms[0])
    raise ValueError(f"kind: no encoder {kind!r}")


def available() -> bool:
    """Whether this process may start the writer (`hil.engine.worker.may_have_children`: not in a daemonic
    process, e.g. a Dask worker of a campaign; there the log is written in-process, the same file)."""
    return may_have_children()


def forks() -> bool:
    """Whether the writer process is a fork of this one (`hil.engine.worker.default_start_method`: on
    Linux): only then does it hold the derived messages' functions and what they close over (spawned, it
    would need them pickled, which a closure is not; RunLog then calls them in this process)."""
    return default_start_method() == "fork"


class BackgroundWriter:
    """The parent's end: starts the worker, batches records, and a pump thread feeds them to the pipe."""

    def __init__(
        self,
        path: Path,
        channels: Sequence[tuple[str, dict[str, Any], Mapping[str, str]]],
        compression: str,
        chunk_size: int,
        overwrite: bool,
        start_method: str | None = None,
        derived: Mapping[str, Callable[..., Any]] | None = None,
    ) -> None:
        if path.exists() and not overwrite:
            raise FileExistsError(f"cannot create log {path}: the file exists")
        for stream in (sys.stdout, sys.stderr):  # a forked child would flush a copy of what they buffer
            if stream is not None:
                stream.flush()
        ctx = multiprocessing.get_context(start_method or default_start_method())
        batches_out, self._batches_in = ctx.Pipe(duplex=False)
        self._status, status_out = ctx.Pipe(duplex=False)
        self._process = ctx.Process(
            target=_serve,
            # forked (``forks``): the derived functions are the parent's objects, not pickled
            args=(
                batches_out,
                status_out,
                os.getpid(),
                (self._batches_in, self._status),
                dict(derived or {}),
            ),
            name="hil-log-writer",
            daemon=True,
        )
        self._process.start()
        batches_out.close()
        status_out.close()
        self._queue: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._pump_error: BaseException | None = None
        self._pump = threading.Thread(target=self._feed, name="hil-log-pump", daemon=True)
        self._pump.start()
        specs = [(t, s, dict(m)) for t, s, m in channels]
        self._batch: list[Any] = ["open", str(path), 0, 3, specs, compression, chunk_size]
        self.flush()
        self._closed = False
        self.worker_cpu_s: float | None = None
        self.derived_counts: dict[str, int] = {}  # the derived messages the worker wrote, once closed
        # the file is created before the run starts, as in-process: an error here, not after the run
        opened: Any = self._status.recv() if self._status.poll(OPEN_TIMEOUT_S) else None
        if opened != "opened":
            self._closed = True
            self._queue.put(None)
            self._pump.join()
            self._process.join(5.0)
            if self._process.is_alive():
                self._process.kill()
                self._process.join()
            self._process.close()
            self._status.close()
            if isinstance(opened, BaseException):
                raise opened
            raise RuntimeError(f"the log writer process did not open {path}: {opened}")

    def message(self, kind: str, topic: str, t_ns: int, atoms: Sequence[Any]) -> None:
        """One message: its kind (an ``encode`` branch), topic, time and atoms."""
        batch = self._batch
        batch += (kind, topic, t_ns, len(atoms))
        batch += atoms
        if len(batch) >= BATCH_ATOMS:
            self.flush()

    def metadata(self, name: str, record: dict[str, str]) -> None:
        self._batch += ("metadata", name, 0, 1, record)

    def attach(self, t_ns: int, create_time_ns: int, name: str, media_type: str, data: bytes) -> None:
        self._batch += ("attach", name, t_ns, 3, create_time_ns, media_type, data)

    def flush(self) -> None:
        if self._batch:
            batch, self._batch = self._batch, []
            # pickle, not marshal: marshal writes any buffer (a numpy string or scalar) as bytes, silently
            self._queue.put(pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL))

    def _feed(self) -> None:
        try:
            while (data := self._queue.get()) is not None:
                self._batches_in.send_bytes(data)
            self._batches_in.send_bytes(b"")  # the end: finalise the file
        except BaseException as exc:  # the worker died (BrokenPipeError): close() says so
            self._pump_error = exc
        finally:
            self._batches_in.close()

    def close(self) -> None:
        """Send what is left, let the worker finalise the file, and wait for it. Idempotent; raises
        RuntimeError (with the worker's traceback) if the worker failed."""
        if self._closed:
            return
        self._closed = True
        self.flush()
        self._queue.put(None)
        self._pump.join()
        status: Any = None
        if self._status.poll(CLOSE_TIMEOUT_S):
            try:
                status = self._status.recv()
            except EOFError:
                pass
        self._process.join(CLOSE_TIMEOUT_S if status is not None else 5.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        code = self._process.exitcode
        self._process.close()
        self._status.close()
        if not isinstance(status, tuple) or self._pump_error is not None:
            raise RuntimeError(
                f"the log writer process failed (exit code {code}): {status or self._pump_error}"
            )
        self.worker_cpu_s = float(status[1])  # ("ok", the worker's CPU time, its derived messages' counts)
        self.derived_counts = dict(status[2])


# --- the worker's side -------------------------------------------------------------------------------------
def _serve(
    batches: Connection,
    status: Connection,
    parent_pid: int,
    parent_ends: tuple[Connection, ...],
    derived: Mapping[str, Callable[..., Any]],
) -> None:
    close_inherited(*parent_ends)  # the parent's death (or its close) is then the pipe's end here
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the run's: it closes the log
    if WORKER_NICENESS and hasattr(os, "nice"):
        os.nice(WORKER_NICENESS)
    opened = False

    def on_open() -> None:
        nonlocal opened
        opened = True
        status.send("opened")

    counts: dict[str, int] = {}
    try:
        counts = serve(batches, on_open, parent_pid, derived)
    except BaseException as exc:
        # before the file is open: the exception itself (RunLog.open raises it); later: its traceback
        try:
            status.send(traceback.format_exc() if opened else exc)
        except Exception:  # an exception that does not pickle
            status.send(traceback.format_exc())
    else:
        status.send(("ok", time.process_time(), counts))  # a forked child's CPU time starts at zero
    finally:
        status.close()
        batches.close()


def _batches(conn: Connection, parent_pid: int | None = None) -> Iterator[list[Any]]:
    """The batches of ``conn`` until the empty message, the parent's end of the pipe closes, or the process
    ``parent_pid`` (None: not watched) is gone (a SIGKILLed run: the file is finalised with what came)."""
    while True:
        if parent_pid is not None and not wait_for_message(conn, parent_pid):
            return
        try:
            data = conn.recv_bytes()
        except EOFError:
            return
        if not data:
            return
        yield pickle.loads(data)


class _ChannelSink:
    """The worker's RunLog's sink (BackgroundWriter's ``message``): a message's atoms encoded and written at
    once, as a shipped message's are."""

    def __init__(self, channels: Mapping[str, Any]) -> None:
        self._channels = channels

    def message(self, kind: str, topic: str, t_ns: int, atoms: Sequence[Any]) -> None:
        self._channels[topic].log(encode(kind, t_ns, atoms).encode(), log_time=t_ns)


def serve(
    conn: Connection,
    on_open: Callable[[], None] = lambda: None,
    parent_pid: int | None = None,
    derived: Mapping[str, Callable[..., Any]] | None = None,
) -> dict[str, int]:
    """Write the file the records of ``conn`` describe (``on_open()`` once it is created), the derived
    messages with the functions ``derived`` (topic -> RunLog.derive's function); finalise it at their end,
    when a record fails, or when the process ``parent_pid`` (None: not watched) dies. Returns the number of
    derived messages written, by topic."""
    # the in-process log's own file set-up, and its methods for the derived messages
    from hil.log.channels import ChannelSpec
    from hil.log.writer import RunLog, open_channels, open_mcap_file

    channels: dict[str, Any] = {}
    writer: Any = None
    derived_log: RunLog | None = None
    try:
        for batch in _batches(conn, parent_pid):
            i = 0
            while i < len(batch):
                op, topic, t_ns, n = batch[i : i + 4]
                args = batch[i + 4 : i + 4 + n]
                i += 4 + n
                if op == "open":
                    specs, compression, chunk_size = args
                    context, channels = open_channels(specs)
                    writer = open_mcap_file(Path(topic), context, compression, chunk_size, overwrite=True)
                    specs_of_log = [ChannelSpec(t, schema, metadata=m) for t, schema, m in specs]
                    derived_log = RunLog.through(_ChannelSink(channels), specs_of_log, derived or {})
                    on_open()
                elif op == "metadata":
                    writer.write_metadata(topic, args[0])
                elif op == "attach":
                    create_time, media_type, data = args
                    writer.attach(
                        log_time=t_ns, create_time=create_time, name=topic, media_type=media_type, data=data
                    )
                elif op == "derived":
                    assert derived_log is not None
                    derived_log.write_derived(topic, t_ns, args)
                else:
                    channels[topic].log(encode(op, t_ns, args).encode(), log_time=t_ns)
    finally:
        if writer is not None:
            writer.close()
        for channel in channels.values():
            channel.close()
    if derived_log is None:
        return {}
    return {topic: derived_log.counts[topic] for topic in derived or {}}
