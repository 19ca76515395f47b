"""The simulated airframe: physical state, motors, ground contact and crash detection.

The vehicle integrates the true parameters (``flightstack.core.dynamics``) over one control
period at a time. It knows nothing of modes or MAVLink: the flight control gives it rotor
targets and the commander's status says whether a ground contact is a landing.
docs/design.md §2 defines a crash: the body touching an obstacle, or the ground outside a
landing, or climbing above the obstacles' height; a crashed vehicle stops its motors and
freezes until it is reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.core import multirotor
from flightstack.core.dynamics import SUBSTEPS, integrate, rotation_into, rotor_targets_into
from flightstack.core.geometry import signed_distance_many
from flightstack.core.layout import CONTROL_PERIOD_S, STATE
from flightstack.core.params import QuadrotorParams
from flightstack.core.quaternion import quat_from_euler, tilt_angle

CHECKS_PER_STEP = 4
"""Collision checks per control period (every 12.5 ms: 6 cm of travel at 5 m/s)."""
AIRBORNE_CLEARANCE_M = 0.02
"""The body's lowest corner must be this high for the vehicle to count as airborne."""
LANDING_MAX_DESCENT_M_S = 1.5
"""Touching down faster than this is a crash even when landing."""
LANDING_MAX_TILT_RAD = math.radians(35.0)
"""Touching down more tilted than this is a crash even when landing."""


def body_sample_points_frd(box_m) -> np.ndarray:
    """Corners and edge midpoints of the collision box's top and bottom faces (16, 3), FRD."""
    hl, hw, hh = 0.5 * box_m[0], 0.5 * box_m[1], 0.5 * box_m[2]
    rim = [(hl, hw), (hl, 0.0), (hl, -hw), (0.0, -hw), (-hl, -hw), (-hl, 0.0), (-hl, hw),
           (0.0, hw)]
    return np.array([(x, y, z) for z in (-hh, hh) for x, y in rim])


@njit(cache=True)
def body_clearance(s, points_frd, cylinders, walls, ceiling_m):
    """(obstacle clearance, lowest point's z) of the body sample points at vehicle state s.

    The clearance is the minimum signed distance of the points to obstacles and ceiling
    (<= 0: contact); z is NED, so the lowest point's z > 0 means it is below the ground.
    """
    r = np.empty((3, 3))
    rotation_into(s[6:10], r)
    world = np.empty_like(points_frd)
    lowest = -np.inf
    for k in range(points_frd.shape[0]):
        for i in range(3):
            world[k, i] = s[i] + r[i, 0] * points_frd[k, 0] + r[i, 1] * points_frd[k, 1] + (
                r[i, 2] * points_frd[k, 2])
        lowest = max(lowest, world[k, 2])
    clearance = np.inf
    if cylinders.shape[0] > 0 or walls.shape[0] > 0 or ceiling_m < np.inf:
        clearance = signed_distance_many(world, cylinders, walls, ceiling_m, False)
    return clearance, lowest


CLEAR, HIT_OBSTACLE, TOO_HIGH, HIT_GROUND, HARD_LANDING, NON_FINITE = range(6)
"""Outcomes of ``advance``."""


@njit(cache=True, inline="always")
def _body_outcome(x, points_frd, cylinders, walls, ceiling_m, max_alt_m, airborne,
                  landing_allowed):
    """The body's checks after a block of substeps: (outcome, airborne, touched the ground
    now), as ``advance`` describes them."""
    if not np.all(np.isfinite(x)):
        return NON_FINITE, airborne, False
    if -x[2] > max_alt_m:
        return TOO_HIGH, airborne, False
    clearance, lowest = body_clearance(x, points_frd, cylinders, walls, ceiling_m)
    if clearance <= 0.0:
        return HIT_OBSTACLE, airborne, False
    if lowest < -AIRBORNE_CLEARANCE_M:
        return CLEAR, True, False
    if lowest > 0.0:
        if airborne:
            if not landing_allowed:
                return HIT_GROUND, airborne, True
            if x[5] > LANDING_MAX_DESCENT_M_S or tilt_angle(x[6:10]) > LANDING_MAX_TILT_RAD:
                return HARD_LANDING, airborne, True
        return CLEAR, False, True
    return CLEAR, airborne, False


