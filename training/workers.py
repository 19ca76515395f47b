"""Rollouts at scale on one machine: W vehicle instances, one ground-station worker each.

The trainer owns a ``WorkerPool``. Each worker is a process that starts its own SITL vehicle
(instance ``first_instance + w``, system id 1 + i) in lockstep and instrumented mode on ports
the OS picks (its API link sends to the worker's own bound port: flightstack/launch.py),
connects to it once, and then flies ``RolloutTask``s from a
shared queue: it loads the task's ConditionPlan (a pickle in the run folder, cached), flies
the episode with the variant's controller (training/controllers.py), writes the rollout
``.npz`` with the flight's ``.tlog`` beside it, and reports a ``RolloutResult``. A worker
receives the run's Scenario (flightstack/core/scenario.py; its variant's spec names the
controller, so a variant registered only in the trainer's process still reaches it) and its
vehicle the training world as a file: neither resolves a name again.

Faults: a flight that ends incomplete (the vehicle vanished or left OFFBOARD) is flown again
on a freshly started vehicle, up to ATTEMPTS times; a worker process that dies is replaced
and its task queued again. A worker that fails RETIRE_AFTER tasks in a row (its vehicle cannot
start, or keeps dying), or whose process dies that often, is retired with its reason logged;
its task goes back to the queue for the healthy workers (a task fails only when it failed on
TASK_WORKERS different workers). The run fails only when no worker is left, saying why each
was retired. Vehicles are started with PR_SET_PDEATHSIG, and workers watch their
parent, so nothing outlives a trainer killed with SIGKILL.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import pickle
import queue
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack import kernels
from flightstack.core import signing
from flightstack.core.scenario import Scenario
from flightstack.core.worldfile import load_world
from flightstack.launch import LaunchedVehicle, launch_vehicle
from flightstack.processes import die_with_parent
from groundstation.client import VehicleClient, VehicleError
from groundstation.cost import TaskCost
from groundstation.episode import StartState, fly_episode
from groundstation.kernels import GROUND_STATION_STAGES
from groundstation.model import Model
from groundstation.rollout import RolloutMeta
from training.config import TrainConfig
from training.controllers import make_controller

log = logging.getLogger(__name__)

ATTEMPTS = 3
"""Flights of one task at most (the first and two retries on fresh vehicles)."""
RETIRE_AFTER = 2
"""Consecutive failed tasks (or process deaths) after which a worker is retired."""
TASK_WORKERS = 2
"""Different workers a task is tried on before it counts as failed."""
CONNECT_TIMEOUT_S = 60.0
"""A fresh vehicle must send its first HEARTBEAT within this (numba loads its cache)."""
STOP_TIMEOUT_S = 10.0
"""SIGTERM, then SIGKILL after this."""
CONTROLLER_CACHE = 64
"""Controllers a worker keeps (one per condition and iteration it has flown)."""


@dataclass(frozen=True)
class RolloutTask:
    """One episode to fly."""

    iteration: int
    condition: int
    sample: int
    start: StartState
    """x_1 ~ p_i(x_1), drawn by the trainer."""
    seed: int
    """Seeds the action noise of this flight."""
    sensor_seed: int
    """The vehicle's SIM_SEED for this flight: its sensor noise (0 .. codec.PARAM_INT32_MAX)."""
    plan_path: str
    """Pickled ConditionPlan of the condition and iteration."""
    out_path: str
    """Where the rollout .npz goes; the .tlog gets the same stem."""


@dataclass(frozen=True)
class RolloutResult:
    """What became of a task."""

    task: RolloutTask
    ok: bool
    """A rollout was written (crashed or not)."""
    crashed: bool
    steps: int
    attempts: int
    """Flights it took (1 unless a vehicle was lost)."""
    error: str = ""
    wall_s: float = 0.0


