"""Offloaded components in worker threads and processes: delivered exactly at trigger + latency, the same
values as the synchronous (inline) run, a worker's error is the component's, the loop waits for a slow
worker, and no worker outlives the run (also on Ctrl-C).

The work functions are module-level so a process worker can receive them (pickled by reference)."""

from __future__ import annotations

import functools
import multiprocessing
import os
import pickle
import sys
import threading
import time

import numpy as np
import pytest

from hil.engine import NS_PER_S, Component, FunctionComponent, RealTime, Scheduler, System
from tests.offload_parts import Probe, contact_once
from tests.processes import process_exited, sigkill_after_first_line

MS = 1_000_000
KINDS = ["inline", "thread", "process"]


def seeded_search(t_ns: int, inputs: dict) -> dict:
    """Numpy work whose result depends on its input to the bit (a stand-in for the optimiser)."""
    rng = np.random.default_rng(inputs["contact"])
    x = rng.standard_normal((200, 3))
    return {"y": (float(np.linalg.norm(x @ x.T)), os.getpid())}


def where_search(t_ns: int, inputs: dict) -> dict:
    """Whether the work runs in the loop's (main) thread."""
    return {"y": threading.current_thread() is threading.main_thread()}


def failing_search(t_ns: int, inputs: dict) -> dict:
    raise ValueError(f"no feasible candidate for contact at {inputs['contact']}")


def slow_search(t_ns: int, inputs: dict) -> dict:
    time.sleep(0.3)
    return {"y": ("slow", t_ns)}


def endless_search(t_ns: int, inputs: dict) -> dict:
    time.sleep(60.0)
    return {"y": "never"}


def offload_system(work, kind: str, latency_ns: int = 20 * MS) -> tuple[System, Probe]:
    """contact (125 Hz, one sample at 8 ms) -> opt (event, offloaded) -> probe (1 kHz)."""
    s = System()
    s.add(FunctionComponent("contact", contact_once, rate_hz=125, outputs=("contact",)))
    offload = "thread" if kind == "inline" else kind
    s.add(
        FunctionComponent(
            "opt",
            work,
            trigger="contact",
            inputs={"contact": None},
            outputs={"y": None},
            latency_ns=latency_ns,
            offload=offload,
        )
    )
    probe = s.add(Probe("probe", 1000))
    s.connect("contact.contact", "opt.contact")
    s.connect("opt.y", "probe.u")
    return s, probe


def scheduler(s: System, kind: str, **kw) -> Scheduler:
    return Scheduler(s, workers=kind != "inline", **kw)


@pytest.mark.parametrize("kind", KINDS)
def test_delivered_exactly_at_trigger_plus_latency(kind):
    """Triggered at 8 ms (the contact sample) with 20 ms latency: the 1 kHz probe holds nothing up to
    27 ms and the result from 28 ms = 8 + 20 ms on (the delivery comes first at its instant)."""
    s, probe = offload_system(seeded_search, kind)
    result = scheduler(s, kind).run(50 * MS)
    seen = dict(probe.seen)
    assert seen[27 * MS] is None and seen[28 * MS] is not None
    assert all(u is None for t, u in probe.seen if t < 28 * MS)
    assert all(u == seen[28 * MS] for t, u in probe.seen if t >= 28 * MS)
    assert result.steps["opt"] == 1 and result.skipped == {"opt": 0}
    pid = seen[28 * MS][1]
    assert (pid != os.getpid()) == (kind == "process")  # the process worker is another process
    assert multiprocessing.active_children() == []  # joined at the end of the run


def test_every_worker_gives_the_synchronous_values_to_the_bit():
    """The same work inline (the synchronous reference), in a thread and in a process: identical values
    at identical sim times, and identical to calling the work directly with the input it was given."""
    runs = {}
    for kind in KINDS:
        s, probe = offload_system(seeded_search, kind)
        scheduler(s, kind).run(50 * MS)
        runs[kind] = [(t, None if u is None else u[0]) for t, u in probe.seen]
    assert runs["thread"] == runs["inline"] and runs["process"] == runs["inline"]
    direct = seeded_search(8 * MS, {"contact": 8 * MS})["y"][0]
    assert runs["process"][-1] == (49 * MS, direct)


@pytest.mark.parametrize("kind", KINDS)
def test_a_worker_error_is_the_component_s_error_at_delivery(kind):
    """The work raises: Scheduler.run raises that exception (with a note naming the component) at the
    delivery instant 28 ms, as in every mode; the probe stepped up to 27 ms; no worker is left."""
    s, probe = offload_system(failing_search, kind)
    with pytest.raises(ValueError, match="no feasible candidate for contact at 8000000") as info:
        scheduler(s, kind).run(50 * MS)
    assert any("'opt'" in note for note in info.value.__notes__)
    assert probe.seen[-1][0] == 27 * MS
    assert multiprocessing.active_children() == []


