"""A system: components and the connections between their ports (after Drake's DiagramBuilder).

Ordering rule (documented in docs/engine.md): at each instant the components due are stepped in one fixed
order, the topological order of the *ordering* connections (zero delay, not marked feedback: the source is
stepped before the destination, which sees the sample at the same instant), ties broken by the smaller
``priority``, then by the order of ``add``. A connection with ``delay_ns > 0`` delivers a sample produced at
t at t + delay; a connection marked ``feedback=True`` with zero delay delivers it strictly after t. Neither
constrains the order, so they are how a feedback loop is closed. A cycle of ordering connections is an
error naming the cycle.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

from hil.engine.component import Component


@dataclass(frozen=True)
class Connection:
    """One output port feeding one input port, with a transport delay in integer ns."""

    source: str
    output: str
    dest: str
    input: str
    delay_ns: int = 0
    feedback: bool = False

    @property
    def orders(self) -> bool:
        """True if the source must be stepped before the destination at the same instant."""
        return self.delay_ns == 0 and not self.feedback

    def __str__(self) -> str:
        extra = f" delay {self.delay_ns} ns" if self.delay_ns else ""
        fb = " (feedback)" if self.feedback else ""
        return f"{self.source}.{self.output} -> {self.dest}.{self.input}{extra}{fb}"


def _split_port(ref: str, what: str) -> tuple[str, str]:
    component, sep, port = ref.partition(".")
    if not sep or not component or not port or "." in port:
        raise ValueError(f"{what} must be 'component.port', got {ref!r}")
    return component, port


class System:
    """Components and connections, validated as they are added; ``order()`` gives the stepping order."""

    def __init__(self) -> None:
        self._components: dict[str, Component] = {}
        self._connections: list[Connection] = []
        self._fed_inputs: dict[tuple[str, str], Connection] = {}

    @property
    def components(self) -> dict[str, Component]:
        """The components by name (a copy: the system is changed through its methods)."""
        return dict(self._components)

    @property
    def connections(self) -> list[Connection]:
        """The connections in the order they were made (a copy)."""
        return list(self._connections)

    def add(self, component: Component) -> Component:
        """Add a component; its name must be unique in the system."""
        if not isinstance(component, Component):
            raise TypeError(f"expected a Component, got {type(component).__name__}")
        if component.name in self._components:
            raise ValueError(f"a component named {component.name!r} is already in the system")
        self._components[component.name] = component
        return component

    def connect(self, source: str, dest: str, *, delay_ns: int = 0, feedback: bool = False) -> Connection:
        """Connect ``"comp.output"`` to ``"comp.input"``. Each input has at most one source."""
        src_name, out_port = _split_port(source, "source")
        dst_name, in_port = _split_port(dest, "dest")
        for name in (src_name, dst_name):
            if name not in self._components:
                raise ValueError(f"no component named {name!r} (have: {', '.join(self._components)})")
        src, dst = self._components[src_name], self._components[dst_name]
        if out_port not in src.output_defaults:
            raise ValueError(
                f"{src_name!r} has no output port {out_port!r} (has: {', '.join(src.output_defaults)})"
            )
        if in_port not in dst.input_defaults:
            raise ValueError(
                f"{dst_name!r} has no input port {in_port!r} (has: {', '.join(dst.input_defaults)})"
            )
        if isinstance(delay_ns, bool) or not isinstance(delay_ns, int) or delay_ns < 0:
            raise ValueError(f"delay_ns must be an integer >= 0, got {delay_ns!r}")
        if (dst_name, in_port) in self._fed_inputs:
            raise ValueError(f"{dest} already has a source: {self._fed_inputs[(dst_name, in_port)]}")
        conn = Connection(src_name, out_port, dst_name, in_port, delay_ns, bool(feedback))
        if dst.trigger == in_port and feedback and delay_ns == 0:
            raise ValueError(f"{conn}: a trigger port cannot be fed by a zero-delay feedback connection")
        self._connections.append(conn)
        self._fed_inputs[(dst_name, in_port)] = conn
        return conn

    def order(self) -> list[Component]:
        """The stepping order: topological over ordering connections, ties by (priority, insertion)."""
        names = list(self._components)
        index = {n: i for i, n in enumerate(names)}
        successors: dict[str, set[str]] = {n: set() for n in names}
        indegree = dict.fromkeys(names, 0)
        for c in self._connections:
            if c.orders and c.dest not in successors[c.source]:
                if c.source == c.dest:
                    raise ValueError(
                        f"{c}: a zero-delay self-connection is an algebraic loop; "
                        "give it delay_ns > 0 or feedback=True"
                    )
                successors[c.source].add(c.dest)
                indegree[c.dest] += 1
        ready = [(self._components[n].priority, index[n], n) for n in names if indegree[n] == 0]
        heapq.heapify(ready)
        result: list[Component] = []
        while ready:
            _, _, n = heapq.heappop(ready)
            result.append(self._components[n])
            for m in successors[n]:
                indegree[m] -= 1
                if indegree[m] == 0:
                    heapq.heappush(ready, (self._components[m].priority, index[m], m))
        if len(result) < len(names):
            raise ValueError(
                f"algebraic loop of zero-delay connections: {self._find_cycle(successors, indegree)}; "
                "give one connection delay_ns > 0 or feedback=True"
            )
        return result

    @staticmethod
    def _find_cycle(successors: dict[str, set[str]], indegree: dict[str, int]) -> str:
        """One cycle among the nodes Kahn's algorithm could not order, as 'a -> b -> a'.

        Every such node has a predecessor among them, so walking predecessors must revisit a node.
        """
        left = {n for n, d in indegree.items() if d > 0}
        predecessors = {n: sorted(m for m in left if n in successors[m]) for n in left}
        node = min(left)
        walk, seen = [node], {node: 0}
        while True:
            node = predecessors[node][0]
            if node in seen:
                cycle = [walk[seen[node]]] + list(reversed(walk[seen[node] + 1 :])) + [walk[seen[node]]]
                return " -> ".join(cycle)
            seen[node] = len(walk)
            walk.append(node)
