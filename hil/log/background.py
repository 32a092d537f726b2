"""The run log's MCAP file written by a second process: the simulation loop hands it plain numbers.

A logged 12 s run spends as much CPU on its log as on the simulation, and most of that is Python: the JSON
text of ~18,000 messages (~320,000 float reprs, ~27,000 quaternions) and the SDK's ``Channel.log``. The loop
uses one core and holds the GIL, so a thread cannot take that work; a process can. ``RunLog(path,
background=True)`` keeps everything that checks a message in the loop (its channel, schema, frame tree, field
names, NaN/inf: the same errors at the same call) and ships the message's numbers as Python floats, batched
and pickled, through a pipe to ``python -m hil.log.background``. There the same encoders of hil.log.schemas
make the same JSON text, and the same foxglove-sdk writer (same channels in the same order, same options)
writes the file: the log is the one the in-process writer gives, message for message.

A pump thread in the parent writes the pipe (it blocks in ``write``, outside the GIL), so the loop never
waits for the worker and a Ctrl-C, which Python delivers to the main thread, never cuts a batch in half. The
worker runs in its own session (a terminal's Ctrl-C does not reach it) and finalises the file when the
parent closes the pipe: at the end of the run, on an exception, on Ctrl-C, or when the parent dies.
"""

from __future__ import annotations

import math
import os
import pickle
import queue
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hil.frames import Pose
from hil.log import schemas

BATCH_RECORDS = 512  # records per pickled batch: ~30 batches a second in the main job, each ~40 kB
CLOSE_TIMEOUT_S = 300.0  # the worker's backlog on a loaded machine; then it is killed
_PACKAGE_ROOT = str(Path(__file__).resolve().parents[2])  # the directory holding the hil package

Record = tuple[str, Any, Any, Any]  # (operation, topic or name, t_ns, arguments)


# --- the parent's side: numbers out of numpy, checked ------------------------------------------------------
def finite(*rows: Sequence[float]) -> bool:
    """Whether every number of ``rows`` (sequences of Python floats) is finite: one C ``sum`` per row, and
    an element-wise check only when the total is not finite (an overflowing sum of finite numbers passes)."""
    total = 0.0
    for row in rows:
        total += sum(row)
    if total - total == 0.0:
        return True
    return all(math.isfinite(v) for row in rows for v in row)


def plain_transform(pose: schemas.Transform) -> tuple[Any, bool]:
    """A Transform as pickle-cheap Python floats and whether they are finite: a Pose as ``(position,
    rotation rows)``, a homogeneous matrix's rows as they are."""
    if isinstance(pose, Pose):
        p, R = schemas.floats(pose.position)[:3], pose.rotation.tolist()
        return (p, R), finite(p, R[0], R[1], R[2])
    return pose, finite(pose[0], pose[1], pose[2])


def _restore_transform(plain: Any) -> schemas.Transform:
    if isinstance(plain, tuple):
        return Pose(np.array(plain[0]), np.array(plain[1]))
    return plain


def encode(kind: str, t_ns: int, args: tuple[Any, ...]) -> str:
    """The JSON text of one shipped message: the encoder of hil.log.schemas the in-process log calls, on the
    same values (a Pose rebuilt from its floats: the same bits)."""
    if kind == "tf":
        return schemas.frame_transforms_json(t_ns, [(p, c, _restore_transform(x)) for p, c, x in args[0]])
    if kind == "pose":
        return schemas.pose_in_frame_json(t_ns, args[0], _restore_transform(args[1]))
    if kind == "wrench":
        return schemas.wrench_json(t_ns, *args)
    if kind == "joints":
        return schemas.joint_state_json(t_ns, *args)
    if kind == "scalars":
        return schemas.scalars_json(t_ns, args[0])
    if kind == "text":
        return str(args[0])
    raise ValueError(f"kind: no encoder {kind!r}")