@pytest.mark.parametrize("kind", ["thread", "process"])
def test_the_loop_waits_for_a_slow_worker(kind):
    """A 0.3 s search with 10 ms latency, as fast as possible: still delivered at 8 + 10 = 18 ms; the loop
    waited for it (the run cannot end before the worker's 0.3 s, though its own work takes microseconds)."""
    s, probe = offload_system(slow_search, kind, latency_ns=10 * MS)
    result = Scheduler(s).run(30 * MS)
    seen = dict(probe.seen)
    assert seen[17 * MS] is None and seen[18 * MS] == ("slow", 8 * MS)
    assert result.wall_time_s >= 0.3
    assert result.offload_wait_s["opt"] > 0.0
    assert result.overruns["opt"] == 0  # no deadline as fast as possible


def test_a_late_process_worker_is_an_overrun_in_real_time():
    """0.3 s of work with 10 ms latency paced by the wall clock: its delivery is a deadline miss."""
    s, _ = offload_system(slow_search, "process", latency_ns=10 * MS)
    result = Scheduler(s).run(30 * MS, pacer=RealTime())
    assert result.overruns["opt"] == 1 and result.offload_wait_s["opt"] > 0.0


class CtrlC(Component):
    """Raises KeyboardInterrupt at its tick at ``at_ns`` (what Ctrl-C does to the loop)."""

    def __init__(self, at_ns: int) -> None:
        super().__init__("ctrl_c", rate_hz=1000)
        self.at_ns = at_ns

    def step(self, t_ns: int, inputs: dict) -> dict:
        if t_ns == self.at_ns:
            raise KeyboardInterrupt
        return {}


class Boom(Component):
    def __init__(self, at_ns: int) -> None:
        super().__init__("boom", rate_hz=1000)
        self.at_ns = at_ns

    def step(self, t_ns: int, inputs: dict) -> dict:
        if t_ns == self.at_ns:
            raise RuntimeError("boom")
        return {}


def test_ctrl_c_cancels_and_joins_the_process_worker():
    """Ctrl-C at 12 ms while a 60 s search is in flight: the run ends interrupted at 12 ms at once (the
    worker is terminated, not waited for) and no child process is left."""
    s, _ = offload_system(endless_search, "process", latency_ns=NS_PER_S)
    s.add(CtrlC(12 * MS))
    result = Scheduler(s).run(2 * NS_PER_S)
    assert result.interrupted and result.sim_time_ns == 12 * MS
    assert result.wall_time_s < 30.0  # far less than the search's 60 s
    assert multiprocessing.active_children() == []


def test_another_component_s_error_cancels_the_process_worker():
    s, _ = offload_system(endless_search, "process", latency_ns=NS_PER_S)
    s.add(Boom(12 * MS))
    start = time.perf_counter()
    with pytest.raises(RuntimeError, match="boom"):
        Scheduler(s).run(2 * NS_PER_S)
    assert time.perf_counter() - start < 30.0
    assert multiprocessing.active_children() == []


def test_unpicklable_work_for_a_process_worker_fails_at_its_trigger():
    """A lambda cannot cross to a process: the error is raised at the trigger (8 ms), naming the component."""
    s, probe = offload_system(lambda t, i: {"y": 1}, "process")
    with pytest.raises((pickle.PicklingError, AttributeError)) as info:
        Scheduler(s).run(50 * MS)
    assert any("'opt'" in note for note in info.value.__notes__)
    assert probe.seen[-1][0] == 7 * MS  # the probe's last tick before the contact instant
    assert multiprocessing.active_children() == []


def test_work_and_finish_split_the_step():
    """A component with its own work (in the worker) and finish (in the loop, at delivery)."""

    class Square(Component):
        def __init__(self) -> None:
            super().__init__(
                "sq",
                trigger="contact",
                inputs={"contact": None},
                outputs=("y",),
                latency_ns=5 * MS,
                offload="process",
            )
            self.finished_at: list[int] = []

        def work(self, t_ns, inputs):
            return _square_of(inputs["contact"])

        def finish(self, t_ns, result):
            self.finished_at.append(t_ns)
            return {"y": result + 1}

    s = System()
    s.add(FunctionComponent("contact", contact_once, rate_hz=125, outputs=("contact",)))
    sq = s.add(Square())
    probe = s.add(Probe("probe", 1000))
    s.connect("contact.contact", "sq.contact")
    s.connect("sq.y", "probe.u")
    Scheduler(s).run(20 * MS)
    assert dict(probe.seen)[13 * MS] == (8 * MS) ** 2 + 1 and dict(probe.seen)[12 * MS] is None
    assert sq.finished_at == [8 * MS]  # finish gets the step's time


def _square_of(x: int) -> functools.partial:
    """A picklable work: pow(x, 2)."""
    return functools.partial(pow, x, 2)


