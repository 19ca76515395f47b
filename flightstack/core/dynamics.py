"""Rigid-body quadrotor dynamics with Martin & Salaün rotor drag, motor lag and ground contact.

Paper §V-A: the IRIS+ "dynamics followed the formulation described by Martin and Salaün".
The vehicle state s (17) is the state x (13: p_ned, v_ned, q_wxyz, w_frd) followed by the four
actual rotor speeds. Per rotor i at body position r_i (FRD) spinning at speed W_i:

- thrust T_i = k_f W_i^2 along body -z;
- rotor drag (H-force) -lambda_1 W_i v_perp,i and rolling moment -mu_1 W_i v_perp,i, where
  v_perp,i is the air velocity of the hub in the rotor plane, (I - e_z e_z^T)(R^T v + w x r_i);
- yaw reaction torque +spin_i k_m T_i about body z (a counter-clockwise rotor yaws the body
  clockwise seen from above, i.e. positive FRD yaw);
- first-order motor lag dW_i/dt = (W*_i - W_i) / tau, tau = tau_up or tau_down by direction.

Translational: m dv/dt = m g e_z + R F_b.  Rotational: J dw/dt = tau_b - w x J w.
Attitude: dq/dt = 1/2 q ⊗ (0, w).  Ground contact (vehicle only, not in the Jacobians) is a
spring-damper with viscous friction at the four bottom corners of the collision box.

The integrator is classical RK4 with the quaternion renormalized after every substep; the
default of 20 substeps per 0.05 s control period is 400 Hz. ``model_step_jacobians`` gives the
exact derivative of that discrete map (RK4 and normalization chained analytically), which the
MPC of groundstation/ linearizes around. All kernels are numba-compiled and allocation-light.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.params import (
    P_BOX,
    P_GRAVITY,
    P_INERTIA,
    P_KF,
    P_KM,
    P_LAMBDA,
    P_MASS,
    P_MU,
    P_ROTOR_POS,
    P_SCALE,
    P_SPIN,
    P_TAU_DOWN,
    P_TAU_UP,
    P_W_MAX,
    P_W_MIN,
)

SUBSTEPS = 20
"""RK4 substeps per control period: 20 x 2.5 ms = 400 Hz, DESIGN §3's minimum."""

CONTACT_STIFFNESS_N_M = 3000.0
"""Ground spring per bottom corner (four corners: 1.2 mm static sag for 1.5 kg)."""
CONTACT_DAMPING_N_S_M = 35.0
"""Ground damper per corner (about half of critical damping)."""
CONTACT_FRICTION_N_S_M = 50.0
"""Viscous ground friction per corner, capped by FRICTION_COEFFICIENT times the normal force."""
FRICTION_COEFFICIENT = 0.6
"""Coulomb cap on the horizontal contact force."""


@njit(cache=True)
def _contact_wrench(s, r, p, wrench):
    """Add the ground reaction (plane z = 0) at the box's four bottom corners to ``wrench``.

    ``wrench`` holds (force_frd[3], torque_frd[3]); r is R(q) body -> NED.
    """
    half_h = 0.5 * p[P_BOX + 2]
    for corner in range(4):
        cx = (0.5 if corner < 2 else -0.5) * p[P_BOX]
        cy = (0.5 if corner % 2 == 0 else -0.5) * p[P_BOX + 1]
        depth = s[2] + r[2, 0] * cx + r[2, 1] * cy + r[2, 2] * half_h
        if depth <= 0.0:
            continue
        # Corner velocity in NED: v + R (w x c).
        ox = s[11] * half_h - s[12] * cy
        oy = s[12] * cx - s[10] * half_h
        oz = s[10] * cy - s[11] * cx
        vn = s[3] + r[0, 0] * ox + r[0, 1] * oy + r[0, 2] * oz
        ve = s[4] + r[1, 0] * ox + r[1, 1] * oy + r[1, 2] * oz
        vd = s[5] + r[2, 0] * ox + r[2, 1] * oy + r[2, 2] * oz
        normal = CONTACT_STIFFNESS_N_M * depth + CONTACT_DAMPING_N_S_M * vd
        if normal <= 0.0:
            continue
        fn = -CONTACT_FRICTION_N_S_M * vn
        fe = -CONTACT_FRICTION_N_S_M * ve
        cap = FRICTION_COEFFICIENT * normal
        mag = math.sqrt(fn * fn + fe * fe)
        if mag > cap:
            fn *= cap / mag
            fe *= cap / mag
        fd = -normal
        # Into body axes: R^T f.
        bx = r[0, 0] * fn + r[1, 0] * fe + r[2, 0] * fd
        by = r[0, 1] * fn + r[1, 1] * fe + r[2, 1] * fd
        bz = r[0, 2] * fn + r[1, 2] * fe + r[2, 2] * fd
        wrench[0] += bx
        wrench[1] += by
        wrench[2] += bz
        wrench[3] += cy * bz - half_h * by
        wrench[4] += half_h * bx - cx * bz
        wrench[5] += cx * by - cy * bx


