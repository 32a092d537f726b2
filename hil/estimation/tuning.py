"""The base-motion filter's process noise from the disturbance it must follow (docs/sensing.md).

The filter (hil.estimation.kalman) models each displacement axis as a constant velocity driven by white
acceleration noise of spectral density q. The disturbance the scenarios declare is not white noise but a
sinusoid per axis, p(t) = A sin(2 pi t / T), seen by a camera at ``frame_hz`` with white noise sigma and
used ``latency_s`` to ``latency_s + 1 / frame_hz`` after capture (the control ticks between frames predict
the newest posterior forward). For such a signal the filter's error has two parts, both computed here in
closed form for the steady-state filter:

- the measurement noise's: the posterior error obeys e+ = A e+ - K v with A = (I - K H) F at the frame
  rate, so its covariance S solves the discrete Lyapunov equation S = A S A^T + K r K^T, and at age tau its
  position variance is [1 tau] S [1 tau]^T;
- the sinusoid's (a deterministic lag or overshoot): the posterior's response to z_k = Im(e^{j w k T}) is
  Im(h e^{j w k T}) with h = (e^{j w T} I - A)^-1 K e^{j w T}; at age tau the position error has the
  complex amplitude A ([1 tau] h - e^{j w tau}), mean square A^2 |.|^2 / 2.

Too large a q passes the camera noise (and, predicted over the latency, amplifies it through the velocity);
too small a q lags the sinusoid. ``matched_accel_psd`` returns the q that minimises the sum over the axes of
the mean-square error averaged over the age of the newest measurement: the filter matched to the declared
disturbance and the camera, instead of a q tuned by hand.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov
from scipy.optimize import minimize_scalar

#: Ages of the newest measurement averaged over a frame interval without a tick rate (uniform midpoints).
AGE_SAMPLES = 16


def measurement_ages(frame_hz: float, latency_s: float, tick_hz: float | None = None) -> np.ndarray:
    """The ages (s) of the newest fused measurement at the estimate's ticks, over one second: with
    ``tick_hz`` the ticks at k / tick_hz, each using the frames captured at j / frame_hz that are available
    (captured + latency_s) by then; without it, AGE_SAMPLES midpoints of
    [latency_s, latency_s + 1 / frame_hz)."""
    dt = 1.0 / frame_hz
    if tick_hz is None:
        return latency_s + (np.arange(AGE_SAMPLES) + 0.5) / AGE_SAMPLES * dt
    if not np.isfinite(tick_hz) or tick_hz <= 0:
        raise ValueError(f"tick_hz must be a positive finite number, got {tick_hz!r}")
    ticks = np.arange(round(tick_hz)) / tick_hz + 10.0  # any second long after the start
    newest = np.floor((ticks - latency_s) / dt + 1e-9) * dt
    return ticks - newest


@lru_cache(maxsize=256)  # the axes of one search share a sigma (the camera's y and z): one DARE for both
def _steady_state(q: float, sigma: float, frame_dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, K, S): the steady-state posterior error transition A = (I - K H) F, gain K and the posterior
    noise covariance S of the constant-velocity filter with process noise q and measurement sigma (cached:
    the arrays are shared, read only)."""
    F = np.array([[1.0, frame_dt], [0.0, 1.0]])
    Q = q * np.array([[frame_dt**3 / 3.0, frame_dt**2 / 2.0], [frame_dt**2 / 2.0, frame_dt]])
    H = np.array([[1.0, 0.0]])
    r = sigma**2
    P = solve_discrete_are(F.T, H.T, Q, np.array([[r]]))  # the prior covariance
    K = P @ H.T / (H @ P @ H.T + r)[0, 0]
    A = (np.eye(2) - K @ H) @ F
    S = solve_discrete_lyapunov(A, r * (K @ K.T))
    for shared in (A, K, S):  # the cache hands the same arrays to every caller: none may change them
        shared.setflags(write=False)
    return A, K, S


def sinusoid_tracking_mse(
    q: float,
    sigma: float,
    frame_hz: float,
    latency_s: float,
    amplitude: float,
    period_s: float,
    tick_hz: float | None = None,
) -> tuple[float, float]:
    """(noise, lag): the two parts of the steady-state mean-square position error (m^2) of the filter with
    process noise ``q`` (m^2/s^3) for p(t) = amplitude sin(2 pi t / period_s) measured at ``frame_hz`` with
    white noise ``sigma`` (m), each estimate predicted from the newest measurement (its ages:
    ``measurement_ages``, at the ticks of ``tick_hz`` if given). See the module docstring for the formulas."""
    for name, value in (("q", q), ("sigma", sigma), ("frame_hz", frame_hz), ("period_s", period_s)):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    if not np.isfinite(latency_s) or latency_s < 0:
        raise ValueError(f"latency_s must be >= 0, got {latency_s!r}")
    if not np.isfinite(amplitude):
        raise ValueError(f"amplitude must be finite, got {amplitude!r}")
    dt = 1.0 / frame_hz
    A, K, S = _steady_state(q, sigma, dt)
    w = 2.0 * np.pi / period_s
    rot = np.exp(1j * w * dt)
    h = np.linalg.solve(rot * np.eye(2) - A, K[:, 0] * rot)
    ages = measurement_ages(frame_hz, latency_s, tick_hz)
    # [1 tau] S [1 tau]^T and A^2 |[1 tau] h - e^{j w tau}|^2 / 2 at every age, averaged
    noise = S[0, 0] + 2.0 * ages * S[0, 1] + ages**2 * S[1, 1]
    lag = 0.5 * amplitude**2 * np.abs(h[0] + ages * h[1] - np.exp(1j * w * ages)) ** 2
    return float(noise.mean()), float(lag.mean())


def matched_accel_psd(
    amplitudes: Sequence[float],
    periods_s: Sequence[float],
    sigmas: Sequence[float],
    frame_hz: float,
    latency_s: float,
    tick_hz: float | None = None,
    bounds: tuple[float, float] = (1e-7, 1.0),
) -> float:
    """The process noise q (m^2/s^3, one for all the axes, as the filter has) minimising the sum over the
    axes of ``sinusoid_tracking_mse`` for the sinusoids (amplitudes m, periods s) and the measurement sigma
    of each axis (m). Searched on log q within ``bounds``."""
    if not (len(amplitudes) == len(periods_s) == len(sigmas)) or len(amplitudes) == 0:
        raise ValueError("amplitudes, periods_s and sigmas must have the same non-zero length")
    lo, hi = bounds
    if not 0 < lo < hi or not np.isfinite(hi):
        raise ValueError(f"bounds must be 0 < lo < hi < inf, got {bounds!r}")
    triples = zip(amplitudes, periods_s, sigmas, strict=True)
    axes = tuple((float(a), float(T), float(s)) for a, T, s in triples)
    return _matched(axes, float(frame_hz), float(latency_s), tick_hz, (float(lo), float(hi)))


@lru_cache(maxsize=64)  # every build of a scenario asks the same question (~0.1-0.3 s each)
def _matched(
    axes: tuple[tuple[float, float, float], ...],
    frame_hz: float,
    latency_s: float,
    tick_hz: float | None,
    bounds: tuple[float, float],
) -> float:
    def cost(log_q: float) -> float:
        q = float(np.exp(log_q))
        return sum(sum(sinusoid_tracking_mse(q, s, frame_hz, latency_s, a, T, tick_hz)) for a, T, s in axes)

    lo, hi = np.log(bounds[0]), np.log(bounds[1])
    result = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3})
    return float(np.exp(result.x))