def test_offload_declarations_are_checked():
    with pytest.raises(ValueError, match="offload needs latency_ns"):
        Component("x", rate_hz=1, offload="process")
    with pytest.raises(ValueError, match="offload must be 'thread' or 'process'"):
        Component("x", rate_hz=1, latency_ns=MS, offload="gpu")
    assert Component("x", rate_hz=1, latency_ns=MS).offload == "thread"
    assert Component("x", rate_hz=1).offload is None
    c = Component("x", rate_hz=1, latency_ns=MS)
    c.offload = "process"  # may be chosen after construction, before a run
    assert c.offload == "process"
    with pytest.raises(ValueError, match="offload must be 'thread' or 'process'"):
        c.offload = "gpu"


def _run_in_daemon(queue: multiprocessing.Queue) -> None:
    """In a daemonic process (as a Dask worker is): the process-offloaded component still runs."""
    s, probe = offload_system(seeded_search, "process")
    s_where, probe_where = offload_system(where_search, "process")
    Scheduler(s).run(50 * MS)
    Scheduler(s_where).run(50 * MS)
    value, pid = dict(probe.seen)[28 * MS]
    in_main_thread = dict(probe_where.seen)[28 * MS]
    queue.put((value, pid == os.getpid(), in_main_thread))


def test_in_a_daemonic_process_a_process_worker_runs_inline():
    """A daemonic process may not have children (multiprocessing forbids it; Dask workers are daemonic):
    the work runs in that process, in the loop, with the same value."""
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    daemon = ctx.Process(target=_run_in_daemon, args=(queue,), daemon=True)
    daemon.start()
    value, same_process, in_main_thread = queue.get(timeout=60)
    daemon.join(60)
    assert daemon.exitcode == 0 and same_process and in_main_thread  # inline: in the loop's own thread
    assert value == seeded_search(8 * MS, {"contact": 8 * MS})["y"][0]


def sleepy_search(t_ns: int, inputs: dict) -> dict:
    time.sleep(0.04)
    return {"y": ("slept", inputs["contact"])}


def test_a_process_worker_in_time_is_no_overrun_and_gives_the_fast_values():
    """40 ms of work within its 100 ms latency, paced by the wall clock: no overrun of the offloaded
    component, and the probe sees exactly what it sees as fast as possible."""
    s, probe = offload_system(sleepy_search, "process", latency_ns=100 * MS)
    Scheduler(s).run(150 * MS)
    fast_seen = list(probe.seen)
    paced = Scheduler(s).run(150 * MS, pacer=RealTime())
    assert probe.seen == fast_seen and dict(probe.seen)[108 * MS] == ("slept", 8 * MS)
    assert paced.overruns["opt"] == 0 and paced.offload_wait_s["opt"] == 0.0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; the worker forks on Linux")
def test_a_process_worker_exits_when_its_loop_is_sigkilled():
    """The loop's process killed with SIGKILL cannot close its worker: the forked worker notices that its
    parent is gone (its pipe need not close: forked processes hold copies of its ends) and exits within
    hil.engine.worker.ORPHAN_POLL_S instead of waiting for ever."""
    script = (
        "import time\n"
        "from hil.engine.worker import ProcessWorker\n"
        "w = ProcessWorker('orphan-test')\n"
        "w.start()\n"
        "print(w._process.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    child = sigkill_after_first_line(script)
    assert process_exited(child, within_s=5.0), "the worker outlived the SIGKILLed loop"


CALLS: list[int] = []


def counted_search(t_ns: int, inputs: dict) -> dict:
    """seeded_search that notes each call (in this process: inline and thread workers only)."""
    CALLS.append(t_ns)
    return seeded_search(t_ns, inputs)


@pytest.mark.parametrize("kind", ["inline", "thread"])
def test_work_delivered_after_the_end_is_not_started(kind):
    """Triggered at 8 ms with 20 ms latency: in a 28 ms run ([0, 28 ms)) the delivery at 28 ms is never
    reached, so the work is not run (the step is still counted); in a 29 ms run it is run and delivered at
    28 ms. The probe sees nothing in the short run either way."""
    CALLS.clear()
    s, probe = offload_system(counted_search, kind)
    result = scheduler(s, kind).run(28 * MS)
    assert CALLS == [] and result.steps["opt"] == 1
    assert all(u is None for _, u in probe.seen) and probe.seen[-1][0] == 27 * MS
    s, probe = offload_system(counted_search, kind)
    scheduler(s, kind).run(29 * MS)
    assert CALLS == [8 * MS] and dict(probe.seen)[28 * MS] is not None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the worker forks on Linux")
def test_a_process_worker_exits_on_a_message_cut_by_its_loop_s_death():
    """A work's header and part of its body, then the loop's end closed (a SIGKILL while sending): the child
    must see the pipe's end and exit, the loop's process alive. It could not while it held its own inherited
    copy of the loop's end of the duplex pipe: its read of the rest waited for ever."""
    from hil.engine.worker import ProcessWorker

    worker = ProcessWorker("cut", start_method="fork")
    worker.start()
    conn, process = worker._conn, worker._process
    os.write(conn.fileno(), (1000).to_bytes(4, "big") + b"\x80" * 10)  # 10 of the 1000 bytes announced
    conn.close()
    process.join(10.0)
    assert process.exitcode is not None, "the worker waits on a pipe it holds open itself"
