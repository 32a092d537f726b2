"""`hil bench offload`: heavy work off the control loop (hil.engine's offloaded components).

Measured, back to back in this process:

- ``scenario``: ``valve-uvms-disturbed`` (12 s; quick: 3 s with the plan at 0.5 s) as fast as possible
  through ``hil.system.run_scenario``, its planner's PSO in a worker process (``workers=True``) and inline
  in the loop (``workers=False``, the synchronous reference), alternately ``repeats`` times each: RTF and
  wall time of the run (median and best), CPU time of this process and of the worker processes
  (``time.process_time``, ``RUSAGE_CHILDREN``), and whether the metrics are identical to the bit.
- ``stall``: a 1 kHz loop paced in real time (under SCHED_FIFO where permitted, as ``hil bench engine``)
  beside a 0.3 s pure-Python search (it holds the GIL), offloaded at 10 ms with 1 s latency to a worker
  thread and to a worker process: the wake-up lateness of the loop's instants while the search runs (p50,
  p99, max, instants over 1 ms late) and the loop's deadline misses.
- ``realtime``: ``valve-uvms-disturbed`` paced by the wall clock (SCHED_FIFO where permitted), 3 s (quick:
  1 s), its planner's PSO in a worker thread (how real time ran it before) and in a worker process,
  alternately ``repeats`` times each: the wake-up lateness of the instants while the PSO runs ([8 ms,
  508 ms): p99, max, instants over 1 ms late) and of the rest ([1 s, end)), and the deadline misses.
- ``start_ms``: the start cost of a process worker per start method (start, and first result of a trivial
  work), in this process with hil.system loaded.
- ``engine_us_per_instant``: the engine alone on valve-uvms-disturbed's system (every component a stub with
  the same rate or trigger, ports and connections, returning its output defaults), as fast as possible,
  best of 5: the scheduler's own cost per instant.
"""

from __future__ import annotations

import functools
import resource
import statistics
import time
from typing import Any

import numpy as np

from hil.engine import NS_PER_S, Component, FunctionComponent, RealTime, Scheduler, System
from hil.engine.worker import ProcessWorker
from hil.scenario import load_scenario
from hil.system.build import build_system
from hil.system.run import run_scenario

MS = 1_000_000
FIFO_PRIORITY = 10
METRIC_KEYS = ("position_error_norm", "max_force_n", "max_torque_nm", "o_total")


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def scenario_runs(quick: bool, repeats: int) -> dict[str, Any]:
    """valve-uvms-disturbed with the planner in its worker process and inline, alternately."""
    overrides = {"duration_s": 3.0, "optimise.latency_s": 0.5} if quick else None
    runs: dict[bool, list[dict[str, Any]]] = {True: [], False: []}
    for _ in range(repeats):
        for workers in (True, False):
            scenario = load_scenario("valve-uvms-disturbed", overrides)
            cpu0, child0 = time.process_time(), _children_cpu_s()
            result = run_scenario(scenario, workers=workers)
            runs[workers].append(
                {
                    "rtf": result.rtf,
                    "wall_s": result.wall_time_s,
                    "cpu_s": time.process_time() - cpu0,
                    "worker_cpu_s": _children_cpu_s() - child0,
                    "wait_s": sum(result.engine["offload_wait_s"].values()),
                    "metrics": [result.metrics[k] for k in METRIC_KEYS],
                }
            )

    def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key in ("rtf", "wall_s", "cpu_s", "worker_cpu_s", "wait_s"):
            values = [r[key] for r in rows]
            best = max(values) if key == "rtf" else min(values)
            out[key] = {"median": round(statistics.median(values), 3), "best": round(best, 3)}
        return out

    reference = runs[False][0]["metrics"]
    return {
        "scenario": f"valve-uvms-disturbed, {3.0 if quick else 12.0:g} s, as fast as possible",
        "repeats": repeats,
        "worker_process": summary(runs[True]),
        "inline": summary(runs[False]),
        "metrics_identical": all(r["metrics"] == reference for r in runs[True] + runs[False]),
        "metrics": dict(zip(METRIC_KEYS, reference, strict=True)),
    }


def _lateness(samples: np.ndarray, lo_ns: int, hi_ns: int) -> dict[str, Any]:
    late_us = samples[(samples[:, 0] >= lo_ns) & (samples[:, 0] < hi_ns), 1] / 1e3
    return {
        "p99_us": round(float(np.percentile(late_us, 99)), 1),
        "max_us": round(float(late_us.max()), 1),
        "over_1ms": int((late_us > 1000).sum()),
        "instants": int(late_us.size),
    }


def realtime_runs(quick: bool, repeats: int) -> dict[str, Any]:
    """valve-uvms-disturbed in real time with the planner's PSO in a thread and in a process worker."""
    duration_s = 1.0 if quick else 3.0
    runs: dict[str, list[dict[str, Any]]] = {"thread": [], "process": []}
    for _ in range(repeats):
        for kind in runs:
            system, handles = build_system(
                load_scenario("valve-uvms-disturbed", {"duration_s": duration_s}), realtime=True
            )
            handles.components["planner"].offload = kind
            pacer = _RecordingPacer(fifo_priority=FIFO_PRIORITY)
            result = Scheduler(system).run(round(duration_s * NS_PER_S), pacer=pacer)
            samples = np.array(pacer.samples, dtype=np.int64)
            runs[kind].append(
                {
                    "search": _lateness(samples, 8 * MS, 508 * MS),
                    "rest": _lateness(samples, NS_PER_S, round(duration_s * NS_PER_S)) if not quick else None,
                    "deadline_misses": result.deadline_misses,
                    "policy": result.policy,
                }
            )
    return {"duration_s": duration_s, "repeats": repeats, **runs}


