"""The process noise matched to a declared sinusoidal disturbance (hil.estimation.tuning): the closed-form
steady-state error against a simulation of BaseMotionFilter itself, and the optimum it selects."""

import numpy as np
import pytest

from hil.estimation.kalman import BaseMotionFilter, BaseMotionFilterParams
from hil.estimation.tuning import matched_accel_psd, measurement_ages, sinusoid_tracking_mse

TICK_HZ = 125.0
FRAME_HZ = 25.0  # 5 ticks a frame: captures fall on ticks (the ages are then exactly measurement_ages')
LATENCY_S = 0.048  # 6 ticks
SIGMA = 1.0e-3
AMPLITUDE, PERIOD = 0.02, 2.25


def simulate_filter_rms(q: float, amplitude: float, noise_scale: float, seconds: float, seed: int) -> float:
    """RMS error of BaseMotionFilter's x estimate at the 125 Hz ticks for x(t) = amplitude sin(2 pi t / T)
    measured at FRAME_HZ with noise noise_scale * SIGMA (the filter's R is SIGMA^2 regardless), delivered
    LATENCY_S after capture; the first 3 s (start-up transient) are left out."""
    rng = np.random.default_rng(seed)
    sigma = np.full(6, SIGMA)
    kf = BaseMotionFilter(
        BaseMotionFilterParams(
            accel_psd_linear=q,
            measurement_covariance=np.diag(sigma**2),
            initial_std_position=SIGMA,
            initial_std_velocity=amplitude * 2 * np.pi / PERIOD + 1e-3,
            gate_probability=1.0,
        )
    )
    tick_ns, frame_every, delay_ticks = 8_000_000, 5, 6
    w = 2 * np.pi / PERIOD
    pending: list[tuple[int, np.ndarray]] = []
    errors = []
    for k in range(round(seconds * TICK_HZ) + 1):
        t_ns = k * tick_ns
        if k % frame_every == 0 and k > 0:  # a capture at the reset instant has no snapshot before it
            z = np.zeros(6)
            z[0] = amplitude * np.sin(w * t_ns * 1e-9)
            pending.append((t_ns, z + noise_scale * SIGMA * rng.standard_normal(6)))
        while pending and pending[0][0] + delay_ticks * tick_ns <= t_ns:
            t_c, z = pending.pop(0)
            assert kf.update(t_c, z)
        x = kf.predict(t_ns).position[0]
        if t_ns >= 3_000_000_000:
            errors.append(x - amplitude * np.sin(w * t_ns * 1e-9))
    return float(np.sqrt(np.mean(np.square(errors))))


def test_ages_at_commensurate_ticks():
    # frames every 5 ticks, 6 ticks of latency: a tick sees a frame 6, 7, 8, 9 or 10 ticks old (by hand)
    ages = np.sort(measurement_ages(FRAME_HZ, LATENCY_S, TICK_HZ))
    assert np.allclose(np.unique(np.round(ages * TICK_HZ, 6)), [6, 7, 8, 9, 10])
    assert len(ages) == 125


@pytest.mark.parametrize("q", [3e-4, 2e-3, 2e-2])
def test_lag_part_equals_the_simulated_filter_without_noise(q):
    # The filter's R says SIGMA, the measurements are exact: the whole error is the sinusoid's lag part,
    # deterministic, so the simulation (15 s, after a 3 s transient) must agree to a few per cent.
    _, lag = sinusoid_tracking_mse(q, SIGMA, FRAME_HZ, LATENCY_S, AMPLITUDE, PERIOD, TICK_HZ)
    rms = simulate_filter_rms(q, AMPLITUDE, 0.0, 15.0, seed=0)
    assert rms == pytest.approx(np.sqrt(lag), rel=0.03)


@pytest.mark.parametrize("q", [3e-4, 2e-2])
def test_noise_part_equals_the_simulated_filter_at_rest(q):
    # At rest the error is the camera noise's through the filter: the simulated RMS over 60 s (about 1500
    # frames, errors correlated over a few frames) within 10 % of the Lyapunov solution's.
    noise, _ = sinusoid_tracking_mse(q, SIGMA, FRAME_HZ, LATENCY_S, AMPLITUDE, PERIOD, TICK_HZ)
    rms = simulate_filter_rms(q, 0.0, 1.0, 60.0, seed=3)
    assert rms == pytest.approx(np.sqrt(noise), rel=0.10)


def test_matched_q_minimises_the_error():
    amplitudes, periods, sigmas = [0.02] * 3, [3.0, 2.25, 4.5], [0.35e-3, 1.4e-3, 1.4e-3]
    q = matched_accel_psd(amplitudes, periods, sigmas, 30.0, 0.05, TICK_HZ)

    def total(qq: float) -> float:
        return sum(
            sum(sinusoid_tracking_mse(qq, s, 30.0, 0.05, a, T, TICK_HZ))
            for a, T, s in zip(amplitudes, periods, sigmas, strict=True)
        )

    assert total(q) < total(q * 1.3) and total(q) < total(q / 1.3)
    # the lag part falls with q and the noise part rises (the trade-off the optimum balances)
    lo = sinusoid_tracking_mse(q / 10, SIGMA, 30.0, 0.05, AMPLITUDE, PERIOD)
    hi = sinusoid_tracking_mse(q * 10, SIGMA, 30.0, 0.05, AMPLITUDE, PERIOD)
    assert lo[0] < hi[0] and lo[1] > hi[1]


def test_invalid_arguments_raise():
    with pytest.raises(ValueError, match="sigma"):
        sinusoid_tracking_mse(1e-3, 0.0, 30.0, 0.05, 0.02, 3.0)
    with pytest.raises(ValueError, match="latency_s"):
        sinusoid_tracking_mse(1e-3, 1e-3, 30.0, -0.1, 0.02, 3.0)
    with pytest.raises(ValueError, match="same"):
        matched_accel_psd([0.02], [3.0, 2.0], [1e-3], 30.0, 0.05)
