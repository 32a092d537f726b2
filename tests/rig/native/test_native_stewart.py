"""The Stewart platform's kinematics in the compiled core (rig.native.StewartKinematics, stewart_core.c).

References: the legs by numpy's norm of p + R P_i - B_i (an independent formula), bit for bit against the
Python float code the core mirrors (rig.stewart.geometry._compute_legs); the forward kinematics against the
pose its legs were made from, and against Newton's method written here on numpy (np.linalg.solve, LAPACK's
dgesv: the step the core's elimination replaced), which it must follow to round-off.
"""

import pickle

import numpy as np
import pytest
from pinocchio import exp3 as pin_exp3

from rig import vec3
from rig.native import FK_CONVERGED, FK_NOT_CONVERGED, FK_SINGULAR, StewartKinematics
from rig.stewart.geometry import (
    DEFAULT_GEOMETRY,
    ForwardKinematicsError,
    _compute_legs,
    forward_kinematics,
    forward_kinematics_floats,
    inverse_kinematics,
    pose_from_displacement,
)

G = DEFAULT_GEOMETRY


def _poses(n: int, seed: int = 3) -> list[tuple[vec3.V3, vec3.M3]]:
    rng = np.random.default_rng(seed)
    poses = [pose_from_displacement(G, rng.uniform(0.9 * G.pose_min, 0.9 * G.pose_max)) for _ in range(n)]
    return [vec3.pose_floats(pose) for pose in poses]


def _numpy_newton(lengths: np.ndarray, p: np.ndarray, R: np.ndarray, tol: float) -> tuple[np.ndarray, ...]:
    """geometry's Newton iteration before the core: legs, J, np.linalg.solve, p + dp, exp(dtheta) R."""
    P, B = G.platform_anchors, G.base_anchors
    for _ in range(30):
        arms = P @ R.T
        vectors = p + arms - B
        current = np.linalg.norm(vectors, axis=1)
        residual = lengths - current
        if np.max(np.abs(residual)) < tol:
            return p, R
        n = vectors / current[:, None]
        J = np.hstack([n, np.cross(arms, n)])
        step = np.linalg.solve(J, residual)
        p = p + step[:3]
        R = np.array(vec3.exp3(step[3:].tolist())).reshape(3, 3) @ R
    raise AssertionError("the numpy reference did not converge")


def test_legs_match_numpy_and_equal_the_python_float_code():
    core = StewartKinematics(G.platform_anchors, G.base_anchors)
    for p, R in _poses(20):
        arms, vectors, lengths = core.legs(p, R)
        Rm = np.array(R).reshape(3, 3)
        expected = np.linalg.norm(np.array(p) + G.platform_anchors @ Rm.T - G.base_anchors, axis=1)
        np.testing.assert_allclose(lengths, expected, rtol=0, atol=1e-15)
        python = _compute_legs(G._anchor_rows, p, R)  # the same operations: the same bits
        assert lengths == [length for _, _, length in python]
        assert arms == [c for arm, _, _ in python for c in arm]
        assert vectors == [c for _, leg, _ in python for c in leg]


def test_fk_recovers_the_pose_its_legs_came_from():
    core = StewartKinematics(G.platform_anchors, G.base_anchors)
    home = vec3.pose_floats(G.home_pose())
    for p, R in _poses(20):
        legs = inverse_kinematics(G, vec3.pose(p, R)).tolist()
        status, taken, worst, pose = core.forward_kinematics(legs, *home, 1e-12, 30)
        assert status == FK_CONVERGED and 1 <= taken <= 8 and worst < 1e-12
        np.testing.assert_allclose(pose[:3], p, atol=1e-11)
        np.testing.assert_allclose(pose[3:], R, atol=1e-11)


def test_fk_follows_numpy_newton_to_round_off_along_a_trajectory():
    # warm-started from the previous pose, as the simulated controller does every cycle
    t = np.arange(60) / 33.0
    displacements = 0.03 * np.column_stack(
        [np.sin(t), np.cos(2 * t), np.sin(3 * t), *([0.5 * np.sin(t)] * 3)]
    )
    p, R = vec3.pose_floats(G.home_pose())
    p_ref, R_ref = np.array(p), np.array(R).reshape(3, 3)
    for d in displacements:
        legs = inverse_kinematics(G, pose_from_displacement(G, d))
        p, R = forward_kinematics_floats(G, legs.tolist(), p, R, tol=1e-10)
        p_ref, R_ref = _numpy_newton(legs, p_ref, R_ref, 1e-10)
        np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.array(R).reshape(3, 3), R_ref, rtol=0, atol=1e-14)


