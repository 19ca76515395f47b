"""The stick modes: MANUAL_CONTROL sticks -> what the built-in controller flies.

As PX4's multicopter modes: POSCTL turns the sticks into velocities in the heading frame and holds
position, altitude and heading when they are centred; ALTCTL turns the horizontal sticks into
tilt (a horizontal acceleration) and holds altitude; STABILIZED (and MANUAL) into roll and pitch
angles with the throttle as collective thrust; ACRO into body rates. On the ground POSCTL and
ALTCTL idle until the throttle asks to take off (``waits_for_takeoff``). MANUAL_CONTROL's axes are
PX4's: x pitch (forward +), y roll (right +), z throttle 0..1000 (PX4 maps 0..1000 to 0..1), r yaw
(clockwise +), each ±1000.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.autopilot.cascade import AttitudeSetpoint, Setpoint
from flightstack.core import modes
from flightstack.core.layout import STATE
from flightstack.core.quaternion import quat_from_euler, quat_to_euler

DEADZONE = 0.1
"""Stick deflection that counts as centred (PX4's MPC_HOLD_DZ)."""
HOLD_BELOW_M_S = 0.3
"""Centred sticks brake to this speed, then hold where the vehicle is (as PX4: it stops, then
locks the position, instead of flying back to where the sticks were let go)."""


@dataclass(frozen=True)
class Sticks:
    """One MANUAL_CONTROL sample, normalized."""

    pitch: float
    """Forward stick in [-1, 1] (MANUAL_CONTROL.x, ``codec.decode_manual_control``)."""
    roll: float
    """Right stick in [-1, 1] (y)."""
    throttle: float
    """Throttle in [0, 1] (z)."""
    yaw: float
    """Clockwise stick in [-1, 1] (r)."""

    @classmethod
    def clamped(cls, pitch: float, roll: float, throttle: float, yaw: float) -> Sticks:
        """Normalized sticks clamped to their ranges."""
        def clamp(v, lo, hi):
            return min(max(v, lo), hi)

        return cls(clamp(pitch, -1.0, 1.0), clamp(roll, -1.0, 1.0), clamp(throttle, 0.0, 1.0),
                   clamp(yaw, -1.0, 1.0))

    @property
    def climb(self) -> float:
        """Throttle as a climb demand in [-1, 1] (centre 0.5 holds altitude)."""
        return 2.0 * self.throttle - 1.0


CENTRED = Sticks(0.0, 0.0, 0.5, 0.0)
"""Sticks at rest: hold."""
TAKEOFF_CLIMB = 0.3
"""Climb stick (``Sticks.climb``) above which POSCTL and ALTCTL take off from the ground:
PX4's 65 % throttle (FlightTaskManualAltitude's takeoff check)."""


def waits_for_takeoff(mode: tuple[int, int], sticks: Sticks, landed: bool) -> bool:
    """POSCTL and ALTCTL on the ground idle, level, until the throttle asks to take off, as
    PX4's takeoff state machine holds them: a vehicle landed with the sticks pushed sideways
    neither tilts on its legs nor lifts a skid."""
    return (landed and mode in (modes.POSCTL, modes.ALTCTL)
            and sticks.climb <= TAKEOFF_CLIMB)


def _heading(x: np.ndarray) -> float:
    """Yaw of state x."""
    return float(quat_to_euler(x[STATE.q_wxyz])[2])


class StickFlight:
    """Turns sticks into setpoints; centred, it brakes, then locks position, altitude and
    heading."""

    def __init__(self) -> None:
        self._hold_ne: tuple[float, float] | None = None
        self._hold_down: float | None = None
        self._hold_yaw: float | None = None

    def reset(self) -> None:
        """Forget the held position, altitude and heading (on entering a stick mode)."""
        self._hold_ne = self._hold_down = self._hold_yaw = None

    def position_mode(self, x: np.ndarray, sticks: Sticks, limits: dict[str, float]) -> Setpoint:
        """POSCTL: horizontal velocity from the sticks (heading frame), or hold position."""
        p = np.full(3, math.nan)
        v = np.full(3, math.nan)
        if abs(sticks.pitch) < DEADZONE and abs(sticks.roll) < DEADZONE:
            if self._hold_ne is None and math.hypot(x[3], x[4]) < HOLD_BELOW_M_S:
                self._hold_ne = (float(x[0]), float(x[1]))
            if self._hold_ne is None:
                v[:2] = 0.0  # brake first
            else:
                p[:2] = self._hold_ne
        else:
            self._hold_ne = None
            yaw = _heading(x)
            forward, right = sticks.pitch * limits["manual_m_s"], sticks.roll * limits["manual_m_s"]
            v[0] = forward * math.cos(yaw) - right * math.sin(yaw)
            v[1] = forward * math.sin(yaw) + right * math.cos(yaw)
        self._vertical(x, sticks, limits, p, v)
        yaw_sp, yaw_rate = self._yaw(x, sticks, limits)
        return Setpoint(p, yaw_sp, limits["max_xy_m_s"], limits["max_up_m_s"],
                        limits["max_down_m_s"], v_ned_m_s=v, yaw_rate_rad_s=yaw_rate)

    def altitude_mode(self, x: np.ndarray, sticks: Sticks, limits: dict[str, float]) -> Setpoint:
        """ALTCTL: horizontal acceleration (tilt) from the sticks; altitude held or climbed."""
        p = np.full(3, math.nan)
        v = np.full(3, math.nan)
        self._vertical(x, sticks, limits, p, v)
        yaw = _heading(x)
        scale = 9.81 * math.tan(limits["tilt_rad"])
        forward, right = sticks.pitch * scale, sticks.roll * scale
        a = np.array([forward * math.cos(yaw) - right * math.sin(yaw),
                      forward * math.sin(yaw) + right * math.cos(yaw), math.nan])
        yaw_sp, yaw_rate = self._yaw(x, sticks, limits)
        return Setpoint(p, yaw_sp, limits["max_xy_m_s"], limits["max_up_m_s"],
                        limits["max_down_m_s"], v_ned_m_s=v, a_ned_m_s2=a,
                        yaw_rate_rad_s=yaw_rate)

    def _vertical(self, x, sticks: Sticks, limits, p, v) -> None:
        """Throttle around centre: climb or descend at a speed, else hold the altitude."""
        climb = sticks.climb
        if abs(climb) < DEADZONE:
            if self._hold_down is None and abs(x[5]) < HOLD_BELOW_M_S:
                self._hold_down = float(x[2])
            if self._hold_down is None:
                v[2] = 0.0  # brake first
            else:
                p[2] = self._hold_down
        else:
            self._hold_down = None
            v[2] = -climb * (limits["max_up_m_s"] if climb > 0 else limits["max_down_m_s"])

    def _yaw(self, x, sticks: Sticks, limits) -> tuple[float, float]:
        """(heading setpoint, yaw rate): the yaw stick turns, centred it holds the heading."""
        if abs(sticks.yaw) < DEADZONE:
            if self._hold_yaw is None:
                self._hold_yaw = _heading(x)
            return self._hold_yaw, math.nan
        self._hold_yaw = None
        return math.nan, sticks.yaw * limits["yaw_rate_rad_s"]


def attitude_from_sticks(x: np.ndarray, sticks: Sticks, tilt_rad: float,
                         yaw_rate_rad_s: float) -> AttitudeSetpoint:
    """STABILIZED and MANUAL: roll and pitch angles, yaw rate, throttle as thrust."""
    q = quat_from_euler(sticks.roll * tilt_rad, -sticks.pitch * tilt_rad, _heading(x))
    return AttitudeSetpoint(q, np.array([0.0, 0.0, sticks.yaw * yaw_rate_rad_s]),
                            sticks.throttle)


def rates_from_sticks(sticks: Sticks, rate_rad_s: float) -> AttitudeSetpoint:
    """ACRO: body rates (roll, pitch, yaw) from the sticks, throttle as thrust."""
    return AttitudeSetpoint(np.full(4, math.nan),
                            np.array([sticks.roll, sticks.pitch, sticks.yaw]) * rate_rad_s,
                            sticks.throttle)
