"""The vehicle's path from its current to the optimal position: a quartic spline (paper §3.1-§3.2).

One quartic cannot meet six boundary conditions (position, velocity and acceleration at both ends). The
paper's "quartic spline" is read as a spline of quartic pieces: two quartics joined at mid-time, symmetric
about the midpoint, so that the path has zero velocity and zero acceleration at both ends. With the
normalised time tau = t / T in [0, 1] and the path parameter s(tau) in [0, 1]:

    s(tau) = 8 tau^3 - 8 tau^4              for tau <= 1/2
    s(tau) = 1 - 8 (1-tau)^3 + 8 (1-tau)^4  for tau >= 1/2

s(0) = 0, s(1) = 1, s' = s'' = 0 at both ends; at tau = 1/2: s = 1/2, s'' = 0, and position, velocity,
acceleration and jerk are continuous (only the snap, s'''' = -/+48, jumps there). Peak |s'| = 2 at tau = 1/2
and peak |s''| = 6 at tau = 1/4 and 3/4, so the duration is T = max(2 D / v_max, sqrt(6 D / a_max)) for a
straight path of length D. The path is p(t) = p_start + s(t / T) (p_goal - p_start).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]

PEAK_SPEED = 2.0
"""max |ds/dtau| of the two-piece quartic."""
PEAK_ACCELERATION = 6.0
"""max |d2s/dtau2| of the two-piece quartic."""


def _first_piece(u: Vec | float) -> Vec | float:
    """s of the first piece, 8 u^3 - 8 u^4 (u in [0, 1/2]), on an array or a float: the one formula of both
    `quartic_profile` and `quartic_progress` (numpy's power and Python's are libm's pow, the same numbers)."""
    return 8.0 * u**3 - 8.0 * u**4


def quartic_profile(tau: Vec) -> tuple[Vec, Vec, Vec]:
    """s, ds/dtau, d2s/dtau2 of the symmetric two-piece quartic at tau (clipped to [0, 1])."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    first = tau <= 0.5
    u = np.where(first, tau, 1.0 - tau)  # the first piece, mirrored for the second half
    s_u = _first_piece(u)
    ds_u = 24.0 * u**2 - 32.0 * u**3
    dds_u = 48.0 * u - 96.0 * u**2
    s = np.where(first, s_u, 1.0 - s_u)
    ds = ds_u  # s'(tau) = s'(1 - tau) by point symmetry
    dds = np.where(first, dds_u, -dds_u)
    return s, ds, dds


def quartic_progress(tau: float) -> float:
    """s of `quartic_profile` at one tau (clipped to [0, 1]) on Python floats, the same numbers: the path
    parameter of a 125 Hz tick, where numpy's per-call cost on a 1-element array was ~40 us."""
    tau = min(max(tau, 0.0), 1.0)
    if tau <= 0.5:
        return _first_piece(tau)
    return 1.0 - _first_piece(1.0 - tau)


class QuarticSplinePath:
    """Straight-line vehicle path with the two-piece quartic timing law; vectorised over time samples.

    ``speed_limit`` (m/s) bounds the peak speed; ``acceleration_limit`` (m/s^2), if given, the peak
    acceleration. A zero-length path has duration 0 and stays at the start.
    """

    def __init__(
        self,
        start: Vec,
        goal: Vec,
        speed_limit: float,
        acceleration_limit: float | None = None,
    ) -> None:
        self.start = np.asarray(start, dtype=float)
        self.goal = np.asarray(goal, dtype=float)
        if self.start.shape != self.goal.shape or self.start.ndim != 1:
            raise ValueError("start and goal must be 1-D arrays of the same length")
        if not (np.all(np.isfinite(self.start)) and np.all(np.isfinite(self.goal))):
            raise ValueError("start and goal must be finite")
        if not (np.isfinite(speed_limit) and speed_limit > 0.0):
            raise ValueError(f"speed_limit must be positive, got {speed_limit!r}")
        if acceleration_limit is not None and not (
            np.isfinite(acceleration_limit) and acceleration_limit > 0.0
        ):
            raise ValueError(f"acceleration_limit must be positive, got {acceleration_limit!r}")
        length = float(np.linalg.norm(self.goal - self.start))
        duration = PEAK_SPEED * length / speed_limit
        if acceleration_limit is not None:
            duration = max(duration, float(np.sqrt(PEAK_ACCELERATION * length / acceleration_limit)))
        self.length = length
        self.duration = duration
        self._delta = self.goal - self.start

    def sample(self, t: Vec) -> tuple[Vec, Vec, Vec]:
        """Position, velocity, acceleration at times t (n,) -> three (n, d) arrays; held at the ends."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        delta = self._delta
        if self.duration == 0.0:
            zeros = np.zeros((len(t), len(delta)))
            return np.broadcast_to(self.start, zeros.shape).copy(), zeros, zeros.copy()
        inside = (t >= 0.0) & (t <= self.duration)
        s, ds, dds = quartic_profile(t / self.duration)
        ds, dds = np.where(inside, ds, 0.0), np.where(inside, dds, 0.0)
        position = self.start + s[:, None] * delta
        velocity = (ds / self.duration)[:, None] * delta
        acceleration = (dds / self.duration**2)[:, None] * delta
        return position, velocity, acceleration

    def position(self, t: float) -> Vec:
        """The position at one time t (d,): ``sample``'s, with the progress on floats (the same numbers)."""
        if self.duration == 0.0:
            return self.start.copy()
        return self.start + quartic_progress(t / self.duration) * self._delta