class BackgroundWriter:
    """The parent's end: starts the worker, batches records, and a pump thread feeds them to the pipe."""

    def __init__(
        self,
        path: Path,
        channels: Sequence[tuple[str, dict[str, Any], dict[str, str]]],
        compression: str,
        chunk_size: int,
        overwrite: bool,
    ) -> None:
        if path.exists() and not overwrite:
            raise FileExistsError(f"cannot create log {path}: the file exists")
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (_PACKAGE_ROOT, env.get("PYTHONPATH")) if p)
        self._stderr = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "hil.log.background"],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=self._stderr,
            env=env,
            start_new_session=True,  # a terminal's Ctrl-C goes to the run, which then closes the log
        )
        self._batches: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._pump_error: BaseException | None = None
        self._pump = threading.Thread(target=self._feed, name="hil-log-pump", daemon=True)
        self._pump.start()
        self._batch: list[Record] = [("open", str(path), None, (list(channels), compression, chunk_size))]
        self.flush()
        self._closed = False

    def message(self, kind: str, topic: str, t_ns: int, args: tuple[Any, ...]) -> None:
        self._batch.append((kind, topic, t_ns, args))
        if len(self._batch) >= BATCH_RECORDS:
            self.flush()

    def metadata(self, name: str, record: dict[str, str]) -> None:
        self._batch.append(("metadata", name, None, record))

    def attach(self, t_ns: int, create_time_ns: int, name: str, media_type: str, data: bytes) -> None:
        self._batch.append(("attach", name, t_ns, (create_time_ns, media_type, data)))

    def flush(self) -> None:
        if self._batch:
            batch, self._batch = self._batch, []
            self._batches.put(pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL))

    def _feed(self) -> None:
        stdin = self._proc.stdin
        assert stdin is not None
        try:
            while (data := self._batches.get()) is not None:
                stdin.write(len(data).to_bytes(8, "little"))
                stdin.write(data)
                stdin.flush()
        except BaseException as exc:  # the worker died (BrokenPipeError): close() reports its stderr
            self._pump_error = exc
        finally:
            try:
                stdin.close()
            except OSError:
                pass

    def close(self) -> None:
        """Send what is left, let the worker finalise the file, and wait for it. Idempotent; raises
        RuntimeError (with the worker's stderr) if the worker failed."""
        if self._closed:
            return
        self._closed = True
        self.flush()
        self._batches.put(None)
        self._pump.join()
        try:
            code = self._proc.wait(timeout=CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            code = self._proc.wait()
        self._stderr.seek(0)
        err = self._stderr.read().decode(errors="replace").strip()
        self._stderr.close()
        if code != 0 or self._pump_error is not None:
            raise RuntimeError(f"the log writer process failed (exit code {code}): {err or self._pump_error}")


# --- the worker's side -------------------------------------------------------------------------------------
def _read_batches(stream: Any) -> Any:
    """The pickled batches of ``stream`` until it ends (a cut batch ends it too)."""
    while len(head := stream.read(8)) == 8:
        size = int.from_bytes(head, "little")
        data = stream.read(size)
        if len(data) < size:
            return
        yield pickle.loads(data)


def serve(stream: Any) -> None:
    """Write the file the records of ``stream`` describe; finalise it when the stream ends or a record
    fails."""
    from hil.log.writer import open_channels, open_mcap_file  # the in-process log's own file set-up

    channels: dict[str, Any] = {}
    writer: Any = None
    try:
        for batch in _read_batches(stream):
            for op, topic, t_ns, args in batch:
                if op == "open":
                    specs, compression, chunk_size = args
                    context, channels = open_channels(specs)
                    writer = open_mcap_file(Path(topic), context, compression, chunk_size, overwrite=True)
                elif op == "metadata":
                    writer.write_metadata(topic, args)
                elif op == "attach":
                    create_time, media_type, data = args
                    writer.attach(
                        log_time=t_ns, create_time=create_time, name=topic, media_type=media_type, data=data
                    )
                else:
                    channels[topic].log(encode(op, t_ns, args).encode(), log_time=t_ns)
    finally:
        if writer is not None:
            writer.close()
        for channel in channels.values():
            channel.close()


def main() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when the log ends
    serve(sys.stdin.buffer)


if __name__ == "__main__":
    main()
