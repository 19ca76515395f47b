"""Iterative LQG / DDP on the nominal model: one solver for offline and receding-horizon use.

Paper §IV-A; reference §2 and §5. Each iteration linearizes the model along the nominal
trajectory in the 12-D error state, expands the cost to second order, runs the LQR backward
pass with Levenberg–Marquardt regularization of Q_uu (Tassa's schedule, reference §5.2) and a
backtracking line search on the forward pass u = û + α k + K (x ⊖ x̂). It returns the
time-varying linear-Gaussian controller (K_t, k_t, Q_uu,t) with the nominal trajectory; the
controller's covariance is Q_uu⁻¹ (reference §2.4, ν = 1).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from groundstation.model import Model, rollout_feedback, state_difference, tangent_out

log = logging.getLogger(__name__)

LINE_SEARCH_ALPHAS = 10.0 ** np.linspace(0.0, -3.0, 11)
"""Step sizes tried in order (Tassa's iLQG.m default)."""


@dataclass(frozen=True)
class SolverSettings:
    """Iteration limits and regularization (reference §5.2 defaults unless noted)."""

    max_iterations: int = 100
    """Iterations at most (offline); MPC uses a few per control step."""
    tol_cost: float = 1e-4
    """Stop when an accepted step lowers the cost by less than this fraction (Tassa's tolFun
    1e-7 is absolute, for costs of order 1; the task cost is of order 1e4)."""
    tol_grad: float = 1e-4
    """Stop when the feedforward terms are this small relative to the controls."""
    mu_init: float = 1.0
    """Initial Levenberg–Marquardt regularization of Q_uu."""
    mu_min: float = 1e-6
    """Below this the regularization is 0."""
    mu_max: float = 1e10
    """Give up above this."""
    mu_factor: float = 1.6
    """Growth factor of the regularization."""


@dataclass
class Solution:
    """A nominal trajectory with its time-varying linear-Gaussian controller."""

    xs: np.ndarray
    """Nominal states (T+1, 13)."""
    us: np.ndarray
    """Nominal controls (T, 4)."""
    gains: np.ndarray
    """Feedback K_t (T, 4, 12) on the error state x ⊖ x̂_t."""
    feedforward: np.ndarray
    """Last backward pass's k_t (T, 4) (zero at convergence)."""
    quu: np.ndarray
    """Q_uu,t (T, 4, 4): the controller's precision."""
    cost: float
    """Total cost of the nominal trajectory."""
    iterations: int = 0
    """Iterations run."""
    converged: bool = False
    """A tolerance was met."""
    mu: float = 0.0
    """Regularization at the end (warm start of the next solve)."""
    history: list[float] = field(default_factory=list)
    """Cost after each accepted iteration."""

    def absolute_controller(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K (4,13), k (4,), Q_uu (4,4)) with mean u = K x + k near x̂_t (DESIGN §5 form)."""
        k13 = self.gains[t] @ tangent_out(self.xs[t])
        k_abs = self.us[t] - k13 @ self.xs[t]
        return k13, k_abs, self.quu[t]

    def control(self, t: int, x: np.ndarray) -> np.ndarray:
        """The controller's mean action at state x: û_t + K_t (x ⊖ x̂_t)."""
        return self.us[t] + self.gains[t] @ state_difference(x, self.xs[t])


@njit(cache=True)
def _mm(a, b):
    """a @ b by loops: faster than BLAS for these 4..12-wide blocks."""
    n, k = a.shape
    m = b.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for p in range(k):
            aip = a[i, p]
            if aip != 0.0:
                for j in range(m):
                    out[i, j] += aip * b[p, j]
    return out


@njit(cache=True)
def _mtm(a, b):
    """a^T @ b by loops."""
    k, n = a.shape
    m = b.shape[1]
    out = np.zeros((n, m))
    for p in range(k):
        for i in range(n):
            api = a[p, i]
            if api != 0.0:
                for j in range(m):
                    out[i, j] += api * b[p, j]
    return out


@njit(cache=True)
def _mtv(a, v):
    """a^T @ v by loops."""
    k, n = a.shape
    out = np.zeros(n)
    for p in range(k):
        vp = v[p]
        for i in range(n):
            out[i] += a[p, i] * vp
    return out


@njit(cache=True)
def backward_pass(f, g, lx, lu, lxx, luu, lux, mu):
    """LQR backward pass in the error state; (K, k, Quu, dV, ok).

    Q_uu is regularized by mu I (reference §5.2, type 1); ok is False when Q_uu + mu I is not
    positive definite at some step (the caller raises mu and repeats).
    """
    steps = f.shape[0]
    gains = np.zeros((steps, 4, 12))
    ff = np.zeros((steps, 4))
    quu_out = np.zeros((steps, 4, 4))
    dv = np.zeros(2)
    vx = lx[steps].copy()
    vxx = lxx[steps].copy()
    for t in range(steps - 1, -1, -1):
        ft = f[t]
        gt = g[t]
        qx = lx[t] + _mtv(ft, vx)
        qu = lu[t] + _mtv(gt, vx)
        vxx_f = _mm(vxx, ft)
        qxx = lxx[t] + _mtm(ft, vxx_f)
        qux = lux[t] + _mtm(gt, vxx_f)
        quu = luu[t] + _mtm(gt, _mm(vxx, gt))
        quu = 0.5 * (quu + quu.T)
        reg = quu.copy()
        for i in range(4):
            reg[i, i] += mu
        # Cholesky by hand (4x4): a Q_uu that is not positive definite must return, not raise.
        chol = np.zeros((4, 4))
        for i in range(4):
            for j in range(i + 1):
                s = reg[i, j]
                for m in range(j):
                    s -= chol[i, m] * chol[j, m]
                if i == j:
                    if s <= 0.0:
                        return gains, ff, quu_out, dv, False
                    chol[i, i] = math.sqrt(s)
                else:
                    chol[i, j] = s / chol[j, j]
        rhs = np.empty((4, 13))
        rhs[:, :12] = qux
        rhs[:, 12] = qu
        sol = _chol_solve(chol, rhs)
        k_t = -sol[:, 12]
        big_k = -sol[:, :12]
        gains[t] = big_k
        ff[t] = k_t
        quu_out[t] = reg
        quu_k = quu @ k_t
        dv[0] += k_t @ qu
        dv[1] += 0.5 * k_t @ quu_k
        vx = qx + _mtv(big_k, quu_k) + _mtv(big_k, qu) + _mtv(qux, k_t)
        kt_quu = _mtm(big_k, quu)
        vxx = qxx + _mm(kt_quu, big_k) + _mtm(big_k, qux) + _mtm(qux, big_k)
        vxx = 0.5 * (vxx + vxx.T)
    return gains, ff, quu_out, dv, True


@njit(cache=True)
def _chol_solve(chol, rhs):
    """Solve (L L^T) X = rhs for lower-triangular L (4x4)."""
    n = chol.shape[0]
    y = np.empty_like(rhs)
    for c in range(rhs.shape[1]):
        for i in range(n):
            s = rhs[i, c]
            for m in range(i):
                s -= chol[i, m] * y[m, c]
            y[i, c] = s / chol[i, i]
        for i in range(n - 1, -1, -1):
            s = y[i, c]
            for m in range(i + 1, n):
                s -= chol[m, i] * y[m, c]
            y[i, c] = s / chol[i, i]
    return y


class ILQG:
    """iLQG on a Model and a cost with value(xs, us) and expand(xs, us)."""

    def __init__(self, model: Model, settings: SolverSettings | None = None):
        self.model = model
        self.settings = settings or SolverSettings()
        self._packed = model.packed
        self._h = model.dt / model.substeps

    def total_cost(self, cost, xs, us) -> float:
        """Sum of per-step costs (inf for a non-finite trajectory)."""
        if not np.all(np.isfinite(xs)):
            return math.inf
        return float(np.sum(cost.value(xs, us)))

    def solve(self, cost, x0, us_init, max_iterations: int | None = None, mu: float | None = None,
              bias=None, final_pass: bool = False) -> Solution:
        """Optimize the controls from x0, starting at us_init (T, 4).

        ``bias`` (12,) is added to every model step in the error state (the MPC's estimate of
        the model error; None for the plain model). ``final_pass`` re-runs the backward pass
        at the returned trajectory, so that its controller (K, Q_uu) belongs to it rather
        than to the trajectory before the last step (offline use: the controller is reused).
        """
        st = self.settings
        iterations = st.max_iterations if max_iterations is None else max_iterations
        model = self.model
        us = np.clip(np.asarray(us_init, dtype=np.float64), model.u_low, model.u_high)
        bias = np.zeros(12) if bias is None else np.asarray(bias, dtype=np.float64)
        xs = model.rollout(x0, us, self._packed, bias)
        j = self.total_cost(cost, xs, us)
        mu_value = st.mu_init if mu is None else mu
        d_mu = 1.0
        steps = us.shape[0]
        gains = np.zeros((steps, 4, 12))
        ff = np.zeros((steps, 4))
        quu = np.zeros((steps, 4, 4))
        quu[:, range(4), range(4)] = 1.0
        history = [j]
        converged = False
        done = 0
        while done < iterations:
            done += 1
            f, g = model.linearize(xs, us, self._packed)
            e = cost.expand(xs, us)
            while True:
                gains, ff, quu, dv, ok = backward_pass(f, g, e.lx, e.lu, e.lxx, e.luu, e.lux,
                                                       mu_value)
                if ok:
                    break
                d_mu = max(d_mu * st.mu_factor, st.mu_factor)
                mu_value = max(mu_value * d_mu, st.mu_min)
                if mu_value > st.mu_max:
                    raise FloatingPointError("iLQG: Q_uu not positive definite at any "
                                             "regularization (mu > 1e10)")
            grad = float(np.mean(np.max(np.abs(ff) / (np.abs(us) + 1.0), axis=1)))
            if grad < st.tol_grad and mu_value < 1e-5:
                converged = True
                break
            accepted = False
            for alpha in LINE_SEARCH_ALPHAS:
                xs_new, us_new = rollout_feedback(np.asarray(x0, float), xs, us, ff, gains,
                                                  alpha, self._packed, self._h, model.substeps,
                                                  model.u_low, model.u_high, bias)
                j_new = self.total_cost(cost, xs_new, us_new)
                expected = -(alpha * dv[0] + alpha * alpha * dv[1])
                if expected > 0 and (j - j_new) / expected > 0.0:
                    accepted = True
                    break
            if accepted:
                d_mu = min(d_mu / st.mu_factor, 1.0 / st.mu_factor)
                mu_value = mu_value * d_mu if mu_value * d_mu > st.mu_min else 0.0
                improvement = (j - j_new) / max(abs(j), 1e-12)
                xs, us, j = xs_new, us_new, j_new
                history.append(j)
                if improvement < st.tol_cost:
                    converged = True
                    break
            else:
                d_mu = max(d_mu * st.mu_factor, st.mu_factor)
                mu_value = max(mu_value * d_mu, st.mu_min)
                if mu_value > st.mu_max:
                    break
        if final_pass:
            f, g = model.linearize(xs, us, self._packed)
            e = cost.expand(xs, us)
            # The least regularization that keeps Q_uu positive definite, not the search's
            # last μ: a large μ left by failed line searches would make K_t weak and Q_uu
            # huge, and the propagated covariances (TrackingWindows) far too wide.
            reg = 0.0
            while True:
                gains, ff, quu, _, ok = backward_pass(f, g, e.lx, e.lu, e.lxx, e.luu, e.lux, reg)
                if ok or reg > st.mu_max:
                    break
                reg = max(10.0 * reg, st.mu_min)
        return Solution(xs=xs, us=us, gains=gains, feedforward=ff, quu=quu, cost=j,
                        iterations=done, converged=converged, mu=mu_value, history=history)
