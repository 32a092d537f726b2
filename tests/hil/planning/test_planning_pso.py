"""Constrained PSO of Algorithm 1, eq. (10)-(12) (hil.planning.pso), on test functions with known optima."""

import numpy as np
import pytest
from scipy.optimize import minimize

from hil.planning.pso import (
    PsoParams,
    constrained_pso,
    penalized_cost,
    sample_ball,
    sphere_constraint,
    velocity_update,
    with_constraints,
)


def quadratic(target):
    target = np.asarray(target, dtype=float)
    return lambda P: np.sum((P - target) ** 2, axis=-1)


def test_interior_optimum():
    """Minimum of ||p - a||^2 with a inside the sphere is a itself, cost 0."""
    center, a = np.array([0.1, -0.2, 0.3]), np.array([0.15, -0.25, 0.32])
    res = constrained_pso(with_constraints(quadratic(a)), center, 0.2, rng=0)
    assert res.feasible
    assert np.allclose(res.best_position, a, atol=1e-4)


def test_unconstrained_optimum_outside_the_sphere():
    """a outside the sphere: the constrained minimum is the sphere point nearest a, c + r (a - c)/|a - c|,
    with cost (|a - c| - r)^2 (geometry)."""
    center, radius, a = np.zeros(3), 0.5, np.array([1.0, 1.0, 0.5])
    res = constrained_pso(with_constraints(quadratic(a)), center, radius, rng=1)
    expected = radius * a / np.linalg.norm(a)
    assert np.allclose(res.best_position, expected, atol=2e-3)
    assert res.best_cost == pytest.approx((np.linalg.norm(a) - radius) ** 2, abs=1e-4)
    assert sphere_constraint(res.best_position, center, radius) <= 0.0


def test_linear_objective_optimum_on_the_boundary():
    """f = w . p has no unconstrained minimum; on the ball: c - r w/|w|, f = w.c - r |w| (Cauchy-Schwarz)."""
    center, radius, w = np.array([1.0, 2.0]), 0.3, np.array([3.0, -4.0])
    res = constrained_pso(with_constraints(lambda P: P @ w), center, radius, rng=2)
    assert np.allclose(res.best_position, center - radius * w / 5.0, atol=2e-3)
    assert res.best_cost == pytest.approx(center @ w - radius * 5.0, abs=1e-4)


def test_rosenbrock_outside_the_sphere_matches_slsqp():
    """Rosenbrock (unconstrained minimum (1, 1) outside the r = 0.5 ball at 0): the constrained minimum from
    scipy's SLSQP with the same constraint, best of several starts."""

    def rosen(P):
        P = np.atleast_2d(P)
        return (1 - P[:, 0]) ** 2 + 100 * (P[:, 1] - P[:, 0] ** 2) ** 2

    radius = 0.5
    starts = [np.array(s) for s in ([0.0, 0.0], [0.3, 0.3], [-0.3, 0.2], [0.4, -0.1])]
    cons = {"type": "ineq", "fun": lambda p: radius**2 - p @ p}
    best = min(
        (minimize(lambda p: rosen(p)[0], s, constraints=[cons], method="SLSQP", tol=1e-12) for s in starts),
        key=lambda r: r.fun,
    )
    res = constrained_pso(with_constraints(rosen), np.zeros(2), radius, rng=3)
    assert res.best_cost == pytest.approx(best.fun, rel=1e-3)
    assert np.allclose(res.best_position, best.x, atol=5e-3)


def test_extra_constraint_callable():
    """min ||p||^2 subject to p_x >= 0.2 (c = 0.2 - p_x <= 0) in the unit ball: p = (0.2, 0, 0), f = 0.04."""
    problem = with_constraints(quadratic(np.zeros(3)), lambda P: 0.2 - P[:, :1])
    res = constrained_pso(problem, np.zeros(3), 1.0, rng=4)
    assert np.allclose(res.best_position, [0.2, 0.0, 0.0], atol=2e-3)
    assert res.best_position[0] >= 0.2


def test_bests_remember_feasible_solutions_only():
    """Every personal best satisfies g(p) <= 0 and the extra constraint (infeasible points cost less)."""
    problem = with_constraints(lambda P: P[:, 0], lambda P: 0.1 - P[:, 1:2])  # push x down, need y >= 0.1
    res = constrained_pso(problem, np.zeros(2), 1.0, PsoParams(l_max=30), rng=5)
    found = np.all(np.isfinite(res.pbest_positions), axis=-1)
    assert found.any()
    P = res.pbest_positions[found]
    assert np.all(sphere_constraint(P, np.zeros(2), 1.0) <= 0.0)
    assert np.all(P[:, 1] >= 0.1)
    assert np.allclose(res.pbest_costs[found], P[:, 0])


def test_seeded_runs_are_reproducible():
    problem = with_constraints(quadratic([0.3, 0.1]))
    a = constrained_pso(problem, np.zeros(2), 0.5, PsoParams(l_max=20), rng=7)
    b = constrained_pso(problem, np.zeros(2), 0.5, PsoParams(l_max=20), rng=7)
    c = constrained_pso(problem, np.zeros(2), 0.5, PsoParams(l_max=20), rng=8)
    assert np.array_equal(a.best_position, b.best_position) and a.history == b.history
    assert not np.array_equal(a.pbest_positions, c.pbest_positions)


