"""The vehicle's built-in cascaded controller (TAKEOFF, LOITER, LAND and failsafes).

Position -> velocity -> acceleration -> attitude -> body rates -> torques -> rotor speeds,
the structure of PX4's multicopter controllers, on the *nominal* model (the autopilot does not
know the true parameters either). It runs at 100 Hz inside each 0.05 s period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.core.params import QuadrotorParams
from flightstack.core.quaternion import (
    quat_conjugate,
    quat_from_matrix,
    quat_multiply,
    quat_to_matrix,
)

MAX_TILT_RAD = math.radians(30.0)
"""Tilt limit of the position controller."""


@dataclass(frozen=True)
class Gains:
    """Loop gains (PX4-like magnitudes)."""

    position_xy: float = 1.0
    """Horizontal position error to velocity, 1/s."""
    position_z: float = 1.2
    """Vertical position error to velocity, 1/s."""
    velocity_xy: float = 2.5
    """Horizontal velocity error to acceleration, 1/s."""
    velocity_z: float = 4.0
    """Vertical velocity error to acceleration, 1/s."""
    attitude: float = 8.0
    """Attitude error to body-rate setpoint, 1/s."""
    rate: float = 25.0
    """Body-rate error to angular acceleration, 1/s."""
    max_rate_rad_s: float = 3.0
    """Body-rate setpoint limit."""


@dataclass(frozen=True)
class Setpoint:
    """A position-hold target with velocity limits, in local NED."""

    p_ned_m: np.ndarray
    """Target position."""
    yaw_rad: float
    """Target heading."""
    max_xy_m_s: float = 3.0
    """Horizontal speed limit."""
    max_up_m_s: float = 1.5
    """Climb speed limit."""
    max_down_m_s: float = 1.0
    """Descent speed limit."""


class CascadedController:
    """Maps (state, setpoint) to rotor speeds for one nominal airframe."""

    def __init__(self, nominal: QuadrotorParams, gains: Gains | None = None):
        self.params = nominal
        self.gains = gains or Gains()
        self._inertia = np.array(nominal.inertia_kg_m2)
        self._mix_inverse = np.linalg.inv(_allocation_matrix(nominal))

    def rotor_speeds(self, x: np.ndarray, sp: Setpoint) -> np.ndarray:
        """Rotor speeds (rad/s) that steer x (13,) toward the setpoint."""
        g = self.gains
        p, v, q, w = x[0:3], x[3:6], x[6:10], x[10:13]
        v_sp = np.empty(3)
        v_sp[:2] = g.position_xy * (sp.p_ned_m[:2] - p[:2])
        v_sp[2] = g.position_z * (sp.p_ned_m[2] - p[2])
        speed_xy = math.hypot(v_sp[0], v_sp[1])
        if speed_xy > sp.max_xy_m_s:
            v_sp[:2] *= sp.max_xy_m_s / speed_xy
        v_sp[2] = min(max(v_sp[2], -sp.max_up_m_s), sp.max_down_m_s)
        a_sp = np.empty(3)
        a_sp[:2] = g.velocity_xy * (v_sp[:2] - v[:2])
        a_sp[2] = g.velocity_z * (v_sp[2] - v[2])
        return self.rotor_speeds_for_acceleration(q, w, a_sp, sp.yaw_rad)

    def rotor_speeds_for_acceleration(self, q, w, a_sp_ned, yaw_rad) -> np.ndarray:
        """Rotor speeds producing a desired NED acceleration and heading."""
        gravity = self.params.gravity_m_s2
        a_xy_max = gravity * math.tan(MAX_TILT_RAD)
        a = np.array(a_sp_ned, dtype=float)
        norm_xy = math.hypot(a[0], a[1])
        if norm_xy > a_xy_max:
            a[:2] *= a_xy_max / norm_xy
        a[2] = min(a[2], 0.7 * gravity)
        force = self.params.mass_kg * (a - np.array([0.0, 0.0, gravity]))
        b3_des = -force / np.linalg.norm(force)
        r = quat_to_matrix(q)
        thrust = max(0.0, float(-force @ r[:, 2]))
        q_des = _attitude_from_thrust_axis(b3_des, yaw_rad)
        q_err = quat_multiply(quat_conjugate(q), q_des)
        sign = 1.0 if q_err[0] >= 0 else -1.0
        w_sp = np.clip(2.0 * self.gains.attitude * sign * q_err[1:4], -self.gains.max_rate_rad_s,
                       self.gains.max_rate_rad_s)
        j = self._inertia
        torque = j * (self.gains.rate * (w_sp - w)) + np.cross(w, j * w)
        return self.mix(thrust, torque)

    def mix(self, thrust_n: float, torque_frd_nm) -> np.ndarray:
        """Rotor speeds for a collective thrust and body torque (squared speeds clipped)."""
        squared = self._mix_inverse @ np.concatenate([[thrust_n], torque_frd_nm])
        lo = self.params.min_speed_rad_s ** 2
        hi = self.params.max_speed_rad_s ** 2
        return np.sqrt(np.clip(squared, lo, hi))


def _allocation_matrix(params: QuadrotorParams) -> np.ndarray:
    """[T, tau_x, tau_y, tau_z] = M @ w^2 for a quad-X (thrust and yaw reaction only)."""
    kf, km = params.thrust_coefficient, params.moment_constant_m
    m = np.zeros((4, 4))
    for i, (rx, ry, _rz) in enumerate(params.rotor_positions_frd_m):
        m[0, i] = kf
        m[1, i] = -ry * kf
        m[2, i] = rx * kf
        m[3, i] = params.rotor_spin[i] * km * kf
    return m


def _attitude_from_thrust_axis(b3_ned, yaw_rad) -> np.ndarray:
    """Quaternion whose body z axis is b3 (pointing down) with the given heading."""
    x_c = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    b2 = np.cross(b3_ned, x_c)
    b2 /= np.linalg.norm(b2)
    b1 = np.cross(b2, b3_ned)
    return quat_from_matrix(np.column_stack([b1, b2, b3_ned]))
