"""The vehicle's compiled kernels, made ready before vehicle processes start.

The physics, contact, ray casting and sensor kernels are numba functions cached on disk
beside their sources. On a machine's first run each vehicle process would compile them —
minutes of silence, every process at once, past a launcher's heartbeat timeout; from the
cache a process loads them in about a second. ``prepare`` compiles them (or loads them) once
in the launcher, saying so on stderr.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from flightstack.core.params import iris_plus
from flightstack.core.world import make_world
from flightstack.sensors import NoiseStd, Sensors
from flightstack.vehicle import Vehicle

PREPARE_HOME_ALT_M = 488.0
"""Home altitude of the throwaway flight (any value compiles the same kernels)."""


def prepare() -> float:
    """Fly one step of a hovering vehicle with its sensors in process (compiling or loading
    every kernel a vehicle process calls each step); the seconds it took."""
    t0 = time.monotonic()
    print("preparing the simulator's compiled kernels (a machine's first run compiles them: "
          "a few minutes)", file=sys.stderr, flush=True)
    params = iris_plus()
    world = make_world("cylinder")
    vehicle = Vehicle(params, world)
    sensors = Sensors(np.random.default_rng(0), NoiseStd(), PREPARE_HOME_ALT_M)
    vehicle.reset((0.0, 0.0, -1.5), 0.0)
    vehicle.release()
    target = vehicle.targets(np.full(4, params.hover_speed_rad_s), params.min_speed_rad_s)
    vehicle.step(target, False)
    sensors.sample(0.05, vehicle.s, target, vehicle.packed, world, True)
    return time.monotonic() - t0
