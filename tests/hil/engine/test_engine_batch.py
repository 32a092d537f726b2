"""Batched advance of a batchable component: the same outputs, inputs seen and tick counts as stepping it
at every tick (the reference: the same system run with ``Scheduler(batch=False)``), with delayed and
feedback inputs arriving inside would-be spans, an off-grid reader and an observer. The plant integrates in
integer arithmetic, so its closed-form ``advance`` and the per-tick sum are exactly equal, not just close."""

import pytest

from hil.engine import NS_PER_S, Component, FunctionComponent, Rate, RealTime, Scheduler, System

MS = 1_000_000


class Plant(Component):
    """x' = u at 1 kHz, exactly: step adds u * (t - t_prev) (integers); advance adds u * (t_to - t_prev),
    the sum of the per-tick increments with u held. Records every call."""

    def __init__(self, hz: float = 1000, **kw) -> None:
        super().__init__("plant", rate_hz=hz, inputs={"u": 0}, outputs={"x": 0}, batchable=True, **kw)
        self.reset()

    def reset(self) -> None:
        self.x, self.t_prev = 0, 0
        self.calls: list[tuple[int, int, int, int]] = []  # (t_from, t_to, ticks, u)

    def step(self, t_ns, inputs):
        self.x += inputs["u"] * (t_ns - self.t_prev)
        self.t_prev = t_ns
        self.calls.append((t_ns, t_ns, 1, inputs["u"]))
        return {"x": self.x}

    def advance(self, t_from_ns, t_to_ns, ticks, inputs):
        self.x += inputs["u"] * (t_to_ns - self.t_prev)
        self.t_prev = t_to_ns
        self.calls.append((t_from_ns, t_to_ns, ticks, inputs["u"]))
        return {"x": self.x}