class VehicleInstance:
    """One SITL vehicle process in lockstep, started and stopped by pid."""

    def __init__(self, instance: int, scenario: Scenario, log_path: Path, world_path: Path,
                 signing_key: Path | None = None):
        self.instance = instance
        self.scenario = scenario
        self.signing_key = signing_key
        self.log_path = log_path
        self.world_path = world_path
        self.vehicle: LaunchedVehicle | None = None

    def start(self) -> VehicleClient:
        """Bind the API link on a port the OS picks, start the vehicle on ports it picks
        (``flightstack.launch``), and connect (VehicleError if it cannot start, VehicleTimeout
        if it never answers). The vehicle waits in lockstep for as long as the worker is idle
        (``--lockstep-silence 0``): one that ran on in real time between iterations would draw
        sensor noise until the next episode caught it up, and its rollouts would depend on
        the wall clock. It sleeps between steps (``--spin-us 0``): the workers, their vehicles
        and the trainer share the cores, and a polling vehicle takes the core its own worker's
        MPC needs."""
        args = ["--instance", str(self.instance), "--world", str(self.world_path),
                "--model-error", self.scenario.model_error.name, "--api-link", "instrumented",
                "--lockstep", "--lockstep-silence", "0", "--no-tlog", "--gcs-remote-port", "0",
                "--spin-us", "0"]
        key = None
        if self.signing_key is not None:
            args += ["--signing-key", str(self.signing_key)]
            key = signing.load_key(self.signing_key)
        link = VehicleClient.bind(0, 1 + self.instance, signing_key=key)
        try:
            try:
                self.vehicle = launch_vehicle([*args, "--api-remote-port", str(link.port)],
                                              self.log_path, timeout_s=CONNECT_TIMEOUT_S)
            except (RuntimeError, TimeoutError) as exc:
                raise VehicleError(f"instance {self.instance}: {exc}") from exc
            link.wait_for_vehicle(CONNECT_TIMEOUT_S)
        except BaseException:
            link.close()
            raise
        return link

    def alive(self) -> bool:
        """The process runs."""
        return self.vehicle is not None and self.vehicle.alive()

    def stop(self) -> None:
        """SIGTERM, wait, SIGKILL if needed (idempotent)."""
        if self.vehicle is not None:
            self.vehicle.stop(STOP_TIMEOUT_S)
        self.vehicle = None


class Flyer:
    """A worker's state: its vehicle, link, model and controllers."""

    def __init__(self, instance: int, config: TrainConfig, scenario: Scenario, log_dir: Path,
                 world_path: Path, signing_key: Path | None = None):
        self.config = config
        self.scenario = scenario
        self.params = scenario.nominal_params
        self.model = Model(self.params)
        self.world = load_world(world_path)
        self.vehicle = VehicleInstance(instance, scenario, log_dir / f"vehicle_{instance}.log",
                                       world_path, signing_key)
        self.link: VehicleClient | None = None
        self._controllers: dict[str, object] = {}

    def close(self) -> None:
        """Close the link and stop the vehicle."""
        if self.link is not None:
            self.link.close()
            self.link = None
        self.vehicle.stop()

    def _restart(self) -> None:
        self.close()
        self.link = self.vehicle.start()

    def controller(self, plan_path: str):
        """The controller of a plan file, built once (the MPC keeps its compiled kernels)."""
        if plan_path not in self._controllers:
            if len(self._controllers) >= CONTROLLER_CACHE:
                self._controllers.clear()
            with open(plan_path, "rb") as f:
                plan = pickle.load(f)
            task_cost = TaskCost(plan.targets, self.world, self.params.hover_speed_rad_s,
                                 self.config.cost)
            self._controllers[plan_path] = make_controller(
                self.scenario.variant, plan, self.model, task_cost, self.config.mpc,
                self.config.steps)
        return self._controllers[plan_path]

    def fly(self, task: RolloutTask) -> RolloutResult:
        """Fly a task, retrying on a fresh vehicle after an incomplete flight."""
        wall0 = time.monotonic()
        meta = RolloutMeta(condition=task.condition, sample=task.sample,
                           iteration=task.iteration,
                           model_error=self.scenario.model_error.name,
                           world=self.scenario.task.name, cost=self.scenario.variant.name)
        out = Path(task.out_path)
        rollout, error = None, ""
        for attempt in range(1, ATTEMPTS + 1):
            try:
                if self.link is None or not self.vehicle.alive():
                    self._restart()
                self.link.drain()
                self.link.set_parameter("SIM_SEED", task.sensor_seed, integer=True)
                self.link.log_to(out.with_suffix(".tlog"))
                rollout = fly_episode(self.link, self.controller(task.plan_path), task.start,
                                      self.config.steps, np.random.default_rng(task.seed),
                                      self.config.mpc.noise_scale, meta, params=self.params)
                self.link.log_to(None)
            except (VehicleError, OSError) as exc:
                error = f"{type(exc).__name__}: {exc}"
                rollout = None
            if rollout is not None and rollout.complete:
                break
            log.warning("rollout %s attempt %d incomplete (%s); restarting vehicle %d",
                        out.name, attempt, error or "vehicle lost", self.vehicle.instance)
            self.close()
        if rollout is None or not rollout.complete:
            return RolloutResult(task, False, False, 0 if rollout is None else rollout.steps,
                                 attempt, error or "incomplete after every attempt",
                                 time.monotonic() - wall0)
        rollout.save(out)
        return RolloutResult(task, True, bool(rollout.crashed), rollout.steps, attempt, "",
                             time.monotonic() - wall0)


