"""Manipulability (paper eq. (7)), the directional index (eq. (8)) and its trajectory cost (eq. (9)).

Batched over any leading shape, e.g. (particles, trajectory points, 6, 6).

Units. The geometric Jacobian J = [J_v; J_w] maps rad/s to m/s (rows 0-2) and rad/s (rows 3-5), so
J J^T mixes m^2, m and 1. We make it unit-consistent with a characteristic length L before eq. (8):
J_L = diag(I/L, I) J, i.e. linear velocities are measured in L per second. ``length_scale=1.0`` (the
default) is the SI Jacobian as Pinocchio, KDL or ROS return it — what the paper's implementation used; the
index then depends on the choice of metres. docs/planning.md reports the Table 3 ratios for L = 1 m and for
L = 0.5 m (the UR3's reach).

Directions. The paper writes f_u = cR_b^T [0 0 1 1 1 0]^T and v_u = cR_b^T [1 1 0 0 0 1]^T. Taken as
single 6-vectors, u^T J J^T u adds cross terms between different task axes (linear z with roll, ...) whose
sign flips with the arbitrary sign of a contact axis. We read the 0/1 vectors as axis selections, as Chiu
(1988) does for his compatibility index: one unit direction u_k = cR_b^T e_k per selected task axis k, and
the sum over them. With Chiu's transmission ratios along u_k, force beta_k = (u_k^T J J^T u_k)^(-1/2) and
velocity alpha_k = (u_k^T (J J^T)^(-1) u_k)^(-1/2), eq. (8) reads
o = f_w sum_F beta_k^-2 + v_w sum_V alpha_k^-2.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hil.planning.spd import batched_cholesky, inverse_diagonal

Vec = NDArray[np.float64]
BoolVec = NDArray[np.bool_]

VALVE_FORCE_AXES = (0, 0, 1, 1, 1, 0)
"""Paper §2.3/§2.4: force/torque control along the contact's z, roll, pitch."""
VALVE_VELOCITY_AXES = (1, 1, 0, 0, 0, 1)
"""Paper §2.3/§2.4: velocity control along the contact's x, y, yaw."""


