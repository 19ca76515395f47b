"""The controllers' model of the vehicle in the 12-D error state (docs/decisions.md §4).

Simulation keeps the 13-D state x = (p, v, q, w); linearization, covariances and costs use the
error state dx = (dp, dv, dtheta, dw) about a reference x_ref, with q = q_ref ⊗ exp(dtheta) (a
body-frame rotation vector on the tangent space of q). The discrete model is
``flightstack.core.dynamics`` with the *nominal* parameters (the vehicle flies the true ones).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.core.dynamics import (
    model_step,
    model_step_into,
    model_trajectory_jacobians,
    model_workspace,
)
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.params import QuadrotorParams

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
    _difference_into(x, x_ref, d, np.empty(3))
    return d


@njit(cache=True, inline="always")
def _difference_into(x, x_ref, d, v):
    """d = x ⊖ x_ref without allocation: quat_error(q, q_ref) in scalar form, v (3,) scratch.

    The arithmetic is quat_multiply's, quat_conjugate's and quat_to_rotvec's, down to the norm
    sqrt(v @ v) of the vector part, so the result is identical; the array form allocates five
    temporaries per call (rollout_feedback makes one call per step).
    """
    for i in range(6):
        d[i] = x[i] - x_ref[i]
    aw, ax, ay, az = x_ref[6], -x_ref[7], -x_ref[8], -x_ref[9]
    bw, bx, by, bz = x[6], x[7], x[8], x[9]
    w = aw * bw - ax * bx - ay * by - az * bz
    v[0] = aw * bx + ax * bw + ay * bz - az * by
    v[1] = aw * by - ax * bz + ay * bw + az * bx
    v[2] = aw * bz + ax * by - ay * bx + az * bw
    if w < 0:
        w = -w
        for i in range(3):
            v[i] = -v[i]
    n = math.sqrt(v @ v)
    scale = 2.0 if n < 1e-12 else 2.0 * math.atan2(n, w) / n
    for i in range(3):
        d[6 + i] = v[i] * scale
    for i in range(3):
        d[9 + i] = x[10 + i] - x_ref[10 + i]


@njit(cache=True)
def state_retract(x_ref, d):
    """x = x_ref ⊕ dx: the inverse of state_difference."""
    x = np.empty(13)
    _retract_into(x_ref, d, x)
    return x


@njit(cache=True, inline="always")
def _retract_into(x_ref, d, out):
    """out = x_ref ⊕ dx without allocation: quat_retract(q_ref, dθ) in scalar form.

    The arithmetic is quat_from_rotvec's and quat_multiply's, so the result is identical
    (their small-angle normalization divides by a norm that rounds to exactly 1). The array
    form's temporaries cost more per step than the model step itself (rollout_feedback).
    """
    for i in range(6):
        out[i] = x_ref[i] + d[i]
    r0, r1, r2 = d[6], d[7], d[8]
    angle = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if angle < 1e-12:
        ew, ex, ey, ez = 1.0, 0.5 * r0, 0.5 * r1, 0.5 * r2
        norm = math.sqrt(ew * ew + ex * ex + ey * ey + ez * ez)
        ew, ex, ey, ez = ew / norm, ex / norm, ey / norm, ez / norm
    else:
        s = math.sin(0.5 * angle) / angle
        ew, ex, ey, ez = math.cos(0.5 * angle), s * r0, s * r1, s * r2
    qw, qx, qy, qz = x_ref[6], x_ref[7], x_ref[8], x_ref[9]
    out[6] = qw * ew - qx * ex - qy * ey - qz * ez
    out[7] = qw * ex + qx * ew + qy * ez - qz * ey
    out[8] = qw * ey - qx * ez + qy * ew + qz * ex
    out[9] = qw * ez + qx * ey - qy * ex + qz * ew
    for i in range(3):
        out[10 + i] = x_ref[10 + i] + d[9 + i]


@njit(cache=True)
def tangent_in(x):
    """E (13x12) = d(x ⊕ dx)/d(dx) at dx = 0; quaternion block 1/2 q ⊗ [0; I]."""
    e = np.zeros((13, 12))
    for i in range(6):
        e[i, i] = 1.0
    for i in range(3):
        e[10 + i, 9 + i] = 1.0
    _attitude_in(x, e[6:10, 6:9])
    return e


@njit(cache=True)
def tangent_out(x):
    """E+ (12x13) = d(x' ⊖ x)/dx' at x' = x; quaternion block 2 [q^-1 ⊗ dq]_vec."""
    e = np.zeros((12, 13))
    for i in range(6):
        e[i, i] = 1.0
    for i in range(3):
        e[9 + i, 10 + i] = 1.0
    _attitude_out(x, e[6:9, 6:10])
    return e


@njit(cache=True, inline="always")
def _attitude_in(x, block):
    """The attitude block of tangent_in(x) (rows 6..9, columns 6..8) into block (4x3)."""
    w, a, b, c = x[6], x[7], x[8], x[9]
    block[0, 0], block[0, 1], block[0, 2] = -a * 0.5, -b * 0.5, -c * 0.5
    block[1, 0], block[1, 1], block[1, 2] = w * 0.5, -c * 0.5, b * 0.5
    block[2, 0], block[2, 1], block[2, 2] = c * 0.5, w * 0.5, -a * 0.5
    block[3, 0], block[3, 1], block[3, 2] = -b * 0.5, a * 0.5, w * 0.5


@njit(cache=True, inline="always")
def _attitude_out(x, block):
    """The attitude block of tangent_out(x) (rows 6..8, columns 6..9) into block (3x4)."""
    w, a, b, c = x[6], x[7], x[8], x[9]
    block[0, 0], block[0, 1], block[0, 2], block[0, 3] = -a * 2.0, w * 2.0, c * 2.0, -b * 2.0
    block[1, 0], block[1, 1], block[1, 2], block[1, 3] = -b * 2.0, -c * 2.0, w * 2.0, a * 2.0
    block[2, 0], block[2, 1], block[2, 2], block[2, 3] = -c * 2.0, b * 2.0, -a * 2.0, w * 2.0


@njit(cache=True)
def rollout_feedback(x0, x_ref, u_ref, k_ff, gains, alpha, p, h, n, u_low, u_high, bias):
    """Forward pass: u_t = clip(u_ref_t + alpha k_t + K_t (x_t ⊖ x_ref_t)); returns X, U.

    Every step adds ``bias`` (12,) in the error state: the MPC's estimate of the model error.
    """
    steps = u_ref.shape[0]
    xs = np.empty((steps + 1, 13))
    us = np.empty((steps, 4))
    work = model_workspace()
    x_model = np.empty(13)
    d = np.empty(12)
    v = np.empty(3)
    feedback = np.empty(4)
    xs[0] = x0
    for t in range(steps):
        _difference_into(xs[t], x_ref[t], d, v)
        np.dot(gains[t], d, feedback)
        for i in range(4):
            u = u_ref[t, i] + alpha * k_ff[t, i] + feedback[i]
            us[t, i] = min(max(u, u_low), u_high)
        model_step_into(xs[t], us[t], p, h, n, work, x_model)
        _retract_into(x_model, bias, xs[t + 1])
    return xs, us


@njit(cache=True)
def rollout_open_loop(x0, controls, p, h, n, bias):
    """X (T+1, 13) from x0 under the controls (T, 4), adding ``bias`` (12,) every step."""
    steps = controls.shape[0]
    xs = np.empty((steps + 1, 13))
    work = model_workspace()
    x_model = np.empty(13)
    xs[0] = x0
    for t in range(steps):
        model_step_into(xs[t], controls[t], p, h, n, work, x_model)
        _retract_into(x_model, bias, xs[t + 1])
    return xs


@dataclass(frozen=True)
class Model:
    """The nominal discrete model the ground station plans with."""

    params: QuadrotorParams
    """Nominal parameters (flightstack.core.params.nominal_model)."""
    substeps: int = 2
    """RK4 substeps per 0.05 s period (no motor lag, so 2 are accurate)."""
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
        return model_step(x, u, p, self.dt, self.substeps)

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
    e_in = np.empty((4, 3))
    e_out = np.empty((3, 4))
    for t in range(steps):
        _attitude_in(xs[t], e_in)
        _attitude_out(x_next[t], e_out)
        _tangent_sandwich(fx[t], fu[t], e_in, e_out, m, f[t], g[t])
    return f, g


@njit(cache=True, inline="always")
def _tangent_sandwich(fx, fu, e_in, e_out, m, f, g):
    """f = E+ fx E and g = E+ fu, using that E and E+ are the identity outside the attitude.

    State index of error index i: i for i < 6, i + 1 for i >= 9; the attitude rows 6..8 of E+
    mix state rows 6..9, the attitude columns 6..8 of E mix state columns 6..9: e_in (4x3) and
    e_out (3x4) are these blocks (_attitude_in, _attitude_out; building the full maps takes 16
    temporary arrays per step). Loops over the non-zero blocks only: far fewer operations
    than the dense products, and no BLAS calls (docs/decisions.md §23).
    """
    for a in range(STATE_SIZE):  # m = fx E (13 x 12)
        for j in range(ERROR_SIZE):
            if j < 6 or j >= 9:
                m[a, j] = fx[a, j if j < 6 else j + 1]
            else:
                s = 0.0
                for k in range(4):
                    s += fx[a, 6 + k] * e_in[k, j - 6]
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
                    s += e_out[i - 6, k] * m[6 + k, j]
                f[i, j] = s
            for j in range(CONTROL_SIZE):
                s = 0.0
                for k in range(4):
                    s += e_out[i - 6, k] * fu[6 + k, j]
                g[i, j] = s