def worker_main(instance: int, config: TrainConfig, scenario: Scenario, log_dir: str,
                world_path: str, tasks, results, signing_key: str | None = None) -> None:
    """A worker process: fly tasks in the world file world_path until a None arrives or the
    parent dies."""
    die_with_parent()
    parent = os.getppid()
    logging.basicConfig(level=logging.WARNING, filename=str(Path(log_dir) / f"worker_{instance}"
                                                          ".log"),
                        format="%(asctime)s %(name)s: %(message)s", force=True)
    flyer = Flyer(instance, config, scenario, Path(log_dir), Path(world_path),
                  None if signing_key is None else Path(signing_key))
    failures = 0
    try:
        while os.getppid() == parent:
            try:
                task = tasks.get(timeout=1.0)
            except queue.Empty:
                continue
            if task is None:
                break
            results.put(("start", instance, task))
            try:
                result = flyer.fly(task)
            except Exception as exc:  # a bad plan or file: report it, keep serving
                log.exception("rollout %s failed", task.out_path)
                result = RolloutResult(task, False, False, 0, 1, f"{type(exc).__name__}: {exc}")
            results.put(("done", instance, result))
            failures = 0 if result.ok else failures + 1
            if failures >= RETIRE_AFTER:  # take no more tasks: the healthy workers fly them
                results.put(("retired", instance, f"{failures} tasks failed in a row, the "
                                                  f"last: {result.error}"))
                break
    finally:
        flyer.close()


class RolloutsFailed(RuntimeError):
    """Rollouts could not be flown: the run cannot go on (the message says which and why)."""


class NoWorkerLeft(RolloutsFailed):
    """Every worker of the pool was retired: nothing can fly the remaining tasks."""


