"""Benchmark: a full 3-D base-placement optimisation (valve task, Table 1 settings) against pyswarms.

Ours: ``optimize_base`` (constrained PSO of Algorithm 1: start inside the sphere, feasible-only bests).
pyswarms 1.3.0 ``GlobalBestPSO`` has no constraint handling, so it gets the same objective through the
penalty of eq. (12) (sphere g(p) of eq. (11) and the task's reachability), the sphere's bounding cube as
bounds, the same omega, eps1 = c1, eps2 = c2, swarm size, velocity clamp, seeds and evaluation budget. Both
optimise the same prebuilt problem; wall times are per full optimisation (time.perf_counter_ns), median and
p99 over the runs (ours: every seed twice; pyswarms: every seed once); ``cpu_s`` is the process CPU time of
the same runs (what one idle core would take on a loaded machine). ``ours_tightened`` is the planner of the
disturbed scenario (valve-uvms-disturbed): the same search tightened by the paper's disturbance envelope
(A = 0.02 m per axis, hil.planning.robust). ``ours_tightened_numpy`` is that search on the numpy path
(``BasePlacementProblem(native=False)``) beside the compiled candidate evaluation (hil.planning.native,
``native``: whether it is in use), with ``same_plan``: whether both give the same plan to the bit.
``load_average`` is os.getloadavg() before and after.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import tempfile
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from hil.planning.optimize import DEFAULT_RADIUS, build_problem, optimize_base, placement_objective
from hil.planning.placement import BasePlacementProblem
from hil.planning.pso import TABLE1_PSO, PsoParams, penalized_cost, sphere_constraint
from hil.planning.robust import DisturbanceEnvelope

SEEDS = (0, 1, 2, 3, 4)
REPEATS = 2  # runs of ours per seed (its runs are short: more samples for the p99)
PAPER_ENVELOPE = DisturbanceEnvelope(np.full(3, 0.02))


@contextlib.contextmanager
def _pyswarms_logging_off() -> Iterator[None]:
    """pyswarms' Reporter configures the root logger and opens ./report.log at import and per optimiser unless
    LOG_CFG names a logging config: give it an empty one for the duration."""
    previous = os.environ.get("LOG_CFG")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "pyswarms-logging.yaml")
        with open(path, "w", encoding="utf-8") as f:
            f.write("version: 1\ndisable_existing_loggers: false\n")
        os.environ["LOG_CFG"] = path
        try:
            yield
        finally:
            if previous is None:
                os.environ.pop("LOG_CFG", None)
            else:
                os.environ["LOG_CFG"] = previous


def _pyswarms_run(problem: Any, seed: int, iters: int, radius: float) -> tuple[float, float, float, bool]:
    """(wall s, CPU s, o_total at pyswarms' best, whether that best is feasible) of one GlobalBestPSO run;
    o_total is reported as 0.0 when the best is infeasible (outside the sphere or the task unreachable)."""
    with _pyswarms_logging_off():
        from pyswarms.single import GlobalBestPSO

    params = TABLE1_PSO
    evaluate = placement_objective(problem, 3)
    center = np.zeros(3)

    def cost(P: np.ndarray) -> np.ndarray:
        f, c = evaluate(P)
        c_all = np.column_stack([sphere_constraint(P, center, radius), c])
        return penalized_cost(f, c_all, params.beta1, params.beta2)

    v_max = params.v_max * radius
    np.random.seed(seed)  # pyswarms draws from numpy's global generator
    with _pyswarms_logging_off():
        start, cpu_start = time.perf_counter_ns(), time.process_time_ns()
        optimizer = GlobalBestPSO(
            n_particles=params.n_pop,
            dimensions=3,
            options={"c1": params.eps1, "c2": params.eps2, "w": params.omega},
            bounds=(center - radius, center + radius),
            velocity_clamp=(-v_max, v_max),
        )
        _, best = optimizer.optimize(cost, iters=iters, verbose=False)
        wall = (time.perf_counter_ns() - start) * 1e-9
        cpu = (time.process_time_ns() - cpu_start) * 1e-9
    ev = problem.evaluate(np.asarray(best)[None, :])
    feasible = bool(ev.feasible[0] and sphere_constraint(np.asarray(best), center, radius) <= 0.0)
    return wall, cpu, float(ev.o_total[0]) if feasible else 0.0, feasible


def _summary(values: list[float]) -> dict[str, float]:
    return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99))}


def _timed_ours(
    problem: Any, seed: int, params: PsoParams, radius: float, envelope: Any
) -> tuple[Any, float, float]:
    start, cpu_start = time.perf_counter_ns(), time.process_time_ns()
    result = optimize_base("valve", 3, radius, seed, params=params, problem=problem, envelope=envelope)
    return result, (time.perf_counter_ns() - start) * 1e-9, (time.process_time_ns() - cpu_start) * 1e-9


def run(quick: bool = False) -> dict[str, Any]:
    """Wall and CPU time (median, p99) and o_total of ours, of ours tightened for the paper's disturbance,
    and of pyswarms on the 3-D valve problem."""
    logging.getLogger("pyswarms").setLevel(logging.WARNING)  # its per-run INFO lines
    load_before = os.getloadavg()
    seeds = SEEDS[:1] if quick else SEEDS
    repeats = 1 if quick else REPEATS
    params = PsoParams(l_max=10) if quick else TABLE1_PSO
    radius = DEFAULT_RADIUS
    build_start = time.perf_counter_ns()
    problem = build_problem("valve")
    build_s = (time.perf_counter_ns() - build_start) * 1e-9
    numpy_problem = BasePlacementProblem(
        problem.task, problem.q_contact, problem.tcp, problem.q_min, problem.q_max, native=False
    )
    optimize_base("valve", 3, radius, 0, params=PsoParams(l_max=2), problem=problem)  # warm-up

    ours_wall, ours_cpu, ours_o, ours_evals, ours_candidates = [], [], [], [], []
    tight_wall, tight_cpu, tight_o, tight_confirmations = [], [], [], []
    numpy_wall, numpy_cpu, same_plan = [], [], []
    theirs_cpu, theirs_evals = [], []
    theirs_wall, theirs_o, theirs_feasible = [], [], []
    for seed in seeds:
        for _ in range(repeats):
            result, wall, cpu = _timed_ours(problem, seed, params, radius, None)
            ours_wall.append(wall)
            ours_cpu.append(cpu)
        ours_o.append(result.o_total)
        ours_evals.append(result.evaluations)
        ours_candidates.append(result.pso.candidates)
        tight, wall, cpu = _timed_ours(problem, seed, params, radius, PAPER_ENVELOPE)
        tight_wall.append(wall)
        tight_cpu.append(cpu)
        tight_o.append(tight.o_total)
        tight_confirmations.append(tight.pso.confirmations)
        reference, wall, cpu = _timed_ours(numpy_problem, seed, params, radius, PAPER_ENVELOPE)
        numpy_wall.append(wall)
        numpy_cpu.append(cpu)
        same_plan.append(
            reference.best_offset_m == tight.best_offset_m
            and reference.o_total == tight.o_total
            and reference.pso.history == tight.pso.history
        )
        # Same budget of candidate positions (pyswarms evaluates the whole swarm once per iteration; ours
        # skips the candidates outside the ball, which is why its evaluation count is lower).
        iters = math.ceil(result.pso.candidates / params.n_pop)
        wall, cpu, o_total, feasible = _pyswarms_run(problem, seed, iters, radius)
        theirs_wall.append(wall)
        theirs_cpu.append(cpu)
        theirs_o.append(o_total)
        theirs_feasible.append(feasible)
        theirs_evals.append(iters * params.n_pop)

    wall_ours, cpu_ours = _summary(ours_wall), _summary(ours_cpu)
    wall_theirs, cpu_theirs = _summary(theirs_wall), _summary(theirs_cpu)
    wall_tight, cpu_tight = _summary(tight_wall), _summary(tight_cpu)
    wall_numpy, cpu_numpy = _summary(numpy_wall), _summary(numpy_cpu)
    return {
        "name": "optimize",
        "ours": {
            "wall_s": wall_ours["median"],
            "o_total": float(np.median(ours_o)),
            "wall_p99_s": wall_ours["p99"],
            "cpu_s": cpu_ours["median"],
            "cpu_p99_s": cpu_ours["p99"],
        },
        "pyswarms": {
            "wall_s": wall_theirs["median"],
            "o_total": float(np.median(theirs_o)),
            "wall_p99_s": wall_theirs["p99"],
            "cpu_s": cpu_theirs["median"],
            "cpu_p99_s": cpu_theirs["p99"],
        },
        "ours_tightened": {
            "wall_s": wall_tight["median"],
            "o_total": float(np.median(tight_o)),
            "wall_p99_s": wall_tight["p99"],
            "cpu_s": cpu_tight["median"],
            "cpu_p99_s": cpu_tight["p99"],
            "envelope_m": [float(a) for a in PAPER_ENVELOPE.amplitude_m],
            "confirmations": tight_confirmations,
        },
        "ours_tightened_numpy": {
            "wall_s": wall_numpy["median"],
            "wall_p99_s": wall_numpy["p99"],
            "cpu_s": cpu_numpy["median"],
            "cpu_p99_s": cpu_numpy["p99"],
            "native": problem.native,
            "same_plan": all(same_plan),
        },
        "cpu_s": {"ours": cpu_ours["median"], "pyswarms": cpu_theirs["median"]},
        "task": "valve",
        "dims": 3,
        "radius_m": radius,
        "seeds": list(seeds),
        "repeats": repeats,
        "l_max": params.l_max,
        "n_pop": params.n_pop,
        "o_total_fixed": float(result.o_total_fixed),
        "problem_build_s": build_s,
        "load_average": {"before": list(load_before), "after": list(os.getloadavg())},
        "ours_per_seed": {
            "wall_s": ours_wall,
            "o_total": ours_o,
            "evaluations": ours_evals,
            "candidates": ours_candidates,
        },
        "pyswarms_per_seed": {
            "wall_s": theirs_wall,
            "o_total": theirs_o,
            "feasible": theirs_feasible,
            "evaluations": theirs_evals,
        },
    }
