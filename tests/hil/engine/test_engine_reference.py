"""The scheduler against a brute-force reference of the documented rules (docs/engine.md), on random
multirate systems: the same components stepped at the same integer-ns instants, in the same order, each
seeing the same held input values.

The reference knows nothing of the scheduler's links, queues or batching: it keeps every sample ever
emitted on every connection and, at each read, takes the newest one visible then (emitted at t_e on a
connection with delay d: visible from t_e + d; on a zero-delay feedback connection from just after t_e),
else the connection's initial value. Its stepping order is recomputed from the rule (ordering connections
first, then priority, then insertion), and an event component is due when its trigger connection has a
sample it has not consumed that is visible at t. A wrong instant, a wrong order or a wrong held value (an
immediate sample seen too late, a delayed one too early) changes the recorded (t, component, inputs)."""

import random
import zlib

import pytest

from hil.engine import Component, FunctionComponent, Rate, Scheduler, System

MS = 1_000_000
RATES = (1000, 500, 125, 125, 100, 33, 30, 12.5)
DELAYS = (0, 0, 0, MS, 2_500_000, 7 * MS)


def _outputs_of(name: str, ports: tuple[str, ...], t: int) -> dict[str, tuple[str, str, int]]:
    """A component's outputs at t: a deterministic subset of its ports (an omitted port emits nothing),
    each value naming who made it and when."""
    rng = random.Random(zlib.crc32(f"{name} {t}".encode()))
    chosen = [p for p in ports if rng.random() < 0.7]
    return {p: (name, p, t) for p in chosen}


class Recorded(Component):
    """Records (t, name, inputs) at every step into a shared list; emits ``_outputs_of``."""

    def __init__(self, name: str, ports: tuple[str, ...], log: list, **kw) -> None:
        super().__init__(name, outputs=dict.fromkeys(ports, (name, "initial", -1)), **kw)
        self.ports = ports
        self.log = log

    def step(self, t_ns, inputs):
        self.log.append((t_ns, self.name, dict(inputs)))
        return _outputs_of(self.name, self.ports, t_ns)


def random_system(seed: int, log: list) -> tuple[System, dict]:
    """3-6 components (periodic or event-triggered, priorities 0/1), 1-2 output ports each, 1-4 inputs
    each, connected at random: zero-delay ordering connections only from an earlier to a later component
    (no algebraic loop), the rest delayed or zero-delay feedback. Returns the system and its description
    for the reference."""
    rng = random.Random(seed)
    n = rng.randint(3, 6)
    spec = []
    for j in range(n):
        name = f"c{j}"
        ports = tuple(f"y{k}" for k in range(rng.randint(1, 2)))
        inputs = {
            f"u{k}": (name, "default", k) if rng.random() < 0.5 else None for k in range(rng.randint(1, 4))
        }
        event = j > 0 and rng.random() < 0.3
        spec.append(
            {"name": name, "ports": ports, "inputs": inputs, "event": event, "prio": rng.randint(0, 1)}
        )
    s = System()
    comps = {}
    for d in spec:
        kw = {"inputs": d["inputs"], "priority": d["prio"]}
        if d["event"]:
            kw["trigger"] = "u0"
        else:
            kw["rate_hz"] = rng.choice(RATES)
        comps[d["name"]] = s.add(Recorded(d["name"], d["ports"], log, **kw))
    conns = []
    for j, d in enumerate(spec):
        for inp in d["inputs"]:
            must = d["event"] and inp == "u0"  # a trigger port must be connected
            if not must and rng.random() < 0.25:
                continue  # left unconnected: holds its default
            src = rng.randrange(n)
            port = rng.choice(spec[src]["ports"])
            delay = rng.choice(DELAYS)
            feedback = delay == 0 and (src >= j or rng.random() < 0.3)
            if must and feedback:  # a trigger cannot be fed by a zero-delay feedback connection
                delay, feedback = MS, False
            if src == j and delay == 0 and not feedback:
                feedback = True
            s.connect(f"{spec[src]['name']}.{port}", f"{d['name']}.{inp}", delay_ns=delay, feedback=feedback)
            conns.append((spec[src]["name"], port, d["name"], inp, delay, feedback))
    return s, {"spec": spec, "conns": conns, "comps": comps}


def reference_order(spec: list, conns: list) -> list[str]:
    """The ordering rule by repeated scan: of the components whose ordering predecessors are all placed,
    the one with the smallest (priority, insertion index)."""
    names = [d["name"] for d in spec]
    prio = {d["name"]: d["prio"] for d in spec}
    preds = {n: {c[0] for c in conns if c[2] == n and c[4] == 0 and not c[5]} for n in names}
    placed: list[str] = []
    while len(placed) < len(names):
        ready = [n for n in names if n not in placed and preds[n] <= set(placed)]
        placed.append(min(ready, key=lambda n: (prio[n], names.index(n))))
    return placed


