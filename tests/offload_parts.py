"""Parts of the offloaded-component tests (tests/hil/engine, tests/hil/system): a probe that records what
one input holds at each of its ticks, and a source of one "first contact" sample."""

from hil.engine import Component

MS = 1_000_000


class Probe(Component):
    """Records (t, the value of input ``port``) at each of its ticks."""

    def __init__(self, name: str, hz: float, port: str = "u") -> None:
        super().__init__(name, rate_hz=hz, inputs={port: None})
        self.port = port
        self.seen: list[tuple[int, object]] = []

    def reset(self) -> None:
        self.seen = []

    def step(self, t_ns: int, inputs: dict) -> dict:
        self.seen.append((t_ns, inputs[self.port]))
        return {}


def contact_once(t_ns: int, inputs: dict) -> dict:
    """A 125 Hz source that emits one sample, its time, at its tick 1 (8 ms), like first contact."""
    return {"contact": t_ns} if t_ns == 8 * MS else {}