def test_unreachable_lengths_do_not_converge():
    core = StewartKinematics(G.platform_anchors, G.base_anchors)
    home = vec3.pose_floats(G.home_pose())
    # |leg6 - leg5| is at most |B6 - B5| + |P6 - P5| < 0.8 m: 2.0 vs 0.3 m cannot be assembled
    legs = [0.3, 0.3, 0.3, 0.3, 0.3, 2.0]
    status, taken, worst, _ = core.forward_kinematics(legs, *home, 1e-12, 5)
    assert status == FK_NOT_CONVERGED and taken == 5 and worst > 1.0  # Newton runs away
    # a NaN length is never "below tol" (a NaN compares false: it must not pass for converged)
    status, _, worst, _ = core.forward_kinematics([0.3, 0.3, np.nan, 0.3, 0.3, 0.3], *home, 1e-12, 5)
    assert status == FK_NOT_CONVERGED and np.isnan(worst)
    with pytest.raises(ForwardKinematicsError, match="did not converge"):
        forward_kinematics(G, np.array(legs))


def test_a_singular_jacobian_is_reported_before_any_step():
    # every platform anchor at the platform origin: the rows' rotational part (R P_i) x n_i is exactly 0
    core = StewartKinematics(np.zeros((6, 3)), G.base_anchors)
    p, R = (0.0, 0.0, 0.3), (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    status, taken, _, pose = core.forward_kinematics([0.3] * 6, p, R, 1e-12, 30)
    assert status == FK_SINGULAR and taken == 0
    assert pose == [*p, *R]  # no step taken


def test_invalid_anchors_raise_and_a_geometry_pickles_without_its_core():
    with pytest.raises(ValueError, match="expected an array of shape"):
        StewartKinematics(np.zeros((5, 3)), G.base_anchors)
    with pytest.raises(ValueError, match="finite"):
        StewartKinematics(np.full((6, 3), np.nan), G.base_anchors)
    G.native_kinematics()
    copy = pickle.loads(pickle.dumps(G))
    legs = inverse_kinematics(G, pose_from_displacement(G, [0.01, 0, 0, 0, 0, 0.02])).tolist()
    start = vec3.pose_floats(G.home_pose())
    assert forward_kinematics_floats(copy, legs, *start) == forward_kinematics_floats(G, legs, *start)


class _SingularOnce:
    """The core's kinematics, reporting an exactly singular Jacobian (no step taken) at its first call."""

    def __init__(self, core: StewartKinematics) -> None:
        self.core, self.calls, self.starts = core, 0, []

    def forward_kinematics(self, lengths, p, R, tol, max_iterations):
        self.calls += 1
        self.starts.append((np.array(p), np.array(R).reshape(3, 3)))
        if self.calls == 1:
            return FK_SINGULAR, 0, float("inf"), [*p, *R]
        return self.core.forward_kinematics(lengths, p, R, tol, max_iterations)


def test_a_singular_step_is_taken_by_least_squares_and_the_core_goes_on(monkeypatch):
    """forward_kinematics_floats' fallback: where the core stops at a singular Jacobian, one numpy
    least-squares step is taken from that pose and the core resumes; the pose reached is the one the legs
    came from (to the tolerance), as without the singularity."""
    p_true, R_true = _poses(1, seed=8)[0]
    legs = inverse_kinematics(G, vec3.pose(p_true, R_true)).tolist()
    stub = _SingularOnce(G.native_kinematics())
    monkeypatch.setattr(type(G), "native_kinematics", lambda self: stub)
    p0, R0 = vec3.pose_floats(G.home_pose())
    p, R = forward_kinematics_floats(G, legs, p0, R0)
    assert stub.calls >= 2  # the fallback ran, then the core again
    # the core resumed from home plus the least-squares step, computed here with numpy from the legs' geometry
    P, B, Rh, ph = G.platform_anchors, G.base_anchors, np.array(R0).reshape(3, 3), np.array(p0)
    arms = P @ Rh.T
    vectors = ph + arms - B
    current = np.linalg.norm(vectors, axis=1)
    n = vectors / current[:, None]
    step = np.linalg.lstsq(np.hstack([n, np.cross(arms, n)]), np.array(legs) - current, rcond=None)[0]
    np.testing.assert_allclose(stub.starts[1][0], ph + step[:3], atol=1e-14)
    np.testing.assert_allclose(stub.starts[1][1], pin_exp3(step[3:]) @ Rh, atol=1e-14)
    np.testing.assert_allclose(p, p_true, atol=1e-11)
    np.testing.assert_allclose(R, R_true, atol=1e-11)
