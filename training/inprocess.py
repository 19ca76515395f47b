"""Closed-loop flights of a policy in-process, from onboard observations only.

The policy sees what the deployed network sees (docs/design.md §4): the 40-D observation built by
``observation_from_frame`` from the simulated sensor frame, never the state. Each control
step of 0.05 s is the motor-level offboard step of ``SitlServer.tick``, on the same
``flightstack.sim.simulation.Simulation``, without the links:

1. the policy maps the batch of observations (N, 40) float32 (41 in the ``paper+range``
   layout) to rotor speeds (N, 4) rad/s;
2. a row with any non-finite speed is replaced by the hover speed and counted (the vehicle
   drops a non-finite motor command, so the onboard side must send something finite), then
   every speed is clamped to the motor command's range [100, 1100] rad/s;
3. the speeds go through the motor command mapping w -> c = (w - 100) / 1000 -> w, the
   vehicle's rotor targets (per-rotor bias, lower limit = the nominal model's minimum speed,
   as the flight control's ``slice_targets`` in OFFBOARD) and ``Simulation.motor_step`` with landing
   not allowed (armed in OFFBOARD a ground contact is a crash);
4. the sensors are sampled at the new state, with contact on.

A flight starts as the ground station's episode does: the reset command's checks (finite pose,
velocity within 20 m/s), ``Simulation.place`` (not below the ground, clear of obstacles; held,
rotors at hover, the frame sampled while held), and arming, which releases the vehicle before
the first command acts. It ends after ``steps`` control
steps or at a crash, with the vehicle's crash reason (the text after ``CRASH:``).

What differs from a flight over MAVLink: the wire's rounding (ranges in whole centimetres,
float32 everywhere else, as in the observation test) and the noise sequence (the server draws
from one generator for the whole process, also while disarmed between episodes).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from flightstack.core import codec
from flightstack.core.layout import (
    CONTROL,
    CONTROL_PERIOD_S,
    OBSERVATION,
    STATE,
    ObservationLayout,
)
from flightstack.core.observation import observation_from_frame
from flightstack.core.params import QuadrotorParams
from flightstack.core.scenario import Scenario
from flightstack.core.world import World
from flightstack.sim.sensors import NoiseStd, Sensors
from flightstack.sim.simulation import DEFAULT_HOME, Simulation
from groundstation.conditions import conditions
from groundstation.episode import ROTOR_MAX_RAD_S, ROTOR_MIN_RAD_S

log = logging.getLogger(__name__)

PolicyFn = Callable[[np.ndarray], np.ndarray]
"""A policy: observations (N, layout.size) float32 -> rotor speeds (N, 4) rad/s, motor order."""
SeedLike = int | Sequence[int]
"""A sensor-noise seed: anything ``np.random.default_rng`` takes as entropy."""

DEFAULT_NOISE = NoiseStd()
"""The vehicle's default sensor noise (its SIM_*_STD parameters at SIM_NOISE_SCALE 1)."""


class StartLike(Protocol):
    """A start state: ``groundstation.episode.StartState`` or ``conditions.Condition``."""

    p_ned_m: tuple[float, float, float]
    """Position, local NED, m."""
    yaw_rad: float
    """Heading, rad, clockwise from north seen from above."""
    v_ned_m_s: tuple[float, float, float]
    """Initial velocity, local NED, m/s."""


@dataclass(frozen=True, eq=False)
class PolicyFlight:
    """One closed-loop flight. Step i observed ``observations[i]`` at ``states[i]``, sent
    ``actions[i]`` and reached ``states[i + 1]``; a crashing step is included (its end state
    is where the vehicle froze). Shapes follow the cost terms: X (steps + 1, 13), U (steps, 4).
    """

    states: np.ndarray
    """True 13-D states (steps + 1, 13), for costs and plots only: the policy never sees them."""
    observations: np.ndarray
    """What the policy received (steps, layout.size) float32."""
    actions: np.ndarray
    """Rotor speeds the vehicle was commanded (steps, 4) rad/s, after fallback and clamping."""
    crashed: bool
    """The flight ended in a crash."""
    crash_reason: str
    """The vehicle's words for the crash, '' if none."""
    steps: int
    """Control steps flown, the crashing one included."""
    nonfinite_actions: int
    """Steps whose policy output had a non-finite entry (hover was sent instead)."""

    @property
    def positions(self) -> np.ndarray:
        """Positions (steps + 1, 3), local NED, m."""
        return self.states[:, STATE.p_ned]

    @property
    def duration_s(self) -> float:
        """Simulated flight time."""
        return self.steps * CONTROL_PERIOD_S


