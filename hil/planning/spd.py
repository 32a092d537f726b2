"""Batched Cholesky factorisation of small symmetric matrices, vectorised over the batch.

The planner factors thousands of 6x6 matrices J J^T per PSO iteration. numpy's batched LAPACK calls cost
about a microsecond per matrix and raise for the whole batch if one matrix is not positive definite; the
recurrences below run entry by entry over the whole batch at once (one numpy operation on a contiguous
batch vector per multiply-add) and report positive definiteness per matrix instead of raising.

Layout: batch-last, A (n, n, ...), so that every entry A[i, j] is one contiguous batch vector.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]
BoolVec = NDArray[np.bool_]

Factor = list[list[Vec]]
"""A lower-triangular factor as rows of batch vectors: L[i][j] (...,) for j <= i."""


def batched_cholesky(A: Vec, order: NDArray[np.intp] | None = None) -> tuple[Factor, BoolVec]:
    """P A P^T = L L^T for symmetric A (n, n, ...) batch-last -> (L as rows of batch vectors, positive
    definite (...,)).

    ``order`` (a permutation of 0..n-1; default the identity) is the axis order P: row i of the factor is
    axis order[i] of A. Only the lower triangle of P A P^T is read. Where a matrix is not positive definite
    its L is meaningless (a failed pivot is replaced by 1 so that the rest stays finite).
    """
    n = A.shape[0]
    if A.shape[1] != n:
        raise ValueError(f"A must have shape (n, n, ...), got {A.shape}")
    if order is None:
        order = np.arange(n)
    elif sorted(int(i) for i in order) != list(range(n)):
        raise ValueError(f"order must be a permutation of 0..{n - 1}, got {order!r}")
    L: Factor = [[] for _ in range(n)]
    positive = np.ones(A.shape[2:], dtype=bool)
    for j in range(n):
        pivot = A[order[j], order[j]]
        for k in range(j):
            pivot = pivot - L[j][k] * L[j][k]
        ok = pivot > 0.0
        positive &= ok
        l_jj = np.sqrt(np.where(ok, pivot, 1.0))
        inv_ljj = 1.0 / l_jj
        L[j].append(l_jj)
        for i in range(j + 1, n):
            s = A[order[i], order[j]]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i].append(s * inv_ljj)
    return L, positive


def inverse_diagonal(L: Factor, trailing: int | None = None) -> Vec:
    """The last ``trailing`` entries of diag(A^-1) (trailing, ...) from the Cholesky factor of A = L L^T.

    A^-1 = L^-T L^-1, so (A^-1)_kk = sum_{i >= k} (L^-1)_ik^2. The trailing block of L^-1 is the inverse of
    L's trailing block, so the last entries need only that block (forward substitution, row by row).
    Default: all n entries.
    """
    n = len(L)
    first = 0 if trailing is None else n - trailing
    if not 0 <= first < n:
        raise ValueError(f"trailing must be in 1..{n}, got {trailing!r}")
    M: dict[tuple[int, int], Vec] = {}
    for i in range(first, n):
        inv_lii = 1.0 / L[i][i]
        for k in range(first, i):
            s = L[i][k] * M[k, k]
            for j in range(k + 1, i):
                s = s + L[i][j] * M[j, k]
            M[i, k] = -s * inv_lii
        M[i, i] = inv_lii
    diag = []
    for k in range(first, n):
        s = M[k, k] * M[k, k]
        for i in range(k + 1, n):
            s = s + M[i, k] * M[i, k]
        diag.append(s)
    return np.stack(diag)
