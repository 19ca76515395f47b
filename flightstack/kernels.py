"""The vehicle's compiled kernels, made ready before vehicle processes start.

The physics, contact, ray casting and sensor kernels are numba functions cached on disk
beside their sources. On a machine's first run each vehicle process would compile them —
minutes of silence, every process at once, past a launcher's heartbeat timeout; from the
cache a process loads them in about a second. ``prepare`` compiles them (or loads them) once
in the launcher, saying on stderr what it compiles and how far along it is.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from flightstack.core.dynamics import model_step, model_step_jacobians
from flightstack.core.params import iris_plus
from flightstack.core.world import make_world
from flightstack.sensors import NoiseStd, Sensors
from flightstack.vehicle import Vehicle

PREPARE_HOME_ALT_M = 488.0
"""Home altitude of the throwaway flight (any value compiles the same kernels)."""


def prepare() -> float:
    """Compile (or load) every kernel a vehicle process calls each step — the physics and
    contacts, the sensors' ray casting — and the MPC model's step and Jacobians, in that
    order, each announced on stderr with how far along the list it is and how long it took;
    the seconds in all."""
    t0 = time.monotonic()
    print("preparing the compiled kernels (a machine's first run compiles them, a few "
          "minutes in all; later runs load them from the cache)", file=sys.stderr, flush=True)
    params = iris_plus()
    world = make_world("cylinder")
    vehicle = Vehicle(params, world)
    sensors = Sensors(np.random.default_rng(0), NoiseStd(), PREPARE_HOME_ALT_M)
    vehicle.reset((0.0, 0.0, -1.5), 0.0)
    vehicle.release()
    target = vehicle.targets(np.full(4, params.hover_speed_rad_s), params.min_speed_rad_s)
    x = vehicle.x
    stages = (
        ("vehicle physics and contacts", lambda: vehicle.step(target, False)),
        ("sensors and ray casting", lambda: sensors.sample(0.05, vehicle.s, target,
                                                            vehicle.packed, world, True)),
        ("the MPC model's step", lambda: model_step(x, target, vehicle.packed)),
        ("the MPC model's Jacobians", lambda: model_step_jacobians(x, target, vehicle.packed)),
    )
    for k, (what, run) in enumerate(stages, 1):
        started = time.monotonic()
        run()
        print(f"  kernels {k}/{len(stages)}: {what} ready in "
              f"{time.monotonic() - started:.1f} s", file=sys.stderr, flush=True)
    return time.monotonic() - t0
