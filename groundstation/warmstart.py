"""Initial controls for offline iLQG: hover, stabilized (docs/decisions.md §6).

Constant hover rotor speeds from a moving start tumble within seconds (rotor drag pitches the
vehicle), and iLQG started there ends in poor local optima (yaw spins). So the initial
controls come from the built-in cascaded controller (flightstack.autopilot.cascade) flying the
task's velocity at the task's altitude on the nominal model, obstacles ignored: a hover-like,
stable trajectory that iLQG then bends around the obstacles.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.autopilot.cascade import CascadedController, Gains
from flightstack.core.layout import STATE
from groundstation.model import Model

WARM_START_GAINS = Gains(position_xy=0.0, position_z=1.0, velocity_xy=1.5, velocity_z=2.0,
                         attitude=4.0, rate=10.0)
"""Loop gains slow enough for one update per 0.05 s control period."""


def stabilized_hover_controls(model: Model, x0, velocity_ned_m_s, altitude_m: float,
                              steps: int) -> np.ndarray:
    """Controls (steps, 4) of the cascaded controller holding v* and the altitude from x0."""
    controller = CascadedController(model.params, WARM_START_GAINS)
    v_star = np.asarray(velocity_ned_m_s, dtype=np.float64)
    yaw = math.atan2(v_star[1], v_star[0]) if np.hypot(v_star[0], v_star[1]) > 1e-6 else 0.0
    gains = WARM_START_GAINS
    p = model.params
    # Rotor drag at hover decelerates as lambda_1 sum|w| / m: feed it forward, as the loops
    # have no integrator.
    drag_per_m_s = p.rotor_drag_coefficient * 4.0 * p.hover_speed_rad_s / p.mass_kg
    x = np.asarray(x0, dtype=np.float64).copy()
    us = np.empty((steps, 4))
    for t in range(steps):
        v_sp_z = gains.position_z * (-altitude_m - x[2])
        a_sp = np.array([gains.velocity_xy * (v_star[0] - x[3]) + drag_per_m_s * v_star[0],
                         gains.velocity_xy * (v_star[1] - x[4]) + drag_per_m_s * v_star[1],
                         gains.velocity_z * (v_sp_z - x[5])])
        us[t] = np.clip(controller.rotor_speeds_for_acceleration(x[STATE.q_wxyz], x[STATE.w_frd],
                                                                 a_sp, yaw),
                        model.u_low, model.u_high)
        x = model.predict(x, us[t])
    return us
