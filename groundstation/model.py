"""The controllers' model of the vehicle in the 12-D error state (reference §9b).

Simulation keeps the 13-D state x = (p, v, q, w); linearization, covariances and costs use the
error state dx = (dp, dv, dtheta, dw) about a reference x_ref, with q = q_ref ⊗ exp(dtheta) (a
body-frame rotation vector on the tangent space of q). The discrete model is
``flightstack.core.dynamics`` with the *nominal* parameters (the vehicle flies the true ones).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.core.dynamics import integrate, model_trajectory_jacobians, rotor_targets
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.params import P_W_MIN, QuadrotorParams
from flightstack.core.quaternion import quat_error, quat_retract

ERROR_SIZE = 12
"""Length of the error state."""
STATE_SIZE = 13
"""Length of the state."""
CONTROL_SIZE = 4
"""Length of the control."""


@njit(cache=True)
def state_difference(x, x_ref):
    """dx = x ⊖ x_ref (12,): differences, attitude as quat_error(q, q_ref)."""
    d = np.empty(12)
    d[0:6] = x[0:6] - x_ref[0:6]
    d[6:9] = quat_error(x[6:10], x_ref[6:10])
    d[9:12] = x[10:13] - x_ref[10:13]
    return d


@njit(cache=True)
def state_retract(x_ref, d):
    """x = x_ref ⊕ dx: the inverse of state_difference."""
    x = np.empty(13)
    x[0:6] = x_ref[0:6] + d[0:6]
    x[6:10] = quat_retract(x_ref[6:10], d[6:9])
    x[10:13] = x_ref[10:13] + d[9:12]
    return x


@njit(cache=True)
def tangent_in(x):
    """E (13x12) = d(x ⊕ dx)/d(dx) at dx = 0; quaternion block 1/2 q ⊗ [0; I]."""
    e = np.zeros((13, 12))
    for i in range(6):
        e[i, i] = 1.0
    for i in range(3):
        e[10 + i, 9 + i] = 1.0
    w, a, b, c = x[6], x[7], x[8], x[9]
    e[6, 6:9] = np.array([-a, -b, -c]) * 0.5
    e[7, 6:9] = np.array([w, -c, b]) * 0.5
    e[8, 6:9] = np.array([c, w, -a]) * 0.5
    e[9, 6:9] = np.array([-b, a, w]) * 0.5
    return e


@njit(cache=True)
def tangent_out(x):
    """E+ (12x13) = d(x' ⊖ x)/dx' at x' = x; quaternion block 2 [q^-1 ⊗ dq]_vec."""
    e = np.zeros((12, 13))
    for i in range(6):
        e[i, i] = 1.0
    for i in range(3):
        e[9 + i, 10 + i] = 1.0
    w, a, b, c = x[6], x[7], x[8], x[9]
    e[6, 6:10] = np.array([-a, w, c, -b]) * 2.0
    e[7, 6:10] = np.array([-b, -c, w, a]) * 2.0
    e[8, 6:10] = np.array([-c, b, -a, w]) * 2.0
    return e


@njit(cache=True)
def _step(x, u, p, h, n):
    """One model step (rotors at the clipped command for the period, no contact)."""
    target, _ = rotor_targets(u, p, p[P_W_MIN])
    s = np.empty(17)
    s[:13] = x
    s[13:] = target
    return integrate(s, target, p, h, n, False, False)[:13]


@njit(cache=True)
def rollout_feedback(x0, x_ref, u_ref, k_ff, gains, alpha, p, h, n, u_low, u_high, bias):
    """Forward pass: u_t = clip(u_ref_t + alpha k_t + K_t (x_t ⊖ x_ref_t)); returns X, U.

    Every step adds ``bias`` (12,) in the error state: the MPC's estimate of the model error.
    """
    steps = u_ref.shape[0]
    xs = np.empty((steps + 1, 13))
    us = np.empty((steps, 4))
    xs[0] = x0
    for t in range(steps):
        d = state_difference(xs[t], x_ref[t])
        u = u_ref[t] + alpha * k_ff[t] + gains[t] @ d
        for i in range(4):
            u[i] = min(max(u[i], u_low), u_high)
        us[t] = u
        xs[t + 1] = state_retract(_step(xs[t], u, p, h, n), bias)
    return xs, us


@njit(cache=True)
def rollout_open_loop(x0, controls, p, h, n, bias):
    """X (T+1, 13) from x0 under the controls (T, 4), adding ``bias`` (12,) every step."""
    steps = controls.shape[0]
    xs = np.empty((steps + 1, 13))
    xs[0] = x0
    for t in range(steps):
        xs[t + 1] = state_retract(_step(xs[t], controls[t], p, h, n), bias)
    return xs


@dataclass(frozen=True)
class Model:
    """The nominal discrete model the ground station plans with."""

    params: QuadrotorParams
    """Nominal parameters (flightstack.core.params.nominal_model)."""
    substeps: int = 2
    """RK4 substeps per 0.05 s period (no motor lag: 2 are accurate, DESIGN leaves this open)."""
    dt: float = CONTROL_PERIOD_S
    """Control period."""

    @property
    def packed(self) -> np.ndarray:
        """Parameter vector of the kernels."""
        return self.params.packed()

    @property
    def u_low(self) -> float:
        """Lowest rotor speed command."""
        return self.params.min_speed_rad_s

    @property
    def u_high(self) -> float:
        """Highest rotor speed command."""
        return self.params.max_speed_rad_s

    @property
    def hover(self) -> np.ndarray:
        """Rotor speeds that hold the nominal weight."""
        return np.full(CONTROL_SIZE, self.params.hover_speed_rad_s)

    def rollout(self, x0, controls, packed=None, bias=None) -> np.ndarray:
        """States (T+1, 13) under open-loop controls (T, 4), plus a per-step bias (12,)."""
        p = self.packed if packed is None else packed
        b = np.zeros(ERROR_SIZE) if bias is None else np.asarray(bias, dtype=np.float64)
        return rollout_open_loop(np.asarray(x0, float), np.asarray(controls, float), p,
                                 self.dt / self.substeps, self.substeps, b)

    def predict(self, x, u, packed=None) -> np.ndarray:
        """One step of the nominal model (no bias)."""
        p = self.packed if packed is None else packed
        return _step(np.asarray(x, float), np.asarray(u, float), p, self.dt / self.substeps,
                     self.substeps)

    def linearize(self, xs, us, packed=None) -> tuple[np.ndarray, np.ndarray]:
        """Error-state Jacobians along a trajectory: F (T, 12, 12), G (T, 12, 4).

        F_t = E+(x_{t+1}) dF/dx E(x_t) with the exact RK4 Jacobians of the model step (a
        constant bias does not change them).
        """
        p = self.packed if packed is None else packed
        xs = np.ascontiguousarray(xs, dtype=np.float64)
        us = np.ascontiguousarray(us, dtype=np.float64)
        return _error_state_jacobians(xs[:us.shape[0]].copy(), us, p, self.dt, self.substeps)


@njit(cache=True)
def _error_state_jacobians(xs, us, p, dt, substeps):
    """Kernel of Model.linearize: the 13-D Jacobians mapped through the tangent maps."""
    x_next, fx, fu = model_trajectory_jacobians(xs, us, p, dt, substeps)
    steps = xs.shape[0]
    f = np.empty((steps, ERROR_SIZE, ERROR_SIZE))
    g = np.empty((steps, ERROR_SIZE, CONTROL_SIZE))
    m = np.empty((STATE_SIZE, ERROR_SIZE))
    for t in range(steps):
        _tangent_sandwich(fx[t], fu[t], tangent_in(xs[t]), tangent_out(x_next[t]), m, f[t],
                          g[t])
    return f, g


@njit(cache=True)
def _tangent_sandwich(fx, fu, e_in, e_out, m, f, g):
    """f = E+ fx E and g = E+ fu, using that E and E+ are the identity outside the attitude.

    State index of error index i: i for i < 6, i + 1 for i >= 9; the attitude rows 6..8 of E+
    mix state rows 6..9, the attitude columns 6..8 of E mix state columns 6..9. Loops over the
    non-zero blocks only: ~20x fewer operations than the dense products (and no BLAS calls).
    """
    for a in range(STATE_SIZE):  # m = fx E (13 x 12)
        for j in range(ERROR_SIZE):
            if j < 6 or j >= 9:
                m[a, j] = fx[a, j if j < 6 else j + 1]
            else:
                s = 0.0
                for k in range(4):
                    s += fx[a, 6 + k] * e_in[6 + k, j]
                m[a, j] = s
    for i in range(ERROR_SIZE):  # f = E+ m, g = E+ fu
        if i < 6 or i >= 9:
            row = i if i < 6 else i + 1
            for j in range(ERROR_SIZE):
                f[i, j] = m[row, j]
            for j in range(CONTROL_SIZE):
                g[i, j] = fu[row, j]
        else:
            for j in range(ERROR_SIZE):
                s = 0.0
                for k in range(4):
                    s += e_out[i, 6 + k] * m[6 + k, j]
                f[i, j] = s
            for j in range(CONTROL_SIZE):
                s = 0.0
                for k in range(4):
                    s += e_out[i, 6 + k] * fu[6 + k, j]
                g[i, j] = s
