"""Constrained particle swarm optimisation (paper Algorithm 1, eq. (10)-(12)), vectorised over particles.

The search region is the ball g(p) <= 0 of eq. (11) around the position at first contact; further constraints
(the arm's reachability along the task) come from the problem. Constraint handling follows the paper:
particles start inside the feasible region, personal and global bests remember feasible solutions only, and
the penalised cost of eq. (12) ranks particles. Velocities are clamped to [-v_max, v_max] per dimension.

A problem is a callable ``evaluate(P) -> (f, c)`` for positions P (n, d): costs f (n,) (inf allowed) and
constraint values c (n, k), feasible where every c <= 0 (the amount of violation is max(c, 0)).
``with_constraints`` builds one from an objective and constraint callables. A constraint too expensive to
evaluate on every candidate can be passed as ``confirm``: Algorithm 1 tests feasibility only where a candidate
would replace its personal best, so it is checked only there (and on the initial particles).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]
BoolVec = NDArray[np.bool_]
Problem = Callable[[Vec], tuple[Vec, Vec]]


@dataclass(frozen=True)
class PsoParams:
    """PSO settings; defaults from the paper's Table 1 (l_max, omega, eps1, eps2, n_pop).

    v_max: velocity clamp per dimension in units of the sphere radius (Table 1 gives none; 0.5 r).
    beta1, beta2: eq. (12)'s penalty factors for the count and the amount of violated constraints (the paper
    gives no values; they only have to lift any infeasible cost above every feasible one).
    cost_target: stop as soon as the global best feasible cost is <= this (the paper's "defined cost value").
    ftol, ftol_iter: stop when the best cost improved by less than ftol (relative) over ftol_iter iterations.
    init_attempts: rounds of re-drawing initial particles that violate a problem constraint.
    """

    n_pop: int = 50
    l_max: int = 100
    omega: float = 0.5
    eps1: float = 2.0
    eps2: float = 2.0
    v_max: float = 0.5
    beta1: float = 1.0
    beta2: float = 10.0
    cost_target: float | None = None
    ftol: float | None = None
    ftol_iter: int = 10
    init_attempts: int = 10

    def __post_init__(self) -> None:
        for name in ("n_pop", "l_max", "ftol_iter"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.init_attempts < 0:
            raise ValueError(f"init_attempts must be >= 0, got {self.init_attempts!r}")
        for name in ("omega", "eps1", "eps2", "beta1", "beta2"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not (np.isfinite(self.v_max) and self.v_max > 0.0):
            raise ValueError(f"v_max must be positive, got {self.v_max!r}")


TABLE1_PSO = PsoParams()
"""The paper's Table 1 settings."""


@dataclass
class PsoResult:
    """The search's outcome. best_* is the global best feasible solution (NaN/inf if none was found)."""

    best_position: Vec
    best_cost: float
    feasible: bool
    pbest_positions: Vec  # (n_pop, d), NaN rows for particles that never found a feasible point
    pbest_costs: Vec  # (n_pop,), inf for those
    evaluations: int  # calls of the problem per candidate (candidates outside the ball are not evaluated)
    candidates: int  # positions generated: n_pop per iteration plus the initial draws
    iterations: int
    history: list[float] = field(default_factory=list)  # global best cost after each iteration
    confirmations: int = 0  # candidates checked by ``confirm`` (0 without it)


def sphere_constraint(P: Vec, center: Vec, radius: float) -> Vec:
    """g(p) = ||p - p0||^2 - r^2, feasible where <= 0 (paper eq. (11)); P (..., d) -> (...,)."""
    d = np.asarray(P, dtype=float) - np.asarray(center, dtype=float)
    return np.sum(d * d, axis=-1) - radius**2


def penalized_cost(f: Vec, c: Vec, beta1: float, beta2: float) -> Vec:
    """F = f if feasible, else f + beta1 * (number violated) + beta2 * (sum of violations) (paper eq. (12)).

    f (n,), c (n, k) constraint values (violated where > 0). NaN costs count as inf.
    """
    f = np.where(np.isnan(f), np.inf, np.asarray(f, dtype=float))
    violation = np.clip(np.asarray(c, dtype=float), 0.0, None)
    count = np.sum(violation > 0.0, axis=-1)
    return f + beta1 * count + beta2 * np.sum(violation, axis=-1)


def velocity_update(
    V: Vec,
    P: Vec,
    pbest: Vec,
    gbest: Vec,
    r1: Vec,
    r2: Vec,
    params: PsoParams,
    v_max: float,
) -> Vec:
    """Paper eq. (10): v <- omega v + eps1 r1 (p_pbest - p) + eps2 r2 (p_gbest - p), per particle and
    dimension, then clamped to [-v_max, v_max] (v_max in the units of P; PsoParams.v_max is per radius).

    V, P, pbest, r1, r2: (n, d); gbest: (d,) or (n, d). The position update p <- p + v is the caller's.
    """
    V = params.omega * V + params.eps1 * r1 * (pbest - P) + params.eps2 * r2 * (gbest - P)
    return np.clip(V, -v_max, v_max)


def with_constraints(
    objective: Callable[[Vec], Vec], constraints: Callable[[Vec], Vec] | None = None
) -> Problem:
    """A problem from an objective f(P) -> (n,) and optional constraints c(P) -> (n, k) (feasible: c <= 0)."""

    def evaluate(P: Vec) -> tuple[Vec, Vec]:
        f = np.asarray(objective(P), dtype=float)
        c = np.zeros((len(P), 0)) if constraints is None else np.asarray(constraints(P), dtype=float)
        return f, c.reshape(len(P), -1)

    return evaluate


def sample_ball(rng: np.random.Generator, n: int, center: Vec, radius: float) -> Vec:
    """n points uniform in the ball of ``radius`` around ``center`` (d = len(center))."""
    d = len(center)
    direction = rng.standard_normal((n, d))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    r = radius * rng.random(n) ** (1.0 / d)
    return np.asarray(center) + direction * r[:, None]


def constrained_pso(
    problem: Problem,
    center: Vec,
    radius: float,
    params: PsoParams = TABLE1_PSO,
    rng: np.random.Generator | int | None = None,
    confirm: Callable[[Vec], BoolVec] | None = None,
) -> PsoResult:
    """Minimise a problem over the ball of eq. (11) with the constrained PSO of Algorithm 1.

    ``confirm(P) -> (n,) bool``: a further constraint, checked only on candidates that are feasible for the
    problem and would replace their personal best (the only place Algorithm 1 needs feasibility), and on
    the initial particles (which must start feasible). A candidate it rejects is treated as infeasible.

    Velocity update of eq. (10) (:func:`velocity_update`), r1, r2 ~ U[0, 1] per particle and dimension;
    then p = p + v. A particle with no feasible personal best yet is pulled by the
    social term only; before any feasible point is known, the social attractor is the particle with the lowest
    penalised cost (eq. (12)). Particles that leave the ball are not evaluated (they cannot become bests).
    """
    center = np.asarray(center, dtype=float)
    if center.ndim != 1 or len(center) < 1 or not np.all(np.isfinite(center)):
        raise ValueError(f"center must be a finite 1-D array, got {center!r}")
    if not (np.isfinite(radius) and radius > 0.0):
        raise ValueError(f"radius must be positive, got {radius!r}")
    rng = np.random.default_rng(rng)
    n, d = params.n_pop, len(center)
    v_max = params.v_max * radius

    evaluations = 0

    def evaluate(P: Vec) -> tuple[Vec, Vec, Vec]:
        """(f where feasible else inf, F of eq. (12), feasible). Outside the ball the problem is not run:
        such a particle can never become a best (Algorithm 1), so its cost is inf."""
        nonlocal evaluations
        g = sphere_constraint(P, center, radius)
        inside = g <= 0.0
        f = np.full(len(P), np.inf)
        F = np.full(len(P), np.inf)
        feasible = np.zeros(len(P), dtype=bool)
        if np.any(inside):
            f_in, c_in = problem(P[inside])
            evaluations += int(inside.sum())
            c_all = np.column_stack([g[inside], c_in])
            ok = np.all(c_all <= 0.0, axis=-1) & np.isfinite(f_in)
            f[inside] = np.where(ok, f_in, np.inf)
            F[inside] = penalized_cost(f_in, c_all, params.beta1, params.beta2)
            feasible[inside] = ok
        return f, F, feasible

    # Initialisation inside the ball; particles violating the problem's constraints are re-drawn.
    P = sample_ball(rng, n, center, radius)
    confirmations = 0

    def confirmed(P: Vec, feasible: BoolVec) -> BoolVec:
        """feasible, and where it is, also accepted by ``confirm``."""
        nonlocal confirmations
        if confirm is None or not np.any(feasible):
            return feasible
        idx = np.flatnonzero(feasible)
        confirmations += len(idx)
        out = feasible.copy()
        out[idx] = np.asarray(confirm(P[idx]), dtype=bool)
        return out

    f, F, feasible = evaluate(P)
    feasible = confirmed(P, feasible)
    candidates = n
    for _ in range(params.init_attempts):
        redraw = ~feasible
        if not np.any(redraw):
            break
        P[redraw] = sample_ball(rng, int(redraw.sum()), center, radius)
        f[redraw], F[redraw], feasible[redraw] = evaluate(P[redraw])
        feasible[redraw] = confirmed(P[redraw], feasible[redraw])
        candidates += int(redraw.sum())
    f = np.where(feasible, f, np.inf)
    V = rng.uniform(-v_max, v_max, (n, d))

    pbest = np.where(feasible[:, None], P, np.nan)
    pbest_cost = f.copy()  # inf where infeasible
    history: list[float] = []
    iterations = 0
    for iterations in range(1, params.l_max + 1):  # noqa: B007 (the count is reported)
        g = int(np.argmin(pbest_cost))
        if np.isfinite(pbest_cost[g]):
            gbest = pbest[g]
        else:  # no feasible point yet: the least penalised particle, or the ball's centre
            k = int(np.argmin(F))
            gbest = P[k] if np.isfinite(F[k]) else center
        cognitive_target = np.where(np.isnan(pbest), P, pbest)
        r1, r2 = rng.random((n, d)), rng.random((n, d))
        V = velocity_update(V, P, cognitive_target, gbest, r1, r2, params, v_max)
        P = P + V
        f, F, feasible = evaluate(P)
        candidates += n
        improved = confirmed(P, feasible & (f < pbest_cost))
        pbest[improved] = P[improved]
        pbest_cost[improved] = f[improved]
        best = float(np.min(pbest_cost))
        history.append(best)
        if params.cost_target is not None and best <= params.cost_target:
            break
        if params.ftol is not None and len(history) > params.ftol_iter:
            old = history[-1 - params.ftol_iter]
            if np.isfinite(old) and old - best <= params.ftol * abs(old):
                break

    g = int(np.argmin(pbest_cost))
    found = bool(np.isfinite(pbest_cost[g]))
    return PsoResult(
        best_position=pbest[g].copy() if found else np.full(d, np.nan),
        best_cost=float(pbest_cost[g]),
        feasible=found,
        pbest_positions=pbest,
        pbest_costs=pbest_cost,
        evaluations=evaluations,
        candidates=candidates,
        iterations=iterations,
        history=history,
        confirmations=confirmations,
    )