@njit(cache=True)
def advance(s, target, p, h, n, checks, points_frd, cylinders, walls, ceiling_m, max_alt_m,
            airborne, landing_allowed):
    """Integrate ``checks`` x ``n`` RK4 substeps, checking the body after every ``n``, in
    place: s (17,) becomes the state where the step ends (no new array to box for the caller).

    Returns (outcome, airborne, touched_ground). The first contact ends the step: an obstacle
    or the ceiling, climbing above ``max_alt_m``, or the ground while airborne (a crash unless
    ``landing_allowed``; a hard landing when too fast or too tilted).
    """
    x = s
    touched = False
    outcome = CLEAR
    for _ in range(checks):
        x = integrate(x, target, p, h, n, True, True)
        outcome, airborne, now = _body_outcome(x, points_frd, cylinders, walls, ceiling_m,
                                               max_alt_m, airborne, landing_allowed)
        touched = touched or now
        if outcome != CLEAR:
            break
    s[:] = x
    return outcome, airborne, touched


@njit(cache=True)
def advance_rotors(s, target, p, h, n, checks, points_frd, cylinders, walls, ceiling_m,
                   max_alt_m, airborne, landing_allowed):
    """``advance`` of an N-rotor airframe: the same checks on multirotor.integrate's state
    (13 + N, SIH's body drag included), p its packed_rotors vector. A kernel of its own, so
    that the quad's ``advance`` stays compiled as the paper's path flies it. numba caches it
    keyed by this file alone, multirotor.integrate compiled in: a change of that kernel or of
    the packed_rotors layout comes with a change of this file."""
    x = s
    touched = False
    outcome = CLEAR
    for _ in range(checks):
        x = multirotor.integrate(x, target, p, h, n, True, True)
        outcome, airborne, now = _body_outcome(x, points_frd, cylinders, walls, ceiling_m,
                                               max_alt_m, airborne, landing_allowed)
        touched = touched or now
        if outcome != CLEAR:
            break
    s[:] = x
    return outcome, airborne, touched


def crash_reason(outcome: int, s: np.ndarray) -> str:
    """Words for a crash outcome of ``advance``, with where it happened (state s as
    ``advance`` returned it)."""
    where = f"n={s[0]:.2f} e={s[1]:.2f} alt={-s[2]:.2f}"
    speed = math.sqrt(s[3] ** 2 + s[4] ** 2 + s[5] ** 2)
    return {
        HIT_OBSTACLE: f"hit an obstacle at {where}",
        TOO_HIGH: f"climbed above the obstacles ({-s[2]:.2f} m)",
        HIT_GROUND: f"hit the ground at {speed:.2f} m/s at {where}",
        HARD_LANDING: f"hard landing ({s[5]:.2f} m/s, "
                      f"{math.degrees(tilt_angle(s[STATE.q_wxyz])):.0f} deg)",
        NON_FINITE: "non-finite state",
    }[outcome]


def substeps_of(dt: float, checks: int) -> tuple[int, float]:
    """(substeps per check n, substep h) of ``advance`` integrating dt with ``checks``
    contact checks at about SUBSTEPS per control period."""
    n = max(1, round(dt / (CONTROL_PERIOD_S / SUBSTEPS) / checks))
    return n, dt / (n * checks)


def contact_reach_m(speed_m_s, dt: float):
    """Radius around the vehicle whose obstacles a step of dt at horizontal speed_m_s can
    touch: the body's reach and a margin, and the distance flown."""
    return 1.0 + speed_m_s * dt


@dataclass
class StepResult:
    """What happened during one control period."""

    crashed: bool = False
    """A crash happened during this step."""
    reason: str = ""
    """Why, for the CRASH: STATUSTEXT."""
    touched_ground: bool = False
    """The body touched the ground during this step."""
    landed: bool = False
    """The vehicle is resting on the ground at the end of the step."""


