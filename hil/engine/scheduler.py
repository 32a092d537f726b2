"""The scheduler: steps a System on integer-ns time, as fast as possible or paced by the wall clock.

One code path for both modes; the pacer is the only difference (hil.engine.pacing).

At each instant t (the earliest pending periodic tick or delayed event arrival), every component that is
due — a periodic component whose next tick is at t, or an event-triggered component with a new sample on
its trigger port visible at t — is stepped once, in ``System.order()``. Each input holds the latest sample
visible at t (zero-order hold): a sample produced at t' on a connection with delay d is visible from
t' + d on (strictly after t' for a zero-delay feedback connection). Before any sample, an input holds its
declared initial value, or the source output's initial value when the input's is None.

Batched advance (in both modes): a component declared ``batchable`` whose outputs feed only
zero-delay connections into ports that are not triggers of event components and not inputs of other
batchable components is advanced, between two instants where anything else happens, over all its ticks
before the next one in one ``advance`` call, as long as no new sample becomes visible on its inputs there.
One ordered before every other component (stepped first at any instant) runs through its tick at that
next instant too, unless an offloaded delivery falls there: nothing stepped at the instant can change what
that tick sees or see it earlier. Its outputs are emitted (and observed) at the last tick of each such
span; its ticks are counted one by one.

Offloaded components (``latency_ns``): the work of a step at t is handed to the component's worker
(hil.engine.worker: a thread or a child process, started with the run) at t, and its outputs are emitted at
t + latency_ns, first thing at that instant (waiting for the worker if it is not done), so what every
component sees and when does not depend on where or how fast the work ran.
"""

from __future__ import annotations

import heapq
import time
from array import array
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from hil.engine.clock import NS_PER_S, Rate
from hil.engine.component import Component
from hil.engine.pacing import AsFastAsPossible, RealTime
from hil.engine.system import Connection, System
from hil.engine.timing import ComponentTiming, TimingObserver, TimingRecorder
from hil.engine.worker import Worker, make_worker

Observer = Callable[[int, str, Mapping[str, Any]], None]
Progress = Callable[[int, int], None]
Pacer = AsFastAsPossible | RealTime
_NEVER = 2**62  # "no pending event": the loop then ends at the run's duration
_now_ns = time.perf_counter_ns


class _Link:
    """The state of one queued connection: its samples in flight (visible time, value).

    A connection is queued when its samples are not visible at once to every later read: a transport
    delay, a zero-delay feedback connection (visible strictly after its time), or a trigger port (a
    sample is an event). Every other connection is immediate: a zero-delay ordering connection, whose
    destination is stepped after its source at an instant and never reads it earlier, so its sample is
    written straight into the destination's held inputs when it is emitted.
    """

    __slots__ = ("delay_ns", "input", "queue", "strict")

    def __init__(self, conn: Connection) -> None:
        self.delay_ns = conn.delay_ns
        self.input = conn.input
        self.strict = conn.feedback and conn.delay_ns == 0
        self.queue: deque[tuple[int, Any]] = deque()


def _take_visible(link: _Link, held: dict[str, Any], t_ns: int) -> int:
    """Hold the newest of ``link``'s samples visible at t_ns in ``held`` (zero-order hold), consuming
    every sample visible by then; return the time from which its next sample in flight is visible
    (_NEVER for none)."""
    queue = link.queue
    if link.strict:
        while queue and queue[0][0] < t_ns:
            held[link.input] = queue.popleft()[1]
        return queue[0][0] + 1 if queue else _NEVER
    while queue and queue[0][0] <= t_ns:
        held[link.input] = queue.popleft()[1]
    return queue[0][0] if queue else _NEVER


def _observed(observer: Observer) -> frozenset[str] | None:
    """The components an observer asks for (its ``components`` attribute), None for every component."""
    names = getattr(observer, "components", None)
    if names is None:
        return None
    return frozenset((names,)) if isinstance(names, str) else frozenset(names)