@njit(cache=True)
def rotation_into(q, r):
    """Write R(q) (body -> NED, polynomial form) into the 3x3 array r."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r[0, 0] = w * w + x * x - y * y - z * z
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = w * w - x * x + y * y - z * z
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = w * w - x * x - y * y + z * z


@njit(cache=True)
def _derivative_into(s, target, p, lag, contact, r, wrench, out):
    """ds/dt with caller-provided scratch (r 3x3, wrench 6): the allocation-free kernel."""
    rotation_into(s[6:10], r)
    vbx = r[0, 0] * s[3] + r[1, 0] * s[4] + r[2, 0] * s[5]
    vby = r[0, 1] * s[3] + r[1, 1] * s[4] + r[2, 1] * s[5]
    wx, wy, wz = s[10], s[11], s[12]
    kf, km, lam, mu = p[P_KF], p[P_KM], p[P_LAMBDA], p[P_MU]
    for k in range(6):
        wrench[k] = 0.0
    for i in range(4):
        rx, ry, rz = p[P_ROTOR_POS + 3 * i], p[P_ROTOR_POS + 3 * i + 1], p[P_ROTOR_POS + 3 * i + 2]
        speed = abs(s[13 + i])
        vx = vbx + wy * rz - wz * ry
        vy = vby + wz * rx - wx * rz
        thrust = kf * s[13 + i] * s[13 + i]
        fx = -lam * speed * vx
        fy = -lam * speed * vy
        fz = -thrust
        wrench[0] += fx
        wrench[1] += fy
        wrench[2] += fz
        wrench[3] += ry * fz - rz * fy - mu * speed * vx
        wrench[4] += rz * fx - rx * fz - mu * speed * vy
        wrench[5] += rx * fy - ry * fx + p[P_SPIN + i] * km * thrust
    if contact:
        _contact_wrench(s, r, p, wrench)
    m = p[P_MASS]
    out[0] = s[3]
    out[1] = s[4]
    out[2] = s[5]
    out[3] = (r[0, 0] * wrench[0] + r[0, 1] * wrench[1] + r[0, 2] * wrench[2]) / m
    out[4] = (r[1, 0] * wrench[0] + r[1, 1] * wrench[1] + r[1, 2] * wrench[2]) / m
    out[5] = (r[2, 0] * wrench[0] + r[2, 1] * wrench[1] + r[2, 2] * wrench[2]) / m + p[P_GRAVITY]
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy + qz * wx - qx * wz)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    jx, jy, jz = p[P_INERTIA], p[P_INERTIA + 1], p[P_INERTIA + 2]
    out[10] = (wrench[3] - (jz - jy) * wy * wz) / jx
    out[11] = (wrench[4] - (jx - jz) * wz * wx) / jy
    out[12] = (wrench[5] - (jy - jx) * wx * wy) / jz
    for i in range(4):
        if lag:
            err = target[i] - s[13 + i]
            tau = p[P_TAU_UP] if err > 0 else p[P_TAU_DOWN]
            out[13 + i] = err / tau
        else:
            out[13 + i] = 0.0


@njit(cache=True)
def derivative(s, target, p, lag, contact, out):
    """ds/dt of the 17-D vehicle state for target rotor speeds ``target`` (rad/s, clipped).

    With ``lag`` False the rotor speeds are held (their derivative is 0): the model form.
    """
    _derivative_into(s, target, p, lag, contact, np.empty((3, 3)), np.empty(6), out)


@njit(cache=True)
def rotor_targets(u, p, low):
    """Commanded speeds after the per-rotor bias and the limits [low, w_max]; and d/du."""
    target = np.empty(4)
    slope = np.empty(4)
    for i in range(4):
        raw = p[P_SCALE + i] * u[i]
        if raw < low:
            target[i], slope[i] = low, 0.0
        elif raw > p[P_W_MAX]:
            target[i], slope[i] = p[P_W_MAX], 0.0
        else:
            target[i], slope[i] = raw, p[P_SCALE + i]
    return target, slope


@njit(cache=True)
def _normalize_quaternion(s):
    """Scale s[6:10] to unit norm in place."""
    n = math.sqrt(s[6] ** 2 + s[7] ** 2 + s[8] ** 2 + s[9] ** 2)
    for k in range(6, 10):
        s[k] /= n


@njit(cache=True)
def integrate(s, target, p, h, n, lag, contact):
    """n RK4 substeps of length h from s; returns the new 17-D state."""
    x = s.copy()
    stage = np.empty(17)
    k1 = np.empty(17)
    k2 = np.empty(17)
    k3 = np.empty(17)
    k4 = np.empty(17)
    r = np.empty((3, 3))
    wrench = np.empty(6)
    for _ in range(n):
        _derivative_into(x, target, p, lag, contact, r, wrench, k1)
        for k in range(17):
            stage[k] = x[k] + 0.5 * h * k1[k]
        _derivative_into(stage, target, p, lag, contact, r, wrench, k2)
        for k in range(17):
            stage[k] = x[k] + 0.5 * h * k2[k]
        _derivative_into(stage, target, p, lag, contact, r, wrench, k3)
        for k in range(17):
            stage[k] = x[k] + h * k3[k]
        _derivative_into(stage, target, p, lag, contact, r, wrench, k4)
        for k in range(17):
            x[k] += (h / 6.0) * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        _normalize_quaternion(x)
    return x


@njit(cache=True)
def _skew(a):
    """[a]x, the cross-product matrix: [a]x b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


