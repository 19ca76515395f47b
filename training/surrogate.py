"""The policy terms of the trajectory costs: −ν_t log π̂(u|x) − uᵀλ_t (paper eq. (3) and (5)).

docs/algorithm.md §2.1–2.3 and §6.2. The linearized policy π̂_t(u|x) = N(K̄_t y(x) + k̄_t, S̄_t) acts
on the 12-D state features y(x) = (p, v, log q, ω) (``policy_features``): the attitude enters
as the rotation vector of q, so the features are global (one GMM over every condition,
docs/algorithm.md §3.1) and smooth for the near-level attitudes flown here.

The term is a cost term of ``groundstation.expansion`` (value + QuadraticExpansion), so the
offline iLQG adds it to the task cost ℓ (eq. (3)) and the MPC adds it to the tracking cost or
to ℓ (eq. (5), variants mpc-surrogate and mpc-true-cost) with ``CostSum``, unchanged code.
With r = u − K̄ y − k̄, P = S̄⁻¹ and J = ∂y/∂δx = diag(I₆, J_r⁻¹(log q), I₃):

    l   = ν (½ rᵀ P r + ½ log det 2πS̄) − λᵀu
    l_u = ν P r − λ,   l_x = −ν Jᵀ K̄ᵀ P r,
    l_uu = ν P,        l_ux = −ν P K̄ J,   l_xx = ν Jᵀ K̄ᵀ P K̄ J  (Gauss–Newton: the second
    derivative of the log map, which vanishes with r, is dropped; PSD).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.core.quaternion import rotvec_right_jacobian_inverse_into
from groundstation.expansion import QuadraticExpansion

FEATURE_SIZE = 12
"""Length of the state features y(x)."""


@njit(cache=True)
def _log_and_jacobian(q):
    """(φ = log q (3,), J_r⁻¹(φ) (3, 3)) of a unit quaternion, sign chosen so that |φ| ≤ π."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    vn = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 if vn < 1e-12 else 2.0 * math.atan2(vn, w) / vn
    phi = np.array([x * scale, y * scale, z * scale])
    jac = np.empty((3, 3))
    rotvec_right_jacobian_inverse_into(phi[0], phi[1], phi[2], jac)
    return phi, jac


@njit(cache=True)
def _features(X):
    """y (n, 12) and the attitude block of ∂y/∂δx (n, 3, 3) of states X (n, 13)."""
    n = X.shape[0]
    y = np.empty((n, 12))
    att = np.empty((n, 3, 3))
    for t in range(n):
        y[t, 0:6] = X[t, 0:6]
        phi, jac = _log_and_jacobian(X[t, 6:10])
        y[t, 6:9] = phi
        att[t] = jac
        y[t, 9:12] = X[t, 10:13]
    return y, att


def policy_features(X: np.ndarray) -> np.ndarray:
    """y(x) = (p, v, log q, ω) of states X (..., 13) → (..., 12)."""
    X = np.asarray(X, dtype=np.float64)
    flat = X.reshape(-1, X.shape[-1])
    return _features(np.ascontiguousarray(flat))[0].reshape(X.shape[:-1] + (FEATURE_SIZE,))


