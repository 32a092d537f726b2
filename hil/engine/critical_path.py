"""How fast could a run go on more cores? The critical path of its steps, and two-core schedules.

The scheduler steps one component at a time. Whether a parallel engine could run a given system faster,
and by how much, is a property of the run's dependency graph: every step (a node, with the duration it
took in the run) waits for

- the previous step of the same component (its state), and
- for each of its input connections, the source's step whose sample it reads: the latest one that updated
  that output port and is visible at the step's (first) tick under the connection's rules (zero delay:
  at the same instant, the source ordered first; zero-delay feedback: strictly before; a delay d: emitted
  at or before t - d). A component reading another's state in process (the sensors' ``sync`` on the
  world's joints) is such a connection too.

The longest path through that graph, each node weighted by its measured duration, is a lower bound on
the wall time of any schedule of the same steps on any number of cores with free communication; with
``P`` cores the bound is also at least the total work over ``P``. A greedy list schedule on two cores,
each cross-core edge costing a given communication latency, gives a schedule that is achievable in that
model. This is how Graham's bound and list scheduling are used to judge a parallel discrete-event
simulation before writing one (and why conservative PDES needs lookahead: here the delays of the
connections are the only lookahead a step has).

Not modelled (so the figures are optimistic): the engine's own work per step (reported apart by
:func:`analyse`), the writes a parallel engine would have to snapshot (a reader of the world's state
needs it as of its tick while the world moves on), and a pipeline's start-up.
"""

from __future__ import annotations

import bisect
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from hil.engine.system import System


@dataclass(frozen=True, slots=True)
class StepRecord:
    """One step of a run as the scheduler made it.

    ``t_ns``: the tick it read its inputs at (a batched span's first tick; an offloaded step's start);
    ``emitted_ns``: the sim time its outputs became samples (a span's last tick; an offloaded step's
    delivery); ``ports``: the output ports it updated; ``duration_ns``: its wall time."""

    name: str
    t_ns: int
    emitted_ns: int
    ports: frozenset[str]
    duration_ns: int


@contextmanager
def recording(system: System) -> Iterator[list[StepRecord]]:
    """Record every step of the components of ``system`` while the block runs (make the Scheduler inside
    it: it binds the components' ``step`` when it is made). Each component's ``step``, ``advance`` and, for
    an offloaded one, ``work`` are wrapped by instance attributes, removed at the end. Run the scheduler
    with ``workers=False`` for an offloaded component's work to be timed (inline, the same outputs)."""
    records: list[StepRecord] = []
    wrapped: list[tuple[Any, str]] = []
    active = [False]  # a step called inside an advance is part of that advance's record
    clock = time.perf_counter_ns

    def timed(name: str, call: Callable[..., Any], emitted: Callable[[int, tuple[Any, ...]], int]) -> Any:
        def wrapper(t_ns: int, *args: Any) -> Any:
            if active[0]:
                return call(t_ns, *args)
            active[0] = True
            start = clock()
            try:
                out = call(t_ns, *args)
                end = clock()
            finally:
                active[0] = False
            records.append(StepRecord(name, t_ns, emitted(t_ns, args), frozenset(out or ()), end - start))
            return out

        return wrapper

    for comp in system.components.values():
        name = comp.name
        if comp.latency_ns is None:
            comp.step = timed(name, comp.step, lambda t, args: t)
            wrapped.append((comp, "step"))
            if comp.batchable:
                comp.advance = timed(name, comp.advance, lambda t, args: args[0])  # (t_to, ticks, inputs)
                wrapped.append((comp, "advance"))
        else:
            comp.work = _timed_work(
                name, comp.work, comp.latency_ns, frozenset(comp.output_defaults), records
            )
            wrapped.append((comp, "work"))
    try:
        yield records
    finally:
        for comp, attribute in wrapped:
            delattr(comp, attribute)


def _timed_work(
    name: str,
    work: Callable[[int, dict[str, Any]], Callable[[], Any]],
    latency_ns: int,
    ports: frozenset[str],
    out: list[StepRecord],
) -> Callable[[int, dict[str, Any]], Callable[[], Any]]:
    """An offloaded component's ``work`` whose callable records itself when it runs, with all the
    component's output ``ports`` (what ``finish`` emits is known only at delivery)."""

    def make(t_ns: int, inputs: dict[str, Any]) -> Callable[[], Any]:
        job = work(t_ns, inputs)

        def run() -> Any:
            start = time.perf_counter_ns()
            value = job()
            end = time.perf_counter_ns()
            out.append(StepRecord(name, t_ns, t_ns + latency_ns, ports, end - start))
            return value

        return run

    return make


