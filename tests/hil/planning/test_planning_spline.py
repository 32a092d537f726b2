"""The vehicle's two-piece quartic path (hil.planning.spline)."""

import numpy as np
import pytest

from hil.planning.spline import QuarticSplinePath, quartic_profile


def test_boundary_conditions():
    """s(0) = 0, s(1) = 1, s' = s'' = 0 at both ends; s(1/2) = 1/2 by symmetry."""
    s, ds, dds = quartic_profile(np.array([0.0, 0.5, 1.0]))
    assert np.allclose(s, [0.0, 0.5, 1.0])
    assert np.allclose(ds[[0, 2]], 0.0) and np.allclose(dds, 0.0)


def test_profile_derivatives_match_finite_differences_and_are_continuous_at_the_join():
    tau = np.linspace(0.01, 0.99, 99)
    h = 1e-6
    s, ds, dds = quartic_profile(tau)
    assert np.allclose(ds, (quartic_profile(tau + h)[0] - quartic_profile(tau - h)[0]) / (2 * h), atol=1e-6)
    assert np.allclose(dds, (quartic_profile(tau + h)[1] - quartic_profile(tau - h)[1]) / (2 * h), atol=1e-5)
    left, right = quartic_profile(np.array([0.5 - 1e-9])), quartic_profile(np.array([0.5 + 1e-9]))
    for a, b in zip(left, right, strict=True):
        assert a[0] == pytest.approx(b[0], abs=1e-7)
    # Each piece is a quartic: the fifth finite difference of a piece vanishes.
    u = np.linspace(0.0, 0.5, 6)
    assert abs(np.diff(quartic_profile(u)[0], 5)[0]) < 1e-12


def test_duration_respects_speed_and_acceleration_limits():
    """Peak speed 2 D / T and peak acceleration 6 D / T^2 (analytic) equal the binding limit."""
    start, goal = np.array([0.0, 0.0, 0.0]), np.array([0.06, -0.08, 0.0])  # D = 0.1 m
    path = QuarticSplinePath(start, goal, speed_limit=0.05)
    assert path.duration == pytest.approx(2 * 0.1 / 0.05)
    t = np.linspace(0.0, path.duration, 2001)
    p, v, a = path.sample(t)
    assert np.allclose(p[0], start) and np.allclose(p[-1], goal)
    assert np.allclose(v[[0, -1]], 0.0) and np.allclose(a[[0, -1]], 0.0)
    assert np.max(np.linalg.norm(v, axis=-1)) == pytest.approx(0.05, rel=1e-6)
    slow = QuarticSplinePath(start, goal, speed_limit=1.0, acceleration_limit=0.01)
    assert slow.duration == pytest.approx(np.sqrt(6 * 0.1 / 0.01))
    _, _, a = slow.sample(np.linspace(0.0, slow.duration, 4001))
    assert np.max(np.linalg.norm(a, axis=-1)) == pytest.approx(0.01, rel=1e-4)


def test_holds_outside_the_time_range_and_zero_length():
    path = QuarticSplinePath(np.zeros(2), np.ones(2), speed_limit=1.0)
    p, v, a = path.sample(np.array([-1.0, path.duration + 1.0]))
    assert np.allclose(p, [[0.0, 0.0], [1.0, 1.0]]) and np.allclose(v, 0.0) and np.allclose(a, 0.0)
    still = QuarticSplinePath(np.ones(3), np.ones(3), speed_limit=1.0)
    assert still.duration == 0.0 and np.allclose(still.position(0.3), 1.0)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="speed_limit"):
        QuarticSplinePath(np.zeros(3), np.ones(3), speed_limit=0.0)
    with pytest.raises(ValueError, match="acceleration_limit"):
        QuarticSplinePath(np.zeros(3), np.ones(3), speed_limit=1.0, acceleration_limit=-1.0)
    with pytest.raises(ValueError, match="finite"):
        QuarticSplinePath(np.zeros(3), np.array([np.nan, 0.0, 0.0]), speed_limit=1.0)


def test_the_scalar_progress_is_the_vectorised_profile_to_the_bit():
    """quartic_progress (floats, a 125 Hz tick's path) against quartic_profile (numpy) on the same taus,
    compared bit for bit: random taus across both pieces and outside [0, 1] (clipped), and the joins."""
    from hil.planning.spline import quartic_progress

    rng = np.random.default_rng(3)
    tau = np.r_[rng.uniform(-0.5, 1.5, 20_000), 0.0, 0.25, 0.5, np.nextafter(0.5, 1.0), 0.75, 1.0]
    expected = quartic_profile(tau)[0]
    got = np.array([quartic_progress(t) for t in tau.tolist()])
    np.testing.assert_array_equal(got, expected)
    assert np.isnan(quartic_progress(float("nan")))  # as np.clip and the comparisons propagate it


def test_position_at_one_time_is_the_sampled_position_to_the_bit():
    rng = np.random.default_rng(4)
    path = QuarticSplinePath(np.array([0.3, -0.2, 1.1]), np.array([0.19, -0.17, 1.13]), 0.05, 0.02)
    times = np.r_[rng.uniform(-1.0, path.duration + 1.0, 2000), 0.0, path.duration / 2, path.duration]
    for t in times.tolist():
        np.testing.assert_array_equal(path.position(t), path.sample(np.array([t]))[0][0])
    still = QuarticSplinePath(np.ones(3), np.ones(3), speed_limit=1.0)
    np.testing.assert_array_equal(still.position(0.3), still.sample(np.array([0.3]))[0][0])