@njit(cache=True)
def _d_rotate(q, a):
    """d(R(q) a)/dq at fixed a, 3x4 (polynomial R)."""
    w = q[0]
    e = q[1:4]
    out = np.empty((3, 4))
    out[:, 0] = 2 * w * a + 2 * np.cross(e, a)
    sym = np.outer(e, a) + (e @ a) * np.eye(3)
    out[:, 1:4] = -2 * np.outer(a, e) + 2 * sym - 2 * w * _skew(a)
    return out


@njit(cache=True)
def _d_rotate_transpose(q, v):
    """d(R(q)^T v)/dq at fixed v, 3x4."""
    w = q[0]
    e = q[1:4]
    out = np.empty((3, 4))
    out[:, 0] = 2 * w * v - 2 * np.cross(e, v)
    sym = np.outer(e, v) + (e @ v) * np.eye(3)
    out[:, 1:4] = -2 * np.outer(v, e) + 2 * sym + 2 * w * _skew(v)
    return out


@njit(cache=True)
def jacobian(s, target, p, lag, a_out):
    """A = d(ds/dt)/ds (17x17) of ``derivative`` without ground contact.

    The derivative with respect to the target speeds is diag(1/tau) in rows 13..16 when
    ``lag`` holds, and zero otherwise (the model then depends on u through s[13:17]).
    """
    a_out[:, :] = 0.0
    q = s[6:10]
    w = s[10:13]
    speeds = s[13:17]
    r = np.empty((3, 3))
    wrench = np.empty(6)
    scratch = np.empty(17)
    _derivative_into(s, target, p, lag, False, r, wrench, scratch)
    force = wrench[0:3].copy()
    v_b = r.T @ s[3:6]
    kf, km, lam, mu = p[P_KF], p[P_KM], p[P_LAMBDA], p[P_MU]
    m = p[P_MASS]
    proj = np.diag(np.array([1.0, 1.0, 0.0]))
    f_vb = np.zeros((3, 3))
    f_w = np.zeros((3, 3))
    f_u = np.zeros((3, 4))
    t_vb = np.zeros((3, 3))
    t_w = np.zeros((3, 3))
    t_u = np.zeros((3, 4))
    for i in range(4):
        ri = p[P_ROTOR_POS + 3 * i:P_ROTOR_POS + 3 * i + 3].copy()
        wi = speeds[i]
        aw = abs(wi)
        sgn = 1.0 if wi >= 0 else -1.0
        sk = _skew(ri)
        vperp = proj @ (v_b + np.cross(w, ri))
        # F_i = (0, 0, -k_f W^2) - lam |W| vperp;  vperp = P (v_b - [r]x w).
        f_vb += -lam * aw * proj
        f_w += lam * aw * (proj @ sk)
        dfi = -lam * sgn * vperp
        dfi[2] += -2.0 * kf * wi
        f_u[:, i] = dfi
        t_vb += sk @ (-lam * aw * proj) - mu * aw * proj
        t_w += sk @ (lam * aw * (proj @ sk)) + mu * aw * (proj @ sk)
        dti = np.cross(ri, dfi) - mu * sgn * vperp
        dti[2] += p[P_SPIN + i] * km * 2.0 * kf * wi
        t_u[:, i] = dti
    d_vb_dq = _d_rotate_transpose(q, s[3:6])
    jdiag = p[P_INERTIA:P_INERTIA + 3]
    jmat = np.diag(jdiag)
    jinv = np.diag(1.0 / jdiag)
    for k in range(3):
        a_out[k, 3 + k] = 1.0
    a_out[3:6, 3:6] = r @ f_vb @ r.T / m
    a_out[3:6, 6:10] = (_d_rotate(q, force) + r @ f_vb @ d_vb_dq) / m
    a_out[3:6, 10:13] = r @ f_w / m
    a_out[3:6, 13:17] = r @ f_u / m
    # dq/dt = 1/2 q ⊗ (0, w)
    a_out[6, 7:10] = -0.5 * w
    a_out[7:10, 6] = 0.5 * w
    a_out[7:10, 7:10] = -0.5 * _skew(w)
    a_out[6, 10:13] = -0.5 * q[1:4]
    a_out[7:10, 10:13] = 0.5 * (q[0] * np.eye(3) + _skew(q[1:4]))
    gyro = _skew(w) @ jmat - _skew(jmat @ w)
    a_out[10:13, 3:6] = jinv @ t_vb @ r.T
    a_out[10:13, 6:10] = jinv @ t_vb @ d_vb_dq
    a_out[10:13, 10:13] = jinv @ (t_w - gyro)
    a_out[10:13, 13:17] = jinv @ t_u
    if lag:
        for i in range(4):
            tau = p[P_TAU_UP] if target[i] - speeds[i] > 0 else p[P_TAU_DOWN]
            a_out[13 + i, 13 + i] = -1.0 / tau