def reference_run(desc: dict, duration_ns: int) -> list:
    """Brute force: the instants are found one by one as the earliest pending periodic tick or
    trigger-sample arrival; every read scans every sample emitted on its connection."""
    spec, conns, comps = desc["spec"], desc["conns"], desc["comps"]
    order = reference_order(spec, conns)
    by_name = {d["name"]: d for d in spec}
    emitted: dict[tuple, list[tuple[int, object]]] = {c: [] for c in conns}  # (emission time, value)
    consumed = {c: 0 for c in conns}  # samples of a trigger connection already consumed
    rates = {n: comps[n].rate for n in order}
    tick = {n: 0 for n in order}  # tick index
    log = []

    def visible(c, t_e, t):
        delay, feedback = c[4], c[5]
        return t_e < t if (delay == 0 and feedback) else t_e + delay <= t

    def held(c, t):
        seen = [v for t_e, v in emitted[c] if visible(c, t_e, t)]
        if seen:
            return seen[-1]
        default = by_name[c[2]]["inputs"][c[3]]
        return default if default is not None else comps[c[0]].output_defaults[c[1]]

    t = 0
    while t < duration_ns:
        for n in order:
            d = by_name[n]
            if d["event"]:
                trig = next(c for c in conns if c[2] == n and c[3] == "u0")
                new = [1 for t_e, _ in emitted[trig][consumed[trig] :] if visible(trig, t_e, t)]
                if not new:
                    continue
                consumed[trig] += len(new)
            elif rates[n].time_ns(tick[n]) != t:
                continue
            else:
                tick[n] += 1
            inputs = dict(d["inputs"])
            for c in conns:
                if c[2] == n:
                    inputs[c[3]] = held(c, t)
            log.append((t, n, inputs))
            for port, value in _outputs_of(n, d["ports"], t).items():
                for c in conns:
                    if c[0] == n and c[1] == port:
                        emitted[c].append((t, value))
        # the next instant: a periodic tick, or a not yet visible sample on a trigger connection
        pending = [rates[n].time_ns(tick[n]) for n in order if not by_name[n]["event"]]
        for c in conns:
            if by_name[c[2]]["event"] and c[3] == "u0":
                pending += [t_e + c[4] for t_e, _ in emitted[c][consumed[c] :] if t_e + c[4] > t]
        t = min(pending)
    return log


@pytest.mark.parametrize("seed", range(12))
def test_scheduler_matches_the_brute_force_reference(seed):
    log: list = []
    system, desc = random_system(seed, log)
    duration = 300 * MS
    Scheduler(system).run(duration)
    expected = reference_run(desc, duration)
    assert log == expected
    assert len(expected) > 10


class Integrator(Component):
    """A batchable 1 kHz plant on integers (x += u per ms), advance in closed form; ``x`` is read by the
    other components both through its port and directly (``direct``, outside the ports)."""

    def __init__(self, **kw) -> None:
        super().__init__("plant", rate_hz=1000, inputs={"u": 0}, outputs={"x": 0}, batchable=True, **kw)
        self.reset()

    def reset(self) -> None:
        self.x, self.t = 0, 0

    def step(self, t_ns, inputs):
        return self.advance(t_ns, t_ns, 1, inputs)

    def advance(self, t_from_ns, t_to_ns, ticks, inputs):
        u = inputs["u"][2] if isinstance(inputs["u"], tuple) else inputs["u"]
        self.x += (u % 97) * ((t_to_ns - self.t) // MS)
        self.t = t_to_ns
        return {"x": self.x}


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("plant_priority", [-1, 1])
def test_batched_plant_is_seen_as_if_stepped_every_tick(seed, plant_priority):
    """A batchable plant fed by a random system over delayed or feedback connections and read by it
    through its port and directly: every component's steps and inputs are those of stepping the plant
    at every tick (batch=False), whether the plant is ordered first (priority -1: advanced through the
    instants on its ticks) or not (priority 1: after every priority-0 component not fed by it, which then
    read its state at an instant before its tick there)."""
    logs = []
    for batch in (True, False):
        log: list = []
        system, desc = random_system(seed, log)
        plant = system.add(Integrator(priority=plant_priority))
        names = [d["name"] for d in desc["spec"]]
        system.connect(f"{names[-1]}.y0", "plant.u", delay_ns=2_500_000)
        for j, name in enumerate(names[:3]):
            comp = desc["comps"][name]
            if j < 2:  # two read x through the port (ordered after the plant) and directly
                comp.input_defaults["x"] = -1  # a new input fed by the plant (declared before the run)
                system.connect("plant.x", f"{name}.x")
            # the third only directly: ordered before the plant when its priority is lower, it must see
            # the plant's state before the plant's tick at that instant
            base = comp.step

            def step(t, inputs, base=base, plant=plant):
                return base(t, {**inputs, "direct": plant.x})

            comp.step = step
        sched = Scheduler(system, batch=batch)
        assert sched.batched == ({"plant"} if batch else frozenset())
        result = sched.run(120 * MS)
        logs.append((log, result.steps, plant.x))
    assert logs[0] == logs[1]
    assert logs[0][1]["plant"] == 120


def test_observer_named_components_only():
    """An observer with a ``components`` attribute is called for those components alone, with exactly
    the calls an observer of everything gets for them."""
    every: list = []
    only: list = []

    class OnlyB:
        components = ("b",)

        def __call__(self, t, name, outputs):
            only.append((t, name, dict(outputs)))

    s = System()
    s.add(FunctionComponent("a", lambda t, i: {"y": t}, rate_hz=100, outputs=("y",)))
    s.add(FunctionComponent("b", lambda t, i: {"y": i["u"]}, rate_hz=33, inputs=("u",), outputs=("y",)))
    s.connect("a.y", "b.u")
    Scheduler(s, observers=[lambda t, n, o: every.append((t, n, dict(o))), OnlyB()]).run(100 * MS)
    assert only == [e for e in every if e[1] == "b"] and len(only) == Rate(33).ticks_before(100 * MS)
    assert any(e[1] == "a" for e in every)