def _pure_python_search(t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
    """About 0.3 s of bytecode: holds the GIL all along (like the PSO's bookkeeping, only more so)."""
    x = 0
    for k in range(6_000_000):
        x += k * k % 7
    return {"y": x}


class _RecordingPacer(RealTime):
    """RealTime that keeps (t_ns, lateness_ns) of every instant."""

    def start(self) -> None:
        super().start()
        self.samples: list[tuple[int, int]] = []

    def wait_until(self, t_ns: int, record: bool = True) -> int:
        late = super().wait_until(t_ns, record)
        if record:
            self.samples.append((t_ns, late))
        return late


def _trigger_at_10_ms(t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
    return {"go": t_ns} if t_ns == 10 * MS else {}


def stall(offload: str) -> dict[str, Any]:
    """The 1 kHz loop's lateness while a GIL-holding search runs offloaded to ``offload``."""
    s = System()
    s.add(FunctionComponent("loop", _trigger_at_10_ms, rate_hz=1000, outputs=("go",)))
    s.add(
        FunctionComponent(
            "search",
            _pure_python_search,
            trigger="go",
            inputs=("go",),
            outputs=("y",),
            latency_ns=NS_PER_S,
            offload=offload,
        )
    )
    s.connect("loop.go", "search.go")
    pacer = _RecordingPacer(fifo_priority=FIFO_PRIORITY)
    result = Scheduler(s).run(1_100 * MS, pacer=pacer)
    samples = np.array(pacer.samples, dtype=np.int64)
    busy = samples[(samples[:, 0] >= 10 * MS) & (samples[:, 0] < 300 * MS), 1] / 1e3
    return {
        "lateness_us": {
            "p50": round(float(np.median(busy)), 1),
            "p99": round(float(np.percentile(busy, 99)), 1),
            "max": round(float(busy.max()), 1),
        },
        "instants_over_1ms": int((busy > 1000).sum()),
        "instants": int(busy.size),
        "loop_deadline_misses": result.overruns["loop"],
        "policy": result.policy,
    }


def start_costs(methods: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """Milliseconds to start a process worker and to its first result, per start method."""
    out = {}
    for method in methods:
        worker = ProcessWorker("bench", method)
        start = time.perf_counter()
        worker.start()
        started = time.perf_counter() - start
        worker.submit(0, functools.partial(np.zeros, 3))
        worker.result()
        first = time.perf_counter() - start
        worker.close()
        out[method] = {"start_ms": round(started * 1e3, 1), "first_result_ms": round(first * 1e3, 1)}
    return out


class _Stub(Component):
    """A component with another's declaration, returning its output defaults (the ports that feed a
    trigger only at 8 ms, like first contact)."""

    def __init__(self, like: Component, quiet: set[str]) -> None:
        super().__init__(
            like.name,
            rate_hz=like.rate_hz,
            trigger=like.trigger,
            inputs=like.input_defaults,
            outputs=like.output_defaults,
            priority=like.priority,
            latency_ns=like.latency_ns,
            batchable=like.batchable,
        )
        self.always = {p: v for p, v in like.output_defaults.items() if p not in quiet}
        self.once = dict(self.always) | {p: like.output_defaults[p] for p in quiet}

    def step(self, t_ns: int, inputs: dict[str, Any]) -> dict[str, Any]:
        return self.once if t_ns == 8 * MS else self.always

    def advance(self, t_from_ns: int, t_to_ns: int, ticks: int, inputs: dict[str, Any]) -> dict[str, Any]:
        return self.always


def engine_only(duration_s: float) -> dict[str, Any]:
    """The scheduler's own cost on valve-uvms-disturbed's system: stubs in place of the components."""
    system, _ = build_system(load_scenario("valve-uvms-disturbed"))
    comps = system.components
    quiet: dict[str, set[str]] = {}
    for conn in system.connections:
        if comps[conn.dest].trigger == conn.input:
            quiet.setdefault(conn.source, set()).add(conn.output)
    replica = System()
    for name, comp in comps.items():
        replica.add(_Stub(comp, quiet.get(name, set())))
        comp.close()
    for conn in system.connections:
        replica.connect(
            f"{conn.source}.{conn.output}",
            f"{conn.dest}.{conn.input}",
            delay_ns=conn.delay_ns,
            feedback=conn.feedback,
        )
    scheduler = Scheduler(replica, workers=False, observers=[lambda t, name, outputs: None])
    walls = []
    for _ in range(5):
        start = time.perf_counter()
        result = scheduler.run(round(duration_s * NS_PER_S))
        walls.append(time.perf_counter() - start)
    return {
        "instants": result.instants,
        "steps": sum(result.steps.values()),
        "wall_s": round(min(walls), 4),
        "us_per_instant": round(min(walls) / result.instants * 1e6, 2),
    }


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark's result (module docstring: the scenario with and without a worker, the stall of a
    paced loop, the real-time runs); ``quick``: one round of each, 3 s of the scenario and 1 s in real time,
    for a smoke test."""
    return {
        "name": "offload",
        "scenario": scenario_runs(quick, 1 if quick else 5),
        "stall": {"thread": stall("thread"), "process": stall("process")},
        "realtime": realtime_runs(quick, 1 if quick else 3),
        "start_ms": start_costs(("fork",) if quick else ("fork", "forkserver", "spawn")),
        "engine_us_per_instant": engine_only(1.0 if quick else 12.0),
    }