@dataclass
class RunResult:
    """What a run did: times, step counts, real-time statistics, and whether it was interrupted."""

    sim_time_ns: int
    wall_time_s: float
    realtime: bool
    interrupted: bool
    steps: dict[str, int]
    overruns: dict[str, int]
    lateness_us: dict[str, float] | None = None
    instants: int = 0
    policy: str = "none"
    skipped: dict[str, int] = field(default_factory=dict)
    offload_wait_s: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    timing: list[ComponentTiming] = field(default_factory=list)

    @property
    def sim_time_s(self) -> float:
        """The simulated time reached, s."""
        return self.sim_time_ns / NS_PER_S

    @property
    def rtf(self) -> float:
        """Real-time factor achieved: simulated seconds per wall-clock second."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    @property
    def deadline_misses(self) -> int:
        """Steps of periodic components that ended after the wall-clock deadline of their next tick, and
        offloaded steps whose worker had not finished at their delivery time."""
        return sum(self.overruns.values())

    def to_dict(self) -> dict[str, Any]:
        """The result as a JSON-serialisable dict (what ``hil run --json`` reports of the engine)."""
        return {
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "rtf": self.rtf,
            "realtime": self.realtime,
            "interrupted": self.interrupted,
            "instants": self.instants,
            "steps": dict(self.steps),
            "overruns": dict(self.overruns),
            "deadline_misses": self.deadline_misses,
            "lateness_us": self.lateness_us,
            "policy": self.policy,
            "skipped": dict(self.skipped),
            "offload_wait_s": dict(self.offload_wait_s),
            "timing": {
                t.component: {k: v for k, v in t.to_dict().items() if k != "component"} for t in self.timing
            },
        }


class _Run:
    """The state of one run: the held inputs, the queued links, each component's next tick, offloaded
    steps in flight, counters.

    Per-component state lives in lists indexed by the position in ``System.order()``. Each component
    holds its inputs in one dict (``held``): the input defaults, then each connection's initial value,
    then every sample it has seen (an immediate connection's written into it when emitted, a queued
    one's taken from its link when visible); a step gets a copy of it (a component may keep its inputs:
    an offloaded one's work holds them until it runs). The ticks are kept per *group*: the unbatched
    periodic components of one rate (their ticks coincide for ever), or one batched component; an instant
    steps the plan of the groups due there (``plan``).
    """

    def __init__(
        self,
        system: System,
        order: list[Component],
        observers: list[Observer],
        pacer: Pacer,
        timing_period_ns: int = NS_PER_S,
        batched: frozenset[str] = frozenset(),
        end_ns: int = _NEVER,
        inline: bool = False,
        start_method: str | None = None,
    ) -> None:
        comps = system.components
        index = {c.name: i for i, c in enumerate(order)}
        n = len(order)
        self.held: list[dict[str, Any]] = [dict(c.input_defaults) for c in order]
        self.queued: list[list[_Link]] = [[] for _ in order]  # the queued links into each component
        # each output port's route: its immediate destinations (held inputs, input port) and its queued links
        # (both empty for an unconnected port)
        immediate: list[dict[str, list[tuple[dict[str, Any], str]]]] = [
            {p: [] for p in c.output_defaults} for c in order
        ]
        queued_out: list[dict[str, list[_Link]]] = [{p: [] for p in c.output_defaults} for c in order]
        self.trigger: list[_Link | None] = [None] * n
        for conn in system.connections:
            src, dst = index[conn.source], index[conn.dest]
            initial = comps[conn.dest].input_defaults[conn.input]
            if initial is None:
                initial = comps[conn.source].output_defaults[conn.output]
            self.held[dst][conn.input] = initial
            is_trigger = order[dst].trigger == conn.input
            if conn.orders and not is_trigger:
                immediate[src][conn.output].append((self.held[dst], conn.input))
            else:
                link = _Link(conn)
                self.queued[dst].append(link)
                queued_out[src][conn.output].append(link)
                if is_trigger:
                    self.trigger[dst] = link
        self.routes = [
            {p: (tuple(immediate[i][p]), tuple(queued_out[i][p])) for p in c.output_defaults}
            for i, c in enumerate(order)
        ]
        self.order = order
        self.observers = observers
        # who observes which component: an observer with a ``components`` attribute is called for those
        wanted = [_observed(obs) for obs in observers]
        self.observed_by: list[tuple[Observer, ...]] = [
            tuple(
                obs for obs, names in zip(observers, wanted, strict=True) if names is None or c.name in names
            )
            for c in order
        ]
        self.pacer = pacer
        self.realtime = pacer.realtime
        self.latency = [c.latency_ns for c in order]
        self.busy = [False] * n
        self.steps = [0] * n
        self.overruns = [0] * n
        self.skipped = [0] * n
        self.instants = 0
        self.in_flight: list[tuple[int, int, int]] = []  # heap of (delivery time, index, step time)
        self.workers: list[Worker | None] = [
            None if c.offload is None else make_worker(c.name, c.offload, inline, start_method) for c in order
        ]
        self.wait_ns = [0] * n  # wall time the loop waited for each worker at delivery
        self.timing = TimingRecorder([c.name for c in order], self.realtime, timing_period_ns)
        # batched advance in both modes: a batched component's ticks between its readers' instants are read
        # by nobody, so they have no wall-clock deadline of their own; paced, a span is computed right
        # after the instant before it (the time the loop would otherwise sleep), its readers' instants keep
        # their deadlines
        self.batched = [i for i, c in enumerate(order) if c.name in batched]
        # the tick calendar: periodic components of the same rate tick together for ever (tick k at
        # rate.time_ns(k), whatever happens), so the unbatched ones are grouped by rate and each group's
        # next tick is kept once; a batched component is a group of its own (its spans move its tick)
        by_rate: dict[object, tuple[Rate, list[int]]] = {}
        for i, c in enumerate(order):
            if c.rate is not None:
                key = ("batched", i) if i in self.batched else c.rate
                by_rate.setdefault(key, (c.rate, []))[1].append(i)
        self.group_rate = [rate for rate, _ in by_rate.values()]
        self.group_members = [tuple(members) for _, members in by_rate.values()]
        self.group_of: list[int | None] = [None] * n
        for g, members in enumerate(self.group_members):
            for i in members:
                self.group_of[i] = g
        self.group_tick = [0] * len(self.group_rate)  # each group's next tick (ns) and its index
        self.group_k = [0] * len(self.group_rate)
        self.unbatched_groups = [g for g, m in enumerate(self.group_members) if m[0] not in self.batched]
        # an instant's plan, by the set of groups due there (a bit each): the components to step in order,
        # each with its trigger link (None: a periodic one, due), every event-triggered one to be checked
        self.plans: dict[int, tuple[tuple[int, _Link | None], ...]] = {}
        # the batched components ordered before every other one: at an instant on their tick they are
        # stepped first, so nothing stepped there can change what their tick there sees (their inputs come
        # over queued links only, from samples emitted before the instant) or be seen by it
        unbatched = [i for i in range(n) if i not in self.batched]
        self.first = [all(i < j for j in unbatched) for i in self.batched]
        self.end_ns = end_ns
        # the hot path's lookups, once: names, rates, steps, the trigger links, the timing arrays' lists
        # (the recorder replaces the arrays in these lists at each window, never the lists)
        self.names = [c.name for c in order]
        self.rates = [c.rate for c in order]
        self.step_fns = [c.step for c in order]
        self.trigger_links = [lk for lk in self.trigger if lk is not None]
        self.step_ns = self.timing.step_ns
        self.lateness_ns = self.timing.lateness_ns
        self.groups = range(len(self.group_rate))
        self.group_bit = [1 << g for g in self.groups]
        self.group_time = [rate.time_ns for rate in self.group_rate]

    def plan(self, due: int) -> tuple[tuple[int, _Link | None], ...]:
        """The plan of an instant where the groups in the bit set ``due`` tick: their components and every
        event-triggered one, in order (made once per set, then kept)."""
        ticking = {i for g in self.groups if due & self.group_bit[g] for i in self.group_members[g]}
        trigger = self.trigger
        plan = tuple((i, trigger[i]) for i in range(len(trigger)) if i in ticking or trigger[i] is not None)
        self.plans[due] = plan
        return plan

    def step_due(self, t: int, late_ns: int | None) -> None:
        """Step every component due at t, in order: a periodic one whose next tick is t, an event-triggered
        one with a sample on its trigger port visible at t (seen after the steps before it at t).

        ``late_ns``: the wake-up lateness of instant t (real time), else None. A step gets its held inputs
        (the queued links' samples visible at t taken first), is timed, and its outputs are emitted."""
        ticks, indices, times, bits = self.group_tick, self.group_k, self.group_time, self.group_bit
        due = 0
        for g in self.groups:  # the groups ticking at t (a bit each), moved on to their next tick
            if ticks[g] == t:
                due |= bits[g]
                k = indices[g] + 1
                indices[g] = k
                ticks[g] = times[g](k)
        plan = self.plans.get(due)
        if plan is None:
            plan = self.plan(due)
        queued, held_inputs, latency, step_fns = self.queued, self.held, self.latency, self.step_fns
        step_ns, emit, steps, realtime = self.step_ns, self.emit, self.steps, self.realtime
        for i, trig in plan:
            if trig is not None:  # event-triggered: due if a sample on its trigger port is visible at t
                queue = trig.queue
                if not queue or queue[0][0] > t:
                    continue
            held = held_inputs[i]
            links = queued[i]
            if links:
                for link in links:
                    queue = link.queue
                    if queue:  # _take_visible, inlined (the hot path)
                        if link.strict:
                            while queue and queue[0][0] < t:
                                held[link.input] = queue.popleft()[1]
                        else:
                            while queue and queue[0][0] <= t:
                                held[link.input] = queue.popleft()[1]
            inputs = held.copy()
            if latency[i] is None:
                start = _now_ns()
                outputs = step_fns[i](t, inputs)
                step_ns[i].append(_now_ns() - start)
                if outputs:
                    emit(i, t, outputs)
                steps[i] += 1
            elif self.busy[i]:
                self.skipped[i] += 1  # still computing its previous step: this one is dropped
            else:
                self.offload(i, t, inputs)
            if late_ns is not None:
                self.lateness_ns[i].append(late_ns)
            if realtime and trig is None:  # a periodic step that ended after its next tick's deadline
                if _now_ns() > self.pacer.deadline_wall_ns(ticks[self.group_of[i]]):  # type: ignore[index]
                    self.overruns[i] += 1

    def start_workers(self) -> None:
        """Start the offloaded components' workers (a process worker forks here, before the first
        deadline, not in the middle of the loop)."""
        for worker in self.workers:
            if worker is not None:
                worker.start()

    def offload(self, i: int, t: int, inputs: dict[str, Any]) -> None:
        """Hand the work of the step at t of offloaded component i to its worker; its outputs are
        delivered at t + latency.

        A step whose delivery falls at or after the run's end (the run covers [0, end)) is counted, and
        keeps the component busy as it would, but its work is not started: nothing could ever see its
        outputs. (A campaign's 2 s runs of valve-uvms-disturbed trigger the planner's ~0.35 s search at
        first contact, delivered 2 s later, after their end; in a Dask worker that search ran inline.)"""
        worker = self.workers[i]
        assert worker is not None
        self.busy[i] = True
        self.steps[i] += 1
        delivery = t + self.latency[i]
        if delivery >= self.end_ns:
            return
        worker.submit(t, self.order[i].work(t, inputs))
        heapq.heappush(self.in_flight, (delivery, i, t))

    def deliver(self, t: int) -> None:
        """Emit the offloaded outputs due at t, in (time, order) order, before any step at t: wait for
        the worker if it is not done (an overrun in real time); its exception is raised here."""
        while self.in_flight and self.in_flight[0][0] == t:
            _, i, started = heapq.heappop(self.in_flight)
            worker = self.workers[i]
            assert worker is not None
            if not worker.done():
                if self.realtime:
                    self.overruns[i] += 1  # the worker did not finish within its declared latency
                wait_from = _now_ns()
                value, duration_ns = worker.result()
                self.wait_ns[i] += _now_ns() - wait_from
            else:
                value, duration_ns = worker.result()
            self.timing.step_ns[i].append(duration_ns)  # measured in the worker, counted at delivery
            self.busy[i] = False
            outputs = self.order[i].finish(started, value)
            if outputs:
                self.emit(i, t, outputs)

    def emit(self, i: int, t: int, outputs: Mapping[str, Any]) -> None:
        """Hand each output's sample to its destinations - written into the held inputs of the immediate
        ones, queued on the others' links - and tell the observers of component i."""
        routes = self.routes[i]
        try:
            for port, value in outputs.items():
                immediate, queued = routes[port]
                for held, name in immediate:
                    held[name] = value
                if queued:
                    for link in queued:
                        link.queue.append((t + link.delay_ns, value))
        except KeyError:
            unknown = [p for p in outputs if p not in routes]
            if not unknown:  # a KeyError of the outputs mapping itself
                raise
            raise ValueError(f"{self.names[i]!r} returned unknown output port {unknown[0]!r}") from None
        observers = self.observed_by[i]
        if observers:
            name = self.names[i]
            for obs in observers:
                obs(t, name, outputs)

    def next_instant(self, t: int) -> int:
        """The earliest pending periodic tick, trigger-port arrival or offloaded delivery after t.

        First the batched components are advanced over their ticks before the earliest of everything
        else (the other components' ticks, arrivals and deliveries, the end of the timing window and of
        the run), one ordered before all others through its tick at that instant too (unless a delivery
        falls there or a sample becomes visible to it there), so only the ticks where they cannot be
        batched remain instants of their own."""
        group_tick = self.group_tick
        earliest = _NEVER
        for g in self.unbatched_groups:
            tick = group_tick[g]
            if tick < earliest:
                earliest = tick
        in_flight = self.in_flight
        if in_flight and in_flight[0][0] < earliest:
            earliest = in_flight[0][0]
        for link in self.trigger_links:
            queue = link.queue
            if queue:
                arrival = queue[0][0]
                if t < arrival < earliest:
                    earliest = arrival
        if self.batched:
            bound = min(self.end_ns, self.timing.next_window_ns)  # no span holds either
            limit = min(earliest, bound)
            # a batched component stepped first at an instant whose tick there nothing can have changed:
            # advanced through that tick too, unless a delivery (a finish() in the loop) comes first
            delivery = bool(in_flight) and in_flight[0][0] == earliest
            through = limit + 1 if earliest < bound and not delivery else limit
            group_of = self.group_of
            for i, first in zip(self.batched, self.first, strict=True):
                stop = through if first else limit
                g = group_of[i]
                while group_tick[g] < stop:  # a span ended by an arrival: the next one starts there
                    self.advance(i, stop)
                if group_tick[g] < earliest:
                    earliest = group_tick[g]
        return earliest

    def advance(self, i: int, limit: int) -> None:
        """Advance batched component i over its ticks in [next tick, horizon) in one call, the horizon
        being ``limit`` or the first time a new sample becomes visible on one of its inputs, whichever
        is earlier (only a queued link's sample can: an immediate one is visible when it is emitted, which
        is at an instant before the span). The inputs are read at the first tick (they hold over the span) and
        the outputs are emitted at the last; steps and timing count every tick."""
        g = self.group_of[i]
        assert g is not None
        tick = self.group_tick[g]
        horizon = limit
        held = self.held[i]
        for link in self.queued[i]:
            if link.queue:  # the samples the first tick sees taken; the next one ends the span before it
                seen_from = _take_visible(link, held, tick)
                if seen_from < horizon:
                    horizon = seen_from
        rate = self.group_rate[g]
        k = self.group_k[g]
        ticks = rate.ticks_before(horizon) - k  # ticks k, k+1, ... before the horizon (tick k is: >= 1)
        last, after = rate.time_ns(k + ticks - 1), rate.time_ns(k + ticks)
        inputs = held.copy()
        start = _now_ns()
        if ticks == 1:
            outputs = self.step_fns[i](tick, inputs)
        else:
            outputs = self.order[i].advance(tick, last, ticks, inputs)
        duration_ns = _now_ns() - start
        # one duration per tick (the span's mean): the window's durations and counts stay one per step
        self.step_ns[i].extend(array("q", [duration_ns // ticks]) * ticks)
        if outputs:
            self.emit(i, last, outputs)
        self.steps[i] += ticks
        self.group_k[g] = k + ticks
        self.group_tick[g] = after

    def close_windows(self, t: int, observers: list[TimingObserver]) -> None:
        """Close every timing window that ends by t (windows end on multiples of the period), and hand
        the summaries to ``observers``."""
        timing = self.timing
        while timing.next_window_ns <= t:
            end = timing.next_window_ns
            summaries = timing.window(end, self.steps, self.overruns, self.skipped, bool(observers))
            for obs in observers:
                obs(end, summaries)

    def close_last_window(self, t: int, observers: list[TimingObserver]) -> None:
        """Close the partial window [start, t) at the end of the run, if it holds anything."""
        timing = self.timing
        if t > timing.start_ns:
            summaries = timing.window(t, self.steps, self.overruns, self.skipped, bool(observers))
            for obs in observers:
                obs(t, summaries)

    def close(self) -> None:
        """Cancel and join the workers (a step still in flight is dropped), then close the components."""
        try:
            for worker in self.workers:
                if worker is not None:
                    worker.close()
        finally:
            for c in self.order:
                c.close()

    def result(self, t: int, wall_s: float, interrupted: bool) -> RunResult:
        names = [c.name for c in self.order]
        offloaded = [i for i in range(len(names)) if self.latency[i] is not None]
        return RunResult(
            sim_time_ns=t,
            wall_time_s=wall_s,
            realtime=self.realtime,
            interrupted=interrupted,
            steps=dict(zip(names, self.steps, strict=True)),
            overruns={
                name: self.overruns[i]
                for i, name in enumerate(names)
                if self.rates[i] is not None or self.latency[i] is not None
            },
            lateness_us=self.pacer.lateness_us(),
            instants=self.instants,
            policy=self.pacer.policy,
            skipped={names[i]: self.skipped[i] for i in offloaded},
            offload_wait_s={names[i]: self.wait_ns[i] / NS_PER_S for i in offloaded},
            timing=self.timing.totals(t, self.steps, self.overruns, self.skipped),
        )


def _batchable(system: System) -> frozenset[str]:
    """The batchable components that can be batched in this system: each of their outputs feeds only
    zero-delay connections (a delayed sample of an intermediate tick would become visible inside a later
    span), none into a trigger port (every sample would be an event) or another batchable component
    (whose inputs would change within its span)."""
    comps = system.components
    candidates = {name for name, c in comps.items() if c.batchable}
    for conn in system.connections:
        if conn.source in candidates:
            dest = comps[conn.dest]
            if conn.delay_ns != 0 or dest.batchable or dest.trigger == conn.input:
                candidates.discard(conn.source)
    return frozenset(candidates)


class Scheduler:
    """Steps the components of a System over [0, duration) in the documented deterministic order.

    The system is read when the scheduler is made: add components and connections first.
    ``batch=False`` steps batchable components at every tick too (``batched``: the ones that are batched).
    ``workers=False`` runs the work of offloaded components inline, in the loop (held back to its delivery:
    the same outputs at the same sim times; for a debugger, a profiler, or as the synchronous reference);
    ``start_method``: how process workers start (multiprocessing; default ``fork`` on Linux, else ``spawn``).
    """

    def __init__(
        self,
        system: System,
        *,
        observers: Iterable[Observer] = (),
        timing_observers: Iterable[TimingObserver] = (),
        timing_period_ns: int = NS_PER_S,
        batch: bool = True,
        workers: bool = True,
        start_method: str | None = None,
    ) -> None:
        self.system = system
        self.workers = bool(workers)
        self.start_method = start_method
        self.order = system.order()
        self.observers = list(observers)
        self.timing_observers = list(timing_observers)
        period = timing_period_ns
        if isinstance(period, bool) or not isinstance(period, int) or period <= 0:
            raise ValueError(f"timing_period_ns must be an integer > 0, got {timing_period_ns!r}")
        self.timing_period_ns = timing_period_ns
        fed = {(c.dest, c.input) for c in system.connections}
        for comp in self.order:
            if comp.trigger is not None and (comp.name, comp.trigger) not in fed:
                raise ValueError(
                    f"{comp.name!r} is triggered by input {comp.trigger!r}, which is not connected"
                )
        self.batched = _batchable(system) if batch else frozenset()

    def run(
        self,
        duration_ns: int,
        *,
        pacer: Pacer | None = None,
        progress: Progress | None = None,
        progress_every_ns: int | None = None,
        reset: bool = True,
    ) -> RunResult:
        """Run over sim time [0, duration_ns). Ctrl-C ends the run cleanly (result.interrupted).

        Components are reset first (unless ``reset=False``) and closed at the end, also on Ctrl-C and
        on exceptions (which propagate). ``progress(t_ns, duration_ns)`` is called about every
        ``progress_every_ns`` of sim time (default: 1 % of the run) and once at the end.
        """
        if isinstance(duration_ns, bool) or not isinstance(duration_ns, int) or duration_ns <= 0:
            raise ValueError(f"duration_ns must be an integer > 0, got {duration_ns!r}")
        pacer = pacer if pacer is not None else AsFastAsPossible()
        every = progress_every_ns if progress_every_ns is not None else max(duration_ns // 100, 1)
        run = _Run(
            self.system,
            self.order,
            self.observers,
            pacer,
            self.timing_period_ns,
            self.batched,
            duration_ns,
            inline=not self.workers,
            start_method=self.start_method,
        )
        timing_observers = self.timing_observers
        if reset:
            for c in self.order:
                c.reset()
        t = 0
        interrupted = False
        next_progress = 0
        wall0 = time.perf_counter_ns()
        try:
            run.start_workers()  # before the pacer starts: their start-up is no lateness of the loop
            pacer.start()  # after wall0: every deadline, hence the end, is at least its sim time after wall0
            while t < duration_ns:
                late = pacer.wait_until(t)
                run.instants += 1
                if run.in_flight:
                    run.deliver(t)
                run.step_due(t, late)
                if progress is not None and t >= next_progress:
                    progress(t, duration_ns)
                    next_progress = t + every
                t = run.next_instant(t)
                if t >= run.timing.next_window_ns:  # in the slack before the next deadline
                    run.close_windows(min(t, duration_ns), timing_observers)
            t = duration_ns
            pacer.wait_until(t, record=False)  # a paced run of duration T takes T / rtf of wall time
        except KeyboardInterrupt:
            interrupted = True
        finally:
            wall_s = (time.perf_counter_ns() - wall0) / NS_PER_S
            pacer.stop()
            run.close()
        run.close_last_window(t, timing_observers)
        if progress is not None:
            progress(t, duration_ns)
        return run.result(t, wall_s, interrupted)
