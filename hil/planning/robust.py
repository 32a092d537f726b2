"""Disturbance-aware constraint tightening of the base placement (our addition; the paper has none).

Under a disturbance the vehicle does not sit at the planned displacement p but at p + d(t), with d bounded
per axis, |d_i| <= A_i (the paper's sinusoid: A = 0.02 m on each axis). The undisturbed optimum of eq. (9)
lies on the edge of the feasible set: on the sphere of eq. (11) and next to the sigma_min floor, where
eq. (8)'s velocity term rises steeply towards the folded-elbow singularity. A disturbed arm planned there
is pushed across the singular region's border and out of the vehicle's allowed workspace. As in robust
(tube) MPC, the planner therefore shrinks the feasible set by the disturbance set, so that every position the
disturbance can reach stays feasible:

- the sphere (eq. (11)): ||p + d|| <= ||p|| + ||A|| <= r for every d in the box, so the search radius becomes
  r - ||A|| (the Pontryagin difference of the ball and the box's circumscribing ball);
- the task (reach, joint limits, sigma_min floor at every trajectory point): checked at the box's corners
  p + d, d in {-A_i, +A_i}^3, besides p itself. The task's feasible set is not convex, so the corners are a
  sampled check of the box, not a proof for its interior (tests/hil/planning check the interior on a grid).

The objective stays the nominal o_total at p: the tightening moves the constraints, not the cost. With a
zero amplitude nothing changes (same radius, no corner checks, the same PSO run).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hil.planning.placement import BasePlacementProblem

Vec = NDArray[np.float64]
BoolVec = NDArray[np.bool_]


@dataclass(frozen=True)
class DisturbanceEnvelope:
    """The box |d_i| <= amplitude_m[i] (m, nominal arm-base = world axes) of the vehicle's displacement
    about its planned position that the disturbance can cause."""

    amplitude_m: Vec
    _corners: Vec = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        amplitude = np.asarray(self.amplitude_m, dtype=float)
        if amplitude.shape != (3,) or not np.all(np.isfinite(amplitude)) or np.any(amplitude < 0.0):
            raise ValueError(f"amplitude_m must be three finite values >= 0 (m), got {self.amplitude_m!r}")
        object.__setattr__(self, "amplitude_m", amplitude)
        # the corners once: the planner checks them on every confirmation (np.unique costs ~30 us a call)
        signs = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
        object.__setattr__(self, "_corners", np.unique(signs * amplitude, axis=0))

    @property
    def is_zero(self) -> bool:
        """No disturbance: nothing to tighten."""
        return not np.any(self.amplitude_m > 0.0)

    @property
    def radius(self) -> float:
        """||A||: the largest displacement in the box (its circumscribing ball)."""
        return float(np.linalg.norm(self.amplitude_m))

    def corners(self) -> Vec:
        """The box's distinct corners (k, 3), k = 2^(number of non-zero axes); the origin when zero."""
        return self._corners.copy()


def tightened_radius(radius: float, envelope: DisturbanceEnvelope) -> float:
    """The search radius r - ||A|| that keeps the whole box inside the sphere of eq. (11).

    Raises ValueError when the disturbance alone can leave the sphere (||A|| >= r): no placement is safe.
    """
    if not (np.isfinite(radius) and radius > 0.0):
        raise ValueError(f"radius must be positive, got {radius!r}")
    tightened = radius - envelope.radius
    if tightened <= 0.0:
        raise ValueError(
            f"the disturbance envelope (|A| = {envelope.radius:.4f} m) does not fit in the radius {radius} m"
        )
    return tightened


def envelope_feasible(problem: BasePlacementProblem, offsets: Vec, envelope: DisturbanceEnvelope) -> BoolVec:
    """Whether the whole task is feasible from every corner p + d of the envelope around each displacement
    p (n, 3): reach, joint limits and the sigma_min floor at every trajectory point, for all corners."""
    offsets = np.atleast_2d(np.asarray(offsets, dtype=float))
    corners = envelope._corners
    shifted = (offsets[:, None, :] + corners[None, :, :]).reshape(-1, 3)
    return np.all(problem.feasible(shifted).reshape(len(offsets), len(corners)), axis=-1)
