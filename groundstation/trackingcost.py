"""The tracking part of the MPC's surrogate cost, paper eq. (5) (docs/algorithm.md §6.2), with
its Gauss–Newton expansion (the term interface of groundstation/expansion.py).

The kernels are numba-compiled; per call they allocate only their outputs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightstack.core.layout import STATE
from flightstack.core.quaternion import rotvec_right_jacobian_inverse_into
from groundstation.expansion import ERROR_SIZE, QuadraticExpansion
from groundstation.smallmat import cholesky_into

VARIANCE_FLOOR = 1e-6
"""Smallest eigenvalue kept in a tracking covariance Σ_t (SI units squared: a standard
deviation of 1 mm, 1 mm/s, 1 mrad, 1 mrad/s). Caps the precision at 1e6 so that a singular or
indefinite Σ (e.g. from a noiseless propagation) still gives a finite cost and Hessian."""
DELTA_LIMIT = 1e6
"""Largest magnitude of an error-state component δ_i in the tracking cost; larger ones are
saturated (their gradient is zero). It only keeps the cost finite for absurd inputs: with the
precision capped by VARIANCE_FLOOR the cost stays below 12 · ½ · 1e6 · 1e12."""


@njit(cache=True)
def _unit(q):
    """q / |q| without overflow; the identity for a zero quaternion."""
    big = max(abs(q[0]), abs(q[1]), abs(q[2]), abs(q[3]))
    if big == 0.0:
        return 1.0, 0.0, 0.0, 0.0
    a, b, c, d = q[0] / big, q[1] / big, q[2] / big, q[3] / big
    norm = math.sqrt(a * a + b * b + c * c + d * d)
    return a / norm, b / norm, c / norm, d / norm


@njit(cache=True)
def _tracking_kernel(X, mu, precision, offset, derivatives):
    """−log N(x_t; μ_t, Σ_t) of each step and its Gauss–Newton expansion (TrackingCost)."""
    n = X.shape[0]
    costs = np.zeros(n)
    m = n if derivatives else 0
    lx = np.zeros((m, 12))
    lxx = np.zeros((m, 12, 12))
    delta = np.zeros(12)
    jac = np.zeros((12, 12))
    p_delta = np.zeros(12)
    pj = np.zeros((12, 12))
    for t in range(n):
        x = X[t]
        r = mu[t]
        for i in range(6):
            delta[i] = x[i] - r[i]
        for i in range(3):
            delta[9 + i] = x[10 + i] - r[10 + i]
        # attitude: phi = log(conj(q_mu) ⊗ q), w >= 0 so that |phi| <= pi
        aw, ax, ay, az = _unit(r[6:10])
        bw, bx, by, bz = _unit(x[6:10])
        ew = aw * bw + ax * bx + ay * by + az * bz
        ex = aw * bx - ax * bw - ay * bz + az * by
        ey = aw * by + ax * bz - ay * bw - az * bx
        ez = aw * bz - ax * by + ay * bx - az * bw
        if ew < 0.0:
            ew, ex, ey, ez = -ew, -ex, -ey, -ez
        vn = math.sqrt(ex * ex + ey * ey + ez * ez)
        scale = 2.0 if vn < 1e-12 else 2.0 * math.atan2(vn, ew) / vn
        delta[6] = ex * scale
        delta[7] = ey * scale
        delta[8] = ez * scale
        if derivatives:
            for i in range(12):
                for j in range(12):
                    jac[i, j] = 0.0
            for i in range(12):
                jac[i, i] = 1.0
            # attitude rows: log(exp(phi) exp(eps)) = phi + Jr^-1(phi) eps
            rotvec_right_jacobian_inverse_into(delta[6], delta[7], delta[8], jac[6:9, 6:9])
        clipped = False
        for i in range(12):
            if delta[i] > DELTA_LIMIT or delta[i] < -DELTA_LIMIT:
                delta[i] = DELTA_LIMIT if delta[i] > 0.0 else -DELTA_LIMIT
                clipped = True
                if derivatives:
                    for j in range(12):
                        jac[i, j] = 0.0
        pt = precision[t]
        quad = 0.0
        for i in range(12):
            s = 0.0
            for j in range(12):
                s += pt[i, j] * delta[j]
            p_delta[i] = s
            quad += delta[i] * s
        costs[t] = 0.5 * quad + offset[t]
        if derivatives and not clipped:
            # J = I except its attitude block A = jac[6:9, 6:9]: lx = Jᵀ P δ, lxx = Jᵀ P J.
            for i in range(12):
                lx[t, i] = p_delta[i]
            for i in range(3):
                s = 0.0
                for j in range(3):
                    s += jac[6 + j, 6 + i] * p_delta[6 + j]
                lx[t, 6 + i] = s
            for i in range(12):
                for j in range(12):
                    pj[i, j] = pt[i, j]
                for j in range(3):
                    s = 0.0
                    for k in range(3):
                        s += pt[i, 6 + k] * jac[6 + k, 6 + j]
                    pj[i, 6 + j] = s
            for i in range(12):
                for j in range(12):
                    lxx[t, i, j] = pj[i, j]
            for i in range(3):
                for j in range(12):
                    s = 0.0
                    for k in range(3):
                        s += jac[6 + k, 6 + i] * pj[6 + k, j]
                    lxx[t, 6 + i, j] = s
            for i in range(12):
                for j in range(i + 1, 12):
                    s = 0.5 * (lxx[t, i, j] + lxx[t, j, i])
                    lxx[t, i, j] = s
                    lxx[t, j, i] = s
        elif derivatives:
            for i in range(12):
                s = 0.0
                for j in range(12):
                    s += jac[j, i] * p_delta[j]
                lx[t, i] = s
            for i in range(12):
                for j in range(12):
                    s = 0.0
                    for k in range(12):
                        s += pt[i, k] * jac[k, j]
                    pj[i, j] = s
            for i in range(12):
                for j in range(i, 12):
                    s = 0.0
                    for k in range(12):
                        s += jac[k, i] * pj[k, j]
                    lxx[t, i, j] = s
                    lxx[t, j, i] = s
    return costs, lx, lxx


@njit(cache=True)
def _floored_precision(sigma, floor):
    """(Σ_t⁻¹, ½ log det 2πΣ_t) of symmetrized Σ_t with eigenvalues floored at ``floor``.

    Σ − floor·I positive definite means no eigenvalue is floored: then the inverse comes from
    a Cholesky factor, far cheaper than an eigendecomposition. Otherwise an eigendecomposition
    floors it. Either way the result is that of the floored eigendecomposition (TrackingCost's
    docstring); the propagated covariances of the MPC take the fast path at every step but
    the first.
    """
    n, d = sigma.shape[0], sigma.shape[1]
    precision = np.empty((n, d, d))
    log_normalizer = np.empty(n)
    sym = np.empty((d, d))
    shifted = np.empty((d, d))
    lower = np.zeros((d, d))
    inv_lower = np.zeros((d, d))
    log_2pi = math.log(2.0 * math.pi)
    for t in range(n):
        for i in range(d):
            for j in range(d):
                sym[i, j] = 0.5 * (sigma[t, i, j] + sigma[t, j, i])
                shifted[i, j] = sym[i, j] - (floor if i == j else 0.0)
        if cholesky_into(shifted, lower) and cholesky_into(sym, lower):
            logdet = 0.0
            for i in range(d):
                logdet += 2.0 * math.log(lower[i, i])
                inv_lower[i, i] = 1.0 / lower[i, i]
                for j in range(i):
                    s = 0.0
                    for k in range(j, i):
                        s -= lower[i, k] * inv_lower[k, j]
                    inv_lower[i, j] = s / lower[i, i]
            for i in range(d):
                for j in range(i, d):
                    s = 0.0
                    for k in range(j, d):
                        s += inv_lower[k, i] * inv_lower[k, j]
                    precision[t, i, j] = s
                    precision[t, j, i] = s
        else:
            values, vectors = np.linalg.eigh(sym)
            logdet = 0.0
            for k in range(d):
                values[k] = max(values[k], floor)
                logdet += math.log(values[k])
            for i in range(d):
                for j in range(i, d):
                    s = 0.0
                    for k in range(d):
                        s += vectors[i, k] * vectors[j, k] / values[k]
                    precision[t, i, j] = s
                    precision[t, j, i] = s
        log_normalizer[t] = 0.5 * (d * log_2pi + logdet)
    return precision, log_normalizer


class TrackingCost:
    """The tracking part of the MPC's surrogate cost, paper eq. (5) (docs/algorithm.md §6.2):

    ℓ̃_t(x) = −log N(x_t; μ_t, Σ_t) = ½ δᵀ Σ_t⁻¹ δ + ½ log det(2π Σ_t),  δ = x_t ⊖ μ_t,

    in the 12-D error state: position, velocity and rate differences and the attitude
    quat_error(q_t, q_μ) = log(q_μ⁻¹ ⊗ q_t) (either sign of either quaternion; quaternions are
    normalized first). No control term (ν = 0 here; the policy and dual terms are separate).

    Derivatives at X_t along q_t ⊗ exp(δθ): with J = ∂δ/∂δx = diag(I₆, J_r⁻¹(φ), I₃) (the
    inverse right Jacobian of SO(3) at φ = δ_att, exact) the gradient is Jᵀ Σ⁻¹ δ (exact) and
    the Hessian the Gauss–Newton Jᵀ Σ⁻¹ J (PSD; it drops the second derivative of the log
    map, which vanishes with δ). At x = μ both reduce to 0 and Σ⁻¹.

    Σ is symmetrized and its eigenvalues are floored at variance_floor (VARIANCE_FLOOR by
    default) before inversion, which makes a singular or slightly indefinite Σ usable and the
    cost finite; log det uses the floored eigenvalues. Error components beyond DELTA_LIMIT are
    saturated, so the cost is finite for any finite input. The factorization happens here,
    once: the MPC evaluates the term ~10 times per control step.
    """

    def __init__(self, mu: np.ndarray, sigma: np.ndarray,
                 variance_floor: float = VARIANCE_FLOOR):
        mu = np.array(mu, dtype=np.float64)
        sigma = np.array(sigma, dtype=np.float64)
        if mu.ndim != 2 or mu.shape[1] != STATE.size:
            raise ValueError(f"TrackingCost: mu must have shape (T+1, 13), got {mu.shape}")
        if sigma.shape != (mu.shape[0], ERROR_SIZE, ERROR_SIZE):
            raise ValueError(f"TrackingCost: sigma must have shape ({mu.shape[0]}, 12, 12), "
                             f"got {sigma.shape}")
        if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(sigma))):
            raise ValueError("TrackingCost: mu and sigma must be finite")
        if not (math.isfinite(variance_floor) and variance_floor > 0.0):
            raise ValueError(f"TrackingCost: variance_floor must be > 0, got {variance_floor!r}")
        precision, log_normalizer = _floored_precision(np.ascontiguousarray(sigma),
                                                       float(variance_floor))
        self.mu = mu
        """Means μ_t (T+1, 13)."""
        self.precision = precision
        """Σ_t⁻¹ (T+1, 12, 12) after the eigenvalue floor."""
        self.log_normalizer = log_normalizer
        """½ log det(2π Σ_t) (T+1,) after the eigenvalue floor."""

    def _check(self, X: np.ndarray, U: np.ndarray) -> None:
        if X.shape[0] != self.mu.shape[0] or U.shape[0] != X.shape[0] - 1:
            raise ValueError(f"TrackingCost over {self.mu.shape[0]} states got X {X.shape}, "
                             f"U {U.shape}")

    def value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Per-step −log N(x_t; μ_t, Σ_t) (T+1,)."""
        self._check(X, U)
        return _tracking_kernel(X, self.mu, self.precision, self.log_normalizer, False)[0]

    def expand(self, X: np.ndarray, U: np.ndarray) -> QuadraticExpansion:
        """Exact gradient and Gauss–Newton Hessian (class docstring); lu, luu, lux are 0."""
        self._check(X, U)
        costs, lx, lxx = _tracking_kernel(X, self.mu, self.precision, self.log_normalizer,
                                          True)
        steps = U.shape[0]
        return QuadraticExpansion(costs, lx, np.zeros((steps, 4)), lxx, np.zeros((steps, 4, 4)),
                                  np.zeros((steps, 4, 12)))