def onnx_policy(path: str | Path) -> PolicyFn:
    """The exported policy (docs/design.md §5: input ``observation``, output ``rotor_speed_rad_s``)
    run by onnxruntime on one thread, so parallel evaluations do not oversubscribe the cores."""
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    session = onnxruntime.InferenceSession(str(path), options,
                                           providers=["CPUExecutionProvider"])

    def policy(observations: np.ndarray) -> np.ndarray:
        return session.run(["rotor_speed_rad_s"], {"observation": observations})[0]

    return policy


def sent_rotor_speeds(raw, rows: int, fallback_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(rows, 4) rotor speeds to send and the (rows,) mask of rows replaced by the fallback.

    A row with any non-finite value becomes ``fallback_rad_s`` on every rotor; then all are
    clamped to [ROTOR_MIN_RAD_S, ROTOR_MAX_RAD_S]. ValueError if raw is not (rows, 4).
    """
    u = np.asarray(raw, dtype=np.float64)
    if u.shape != (rows, CONTROL.size):
        raise ValueError(f"policy returned shape {u.shape}, expected ({rows}, {CONTROL.size})")
    nonfinite = ~np.all(np.isfinite(u), axis=1)
    u = np.where(nonfinite[:, None], fallback_rad_s, u)
    return np.clip(u, ROTOR_MIN_RAD_S, ROTOR_MAX_RAD_S), nonfinite


@dataclass
class _Flight:
    """One vehicle of a batch in flight, with the record so far."""

    sim: Simulation
    low_rad_s: float
    """Lower rotor limit of the targets (the nominal model's, as the flight control's)."""
    layout: ObservationLayout
    """The observation the policy reads."""
    states: list = field(default_factory=list)
    """x (13,) at the start and after each step."""
    observations: list = field(default_factory=list)
    """o (40,) float32 the policy received at each step."""
    actions: list = field(default_factory=list)
    """Rotor speeds (4,) sent at each step."""
    nonfinite: int = 0
    """Steps whose policy output was replaced by the hover speed."""

    def start(self, start: StartLike) -> None:
        """Reset at the start (held, frame sampled), release: the vehicle is armed.
        ValueError with the vehicle's reason for a start it refuses."""
        p_ned_m, yaw_rad, v_ned_m_s = codec.decode_reset_command(
            codec.reset_command(start.p_ned_m, start.yaw_rad, start.v_ned_m_s))
        refused = self.sim.place(p_ned_m, yaw_rad, v_ned_m_s)
        if refused:
            raise ValueError(refused)
        self.sim.vehicle.release()
        self.states.append(self.sim.vehicle.x)

    @property
    def crashed(self) -> bool:
        """The flight ended in a crash."""
        return self.sim.vehicle.crashed

    @property
    def observation(self) -> np.ndarray:
        """o (layout.size,) of the latest frame."""
        return observation_from_frame(self.sim.frame, self.layout)

    def step(self, observation: np.ndarray, u_rad_s: np.ndarray, nonfinite: bool) -> None:
        """One offboard control period under rotor speeds u (SitlServer.tick's motor step)."""
        command = codec.command_from_rotor_speed(u_rad_s)
        result = self.sim.motor_step(codec.rotor_speed_from_command(command), self.low_rad_s,
                                     False)
        self.observations.append(observation)
        self.actions.append(u_rad_s)
        self.states.append(self.sim.vehicle.x)
        self.nonfinite += int(nonfinite)
        if not result.crashed:
            self.sim.sample()

    def result(self) -> PolicyFlight:
        """The record as a PolicyFlight."""
        steps = len(self.actions)
        vehicle = self.sim.vehicle
        return PolicyFlight(
            states=np.array(self.states),
            observations=np.array(self.observations, dtype=np.float32).reshape(
                steps, self.layout.size),
            actions=np.array(self.actions).reshape(steps, CONTROL.size),
            crashed=vehicle.crashed, crash_reason=vehicle.crash_reason, steps=steps,
            nonfinite_actions=self.nonfinite)


def fly_batch(policy: PolicyFn, world: World, starts: Sequence[StartLike], steps: int,
              params: QuadrotorParams, noise: NoiseStd = DEFAULT_NOISE,
              seeds: Sequence[SeedLike] | None = None,
              nominal: QuadrotorParams | None = None,
              layout: ObservationLayout = OBSERVATION) -> list[PolicyFlight]:
    """Fly every start in lockstep for up to ``steps`` control steps, one policy call a step.

    The policy reads observations of ``layout`` (the paper's by default).
    ``params`` is the true vehicle; ``nominal`` (default ``params``) is what the onboard side
    knows: its hover speed replaces non-finite outputs and its minimum speed is the motors'
    lower limit. Flight i draws its sensor noise from ``np.random.default_rng(seeds[i])``
    (default seed i). The policy gets the observations of the flights still in the air, in
    start order; flights are independent, so a policy that treats rows independently gives
    the same flights as ``fly_policy`` one by one.
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    seeds = list(range(len(starts))) if seeds is None else list(seeds)
    if len(seeds) != len(starts):
        raise ValueError(f"{len(seeds)} seeds for {len(starts)} starts")
    nominal = params if nominal is None else nominal
    flights = [_Flight(Simulation(params, world, Sensors(np.random.default_rng(seed), noise,
                                                         DEFAULT_HOME[2])),
                       nominal.min_speed_rad_s, layout) for seed in seeds]
    for flight, start in zip(flights, starts, strict=True):
        flight.start(start)
    for _ in range(steps):
        active = [f for f in flights if not f.crashed]
        if not active:
            break
        observations = np.array([f.observation for f in active], dtype=np.float32)
        # A copy: a policy that normalizes in place must not change the record.
        speeds, nonfinite = sent_rotor_speeds(policy(observations.copy()), len(active),
                                              nominal.hover_speed_rad_s)
        for flight, o, u, bad in zip(active, observations, speeds, nonfinite, strict=True):
            flight.step(o, u, bool(bad))
    results = [f.result() for f in flights]
    bad_steps = sum(r.nonfinite_actions for r in results)
    if bad_steps:
        log.warning("fly_batch: %d policy outputs were not finite; hover was sent instead",
                    bad_steps)
    return results


def fly_policy(policy: PolicyFn, world: World, start: StartLike, steps: int,
               params: QuadrotorParams, noise: NoiseStd = DEFAULT_NOISE, seed: SeedLike = 0,
               nominal: QuadrotorParams | None = None,
               layout: ObservationLayout = OBSERVATION) -> PolicyFlight:
    """One closed-loop flight from ``start`` (``fly_batch`` of one, sensor seed ``seed``)."""
    return fly_batch(policy, world, [start], steps, params, noise, [seed], nominal, layout)[0]


def evaluate_conditions(policy: PolicyFn, scenario: Scenario, steps: int = 150,
                        noise: NoiseStd = DEFAULT_NOISE, seed: int = 0) -> list[PolicyFlight]:
    """Fly the training conditions of the scenario's task (``groundstation.conditions``) in
    its world (seed 0), in one batch.

    The vehicle flies the scenario's true parameters, the motor floor its nominal ones';
    condition i draws its noise from seed (seed, i), so runs with different seeds share none.
    """
    starts = conditions(scenario.task)
    return fly_batch(policy, scenario.task.build(0), starts, steps, scenario.true_params,
                     noise, [(seed, c.index) for c in starts], scenario.nominal_params)
