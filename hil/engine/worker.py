"""Where the step of an offloaded component runs: inline, in a worker thread, or in a worker process.

The scheduler hands a worker the *work* of an offloaded step (``Component.work``: a callable of no
arguments) at the step's instant and takes its result at the delivery instant (``result()`` waits for it
there if it is not done). Each worker holds at most one step in flight (an offloaded component is busy
until its delivery). All three give the same value for the same work; they differ in where the work runs:

- ``InlineWorker``: at once, in the loop (``Scheduler(..., workers=False)``: the synchronous reference,
  for a debugger or a profiler). An exception is held back and raised at delivery, as a worker's would be.
- ``ThreadWorker``: a thread of this process. Shares the GIL: work that holds it (pure-Python loops)
  still slows the loop; numpy, sleeps and I/O release it. A running step cannot be cancelled: ``close``
  waits for it.
- ``ProcessWorker``: a child process (``multiprocessing``) started when the run starts, before the first
  deadline, so the work really runs on another core. The work and its result cross a pipe: both must be
  picklable (module-level functions and plain data, e.g. ``functools.partial(f, config)``). Ctrl-C is
  the loop's (the child ignores SIGINT); ``close`` ends the child (SIGTERM while a step is in flight,
  SIGKILL if it does not go) and joins it: no process outlives the run. A daemonic process (a Dask
  worker of a campaign) may not have children: there the work runs inline, in the loop (the same values).
  Not in a thread: such a process is one of a pool already sized to the cores, where a thread only
  contends for them (measured: `hil bench campaign`'s 1-worker baseline ran faster by the PSO thread's
  overlap while the 2-worker wall time stayed 10.4 s, i.e. the pool's speed-up fell from 1.81x to 1.65x).

An exception raised by the work is raised again by ``result()`` in the loop, with a note naming the
component and the step's time (a process worker's traceback is chained as the cause).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from multiprocessing.connection import Connection
from typing import Any

Work = Callable[[], Any]
_JOIN_TIMEOUT_S = 5.0


def default_start_method() -> str:
    """fork on Linux (the child starts in milliseconds with every module already imported; see
    docs/engine.md for the measured start costs), else spawn (Windows has no fork; on macOS it is unsafe
    with the system frameworks, and Python's own default there is spawn)."""
    return "fork" if sys.platform.startswith("linux") else "spawn"


def may_have_children() -> bool:
    """Whether this process may start child processes: a daemonic one (a Dask worker of a campaign) may
    not (multiprocessing forbids it); there process workers, and the log's writer, run in-process."""
    return not multiprocessing.current_process().daemon


ORPHAN_POLL_S = 0.5
"""How often a waiting child checks that the process that started it is still there (s)."""


def wait_for_message(conn: Connection, parent_pid: int) -> bool:
    """Block until ``conn`` has a message or its other end closed (True), or the process ``parent_pid``
    that started this child is gone (False). A forked child inherits copies of its parent's pipe ends, and
    so do its siblings, so the parent's death (a SIGKILL) does not always close the pipe: without this
    check the child would wait for ever, an orphan."""
    while not conn.poll(ORPHAN_POLL_S):
        if os.getppid() != parent_pid:
            return False
    return True


def close_inherited(*ends: Connection) -> None:
    """In a child, close its copies of the parent's ends of their pipes: a forked child inherits every file
    descriptor, so while it holds a copy of the end the parent writes, the parent's death (a SIGKILL in the
    middle of a message) never closes the pipe for it, and its read of the rest waits for ever."""
    for end in ends:
        end.close()


def _timed(work: Work) -> tuple[Any, int]:
    start = time.perf_counter_ns()
    value = work()
    return value, time.perf_counter_ns() - start


def _with_note(exc: BaseException, name: str, t_ns: int) -> BaseException:
    exc.add_note(f"(in the offloaded step of component {name!r} at t = {t_ns} ns)")
    return exc


class InlineWorker:
    """Runs the work at once, in the loop; holds its result (or exception) until ``result()``."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._pending: tuple[int, tuple[Any, int] | None, Exception | None] | None = None

    def start(self) -> None:
        """Nothing to start."""

    def submit(self, t_ns: int, work: Work) -> None:
        """Run ``work`` now, in the caller's thread; its result (or exception) is held for :meth:`result`."""
        try:
            self._pending = (t_ns, _timed(work), None)
        except Exception as exc:  # held back to the delivery instant; Ctrl-C is not held back
            self._pending = (t_ns, None, exc)

    def done(self) -> bool:
        """Always True: the work ran in :meth:`submit`."""
        return True

    def result(self) -> tuple[Any, int]:
        """The work's value and its duration (ns); raises the work's exception."""
        assert self._pending is not None, "result() without a step in flight"
        t_ns, value, exc = self._pending
        self._pending = None
        if exc is not None:
            raise _with_note(exc, self.name, t_ns)
        assert value is not None
        return value

    def close(self) -> None:
        """Drop a result not collected."""
        self._pending = None


class ThreadWorker:
    """Runs the work in one thread of this process."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._pool: ThreadPoolExecutor | None = None
        self._future: Future[tuple[Any, int]] | None = None
        self._t_ns = 0

    def start(self) -> None:
        """Start the worker thread (a one-thread pool)."""
        self._pool = ThreadPoolExecutor(1, thread_name_prefix=self.name)

    def submit(self, t_ns: int, work: Work) -> None:
        """Hand ``work`` to the worker thread; returns at once."""
        assert self._pool is not None, "submit() before start()"
        self._t_ns = t_ns
        self._future = self._pool.submit(_timed, work)

    def done(self) -> bool:
        """Whether the work in flight has finished."""
        return self._future is not None and self._future.done()

    def result(self) -> tuple[Any, int]:
        """(the work's result, its duration in ns); re-raises the work's exception."""
        assert self._future is not None, "result() without a step in flight"
        future, self._future = self._future, None
        try:
            return future.result()
        except Exception as exc:
            raise _with_note(exc, self.name, self._t_ns) from None

    def close(self) -> None:
        """Stop the thread, cancelling work not started, waiting for work running."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._future = None


class RemoteTraceback(Exception):
    """The traceback of an exception raised in a process worker (chained as the cause of the re-raise)."""

    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.text = text

    def __str__(self) -> str:
        return f"\n{self.text}"


def _serve(conn: Connection, parent_pid: int, parent_end: Connection) -> None:
    """The child's loop: receive a work, run it, send back (ok, value or exception, duration, traceback);
    ends when the loop says so, closes its end, or dies."""
    close_inherited(parent_end)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's: it ends this process
    while True:
        if not wait_for_message(conn, parent_pid):  # the loop's process died (e.g. SIGKILL)
            return
        try:
            work = conn.recv()
        except EOFError:  # the loop went away
            return
        if work is None:
            return
        start = time.perf_counter_ns()
        try:
            reply: tuple[Any, ...] = (True, work(), time.perf_counter_ns() - start, "")
        except Exception as exc:
            reply = (False, exc, time.perf_counter_ns() - start, traceback.format_exc())
        try:
            conn.send(reply)
        except Exception as exc:  # an unpicklable value or exception: say what it was
            text = reply[3] or traceback.format_exc()
            what = "result" if reply[0] else f"exception {type(reply[1]).__name__}: {reply[1]}"
            conn.send((False, TypeError(f"the work's {what} cannot be sent back: {exc}"), reply[2], text))


class ProcessWorker:
    """Runs the work in one child process, started by ``start()`` with ``start_method``
    (``default_start_method()`` if None)."""

    def __init__(self, name: str, start_method: str | None = None) -> None:
        self.name = name
        self.start_method = start_method or default_start_method()
        self._process: multiprocessing.process.BaseProcess | None = None
        self._conn: Connection | None = None
        self._in_flight = False
        self._t_ns = 0

    def start(self) -> None:
        """Start the worker process (stdout and stderr flushed first: a forked child would repeat what they
        buffer)."""
        for stream in (sys.stdout, sys.stderr):  # a forked child would flush a copy of what they buffer
            if stream is not None:
                stream.flush()
        ctx = multiprocessing.get_context(self.start_method)
        parent, child = ctx.Pipe()
        process = ctx.Process(
            target=_serve, args=(child, os.getpid(), parent), name=f"hil-worker-{self.name}", daemon=True
        )
        process.start()
        child.close()
        self._process, self._conn = process, parent

    def submit(self, t_ns: int, work: Work) -> None:
        """Send ``work`` (pickled) to the worker process; returns at once."""
        assert self._conn is not None, "submit() before start()"
        self._t_ns = t_ns
        try:
            self._conn.send(work)
        except Exception as exc:  # e.g. a lambda or a local function: not picklable
            raise _with_note(exc, self.name, t_ns) from None
        self._in_flight = True

    def done(self) -> bool:
        """Whether the worker's answer is waiting."""
        return self._conn is not None and self._in_flight and self._conn.poll()

    def result(self) -> tuple[Any, int]:
        """(the work's result, its duration in ns); re-raises the work's exception, or a RuntimeError if the
        worker died."""
        assert self._conn is not None and self._in_flight, "result() without a step in flight"
        try:
            ok, value, duration_ns, text = self._conn.recv()
        except (EOFError, ConnectionError):
            assert self._process is not None
            self._process.join(_JOIN_TIMEOUT_S)
            raise RuntimeError(
                f"the worker process of component {self.name!r} died "
                f"(exit code {self._process.exitcode}) in the step at t = {self._t_ns} ns"
            ) from None
        self._in_flight = False
        if not ok:
            raise _with_note(value, self.name, self._t_ns) from RemoteTraceback(text)
        return value, duration_ns

    def close(self) -> None:
        """End the child (at once if a step is in flight: it is cancelled) and join it."""
        process, conn = self._process, self._conn
        self._process = self._conn = None
        if process is None or conn is None:
            return
        try:
            if self._in_flight:
                process.terminate()
            else:
                conn.send(None)
        except (BrokenPipeError, OSError):
            pass  # already gone
        process.join(_JOIN_TIMEOUT_S)
        if process.is_alive():
            process.kill()
            process.join()
        process.close()
        conn.close()
        self._in_flight = False


Worker = InlineWorker | ThreadWorker | ProcessWorker


def make_worker(name: str, offload: str, inline: bool, start_method: str | None = None) -> Worker:
    """The worker of an offloaded component: ``offload`` "thread" or "process" (inline in a daemonic
    process, which may not have children and is one of a pool sized to the cores: module doc);
    ``inline``: run it in the loop instead (the synchronous reference)."""
    if inline:
        return InlineWorker(name)
    if offload == "process":
        if not may_have_children():
            return InlineWorker(name)  # a daemonic process (a Dask worker) may not have children
        return ProcessWorker(name, start_method)
    if offload == "thread":
        return ThreadWorker(name)
    raise ValueError(f"offload must be 'thread' or 'process', got {offload!r}")