@dataclass(frozen=True)
class DirectionalWeights:
    """The task's control directions (0/1 selections in contact axes [x y z roll pitch yaw]) and weights.

    Defaults: the valve task of paper §2.3 with f_w = v_w = 1 (Table 1) on the SI Jacobian (L = 1 m).
    """

    force_axes: tuple[int, ...] = VALVE_FORCE_AXES
    velocity_axes: tuple[int, ...] = VALVE_VELOCITY_AXES
    f_w: float = 1.0
    v_w: float = 1.0
    length_scale: float = 1.0
    _force_mask: Vec = field(init=False, repr=False, compare=False)
    _velocity_mask: Vec = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("force_axes", "velocity_axes"):
            axes = getattr(self, name)
            if len(axes) != 6 or any(a not in (0, 1) for a in axes):
                raise ValueError(f"{name} must be six 0/1 entries, got {axes!r}")
        for name in ("f_w", "v_w", "length_scale"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        object.__setattr__(self, "_force_mask", np.asarray(self.force_axes, dtype=float))
        object.__setattr__(self, "_velocity_mask", np.asarray(self.velocity_axes, dtype=float))


VALVE_WEIGHTS = DirectionalWeights()
"""The valve task's selections with f_w = v_w = 1 (Table 1) on the SI Jacobian."""


def manipulability(J: Vec) -> Vec:
    """Yoshikawa's manipulability mu = sqrt(det(J J^T)) = prod sigma_i, batched (paper eq. (7)).

    The classic dexterity measure the paper starts from, for users comparing placements by it; the run's
    planner optimises the directional index of eq. (8) instead (and screens singularities by sigma_min)."""
    J = np.asarray(J, dtype=float)
    return np.sqrt(np.clip(np.linalg.det(J @ np.swapaxes(J, -1, -2)), 0.0, None))


def contact_gram(J: Vec, R: Vec) -> Vec:
    """A = J_c J_c^T, J_c = blockdiag(R, R)^T J: the SI Jacobian's Gram matrix in contact axes, batch-last.

    J (6, 6, n), R (3, 3, n) (the contact frame's rotation in the arm base) -> A (6, 6, n).
    """
    n = J.shape[-1]
    R = np.ascontiguousarray(R)  # einsum is ~10x slower on the strided views fancy indexing returns
    halves = J.reshape(2, 3, 6, n).transpose(1, 0, 2, 3).reshape(3, 12, n)  # [linear | angular] side by side
    J_c = np.einsum("ban,bjn->ajn", R, halves).reshape(3, 2, 6, n).transpose(1, 0, 2, 3).reshape(6, 6, n)
    return np.einsum("ikn,jkn->ijn", J_c, J_c)


def _inverse_diagonal_eigh(A: Vec) -> Vec:
    """diag(A^-1) of symmetric positive semi-definite matrices (..., 6, 6); inf where A is singular.

    The symmetric eigendecomposition, diag(A^-1)_k = sum_j V_kj^2 / lambda_j, gives inf along the directions
    that touch a singular eigenvector and finite values elsewhere.
    """
    lam, V = np.linalg.eigh(A)
    # Numerically zero eigenvalues (relative to the largest) are singular directions.
    singular = lam <= 6.0 * np.finfo(float).eps * lam[..., -1:]
    with np.errstate(divide="ignore"):
        inv_lam = np.where(singular, np.inf, 1.0 / np.where(singular, 1.0, lam))
    weights = V**2
    with np.errstate(invalid="ignore"):
        terms = np.where(weights > 0.0, weights * inv_lam[..., None, :], 0.0)
    return np.sum(terms, axis=-1)


def velocity_last_order(weights: DirectionalWeights) -> tuple[NDArray[np.intp], BoolVec]:
    """The axis order with the velocity axes last (only the trailing block of L^-1 is then needed), and
    the velocity-axis mask."""
    selected = weights._velocity_mask > 0.0
    return np.concatenate([np.flatnonzero(~selected), np.flatnonzero(selected)]), selected


def index_axis_factors(weights: DirectionalWeights) -> tuple[Vec, Vec]:
    """Eq. (8)'s factors per contact axis: on diag(A) (6,), the force selection over L^2 on the linear
    axes; on diag(A^-1) at the velocity axes (k,), L^2 on the linear axes and 1 on the angular ones. The
    length scale enters so: (A_L)_kk = A_kk / L^2 and (A_L^-1)_kk = L^2 (A^-1)_kk on the linear axes
    (J_L = D J_c with D = diag(I/L, I), so A_L = D A D)."""
    L2 = weights.length_scale**2
    linear = np.array([1.0 / L2] * 3 + [1.0] * 3)
    # the selected velocity axes only: an unselected singular axis (inf) must not turn into 0 * inf = NaN
    return weights._force_mask * linear, (1.0 / linear)[weights._velocity_mask > 0.0]


def _index_from_gram(A: Vec, velocity_inverse_diagonal: Vec, weights: DirectionalWeights) -> Vec:
    """Eq. (8) from the SI Gram matrix in contact axes A (6, 6, n) batch-last and diag(A^-1) at the velocity
    axes (k, n) (:func:`index_axis_factors`)."""
    force_factors, velocity_factors = index_axis_factors(weights)
    force_term = np.einsum("kkn,k->n", A, force_factors)
    velocity_term = velocity_factors @ velocity_inverse_diagonal
    return weights.f_w * force_term + weights.v_w * velocity_term


def directional_index(J: Vec, R_base_contact: Vec, weights: DirectionalWeights | None = None) -> Vec:
    """The directional optimisation index o_i (paper eq. (8)): J (..., 6, 6), R (..., 3, 3) -> (...,).

    o_i = f_w sum_{k in F} u_k^T (J_L J_L^T) u_k + v_w sum_{k in V} u_k^T (J_L J_L^T)^(-1) u_k with
    u_k = blockdiag(cR_b, cR_b)^T e_k and J_L the length-scaled Jacobian at the contact (module docstring).
    Singular configurations give a huge or infinite velocity term; callers screen them (sigma_min, or
    :func:`directional_index_screened`).
    """
    weights = VALVE_WEIGHTS if weights is None else weights
    J = np.asarray(J, dtype=float)
    R = np.asarray(R_base_contact, dtype=float)
    batch = np.broadcast_shapes(J.shape[:-2], R.shape[:-2])
    J_t = np.moveaxis(np.broadcast_to(J, batch + (6, 6)).reshape(-1, 6, 6), 0, -1)
    R_t = np.moveaxis(np.broadcast_to(R, batch + (3, 3)).reshape(-1, 3, 3), 0, -1)
    A = contact_gram(J_t, R_t)
    order, selected = velocity_last_order(weights)
    if A.shape[-1] == 1:  # one configuration (the monitor's tick): two LAPACK calls beat the batched loops
        try:
            np.linalg.cholesky(A[..., 0])  # positive definite; a singular A takes the batched path below
        except np.linalg.LinAlgError:
            pass
        else:
            inv_diag = np.diagonal(np.linalg.inv(A[..., 0]))[selected][:, None]
            return _index_from_gram(A, inv_diag, weights).reshape(batch)
    L, positive = batched_cholesky(A, order)
    inv_diag = inverse_diagonal(L, int(selected.sum()))
    if not np.all(positive):  # singular matrices: the eigendecomposition gives inf where it must
        singular = np.moveaxis(A[..., ~positive], -1, 0)
        inv_diag[:, ~positive] = _inverse_diagonal_eigh(singular)[..., selected].T
    return _index_from_gram(A, inv_diag, weights).reshape(batch)


def sigma_min_at_least(J: Vec, floor: float) -> BoolVec:
    """Whether sigma_min(J) >= floor, batch-last: J (6, 6, n) -> (n,). Decided as the positive definiteness
    of J J^T - floor^2 I (batched Cholesky); differs from ">=" only on the set sigma_min = floor."""
    A = np.einsum("ikn,jkn->ijn", J, J)
    diagonal = np.arange(6)
    A[diagonal, diagonal] -= floor**2
    return batched_cholesky(A)[1]


def directional_index_screened(
    J: Vec, R_base_contact: Vec, weights: DirectionalWeights, sigma_floor: float
) -> tuple[Vec, BoolVec]:
    """Eq. (8) (as :func:`directional_index`) where sigma_min(J) >= sigma_floor, 0 elsewhere, batch-last:
    J (6, 6, n), R (3, 3, n) -> (o (n,), regular (n,)).

    The screen is the positive definiteness of J J^T - sigma_floor^2 I (its eigenvalues are sigma_i^2 -
    floor^2; the rotation into contact axes does not change them), decided by the same batched Cholesky
    pass that factors J J^T for the index; it differs from ">=" only on the set sigma_min = floor.
    The planner runs a compiled mirror of this function (rig/native/pso_core.c, hil.planning.native) that
    gives its results to the bit.
    """
    A = contact_gram(J, R_base_contact)
    n = A.shape[-1]
    stacked = np.concatenate([A, A], axis=-1)
    diagonal = np.arange(6)
    stacked[diagonal, diagonal, :n] -= sigma_floor**2
    order, selected = velocity_last_order(weights)
    L, positive = batched_cholesky(stacked, order)
    regular = positive[:n]  # implies positive[n:]: A >= floor^2 I
    inv_diag = inverse_diagonal([[entry[n:] for entry in row] for row in L], int(selected.sum()))
    o = _index_from_gram(A, inv_diag, weights)
    return np.where(regular, o, 0.0), regular


def index_total(o: ArrayLike) -> Vec:
    """o_total = sum_i o_i, the denominator of paper eq. (9): the directional indices (eq. (8)) at the task
    trajectory's points, the last axis of ``o``, summed (numpy's pairwise sum; 0 over no points). The
    planner's candidates, the monitor's executed trajectory and the run's metric all sum through here."""
    return np.sum(np.asarray(o, dtype=float), axis=-1)


def trajectory_cost(o: ArrayLike) -> Vec:
    """The cost f_o = 1 / sum_i o_i over the task trajectory, the last axis of o (paper eq. (9)); inf where
    the sum is not positive."""
    total = index_total(o)
    return np.divide(1.0, total, out=np.full(np.shape(total), np.inf), where=total > 0.0)
