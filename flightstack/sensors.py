"""Onboard sensors and motion capture, sampled once per control step (DESIGN §3-4).

Each sensor adds seeded Gaussian noise whose standard deviation comes from the vehicle's
SIM_* parameters (all scaled by SIM_NOISE_SCALE; 0 gives exact readings):

- laser fan: 30 beams in the body's horizontal plane, 5 m range (paper §V-A);
- IMU: specific force (rotor drag and contact show in it, gravity does not) and gyro,
  magnetometer and barometer;
- attitude estimate: the true attitude perturbed by a small random rotation, rates = gyro;
- velocity sensor: NED velocity (VISION_SPEED_ESTIMATE);
- downward rangefinder: distance along body +z to the ground or an obstacle top;
- motion capture: the true 13-D state (instrumented training only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.core.dynamics import derivative
from flightstack.core.geometry import cast_rays, laser_directions_body
from flightstack.core.layout import LASER_MAX_RANGE_M, STATE
from flightstack.core.params import P_GRAVITY
from flightstack.core.quaternion import quat_from_rotvec, quat_multiply, quat_to_matrix

EARTH_FIELD_NED_GAUSS = np.array([0.21, 0.016, 0.43])
"""Geomagnetic field near PX4's default SITL home (Zurich), NED, gauss."""
RANGEFINDER_MIN_M = 0.05
"""Downward rangefinder's minimum range."""
RANGEFINDER_MAX_M = 8.0
"""Downward rangefinder's maximum range."""


@dataclass(frozen=True)
class NoiseStd:
    """Standard deviations of each sensor's additive noise (SI units)."""

    laser_m: float = 0.02
    """Laser range noise."""
    accel_m_s2: float = 0.05
    """Accelerometer noise per axis."""
    gyro_rad_s: float = 0.005
    """Gyro noise per axis."""
    attitude_rad: float = 0.005
    """Attitude estimate error, per axis of a random body rotation."""
    velocity_m_s: float = 0.05
    """Velocity sensor noise per axis."""
    rangefinder_m: float = 0.01
    """Downward rangefinder noise."""
    mocap_m: float = 0.0
    """Motion-capture position noise (ideal by default)."""

    def scaled(self, factor: float) -> NoiseStd:
        """Every standard deviation multiplied by ``factor``."""
        return NoiseStd(*(factor * v for v in self.__dict__.values()))


@dataclass(frozen=True)
class SensorFrame:
    """All sensor readings of one control step, SI units, at simulated time t_s."""

    t_s: float
    """Simulated time since boot."""
    ranges_m: np.ndarray
    """Laser fan, beam 0 (left) to 29 (right); LASER_MAX_RANGE_M for no return."""
    specific_force_frd_m_s2: np.ndarray
    """Accelerometer: non-gravitational acceleration in body FRD (hover: (0, 0, -g))."""
    gyro_frd_rad_s: np.ndarray
    """Gyro body rates."""
    mag_frd_gauss: np.ndarray
    """Magnetometer."""
    pressure_hpa: float
    """Barometric pressure (ISA)."""
    pressure_alt_m: float
    """Barometric altitude AMSL."""
    q_est_wxyz: np.ndarray
    """Onboard attitude estimate (body -> NED)."""
    v_ned_m_s: np.ndarray
    """Velocity sensor."""
    range_down_m: float
    """Downward rangefinder, clamped to its limits."""
    mocap_state: np.ndarray
    """Motion capture: the 13-D state (position noise only)."""


def isa_pressure_hpa(altitude_amsl_m: float) -> float:
    """International Standard Atmosphere pressure at an altitude (troposphere)."""
    return 1013.25 * (1.0 - 2.25577e-5 * altitude_amsl_m) ** 5.25588


class Sensors:
    """Samples a SensorFrame from the vehicle state, the world and seeded noise."""

    def __init__(self, rng: np.random.Generator, noise: NoiseStd, home_alt_m: float):
        self.rng = rng
        self.noise = noise
        self.home_alt_m = home_alt_m
        self._beams_frd = laser_directions_body()
        self._ranges = np.empty(len(self._beams_frd))
        self._down = np.empty(1)
        self._deriv = np.empty(17)

    def sample(self, t_s, s, target, params_packed, world, contact) -> SensorFrame:
        """Read every sensor at vehicle state s (17,) under rotor targets ``target``."""
        n = self.noise
        rng = self.rng
        q = s[STATE.q_wxyz]
        r = quat_to_matrix(q)
        cylinders, walls = world.obstacles_near(s[0], s[1], LASER_MAX_RANGE_M + 1.0)
        cast_rays(s[0:3], self._beams_frd @ r.T, cylinders, walls, world.ceiling_m, True,
                  LASER_MAX_RANGE_M, self._ranges)
        ranges = np.minimum(self._ranges, LASER_MAX_RANGE_M)
        if n.laser_m > 0:
            hit = ranges < LASER_MAX_RANGE_M
            ranges[hit] = np.clip(ranges[hit] + rng.normal(0, n.laser_m, hit.sum()), 0.0,
                                  LASER_MAX_RANGE_M)
        cast_rays(s[0:3], r[:, 2:3].T.copy(), cylinders, walls, world.ceiling_m, True,
                  RANGEFINDER_MAX_M, self._down)
        range_down = float(self._down[0]) + _noise(rng, n.rangefinder_m, 1)[0]
        derivative(s, target, params_packed, True, contact, self._deriv)
        gravity = np.array([0.0, 0.0, params_packed[P_GRAVITY]])
        specific_force = r.T @ (self._deriv[3:6] - gravity)
        w = s[STATE.w_frd]
        altitude_amsl = self.home_alt_m - s[2]
        att_err = rng.normal(0, n.attitude_rad, 3) if n.attitude_rad > 0 else np.zeros(3)
        q_est = quat_multiply(q, quat_from_rotvec(att_err))
        mocap = s[:13].copy()
        if n.mocap_m > 0:
            mocap[0:3] += rng.normal(0, n.mocap_m, 3)
        return SensorFrame(
            t_s=t_s,
            ranges_m=ranges,
            specific_force_frd_m_s2=specific_force + _noise(rng, n.accel_m_s2, 3),
            gyro_frd_rad_s=w + _noise(rng, n.gyro_rad_s, 3),
            mag_frd_gauss=r.T @ EARTH_FIELD_NED_GAUSS,
            pressure_hpa=isa_pressure_hpa(altitude_amsl),
            pressure_alt_m=altitude_amsl,
            q_est_wxyz=q_est,
            v_ned_m_s=s[STATE.v_ned] + _noise(rng, n.velocity_m_s, 3),
            range_down_m=min(max(range_down, RANGEFINDER_MIN_M), RANGEFINDER_MAX_M)
            if math.isfinite(range_down) else RANGEFINDER_MAX_M,
            mocap_state=mocap,
        )


def _noise(rng: np.random.Generator, std: float, size: int) -> np.ndarray:
    """Zero-mean Gaussian noise, or exact zeros when std is 0 (no draw: keeps streams aligned)."""
    return rng.normal(0.0, std, size) if std > 0 else np.zeros(size)
