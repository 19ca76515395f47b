"""Forward propagation of state means and covariances under a linear-Gaussian controller.

docs/algorithm.md §2.6, the recurrence of the paper's §IV-B: with the error-state linearization
(F_t, G_t) about the nominal x̂_t and the controller u = û_t + K_t (x ⊖ x̂_t) + noise of
covariance S_t = Q_uu,t⁻¹,

    dmu_{t+1}    = (F_t + G_t K_t) dmu_t
    Sigma_{t+1}  = (F_t + G_t K_t) Sigma_t (F_t + G_t K_t)^T + G_t S_t G_t^T + W,

and mu_t = x̂_t ⊕ dmu_t. W is the process noise (never zero, so Sigma stays full rank).
The MPC starts from the measured state (dmu_t = x_t ⊖ x̂_t, Sigma_t = 0); the surrogate cost of
C starts from the condition's initial distribution.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from groundstation.model import state_retract

DEFAULT_PROCESS_NOISE = np.array([1e-5, 1e-5, 1e-5, 4e-4, 4e-4, 4e-4,
                                  1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3])
"""Diagonal of W per 0.05 s step in the error state (m², (m/s)², rad², (rad/s)²): wide enough
that Σ_t' is full rank, narrow enough that the tracking MPC keeps to its trajectory
(docs/decisions.md §3)."""


@njit(cache=True)
def closed_loop(f, g, gains, quu, w_diag):
    """Per-step A_t = F_t + G_t K_t and N_t = G_t Q_uu,t⁻¹ G_tᵀ + W (T, 12, 12) each.

    They depend on the offline controller only, so the MPC computes them once per episode
    and each control step's propagation is two 12 × 12 products per step.
    """
    steps = f.shape[0]
    a = np.empty((steps, 12, 12))
    n = np.empty((steps, 12, 12))
    w = np.diag(w_diag)
    for t in range(steps):
        a[t] = f[t] + g[t] @ gains[t]
        noise = g[t] @ np.linalg.inv(quu[t]) @ g[t].T + w
        n[t] = 0.5 * (noise + noise.T)
    return a, n


@njit(cache=True)
def propagate(xs_nominal, a, n, t0, d0, sigma0, horizon):
    """Means (horizon+1, 13) and covariances (horizon+1, 12, 12) from step t0.

    a, n from ``closed_loop``. Index 0 is step t0 itself (x̂_t0 ⊕ d0, sigma0); the horizon is
    clipped at the end of the nominal (docs/decisions.md §11).
    """
    steps = min(horizon, a.shape[0] - t0)
    mus = np.empty((steps + 1, 13))
    sigmas = np.empty((steps + 1, 12, 12))
    d = d0.copy()
    d_next = np.empty(12)
    sigma = sigma0.copy()
    sa = np.empty((12, 12))  # Σ Aᵀ
    mus[0] = state_retract(xs_nominal[t0], d)
    sigmas[0] = sigma
    for i in range(steps):
        at = a[t0 + i]
        nt = n[t0 + i]
        for r in range(12):
            s = 0.0
            for k in range(12):
                s += at[r, k] * d[k]
            d_next[r] = s
            for c in range(12):
                s = 0.0
                for k in range(12):
                    s += sigma[r, k] * at[c, k]
                sa[r, c] = s
        for r in range(12):
            d[r] = d_next[r]
            for c in range(r, 12):
                s = nt[r, c]
                for k in range(12):
                    s += at[r, k] * sa[k, c]
                sigma[r, c] = s
        for r in range(12):
            for c in range(r):
                sigma[r, c] = sigma[c, r]
        mus[i + 1] = state_retract(xs_nominal[t0 + i + 1], d)
        sigmas[i + 1] = sigma
    return mus, sigmas
