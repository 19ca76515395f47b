"""Quaternion and frame helpers: w-x-y-z quaternions rotating body FRD into local NED.

All functions are numba-compiled so the dynamics kernels can call them; they work on float64
arrays of shape (4,) (quaternions) and (3,) (vectors) and return new arrays, except the
``_into`` ones, which fill the caller's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def quat_multiply(a, b):
    """Hamilton product a ⊗ b."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


@njit(cache=True)
def quat_conjugate(q):
    """Inverse rotation of a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


@njit(cache=True)
def quat_to_matrix(q):
    """Rotation matrix R (body -> NED) of a unit quaternion: v_ned = R @ v_frd."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ])


@njit(cache=True)
def quat_rotate(q, v):
    """R(q) @ v: a body FRD vector expressed in NED."""
    return quat_to_matrix(q) @ v


@njit(cache=True)
def quat_from_rotvec(r):
    """Unit quaternion of the rotation vector r (axis * angle, rad): exp map."""
    angle = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    if angle < 1e-12:
        q = np.array([1.0, 0.5 * r[0], 0.5 * r[1], 0.5 * r[2]])
        return q / math.sqrt(q @ q)
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), s * r[0], s * r[1], s * r[2]])


@njit(cache=True)
def quat_to_rotvec(q):
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion: log map."""
    w = q[0]
    v = q[1:4].copy()
    if w < 0:
        w = -w
        v = -v
    n = math.sqrt(v @ v)
    if n < 1e-12:
        return 2.0 * v
    return v * (2.0 * math.atan2(n, w) / n)


@njit(cache=True)
def quat_from_euler(roll_rad, pitch_rad, yaw_rad):
    """Quaternion of the aerospace 3-2-1 Euler angles (yaw, then pitch, then roll)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


@njit(cache=True)
def quat_to_euler(q):
    """(roll, pitch, yaw) in rad of a unit quaternion, 3-2-1 convention."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sinp = min(1.0, max(-1.0, 2 * (w * y - z * x)))
    pitch = math.asin(sinp)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


@njit(cache=True)
def quat_canonical(q):
    """The same rotation with w >= 0 (the observation's sign convention, docs/design.md §4)."""
    if q[0] < 0:
        return -q
    return q.copy()


@njit(cache=True)
def quat_error(q, q_ref):
    """Body-frame rotation vector from q_ref to q: log(q_ref^-1 ⊗ q) (the 12-D error state)."""
    return quat_to_rotvec(quat_multiply(quat_conjugate(q_ref), q))


@njit(cache=True)
def quat_retract(q_ref, delta):
    """q_ref ⊗ exp(delta): apply a body-frame rotation-vector error to q_ref."""
    return quat_multiply(q_ref, quat_from_rotvec(delta))


@njit(cache=True)
def tilt_angle(q):
    """Angle between body z (down) and NED z (down), rad: 0 when level."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    cos_tilt = w * w - x * x - y * y + z * z
    return math.acos(min(1.0, max(-1.0, cos_tilt)))


@njit(cache=True)
def quat_from_matrix(r):
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s,
                      (r[1, 0] - r[0, 1]) / s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s,
                      (r[0, 2] + r[2, 0]) / s])
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s,
                      (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s,
                      (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    return q if q[0] >= 0 else -q


@njit(cache=True)
def rotvec_right_jacobian_inverse_into(px, py, pz, out):
    """J_r⁻¹(φ) of SO(3) at the rotation vector φ = (px, py, pz), into out (3x3).

    log(exp(φ) exp(ε)) = φ + J_r⁻¹(φ) ε + O(ε²): the derivative of an attitude error
    log(q_ref⁻¹ ⊗ q) along q ⊗ exp(ε) (the tracking cost and the policy's state features).
    J_r⁻¹ = I + ½[φ]× + c₂[φ]×² with [φ]×² = φφᵀ − θ²I, θ = |φ| and
    c₂ = 1/θ² − 1/(2θ tan(θ/2)); below θ = 1e-4 its series 1/12 + θ²/720 (the closed form
    cancels there).
    """
    th = math.sqrt(px ** 2 + py ** 2 + pz ** 2)
    if th < 1e-4:
        c2 = 1.0 / 12.0 + th * th / 720.0
    else:
        c2 = 1.0 / (th * th) - 1.0 / (2.0 * th * math.tan(0.5 * th))
    diag = 1.0 - c2 * th * th
    out[0, 0] = diag + c2 * px * px
    out[1, 1] = diag + c2 * py * py
    out[2, 2] = diag + c2 * pz * pz
    out[0, 1] = -0.5 * pz + c2 * px * py
    out[1, 0] = 0.5 * pz + c2 * px * py
    out[0, 2] = 0.5 * py + c2 * px * pz
    out[2, 0] = -0.5 * py + c2 * px * pz
    out[1, 2] = -0.5 * px + c2 * py * pz
    out[2, 1] = 0.5 * px + c2 * py * pz
