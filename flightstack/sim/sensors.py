"""Onboard sensors and motion capture, sampled once per control step (docs/design.md §3-4).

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

from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.core import multirotor
from flightstack.core.dynamics import derivative
from flightstack.core.geometry import cast_rays, laser_directions_body
from flightstack.core.layout import (
    LASER_MAX_RANGE_M,
    N_LASERS,
    RANGEFINDER_MAX_M,
    RANGEFINDER_MIN_M,
    STATUS,
)
from flightstack.core.params import P_GRAVITY
from flightstack.core.quaternion import quat_from_rotvec, quat_multiply, quat_to_matrix

SENSING_RADIUS_M = LASER_MAX_RANGE_M + 1.0
"""Radius around the vehicle whose obstacles the sensors are read against (the laser fan's
reach and a margin)."""
EARTH_FIELD_NED_GAUSS = np.array([0.21, 0.016, 0.43])
"""Geomagnetic field near PX4's default SITL home (Zurich), NED, gauss."""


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

    def packed(self) -> np.ndarray:
        """The kernel's stds (7,): laser, accel, gyro, attitude, velocity, rangefinder,
        mocap."""
        return np.array([self.laser_m, self.accel_m_s2, self.gyro_rad_s, self.attitude_rad,
                         self.velocity_m_s, self.rangefinder_m, self.mocap_m])

    def scaled(self, factor: float) -> NoiseStd:
        """Every standard deviation multiplied by ``factor``."""
        return NoiseStd(*(factor * v for v in self.__dict__.values()))


class SensorFrame:
    """All sensor readings of one control step, SI units, at simulated time t_s: one vector
    (offsets O_*: the status record's readings, ``flightstack.core.layout.STATUS``, which the
    vehicle copies it into whole every step) and a name for each reading in it."""

    __slots__ = ("t_s", "readings")

    def __init__(self, t_s: float, readings: np.ndarray):
        self.t_s = t_s
        """Simulated time since boot."""
        self.readings = readings
        """Every reading, at the offsets O_* (O_SIZE values)."""

    @property
    def ranges_m(self) -> np.ndarray:
        """Laser fan, beam 0 (left) to 29 (right); LASER_MAX_RANGE_M for no return."""
        return self.readings[O_RANGES:O_RANGES + N_LASERS]

    @property
    def specific_force_frd_m_s2(self) -> np.ndarray:
        """Accelerometer: non-gravitational acceleration in body FRD (hover: (0, 0, -g))."""
        return self.readings[O_ACCEL:O_ACCEL + 3]

    @property
    def gyro_frd_rad_s(self) -> np.ndarray:
        """Gyro body rates."""
        return self.readings[O_GYRO:O_GYRO + 3]

    @property
    def mag_frd_gauss(self) -> np.ndarray:
        """Magnetometer."""
        return self.readings[O_MAG:O_MAG + 3]

    @property
    def pressure_hpa(self) -> float:
        """Barometric pressure (ISA)."""
        return float(self.readings[O_PRESSURE])

    @property
    def pressure_alt_m(self) -> float:
        """Barometric altitude AMSL."""
        return float(self.readings[O_PRESSURE_ALT])

    @property
    def q_est_wxyz(self) -> np.ndarray:
        """Onboard attitude estimate (body -> NED)."""
        return self.readings[O_Q:O_Q + 4]

    @property
    def v_ned_m_s(self) -> np.ndarray:
        """Velocity sensor."""
        return self.readings[O_VEL:O_VEL + 3]

    @property
    def range_down_m(self) -> float:
        """Downward rangefinder, clamped to its limits."""
        return float(self.readings[O_DOWN])

    @property
    def mocap_state(self) -> np.ndarray:
        """Motion capture: the 13-D state (position noise only)."""
        return self.readings[O_MOCAP:O_MOCAP + 13]


def isa_pressure_hpa(altitude_amsl_m: float) -> float:
    """International Standard Atmosphere pressure at an altitude (troposphere)."""
    return 1013.25 * (1.0 - 2.25577e-5 * altitude_amsl_m) ** 5.25588


# Offsets of the standard normals drawn each step: one block of Z_SIZE, the same number of draws
# whatever the noise settings, so a seed gives one noise sequence.
Z_RANGES, Z_DOWN, Z_ACCEL, Z_GYRO, Z_ATT, Z_VEL, Z_MOCAP, Z_SIZE = 0, 30, 31, 34, 37, 40, 43, 46
# Offsets in the readings vector: the status record's readings (flightstack/core/layout.py),
# the kernel's output up to O_PRESSURE, then the barometer's. The kernel takes them as an
# argument (SENSE_AT), so that a changed record layout never meets a stale cached kernel.
SENSE_AT = np.array([STATUS.range_down_m if name == "range_down_m" else getattr(STATUS, name).start
                     for name in ("ranges_m", "range_down_m", "specific_force_frd_m_s2",
                                  "gyro_frd_rad_s", "mag_frd_gauss", "q_est_wxyz",
                                  "v_est_ned_m_s", "mocap_state")], np.int64)
O_RANGES, O_DOWN, O_ACCEL, O_GYRO, O_MAG, O_Q, O_VEL, O_MOCAP = SENSE_AT.tolist()
O_PRESSURE, O_PRESSURE_ALT = STATUS.pressure_hpa, STATUS.pressure_alt_m
O_SIZE = STATUS.readings.stop


