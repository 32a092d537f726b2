"""The position disturbance a scenario describes (paper §3.2, after Dunnigan and Wronka 2011)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray


class SinusoidOffset:
    """Paper §3.2: p_i(t) = A_i sin(2 pi t / T_i + psi_i), i in x, y, z (world frame, metres), as a callable
    with its parameters checked and converted once (the platform evaluates it at every 33 Hz cycle).

    Called with a time or an array of times (s); returns (3,) or (n, 3). Note p(0) = A sin(psi), not 0:
    with the paper's phases the x offset starts at +A; a caller that must start at rest subtracts p(0).
    """

    def __init__(
        self, amplitude_m: Sequence[float], periods_s: Sequence[float], phases_rad: Sequence[float]
    ) -> None:
        A, T, psi = (np.asarray(v, dtype=float) for v in (amplitude_m, periods_s, phases_rad))
        if A.shape != (3,) or T.shape != (3,) or psi.shape != (3,):
            raise ValueError("amplitude_m, periods_s and phases_rad must have 3 elements (x, y, z)")
        if np.any(T <= 0) or not np.all(np.isfinite(T)):
            raise ValueError(f"periods_s must be finite and > 0, got {T.tolist()}")
        self.amplitude, self.periods, self.phases = A, T, psi

    def __call__(self, t_s: ArrayLike) -> NDArray[np.float64]:
        if isinstance(t_s, float):  # the per-cycle call: the same operations on a scalar time
            return self.amplitude * np.sin(2.0 * np.pi * t_s / self.periods + self.phases)
        t = np.asarray(t_s, dtype=float)
        return self.amplitude * np.sin(2.0 * np.pi * t[..., None] / self.periods + self.phases)


def sinusoid_offset(
    t_s: ArrayLike, amplitude_m: Sequence[float], periods_s: Sequence[float], phases_rad: Sequence[float]
) -> NDArray[np.float64]:
    """`SinusoidOffset(amplitude_m, periods_s, phases_rad)(t_s)`: the paper's sinusoid at one time or an
    array of times, for one-off calls."""
    return SinusoidOffset(amplitude_m, periods_s, phases_rad)(t_s)
