"""The vehicle's built-in cascaded controller: every mode but motor-level OFFBOARD.

Position -> velocity -> acceleration -> attitude -> body rates -> torques -> rotor speeds,
the structure of PX4's multicopter controllers, on the *nominal* model (the vehicle's own
flight control does not know the true parameters either); the last step is the control
allocation (flightstack/autopilot/allocation.py), over however many rotors the airframe has.
It runs at 100 Hz inside each 0.05 s period. A ``Setpoint`` enters at the position loop
(TAKEOFF, LOITER, LAND, RTL, the offboard position, velocity and acceleration setpoints,
POSCTL, ALTCTL); an ``AttitudeSetpoint`` at the attitude or the rate loop (offboard
SET_ATTITUDE_TARGET, STABILIZED, ACRO).

The loops are proportional, with integrators where the gains give them (the vehicle's own
controller: flightstack/autopilot/flightcontrol.py VEHICLE_GAINS; the ground station's has
none): the rate loop's, as PX4's RateControl (src/lib/rate_control): the body-rate error
integrated with less weight above 400 deg/s, not further in a direction the allocation could
not give (its ``unallocated`` torque), within a limit, only while airborne; the vertical
velocity loop's, as PX4's PositionControl::_velocityControl (src/modules/mc_pos_control), an
acceleration (m/s²) within 1 g: not winding further up while the collective thrust is at its
upper limit (all the rotors' full thrust) nor further down at its lower one (the loop's 0.7 g
of descent), only while airborne. Both forget on disarming (``reset_integrators``). They win
back a steady torque or lack of thrust the nominal model does not know of, such as a motor that
stops unseen. PX4's MC_YAW_TQ_CUTOFF low-pass on the yaw torque is left out: it lags the yaw
torque by 80 ms behind a yaw rate loop whose gain (``rate``, 25/s) is many times PX4's, and the
lag makes that loop ring at the rotors' limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from flightstack.autopilot.allocation import ControlAllocator
from flightstack.core.layout import STATE
from flightstack.core.params import QuadrotorParams
from flightstack.core.quaternion import (
    quat_conjugate,
    quat_from_matrix,
    quat_multiply,
    quat_to_matrix,
)

MAX_TILT_RAD = math.radians(30.0)
"""Tilt limit of the position controller."""
DESCENT_LIMIT = 0.7
"""The position loop's largest downward acceleration, a share of gravity: the collective
thrust's lower limit."""
RATE_INTEGRAL_FADE_RAD_S = math.radians(400.0)
"""Rate error at which the rate integrator stops integrating (PX4's RateControl i_factor:
1 - (e / 400 deg/s)^2)."""
UNSET3 = np.full(3, np.nan)
"""A 3-vector setpoint component that is not set (PX4's NaN convention)."""
UNSET4 = np.full(4, np.nan)
"""An attitude that is not set (body rates only)."""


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
    rate_integral: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Per body axis, the rate integrator's gain relative to ``rate``, 1/s (PX4's
    MC_*RATE_I / MC_*RATE_P); 0: none."""
    rate_integral_limit_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Per body axis, the rate integrator's limit as a body-rate error (PX4's
    MC_*_INT_LIM / MC_*RATE_P)."""
    velocity_z_integral: float = 0.0
    """Integrated vertical velocity error to acceleration, 1/s² (PX4's MPC_Z_VEL_I_ACC);
    0: none."""
    update_s: float = 0.0
    """Time between the loops' updates, the integrators' step."""


