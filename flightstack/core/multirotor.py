"""Rigid-body dynamics of a multirotor with any number of rotors: the airframes beside the
paper's quad (``mpcgps sitl --airframe hex``).

The physics of flightstack/core/dynamics.py (see its docstring: thrust k_f W_i^2, Martin &
Salaün rotor drag and rolling moment, yaw reaction torque, first-order motor lag, the ground
contact at the collision box's bottom corners, classical RK4 with the quaternion renormalized
after every substep), summed over the N rotors of ``QuadrotorParams.packed_rotors()``, and
PX4 SIH's body drag (src/modules/simulation/simulator_sih/sih.cpp, generate_force_and_torques,
the quadcopter's and the hexacopter's alike): the first-order drag force
``_Fa_E = -_KDV * _R_N2E * _v_apparent_N`` on the NED velocity (no wind here, so the
air-relative velocity is the ground velocity) and the angular damper ``_Ma_B = -_KDW * _w_B``
on the body rates, added as SIH's equations_of_motion does, to the forces in NED and the
moments in body FRD:

    m dv/dt = R (F_rotors + F_contact) - K_DV v + m g e_z
    J dw/dt = M_rotors + M_contact - K_DW w - w x J w

K_DV, K_DW are the airframe's SIH_KDV, SIH_KDW (P_KDV, P_KDW; 0 on the IRIS+, which then gets
dynamics.py's numbers). The vehicle state s is the 13-D state x followed by the N actual rotor
speeds. These kernels are the N-rotor airframes' own, so that the quad keeps dynamics.py's,
compiled for four rotors as the paper's path has always flown them; they share its rotation
and contact kernels. No Jacobians: the ground station's MPC models the quad only.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flightstack.core.dynamics import _contact_wrench, _normalize_quaternion_at, _rotation_at
from flightstack.core.params import (
    P_GRAVITY,
    P_INERTIA,
    P_KDV,
    P_KDW,
    P_KF,
    P_KM,
    P_LAMBDA,
    P_MASS,
    P_MU,
    P_ROTOR_SIZE,
    P_ROTORS,
    P_TAU_DOWN,
    P_TAU_UP,
    P_W_MAX,
)

STATE_SIZE = 13
"""Length of the state x in front of the rotor speeds."""


@njit(cache=True, inline="always")
def rotor_count(p):
    """N of a packed_rotors vector."""
    return int(p[P_ROTORS])


@njit(cache=True)
def _derivative_into(v, target, p, lag, contact, r, wrench, out):
    """ds/dt of s = v (13 + N) into out, scratch r (3x3) and wrench (6)."""
    _rotation_at(v, 6, r)
    vn, ve, vd = v[3], v[4], v[5]
    vbx = r[0, 0] * vn + r[1, 0] * ve + r[2, 0] * vd
    vby = r[0, 1] * vn + r[1, 1] * ve + r[2, 1] * vd
    wx, wy, wz = v[10], v[11], v[12]
    kf, km, lam, mu = p[P_KF], p[P_KM], p[P_LAMBDA], p[P_MU]
    for k in range(6):
        wrench[k] = 0.0
    n = rotor_count(p)
    for i in range(n):
        o = P_ROTORS + 1 + P_ROTOR_SIZE * i
        rx, ry, rz, spin = p[o], p[o + 1], p[o + 2], p[o + 3]
        wi = v[STATE_SIZE + i]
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
        wrench[5] += rx * fy - ry * fx + spin * km * thrust
    if contact:
        _contact_wrench(v, 0, r, p, wrench)
    m, kdv, kdw = p[P_MASS], p[P_KDV], p[P_KDW]
    out[0] = vn
    out[1] = ve
    out[2] = vd
    out[3] = (r[0, 0] * wrench[0] + r[0, 1] * wrench[1] + r[0, 2] * wrench[2] - kdv * vn) / m
    out[4] = (r[1, 0] * wrench[0] + r[1, 1] * wrench[1] + r[1, 2] * wrench[2] - kdv * ve) / m
    out[5] = ((r[2, 0] * wrench[0] + r[2, 1] * wrench[1] + r[2, 2] * wrench[2] - kdv * vd) / m
              + p[P_GRAVITY])
    qw, qx, qy, qz = v[6], v[7], v[8], v[9]
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy + qz * wx - qx * wz)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    jx, jy, jz = p[P_INERTIA], p[P_INERTIA + 1], p[P_INERTIA + 2]
    out[10] = (wrench[3] - kdw * wx - (jz - jy) * wy * wz) / jx
    out[11] = (wrench[4] - kdw * wy - (jx - jz) * wz * wx) / jy
    out[12] = (wrench[5] - kdw * wz - (jy - jx) * wx * wy) / jz
    for i in range(n):
        if lag:
            err = target[i] - v[STATE_SIZE + i]
            tau = p[P_TAU_UP] if err > 0 else p[P_TAU_DOWN]
            out[STATE_SIZE + i] = err / tau
        else:
            out[STATE_SIZE + i] = 0.0


@njit(cache=True)
def derivative(s, target, p, lag, contact, out):
    """ds/dt of the (13 + N)-D vehicle state for rotor targets ``target`` (N, rad/s) into out;
    without ``lag`` the rotor speeds are held."""
    _derivative_into(s, target, p, lag, contact, np.empty((3, 3)), np.empty(6), out)


@njit(cache=True)
def integrate(s, target, p, h, steps, lag, contact):
    """``steps`` RK4 substeps of length h from s; returns the new (13 + N)-D state."""
    size = s.shape[0]
    x = s.copy()
    stage, k1, k2, k3, k4 = (np.empty(size), np.empty(size), np.empty(size), np.empty(size),
                             np.empty(size))
    r, wrench = np.empty((3, 3)), np.empty(6)
    for _ in range(steps):
        _derivative_into(x, target, p, lag, contact, r, wrench, k1)
        for k in range(size):
            stage[k] = x[k] + 0.5 * h * k1[k]
        _derivative_into(stage, target, p, lag, contact, r, wrench, k2)
        for k in range(size):
            stage[k] = x[k] + 0.5 * h * k2[k]
        _derivative_into(stage, target, p, lag, contact, r, wrench, k3)
        for k in range(size):
            stage[k] = x[k] + h * k3[k]
        _derivative_into(stage, target, p, lag, contact, r, wrench, k4)
        for k in range(size):
            x[k] += (h / 6.0) * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        _normalize_quaternion_at(x, 0)
    return x


@njit(cache=True)
def rotor_targets_into(u, p, low, target):
    """Commanded speeds u (N, rad/s) after each rotor's speed scale and the limits
    [low, w_max], into target (N)."""
    for i in range(rotor_count(p)):
        raw = p[P_ROTORS + 1 + P_ROTOR_SIZE * i + 4] * u[i]
        target[i] = low if raw < low else p[P_W_MAX] if raw > p[P_W_MAX] else raw
