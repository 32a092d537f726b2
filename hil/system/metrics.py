"""The run metrics of `hil run` (paper §3.2, Table 3), from the samples the monitor recorded."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from hil.planning.manipulability import index_total


def _rows(values: ArrayLike, width: int, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return np.zeros((0, width))
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{name} must have shape (n, {width}), got {np.shape(values)}")
    return a


def position_error_norm(errors: ArrayLike) -> float:
    """Paper §3.2's ||E|| = sqrt(sum over the samples and x, y, z of e^2); errors (n, 3) in m."""
    e = _rows(errors, 3, "errors")
    return float(math.sqrt(float(np.sum(e * e))))


def max_abs_position_error(errors: ArrayLike) -> float:
    """The largest Euclidean norm of one sample's error (n, 3), m (the paper's max |E|); 0 with no samples."""
    e = _rows(errors, 3, "errors")
    return float(np.max(np.linalg.norm(e, axis=1))) if len(e) else 0.0


def max_force(wrenches: ArrayLike) -> float:
    """The largest |f| of the wrenches (n, 6) [f; tau], N; 0 with no samples."""
    w = _rows(wrenches, 6, "wrenches")
    return float(np.max(np.linalg.norm(w[:, :3], axis=1))) if len(w) else 0.0


def max_torque(wrenches: ArrayLike) -> float:
    """The largest |tau| of the wrenches (n, 6) [f; tau], N m; 0 with no samples."""
    w = _rows(wrenches, 6, "wrenches")
    return float(np.max(np.linalg.norm(w[:, 3:], axis=1))) if len(w) else 0.0


def o_total(o_points: ArrayLike) -> float | None:
    """The executed trajectory's o_total = sum of o_i (eq. (8)) over its points (eq. (9)'s sum, Table 3);
    None when no trajectory ran (no points)."""
    o = np.asarray(o_points, dtype=float).reshape(-1)
    return float(index_total(o)) if len(o) else None
