"""The base-motion Kalman filter: latency handling; the paper's disturbance from a delayed camera."""

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from scipy.stats import chi2

from hil.estimation.kalman import BaseMotionFilter, BaseMotionFilterParams, chi2_quantile
from hil.frames import Pose
from rig.camera import CameraRig, FastCamera, RenderedCamera
from tests.camera_filter import FRAME_NS, TICK_NS, filtered_ticks


def paper_disturbance(t: float) -> np.ndarray:
    """Paper §3.2: p_i(t) = A sin(2 pi t / T_i + psi_i), A = 0.02 m, T = (3, 2.25, 4.5) s,
    psi = (pi/2, 0, pi)."""
    return 0.02 * np.sin(2 * np.pi * t / np.array([3.0, 2.25, 4.5]) + np.array([np.pi / 2, 0.0, np.pi]))


def test_transition_matches_filterpy_white_noise_model():
    # Q of one axis is filterpy's continuous white-noise acceleration model; F is constant velocity.
    kf = BaseMotionFilter(BaseMotionFilterParams(accel_psd_linear=0.3))
    F, Q = kf.transition(TICK_NS)
    dt = TICK_NS * 1e-9
    np.testing.assert_allclose(Q[np.ix_([0, 6], [0, 6])], Q_continuous_white_noise(2, dt, 0.3), rtol=1e-12)
    np.testing.assert_allclose(F[0, 6], dt)
    np.testing.assert_allclose(F[:6, :6], np.eye(6))


def test_one_update_equals_the_textbook_equations():
    # x+ = x + K (z - H x), K = P H^T (H P H^T + R)^-1, computed here with plain numpy.
    params = BaseMotionFilterParams()
    kf = BaseMotionFilter(params)
    kf.reset(0)
    P0 = kf.estimate.covariance
    z = np.array([0.01, -0.02, 0.005, 0.001, 0.0, -0.002])
    assert kf.update(0, z)
    H = np.hstack([np.eye(6), np.zeros((6, 6))])
    R = np.diag([params.meas_std_linear**2] * 3 + [params.meas_std_angular**2] * 3)
    K = P0 @ H.T @ np.linalg.inv(H @ P0 @ H.T + R)
    np.testing.assert_allclose(kf.estimate.position, (K @ z)[:6], rtol=1e-10)


def test_late_and_out_of_order_measurements_equal_on_time_ones():
    # The filter fed each measurement 50-90 ms late and out of order ends in the same state as the filter
    # fed each at its capture time (the re-run from the capture time is exact for this linear model).
    rng = np.random.default_rng(0)
    captures = [k * FRAME_NS + 1_000_000 for k in range(12)]
    values = {t: rng.normal(0, 0.01, 6) for t in captures}
    ungated = BaseMotionFilterParams(gate_probability=1.0)  # random values: the gate is tested elsewhere
    on_time, late = BaseMotionFilter(ungated), BaseMotionFilter(ungated)
    arrival = {t: t + int(rng.uniform(50e6, 90e6)) for t in captures}
    for k in range(1, 60):
        t = k * TICK_NS
        for tc in captures:
            if t - TICK_NS < tc <= t:
                on_time.predict(tc)
                assert on_time.update(tc, values[tc])
        on_time.predict(t)
        late.predict(t)
        for tc in sorted(captures, key=lambda c: -arrival[c]):  # reverse order within a tick
            if t - TICK_NS < arrival[tc] <= t:
                assert late.update(tc, values[tc])
    np.testing.assert_allclose(late.estimate.position, on_time.estimate.position, atol=1e-12)
    np.testing.assert_allclose(late.estimate.covariance, on_time.estimate.covariance, atol=1e-15)


def test_filter_equals_filterpy_stepped_tick_by_tick():
    # The reference is filterpy's KalmanFilter itself, predicted at every 125 Hz tick with the model's F and
    # Q and updated at each capture time (on time): the filter, which predicts from its newest posterior
    # over whole intervals and gets the measurements 50-70 ms late, gives the same estimate at every tick.
    from filterpy.kalman import KalmanFilter

    params = BaseMotionFilterParams(gate_probability=1.0)
    kf = BaseMotionFilter(params)
    ref = KalmanFilter(dim_x=12, dim_z=6)
    ref.x = np.zeros((12, 1))
    ref.P = np.diag([params.initial_std_position**2] * 6 + [params.initial_std_velocity**2] * 6)
    ref.H = np.hstack([np.eye(6), np.zeros((6, 6))])
    ref.R = np.diag([params.meas_std_linear**2] * 3 + [params.meas_std_angular**2] * 3)
    rng = np.random.default_rng(3)
    captures = {k * FRAME_NS + 500_000: rng.normal(0, 0.01, 6) for k in range(20)}
    pending = sorted((t + 50_000_000 + k * 2_000_000, t) for k, t in enumerate(captures) if k % 3)
    last_arrival = max(arrival for arrival, _ in pending)
    t_ref = 0
    for k in range(1, 130):
        t = k * TICK_NS
        for tc in sorted(captures):  # the reference: on time, tick by tick
            if t - TICK_NS < tc <= t:
                F, Q = kf.transition(tc - t_ref)
                ref.predict(F=F, Q=Q)
                ref.update(captures[tc].reshape(6, 1))
                t_ref = tc
        F, Q = kf.transition(t - t_ref)
        ref.predict(F=F, Q=Q)
        t_ref = t
        for arrival, tc in pending:  # the filter: the same measurements late (every third one on time)
            if t - TICK_NS < arrival <= t:
                assert kf.update(tc, captures[tc])
        for tc in captures:
            if t - TICK_NS < tc <= t and (tc - 500_000) // FRAME_NS % 3 == 0:
                assert kf.update(tc, captures[tc])
        estimate = kf.predict(t)
        if t >= last_arrival:  # every measurement in: both filters have seen the same ones
            np.testing.assert_allclose(estimate.position, ref.x[:6, 0], atol=1e-12)
            np.testing.assert_allclose(estimate.velocity, ref.x[6:, 0], atol=1e-12)
            np.testing.assert_allclose(estimate.covariance, ref.P, atol=1e-15)


