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
exact derivative of that discrete map (RK4 and normalization chained analytically, forward mode
on 13 x 17 blocks: in the model the rotor speeds are constant), which the MPC of groundstation/
linearizes around; ``model_trajectory_jacobians`` does a whole horizon in one compiled call,
and ``model_step_into`` is the allocation-free model step of the planner's rollouts
(groundstation/model.py). All kernels are numba-compiled; the Jacobian kernels allocate one
workspace per call and run on flat buffers (see the notes above ``_workspace``).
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
"""RK4 substeps per control period: 20 x 2.5 ms = 400 Hz, docs/design.md §3's minimum."""

CONTACT_STIFFNESS_N_M = 3000.0
"""Ground spring per bottom corner (four corners: 1.2 mm static sag for 1.5 kg)."""
CONTACT_DAMPING_N_S_M = 35.0
"""Ground damper per corner (about half of critical damping)."""
CONTACT_FRICTION_N_S_M = 50.0
"""Viscous ground friction per corner, capped by FRICTION_COEFFICIENT times the normal force."""
FRICTION_COEFFICIENT = 0.6
"""Coulomb cap on the horizontal contact force."""


@njit(cache=True)
def _contact_wrench(v, so, r, p, wrench):
    """Add the ground reaction (plane z = 0) at the box's four bottom corners to ``wrench``.

    The state is s = v[so:so + 17]; ``wrench`` holds (force_frd[3], torque_frd[3]); r is R(q)
    body -> NED.
    """
    s2, s3, s4, s5 = v[so + 2], v[so + 3], v[so + 4], v[so + 5]
    s10, s11, s12 = v[so + 10], v[so + 11], v[so + 12]
    half_h = 0.5 * p[P_BOX + 2]
    for corner in range(4):
        cx = (0.5 if corner < 2 else -0.5) * p[P_BOX]
        cy = (0.5 if corner % 2 == 0 else -0.5) * p[P_BOX + 1]
        depth = s2 + r[2, 0] * cx + r[2, 1] * cy + r[2, 2] * half_h
        if depth <= 0.0:
            continue
        # Corner velocity in NED: v + R (w x c).
        ox = s11 * half_h - s12 * cy
        oy = s12 * cx - s10 * half_h
        oz = s10 * cy - s11 * cx
        vn = s3 + r[0, 0] * ox + r[0, 1] * oy + r[0, 2] * oz
        ve = s4 + r[1, 0] * ox + r[1, 1] * oy + r[1, 2] * oz
        vd = s5 + r[2, 0] * ox + r[2, 1] * oy + r[2, 2] * oz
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


@njit(cache=True, inline="always")
def _rotation_at(v, o, r):
    """R(q) for q = v[o:o + 4] into r; inlined (an array call costs more than the body)."""
    w, x, y, z = v[o], v[o + 1], v[o + 2], v[o + 3]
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
def rotation_into(q, r):
    """Write R(q) (body -> NED, polynomial form) into the 3x3 array r."""
    _rotation_at(q, 0, r)


