"""One control step of N vehicles in one compiled call, the vehicles spread over the threads
numba is given (prange: each vehicle writes only its own rows): the batched environment's kernel
(training/envs/vector.py; docs/design.md §9).

Per vehicle it does what ``QuadrotorEnv.step`` does through the in-process backend, with the same
compiled kernels: the step's task cost (groundstation/cost.py ``task_values``) of the motion-capture
state it started in, the rotor targets and the physics with its contact and crash checks
(flightstack/sim/airframe.py ``advance``; a crashed airframe freezes), then the sensors
(flightstack/sim/sensors.py ``_sense``, the laser fan's ray casting among them) and the observation
as the onboard link carries it. A crash adds the crashed vehicle's cost until the cap
(training/envs/episodes.py ``StepCost.crash``), as the single environment does. The
observation as the onboard link carries it (``observe_frame``: the message table's own
``convert`` and the codec's ``m_from_cm``) is the single environment's too; tests/unit/
test_envs.py holds it equal to what deploy decodes from the encoded messages.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from flightstack.core import codec, messages
from flightstack.core.dynamics import rotor_targets
from flightstack.core.layout import LASER_MAX_RANGE_M, N_LASERS, ObservationLayout
from flightstack.sim.airframe import CLEAR, advance
from flightstack.sim.sensors import O_DOWN, O_GYRO, O_MOCAP, O_Q, O_RANGES, O_VEL, _sense
from groundstation.cost import task_values

_convert = messages.convert_compiled
_m_from_cm = njit(cache=True)(codec.m_from_cm)


def wire_table(layout: ObservationLayout) -> tuple[np.ndarray, np.ndarray, float]:
    """(offsets, units, max_cm) of the observation's wire round trip: the layout's offsets
    (ranges, velocity, attitude, rates, downward range or -1), the ``convert`` arguments of
    OBSTACLE_DISTANCE.distances and DISTANCE_SENSOR.current_distance (rows), and the fan's
    max_distance on the wire."""
    down = -1 if layout.range_down is None else layout.range_down.start
    at = np.array([layout.ranges.start, layout.v_ned.start, layout.q_wxyz.start,
                   layout.w_frd.start, down], np.int64)
    rows = []
    for name, field in (("OBSTACLE_DISTANCE", "distances"),
                        ("DISTANCE_SENSOR", "current_distance")):
        params, integer = messages.conversion(name, field)
        rows.append((*params, float(integer)))
    max_cm = messages.wire_value("OBSTACLE_DISTANCE", "max_distance", LASER_MAX_RANGE_M)
    return at, np.array(rows, np.float64), max_cm


@njit(cache=True, inline="always")
def _sent(value, units, row):
    """``messages.convert`` of value with units[row]'s arguments."""
    u = units[row]
    return _convert(value, u[0], u[1], u[2], u[3], u[4], u[5], u[6], u[7], u[8] != 0.0)


@njit(cache=True)
def observe_frame(readings, at, units, max_cm, low, high, out):
    """The observation of one sensor frame's readings as the onboard link carries it (the
    laser fan in whole centimetres through OBSTACLE_DISTANCE's Unit, velocity, attitude and
    rates as float32, the downward range through DISTANCE_SENSOR's), clipped to [low, high],
    into out (float32); ``wire_table`` gives at, units and max_cm."""
    o = np.empty(out.shape[0])
    for j in range(N_LASERS):
        cm = _sent(readings[O_RANGES + j], units, 0)
        m = LASER_MAX_RANGE_M if cm > max_cm else _m_from_cm(cm)
        o[at[0] + j] = min(max(min(m, LASER_MAX_RANGE_M), 0.0), LASER_MAX_RANGE_M)
    flip = np.float32(readings[O_Q]) < 0.0
    for k in range(3):
        o[at[1] + k] = np.float32(readings[O_VEL + k])
        o[at[3] + k] = np.float32(readings[O_GYRO + k])
    for k in range(4):
        q = np.float64(np.float32(readings[O_Q + k]))
        o[at[2] + k] = -q if flip else q
    if at[4] >= 0:
        o[at[4]] = _m_from_cm(_sent(readings[O_DOWN], units, 1))
    for k in range(o.shape[0]):
        out[k] = np.float32(min(max(o[k], low[k]), high[k]))


@njit(cache=True, parallel=True)
def step_batch(active, u, sent, s, airborne, x, t, z, steps, p, low_rad_s, h, n, checks, points_frd,
               beams_frd, stds, sense_at, cylinders, n_cylinders, walls, n_walls, ceiling_m,
               max_alt_m, v_star, z_star, q_star, w_star, u_hover, weights, d_safe, hover,
               at, units, max_cm, obs_low, obs_high, readings, obs, cost, outcome, at_crash):
    """One control step of every active vehicle i (module docstring), in place.

    Per vehicle: u (4,) the rotor speeds asked for (what the step's cost is of), sent (4,)
    as the motor command delivers them; s (17,) the airframe's state and airborne its flag; x
    (13,) the motion-capture state of the last frame; t the steps flown; z (steps, Z_SIZE) the
    episode's standard normals, row t for the step's frame; the nearby obstacles
    cylinders[:n_cylinders], walls[:n_walls]; ceiling, crash altitude; the task cost's targets. Out:
    readings, obs (the frame's, sampled after a crash too, as the vehicle samples it), cost (ℓ, and
    the crash's), outcome (``advance``'s), at_crash (the state ``advance`` crashed in, before the
    airframe froze: what the crash's words describe).
    """
    for i in prange(active.shape[0]):
        if not active[i]:
            continue
        xx = np.empty((2, 13))
        near_cylinders = cylinders[i, :n_cylinders[i]]
        near_walls = walls[i, :n_walls[i]]
        xx[0] = x[i]
        xx[1] = x[i]
        c = task_values(xx, u[i:i + 1], v_star[i], z_star[i], q_star[i], w_star[i], u_hover,
                        weights, d_safe[i], near_cylinders, near_walls, ceiling_m[i])[0]
        target, _ = rotor_targets(sent[i], p, low_rad_s)
        result, airborne[i], _ = advance(
            s[i], target, p, h, n, checks, points_frd, near_cylinders, near_walls,
            ceiling_m[i], max_alt_m[i], airborne[i], False)
        t[i] += 1
        outcome[i] = result
        if result != CLEAR:  # the airframe freezes: rotors stopped, no motion (Vehicle._crash)
            at_crash[i] = s[i]
            for k in range(3):
                s[i, 3 + k] = 0.0
                s[i, 10 + k] = 0.0
            for k in range(4):
                s[i, 13 + k] = 0.0
        _sense(s[i], target, p, beams_frd, near_cylinders, near_walls, ceiling_m[i],
               z[i, t[i] - 1], stds, True, sense_at, readings[i])
        x[i] = readings[i, O_MOCAP:O_MOCAP + 13]
        observe_frame(readings[i], at, units, max_cm, obs_low, obs_high, obs[i])
        if result != CLEAR:
            xx[0] = x[i]
            for k in range(3):
                xx[0, 3 + k] = 0.0
                xx[0, 10 + k] = 0.0
            xx[1] = xx[0]
            c += task_values(xx, hover, v_star[i], z_star[i], q_star[i], w_star[i], u_hover,
                             weights, d_safe[i], near_cylinders, near_walls,
                             ceiling_m[i])[0] * max(steps - t[i], 0)
        cost[i] = c