def test_stopping_on_cost_target_and_tolerance():
    problem = with_constraints(quadratic([0.1, 0.1]))
    res = constrained_pso(problem, np.zeros(2), 0.5, PsoParams(cost_target=1e-3), rng=0)
    assert res.iterations < 100 and res.best_cost <= 1e-3
    assert res.candidates == 50 + 50 * res.iterations
    assert 50 <= res.evaluations <= res.candidates
    res = constrained_pso(problem, np.zeros(2), 0.5, PsoParams(ftol=1e-9, ftol_iter=5), rng=0)
    assert res.iterations < 100
    hist = res.history
    assert hist[-6] - hist[-1] <= 1e-9 * abs(hist[-6])


def test_infeasible_everywhere_reports_no_solution():
    problem = with_constraints(quadratic([0.0, 0.0]), lambda P: np.ones((len(P), 1)))
    res = constrained_pso(problem, np.zeros(2), 0.5, PsoParams(l_max=5, init_attempts=2), rng=0)
    assert not res.feasible and np.isinf(res.best_cost) and np.all(np.isnan(res.best_position))


def test_penalty_of_eq12_by_hand():
    """F = f + beta1 * (count violated) + beta2 * (sum of violations): 1 + 2*2 + 10*(0.5+0.25) = 12.5."""
    f = np.array([1.0, 1.0])
    c = np.array([[0.5, 0.25, -1.0], [-0.1, 0.0, -2.0]])
    assert np.allclose(penalized_cost(f, c, 2.0, 10.0), [12.5, 1.0])


def test_velocity_update_of_eq10_by_hand():
    """omega = 0.5, eps1 = eps2 = 2 (Table 1). Particle 0: v = 0.5*0.2 + 2*0.5*(1 - 0) + 2*0.25*(2 - 0)
    = 0.1 + 1 + 1 = 2.1, clamped to v_max = 1.5; particle 1: 0.5*(-0.4) + 2*1*(0 - 1) + 2*0*(2 - 1) = -2.2,
    clamped to -1.5; its second axis 0.5*0.1 + 0 + 2*0.5*(0.5 - 0.25) = 0.3 (r1 = 0 there)."""
    V = np.array([[0.2, 0.0], [-0.4, 0.1]])
    P = np.array([[0.0, 0.0], [1.0, 0.25]])
    pbest = np.array([[1.0, 0.0], [0.0, 0.25]])
    gbest = np.array([2.0, 0.5])
    r1 = np.array([[0.5, 0.0], [1.0, 0.0]])
    r2 = np.array([[0.25, 0.0], [0.0, 0.5]])
    out = velocity_update(V, P, pbest, gbest, r1, r2, PsoParams(), v_max=1.5)
    np.testing.assert_allclose(out, [[1.5, 0.0], [-1.5, 0.3]], rtol=1e-15, atol=1e-15)


def test_ball_samples_are_inside_and_fill_it():
    P = sample_ball(np.random.default_rng(0), 20000, np.array([1.0, 0.0, -1.0]), 0.3)
    r = np.linalg.norm(P - [1.0, 0.0, -1.0], axis=-1)
    assert r.max() <= 0.3
    # uniform in a 3-ball: P(r <= r0) = (r0/R)^3, so half the samples lie within 0.3 * 0.5^(1/3)
    assert np.mean(r <= 0.3 * 0.5 ** (1 / 3)) == pytest.approx(0.5, abs=0.02)


def test_bad_parameters_raise():
    with pytest.raises(ValueError, match="n_pop"):
        PsoParams(n_pop=0)
    with pytest.raises(ValueError, match="v_max"):
        PsoParams(v_max=0.0)
    with pytest.raises(ValueError, match="radius"):
        constrained_pso(with_constraints(quadratic([0.0])), np.zeros(1), -1.0)


def test_confirm_constraint_moves_the_optimum_to_its_boundary():
    """min ||p - a||^2 with a = (0.3, 0, 0) inside the ball, and a confirm-only constraint x <= 0.1: the
    optimum is (0.1, 0, 0) with cost 0.04 (projection onto the half-space, by hand). confirm runs only on
    candidates that would become personal bests, and every personal best satisfies it."""
    a = np.array([0.3, 0.0, 0.0])
    checked = []

    def confirm(P):
        checked.append(len(P))
        return P[:, 0] <= 0.1

    res = constrained_pso(with_constraints(quadratic(a)), np.zeros(3), 0.5, rng=3, confirm=confirm)
    assert np.allclose(res.best_position, [0.1, 0.0, 0.0], atol=2e-3)
    assert res.best_cost == pytest.approx(0.04, abs=1e-3)
    assert res.confirmations == sum(checked) < res.evaluations
    found = np.all(np.isfinite(res.pbest_positions), axis=-1)
    assert np.all(res.pbest_positions[found, 0] <= 0.1)


def test_confirm_that_accepts_everything_changes_nothing():
    """The same seed with a confirm that accepts every candidate gives the same search as without one."""
    problem = with_constraints(quadratic([0.2, -0.1, 0.05]))
    plain = constrained_pso(problem, np.zeros(3), 0.4, rng=5)
    confirmed = constrained_pso(problem, np.zeros(3), 0.4, rng=5, confirm=lambda P: np.ones(len(P), bool))
    assert np.array_equal(plain.best_position, confirmed.best_position)
    assert plain.history == confirmed.history and confirmed.confirmations > 0