def controller_law(t_ns, inputs):
    """An integer feedback law that changes u at every 125 Hz tick (so a stale x would show)."""
    return {"u": -(inputs["x"] // 1_000_000) + (t_ns // MS) % 7}


def plant_loop(delay_ns: int = 2_500_000, feedback: bool = False) -> System:
    """plant (1 kHz, batchable) -> controller (125 Hz) -> plant.u over ``delay_ns`` (2.5 ms: arrives
    between the plant's ms ticks, inside the span the plant would otherwise be batched over), and a 33 Hz
    reader of plant.x (its ticks fall between the plant's ms ticks: it sees the last ms)."""
    s = System()
    s.add(Plant())
    s.add(FunctionComponent("controller", controller_law, rate_hz=125, inputs={"x": 0}, outputs={"u": 0}))
    s.add(
        FunctionComponent(
            "reader", lambda t, i: {"seen": i["x"]}, rate_hz=33, inputs=("x",), outputs=("seen",)
        )
    )
    s.connect("plant.x", "controller.x")
    s.connect("plant.x", "reader.x")
    s.connect("controller.u", "plant.u", delay_ns=delay_ns, feedback=feedback)
    return s


def run_both(system_factory, duration_ns: int, **run_kw):
    """(batched, per tick): each a dict of the observed outputs, the steps, the plant's calls, timing."""
    out = []
    for batch in (True, False):
        system = system_factory()
        observed: list[tuple[int, str, dict]] = []
        windows: list[tuple[int, dict[str, int]]] = []

        def observe(t, name, o, observed=observed):
            observed.append((t, name, dict(o)))

        def window(end, summaries, windows=windows):
            windows.append((end, {w.component: w.count for w in summaries}))

        sched = Scheduler(system, observers=[observe], timing_observers=[window], batch=batch)
        result = sched.run(duration_ns, **run_kw)
        plant = system.components["plant"]
        out.append(
            {"observed": observed, "result": result, "calls": plant.calls, "x": plant.x, "windows": windows}
        )
    return out


@pytest.mark.parametrize(("delay_ns", "feedback"), [(2_500_000, False), (0, True), (3 * MS, False)])
def test_batched_equals_per_tick_with_inputs_arriving_inside_spans(delay_ns, feedback):
    batched, per_tick = run_both(lambda: plant_loop(delay_ns, feedback), 2 * NS_PER_S)
    # the reference really steps every tick; the batched run really batches
    assert all(ticks == 1 for _, _, ticks, _ in per_tick["calls"]) and len(per_tick["calls"]) == 2000
    assert max(ticks for _, _, ticks, _ in batched["calls"]) > 1
    assert len(batched["calls"]) < 2000 // 2
    # the same plant state, and every component but the plant observed identically (same t, same values)
    assert batched["x"] == per_tick["x"] != 0
    others = [[o for o in run["observed"] if o[1] != "plant"] for run in (batched, per_tick)]
    assert others[0] == others[1] and len(others[0]) == 250 + 66
    # exact tick counts: 2000 (1 kHz), 250 (125 Hz), 66 (33 Hz) in [0, 2 s), as Rate gives them
    for run in (batched, per_tick):
        assert run["result"].steps == {"plant": 2000, "controller": 250, "reader": 66}
        assert [w for _, w in run["windows"]] == [
            {"plant": 1000, "controller": 125, "reader": Rate(33).ticks_before(NS_PER_S)},
            {"plant": 1000, "controller": 125, "reader": 66 - Rate(33).ticks_before(NS_PER_S)},
        ]
    # each span's input u is the one every tick in it saw per tick: unroll the spans to per-tick u
    per_tick_u = {t: u for t, _, _, u in per_tick["calls"]}
    rate = Rate(1000)
    for t_from, t_to, ticks, u in batched["calls"]:
        k = rate.ticks_before(t_from)
        span = [rate.time_ns(k + j) for j in range(ticks)]
        assert span[-1] == t_to
        assert {per_tick_u[t] for t in span} == {u}
    # the observer sees the plant at the end of each span, with the value it had there per tick
    per_tick_x = {t: o["x"] for t, name, o in per_tick["observed"] if name == "plant"}
    plant_seen = [(t, o["x"]) for t, name, o in batched["observed"] if name == "plant"]
    assert [t for t, _ in plant_seen] == [t_to for _, t_to, _, _ in batched["calls"]]
    assert all(per_tick_x[t] == x for t, x in plant_seen)


def test_delayed_arrival_ends_a_span_before_the_tick_that_sees_it():
    """The controller's sample of 8 ms arrives at 10.5 ms (2.5 ms delay): the tick at 11 ms is the first
    to see it, so no span may hold both 10 ms and 11 ms; the span from 9 ms ends at 10 ms. The plant is
    stepped first at the controller's instants (it is ordered before it) and no input of its changes at
    8 ms or 16 ms, so its spans run through those ticks: (3 ms, 8 ms) and (11 ms, 16 ms)."""
    batched, _ = run_both(plant_loop, 20 * MS)
    spans = [(t_from, t_to) for t_from, t_to, _, _ in batched["calls"]]
    assert all(not (t_from <= 10 * MS < 11 * MS <= t_to) for t_from, t_to in spans)
    assert (9 * MS, 10 * MS) in spans and (11 * MS, 16 * MS) in spans
    # and after the arrival the next span starts right away, not one instant later
    assert [(t_from, t_to) for t_from, t_to in spans if t_from < 8 * MS] == [
        (0, 0),
        (MS, 2 * MS),
        (3 * MS, 8 * MS),
    ]


def test_span_stops_before_the_instant_of_a_component_ordered_first():
    """With the controller ordered before the plant (priority -1; it reads nothing of the plant, and its
    output reaches it over the delayed link) the controller's instants are not run through: the plant's
    tick there is stepped at the instant, after the controller, and the values are those of stepping
    every tick."""

    def factory() -> System:
        s = System()
        s.add(Plant())
        s.add(
            FunctionComponent(
                "controller", controller_law, rate_hz=125, inputs={"x": 0}, outputs={"u": 0}, priority=-1
            )
        )
        s.connect("controller.u", "plant.u", delay_ns=2_500_000)
        return s

    batched, per_tick = run_both(factory, 40 * MS)
    # the controller (no connection orders it after the plant) comes first: spans end before its ticks
    assert [(a, b) for a, b, _, _ in batched["calls"] if a < 9 * MS] == [
        (0, 0),
        (MS, 2 * MS),
        (3 * MS, 7 * MS),
        (8 * MS, 8 * MS),
    ]
    assert batched["x"] == per_tick["x"]
    assert [o for o in batched["observed"] if o[1] != "plant"] == [
        o for o in per_tick["observed"] if o[1] != "plant"
    ]


def test_span_stops_before_a_delivery_instant():
    """An offloaded step delivered at 3 ms on the plant's tick: its finish() runs first at that instant and
    reads the plant's state (outside the ports) before the plant's tick there, as when stepping every tick,
    so the span before it ends at 2 ms."""

    class Offloaded(Component):
        def __init__(self, plant: Plant) -> None:
            super().__init__("opt", rate_hz=10, outputs=("seen",), latency_ns=3 * MS)
            self.plant = plant
            self.seen: list[int] = []

        def step(self, t_ns, inputs):
            return None

        def finish(self, t_ns, result):
            self.seen.append(self.plant.x)
            return {}

    seen = []
    for batch in (True, False):
        s = plant_loop()
        opt = s.add(Offloaded(s.components["plant"]))
        s.components["plant"].priority = -1
        Scheduler(s, batch=batch, workers=False).run(250 * MS)
        seen.append(opt.seen)
    assert seen[0] == seen[1] and len(seen[0]) == 3 and seen[0][1] != 0


def test_real_time_batches_too_with_the_same_values():
    """Paced by the wall clock the batched plant is advanced in spans as well (its inner ticks have no
    reader, hence no deadline), with exactly the values of stepping every tick, and every tick counted."""
    batched, per_tick = run_both(plant_loop, 60 * MS, pacer=RealTime(rtf=4.0))
    assert sum(c[2] for c in batched["calls"]) == 60
    assert len(batched["calls"]) < 60 and any(c[2] > 1 for c in batched["calls"])
    assert batched["x"] == per_tick["x"]


def test_only_eligible_batchable_components_are_batched():
    assert Scheduler(plant_loop()).batched == {"plant"}
    assert Scheduler(plant_loop(), batch=False).batched == frozenset()
    # a delayed output (a sample of an inner tick would become visible inside a later span): not batched
    s = plant_loop()
    s.add(FunctionComponent("late", lambda t, i: {}, rate_hz=10, inputs=("x",)))
    s.connect("plant.x", "late.x", delay_ns=MS // 2)
    assert Scheduler(s).batched == frozenset()
    # an output into a trigger port (each tick's sample is an event): not batched
    s = plant_loop()
    s.add(FunctionComponent("on_x", lambda t, i: {}, trigger="x", inputs=("x",)))
    s.connect("plant.x", "on_x.x")
    assert Scheduler(s).batched == frozenset()
    result = Scheduler(s).run(10 * MS)
    assert result.steps["on_x"] == 10 and len(s.components["plant"].calls) == 10


def test_batchable_declaration_is_checked():
    with pytest.raises(ValueError, match="no advance"):
        FunctionComponent("f", lambda t, i: {}, rate_hz=10, batchable=True)
    with pytest.raises(ValueError, match="batchable needs rate_hz"):
        Plant(latency_ns=MS)