@njit(cache=True)
def _target_gain(s, target, p, lag):
    """d(ds/dt)/d(target), 17x4: nonzero only in the motor-lag rows."""
    g = np.zeros((17, 4))
    if lag:
        for i in range(4):
            tau = p[P_TAU_UP] if target[i] - s[13 + i] > 0 else p[P_TAU_DOWN]
            g[13 + i, i] = 1.0 / tau
    return g


@njit(cache=True)
def _normalize_jacobian(x):
    """d normalize(x)/dx for the quaternion block; identity elsewhere (17x17)."""
    jac = np.eye(17)
    q = x[6:10]
    n = math.sqrt(q @ q)
    u = q / n
    jac[6:10, 6:10] = (np.eye(4) - np.outer(u, u)) / n
    return jac


@njit(cache=True)
def integrate_with_jacobian(s, target, p, h, n, lag):
    """n RK4 substeps without contact, and the exact Jacobians of the result.

    Returns (s_next, Phi, Gamma): Phi = d s_next / d s (17x17), Gamma = d s_next / d target
    (17x4). Each RK4 stage is differentiated with the analytic A of ``jacobian``.
    """
    x = s.copy()
    phi = np.eye(17)
    gam = np.zeros((17, 4))
    k1 = np.empty(17)
    k2 = np.empty(17)
    k3 = np.empty(17)
    k4 = np.empty(17)
    a = np.empty((17, 17))
    for _ in range(n):
        # Stage derivatives and their sensitivities to (x, target) as 17x21 blocks.
        derivative(x, target, p, lag, False, k1)
        jacobian(x, target, p, lag, a)
        d1x = a.copy()
        d1u = _target_gain(x, target, p, lag)
        x2 = x + 0.5 * h * k1
        derivative(x2, target, p, lag, False, k2)
        jacobian(x2, target, p, lag, a)
        d2x = a @ (np.eye(17) + 0.5 * h * d1x)
        d2u = a @ (0.5 * h * d1u) + _target_gain(x2, target, p, lag)
        x3 = x + 0.5 * h * k2
        derivative(x3, target, p, lag, False, k3)
        jacobian(x3, target, p, lag, a)
        d3x = a @ (np.eye(17) + 0.5 * h * d2x)
        d3u = a @ (0.5 * h * d2u) + _target_gain(x3, target, p, lag)
        x4 = x + h * k3
        derivative(x4, target, p, lag, False, k4)
        jacobian(x4, target, p, lag, a)
        d4x = a @ (np.eye(17) + h * d3x)
        d4u = a @ (h * d3u) + _target_gain(x4, target, p, lag)
        step_x = np.eye(17) + (h / 6.0) * (d1x + 2.0 * d2x + 2.0 * d3x + d4x)
        step_u = (h / 6.0) * (d1u + 2.0 * d2u + 2.0 * d3u + d4u)
        x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        norm_jac = _normalize_jacobian(x)
        _normalize_quaternion(x)
        phi = norm_jac @ (step_x @ phi)
        gam = norm_jac @ (step_x @ gam + step_u)
    return x, phi, gam


