"""The compiled kernels, made ready before vehicle processes and rollout workers start.

The physics, contact, ray casting, sensor and model kernels are numba functions cached on
disk beside their sources. On a machine's first run each vehicle process would compile them —
minutes of silence, every process at once, past a launcher's heartbeat timeout; from the
cache a process loads them in about a second. ``prepare`` makes them ready once, in the
launcher. Kernels not yet in the cache are compiled in parallel, a group of stages per child
process (``python -m flightstack.kernels STAGE...``, which reports each stage's seconds on
stdout as it finishes), as many children as cores; the launcher says on stderr what it
compiles and each group's own compile time as that group finishes, then loads them all from
the cache. When every group is in the cache it says nothing.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

PREPARE_HOME_ALT_M = 488.0
"""Home altitude of the throwaway flight (any value compiles the same kernels)."""


@dataclass(frozen=True)
class Stage:
    """One group of kernels made ready together."""

    what: str
    """What it is, as announced."""
    run: str
    """``module:function`` of a function without arguments that calls the kernels once."""
    probe: str
    """``module:name`` of one of its kernels: its on-disk cache index says whether the group
    has been compiled on this machine."""
    cold_s: float
    """A first compile's seconds on the project's 2-core VM (after the ``after`` stage, when
    there is one): balances the child processes."""
    after: str = ""
    """``run`` of a stage whose kernels this one's calls compile too: this one is compiled
    after it, in the same process, where it loads them from the cache instead of compiling
    them a second time at once in another."""


def physics() -> None:
    """A vehicle step: the RK4 integration and the contact checks."""
    vehicle, target, _, _ = _hover()
    vehicle.step(target, False)


def sensors() -> None:
    """A sensor sample: the laser fan's ray casting, IMU, attitude, velocity, mocap."""
    from flightstack.sim.sensors import NoiseStd, Sensors

    vehicle, target, world, _ = _hover()
    Sensors(np.random.default_rng(0), NoiseStd(), PREPARE_HOME_ALT_M).sample(
        0.05, vehicle.s, target, vehicle.packed, world, True)


def telemetry() -> None:
    """The telemetry kernel: every message of the table encoded and framed from a record."""
    from flightstack.core import messages
    from flightstack.core.codec import mavlink
    from flightstack.mavlink.telemetrykernel import KINDS, TelemetryKernel

    TelemetryKernel(()).encode(KINDS, messages.record(t_s=0.05), mavlink.MAVLink(None))


def model() -> None:
    """The MPC model's step."""
    from flightstack.core.dynamics import model_step

    vehicle, target, _, _ = _hover()
    model_step(vehicle.x, target, vehicle.packed)


def jacobians() -> None:
    """The MPC model's step with its Jacobians."""
    from flightstack.core.dynamics import model_step_jacobians

    vehicle, target, _, _ = _hover()
    model_step_jacobians(vehicle.x, target, vehicle.packed)


def hexarotor() -> None:
    """The N-rotor airframes' step and sensor sample (``--airframe hex``)."""
    from flightstack.core.params import airframe_params
    from flightstack.core.worlds import make_world
    from flightstack.sim.airframe import Vehicle
    from flightstack.sim.sensors import NoiseStd, Sensors

    params = airframe_params("hex")
    world = make_world("cylinder")
    vehicle = Vehicle(params, world)
    vehicle.reset((0.0, 0.0, -1.5), 0.0)
    vehicle.release()
    target = vehicle.targets(np.full(params.rotor_count, params.hover_speed_rad_s),
                             params.min_speed_rad_s)
    vehicle.step(target, False)
    Sensors(np.random.default_rng(0), NoiseStd(), PREPARE_HOME_ALT_M).sample(
        0.05, vehicle.s, target, vehicle.packed, world, True, True)


def flight_log() -> None:
    """The .ulg's batch encoding (flightstack/log/): a throwaway log of one batch of steps."""
    import tempfile

    from flightstack.autopilot.paramtable import ParameterTable, param_specs
    from flightstack.core import messages
    from flightstack.log.flightlog import WRITE_STEPS, FlightLog

    with tempfile.TemporaryDirectory(prefix="mpcgps-kernels-") as tmp:
        log = FlightLog(Path(tmp) / "prepare.ulg", ParameterTable(param_specs(1, 0)), 1, 4, 0,
                        messages.record(t_s=0.05))
        for _ in range(WRITE_STEPS):
            log.step(True, None)
        log.close()


def _hover():
    """(vehicle, its hover rotor targets, the cylinder world, params) of a throwaway flight."""
    from flightstack.core.params import iris_plus
    from flightstack.core.worlds import make_world
    from flightstack.sim.airframe import Vehicle

    params = iris_plus()
    world = make_world("cylinder")
    vehicle = Vehicle(params, world)
    vehicle.reset((0.0, 0.0, -1.5), 0.0)
    vehicle.release()
    target = vehicle.targets(np.full(4, params.hover_speed_rad_s), params.min_speed_rad_s)
    return vehicle, target, world, params


VEHICLE_STAGES = (
    Stage("vehicle physics and contacts", "flightstack.kernels:physics",
          "flightstack.sim.airframe:advance", 11.0),
    Stage("sensors and ray casting", "flightstack.kernels:sensors",
          "flightstack.sim.sensors:_sense", 11.0),
    Stage("the telemetry kernel", "flightstack.kernels:telemetry",
          "flightstack.mavlink.telemetrykernel:_encode", 8.0),
    Stage("the hexarotor's physics and sensors", "flightstack.kernels:hexarotor",
          "flightstack.sim.airframe:advance_rotors", 16.0),
    Stage("the flight log's encoder", "flightstack.kernels:flight_log",
          "flightstack.log.ulog:_encode", 8.0),
    Stage("the MPC model's step", "flightstack.kernels:model",
          "flightstack.core.dynamics:_model_step", 4.0),
    Stage("the MPC model's Jacobians", "flightstack.kernels:jacobians",
          "flightstack.core.dynamics:_model_step_jacobians", 15.0),
)
"""What every vehicle process calls each step, and the model its controllers plan with."""


