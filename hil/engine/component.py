"""The component contract (after Drake's LeafSystem, reduced to what a multirate HIL loop needs).

A component declares:

- ``rate_hz``: it is stepped at tick k at ``round(k * 1e9 / rate_hz)`` ns; or ``trigger``: the name of one
  of its input ports, and it is stepped whenever a new sample arrives on that port (event-driven);
- named input ports, each with the value it holds before its first sample arrives (or when unconnected);
- named output ports, each with the value downstream components hold before the first step;
- ``priority``: breaks ties in the stepping order between components not ordered by their connections;
- ``latency_ns`` (optional): an *offloaded* component. Its step at t (a tick or a trigger) starts its work
  at t in a worker beside the loop (``offload``: "thread", the default, or "process") and its outputs are
  delivered at exactly t + latency_ns, at the start of that instant, before any step; if the worker is not
  done by then the loop waits for it (an overrun in real time). The values and their sim times do not
  depend on the worker (``Scheduler(..., workers=False)`` runs the work inline: the same outputs, bit for
  bit). While a step is in flight the component is busy and further ticks or triggers are dropped (counted
  in ``skipped``). An exception in the work is raised at the delivery instant. The work is ``work(t_ns,
  inputs)`` (default: the step itself), its outputs ``finish(t_ns, result)`` (default: the result), run in
  the loop at delivery. For "process" the work and its result cross a pipe: ``work`` must return a
  picklable callable that depends only on the configuration and inputs it carries (the child's state is
  not the component's); see hil.engine.worker.

``step(t_ns, inputs) -> outputs`` gets the current time in integer ns and a dict port -> held value, and
returns a mapping port -> new value for the outputs it updates this step (it may omit ports: those keep
their held value and emit no sample, so event-triggered components downstream are not woken).
Values are passed by reference: a component must not mutate a value after returning it, nor mutate the
inputs it received. ``reset()`` puts the component back into its initial state (called once before every
run); ``close()`` releases resources (called when the run ends, also on Ctrl-C or an exception).
Components know nothing about scheduling beyond their rate.

``batchable=True`` (a periodic, not offloaded component; opt-in): the component also implements
``advance(t_from_ns, t_to_ns, ticks, inputs) -> outputs``, which must do exactly what ``step`` at each of
its ``ticks`` ticks from t_from_ns to t_to_ns (both included) would do with ``inputs`` held at every one of
them (zero-order hold), and return, for each output port updated at any of those ticks, its value after
the last one. Run as fast as possible, the scheduler then advances such a component over the ticks where
nothing else needs it in one call (a continuous-state system integrated between discrete events, or an
FMU's doStep over a communication step with internal steps); see docs/engine.md "Batched advance".
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from hil.engine.clock import Rate

PortValues = Mapping[str, Any]
StepFn = Callable[[int, dict[str, Any]], Mapping[str, Any]]


def _port_defaults(ports: Mapping[str, Any] | Iterable[str], what: str) -> dict[str, Any]:
    """Ports given as a mapping name -> initial value, or as names (initial value None)."""
    defaults = dict(ports) if isinstance(ports, Mapping) else dict.fromkeys(ports)
    for name in defaults:
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"{what} port names must be identifiers, got {name!r}")
    return defaults


class Component:
    """Base class of everything the scheduler steps. Subclasses override ``step`` (and ``reset``)."""

    def __init__(
        self,
        name: str,
        *,
        rate_hz: float | None = None,
        trigger: str | None = None,
        inputs: Mapping[str, Any] | Iterable[str] = (),
        outputs: Mapping[str, Any] | Iterable[str] = (),
        priority: int = 0,
        latency_ns: int | None = None,
        offload: str | None = None,
        batchable: bool = False,
    ) -> None:
        if not name or "." in name:
            raise ValueError(f"component name must be non-empty and contain no '.', got {name!r}")
        if (rate_hz is None) == (trigger is None):
            raise ValueError(f"component {name!r}: give exactly one of rate_hz or trigger")
        self.name = name
        self.rate: Rate | None = Rate(rate_hz) if rate_hz is not None else None
        self.trigger = trigger
        self.input_defaults = _port_defaults(inputs, "input")
        self.output_defaults = _port_defaults(outputs, "output")
        if trigger is not None and trigger not in self.input_defaults:
            raise ValueError(f"component {name!r}: trigger {trigger!r} is not one of its input ports")
        self.priority = int(priority)
        if latency_ns is not None and (
            isinstance(latency_ns, bool) or not isinstance(latency_ns, int) or latency_ns <= 0
        ):
            raise ValueError(f"component {name!r}: latency_ns must be an integer > 0, got {latency_ns!r}")
        self.latency_ns = latency_ns
        if offload is not None and latency_ns is None:
            raise ValueError(f"component {name!r}: offload needs latency_ns (when the outputs are delivered)")
        self._offload: str | None = None
        self.offload = offload
        if batchable and (rate_hz is None or latency_ns is not None):
            raise ValueError(f"component {name!r}: batchable needs rate_hz and no latency_ns")
        if batchable and type(self).advance is Component.advance:
            raise ValueError(f"component {name!r}: batchable, but {type(self).__name__} has no advance()")
        self.batchable = bool(batchable)

    @property
    def offload(self) -> str | None:
        """Where the work of an offloaded step runs, "thread" (the default) or "process"; None when the
        component is not offloaded. Read when a run starts: it (and ``latency_ns``) may be set before."""
        return None if self.latency_ns is None else (self._offload or "thread")

    @offload.setter
    def offload(self, kind: str | None) -> None:
        """Set where the component's work runs: None (inline), 'thread' or 'process'; ValueError otherwise."""
        if kind not in (None, "thread", "process"):
            raise ValueError(f"component {self.name!r}: offload must be 'thread' or 'process', got {kind!r}")
        self._offload = kind

    @property
    def rate_hz(self) -> float | None:
        """The component's rate in Hz, None for a component without a rate."""
        return None if self.rate is None else self.rate.hz

    def step(self, t_ns: int, inputs: dict[str, Any]) -> PortValues:
        """Advance to time t_ns with the held inputs; return the outputs updated at t_ns."""
        raise NotImplementedError(f"{type(self).__name__}.step")

    def advance(self, t_from_ns: int, t_to_ns: int, ticks: int, inputs: dict[str, Any]) -> PortValues:
        """(Batchable components.) The same as ``step`` at each of the ``ticks`` ticks in [t_from_ns,
        t_to_ns] with ``inputs`` held; return each output port updated at any of them with its last value."""
        raise NotImplementedError(f"{type(self).__name__}.advance")

    def work(self, t_ns: int, inputs: dict[str, Any]) -> Callable[[], Any]:
        """(Offloaded components.) The work of the step at t_ns, a callable of no arguments run in the
        worker; its result goes to ``finish``. The default is the step itself. With offload="process" it
        must be picklable and must not rely on the component's state (the child has a copy)."""
        return functools.partial(self.step, t_ns, inputs)

    def finish(self, t_ns: int, result: Any) -> PortValues:
        """(Offloaded components.) The outputs of the step at t_ns from its work's result, called in the
        loop at the delivery instant t_ns + latency_ns. The default: the result is the outputs."""
        return result

    def reset(self) -> None:
        """Return to the initial state. The default holds no state."""

    def close(self) -> None:
        """Release resources (sockets, files, devices). The default holds none."""

    def __repr__(self) -> str:
        when = f"{self.rate_hz:g} Hz" if self.rate is not None else f"on {self.trigger}"
        return f"<{type(self).__name__} {self.name!r} {when}>"


class FunctionComponent(Component):
    """A stateless component made of a function ``f(t_ns, inputs) -> outputs`` (adapters, probes, tests)."""

    def __init__(self, name: str, fn: StepFn, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self._fn = fn

    def step(self, t_ns: int, inputs: dict[str, Any]) -> PortValues:
        """The wrapped function's outputs for ``inputs`` at ``t_ns``."""
        return self._fn(t_ns, inputs)
