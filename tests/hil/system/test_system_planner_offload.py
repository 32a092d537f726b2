"""The planner off the control loop: its PSO runs in a worker process started with the run, and the plan
delivered at contact + latency is, to the bit, what optimize_base gives when called directly."""

from __future__ import annotations

import multiprocessing

import numpy as np
import pytest

from hil.engine import FunctionComponent, Scheduler, System
from hil.planning.manipulability import DirectionalWeights
from hil.planning.optimize import build_problem, optimize_base
from hil.planning.pso import PsoParams
from hil.planning.robust import DisturbanceEnvelope
from hil.system.components import PlannerComponent
from tests.offload_parts import Probe, contact_once

MS = 1_000_000
PSO = PsoParams(n_pop=12, l_max=6)  # small: the test is about where it runs, not how well it searches
WEIGHTS = DirectionalWeights(f_w=1.0, v_w=1.0)
ENVELOPE = DisturbanceEnvelope(np.array([0.01, 0.0, 0.02]))
R_WORLD_BASE = np.diag([-1.0, -1.0, 1.0])  # the mount turns the arm base by pi about z
SEED = 3


def planner_run(workers: bool, envelope: DisturbanceEnvelope | None) -> tuple[Probe, object]:
    s = System()
    s.add(FunctionComponent("contact", contact_once, rate_hz=125, outputs=("contact",)))
    planner = s.add(PlannerComponent("valve", 3, 0.15, PSO, SEED, R_WORLD_BASE, 50 * MS, WEIGHTS, envelope))
    assert planner.offload == "process"
    probe = s.add(Probe("probe", 1000, port="plan"))
    s.connect("contact.contact", "planner.contact")
    s.connect("planner.plan", "probe.plan")
    result = Scheduler(s, workers=workers).run(80 * MS)
    return probe, result


@pytest.mark.parametrize("envelope", [None, ENVELOPE])
def test_the_offloaded_plan_is_optimize_base_s_to_the_bit(envelope):
    """Contact at 8 ms, latency 50 ms: the plan is held from 58 ms on; its offset and o_total equal those
    of optimize_base called here with the same configuration (bit for bit), and so does the inline run."""
    probe, result = planner_run(True, envelope)
    seen = dict(probe.seen)
    assert seen[57 * MS] is None and seen[58 * MS] is not None
    plan = seen[58 * MS]
    direct = optimize_base("valve", 3, 0.15, SEED, PSO, build_problem("valve", weights=WEIGHTS), envelope)
    assert plan.result.best_offset_m == direct.best_offset_m  # lists of floats: exact equality
    assert plan.result.o_total == direct.o_total and plan.result.o_total_fixed == direct.o_total_fixed
    assert plan.result.evaluations == direct.evaluations
    assert np.array_equal(plan.offset_world, R_WORLD_BASE @ np.asarray(direct.best_offset_m))
    assert result.steps["planner"] == 1 and multiprocessing.active_children() == []

    inline, _ = planner_run(False, envelope)
    plan_inline = dict(inline.seen)[58 * MS]
    assert plan_inline.result.best_offset_m == plan.result.best_offset_m
    assert plan_inline.result.o_total == plan.result.o_total
    assert all((a is None) == (b is None) for (_, a), (_, b) in zip(inline.seen, probe.seen, strict=True))


def test_a_run_with_the_planner_offloaded_logs_what_the_synchronous_run_logs(tmp_path):
    """A short valve-uvms-disturbed whose plan arrives inside the run (contact at 8 ms, latency 0.2 s):
    with the PSO in its worker process, every log payload (every channel but the wall-clock
    /engine/timing) and every metric equal those of the run with the search inline
    (``run_scenario(workers=False)``: ``Scheduler(workers=False)``, the synchronous reference)."""
    from hil.log import iter_messages
    from hil.scenario import load_scenario
    from hil.system.run import run_scenario

    overrides = {"duration_s": 0.6, "optimise.l_max": 5, "optimise.latency_s": 0.2}
    runs = []
    for workers in (True, False):
        log = tmp_path / f"workers_{workers}.mcap"
        scenario = load_scenario("valve-uvms-disturbed", overrides)
        result = run_scenario(scenario, log_path=log, workers=workers)
        payloads = [
            (m.topic, m.log_time_ns, repr(m.data)) for m in iter_messages(log) if m.topic != "/engine/timing"
        ]
        runs.append((result, payloads))
    (offloaded, offloaded_log), (inline, inline_log) = runs
    (plan_event,) = [e for e in offloaded.metrics["events"] if e["text"].startswith("optimiser")]
    assert plan_event["t_s"] == 0.208  # contact at 8 ms + 0.2 s
    assert len(offloaded_log) > 400 and offloaded_log == inline_log
    assert offloaded.metrics == inline.metrics
    assert offloaded.engine["steps"] == inline.engine["steps"]
    assert inline.engine["timing"]["planner"]["step_us"] is not None  # it ran, in the loop
    assert offloaded.engine["offload_wait_s"]["planner"] >= 0.0
    assert multiprocessing.active_children() == []