@njit(cache=True, inline="always")
def _readings(s, acc_ned, beams_frd, cylinders, walls, ceiling_m, z, stds, at, out):
    """Every reading of one step but the barometer's into ``out`` (offsets ``at``: SENSE_AT)
    at state s (its first 13 values) and NED acceleration ``acc_ned`` (gravity included: ds/dt's
    velocity rows), noise = stds x standard normals z.

    stds = (laser, accel, gyro, attitude, velocity, rangefinder, mocap). Inlined into each
    airframe's kernel (``_sense``, ``_sense_rotors``).
    """
    o_ranges, o_down, o_accel, o_gyro, o_mag, o_q, o_vel, o_mocap = (
        at[0], at[1], at[2], at[3], at[4], at[5], at[6], at[7])
    r = quat_to_matrix(s[6:10])
    directions = beams_frd @ r.T
    ranges = np.empty(beams_frd.shape[0])
    cast_rays(s[0:3], directions, cylinders, walls, ceiling_m, True, LASER_MAX_RANGE_M, ranges)
    for j in range(ranges.shape[0]):
        d = ranges[j]
        if d < LASER_MAX_RANGE_M:
            d = min(max(d + stds[0] * z[Z_RANGES + j], 0.0), LASER_MAX_RANGE_M)
        else:
            d = LASER_MAX_RANGE_M
        out[o_ranges + j] = d
    down = np.empty(1)
    cast_rays(s[0:3], r[:, 2:3].T.copy(), cylinders, walls, ceiling_m, True, RANGEFINDER_MAX_M,
              down)
    d = down[0] + stds[5] * z[Z_DOWN]
    out[o_down] = min(max(d, RANGEFINDER_MIN_M), RANGEFINDER_MAX_M) if np.isfinite(d) else (
        RANGEFINDER_MAX_M)
    out[o_accel:o_accel + 3] = r.T @ acc_ned + stds[1] * z[Z_ACCEL:Z_ACCEL + 3]
    out[o_gyro:o_gyro + 3] = s[10:13] + stds[2] * z[Z_GYRO:Z_GYRO + 3]
    out[o_mag:o_mag + 3] = r.T @ EARTH_FIELD_NED_GAUSS
    out[o_q:o_q + 4] = quat_multiply(s[6:10], quat_from_rotvec(stds[3] * z[Z_ATT:Z_ATT + 3]))
    out[o_vel:o_vel + 3] = s[3:6] + stds[4] * z[Z_VEL:Z_VEL + 3]
    out[o_mocap:o_mocap + 13] = s[0:13]
    out[o_mocap:o_mocap + 3] += stds[6] * z[Z_MOCAP:Z_MOCAP + 3]


@njit(cache=True)
def _sense(s, target, p, beams_frd, cylinders, walls, ceiling_m, z, stds, contact, at, out):
    """``_readings`` of the quad (s 17, p QuadrotorParams.packed()): its acceleration from
    flightstack/core/dynamics.py's derivative."""
    deriv = np.empty(17)
    derivative(s, target, p, True, contact, deriv)
    acc = deriv[3:6].copy()
    acc[2] -= p[P_GRAVITY]
    _readings(s, acc, beams_frd, cylinders, walls, ceiling_m, z, stds, at, out)


@njit(cache=True)
def _sense_rotors(s, target, p, beams_frd, cylinders, walls, ceiling_m, z, stds, contact, at,
                  out):
    """``_readings`` of an N-rotor airframe (s 13 + N, p packed_rotors()): its acceleration
    from flightstack/core/multirotor.py's derivative, so the accelerometer feels SIH's body
    drag as SIH's does (sih.cpp: _specific_force_E = acceleration_E - gravity, _Fa_E in the
    acceleration). Cached keyed by this file alone, that derivative compiled in: a change of
    it or of the packed_rotors layout comes with a change of this file."""
    deriv = np.empty(s.shape[0])
    multirotor.derivative(s, target, p, True, contact, deriv)
    acc = deriv[3:6].copy()
    acc[2] -= p[P_GRAVITY]
    _readings(s, acc, beams_frd, cylinders, walls, ceiling_m, z, stds, at, out)


class Sensors:
    """Samples a SensorFrame from the vehicle state, the world and seeded noise."""

    def __init__(self, rng: np.random.Generator, noise: NoiseStd, home_alt_m: float):
        self.rng = rng
        self.noise = noise
        self.home_alt_m = home_alt_m
        self._beams_frd = laser_directions_body()
        self._z = np.empty(Z_SIZE)
        """The step's standard normals, drawn in place."""

    @property
    def noise(self) -> NoiseStd:
        """Current noise standard deviations."""
        return self._noise

    @noise.setter
    def noise(self, value: NoiseStd) -> None:
        self._noise = value
        self._stds = value.packed()

    def sample(self, t_s, s, target, params_packed, world, contact,
               rotors: bool = False) -> SensorFrame:
        """Read every sensor at vehicle state s under rotor targets ``target``: the quad's
        (17,), or with ``rotors`` an N-rotor airframe's (13 + N, its packed_rotors())."""
        north_m, east_m, down_m = s[:3].tolist()
        cylinders, walls = world.obstacles_near(north_m, east_m, SENSING_RADIUS_M)
        z = self.rng.standard_normal(out=self._z)
        readings = np.empty(O_SIZE)
        (_sense_rotors if rotors else _sense)(
            s, target, params_packed, self._beams_frd, cylinders, walls, world.ceiling_m, z,
            self._stds, contact, SENSE_AT, readings)
        altitude_amsl = self.home_alt_m - down_m
        readings[O_PRESSURE] = isa_pressure_hpa(altitude_amsl)
        readings[O_PRESSURE_ALT] = altitude_amsl
        return SensorFrame(t_s, readings)
