"""The arm tick's closed-form prediction (BaseMotionFilter.predict_position) against filterpy's predict and
against the filter's own estimate."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from hil.estimation.kalman import BaseMotionFilter, BaseMotionFilterParams

TICK_NS = 8_000_000
FRAME_NS = 33_333_333
EPS = np.finfo(float).eps


def _random_filter(rng: np.random.Generator, frames: int) -> BaseMotionFilter:
    """A filter after ``frames`` random camera frames, each fused 50 ms late at the arm tick after it."""
    kf = BaseMotionFilter(BaseMotionFilterParams(gate_probability=1.0))
    kf.reset(0, rng.normal(0.0, 0.02, 6))
    t = 0
    for k in range(frames):
        capture = (k + 1) * FRAME_NS + int(rng.integers(0, 1_000_000))
        t = max(t, (capture + 50_000_000) // TICK_NS * TICK_NS + TICK_NS)
        kf.predict(t)
        assert kf.update(capture, rng.normal(0.0, 0.02, 6))
    return kf


def test_predict_position_is_filterpys_predicted_mean():
    # The reference: filterpy's KalmanFilter.predict (x = F x) from the filter's newest posterior over the
    # interval to each tick, with the filter's own F and Q. The closed form p + dt v differs from F x by the
    # rounding of a matrix product at most: 2 eps (|p| + dt |v|) (observed: equal to the bit with numpy's
    # OpenBLAS, whose product adds the exact zero and unit terms of F without changing the sum).
    rng = np.random.default_rng(11)
    exact = 0
    for _ in range(40):
        kf = _random_filter(rng, int(rng.integers(0, 8)))
        newest = kf._posteriors[-1]
        t = max(kf._t_ns, newest.t_ns) + int(rng.integers(0, 30)) * TICK_NS + int(rng.integers(0, 2)) * 1_000
        position = kf.predict_position(t)
        ref = KalmanFilter(dim_x=12, dim_z=6)
        ref.x, ref.P = newest.x.copy(), newest.P.copy()
        if t > newest.t_ns:
            ref.F, ref.Q = kf.transition(t - newest.t_ns)
            ref.predict()
        expected = ref.x[:6, 0]
        dt = (t - newest.t_ns) * 1e-9
        scale = np.abs(newest.x[:6, 0]) + dt * np.abs(newest.x[6:, 0])
        assert np.all(np.abs(np.array(position) - expected) <= 2 * EPS * scale)
        exact += position == expected.tolist()
    assert exact > 0  # not only vacuously within the bound


def test_predict_position_equals_the_estimate_to_the_bit():
    # Two filters fed the same frames: one asked predict_position at every tick, the other predict (the
    # estimate object, numpy's x[:6] + dt x[6:]); the positions are the same floats, also across the updates.
    rng = np.random.default_rng(12)
    params = BaseMotionFilterParams()
    a, b = BaseMotionFilter(params), BaseMotionFilter(params)
    start = rng.normal(0.0, 0.01, 6)
    a.reset(0, start)
    b.reset(0, start)
    frames = {(k + 1) * FRAME_NS: rng.normal(0.0, 0.005, 6) for k in range(40)}
    pending = sorted((capture + 50_000_000, capture) for capture in frames)
    for k in range(1, 200):
        t = k * TICK_NS
        while pending and pending[0][0] <= t:
            _, capture = pending.pop(0)
            assert a.update(capture, frames[capture]) == b.update(capture, frames[capture])
        position = a.predict_position(t)
        assert isinstance(position, list) and all(type(v) is float for v in position)
        assert position == b.predict(t).position.tolist()
    assert a.accepted == b.accepted >= 30 and a.rejected_outlier == b.rejected_outlier  # the gate as well


def test_predict_position_keeps_the_filter_s_time_rules():
    # as predict: not before the filter's time (ValueError), and it becomes the filter's time, so that a
    # frame captured more than history_s before it is stale (history 0.1 s at 312 ms: 207 ms is stale)
    kf = BaseMotionFilter(BaseMotionFilterParams(history_s=0.1))
    for k in range(1, 40):
        kf.predict_position(k * TICK_NS)
    with pytest.raises(ValueError, match="before the filter's time"):
        kf.predict_position(38 * TICK_NS)
    assert not kf.update(207_000_000, np.zeros(6)) and kf.rejected_stale == 1
    assert kf.update(213_000_000, np.zeros(6))
    # a frame captured after the filter's time advances it: there (dt = 0) the prediction is the posterior's
    # mean itself, a copy the caller may change
    z = np.array([0.01, -0.02, 0.003, 0.001, -0.002, 0.0005])
    assert kf.update(320_000_000, z)
    position = kf.predict_position(320_000_000)
    assert position == kf._posteriors[-1].x[:6, 0].tolist() == kf.predict(320_000_000).position.tolist()
    position[0] = 1.0
    assert kf.predict_position(320_000_000)[0] != 1.0