@dataclass(frozen=True, eq=False)
class PolicyTerm:
    """ν_t · (−log π̂_t(u|x)) − λ_tᵀu over T steps (module docstring); no final-state cost.

    K (T, 4, 12), k (T, 4), precision (T, 4, 4) = S̄⁻¹ and log_normalizer (T,) = ½ log det 2πS̄
    describe π̂; nu (T,) ≥ 0 and lam (T, 4) are the duals. ``window(t0, steps)`` is the term
    over [t0, t0 + steps) for the MPC.
    """

    K: np.ndarray
    k: np.ndarray
    precision: np.ndarray
    log_normalizer: np.ndarray
    nu: np.ndarray
    lam: np.ndarray

    @classmethod
    def from_policy(cls, K, k, S, nu, lam) -> PolicyTerm:
        """The term of π̂ = N(K y + k, S) with duals ν, λ; ValueError for a bad shape or S."""
        K, k, S, nu, lam = (np.asarray(a, dtype=np.float64) for a in (K, k, S, nu, lam))
        steps = K.shape[0]
        for name, value, shape in (("K", K, (steps, 4, FEATURE_SIZE)), ("k", k, (steps, 4)),
                                   ("S", S, (steps, 4, 4)), ("nu", nu, (steps,)),
                                   ("lam", lam, (steps, 4))):
            if value.shape != shape:
                raise ValueError(f"PolicyTerm: {name} has shape {value.shape}, expected {shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"PolicyTerm: {name} is not finite")
        if np.any(nu < 0):
            raise ValueError("PolicyTerm: nu must be >= 0")
        chol = np.linalg.cholesky(0.5 * (S + np.swapaxes(S, 1, 2)))  # LinAlgError if not PD
        inv_chol = np.linalg.inv(chol)
        precision = np.swapaxes(inv_chol, 1, 2) @ inv_chol
        log_normalizer = (np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
                          + 2.0 * math.log(2.0 * math.pi))
        return cls(K, k, precision, log_normalizer, nu, lam)

    @property
    def steps(self) -> int:
        """T, the number of controls covered."""
        return self.K.shape[0]

    def window(self, t0: int, steps: int) -> PolicyTerm:
        """The term over steps [t0, t0 + steps) (a view)."""
        if t0 < 0 or t0 + steps > self.steps:
            raise ValueError(f"PolicyTerm over {self.steps} steps has no window "
                             f"[{t0}, {t0 + steps})")
        s = slice(t0, t0 + steps)
        return PolicyTerm(self.K[s], self.k[s], self.precision[s], self.log_normalizer[s],
                          self.nu[s], self.lam[s])

    def _residual(self, X: np.ndarray, U: np.ndarray):
        if X.shape[0] != self.steps + 1 or U.shape != (self.steps, 4):
            raise ValueError(f"PolicyTerm over {self.steps} steps got X {X.shape}, U {U.shape}")
        y, att = _features(np.ascontiguousarray(X[:-1], dtype=np.float64))
        r = U - np.einsum("tij,tj->ti", self.K, y) - self.k
        return r, att

    def value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Per-step cost (T+1,); the final entry is 0."""
        r, _ = self._residual(X, U)
        quad = 0.5 * np.einsum("ti,tij,tj->t", r, self.precision, r)
        costs = np.zeros(self.steps + 1)
        costs[:-1] = self.nu * (quad + self.log_normalizer) - np.einsum("ti,ti->t", self.lam, U)
        return costs

    def expand(self, X: np.ndarray, U: np.ndarray) -> QuadraticExpansion:
        """Exact gradients, exact l_uu and l_ux, Gauss–Newton l_xx (module docstring)."""
        r, att = self._residual(X, U)
        steps = self.steps
        nu = self.nu[:, None]
        pr = np.einsum("tij,tj->ti", self.precision, r)
        kj = self.K.copy()  # K̄ J: only the attitude columns change
        kj[:, :, 6:9] = self.K[:, :, 6:9] @ att
        e = QuadraticExpansion.zeros(steps)
        e.l[:-1] = self.nu * (0.5 * np.einsum("ti,ti->t", r, pr) + self.log_normalizer) \
            - np.einsum("ti,ti->t", self.lam, U)
        e.lu[:] = nu * pr - self.lam
        e.lx[:-1] = -nu * np.einsum("tij,ti->tj", kj, pr)
        e.luu[:] = self.nu[:, None, None] * self.precision
        pk = self.precision @ kj
        e.lux[:] = -self.nu[:, None, None] * pk
        e.lxx[:-1] = self.nu[:, None, None] * (np.swapaxes(kj, 1, 2) @ pk)
        return e
