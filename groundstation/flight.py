"""One instrumented MPC flight over MAVLink: what ``mpcgps fly`` (groundstation/flycli.py) runs.

Connects to a vehicle's API link in ``instrumented`` mode (instance I: udpin on 14540+I, as
MAVSDK does), or with ``--spawn`` starts its own vehicle process on free ports and stops it by
pid afterwards. The flight: reset to the condition's start, OFFBOARD, arm, T control steps of
MPC from the motion-capture ODOMETRY, actions sampled from the MPC's linear-Gaussian
controller, then land. Writes the rollout ``.npz`` and the ground station's ``.tlog``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack.core import ports, signing
from flightstack.core.choices import DEFAULT_HORIZON, DEFAULT_ITERATIONS
from flightstack.core.registry import ModelErrorSpec
from flightstack.core.scenario import Scenario
from flightstack.core.world import World
from flightstack.core.worldfile import save_world
from flightstack.launch import launch_vehicle
from groundstation.client import VehicleClient, VehicleError
from groundstation.conditions import condition
from groundstation.cost import TaskCost, TaskTargets
from groundstation.episode import StartState, fly_episode
from groundstation.model import Model
from groundstation.mpc import MpcController
from groundstation.rollout import RolloutMeta
from groundstation.trackingcost import TrackingCost

log = logging.getLogger(__name__)
CONNECT_TIMEOUT_S = 60.0
"""How long to wait for the vehicle's first HEARTBEAT."""


@dataclass(frozen=True)
class FlyConfig:
    """Everything one `mpcgps fly` is started with."""

    scenario: Scenario
    """The world (seed 0; the vehicle must fly the same), the model error whose nominal
    model the MPC plans with (a spawned vehicle flies its true one), and the task whose
    condition is the start (the world's, if it is a training task; None: the world's own
    start), resolved once from the command line (flightstack/core/scenario.py)."""
    condition: int = 0
    """Training condition (cylinder 0..17, hallway 0..5); other worlds use their start."""
    cost: str = "tracking"
    """'task' (the paper's MPC baseline) or 'tracking' (offline iLQG, then MPC on eq. (5))."""
    steps: int = 150
    """Control steps T."""
    horizon: int = DEFAULT_HORIZON
    """MPC window H."""
    iterations: int = DEFAULT_ITERATIONS
    """iLQG iterations per control step."""
    noise_scale: float = 1.0
    """Scale of the sampled action noise (0: the mean)."""
    seed: int = 0
    """Action-noise seed."""
    instance: int = 0
    """Vehicle instance (API port 14540 + instance, system id 1 + instance)."""
    api_port: int | None = None
    """Override of the API port the ground station binds."""
    spawn: bool = False
    """Start a vehicle process of our own."""
    realtime: bool = False
    """With --spawn: run that vehicle against the wall clock instead of lockstep."""
    out: Path = Path("runs/fly")
    """Where the rollout and tlogs go."""
    signing_key: Path | None = None
    """MAVLink 2 signing key file of the vehicle (also given to a spawned one)."""


def start_of(cfg: FlyConfig, world) -> StartState:
    """The condition's start (training tasks) or the world's own start."""
    if cfg.scenario.task is not None:
        c = condition(cfg.scenario.task, cfg.condition)
        return StartState(tuple(c.p_ned_m), c.yaw_rad, tuple(c.v_ned_m_s))
    s = world.start
    targets = TaskTargets.from_world(world)
    return StartState((s.north_m, s.east_m, s.down_m), math.radians(s.yaw_deg),
                      tuple(targets.velocity_ned_m_s))


@contextmanager
def spawned_vehicle(world: World, model_error: ModelErrorSpec, log_path: Path, *,
                    tlog_dir: Path | None = None, lockstep: bool = True,
                    signing_key: Path | None = None,
                    tlog_path: Path | None = None) -> Iterator[VehicleClient]:
    """A vehicle process of its own flying world under model_error, connected: the API link
    bound first on a port the OS picks, the vehicle started sending there on ports it picks
    (``flightstack.launch``), its GCS link without a remote; stopped by pid on exit. The world
    goes to the vehicle as a world file beside log_path (``<log stem>.world.json``), so a
    world registered only in this process flies too. VehicleError if it cannot start."""
    key = None if signing_key is None else signing.load_key(signing_key)
    world_path = save_world(world, log_path.with_name(f"{log_path.stem}.world.json"))
    args = ["--world", str(world_path), "--model-error", model_error.name,
            "--gcs-remote-port", "0"]
    args += ["--no-tlog"] if tlog_dir is None else ["--log-dir", str(tlog_dir)]
    if lockstep:
        args.append("--lockstep")
    if signing_key is not None:
        args += ["--signing-key", str(signing_key)]
    with VehicleClient.bind(0, 1, tlog_path=tlog_path, signing_key=key) as link:
        try:
            vehicle = launch_vehicle([*args, "--api-remote-port", str(link.port)], log_path)
        except (RuntimeError, TimeoutError) as exc:
            raise VehicleError(str(exc)) from exc
        try:
            link.wait_for_vehicle(CONNECT_TIMEOUT_S)
            yield link
        finally:
            vehicle.stop(10.0)


def run(cfg: FlyConfig) -> int:
    """Fly one episode; 0 when flown without a crash, 1 after a crash or an incomplete flight."""
    world = cfg.scenario.world.build(0)
    start = start_of(cfg, world)
    params = cfg.scenario.nominal_params
    model = Model(params)
    controller = MpcController(model, TaskCost.for_world(world, params),
                               TaskTargets.from_world(world), cfg.cost, cfg.steps,
                               cfg.horizon, cfg.iterations, TrackingCost)
    cfg.out.mkdir(parents=True, exist_ok=True)
    model_error = cfg.scenario.model_error
    stem = f"{world.name}__c{cfg.condition}__{cfg.cost}__{model_error.name}__s{cfg.seed}"
    tlog_path = cfg.out / f"{stem}.tlog"
    if cfg.spawn:
        connection = spawned_vehicle(world, model_error, cfg.out / "vehicle.log",
                                     tlog_dir=cfg.out / "tlogs", lockstep=not cfg.realtime,
                                     signing_key=cfg.signing_key, tlog_path=tlog_path)
    else:
        key = None if cfg.signing_key is None else signing.load_key(cfg.signing_key)
        connection = VehicleClient.connect(cfg.api_port or ports.api_peer_port(cfg.instance),
                                           1 + cfg.instance, timeout_s=CONNECT_TIMEOUT_S,
                                           tlog_path=tlog_path, signing_key=key)
    wall0 = time.monotonic()
    with connection as link:
        rollout = fly_episode(link, controller, start, cfg.steps,
                              np.random.default_rng(cfg.seed), cfg.noise_scale,
                              RolloutMeta(condition=cfg.condition, model_error=model_error.name,
                                          world=world.name, cost=cfg.cost),
                              params=params)
    path = rollout.save(cfg.out / f"{stem}.npz")
    wall = time.monotonic() - wall0
    sim = rollout.steps * model.dt
    final = rollout.x[-1] if rollout.steps else np.full(13, np.nan)
    print(f"{stem}: {rollout.steps} steps ({sim:.2f} s simulated) in {wall:.1f} s wall; "
          f"crashed={rollout.crashed} complete={rollout.complete}; final n={final[0]:.2f} "
          f"e={final[1]:.2f} alt={-final[2]:.2f} m")
    if rollout.crash_text:
        print(f"  {rollout.crash_text}")
    print(f"rollout: {path}\ntlog:    {cfg.out / (stem + '.tlog')}")
    return 0 if rollout.complete and not rollout.crashed else 1