@dataclass(frozen=True)
class Setpoint:
    """What the position loop tracks, in local NED, with the speed limits that apply.

    NaN marks a component that is not set, as in PX4's trajectory setpoints: on each axis a
    position is tracked with the velocity (if set) as feed-forward, else the velocity is
    tracked, else the acceleration alone is flown; an acceleration adds as feed-forward. A NaN
    heading holds the present one turning at ``yaw_rate_rad_s`` (NaN: 0).
    """

    p_ned_m: np.ndarray
    """Target position (NaN components: not set)."""
    yaw_rad: float
    """Target heading (NaN: not set)."""
    max_xy_m_s: float = 3.0
    """Horizontal speed limit."""
    max_up_m_s: float = 1.5
    """Climb speed limit."""
    max_down_m_s: float = 1.0
    """Descent speed limit."""
    v_ned_m_s: np.ndarray = field(default_factory=lambda: UNSET3)
    """Velocity target or feed-forward (NaN components: not set)."""
    a_ned_m_s2: np.ndarray = field(default_factory=lambda: UNSET3)
    """Acceleration feed-forward (NaN components: not set)."""
    yaw_rate_rad_s: float = math.nan
    """Heading rate when no heading is set."""


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What the attitude or rate loop tracks (SET_ATTITUDE_TARGET, STABILIZED, ACRO).

    With an attitude the body rates add as feed-forward; without one (NaN) the body rates are
    the target. Thrust is PX4's normalized collective thrust: the fraction of all the rotors'
    full thrust (hover is about 0.52 for the IRIS+).
    """

    q_wxyz: np.ndarray
    """Target attitude, body FRD to local NED (NaN: rates only)."""
    w_frd_rad_s: np.ndarray
    """Body-rate target or feed-forward (NaN components: 0)."""
    thrust: float
    """Collective thrust in [0, 1]."""


class Integrals(NamedTuple):
    """What the integrators hold, as PX4's rate_ctrl_status (rollspeed_integ ...) and its
    position control's velocity integral show them."""

    rate_rad_s: np.ndarray
    """The rate integrator, per body axis, as a body-rate error added to the present one."""
    climb_m_s2: float
    """The vertical velocity integrator, NED acceleration (negative: up)."""


