"""Kernels for the small dense blocks of the solver and the costs (4x4 Q_uu, 12x12 Σ_t):
Cholesky and its solve, as loops on the caller's buffers rather than numpy's LAPACK calls
(docs/decisions.md §23); a matrix that is not positive definite returns False instead of
raising."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def cholesky_into(a, lower):
    """Lower Cholesky factor of a symmetric a into ``lower``; False if a is not PD (or NaN)."""
    n = a.shape[0]
    for j in range(n):
        d = a[j, j]
        for k in range(j):
            d -= lower[j, k] * lower[j, k]
        if not d > 0.0:
            return False
        lower[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= lower[i, k] * lower[j, k]
            lower[i, j] = s / lower[j, j]
        for i in range(j):
            lower[i, j] = 0.0
    return True


@njit(cache=True)
def cholesky_solve_into(lower, rhs, out):
    """out = (L Lᵀ)⁻¹ rhs for the lower-triangular L of cholesky_into, column by column."""
    n = lower.shape[0]
    for c in range(rhs.shape[1]):
        for i in range(n):
            s = rhs[i, c]
            for m in range(i):
                s -= lower[i, m] * out[m, c]
            out[i, c] = s / lower[i, i]
        for i in range(n - 1, -1, -1):
            s = out[i, c]
            for m in range(i + 1, n):
                s -= lower[m, i] * out[m, c]
            out[i, c] = s / lower[i, i]
