"""Kalman filter of the base (platform) motion from delayed AprilTag measurements (filterpy's equations).

Model (per axis, 6 axes: x, y, z in m and roll, pitch, yaw in rad of the platform displacement, treated as
independent small-angle coordinates): constant velocity driven by white acceleration noise of power
spectral density q (the "continuous white noise acceleration" model, Bar-Shalom et al. 2001, §6.2.2).
State x = [p (6); v (6)] (a filterpy column vector), over a step dt:

    F = [[I, dt I], [0, I]],    Q = [[dt^3/3, dt^2/2], [dt^2/2, dt]] (kron) diag(q),
    z = p + noise,  H = [I, 0],  R = diag(sigma^2).

The filter is asked for its estimate at the arm's 125 Hz ticks and updated with camera measurements stamped
with their *capture* time, which arrive later (latency ~50 ms, plus detection). The state only changes at a
measurement: the filter keeps the posterior (x, P) after each accepted measurement (and at the reset) over
the last ``history_s``, and an estimate at a tick is the newest posterior predicted to it (F and Q over the
whole interval: for this model predicting in one step equals predicting tick by tick, since it is linear
and Q composes, so nothing is stored per tick). A measurement captured at t_c is fused by going back to the
last posterior before t_c, predicting to t_c, updating, and re-fusing any later-captured measurements. This
equals the filter that received every measurement on time, including measurements that arrive out of
order. Measurements captured more than ``history_s`` before the filter's time are rejected and counted.
A chi-square gate on the innovation rejects outliers (e.g. a flipped tag pose).

filterpy's KalmanFilter is the reference (a test dependency): `predict` and `update_position` are its
predict and its (Joseph-form) update for this model, the same numpy products on the same operands, so the
same numbers (tests compare them with filterpy's on random inputs bit for bit), without its per-call
bookkeeping (prior and posterior copies, a deep copy of z, the products by H's ones and zeros): a frame's
fusion 95 -> 68 us in a loop of its own (docs/perf.md, round 7).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dgesv
from scipy.special import gammaincinv

N_AXES = 6


def chi2_quantile(probability: float, dof: int) -> float:
    """The chi-square distribution's quantile: ``scipy.stats.chi2.ppf(probability, dof)``, as that computes
    it (2 P^-1(dof / 2, probability), the regularised lower incomplete gamma's inverse), without importing
    scipy.stats: ~0.5 s of every run's start-up for this one number (tests/hil/estimation: the same bits)."""
    return float(2.0 * gammaincinv(dof / 2, probability))


@dataclass(frozen=True)
class BaseMotionFilterParams:
    """Tuning. Defaults (docs/sensing.md): q_linear for the paper's disturbance (A = 0.02 m, periods
    2.25-4.5 s, peak acceleration A (2 pi / T)^2 = 0.16 m/s^2), q_angular for slow attitude changes (raise
    it for a vehicle whose attitude is disturbed); R from the camera model (measurement_covariance).

    accel_psd_linear / accel_psd_angular: q in m^2/s^3 and rad^2/s^3.
    meas_std_linear / meas_std_angular: measurement noise sigma in m and rad.
    initial_std_*: prior sigma of position (m, rad) and velocity (m/s, rad/s) at reset.
    measurement_covariance: a full 6x6 R replacing the diagonal one; use the camera's
        (rig.camera.frames.displacement_covariance): the tag's orientation error moves the inferred
        platform position by distance x angle, so translation and rotation errors are correlated.
    history_s: how far back measurements may be captured and still be fused.
    gate_probability: chi-square gate on the 6-D innovation (1.0 disables it).
    """

    accel_psd_linear: float = 0.02
    accel_psd_angular: float = 1.0e-3
    meas_std_linear: float = 2.0e-3
    meas_std_angular: float = float(np.radians(0.3))
    initial_std_position: float = 0.05
    initial_std_velocity: float = 0.2
    history_s: float = 0.5
    gate_probability: float = 0.9999
    measurement_covariance: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in (
            "accel_psd_linear",
            "accel_psd_angular",
            "meas_std_linear",
            "meas_std_angular",
            "initial_std_position",
            "initial_std_velocity",
            "history_s",
        ):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if self.measurement_covariance is not None:
            R = np.asarray(self.measurement_covariance, dtype=float)
            if R.shape != (6, 6) or not np.all(np.isfinite(R)) or not np.allclose(R, R.T, atol=1e-15):
                raise ValueError("measurement_covariance must be a finite symmetric 6x6 matrix")
            if np.linalg.eigvalsh(R).min() <= 0:
                raise ValueError("measurement_covariance must be positive definite")
        if not 0 < self.gate_probability <= 1:
            raise ValueError(f"gate_probability must be in (0, 1], got {self.gate_probability!r}")


class BaseMotionEstimate:
    """The filter's estimate at ``t_ns``: displacement p_v (6: xyz m, rpy rad), its rate (6), and the 12x12
    covariance of [p_v; rate] (computed when first asked: the arm's tick uses p_v only)."""

    __slots__ = ("t_ns", "position", "velocity", "_covariance", "_covariance_of")

    def __init__(
        self,
        t_ns: int,
        position: np.ndarray,
        velocity: np.ndarray,
        covariance: np.ndarray | Callable[[], np.ndarray],
    ) -> None:
        self.t_ns = t_ns
        self.position = position
        self.velocity = velocity
        self._covariance = covariance if isinstance(covariance, np.ndarray) else None
        self._covariance_of = None if isinstance(covariance, np.ndarray) else covariance

    @property
    def covariance(self) -> np.ndarray:
        """The estimate's covariance, computed when first read (most ticks never read it)."""
        if self._covariance is None:
            assert self._covariance_of is not None
            self._covariance = self._covariance_of()
        return self._covariance

    def __repr__(self) -> str:
        return f"BaseMotionEstimate(t_ns={self.t_ns}, position={self.position!r}, velocity={self.velocity!r})"


@dataclass
class _Posterior:
    """The state after fusing every accepted measurement captured at or before ``t_ns``; ``z`` is the
    measurement fused at ``t_ns`` (None at the reset). ``position`` and ``velocity`` are x's two halves as
    Python floats, made once here for the predictions at the arm's ticks."""

    t_ns: int
    x: np.ndarray
    P: np.ndarray
    z: np.ndarray | None
    position: list[float] = field(init=False, repr=False)
    velocity: list[float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        values = self.x[:, 0].tolist()
        self.position, self.velocity = values[:N_AXES], values[N_AXES:]


class BaseMotionFilter:
    """The base-motion Kalman filter; see the module docstring for model and latency handling.

    Use: ``reset(t0)``; every arm tick ``predict(t)`` (returns the estimate at t); whenever a camera
    measurement becomes available ``update(t_capture_ns, displacement_6)``.
    """

    def __init__(self, params: BaseMotionFilterParams | None = None) -> None:
        self.params = params if params is not None else BaseMotionFilterParams()
        p = self.params
        q = np.r_[np.full(3, p.accel_psd_linear), np.full(3, p.accel_psd_angular)]
        self._q = np.diag(q)
        if p.measurement_covariance is not None:
            self._R = np.array(p.measurement_covariance, dtype=float)
        else:
            self._R = np.diag(np.r_[np.full(3, p.meas_std_linear**2), np.full(3, p.meas_std_angular**2)])
        self._gate = chi2_quantile(p.gate_probability, N_AXES) if p.gate_probability < 1 else np.inf
        self._history_ns = round(p.history_s * 1e9)
        self._models: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.accepted = 0
        self.rejected_stale = 0
        self.rejected_outlier = 0
        self.rejected_invalid = 0
        self.reset(0)

    # --- model ---------------------------------------------------------------------------------------
    def transition(self, dt_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """(F, Q) of the constant-velocity model over ``dt_ns`` (cached: the ticks repeat a few steps)."""
        model = self._models.get(dt_ns)
        if model is None:
            dt = dt_ns * 1e-9
            F = np.kron(np.array([[1.0, dt], [0.0, 1.0]]), np.eye(N_AXES))
            Q = np.kron(np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]]), self._q)
            model = (F, Q)
            if len(self._models) < 64:
                self._models[dt_ns] = model
        return model

    # --- public API ----------------------------------------------------------------------------------
    def reset(self, t_ns: int, displacement: np.ndarray | None = None) -> None:
        """Start at ``t_ns`` at rest at ``displacement`` (6; default the nominal pose, zeros)."""
        p = self.params
        x = np.zeros((2 * N_AXES, 1))
        if displacement is not None:
            x[:N_AXES, 0] = _finite6(displacement, "displacement")
        variances = np.r_[
            np.full(N_AXES, p.initial_std_position**2), np.full(N_AXES, p.initial_std_velocity**2)
        ]
        self._t_ns = int(t_ns)
        # sorted by time; the newest is the state every estimate is predicted from
        self._posteriors: list[_Posterior] = [_Posterior(self._t_ns, x, np.diag(variances), None)]

    def predict(self, t_ns: int) -> BaseMotionEstimate:
        """The estimate at ``t_ns`` (an arm tick; not earlier than the filter's time), which becomes the
        filter's time."""
        self._advance(t_ns)
        return self.estimate

    def predict_position(self, t_ns: int) -> list[float]:
        """``predict(t_ns).position`` as 6 Python floats, without the estimate object: what the arm's tick
        reads. The constant-velocity mean p + dt v in closed form, the same IEEE operations elementwise as
        `estimate` (and as filterpy's F x, tested), so the same numbers."""
        self._advance(t_ns)
        newest = self._posteriors[-1]
        dt_ns = self._t_ns - newest.t_ns
        if dt_ns == 0:
            return newest.position.copy()
        dt = dt_ns * 1e-9
        p, v = newest.position, newest.velocity
        return [p[0] + dt * v[0], p[1] + dt * v[1], p[2] + dt * v[2], p[3] + dt * v[3], p[4] + dt * v[4],
                p[5] + dt * v[5]]  # fmt: skip

    def update(self, t_capture_ns: int, displacement: np.ndarray) -> bool:
        """Fuse a displacement measurement (6: xyz m, rpy rad) captured at ``t_capture_ns``.

        Returns True if fused; False (and counts why) if it is not finite, captured more than ``history_s``
        before the filter's time, or fails the innovation gate. A capture time after the filter's time
        advances the filter to it.
        """
        z = np.asarray(displacement, dtype=float).reshape(-1)
        if z.shape != (N_AXES,) or not _all_finite(z):
            self.rejected_invalid += 1
            return False
        t_c = int(t_capture_ns)
        posteriors = self._posteriors
        if t_c >= self._t_ns:  # on time (or early): fused onto the newest state, nothing to re-run
            fused = self._fuse_from(posteriors[-1], t_c, z)
            if fused is None:
                return False
            posteriors.append(fused)
            self._t_ns = t_c
            return True
        # Late: restore the last posterior strictly before t_c and re-fuse the later measurements after it.
        i = bisect.bisect_left(posteriors, t_c, key=_capture_time) - 1
        if i < 0 or t_c < self._t_ns - self._history_ns:
            self.rejected_stale += 1
            return False
        later = posteriors[i + 1 :]  # captured at or after t_c
        same_time = 0  # at equal capture times, the measurement that came first is fused first
        while same_time < len(later) and later[same_time].t_ns == t_c:
            same_time += 1
        base, replayed = posteriors[i], []
        for old in later[:same_time]:
            base = self._refuse(base, old)
            replayed.append(base)
        fused = self._fuse_from(base, t_c, z)
        if fused is None:  # the history without the rejected measurement stays as it was
            return False
        replayed.append(fused)
        base = fused
        for old in later[same_time:]:
            base = self._refuse(base, old)
            replayed.append(base)
        del posteriors[i + 1 :]
        posteriors.extend(replayed)
        return True

    @property
    def estimate(self) -> BaseMotionEstimate:
        """The current estimate (at the filter's time)."""
        newest = self._posteriors[-1]
        dt_ns = self._t_ns - newest.t_ns
        x = newest.x[:, 0]
        if dt_ns == 0:
            return BaseMotionEstimate(self._t_ns, x[:N_AXES].copy(), x[N_AXES:].copy(), newest.P.copy())
        dt = dt_ns * 1e-9
        velocity = x[N_AXES:].copy()
        return BaseMotionEstimate(
            self._t_ns, x[:N_AXES] + dt * velocity, velocity, lambda: self._predicted(newest, dt_ns)[1]
        )

    # --- internals -----------------------------------------------------------------------------------
    def _advance(self, t_ns: int) -> None:
        """Make ``t_ns`` (not earlier than the filter's time) the filter's time."""
        t_ns = int(t_ns)
        if t_ns < self._t_ns:
            raise ValueError(f"t_ns {t_ns} is before the filter's time {self._t_ns}")
        self._t_ns = t_ns
        posteriors = self._posteriors
        if len(posteriors) > 1 and posteriors[1].t_ns < t_ns - self._history_ns:
            self._prune()

    def _predicted(self, state: _Posterior, dt_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """(x, P) of ``state`` predicted over ``dt_ns`` >= 0 (filterpy's predict)."""
        if dt_ns > 0:
            return predict(state.x, state.P, *self.transition(dt_ns))
        return state.x, state.P

    def _fused(self, state: _Posterior, t_c: int, z: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """``state`` predicted to t_c and updated with z (filterpy's predict and update), or None if z fails
        the chi-square gate on the innovation."""
        x, P = self._predicted(state, t_c - state.t_ns)
        innovation = z - x[:N_AXES, 0]
        S = P[:N_AXES, :N_AXES] + self._R  # H P H^T + R for H = [I, 0] (exact: H's entries are 1 and 0)
        _, _, solution, info = dgesv(S, innovation)  # np.linalg.solve's LAPACK routine, without its overhead
        if info != 0:
            raise np.linalg.LinAlgError("the innovation covariance is singular")
        if innovation @ solution > self._gate:
            return None
        return update_position(x, P, innovation.reshape(N_AXES, 1), S, self._R)

    def _fuse_from(self, state: _Posterior, t_c: int, z: np.ndarray) -> _Posterior | None:
        """``state`` predicted to t_c and updated with z (counted as accepted), or None (counted as an
        outlier) if z fails the gate."""
        fused = self._fused(state, t_c, z)
        if fused is None:
            self.rejected_outlier += 1
            return None
        self.accepted += 1
        return _Posterior(t_c, *fused, z.copy())

    def _refuse(self, state: _Posterior, old: _Posterior) -> _Posterior:
        """A measurement fused before, fused again after an earlier-captured one (gated again, not counted
        again); if it now fails the gate, the state is carried over without it (a later re-run retries it)."""
        assert old.z is not None
        fused = self._fused(state, old.t_ns, old.z)
        if fused is None:
            fused = self._predicted(state, old.t_ns - state.t_ns)
        return _Posterior(old.t_ns, *fused, old.z)

    def _prune(self) -> None:
        # Sorted by time, losing entries only at the front: keep the last posterior before the horizon (the
        # start of any replay) and the later ones.
        horizon = self._t_ns - self._history_ns
        posteriors = self._posteriors
        n = 0
        while n + 1 < len(posteriors) and posteriors[n + 1].t_ns < horizon:
            n += 1
        if n:
            del posteriors[:n]


_IDENTITY6 = np.eye(N_AXES)
_IDENTITY12_LEFT, _IDENTITY12_RIGHT = np.hsplit(np.eye(2 * N_AXES), 2)  # the 12x12 identity's column halves


def predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """filterpy's ``KalmanFilter.predict`` without a control input: x = F x, P = alpha^2 F P F^T + Q with
    filterpy's default alpha = 1 (a product by 1.0 changes no bit). Its products on the same operands (the
    same numbers, tested), without its prior copies."""
    return F.dot(x), F.dot(P).dot(F.T) + Q


def update_position(
    x: np.ndarray, P: np.ndarray, y: np.ndarray, S: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """filterpy's ``KalmanFilter.update`` (the Joseph form) of a measurement of the position half of x,
    H = [I, 0]: the posterior (x, P) from the prior x (12x1), P (12x12), the innovation y = z - H x (6x1)
    and its covariance S = H P H^T + R, with the measurement noise R.

        K = P H^T S^-1,  x+ = x + K y,  P+ = (I - K H) P (I - K H)^T + K R K^T

    filterpy's products by H (H x, P H^T, H P H^T, K H) pick entries of x, P and K: H's ones and zeros make
    them exact, so they are taken as slices here; the other products are filterpy's numpy products on the
    same operands (P H^T a strided view: BLAS packs its operands, so the product is the one of filterpy's
    contiguous P H^T), and S^-1 is `_inverse`, equal to filterpy's default np.linalg.inv: the same numbers
    (tested against filterpy on random inputs)."""
    PHT = P[:, :N_AXES]
    K = PHT.dot(_inverse(S))
    I_KH = np.concatenate((_IDENTITY12_LEFT - K, _IDENTITY12_RIGHT), axis=1)  # I - K H, with K H = [K, 0]
    return x + K.dot(y), I_KH.dot(P).dot(I_KH.T) + K.dot(R).dot(K.T)


def _capture_time(state: _Posterior) -> int:
    return state.t_ns


def _all_finite(v: np.ndarray) -> bool:
    """True if every entry is finite: a finite sum says so at once (an overflow of finite entries does
    not, and is told apart by numpy's test)."""
    return math.isfinite(sum(v.tolist())) or bool(np.all(np.isfinite(v)))


def _inverse(S: np.ndarray) -> np.ndarray:
    """The inverse of the 6x6 innovation covariance S, as np.linalg.inv (filterpy's default) computes it
    (LAPACK's gesv against the identity: the same numbers, tested) without its ~10 us of Python checks."""
    _, _, inverse, info = dgesv(S, _IDENTITY6)
    if info != 0:
        raise np.linalg.LinAlgError("the innovation covariance is singular")
    return inverse


def _finite6(value: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (N_AXES,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 6 finite numbers, got {value!r}")
    return v
