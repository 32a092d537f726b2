"""The critical path and list schedules of a run's dependency graph (hil.engine.critical_path).

Expected values are worked out by hand on small graphs and systems (each test says how)."""

from __future__ import annotations

from typing import Any

import pytest

from hil.engine import NS_PER_S, Component, FunctionComponent, Scheduler, System
from hil.engine.critical_path import analyse, critical_path, list_schedule, predecessors, recording


def test_critical_path_is_the_longest_chain() -> None:
    # 0 -> 1 -> 3 and 0 -> 2 -> 3: 3 + 2 + 1 = 6 or 3 + 4 + 1 = 8
    length, path = critical_path([3, 2, 4, 1], [(), (0,), (0,), (1, 2)])
    assert length == 8
    assert path == [0, 2, 3]


def test_critical_path_of_independent_nodes_is_the_longest_one() -> None:
    assert critical_path([3, 7, 5], [(), (), ()]) == (7, [1])
    assert critical_path([], []) == (0, [])


def test_list_schedule_spreads_independent_work_and_pays_for_crossing() -> None:
    # two independent 5-unit nodes: 10 on one core, 5 on two
    assert list_schedule([5, 5], [(), ()], processors=1)[0] == 10
    assert list_schedule([5, 5], [(), ()], processors=2) == (5, [0, 1])
    # a -> b, c independent: a [0, 5] on core 0, b after it on core 0 [5, 10] (on core 1 it would wait
    # for the 3-unit crossing: 8), c on core 1 [0, 5]: makespan 10
    assert list_schedule([5, 5, 5], [(), (0,), ()], processors=2, comm_ns=3) == (10, [0, 0, 1])
    # a, b independent, then c needs both: c starts on either core after the other's crossing, 5 + 3
    assert list_schedule([5, 5, 2], [(), (), (0, 1)], processors=2, comm_ns=3)[0] == 10
    with pytest.raises(ValueError, match="processors"):
        list_schedule([1], [()], processors=0)


def test_list_schedule_keeps_a_component_on_its_core_on_ties() -> None:
    # nodes of "x" and "y" alternating, independent: each component stays where it started
    names = ["x", "y", "x", "y"]
    _, cores = list_schedule([1, 1, 1, 1], [(), (), (0,), (1,)], 2, 0, names)
    assert cores == [0, 1, 0, 1]


def _chain_system() -> System:
    """src (10 Hz) feeds four readers at 10 Hz: at once, as feedback, with a 100 ms delay, and a 20 Hz one."""
    s = System()
    s.add(FunctionComponent("src", lambda t, i: {"y": t}, rate_hz=10, outputs=("y",)))
    for name, rate in (("now", 10), ("fb", 10), ("late", 10), ("fast", 20)):
        s.add(
            FunctionComponent(
                name, lambda t, i: {"z": i["u"]}, rate_hz=rate, inputs={"u": None}, outputs=("z",)
            )
        )
    s.connect("src.y", "now.u")
    s.connect("src.y", "fb.u", feedback=True)
    s.connect("src.y", "late.u", delay_ns=100_000_000)
    s.connect("src.y", "fast.u")
    return s