@njit(cache=True, inline="always")
def _derivative_at(v, so, target, p, lag, contact, r, wrench, out, oo):
    """ds/dt of s = v[so:so + 17] into out[oo:oo + 17], scratch r (3x3) and wrench (6).

    The allocation-free kernel of ``derivative``. Offsets into flat buffers and inlining keep
    the Jacobian sweep free of array views and calls, whose reference counting costs about as
    much as this arithmetic.
    """
    _rotation_at(v, so + 6, r)
    vn, ve, vd = v[so + 3], v[so + 4], v[so + 5]
    vbx = r[0, 0] * vn + r[1, 0] * ve + r[2, 0] * vd
    vby = r[0, 1] * vn + r[1, 1] * ve + r[2, 1] * vd
    wx, wy, wz = v[so + 10], v[so + 11], v[so + 12]
    kf, km, lam, mu = p[P_KF], p[P_KM], p[P_LAMBDA], p[P_MU]
    for k in range(6):
        wrench[k] = 0.0
    for i in range(4):
        rx, ry, rz = p[P_ROTOR_POS + 3 * i], p[P_ROTOR_POS + 3 * i + 1], p[P_ROTOR_POS + 3 * i + 2]
        wi = v[so + 13 + i]
        speed = abs(wi)
        vx = vbx + wy * rz - wz * ry
        vy = vby + wz * rx - wx * rz
        thrust = kf * wi * wi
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
        _contact_wrench(v, so, r, p, wrench)
    m = p[P_MASS]
    out[oo] = vn
    out[oo + 1] = ve
    out[oo + 2] = vd
    out[oo + 3] = (r[0, 0] * wrench[0] + r[0, 1] * wrench[1] + r[0, 2] * wrench[2]) / m
    out[oo + 4] = (r[1, 0] * wrench[0] + r[1, 1] * wrench[1] + r[1, 2] * wrench[2]) / m
    out[oo + 5] = ((r[2, 0] * wrench[0] + r[2, 1] * wrench[1] + r[2, 2] * wrench[2]) / m
                   + p[P_GRAVITY])
    qw, qx, qy, qz = v[so + 6], v[so + 7], v[so + 8], v[so + 9]
    out[oo + 6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[oo + 7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[oo + 8] = 0.5 * (qw * wy + qz * wx - qx * wz)
    out[oo + 9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    jx, jy, jz = p[P_INERTIA], p[P_INERTIA + 1], p[P_INERTIA + 2]
    out[oo + 10] = (wrench[3] - (jz - jy) * wy * wz) / jx
    out[oo + 11] = (wrench[4] - (jx - jz) * wz * wx) / jy
    out[oo + 12] = (wrench[5] - (jy - jx) * wx * wy) / jz
    for i in range(4):
        if lag:
            err = target[i] - v[so + 13 + i]
            tau = p[P_TAU_UP] if err > 0 else p[P_TAU_DOWN]
            out[oo + 13 + i] = err / tau
        else:
            out[oo + 13 + i] = 0.0


@njit(cache=True, inline="always")
def _derivative_into(s, target, p, lag, contact, r, wrench, out):
    """ds/dt of s (17,) into out (17,), caller-provided scratch: _derivative_at at offset 0."""
    _derivative_at(s, 0, target, p, lag, contact, r, wrench, out, 0)


@njit(cache=True)
def derivative(s, target, p, lag, contact, out):
    """ds/dt of the 17-D vehicle state for target rotor speeds ``target`` (rad/s, clipped).

    With ``lag`` False the rotor speeds are held (their derivative is 0): the model form.
    """
    _derivative_into(s, target, p, lag, contact, np.empty((3, 3)), np.empty(6), out)


@njit(cache=True, inline="always")
def rotor_targets_into(u, p, low, target, slope):
    """rotor_targets into caller-provided target (4,) and slope (4,)."""
    for i in range(4):
        raw = p[P_SCALE + i] * u[i]
        if raw < low:
            target[i], slope[i] = low, 0.0
        elif raw > p[P_W_MAX]:
            target[i], slope[i] = p[P_W_MAX], 0.0
        else:
            target[i], slope[i] = raw, p[P_SCALE + i]


@njit(cache=True)
def rotor_targets(u, p, low):
    """Commanded speeds after the per-rotor bias and the limits [low, w_max]; and d/du."""
    target = np.empty(4)
    slope = np.empty(4)
    rotor_targets_into(u, p, low, target, slope)
    return target, slope


@njit(cache=True, inline="always")
def _normalize_quaternion_at(v, so):
    """Scale the quaternion v[so + 6:so + 10] to unit norm in place."""
    n = math.sqrt(v[so + 6] ** 2 + v[so + 7] ** 2 + v[so + 8] ** 2 + v[so + 9] ** 2)
    for k in range(6, 10):
        v[so + k] /= n


_RK4_BUFFER_SIZE = 102
"""Length of _integrate_into's buffer: the state (17) at 0, a stage state at 17, k_1..k_4 at
34, 51, 68 and 85."""


@njit(cache=True, inline="always")
def _integrate_into(w, target, p, h, n, lag, contact, r, wrench):
    """n RK4 substeps of length h on the state w[0:17] in place; the rest of w
    (_RK4_BUFFER_SIZE) holds the stage state and k_1..k_4, r (3x3) and wrench (6) are the
    derivative's scratch.

    One derivative call in a pass over the four stages, on offsets into one buffer (as in
    _rk4_jacobian_into), not a call per stage: numba's IR inlining copies the callee once
    per call site, at a cost that grows with the caller, and four copies of the derivative
    made the kernels that inline this one the slowest to compile. The arithmetic is the
    same. Inlined: where the caller passes ``lag`` and ``contact`` as constants (the
    vehicle's ``advance``, the model's step) the compiler drops their branches
    (docs/decisions.md §23).
    """
    for _ in range(n):
        for j in range(4):
            o_z = 0 if j == 0 else 17
            if j > 0:
                step_h = h if j == 3 else 0.5 * h
                o_prev = 34 + 17 * (j - 1)
                for k in range(17):
                    w[17 + k] = w[k] + step_h * w[o_prev + k]
            _derivative_at(w, o_z, target, p, lag, contact, r, wrench, w, 34 + 17 * j)
        for k in range(17):
            w[k] += (h / 6.0) * (w[34 + k] + 2.0 * w[51 + k] + 2.0 * w[68 + k] + w[85 + k])
        _normalize_quaternion_at(w, 0)


@njit(cache=True)
def integrate(s, target, p, h, n, lag, contact):
    """n RK4 substeps of length h from s; returns the new 17-D state."""
    w = np.empty(_RK4_BUFFER_SIZE)
    w[:17] = s
    _integrate_into(w, target, p, h, n, lag, contact, np.empty((3, 3)), np.empty(6))
    return w[:17].copy()


# ---- Jacobians ----------------------------------------------------------------------------
#
# Notation: R = R(q) with columns c0, c1, c2; v_b = R^T v; per rotor i, a_i = lambda_1 |W_i|,
# b_i = mu_1 |W_i| and v_perp,i = (v_bx + w_y r_z - w_z r_y, v_by + w_z r_x - w_x r_z, 0).
# The body force F and torque tau are linear in v_b and w at fixed W, so their partials are
# sums over the rotors of |W_i| times the hub-position moments (S_0, S_x, ..., S_yz below).


@njit(cache=True, inline="always")
def _flight_jacobian_at(v, so, p, a):
    """Rows 0..12 of A = d(ds/dt)/ds at s = v[so:so + 17] without contact into a (17 x 17).

    Writes only the structurally nonzero entries (v columns of rows 0..2; v, q, w, rotor
    columns of the v and w rows; q, w columns of the q rows), scalar code, no allocation: the
    caller zeroes ``a`` once. The rotor-speed rows (motor lag) are left to the caller.
    """
    qw, qx, qy, qz = v[so + 6], v[so + 7], v[so + 8], v[so + 9]
    vn, ve, vd = v[so + 3], v[so + 4], v[so + 5]
    wx, wy, wz = v[so + 10], v[so + 11], v[so + 12]
    # R(q) as in rotation_into: columns c0 = R e_x, c1 = R e_y.
    r00 = qw * qw + qx * qx - qy * qy - qz * qz
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = qw * qw - qx * qx + qy * qy - qz * qz
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = qw * qw - qx * qx - qy * qy + qz * qz
    c0 = (r00, r10, r20)
    c1 = (r01, r11, r21)
    vbx = r00 * vn + r10 * ve + r20 * vd
    vby = r01 * vn + r11 * ve + r21 * vd
    # d v_bx / dq and d v_by / dq (R^T v with R polynomial in q), columns (w, x, y, z).
    tq = (2 * (qw * vn + qz * ve - qy * vd), 2 * (qx * vn + qy * ve + qz * vd),
          2 * (-qy * vn + qx * ve - qw * vd), 2 * (-qz * vn + qw * ve + qx * vd))
    uq = (2 * (-qz * vn + qw * ve + qx * vd), 2 * (qy * vn - qx * ve + qw * vd),
          2 * (qx * vn + qy * ve + qz * vd), 2 * (-qw * vn - qz * ve + qy * vd))
    kf, km, lam, mu = p[P_KF], p[P_KM], p[P_LAMBDA], p[P_MU]
    m = p[P_MASS]
    jx, jy, jz = p[P_INERTIA], p[P_INERTIA + 1], p[P_INERTIA + 2]
    inv_j = (1.0 / jx, 1.0 / jy, 1.0 / jz)
    s0 = sx = sy = sz = sxx = syy = szz = sxz = syz = 0.0
    fbx = fby = fbz = 0.0
    for i in range(4):
        rx, ry, rz = p[P_ROTOR_POS + 3 * i], p[P_ROTOR_POS + 3 * i + 1], p[P_ROTOR_POS + 3 * i + 2]
        wi = v[so + 13 + i]
        aw = abs(wi)
        sgn = 1.0 if wi >= 0 else -1.0
        vpx = vbx + wy * rz - wz * ry
        vpy = vby + wz * rx - wx * rz
        s0 += aw
        sx += aw * rx
        sy += aw * ry
        sz += aw * rz
        sxx += aw * rx * rx
        syy += aw * ry * ry
        szz += aw * rz * rz
        sxz += aw * rx * rz
        syz += aw * ry * rz
        fbx -= lam * aw * vpx
        fby -= lam * aw * vpy
        fbz -= kf * wi * wi
        # d(F, tau)/dW_i: thrust 2 k_f W_i, drag and rolling moment sign(W_i) v_perp.
        dfx = -lam * sgn * vpx
        dfy = -lam * sgn * vpy
        dfz = -2.0 * kf * wi
        dtx = ry * dfz - rz * dfy - mu * sgn * vpx
        dty = rz * dfx - rx * dfz - mu * sgn * vpy
        dtz = rx * dfy - ry * dfx + p[P_SPIN + i] * km * 2.0 * kf * wi
        col = 13 + i
        a[3, col] = (r00 * dfx + r01 * dfy + r02 * dfz) / m
        a[4, col] = (r10 * dfx + r11 * dfy + r12 * dfz) / m
        a[5, col] = (r20 * dfx + r21 * dfy + r22 * dfz) / m
        a[10, col] = dtx * inv_j[0]
        a[11, col] = dty * inv_j[1]
        a[12, col] = dtz * inv_j[2]
    drag = lam * s0
    # dF/dw rows x, y (row z is 0); dtau/dv_bx and dtau/dv_by (dv_bz does not enter).
    fw0 = (0.0, -lam * sz, lam * sy)
    fw1 = (lam * sz, 0.0, -lam * sx)
    tv0 = (-mu * s0, -lam * sz, lam * sy)
    tv1 = (lam * sz, -mu * s0, -lam * sx)
    # d(R F)/dq at fixed F, columns (w, x, y, z).
    dq0 = (2 * (qw * fbx - qz * fby + qy * fbz), 2 * (qx * fbx + qy * fby + qz * fbz),
           2 * (-qy * fbx + qx * fby + qw * fbz), 2 * (-qz * fbx - qw * fby + qx * fbz))
    dq1 = (2 * (qz * fbx + qw * fby - qx * fbz), 2 * (qy * fbx - qx * fby - qw * fbz),
           2 * (qx * fbx + qy * fby + qz * fbz), 2 * (qw * fbx - qz * fby + qy * fbz))
    dq2 = (2 * (-qy * fbx + qx * fby + qw * fbz), 2 * (qz * fbx + qw * fby - qx * fbz),
           2 * (-qw * fbx + qz * fby - qy * fbz), 2 * (qx * fbx + qy * fby + qz * fbz))
    for j in range(3):
        a[j, 3 + j] = 1.0
        # dv/dt = R F / m + g e_z with dF/dv_b = -lambda_1 S_0 diag(1, 1, 0).
        for k in range(3):
            a[3 + j, 3 + k] = -drag * (c0[j] * c0[k] + c1[j] * c1[k]) / m
            a[3 + j, 10 + k] = (c0[j] * fw0[k] + c1[j] * fw1[k]) / m
            a[10 + j, 3 + k] = (tv0[j] * c0[k] + tv1[j] * c1[k]) * inv_j[j]
        for k in range(4):
            a[10 + j, 6 + k] = (tv0[j] * tq[k] + tv1[j] * uq[k]) * inv_j[j]
    for k in range(4):
        a[3, 6 + k] = (dq0[k] - drag * (c0[0] * tq[k] + c1[0] * uq[k])) / m
        a[4, 6 + k] = (dq1[k] - drag * (c0[1] * tq[k] + c1[1] * uq[k])) / m
        a[5, 6 + k] = (dq2[k] - drag * (c0[2] * tq[k] + c1[2] * uq[k])) / m
    # dq/dt = 1/2 q ⊗ (0, w): columns q (w, x, y, z) then w.
    a[6, 6], a[6, 7], a[6, 8], a[6, 9] = 0.0, -0.5 * wx, -0.5 * wy, -0.5 * wz
    a[7, 6], a[7, 7], a[7, 8], a[7, 9] = 0.5 * wx, 0.0, 0.5 * wz, -0.5 * wy
    a[8, 6], a[8, 7], a[8, 8], a[8, 9] = 0.5 * wy, -0.5 * wz, 0.0, 0.5 * wx
    a[9, 6], a[9, 7], a[9, 8], a[9, 9] = 0.5 * wz, 0.5 * wy, -0.5 * wx, 0.0
    a[6, 10], a[6, 11], a[6, 12] = -0.5 * qx, -0.5 * qy, -0.5 * qz
    a[7, 10], a[7, 11], a[7, 12] = 0.5 * qw, -0.5 * qz, 0.5 * qy
    a[8, 10], a[8, 11], a[8, 12] = 0.5 * qz, 0.5 * qw, -0.5 * qx
    a[9, 10], a[9, 11], a[9, 12] = -0.5 * qy, 0.5 * qx, 0.5 * qw
    # J dw/dt = tau - w x J w: rotor drag and rolling moment, minus the gyroscopic term.
    a[10, 10] = -lam * szz * inv_j[0]
    a[10, 11] = (-mu * sz - (jz - jy) * wz) * inv_j[0]
    a[10, 12] = (lam * sxz + mu * sy - (jz - jy) * wy) * inv_j[0]
    a[11, 10] = (mu * sz - (jx - jz) * wz) * inv_j[1]
    a[11, 11] = -lam * szz * inv_j[1]
    a[11, 12] = (lam * syz - mu * sx - (jx - jz) * wx) * inv_j[1]
    a[12, 10] = (lam * sxz - (jy - jx) * wy) * inv_j[2]
    a[12, 11] = (lam * syz - (jy - jx) * wx) * inv_j[2]
    a[12, 12] = -lam * (sxx + syy) * inv_j[2]


@njit(cache=True)
def jacobian(s, target, p, lag, a_out):
    """A = d(ds/dt)/ds (17x17) of ``derivative`` without ground contact.

    The derivative with respect to the target speeds is diag(1/tau) in rows 13..16 when
    ``lag`` holds, and zero otherwise (the model then depends on u through s[13:17]).
    Scalar code into a_out (every entry written), no allocation.
    """
    for i in range(17):
        for k in range(17):
            a_out[i, k] = 0.0
    _flight_jacobian_at(s, 0, p, a_out)
    if lag:
        for i in range(4):
            tau = p[P_TAU_UP] if target[i] - s[13 + i] > 0 else p[P_TAU_DOWN]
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


# ---- exact Jacobians of the RK4 map ---------------------------------------------------------
#
# Forward mode through each substep: with Phi = d x_n / d(s_0, target) and Y_j the sensitivity
# of stage state j (Y_1 = Phi, Y_2 = Phi + h/2 D_1, Y_3 = Phi + h/2 D_2, Y_4 = Phi + h D_3),
# the stage derivative's sensitivity is D_j = A_j Y_j (+ the lag rows' target gain), and
# Phi <- N (Phi + h/6 (D_1 + 2 D_2 + 2 D_3 + D_4)) with N = (I - u u^T) / |q| on the
# quaternion rows (u = q / |q| before the renormalization).
#
# Carried blocks. The initial position never enters ds/dt, so its three columns stay the
# identity's and are not stored: column j of a stored block is column 3 + j of the Jacobian.
# With motor lag, Phi has the 17 vehicle-state rows and 18 (+2 zero padding) columns: 14 states
# (v, q, w, rotor speeds) and the 4 targets. In the model form (lag off) the rotor speeds are
# constant, so their rows of every Y are [0 I] and are not carried: Phi has the 13 state rows
# and 14 (+2) columns (v, q, w, rotor speeds), and D_j takes A_j's rotor-speed columns
# directly. The products use A's sparsity (no position columns; the q rows see only q and w).
#
# Memory: everything but A lives in one flat buffer at the offsets below, addressed by index.
# Array views, rebinding array variables and passing arrays to calls all cost reference
# counting in numba, which at these sizes outweighed the arithmetic several times over.

_MODEL_WIDTH = 16
"""Stored columns of the model-form blocks: 14 (v, q, w, rotor speeds) and 2 zero padding."""
_LAG_WIDTH = 20
"""Stored columns with motor lag: 14 states, 4 targets, 2 zero padding."""


@njit(cache=True, inline="always")
def _block_layout(lag):
    """(rows, width, block) of the carried blocks: 17 x 20 with motor lag, 13 x 16 without."""
    rows = 17 if lag else 13
    width = _LAG_WIDTH if lag else _MODEL_WIDTH
    return rows, width, rows * width


@njit(cache=True, inline="always")
def _offsets(lag):
    """Offsets in the flat buffer: the blocks Phi, acc, Y_a, Y_b, D, then x, stage, k_1..k_4
    (17 each), the lag rates (4); and the buffer's length."""
    _, _, block = _block_layout(lag)
    o_x = 5 * block
    return (0, block, 2 * block, 3 * block, 4 * block, o_x, o_x + 17, o_x + 34, o_x + 102,
            o_x + 106)


@njit(cache=True)
def _workspace(lag):
    """(w, a, r, wrench, s, target, slope), all views into one new buffer: the flat buffer, A
    (17x17, zeroed here: its structural zeros are never written), the derivative's scratch
    (3x3, 6), and a step's input state (17) and rotor targets and their slopes (4, 4)."""
    size = _offsets(lag)[-1]
    buf = np.empty(size + 289 + 9 + 6 + 17 + 8)
    o = size
    buf[o:o + 289] = 0.0
    return (buf[0:size], buf[o:o + 289].reshape((17, 17)),
            buf[o + 289:o + 298].reshape((3, 3)), buf[o + 298:o + 304], buf[o + 304:o + 321],
            buf[o + 321:o + 325], buf[o + 325:o + 329])


@njit(cache=True, inline="always")
def _stage_product(a, w, lag, first, o_y, o_d, o_rate):
    """D = A Y of one RK4 stage (Y at w[o_y:], D at w[o_d:]), plus held rotor columns or gain.

    ``first``: Y is the identity (first stage of the first substep), so D is A's stored
    columns. Otherwise A's sparsity sets the sums: position rows copy Y's velocity rows, the
    v and w rows sum over v, q, w (and the carried rotor rows with lag), the quaternion rows
    over q and w only, the lag rows are diagonal. Every row that a row of Y enters is
    accumulated in one pass over that row (ten for Y's q and w rows), so that the compiler
    vectorizes it (docs/decisions.md §23). Each entry still sums over k in ascending order.
    """
    rows, width, _ = _block_layout(lag)
    if first:
        for i in range(rows):
            o = o_d + i * width
            for c in range(14):
                w[o + c] = a[i, 3 + c]
            for c in range(14, width):
                w[o + c] = 0.0
            if i >= 13:
                w[o + 1 + i] = w[o_rate + i - 13]
        return
    for i in range(3):
        o = o_d + i * width
        src = o_y + (3 + i) * width
        for c in range(width):
            w[o + c] = w[src + c]
    for e in range(o_d + 3 * width, o_d + 13 * width):
        w[e] = 0.0
    o3, o4, o5 = o_d + 3 * width, o_d + 4 * width, o_d + 5 * width
    o6, o7, o8, o9 = o_d + 6 * width, o_d + 7 * width, o_d + 8 * width, o_d + 9 * width
    o10, o11, o12 = o_d + 10 * width, o_d + 11 * width, o_d + 12 * width
    for k in range(3, 17 if lag else 13):
        a3, a4, a5, a10, a11, a12 = a[3, k], a[4, k], a[5, k], a[10, k], a[11, k], a[12, k]
        src = o_y + k * width
        if 6 <= k < 13:  # a q or w column: the quaternion rows take part
            a6, a7, a8, a9 = a[6, k], a[7, k], a[8, k], a[9, k]
            for c in range(width):
                y_kc = w[src + c]
                w[o3 + c] += a3 * y_kc
                w[o4 + c] += a4 * y_kc
                w[o5 + c] += a5 * y_kc
                w[o6 + c] += a6 * y_kc
                w[o7 + c] += a7 * y_kc
                w[o8 + c] += a8 * y_kc
                w[o9 + c] += a9 * y_kc
                w[o10 + c] += a10 * y_kc
                w[o11 + c] += a11 * y_kc
                w[o12 + c] += a12 * y_kc
        else:
            for c in range(width):
                y_kc = w[src + c]
                w[o3 + c] += a3 * y_kc
                w[o4 + c] += a4 * y_kc
                w[o5 + c] += a5 * y_kc
                w[o10 + c] += a10 * y_kc
                w[o11 + c] += a11 * y_kc
                w[o12 + c] += a12 * y_kc
    if lag:
        for i in range(13, 17):
            o = o_d + i * width
            diag = a[i, i]
            src = o_y + i * width
            for c in range(width):
                w[o + c] = diag * w[src + c]
            w[o + 1 + i] += w[o_rate + i - 13]
    else:
        for i in range(3, 13):
            if i < 6 or i >= 10:
                for m in range(4):
                    w[o_d + i * width + 10 + m] += a[i, 13 + m]


@njit(cache=True, inline="always")
def _rk4_jacobian_into(s, target, p, h, n, lag, w, a, r, wrench):
    """n RK4 substeps from s without contact, and their exact Jacobian, into the workspace.

    (w, a, r, wrench) come from _workspace(lag). Afterwards x = w[o_x:o_x + 17] and the block
    Phi at w[0:] holds columns 3.. of d x / d(s, target) (17 rows) with ``lag``, of
    d x[:13] / d(s[:13], s[13:]) (13 rows) without (layout above). The state arithmetic is
    integrate's, so x equals its result exactly. Inlined: a constant ``lag`` fixes the block
    width, so every loop over a block's columns has a constant trip count (~14% faster).
    """
    rows, width, block = _block_layout(lag)
    o_phi, o_acc, o_ya, o_yb, o_d, o_x, o_stage, o_k, o_rate, _ = _offsets(lag)
    for k in range(17):
        w[o_x + k] = s[k]
    for e in range(block):
        w[o_phi + e] = 0.0
    for i in range(3, rows):
        w[o_phi + i * width + i - 3] = 1.0
    for step in range(n):
        for j in range(4):
            # Stage states x, x + h/2 k_1, x + h/2 k_2, x + h k_3 (integrate's arithmetic);
            # Y_j at Phi, Y_a, Y_b, Y_a; the next stage's Y goes to Y_a, Y_b, Y_a.
            o_z = o_x if j == 0 else o_stage
            if j > 0:
                step_h = h if j == 3 else 0.5 * h
                o_prev = o_k + 17 * (j - 1)
                for k in range(17):
                    w[o_stage + k] = w[o_x + k] + step_h * w[o_prev + k]
            _derivative_at(w, o_z, target, p, lag, False, r, wrench, w, o_k + 17 * j)
            _flight_jacobian_at(w, o_z, p, a)
            if lag:
                for i in range(4):
                    tau = p[P_TAU_UP] if target[i] - w[o_z + 13 + i] > 0 else p[P_TAU_DOWN]
                    w[o_rate + i] = 1.0 / tau
                    a[13 + i, 13 + i] = -1.0 / tau
            o_y = o_phi if j == 0 else (o_yb if j == 2 else o_ya)
            _stage_product(a, w, lag, step == 0 and j == 0, o_y, o_d, o_rate)
            # acc = Phi + h/6 sum_j weight_j D_j; the next stage's Y = Phi + ahead D_j.
            weight = h / 3.0 if j == 1 or j == 2 else h / 6.0
            if j == 0:
                for e in range(block):
                    w[o_acc + e] = w[o_phi + e] + weight * w[o_d + e]
            else:
                for e in range(block):
                    w[o_acc + e] += weight * w[o_d + e]
            if j < 3:
                ahead = h if j == 2 else 0.5 * h
                o_next = o_yb if j == 1 else o_ya
                for e in range(block):
                    w[o_next + e] = w[o_phi + e] + ahead * w[o_d + e]
        for k in range(17):
            w[o_x + k] += (h / 6.0) * (w[o_k + k] + 2.0 * w[o_k + 17 + k]
                                       + 2.0 * w[o_k + 34 + k] + w[o_k + 51 + k])
        # Renormalization: acc's quaternion rows times N = (I - u u^T) / |q|.
        q0, q1, q2, q3 = w[o_x + 6], w[o_x + 7], w[o_x + 8], w[o_x + 9]
        norm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        u0, u1, u2, u3 = q0 / norm, q1 / norm, q2 / norm, q3 / norm
        r6, r7, r8, r9 = (o_acc + 6 * width, o_acc + 7 * width, o_acc + 8 * width,
                          o_acc + 9 * width)
        for c in range(width):
            dot = u0 * w[r6 + c] + u1 * w[r7 + c] + u2 * w[r8 + c] + u3 * w[r9 + c]
            w[r6 + c] = (w[r6 + c] - u0 * dot) / norm
            w[r7 + c] = (w[r7 + c] - u1 * dot) / norm
            w[r8 + c] = (w[r8 + c] - u2 * dot) / norm
            w[r9 + c] = (w[r9 + c] - u3 * dot) / norm
        _normalize_quaternion_at(w, o_x)
        for e in range(block):
            w[o_phi + e] = w[o_acc + e]


@njit(cache=True)
def integrate_with_jacobian(s, target, p, h, n, lag):
    """n RK4 substeps without contact, and the exact Jacobians of the result.

    Returns (s_next, Phi, Gamma): Phi = d s_next / d s (17x17), Gamma = d s_next / d target
    (17x4). Each RK4 stage is differentiated with the analytic A of ``jacobian``; without
    ``lag`` the rotor rows are held ([0 I] in Phi, Gamma = 0) and only 13 rows are carried.
    """
    w, a, r, wrench, _, _, _ = _workspace(lag)
    _rk4_jacobian_into(s, target, p, h, n, lag, w, a, r, wrench)
    rows, width, _ = _block_layout(lag)
    o_x = _offsets(lag)[5]
    phi = np.zeros((17, 17))
    gam = np.zeros((17, 4))
    for i in range(3):
        phi[i, i] = 1.0
    for i in range(rows):
        for c in range(14):
            phi[i, 3 + c] = w[i * width + c]
    if lag:
        for i in range(17):
            for m in range(4):
                gam[i, m] = w[i * width + 14 + m]
    else:
        for i in range(4):
            phi[13 + i, 13 + i] = 1.0
    return w[o_x:o_x + 17].copy(), phi, gam


def vehicle_step(s, target, p, dt=CONTROL_PERIOD_S, substeps=SUBSTEPS, contact=True):
    """Advance the 17-D vehicle state by dt under constant rotor targets (with motor lag)."""
    return integrate(s, target, p, dt / substeps, substeps, True, contact)


def model_step(x, u, p, dt=CONTROL_PERIOD_S, substeps=SUBSTEPS):
    """The controllers' discrete model x_{t+1} = f(x_t, u_t) on the 13-D state.

    The rotors run at u (clipped to the speed limits) for the whole period: the motor lag
    (12.5-25 ms against a 50 ms period) is left to the model error the MPC absorbs, so that
    the model's state is the paper's 13-D x. No ground contact: the model is for flight.
    """
    return _model_step(np.ascontiguousarray(x, dtype=np.float64),
                       np.ascontiguousarray(u, dtype=np.float64), p, dt / substeps, substeps)


@njit(cache=True)
def _model_step(x, u, p, h, n):
    """Kernel of model_step: model_step_into into a new array (the planner's rollouts' code,
    not ``integrate`` compiled once more for runtime lag and contact flags)."""
    out = np.empty(13)
    model_step_into(x, u, p, h, n, model_workspace(), out)
    return out


@njit(cache=True)
def _trajectory_jacobians_into(x, u, p, h, n, x_next, fx, fu):
    """Kernel of the model Jacobians: rows t of x (T, 13), u (T, 4) into x_next, fx, fu."""
    w, a, r, wrench, s, target, slope = _workspace(False)
    o_x = _offsets(False)[5]
    for t in range(x.shape[0]):
        rotor_targets_into(u[t], p, p[P_W_MIN], target, slope)
        for k in range(13):
            s[k] = x[t, k]
        for i in range(4):
            s[13 + i] = target[i]
        _rk4_jacobian_into(s, target, p, h, n, False, w, a, r, wrench)
        # F_x: the position columns are the identity's; F_u: the rotor-speed block of Phi
        # times the clipping slope.
        for i in range(13):
            x_next[t, i] = w[o_x + i]
            for c in range(3):
                fx[t, i, c] = 1.0 if i == c else 0.0
            for c in range(3, 13):
                fx[t, i, c] = w[i * _MODEL_WIDTH + c - 3]
            for m in range(4):
                fu[t, i, m] = w[i * _MODEL_WIDTH + 10 + m] * slope[m]


@njit(cache=True)
def _model_step_jacobians(x, u, p, h, n):
    """Kernel of model_step_jacobians: (x_next, F_x, F_u) packed in one array (13 + 169 + 52).

    One returned array: boxing each array for Python costs as much as a substep here.
    """
    out = np.empty(234)
    _trajectory_jacobians_into(x.reshape((1, 13)), u.reshape((1, 4)), p, h, n,
                               out[0:13].reshape((1, 13)), out[13:182].reshape((1, 13, 13)),
                               out[182:234].reshape((1, 13, 4)))
    return out


def model_step_jacobians(x, u, p, dt=CONTROL_PERIOD_S, substeps=SUBSTEPS):
    """model_step and its exact Jacobians: (x_next (13,), F_x (13, 13), F_u (13, 4)).

    The three are views into one new array.
    """
    out = _model_step_jacobians(np.ascontiguousarray(x, dtype=np.float64),
                                np.ascontiguousarray(u, dtype=np.float64), p,
                                dt / substeps, substeps)
    return out[0:13], out[13:182].reshape(13, 13), out[182:234].reshape(13, 4)


@njit(cache=True)
def model_trajectory_jacobians(x, u, p, dt=CONTROL_PERIOD_S, substeps=SUBSTEPS):
    """model_step_jacobians at every (x_t, u_t) of a trajectory, in one compiled loop.

    What: (x_next (T, 13), F_x (T, 13, 13), F_u (T, 13, 4)) for states x (T, 13) and commands
    u (T, 4), float64; row t equals model_step_jacobians(x[t], u[t], p, dt, substeps) exactly.
    Why: the receding-horizon iLQG linearizes its whole horizon every solve; one call with one
    workspace avoids T Python calls and T workspace allocations. Single-threaded (no prange):
    parallelism is the caller's choice. Callable from other numba kernels.
    """
    steps = x.shape[0]
    x_next = np.empty((steps, 13))
    fx = np.empty((steps, 13, 13))
    fu = np.empty((steps, 13, 4))
    _trajectory_jacobians_into(x, u, p, dt / substeps, substeps, x_next, fx, fu)
    return x_next, fx, fu


@njit(cache=True)
def model_workspace():
    """Scratch of model_step_into: (_integrate_into's buffer, target (4), slope (4), R (3x3),
    wrench (6)); one per rollout, not per step."""
    return (np.empty(_RK4_BUFFER_SIZE), np.empty(4), np.empty(4), np.empty((3, 3)), np.empty(6))


@njit(cache=True)
def model_step_into(x, u, p, h, n, work, out):
    """model_step of x (13,) under u (4,) into out (13,), n substeps of length h.

    Allocation-free on the scratch ``work`` of model_workspace(); the arithmetic is
    model_step's, so out equals its result exactly. Motor lag and contact are constants off
    inside, so their branches are dropped. One kernel, called by every rollout rather than
    inlined into each: numba's IR inlining copies the RK4 body once per caller, and that
    copying, not the code it produces, was most of the planner's compile time.
    """
    w, target, slope, r, wrench = work
    rotor_targets_into(u, p, p[P_W_MIN], target, slope)
    for k in range(13):
        w[k] = x[k]
    for i in range(4):
        w[13 + i] = target[i]
    _integrate_into(w, target, p, h, n, False, False, r, wrench)
    for k in range(13):
        out[k] = w[k]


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