def vehicle_step(s, target, p, dt=CONTROL_PERIOD_S, substeps=SUBSTEPS, contact=True):
    """Advance the 17-D vehicle state by dt under constant rotor targets (with motor lag)."""
    return integrate(s, target, p, dt / substeps, substeps, True, contact)


def model_step(x, u, p, dt=CONTROL_PERIOD_S, substeps=SUBSTEPS):
    """The controllers' discrete model x_{t+1} = f(x_t, u_t) on the 13-D state.

    The rotors run at u (clipped to the speed limits) for the whole period: the motor lag
    (12.5-25 ms against a 50 ms period) is left to the model error the MPC absorbs, so that
    the model's state is the paper's 13-D x. No ground contact: the model is for flight.
    """
    target, _ = rotor_targets(np.asarray(u, dtype=np.float64), p, p[P_W_MIN])
    s = np.empty(17)
    s[:13] = x
    s[13:] = target
    return integrate(s, target, p, dt / substeps, substeps, False, False)[:13]


@njit(cache=True)
def _model_step_jacobians(x, u, p, h, n):
    """Kernel of model_step_jacobians."""
    target, slope = rotor_targets(u, p, p[P_W_MIN])
    s = np.empty(17)
    s[:13] = x
    s[13:] = target
    s_next, phi, _ = integrate_with_jacobian(s, target, p, h, n, False)
    fx = phi[:13, :13].copy()
    fu = phi[:13, 13:17] * slope.reshape(1, 4)
    return s_next[:13].copy(), fx, fu


def model_step_jacobians(x, u, p, dt=CONTROL_PERIOD_S, substeps=SUBSTEPS):
    """model_step and its exact Jacobians: (x_next (13,), F_x (13, 13), F_u (13, 4))."""
    return _model_step_jacobians(
        np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64), p,
        dt / substeps, substeps,
    )


def continuous_jacobians(s, u, p, lag=True):
    """(f, A, B) of the continuous dynamics at vehicle state s (17,) and command u (4,)."""
    s = np.asarray(s, dtype=np.float64)
    target, slope = rotor_targets(np.asarray(u, dtype=np.float64), p, 0.0)
    f = np.empty(17)
    derivative(s, target, p, lag, False, f)
    a = np.empty((17, 17))
    jacobian(s, target, p, lag, a)
    b = _target_gain(s, target, p, lag) * slope.reshape(1, 4)
    return f, a, b