def test_recording_and_predecessors_follow_the_connection_rules() -> None:
    system = _chain_system()
    with recording(system) as records:
        result = Scheduler(system).run(NS_PER_S // 2)  # ticks at 0, 100, ..., 400 ms (fast: every 50)
    assert len(records) == sum(result.steps.values()) == 5 * 4 + 10
    assert all("step" not in vars(c) for c in system.components.values())  # the wrappers are removed
    preds = predecessors(system, records)
    where = {(r.name, r.t_ns): n for n, r in enumerate(records)}
    ms = 1_000_000

    def of(name: str, t_ms: int) -> int:
        return where[(name, t_ms * ms)]

    # at 200 ms: "now" reads src's step at 200 ms; "fb" the one at 100 ms (strictly before);
    # "late" the one at 100 ms (200 - 100 delay); "fast" at 250 ms the one at 200 ms (zero-order hold);
    # each also waits for its own previous step
    assert set(preds[of("now", 200)]) == {of("src", 200), of("now", 100)}
    assert set(preds[of("fb", 200)]) == {of("src", 100), of("fb", 100)}
    assert set(preds[of("late", 200)]) == {of("src", 100), of("late", 100)}
    assert set(preds[of("fast", 250)]) == {of("src", 200), of("fast", 200)}
    # the first steps: fb at 0 sees nothing of src yet, late at 0 neither (its first sample at 100 ms)
    assert preds[of("fb", 0)] == ()
    assert preds[of("late", 0)] == ()
    assert preds[of("now", 0)] == (of("src", 0),)


class _Span(Component):
    """A batchable integrator (1 kHz) read by a 100 Hz component: advanced in spans between the reads."""

    def __init__(self) -> None:
        super().__init__("span", rate_hz=1000, outputs={"x": 0}, batchable=True)
        self.calls: list[tuple[int, int]] = []

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        return {"x": t_ns}

    def advance(self, t_from_ns: int, t_to_ns: int, ticks: int, inputs: dict[str, Any]) -> dict[str, Any]:
        self.calls.append((t_from_ns, t_to_ns))
        return self.step(t_to_ns, inputs)


def test_a_span_is_one_record_read_from_its_last_tick() -> None:
    system = System()
    span = system.add(_Span())
    system.add(FunctionComponent("reader", lambda t, i: {}, rate_hz=100, inputs={"x": 0}))
    system.connect("span.x", "reader.x")
    with recording(system) as records:
        Scheduler(system).run(NS_PER_S // 10)
    spans = [r for r in records if r.name == "span" and r.emitted_ns != r.t_ns]
    assert [(r.t_ns, r.emitted_ns) for r in spans] == span.calls  # one record per advance() call
    assert spans, "the world-like component was batched"
    preds = predecessors(system, records)
    for n, r in enumerate(records):
        if r.name == "reader" and r.t_ns > 0:  # each read waits for the span that ends at its tick
            (src,) = [p for p in preds[n] if records[p].name == "span"]
            assert records[src].emitted_ns == r.t_ns


def test_analyse_bounds_are_consistent() -> None:
    system = _chain_system()
    with recording(system) as records:
        Scheduler(system).run(NS_PER_S)
    bound = analyse(system, records, comm_us=(0.0, 50.0), overhead_ns=1000)
    assert bound.steps == len(records)
    assert bound.work_s == pytest.approx(sum(r.duration_ns + 1000 for r in records) / 1e9)
    # no schedule beats the critical path or half the work; one core's time is the whole work
    assert bound.work_s / 2 <= bound.two_core_bound_s <= bound.two_core_greedy_s[0.0] + 1e-12
    assert bound.critical_path_s <= bound.work_s
    assert sum(bound.path_share.values()) == pytest.approx(bound.critical_path_s)


def test_an_offloaded_step_is_read_at_its_delivery():
    """A 10 Hz planner offloaded with 250 ms of latency, read by a 10 Hz path: its step at 0 is recorded
    with its outputs at 250 ms, so the path's step at 300 ms (the first tick after the delivery) waits for
    it, the one at 200 ms does not."""
    ms = 1_000_000
    system = System()
    system.add(
        FunctionComponent(
            "planner",
            lambda t, i: {"plan": t},
            rate_hz=10,
            outputs=("plan",),
            latency_ns=250 * ms,
            offload="thread",
        )
    )
    system.add(FunctionComponent("path", lambda t, i: {}, rate_hz=10, inputs={"plan": None}))
    system.connect("planner.plan", "path.plan")
    with recording(system) as records:
        Scheduler(system, workers=False).run(NS_PER_S // 2)
    assert "work" not in vars(system.components["planner"])  # the wrapper is removed
    planned = [r for r in records if r.name == "planner"]
    assert [(r.t_ns, r.emitted_ns, r.ports) for r in planned][0] == (0, 250 * ms, frozenset({"plan"}))
    preds = predecessors(system, records)
    where = {(r.name, r.t_ns): n for n, r in enumerate(records)}
    first = where[("planner", 0)]
    assert first in preds[where[("path", 300 * ms)]]
    assert first not in preds[where[("path", 200 * ms)]]