def predecessors(system: System, records: Sequence[StepRecord]) -> list[tuple[int, ...]]:
    """For each record (in the run's order, which is a topological order of the graph), the indices of the
    records it waits for: its component's previous step and, per input connection, the step of the source
    whose sample it reads (module doc)."""
    incoming: dict[str, list[Any]] = {name: [] for name in system.components}
    for conn in system.connections:
        incoming[conn.dest].append(conn)
    # per (source, port): its emissions so far, as sorted (emitted time, record index)
    emitted: dict[tuple[str, str], list[tuple[int, int]]] = {}
    last: dict[str, int] = {}
    preds: list[tuple[int, ...]] = []
    for n, rec in enumerate(records):
        found: set[int] = set()
        if (prev := last.get(rec.name)) is not None:
            found.add(prev)
        for conn in incoming[rec.name]:
            samples = emitted.get((conn.source, conn.output), ())
            if not samples:
                continue
            strict = conn.feedback and conn.delay_ns == 0
            horizon = rec.t_ns - conn.delay_ns
            # the latest emission at or before the horizon (strictly before it for zero-delay feedback)
            j = (
                bisect.bisect_left(samples, (horizon, -1))
                if strict
                else bisect.bisect_right(samples, (horizon, n))
            )
            if j:
                found.add(samples[j - 1][1])
        preds.append(tuple(sorted(found)))
        last[rec.name] = n
        for port in rec.ports:
            bisect.insort(emitted.setdefault((rec.name, port), []), (rec.emitted_ns, n))
    return preds


def critical_path(durations: Sequence[int], preds: Sequence[Sequence[int]]) -> tuple[int, list[int]]:
    """The longest path through the graph (nodes in topological order): its length (the sum of its
    nodes' durations) and its nodes, first to last."""
    finish = [0] * len(durations)
    via = [-1] * len(durations)
    for n, (d, ps) in enumerate(zip(durations, preds, strict=True)):
        start = 0
        for p in ps:
            if finish[p] > start:
                start, via[n] = finish[p], p
        finish[n] = start + d
    if not finish:
        return 0, []
    end = max(range(len(finish)), key=finish.__getitem__)
    path = [end]
    while via[path[-1]] >= 0:
        path.append(via[path[-1]])
    return finish[end], path[::-1]


def list_schedule(
    durations: Sequence[int],
    preds: Sequence[Sequence[int]],
    processors: int = 2,
    comm_ns: int = 0,
    keep: Sequence[str] | None = None,
) -> tuple[int, list[int]]:
    """A greedy list schedule on ``processors`` cores, nodes taken in topological order, each on the core
    where it can start first (a predecessor on another core is waited for ``comm_ns`` longer; ties go to
    the core of the same component's last step when ``keep`` gives the nodes' components). Returns the
    makespan and each node's core."""
    if processors < 1:
        raise ValueError(f"processors must be >= 1, got {processors!r}")
    free = [0] * processors
    finish = [0] * len(durations)
    core = [0] * len(durations)
    home: dict[str, int] = {}
    for n, (d, ps) in enumerate(zip(durations, preds, strict=True)):
        best_start, best = None, 0
        preferred = home.get(keep[n]) if keep is not None else None
        order = (
            range(processors)
            if preferred is None
            else [preferred, *(c for c in range(processors) if c != preferred)]
        )
        for c in order:
            ready = free[c]
            for p in ps:
                t = finish[p] + (comm_ns if core[p] != c else 0)
                if t > ready:
                    ready = t
            if best_start is None or ready < best_start:
                best_start, best = ready, c
        assert best_start is not None
        core[n] = best
        finish[n] = best_start + d
        free[best] = finish[n]
        if keep is not None:
            home[keep[n]] = best
    return (max(finish) if finish else 0), core


@dataclass(frozen=True)
class ParallelBound:
    """What the dependency graph of one run allows (all in seconds of wall time)."""

    steps: int
    work_s: float  # the sum of the steps' durations: one core's time without the engine
    critical_path_s: float  # any number of cores, free communication
    two_core_bound_s: float  # max(critical path, work / 2)
    two_core_greedy_s: dict[float, float]  # communication latency (us) -> a greedy schedule's makespan
    path_share: dict[str, float]  # component -> seconds of the critical path spent in its steps

    def to_dict(self) -> dict[str, Any]:
        return {
            "steps": self.steps,
            "work_s": round(self.work_s, 4),
            "critical_path_s": round(self.critical_path_s, 4),
            "two_core_bound_s": round(self.two_core_bound_s, 4),
            "two_core_greedy_s": {f"{k:g}us": round(v, 4) for k, v in self.two_core_greedy_s.items()},
            "critical_path_by_component_s": {k: round(v, 4) for k, v in self.path_share.items()},
        }


def analyse(
    system: System,
    records: Sequence[StepRecord],
    comm_us: Sequence[float] = (0.0, 10.0, 30.0),
    overhead_ns: int = 0,
) -> ParallelBound:
    """The bounds of the run ``records`` of ``system`` (module doc). ``overhead_ns`` is added to every
    step (the engine's dispatch a parallel engine would still pay per step; 0: none, the optimistic
    figure)."""
    preds = predecessors(system, records)
    durations = [r.duration_ns + overhead_ns for r in records]
    length, path = critical_path(durations, preds)
    share: dict[str, float] = {}
    for n in path:
        share[records[n].name] = share.get(records[n].name, 0.0) + durations[n] / 1e9
    names = [r.name for r in records]
    work = sum(durations) / 1e9
    greedy = {float(c): list_schedule(durations, preds, 2, round(c * 1e3), names)[0] / 1e9 for c in comm_us}
    return ParallelBound(
        steps=len(records),
        work_s=work,
        critical_path_s=length / 1e9,
        two_core_bound_s=max(length / 1e9, work / 2),
        two_core_greedy_s=greedy,
        path_share=dict(sorted(share.items(), key=lambda kv: -kv[1])),
    )