_preparing = threading.Lock()
"""One preparation at a time when several threads of a process find the kernels cold."""


def _resolve(ref: str):
    """The object named by ``module:name``."""
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


def compiled(stage: Stage) -> bool:
    """The stage's probe kernel has a cache index on disk (numba's internals; if they change,
    the stage is taken as compiled and made ready in process, as before)."""
    try:
        return Path(_resolve(stage.probe)._cache._cache_file._index_path).exists()
    except AttributeError:
        return True


def groups(stages: Sequence[Stage], jobs: int) -> list[list[Stage]]:
    """Stages split into at most ``jobs`` groups of similar compile time. A stage goes in one
    chain with the stage it comes ``after`` (when that one is among them, earlier), behind
    it; the chains, longest first, each to the group with the least so far."""
    chains: list[list[Stage]] = []
    chain_of: dict[str, list[Stage]] = {}
    for stage in stages:
        chain = chain_of.get(stage.after)
        if chain is None:
            chain = []
            chains.append(chain)
        chain.append(stage)
        chain_of[stage.run] = chain
    out: list[list[Stage]] = [[] for _ in range(max(1, min(jobs, len(chains))))]
    for chain in sorted(chains, key=lambda c: -sum(s.cold_s for s in c)):
        min(out, key=lambda g: sum(s.cold_s for s in g)).extend(chain)
    return [g for g in out if g]


def prepare(stages: Sequence[Stage] = VEHICLE_STAGES, jobs: int | None = None) -> float:
    """Make every stage's kernels ready in this process; the seconds in all. Those not yet
    compiled on this machine are compiled first, in ``jobs`` child processes at once when more
    than one is (default: the core count), each announced on stderr with its own seconds as it
    finishes; nothing is said when every stage is compiled already."""
    t0 = time.monotonic()
    cold = [s for s in stages if not compiled(s)]
    if cold:
        say("preparing the compiled kernels: a machine's first run compiles them once, later "
            "runs load them from the cache")
        _compile(cold, len(stages), jobs or os.cpu_count() or 1)
    for stage in stages:
        _resolve(stage.run)()
    seconds = time.monotonic() - t0
    if cold:
        say(f"  kernels ready in {seconds:.1f} s")
    return seconds


class _Progress:
    """The cold stages made ready so far, each announced as it finishes (from any thread)."""

    def __init__(self, total: int):
        self.total = total
        self.done: set[str] = set()
        """``run`` of each stage announced."""
        self._lock = threading.Lock()

    def finished(self, stage: Stage, seconds: float) -> None:
        """Announce the stage as made ready, in ``seconds`` of its own."""
        with self._lock:
            self.done.add(stage.run)
            say(f"  kernels {len(self.done)}/{self.total}: {stage.what} compiled in "
                f"{seconds:.1f} s")


def _compile(cold: Sequence[Stage], total: int, jobs: int) -> None:
    """Compile the cold stages (of ``total``): in child processes when more than one is and
    ``jobs`` > 1, then in this process whatever a failed child left, where a failure raises
    with its traceback."""
    progress = _Progress(len(cold))
    if len(cold) > 1 and jobs > 1:
        parts = groups(cold, jobs)
        say(f"  compiling {len(cold)} of {total} kernel groups in {len(parts)} processes "
            f"at once")
        failed = _compile_in_children(parts, progress)
        if failed:
            say(f"  a compiling process failed ({failed} of {len(parts)}); compiling the rest "
                f"in this process")
    else:
        say(f"  compiling {len(cold)} of {total} kernel groups in this process")
    for stage in cold:
        if stage.run not in progress.done:
            started = time.monotonic()
            _resolve(stage.run)()
            progress.finished(stage, time.monotonic() - started)


def _compile_in_children(parts: list[list[Stage]], progress: _Progress) -> int:
    """One child process per group at once, each stage announced as its child reports it;
    how many children failed."""
    by_run = {stage.run: stage for part in parts for stage in part}
    children = [subprocess.Popen([sys.executable, "-m", "flightstack.kernels",
                                  *(s.run for s in part)], stdout=subprocess.PIPE, text=True)
                for part in parts]

    def relay(child: subprocess.Popen) -> None:
        for line in child.stdout:
            run, _, seconds = line.rstrip("\n").rpartition(" ")
            if run in by_run:
                progress.finished(by_run[run], float(seconds))
            else:  # the stage's own output, not a report
                sys.stderr.write(line)

    readers = [threading.Thread(target=relay, args=(child,)) for child in children]
    for reader in readers:
        reader.start()
    for reader in readers:
        reader.join()
    return sum(child.wait() != 0 for child in children)


def prepare_if_cold(stages: Sequence[Stage] = VEHICLE_STAGES) -> None:
    """``prepare`` the stages when one of them is not compiled on this machine yet (its first
    run), so that what starts next (a vehicle, a launch's timeout) does not wait on numba
    unannounced; nothing is said when all are cached."""
    with _preparing:
        if not all(compiled(stage) for stage in stages):
            prepare(stages)


def say(line: str) -> None:
    """A progress line on stderr, at once."""
    print(line, file=sys.stderr, flush=True)


def main(refs: list[str]) -> int:
    """A compiling child: run each ``module:function`` stage given, and report on stdout, as
    each finishes, ``module:function seconds`` for the launcher to announce."""
    for ref in refs:
        started = time.monotonic()
        _resolve(ref)()
        print(ref, f"{time.monotonic() - started:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
