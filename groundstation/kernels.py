"""The ground station's compiled kernels as stages of ``flightstack.kernels.prepare``: the
offline iLQG (model rollouts, Jacobians, the task cost, the backward pass) and the MPC in the
loop (the tracking cost, the propagated marginals), made ready before rollout workers start.
"""

from __future__ import annotations

from flightstack.core.registry import WORLDS
from flightstack.kernels import Stage

STEPS = 10
"""Steps of the throwaway solves (any length compiles the same kernels)."""


def offline() -> None:
    """The hover warm start and one offline iLQG solve on the task cost."""
    from flightstack.core.params import iris_plus
    from flightstack.core.worlds import make_world
    from groundstation.conditions import conditions
    from groundstation.cost import TaskCost, TaskTargets
    from groundstation.ilqg import ILQG
    from groundstation.model import Model
    from groundstation.warmstart import stabilized_hover_controls

    params, world = iris_plus(), make_world("cylinder")
    model, targets = Model(params), TaskTargets.from_world(world)
    x0 = conditions(WORLDS["cylinder"])[0].initial_state()
    controls = stabilized_hover_controls(model, x0, targets.velocity_ned_m_s,
                                         targets.altitude_m, STEPS)
    ILQG(model).solve(TaskCost.for_world(world, params), x0, controls, final_pass=True)


def mpc() -> None:
    """The tracking-cost MPC's start: its offline plan and the propagated marginals."""
    from flightstack.core.params import iris_plus
    from flightstack.core.worlds import make_world
    from groundstation.conditions import conditions
    from groundstation.cost import TaskCost, TaskTargets
    from groundstation.episode import StartState
    from groundstation.model import Model
    from groundstation.mpc import MpcController
    from groundstation.trackingcost import TrackingCost

    params, world = iris_plus(), make_world("cylinder")
    c = conditions(WORLDS["cylinder"])[0]
    controller = MpcController(Model(params), TaskCost.for_world(world, params),
                               TaskTargets.from_world(world), "tracking", STEPS,
                               tracking_cost=TrackingCost)
    controller.start(StartState(tuple(c.p_ned_m), c.yaw_rad, tuple(c.v_ned_m_s)))


GROUND_STATION_STAGES = (
    Stage("offline iLQG and its warm start", "groundstation.kernels:offline",
          "groundstation.ilqg:backward_pass", 17.0, after="flightstack.kernels:jacobians"),
    Stage("the MPC in the loop", "groundstation.kernels:mpc",
          "groundstation.trackingcost:_tracking_kernel", 10.0,
          after="groundstation.kernels:offline"),
)
"""What a rollout worker's controllers compile on their first flight: the offline solve
linearizes with the MPC model's Jacobians (flightstack.kernels), the MPC's start is an
offline solve."""