class Vehicle:
    """The airframe's physical state (13-D state + the N actual rotor speeds) and its events.

    Four rotors fly the quad's kernels (flightstack/core/dynamics.py, the paper's path), more
    the N-rotor ones (flightstack/core/multirotor.py)."""

    def __init__(self, params: QuadrotorParams, world):
        self.params = params
        self.quad = params.rotor_count == 4
        """Flies the quad's kernels (``packed`` is QuadrotorParams.packed(), else
        packed_rotors())."""
        self.packed = params.packed() if self.quad else params.packed_rotors()
        self.world = world
        self.rotors = slice(STATE.size, STATE.size + params.rotor_count)
        """The actual rotor speeds in ``s``."""
        self.s = np.zeros(self.rotors.stop)
        self.s[6] = 1.0
        self.crashed = False
        self.crash_reason = ""
        self.held = False
        self.airborne = False
        self._body_points = body_sample_points_frd(params.collision_box_m)
        self._slope = np.empty(params.rotor_count)
        """Scratch for the rotor targets' d/du, which ``targets`` does not return."""
        self._max_altitude_m = world.crash_altitude_m

    @property
    def x(self) -> np.ndarray:
        """The 13-D state (a copy)."""
        return self.s[:13].copy()

    def reset(self, p_ned_m, yaw_rad: float, v_ned_m_s=(0.0, 0.0, 0.0)) -> None:
        """Place the vehicle (docs/design.md §2 reset): level, rotors at hover, crash cleared.

        In the air it is held in place (the instrumented rig) until ``release``; on the
        ground it rests on its landing gear.
        """
        self.s[:] = 0.0
        half_height = 0.5 * self.params.collision_box_m[2]
        p = np.array(p_ned_m, dtype=np.float64)
        on_ground = p[2] >= -half_height - AIRBORNE_CLEARANCE_M
        if on_ground:
            p[2] = -half_height
        self.s[STATE.p_ned] = p
        self.s[STATE.v_ned] = np.zeros(3) if on_ground else np.asarray(v_ned_m_s, dtype=float)
        self.s[STATE.q_wxyz] = quat_from_euler(0.0, 0.0, yaw_rad)
        self.s[self.rotors] = 0.0 if on_ground else self.params.hover_speed_rad_s
        self.crashed = False
        self.crash_reason = ""
        self.held = not on_ground
        self.airborne = not on_ground

    def warm_up(self) -> None:
        """Run the step's numba kernel once on a scratch state (load or compile it now, not
        during the first step a client is waiting for)."""
        cylinders, walls = self.world.obstacles_near(self.s[0], self.s[1], 1.0)
        (advance if self.quad else advance_rotors)(
            self.s.copy(), np.zeros(self.params.rotor_count), self.packed, 0.0025, 1, 1,
            self._body_points, cylinders, walls, self.world.ceiling_m, self._max_altitude_m,
            self.airborne, True)

    def release(self) -> None:
        """Let go of a vehicle held in the air after a reset."""
        self.held = False

    def targets(self, rotor_speed_rad_s, low_rad_s: float) -> np.ndarray:
        """Rotor targets after the true vehicle's bias and limits (``low`` 0 when stopped), a
        new array (written by the kernel: a returned array costs the call its boxing)."""
        if not self.quad:
            target = np.empty(self.params.rotor_count)
            multirotor.rotor_targets_into(np.asarray(rotor_speed_rad_s, dtype=np.float64),
                                          self.packed, low_rad_s, target)
            return target
        target = np.empty(4)
        rotor_targets_into(np.asarray(rotor_speed_rad_s, dtype=np.float64), self.packed,
                           low_rad_s, target, self._slope)
        return target

    def step(self, target, landing_allowed: bool, dt: float = CONTROL_PERIOD_S,
             checks: int = CHECKS_PER_STEP) -> StepResult:
        """Integrate dt at 400 Hz under constant rotor targets, checking contacts ``checks`` times.
        """
        result = StepResult()
        if self.crashed or self.held:
            result.landed = not self.airborne and not self.crashed
            return result
        n, h = substeps_of(dt, checks)
        north_m, east_m, _, v_north_m_s, v_east_m_s = self.s[:5].tolist()
        cylinders, walls = self.world.obstacles_near(
            north_m, east_m, contact_reach_m(math.hypot(v_north_m_s, v_east_m_s), dt))
        kernel = advance if self.quad else advance_rotors
        outcome, self.airborne, result.touched_ground = kernel(
            self.s, target, self.packed, h, n, checks, self._body_points, cylinders, walls,
            self.world.ceiling_m, self._max_altitude_m, self.airborne, landing_allowed)
        if outcome != CLEAR:
            self._crash(result, crash_reason(outcome, self.s))
        result.landed = not self.airborne and not self.crashed
        return result

    def _crash(self, result: StepResult, reason: str) -> None:
        """Stop the motors and freeze the vehicle."""
        self.crashed = True
        self.crash_reason = reason
        self.s[self.rotors] = 0.0
        self.s[STATE.v_ned] = 0.0
        self.s[STATE.w_frd] = 0.0
        result.crashed = True
        result.reason = reason
