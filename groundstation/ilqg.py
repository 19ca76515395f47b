"""Iterative LQG / DDP on the nominal model: one solver for offline and receding-horizon use.

Paper §IV-A; docs/algorithm.md §2 and §5. Each iteration linearizes the model along the nominal
trajectory in the 12-D error state, expands the cost to second order, runs the LQR backward
pass with Levenberg–Marquardt regularization of Q_uu (Tassa's schedule, docs/algorithm.md §5.2) and
a backtracking line search on the forward pass u = û + α k + K (x ⊖ x̂). It returns the
time-varying linear-Gaussian controller (K_t, k_t, Q_uu,t) with the nominal trajectory; the
controller's covariance is Q_uu⁻¹ (docs/algorithm.md §2.4, ν = 1).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from groundstation.model import Model, rollout_feedback, state_difference, tangent_out
from groundstation.smallmat import cholesky_into, cholesky_solve_into

log = logging.getLogger(__name__)

LINE_SEARCH_ALPHAS = 10.0 ** np.linspace(0.0, -3.0, 11)
"""Step sizes tried in order (Tassa's iLQG.m default)."""


@dataclass(frozen=True)
class SolverSettings:
    """Iteration limits and regularization (docs/algorithm.md §5.2 defaults unless noted)."""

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
        """(K (4,13), k (4,), Q_uu (4,4)) with mean u = K x + k near x̂_t (docs/design.md §5)."""
        k13 = self.gains[t] @ tangent_out(self.xs[t])
        k_abs = self.us[t] - k13 @ self.xs[t]
        return k13, k_abs, self.quu[t]

    def control(self, t: int, x: np.ndarray) -> np.ndarray:
        """The controller's mean action at state x: û_t + K_t (x ⊖ x̂_t)."""
        return self.us[t] + self.gains[t] @ state_difference(x, self.xs[t])


@njit(cache=True, inline="always")
def _add_four_rows(out, r, c0, c1, c2, c3, b, k):
    """out[r + i, :] += c_i b[k, :] for i = 0..3, in one pass over row k of b (backward_pass:
    a pass that long the compiler vectorizes)."""
    for j in range(b.shape[1]):
        y = b[k, j]
        out[r, j] += c0 * y
        out[r + 1, j] += c1 * y
        out[r + 2, j] += c2 * y
        out[r + 3, j] += c3 * y


@njit(cache=True)
def backward_pass(f, g, lx, lu, lxx, luu, lux, mu):
    """LQR backward pass in the error state; (K, k, Quu, dV, ok).

    Q_uu is regularized by mu I (docs/algorithm.md §5.2, type 1); ok is False when Q_uu + mu I is
    not positive definite at some step (the caller raises mu and repeats). Every product is a
    loop over preallocated buffers, not temporaries and BLAS calls (docs/decisions.md §23).
    The second-order terms are one 16x16 block Q = l + [F G]ᵀ Vxx [F G] = [Qxx Qxu; Qux Quu]
    (Qxu is not needed), four rows per pass over its 16 columns: loops of that length the
    compiler vectorizes (shorter ones it unrolls into scalar code). Each entry still sums its
    terms from l in ascending k, so the result is that of the textbook dot products to the bit.
    """
    steps = f.shape[0]
    nx, nu = 12, 4
    nz = nx + nu
    gains = np.zeros((steps, nu, nx))
    ff = np.zeros((steps, nu))
    quu_out = np.zeros((steps, nu, nu))
    dv = np.zeros(2)
    vx = lx[steps].copy()
    vxx = lxx[steps].copy()
    qx = np.empty(nx)
    qu = np.empty(nu)
    fg = np.empty((nx, nz))  # [F G]
    vfg = np.empty((nx, nz))  # Vxx [F G]
    q = np.empty((nz, nz))  # [Qxx Qxu; Qux Quu]
    qxx = q[:nx, :nx]
    qux = q[nx:, :nx]
    quu = q[nx:, nx:]
    chol = np.zeros((nu, nu))
    quu_reg = np.empty((nu, nu))  # Q_uu + mu I
    rhs = np.empty((nu, nx + 1))
    sol = np.empty((nu, nx + 1))
    quu_k = np.empty(nu)
    quu_big_k = np.empty((nu, nx))
    for t in range(steps - 1, -1, -1):
        ft = f[t]
        gt = g[t]
        for k in range(nx):
            for j in range(nx):
                fg[k, j] = ft[k, j]
            for j in range(nu):
                fg[k, nx + j] = gt[k, j]
        # Vxx [F G], then Q = l + [F G]ᵀ (Vxx [F G]): rows r..r + 3 per pass (docstring).
        for r in range(0, nx, 4):
            for i in range(r, r + 4):
                for j in range(nz):
                    vfg[i, j] = 0.0
            for k in range(nx):
                _add_four_rows(vfg, r, vxx[r, k], vxx[r + 1, k], vxx[r + 2, k],
                               vxx[r + 3, k], fg, k)
        for i in range(nx):
            for j in range(nx):
                q[i, j] = lxx[t, i, j]
        for i in range(nu):
            for j in range(nx):
                q[nx + i, j] = lux[t, i, j]
            for j in range(nu):
                q[nx + i, nx + j] = luu[t, i, j]
        for r in range(0, nz, 4):  # Qxx, Qxu rows (r < 12), Qux, Quu rows (r = 12)
            for k in range(nx):
                _add_four_rows(q, r, fg[k, r], fg[k, r + 1], fg[k, r + 2], fg[k, r + 3], vfg,
                               k)
        for i in range(nx):  # Fᵀ Vxx F is symmetric: mirror the upper triangle
            for j in range(i):
                qxx[i, j] = qxx[j, i]
        for i in range(nu):
            for j in range(i):
                quu[i, j] = quu[j, i] = 0.5 * (quu[i, j] + quu[j, i])
        for i in range(nx):
            s = lx[t, i]
            for k in range(nx):
                s += ft[k, i] * vx[k]
            qx[i] = s
        for i in range(nu):
            s = lu[t, i]
            for k in range(nx):
                s += gt[k, i] * vx[k]
            qu[i] = s
        for i in range(nu):
            for j in range(nu):
                quu_reg[i, j] = quu[i, j] + (mu if i == j else 0.0)
        if not cholesky_into(quu_reg, chol):  # not PD: the caller raises mu
            return gains, ff, quu_out, dv, False
        for i in range(nu):
            for j in range(nx):
                rhs[i, j] = qux[i, j]
            rhs[i, nx] = qu[i]
        cholesky_solve_into(chol, rhs, sol)
        for i in range(nu):
            ff[t, i] = -sol[i, nx]
            for j in range(nx):
                gains[t, i, j] = -sol[i, j]
            for j in range(nu):
                quu_out[t, i, j] = quu_reg[i, j]
        big_k = gains[t]
        k_t = ff[t]
        # dV and the value: Vx = Qx + Kᵀ Quu k + Kᵀ Qu + Quxᵀ k,
        # Vxx = Qxx + Kᵀ Quu K + Kᵀ Qux + Quxᵀ K (upper triangles, mirrored).
        for i in range(nu):
            s = 0.0
            for j in range(nu):
                s += quu[i, j] * k_t[j]
            quu_k[i] = s
            dv[0] += k_t[i] * qu[i]
            dv[1] += 0.5 * k_t[i] * s
        for i in range(nu):
            for j in range(nx):
                s = 0.0
                for m in range(nu):
                    s += quu[i, m] * big_k[m, j]
                quu_big_k[i, j] = s
        for i in range(nx):
            s = qx[i]
            for m in range(nu):
                s += big_k[m, i] * (quu_k[m] + qu[m]) + qux[m, i] * k_t[m]
            vx[i] = s
            for j in range(i, nx):
                s = qxx[i, j]
                for m in range(nu):
                    s += (big_k[m, i] * quu_big_k[m, j] + big_k[m, i] * qux[m, j]
                          + qux[m, i] * big_k[m, j])
                vxx[i, j] = s
        for i in range(nx):  # symmetric by construction: mirror the upper triangle
            for j in range(i):
                vxx[i, j] = vxx[j, i]
    return gains, ff, quu_out, dv, True


@njit(cache=True)
def _all_finite(a):
    """np.all(np.isfinite(a)) without the temporary array (docs/decisions.md §23)."""
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True


class ILQG:
    """iLQG on a Model and a cost with value(xs, us) and expand(xs, us)."""

    def __init__(self, model: Model, settings: SolverSettings | None = None):
        self.model = model
        self.settings = settings or SolverSettings()
        self._packed = model.packed
        self._h = model.dt / model.substeps

    def total_cost(self, cost, xs, us) -> float:
        """Sum of per-step costs (inf for a non-finite trajectory)."""
        if not _all_finite(xs):
            return math.inf
        return float(cost.value(xs, us).sum())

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
        x0 = np.asarray(x0, dtype=np.float64)
        us = np.clip(np.asarray(us_init, dtype=np.float64), model.u_low, model.u_high)
        bias = np.zeros(12) if bias is None else np.asarray(bias, dtype=np.float64)
        xs = model.rollout(x0, us, self._packed, bias)
        j = self.total_cost(cost, xs, us)
        mu_value = st.mu_init if mu is None else mu
        d_mu = 1.0
        steps = us.shape[0]
        gains = np.zeros((steps, 4, 12))
        ff = np.zeros((steps, 4))
        quu = np.repeat(np.eye(4)[None], steps, axis=0)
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
            grad = float((np.abs(ff) / (np.abs(us) + 1.0)).max(axis=1).mean())
            if grad < st.tol_grad and mu_value < 1e-5:
                converged = True
                break
            accepted = False
            for alpha in LINE_SEARCH_ALPHAS:
                xs_new, us_new = rollout_feedback(x0, xs, us, ff, gains, alpha, self._packed,
                                                  self._h, model.substeps, model.u_low,
                                                  model.u_high, bias)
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
                if ok:
                    break
                if reg > st.mu_max:
                    raise FloatingPointError("iLQG final pass: Q_uu not positive definite at "
                                             "any regularization (mu > 1e10)")
                reg = max(10.0 * reg, st.mu_min)
        return Solution(xs=xs, us=us, gains=gains, feedforward=ff, quu=quu, cost=j,
                        iterations=done, converged=converged, mu=mu_value, history=history)
