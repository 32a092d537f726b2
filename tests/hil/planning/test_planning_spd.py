"""Batched Cholesky (hil.planning.spd) and the singularity screen built on it, against numpy's LAPACK."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hil.planning.ik import geometric_jacobian
from hil.planning.manipulability import directional_index, directional_index_screened, sigma_min_at_least
from hil.planning.optimize import build_problem
from hil.planning.pso import sample_ball
from hil.planning.spd import batched_cholesky, inverse_diagonal
from rig.arm.model import DEFAULT_TOOL


def random_spd(n, seed=0):
    J = np.random.default_rng(seed).standard_normal((n, 6, 6))
    return J @ np.swapaxes(J, -1, -2)


def test_cholesky_factor_and_inverse_diagonal_match_lapack():
    """L against numpy.linalg.cholesky, diag(A^-1) against numpy.linalg.inv, also with the axes reordered."""
    A = random_spd(200)
    L, positive = batched_cholesky(np.moveaxis(A, 0, -1))
    assert positive.all()
    L_ref = np.linalg.cholesky(A)
    for i in range(6):
        for j in range(i + 1):
            assert np.allclose(L[i][j], L_ref[:, i, j], rtol=1e-10, atol=1e-12)
    inv_diag = np.diagonal(np.linalg.inv(A), axis1=-2, axis2=-1)
    assert np.allclose(inverse_diagonal(L).T, inv_diag, rtol=1e-8)
    order = np.array([3, 0, 5, 1, 4, 2])
    L_perm, _ = batched_cholesky(np.moveaxis(A, 0, -1), order)
    assert np.allclose(inverse_diagonal(L_perm, 2).T, inv_diag[:, order[4:]], rtol=1e-8)


def test_positive_definiteness_flag_matches_the_smallest_eigenvalue():
    """A - s I is positive definite exactly where lambda_min(A) > s (numpy eigvalsh); shifts around the
    batch's median smallest eigenvalue give both outcomes."""
    A = random_spd(300, seed=1)
    lam_min = np.linalg.eigvalsh(A)[:, 0]
    shift = float(np.median(lam_min))
    shifted = A - shift * np.eye(6)
    _, positive = batched_cholesky(np.moveaxis(shifted, 0, -1))
    assert np.array_equal(positive, lam_min > shift)
    assert 0 < positive.sum() < len(A)
    with pytest.raises(ValueError, match="order"):
        batched_cholesky(np.moveaxis(A, 0, -1), np.array([0, 0, 1, 2, 3, 4]))


def test_screened_index_matches_the_index_and_an_svd_floor():
    """directional_index_screened = directional_index where sigma_min (numpy SVD) >= floor, else 0 (flagged);
    the floor is the median sigma_min of the sample, so both cases occur."""
    q = np.random.default_rng(2).uniform(-np.pi, np.pi, (400, 6))
    J = geometric_jacobian(q, DEFAULT_TOOL.tcp)
    R = Rotation.random(400, random_state=3).as_matrix()
    sigma_min = np.linalg.svd(J, compute_uv=False)[:, -1]
    floor = float(np.median(sigma_min))
    J_t, R_t = np.moveaxis(J, 0, -1).copy(), np.moveaxis(R, 0, -1).copy()
    weights = build_problem("valve").task.weights
    o, regular = directional_index_screened(J_t, R_t, weights, floor)
    assert np.array_equal(regular, sigma_min >= floor)
    assert np.array_equal(sigma_min_at_least(J_t, floor), regular)
    assert np.allclose(o[regular], directional_index(J[regular], R[regular], weights), rtol=1e-9)
    assert np.all(o[~regular] == 0.0)


def test_feasibility_only_path_agrees_with_the_full_evaluation():
    """BasePlacementProblem.feasible (no index) = evaluate().feasible on 2000 displacements in the ball."""
    problem = build_problem("valve")
    P = sample_ball(np.random.default_rng(4), 2000, np.zeros(3), 0.2)
    feasible = problem.feasible(P)
    assert np.array_equal(feasible, problem.evaluate(P).feasible)
    assert 0 < feasible.sum() < len(P)
