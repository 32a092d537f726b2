"""`hil bench parallel`: what a parallel engine could give ``valve-uvms-disturbed`` on this machine's cores.

The scenario's 12 s (quick: 2 s) are run once as fast as possible with every step recorded
(hil.engine.critical_path; the planner's search inline, so that it is timed), and the run's dependency
graph is weighed with the measured step durations: the total work, the critical path (any number of
cores, free communication: no schedule of these steps is faster), the two-core bound and a greedy
two-core schedule with the communication latency between two Python processes measured here (one way,
a multiprocessing pipe, median of round trips / 2), with and without the engine's per-step dispatch
(the same run, sequential and not recorded, run first: ``rtf_sequential`` and ``wall_s``, the named
baseline; its wall time less its steps, per step). Each bound is also given as the real-time factor it
would reach.
"""

from __future__ import annotations

import multiprocessing
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from hil.engine import Scheduler
from hil.engine.critical_path import analyse, recording
from hil.scenario import load_scenario
from hil.system.build import build_system

SCENARIO = "valve-uvms-disturbed"
PING_PONGS = 2000


def _echo(conn: Connection) -> None:
    while (msg := conn.recv_bytes()) != b"":
        conn.send_bytes(msg)


def pipe_latency_us(round_trips: int = PING_PONGS) -> dict[str, float]:
    """One-way latency of a 64-byte message between two processes over a multiprocessing pipe: half of
    each round trip, median and p99 (us)."""
    here, there = multiprocessing.get_context("fork").Pipe()
    child = multiprocessing.get_context("fork").Process(target=_echo, args=(there,), daemon=True)
    child.start()
    try:
        payload = bytes(64)
        trips = np.empty(round_trips, dtype=np.int64)
        clock = time.perf_counter_ns
        for k in range(round_trips):
            start = clock()
            here.send_bytes(payload)
            here.recv_bytes()
            trips[k] = clock() - start
    finally:
        here.send_bytes(b"")
        child.join(5)
        if child.is_alive():
            child.kill()
    half = trips / 2e3
    return {"p50": round(float(np.median(half)), 2), "p99": round(float(np.percentile(half, 99)), 2)}


def _run(scenario: Any, record: bool) -> tuple[Any, Any, float, list[Any]]:
    """One run of ``scenario``'s system as fast as possible, its work inline (the planner's search is then
    timed in the loop): the system, the result, the wall time and (``record``) the steps."""
    system, _handles = build_system(scenario)
    if not record:
        wall0 = time.perf_counter()
        result = Scheduler(system, workers=False).run(scenario.duration_ns)
        return system, result, time.perf_counter() - wall0, []
    with recording(system) as records:
        scheduler = Scheduler(system, workers=False)
        wall0 = time.perf_counter()
        result = scheduler.run(scenario.duration_ns)
        wall = time.perf_counter() - wall0
    return system, result, wall, records


def run(quick: bool = False) -> dict[str, Any]:
    scenario = load_scenario(SCENARIO, {"duration_s": 2.0} if quick else None)
    # the named baseline: the same run, sequential, not recorded; its wall time less its steps (the engine's
    # own timing) is the engine's dispatch, per step of the recorded run (the same steps)
    _, plain, plain_wall, _ = _run(scenario, record=False)
    system, result, _, records = _run(scenario, record=True)
    steps_s = sum(c.count * c.step_us["mean"] / 1e6 for c in plain.timing if c.step_us)
    overhead_ns = max(round((plain_wall - steps_s) * 1e9 / max(len(records), 1)), 0)
    latency = pipe_latency_us()
    comm = (0.0, latency["p50"])
    bare = analyse(system, records, comm)
    dispatched = analyse(system, records, comm, overhead_ns)
    sim_s = result.sim_time_s

    def rtf(seconds: float) -> float:
        return round(sim_s / seconds, 2) if seconds > 0 else float("inf")

    return {
        "name": "parallel",
        "scenario": f"{SCENARIO}, {sim_s:g} s",
        "rtf_sequential": rtf(plain_wall),
        "wall_s": round(plain_wall, 4),
        "engine_overhead_us_per_step": round(overhead_ns / 1e3, 2),
        "pipe_latency_us": latency,
        "steps_only": bare.to_dict(),
        "with_dispatch": dispatched.to_dict(),
        "rtf_bound": {
            "critical_path": rtf(bare.critical_path_s),
            "two_cores": rtf(bare.two_core_bound_s),
            "two_cores_greedy_with_dispatch_and_pipe": rtf(dispatched.two_core_greedy_s[comm[1]]),
        },
    }