def test_history_edge_after_pruning():
    # history 0.1 s, filter at tick 39 (312 ms): the horizon is 212 ms, so a frame captured at 213 ms (99 ms
    # old) is fused and one at 207 ms (105 ms old) is stale.
    kf = BaseMotionFilter(BaseMotionFilterParams(history_s=0.1))
    for k in range(1, 40):
        kf.predict(k * TICK_NS)
    assert not kf.update(207_000_000, np.zeros(6)) and kf.rejected_stale == 1
    assert kf.update(213_000_000, np.zeros(6)) and kf.accepted == 1


def test_stale_invalid_and_outlier_measurements_are_rejected():
    kf = BaseMotionFilter(BaseMotionFilterParams(history_s=0.1))
    for k in range(1, 40):
        kf.predict(k * TICK_NS)
    assert not kf.update(0, np.zeros(6)) and kf.rejected_stale == 1  # 0.31 s old, history 0.1 s
    assert not kf.update(30 * TICK_NS, np.full(6, np.nan)) and kf.rejected_invalid == 1
    for k in range(30, 39):
        assert kf.update(k * TICK_NS, np.zeros(6))
    before = kf.estimate.position.copy()
    assert not kf.update(38 * TICK_NS, np.r_[0.5, np.zeros(5)])  # a 0.5 m jump: far outside the gate
    assert kf.rejected_outlier == 1
    np.testing.assert_array_equal(kf.estimate.position, before)
    with pytest.raises(ValueError, match="before"):
        kf.predict(0)
    with pytest.raises(ValueError, match="history_s"):
        BaseMotionFilterParams(history_s=0.0)


@pytest.mark.parametrize(("camera_type", "duration_s"), [(FastCamera, 6.0), (RenderedCamera, 2.0)])
def test_filter_beats_the_held_delayed_camera_on_the_paper_disturbance(camera_type, duration_s):
    # The camera (30 Hz, 50 ms latency; fast: noise model, rendered: image -> detector) watches the
    # platform moved by the paper's disturbance; at every 125 Hz tick we compare the KF estimate and the
    # latest available raw measurement (held) with the true displacement. Expected: the KF's RMS error is
    # smaller on every axis. R is the fast camera's noise model in both cases (conservative for rendered).
    rig = CameraRig()

    def truth(t_ns: int) -> Pose:
        return rig.platform_nominal @ Pose(paper_disturbance(t_ns * 1e-9))

    camera = camera_type(truth, rig, seed=7)
    R = FastCamera(truth, rig).measurement_covariance()
    kf = BaseMotionFilter(BaseMotionFilterParams(measurement_covariance=R))
    held = np.zeros(3)
    errors_kf, errors_held = [], []
    for t, estimate, fused in filtered_ticks(camera, kf, duration_s):
        if fused:
            held = fused[-1].displacement_vector()[:3]
        if t >= 500_000_000:  # after the start-up transient
            truth = paper_disturbance(t * 1e-9)
            errors_kf.append(estimate.position[:3] - truth)
            errors_held.append(held - truth)
    rms_kf = np.sqrt(np.mean(np.square(errors_kf), axis=0))
    rms_held = np.sqrt(np.mean(np.square(errors_held), axis=0))
    assert np.all(rms_kf < rms_held), (rms_kf, rms_held)
    assert np.linalg.norm(rms_kf) < 0.7 * np.linalg.norm(rms_held)
    assert kf.accepted >= 25 * duration_s and kf.rejected_outlier == 0  # ~29 frames/s arrive in time


def _random_spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    B = rng.normal(size=(n, n + 3)) * scale * rng.uniform(0.05, 1.0, size=(n, 1))
    return B @ B.T + np.diag(rng.uniform(1e-3, 1e-1, n)) * scale**2


