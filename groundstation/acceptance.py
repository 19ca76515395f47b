"""Issue B's acceptance, scripted: offline iLQG per condition, then the 96 + 96 MPC flights.

``python -m groundstation.acceptance [--out DIR] [--costs tracking,task] [--errors ...]``

1. Offline iLQG on the task cost from every one of the 18 + 6 conditions on the nominal
   model: collision-free (clearance >= 0) and the figures of each.
2. For each model error (none, mass, rotor-bias, perturbed) and each training world, one
   vehicle process in lockstep flies every condition with the MPC, once per cost: 4 x 24 = 96
   flights per cost. Crashes are counted per (cost, model error, world).
Writes ``acceptance.json`` and prints the table; the rollouts and tlogs stay in DIR.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from flightstack.core.geometry import signed_distance
from flightstack.core.help import HelpFormatter, description
from flightstack.core.layout import STATE
from flightstack.core.params import iris_plus
from flightstack.core.registry import MODEL_ERRORS, tasks
from flightstack.core.scenario import Scenario, resolve_scenario
from groundstation.conditions import conditions
from groundstation.cost import TaskCost, TaskTargets
from groundstation.episode import StartState, fly_episode
from groundstation.flight import spawned_vehicle
from groundstation.ilqg import ILQG
from groundstation.model import Model
from groundstation.mpc import MpcController
from groundstation.rollout import RolloutMeta
from groundstation.trackingcost import TrackingCost
from groundstation.warmstart import stabilized_hover_controls

log = logging.getLogger(__name__)
STEPS = 150


def offline_check() -> list[dict]:
    """Offline iLQG on the nominal model from every condition; its clearance and cost."""
    params = iris_plus()
    model = Model(params)
    rows = []
    for task in tasks():
        world = task.build(0)
        cost = TaskCost.for_world(world, params)
        targets = TaskTargets.from_world(world)
        for c in conditions(task):
            x0 = c.initial_state()
            us0 = stabilized_hover_controls(model, x0, targets.velocity_ned_m_s,
                                            targets.altitude_m, STEPS)
            t0 = time.perf_counter()
            solution = ILQG(model).solve(cost, x0, us0)
            seconds = time.perf_counter() - t0
            cylinders, walls = world.obstacles_near(float(np.mean(solution.xs[:, 0])),
                                                    float(np.mean(solution.xs[:, 1])), 60.0)
            clearance = min(signed_distance(x[STATE.p_ned], cylinders, walls, world.ceiling_m,
                                            False) for x in solution.xs)
            rows.append({"condition": c.name, "cost": solution.cost, "clearance_m": clearance,
                         "iterations": solution.iterations, "converged": solution.converged,
                         "seconds": seconds, "collision_free": clearance > 0.0})
    return rows


def fly_group(flown: Scenario, costs: tuple[str, ...], out: Path, seed: int) -> list[dict]:
    """One vehicle (the scenario's task and model error) in lockstep; every condition of the
    task once per cost."""
    world_name, model_error = flown.task.name, flown.model_error.name
    world = flown.task.build(0)
    params = flown.nominal_params
    model = Model(params)
    rows = []
    with spawned_vehicle(world, flown.model_error,
                         out / f"vehicle_{world_name}_{model_error}.log",
                         tlog_dir=out / "tlogs") as link:
        for cost in costs:
            controller = MpcController(model, TaskCost.for_world(world, params),
                                       TaskTargets.from_world(world), cost, STEPS,
                                       tracking_cost=TrackingCost)
            for c in conditions(flown.task):
                start = StartState(tuple(c.p_ned_m), c.yaw_rad, tuple(c.v_ned_m_s))
                wall0 = time.monotonic()
                rollout = fly_episode(link, controller, start, STEPS,
                                      np.random.default_rng(seed + c.index), 1.0,
                                      RolloutMeta(condition=c.index, model_error=model_error,
                                                  world=world_name, cost=cost),
                                      params=params)
                rollout.save(out / f"{c.name.replace('[', '_').rstrip(']')}__{cost}__"
                                   f"{model_error}.npz")
                rows.append({"world": world_name, "model_error": model_error, "cost": cost,
                             "condition": c.index, "crashed": bool(rollout.crashed),
                             "complete": bool(rollout.complete), "steps": rollout.steps,
                             "crash_text": rollout.crash_text,
                             "wall_s": time.monotonic() - wall0})
                log.info("%s %s %s: crashed=%s", c.name, cost, model_error, rollout.crashed)
    return rows


def table(flights: list[dict], costs: tuple[str, ...], errors: tuple[str, ...]) -> str:
    """Crashes per cost and model error (cylinder + hallway), the paper's Table 1 layout."""
    lines = [f"{'cost':<10}" + "".join(f"{e:>14}" for e in errors) + f"{'total':>10}"]
    for cost in costs:
        cells, total, flown = [], 0, 0
        for error in errors:
            group = [f for f in flights if f["cost"] == cost and f["model_error"] == error]
            crashes = sum(f["crashed"] or not f["complete"] for f in group)
            total += crashes
            flown += len(group)
            cells.append(f"{crashes:>4} / {len(group):<3}".rjust(14))
        lines.append(f"{cost:<10}" + "".join(cells) + f"{total:>5} / {flown}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the acceptance; 0 when every tracking flight and offline solve is collision-free."""
    p = argparse.ArgumentParser(prog="python -m groundstation.acceptance",
                                description=description(__doc__), formatter_class=HelpFormatter)
    p.add_argument("--out", type=Path, default=Path("runs/acceptance_b"),
                   help="folder of acceptance.json, the rollouts and their tlogs")
    p.add_argument("--costs", default="tracking,task",
                   help="comma-separated MPC costs to fly (tracking: eq. 5; task: the paper's)")
    p.add_argument("--errors", default=",".join(MODEL_ERRORS.names()),
                   help="comma-separated model errors, one vehicle each")
    p.add_argument("--seed", type=int, default=0, help="seed of the flights' noise")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    logging.getLogger("groundstation.client").setLevel(logging.WARNING)
    logging.getLogger("groundstation.episode").setLevel(logging.WARNING)
    costs = tuple(args.costs.split(","))
    errors = tuple(args.errors.split(","))
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    offline = offline_check()
    flights = []
    for error in errors:
        for task in tasks():
            flights += fly_group(resolve_scenario(world=task, model_error=error, task=task), costs,
                                 args.out, args.seed)
    result = {"offline": offline, "flights": flights, "wall_s": time.monotonic() - t0,
              "table": table(flights, costs, errors)}
    (args.out / "acceptance.json").write_text(json.dumps(result, indent=2))
    free = sum(r["collision_free"] for r in offline)
    print(f"offline iLQG: {free} / {len(offline)} collision-free; max time "
          f"{max(r['seconds'] for r in offline):.2f} s")
    print("crashes (incomplete flights count as crashes):")
    print(result["table"])
    print(f"wall time {result['wall_s']:.0f} s; {args.out / 'acceptance.json'}")
    tracking_ok = all(not f["crashed"] and f["complete"] for f in flights
                      if f["cost"] == "tracking")
    return 0 if free == len(offline) and tracking_ok else 1


if __name__ == "__main__":
    sys.exit(main())