class WorkerPool:
    """W worker processes sharing one task queue (module docstring)."""

    def __init__(self, config: TrainConfig, scenario: Scenario, log_dir: Path, workers: int,
                 world_path: Path, signing_key: Path | None = None):
        self.config = config
        self.scenario = scenario
        """The run's scenario, handed to every worker (its variant, its model error)."""
        self.signing_key = signing_key
        """MAVLink 2 signing key file of every vehicle and link (None: unsigned)."""
        self.log_dir = log_dir
        self.world_path = world_path
        """The world file every vehicle flies (the trainer's training world)."""
        self.instances = [config.first_instance + w for w in range(workers)]
        self._ctx = mp.get_context("spawn")
        self._tasks = self._ctx.Queue()
        self._results = self._ctx.Queue()
        self._procs: dict[int, mp.Process] = {}
        self._strikes: dict[int, int] = {}
        self.retired: dict[int, str] = {}
        """Retired workers' instances and why they were retired."""

    def __enter__(self) -> WorkerPool:
        seconds = kernels.prepare(kernels.VEHICLE_STAGES + GROUND_STATION_STAGES)
        log.info("vehicle and ground-station kernels ready in %.1f s", seconds)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for instance in self.instances:
            self._spawn(instance)
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _spawn(self, instance: int) -> None:
        proc = self._ctx.Process(target=worker_main, name=f"rollout-worker-{instance}",
                                 args=(instance, self.config, self.scenario, str(self.log_dir),
                                       str(self.world_path), self._tasks, self._results,
                                       None if self.signing_key is None
                                       else str(self.signing_key)),
                                 daemon=True)
        proc.start()
        self._procs[instance] = proc

    def run(self, tasks: list[RolloutTask],
            progress: Callable[[RolloutResult], None] | None = None) -> list[RolloutResult]:
        """Fly every task; results in the tasks' order. Dead workers are replaced, failing ones
        retired (module docstring); NoWorkerLeft when none is left to fly."""
        for task in tasks:
            self._tasks.put(task)
        flying: dict[int, RolloutTask] = {}
        done: dict[str, RolloutResult] = {}
        tried: dict[str, set[int]] = {}
        while len(done) < len(tasks):
            if not self._procs:
                raise NoWorkerLeft("no rollout worker can fly: " + "; ".join(
                    f"instance {i}: {why}" for i, why in self.retired.items()))
            try:
                kind, instance, item = self._results.get(timeout=1.0)
            except queue.Empty:
                self._replace_dead(flying)
                continue
            if kind == "start":
                flying[instance] = item
                continue
            if kind == "retired":
                self._retire(instance, item)
                continue
            flying.pop(instance, None)
            key = item.task.out_path
            tried.setdefault(key, set()).add(instance)
            if item.ok:
                self._strikes[instance] = 0
            elif len(tried[key]) < TASK_WORKERS:
                self._tasks.put(item.task)  # another worker tries it
                continue
            done[key] = item
            if progress is not None:
                progress(item)
        return [done[t.out_path] for t in tasks]

    def _retire(self, instance: int, why: str) -> None:
        """A worker stopped for good (its vehicle with it): say why."""
        log.error("rollout worker %d retired: %s", instance, why)
        print(f"rollout worker {instance} retired: {why}", file=sys.stderr)
        self.retired[instance] = why
        proc = self._procs.pop(instance, None)
        if proc is not None:
            proc.join(STOP_TIMEOUT_S)
            if proc.is_alive():
                proc.terminate()

    def _replace_dead(self, flying: dict[int, RolloutTask]) -> None:
        for instance, proc in list(self._procs.items()):
            if proc.is_alive():
                continue
            if instance in flying:
                self._tasks.put(flying.pop(instance))
            self._strikes[instance] = self._strikes.get(instance, 0) + 1
            if self._strikes[instance] >= RETIRE_AFTER:
                self._procs.pop(instance)
                self.retired[instance] = f"its process died {RETIRE_AFTER} times in a row " \
                                         f"(last exit code {proc.exitcode})"
                log.error("rollout worker %d retired: %s", instance, self.retired[instance])
                print(f"rollout worker {instance} retired: {self.retired[instance]}",
                      file=sys.stderr)
                continue
            log.error("rollout worker %d died (exit code %s); starting a new one", instance,
                      proc.exitcode)
            self._spawn(instance)

    def close(self) -> None:
        """Stop every worker (each stops its vehicle)."""
        for _ in self._procs:
            self._tasks.put(None)
        deadline = time.monotonic() + 2 * STOP_TIMEOUT_S
        for proc in self._procs.values():
            proc.join(max(deadline - time.monotonic(), 0.1))
            if proc.is_alive():
                proc.terminate()
                proc.join(STOP_TIMEOUT_S)
        self._procs.clear()