def test_predict_and_update_are_filterpys_to_the_bit_on_random_inputs():
    # The reference is filterpy's KalmanFilter itself (its predict, and its update with H = [I, 0] and its
    # default inverse np.linalg.inv) on random states: random x, SPD covariances P, R and the model's F, Q
    # over random intervals; the filter's predict and update_position must give the same floats.
    from filterpy.kalman import KalmanFilter

    from hil.estimation.kalman import predict, update_position

    rng = np.random.default_rng(8)
    kf = BaseMotionFilter()
    H = np.hstack([np.eye(6), np.zeros((6, 6))])
    for trial in range(300):
        x = rng.normal(0.0, 0.05, (12, 1))
        P = _random_spd(rng, 12, 10.0 ** rng.uniform(-4, 0))
        full_R = _random_spd(rng, 6, 10.0 ** rng.uniform(-4, -1))
        R = full_R if trial % 2 else np.diag(rng.uniform(1e-7, 1e-3, 6))
        F, Q = kf.transition(int(rng.integers(1, 200_000_000)))
        ref = KalmanFilter(dim_x=12, dim_z=6)
        ref.x, ref.P, ref.F, ref.Q, ref.H, ref.R = x, P, F, Q, H, R
        ref.predict()
        xp, Pp = predict(x, P, F, Q)
        assert xp.tolist() == ref.x.tolist() and Pp.tolist() == ref.P.tolist()
        z = xp[:6, 0] + rng.normal(0.0, 0.01, 6)
        ref.update(z.reshape(6, 1))
        y = (z - xp[:6, 0]).reshape(6, 1)
        xu, Pu = update_position(xp, Pp, y, Pp[:6, :6] + R, R)
        assert xu.tolist() == ref.x.tolist() and Pu.tolist() == ref.P.tolist()


def test_the_filter_is_filterpys_filter_to_the_bit_on_time_and_late():
    # filterpy's KalmanFilter stepped from frame to frame (predict over the interval, update) against the
    # filter fed the same random frames, with the camera's full R: on time, the posterior at each frame is
    # the same floats (the estimate at the capture time is the posterior); late (each frame fused one frame
    # after the next, by the replay), the same floats once both have seen the same frames.
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(9)
    params = BaseMotionFilterParams(measurement_covariance=_random_spd(rng, 6, 1e-3), gate_probability=1.0)
    on_time, late = BaseMotionFilter(params), BaseMotionFilter(params)
    ref = KalmanFilter(dim_x=12, dim_z=6)
    ref.x = np.zeros((12, 1))
    ref.P = np.diag([params.initial_std_position**2] * 6 + [params.initial_std_velocity**2] * 6)
    ref.H, ref.R = np.hstack([np.eye(6), np.zeros((6, 6))]), params.measurement_covariance
    captures = [(k + 1) * FRAME_NS + int(rng.integers(0, 2_000_000)) for k in range(60)]
    frames = [rng.normal(0.0, 0.003, 6) for _ in captures]
    t_ref = 0
    for k, (t, z) in enumerate(zip(captures, frames, strict=True)):
        ref.F, ref.Q = on_time.transition(t - t_ref)
        ref.predict()
        ref.update(z.reshape(6, 1))
        t_ref = t
        assert on_time.update(t, z)
        estimate = on_time.predict(t)
        assert estimate.position.tolist() == ref.x[:6, 0].tolist()
        assert estimate.velocity.tolist() == ref.x[6:, 0].tolist()
        assert estimate.covariance.tolist() == ref.P.tolist()
        if k % 2:  # the pair swapped: the later frame first, the earlier one replayed under it
            assert late.update(t, z) and late.update(captures[k - 1], frames[k - 1])
            assert late.predict(t).covariance.tolist() == ref.P.tolist()
            assert late.estimate.position.tolist() == ref.x[:6, 0].tolist()
    assert on_time.accepted == late.accepted == 60


def test_the_gesv_inverse_is_numpys_inverse_to_the_bit():
    # The filter's inverse of S (LAPACK gesv against the identity, without np.linalg.inv's Python checks)
    # against np.linalg.inv (filterpy's default) on random SPD matrices.
    from hil.estimation.kalman import _inverse

    rng = np.random.default_rng(10)
    for _ in range(200):
        B = rng.normal(size=(6, 9)) * rng.uniform(1e-4, 1.0, size=(6, 1))
        S = B @ B.T + np.diag(rng.uniform(1e-8, 1e-2, 6))
        assert _inverse(S).tolist() == np.linalg.inv(S).tolist()
    with pytest.raises(np.linalg.LinAlgError):
        _inverse(np.zeros((6, 6)))


def test_chi2_quantile_is_scipy_stats_chi2_ppf_to_the_bit():
    """The gate's threshold without scipy.stats: equal to chi2.ppf on 2000 random probabilities and the
    filter's default (0.9999, 6 axes: 27.856341236... from the chi-square table's 27.856)."""
    probabilities = [*np.random.default_rng(7).uniform(0.0, 1.0, 2000).tolist(), 0.9999, 0.5, 1e-12]
    for dof in (1, 3, 6):
        for p in probabilities:
            assert chi2_quantile(p, dof) == chi2.ppf(p, dof), (p, dof)
    assert abs(chi2_quantile(0.9999, 6) - 27.856) < 1e-3