class CascadedController:
    """Maps (state, setpoint) to rotor speeds for one nominal airframe."""

    def __init__(self, nominal: QuadrotorParams, gains: Gains | None = None):
        self.params = nominal
        self.gains = gains or Gains()
        self._inertia = np.array(nominal.inertia_kg_m2)
        self.allocator = ControlAllocator(nominal)
        """The thrust and torque as rotor speeds, less the motors failures remove."""
        rotors = nominal.rotor_count
        self._full_thrust_n = rotors * nominal.thrust_coefficient * nominal.max_speed_rad_s ** 2
        # Rotor drag at hover decelerates as lambda_1 sum|w| / m per m/s (paper §III-A): the
        # velocity loop feeds it forward, as it has no integrator.
        self._drag_per_m_s = (nominal.rotor_drag_coefficient * rotors
                              * nominal.hover_speed_rad_s / nominal.mass_kg)
        self._position_loop: tuple | None = None
        """The latest position-loop update: (setpoint, velocity setpoint, acceleration
        setpoint), read by ``position_target``."""
        self._attitude_loop: tuple | None = None
        """The latest attitude and rate loop update: (attitude, clipped body rates, thrust N),
        read by ``attitude_target``."""
        self._rate_integrator = any(self.gains.rate_integral)
        self._rate_integral = np.zeros(3)
        """The rate integrator, as a body-rate error (rad/s) added to the present one."""
        self._climb_integral = 0.0
        """The vertical velocity integrator, NED acceleration (m/s²)."""
        self.airborne = False
        """The integrators run (the flight control sets it from the land detector)."""

    @property
    def position_target(self) -> Setpoint | None:
        """What the position loop flew in its latest update, as PX4's position controller
        publishes it (PositionControl::getLocalPositionSetpoint, the
        vehicle_local_position_setpoint of POSITION_TARGET_LOCAL_NED.hpp): the target position
        and heading (NaN: not set), the velocity setpoint the loop made of them (NaN on an axis
        flown by acceleration alone), the acceleration setpoint, the heading rate asked (NaN:
        not set) and the setpoint's limits; None before the first update."""
        if self._position_loop is None:
            return None
        sp, v_sp, a_sp = self._position_loop
        return Setpoint(sp.p_ned_m, sp.yaw_rad, sp.max_xy_m_s, sp.max_up_m_s, sp.max_down_m_s,
                        np.array(v_sp), a_sp, sp.yaw_rate_rad_s)

    @property
    def attitude_target(self) -> AttitudeSetpoint | None:
        """What the attitude and rate loops flew in their latest update, as PX4's
        vehicle_attitude_setpoint and vehicle_rates_setpoint hold them (ATTITUDE_TARGET.hpp):
        the attitude (NaN when only body rates are flown), the body-rate setpoint after its
        limit, and the collective thrust as a fraction of full thrust; None before the first
        update."""
        if self._attitude_loop is None:
            return None
        q, w_sp, thrust_n = self._attitude_loop
        return AttitudeSetpoint(q, w_sp, thrust_n / self._full_thrust_n)

    @property
    def integrals(self) -> Integrals:
        """What the integrators hold now (a copy)."""
        return Integrals(self._rate_integral.copy(), self._climb_integral)

    def reset_integrators(self) -> None:
        """Forget what the integrators hold (disarmed)."""
        self._rate_integral = np.zeros(3)
        self._climb_integral = 0.0

    def rotor_speeds(self, x: np.ndarray, sp: Setpoint) -> np.ndarray:
        """Rotor speeds (rad/s) that steer x (13,) toward the setpoint, by Setpoint's NaN rules."""
        g = self.gains
        gain_p = (g.position_xy, g.position_xy, g.position_z)
        gain_v = (g.velocity_xy, g.velocity_xy, g.velocity_z)
        v_sp = [0.0, 0.0, 0.0]
        for i in range(3):
            p_sp, v_ff = float(sp.p_ned_m[i]), float(sp.v_ned_m_s[i])
            if not math.isnan(p_sp):
                v_sp[i] = gain_p[i] * (p_sp - x[i]) + (0.0 if math.isnan(v_ff) else v_ff)
            else:
                v_sp[i] = v_ff
        speed_xy = math.hypot(v_sp[0], v_sp[1])
        if speed_xy > sp.max_xy_m_s:
            v_sp[0] *= sp.max_xy_m_s / speed_xy
            v_sp[1] *= sp.max_xy_m_s / speed_xy
        if not math.isnan(v_sp[2]):
            v_sp[2] = min(max(v_sp[2], -sp.max_up_m_s), sp.max_down_m_s)
        a_sp = np.empty(3)
        for i in range(3):
            a_ff = float(sp.a_ned_m_s2[i])
            a_ff = 0.0 if math.isnan(a_ff) else a_ff
            if math.isnan(v_sp[i]):
                a_sp[i] = a_ff
            else:
                drag = self._drag_per_m_s * v_sp[i] if i < 2 else 0.0
                a_sp[i] = gain_v[i] * (v_sp[i] - x[3 + i]) + a_ff + drag
        climb = g.velocity_z_integral > 0.0 and not math.isnan(v_sp[2])
        if climb:
            a_sp[2] += self._climb_integral
        self._position_loop = (sp, v_sp, a_sp)
        speeds = self.rotor_speeds_for_acceleration(x[STATE.q_wxyz], x[STATE.w_frd], a_sp,
                                                    sp.yaw_rad, sp.yaw_rate_rad_s)
        if climb:
            self._integrate_climb(v_sp[2] - x[5], a_sp[2], self._attitude_loop[2])
        return speeds

    def rotor_speeds_for_acceleration(self, q, w, a_sp_ned, yaw_rad,
                                      yaw_rate_rad_s: float = math.nan) -> np.ndarray:
        """Rotor speeds producing a desired NED acceleration and heading (NaN heading: the
        present one, turning at yaw_rate_rad_s; also the present one while the allocation has
        lost yaw, so that the tilt stays controlled, as PX4's attitude control puts the tilt
        before the heading)."""
        gravity = self.params.gravity_m_s2
        a_xy_max = gravity * math.tan(MAX_TILT_RAD)
        a = np.array(a_sp_ned, dtype=float)
        norm_xy = math.hypot(a[0], a[1])
        if norm_xy > a_xy_max:
            a[:2] *= a_xy_max / norm_xy
        a[2] = min(a[2], DESCENT_LIMIT * gravity)
        force = self.params.mass_kg * (a - np.array([0.0, 0.0, gravity]))
        b3_des = -force / np.linalg.norm(force)
        r = quat_to_matrix(q)
        thrust = max(0.0, float(-force @ r[:, 2]))
        heading = (yaw_rad if math.isfinite(yaw_rad) and not self.allocator.yaw_lost
                   else math.atan2(r[1, 0], r[0, 0]))
        q_des = _attitude_from_thrust_axis(b3_des, heading)
        w_sp = self._rates_toward(q, q_des)
        if not math.isfinite(yaw_rad):
            w_sp[2] = yaw_rate_rad_s if math.isfinite(yaw_rate_rad_s) else 0.0
        return self._rotor_speeds_for_rates(thrust, w, w_sp, q_des)

    def rotor_speeds_for_attitude(self, x: np.ndarray, sp: AttitudeSetpoint) -> np.ndarray:
        """Rotor speeds that fly an attitude (or body rates) at a collective thrust (the
        attitude's tilt at the present heading while the allocation has lost yaw)."""
        q, w = x[STATE.q_wxyz], x[STATE.w_frd]
        w_ff = np.nan_to_num(sp.w_frd_rad_s)
        if np.all(np.isfinite(sp.q_wxyz)):
            q_sp = sp.q_wxyz / np.linalg.norm(sp.q_wxyz)
            if self.allocator.yaw_lost:
                r = quat_to_matrix(q)
                q_sp = _attitude_from_thrust_axis(quat_to_matrix(q_sp)[:, 2],
                                                  math.atan2(r[1, 0], r[0, 0]))
            w_sp = self._rates_toward(q, q_sp) + w_ff
        else:
            q_sp, w_sp = UNSET4, w_ff
        thrust_n = min(max(sp.thrust, 0.0), 1.0) * self._full_thrust_n
        return self._rotor_speeds_for_rates(thrust_n, w, w_sp, q_sp)

    def _rates_toward(self, q, q_des) -> np.ndarray:
        """Body-rate setpoint turning attitude q toward q_des (proportional on the error)."""
        q_err = quat_multiply(quat_conjugate(q), q_des)
        sign = 1.0 if q_err[0] >= 0 else -1.0
        return 2.0 * self.gains.attitude * sign * q_err[1:4]

    def _rotor_speeds_for_rates(self, thrust_n: float, w, w_sp, q_sp) -> np.ndarray:
        """Rate loop and mixer: body rates toward w_sp (limited) at a collective thrust; the
        attitude q_sp they come of is kept with them (``attitude_target``)."""
        w_sp = np.clip(w_sp, -self.gains.max_rate_rad_s, self.gains.max_rate_rad_s)
        self._attitude_loop = (q_sp, w_sp, thrust_n)
        j = self._inertia
        error = w_sp - w
        if not self._rate_integrator:
            torque = j * (self.gains.rate * error) + np.cross(w, j * w)
            return self.allocator.mix(thrust_n, torque)
        torque = j * (self.gains.rate * (error + self._rate_integral)) + np.cross(w, j * w)
        self._integrate_rates(error)
        return self.allocator.mix(thrust_n, torque)

    def _integrate_rates(self, error: np.ndarray) -> None:
        """One step of the rate integrator (module docstring), after the torque it adds to,
        as PX4's RateControl::update; the allocation's ``unallocated`` torque is the previous
        update's, as PX4's control_allocator_status."""
        if not self.airborne:
            return
        g = self.gains
        left = self.allocator.unallocated
        for i in range(3):
            e = float(error[i])
            e = min(e, 0.0) if left[i] > 0.0 else max(e, 0.0) if left[i] < 0.0 else e
            fade = max(0.0, 1.0 - (e / RATE_INTEGRAL_FADE_RAD_S) ** 2)
            limit = g.rate_integral_limit_rad_s[i]
            self._rate_integral[i] = min(max(
                self._rate_integral[i] + fade * g.rate_integral[i] * e * g.update_s, -limit),
                limit)

    def _integrate_climb(self, error_m_s: float, a_down_m_s2: float, thrust_n: float) -> None:
        """One step of the vertical velocity integrator (module docstring) after the update
        that flew the NED acceleration ``a_down_m_s2`` at the collective ``thrust_n``: held
        where the thrust is at a limit and the error asks beyond it, as PX4's anti-windup;
        reset on the ground, as PX4's position control before takeoff."""
        if not self.airborne:
            self._climb_integral = 0.0
            return
        limit = self.params.gravity_m_s2
        if ((a_down_m_s2 >= DESCENT_LIMIT * limit and error_m_s >= 0.0)
                or (thrust_n >= self._full_thrust_n and error_m_s <= 0.0)):
            return
        self._climb_integral = min(max(
            self._climb_integral + self.gains.velocity_z_integral * error_m_s
            * self.gains.update_s, -limit), limit)


def _attitude_from_thrust_axis(b3_ned, yaw_rad) -> np.ndarray:
    """Quaternion whose body z axis is b3 (pointing down) with the given heading."""
    x_c = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    b2 = np.cross(b3_ned, x_c)
    b2 /= np.linalg.norm(b2)
    b1 = np.cross(b2, b3_ned)
    return quat_from_matrix(np.column_stack([b1, b2, b3_ned]))
