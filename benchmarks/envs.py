"""Environment benchmarks: the batched vector environment, the single environment through
the Gymnasium API, and the peers' quadrotor environments, side by side in one run.

Every row steps Forest-v0 with sensors on (the vector env's N = 64 vehicles, a loop over 64
single environments, one single environment) under the same actions, near hover with small
noise, episodes ending and autoresetting as they come. Each measurement flies its episodes
twice from the same seeds and times the second pass: a forest seed's trees are generated
the first time a vehicle meets them (flightstack/core/forest.py, once per seed and process),
which is world building, not stepping. A peer (RotorPy's ``Quadrotor-v0``, PyFlyt's
``PyFlyt/QuadX-Hover-v4``) that cannot be imported or run gives a row saying so.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numba
import numpy as np

from benchmarks.stats import Row, ratio_row

SECTION = "environments (Gymnasium)"


@dataclass(frozen=True)
class EnvBenchConfig:
    """Sizes of the environment measurements."""

    num_envs: int = 64
    """Vehicles of the vector environment (and single environments of the loop)."""
    steps: int = 150
    """Steps per repetition (one paper episode)."""
    reps: int = 5
    """Repetitions (the rows' samples)."""


def _actions(config: EnvBenchConfig, hover: np.ndarray) -> np.ndarray:
    """(steps, N, 4) actions: hover and 5 % uniform noise, seeded."""
    rng = np.random.default_rng(0)
    noise = rng.uniform(-0.05, 0.05, (config.steps, config.num_envs, 4))
    return (hover + noise).astype(np.float32)


def _timed(fly, reps: int) -> list[float]:
    """Wall seconds of fly(), once untimed, then reps times."""
    fly()
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fly()
        out.append(time.perf_counter() - t0)
    return out


def ours(config: EnvBenchConfig) -> list[Row]:
    """Rows: the vector env's steps/s, the loop over single envs', their ratio, and one
    single env's through the Gymnasium API."""
    import gymnasium

    import training.envs  # noqa: F401  (registers the environments)
    from training.envs.spaces import action_from_rotor_speed

    n = config.num_envs
    threads = min(os.cpu_count() or 1, numba.config.NUMBA_NUM_THREADS)
    vector = gymnasium.make_vec("mpcgps/Forest-v0", num_envs=n, threads=threads)
    hover = action_from_rotor_speed(vector.unwrapped.scenario.nominal_params.hover_speed_rad_s)
    actions = _actions(config, hover)

    def fly_vector():
        vector.reset(seed=0)
        for a in actions:
            vector.step(a)

    singles = [gymnasium.make("mpcgps/Forest-v0") for _ in range(n)]

    def fly_singles(envs=singles):
        ended = np.zeros(len(envs), bool)
        for i, env in enumerate(envs):
            env.reset(seed=i)
        for a in actions:
            for i, env in enumerate(envs):
                if ended[i]:
                    env.reset()
                    ended[i] = False
                else:
                    _, _, terminated, truncated, _ = env.step(a[i])
                    ended[i] = terminated or truncated

    steps = config.steps
    vec = Row(f"vector env Forest-v0, N = {n}: steps/s", "steps/s",
              [n * steps / t for t in _timed(fly_vector, config.reps)], target=50_000.0,
              section=SECTION, note=f"gymnasium.make_vec('mpcgps/Forest-v0', num_envs=N, threads="
              f"{threads}): one compiled call per step (physics, contacts, sensors, "
              "observation, reward) over every CPU")
    loop = Row(f"loop over {n} single Forest-v0: steps/s", "steps/s",
               [n * steps / t for t in _timed(fly_singles, config.reps)], section=SECTION,
               note="the same actions to N gymnasium.make('mpcgps/Forest-v0'), one by one, "
               "one thread")
    one = Row("one Forest-v0 through the Gymnasium API: steps/s", "steps/s",
              [steps / t for t in _timed(lambda: fly_singles(singles[:1]), config.reps)],
              target=10_000.0, section=SECTION, note="env.step of one gymnasium.make env "
              "(the wrappers make adds), vehicle 0's actions")
    vector.close()
    for env in singles:
        env.close()
    ratio = ratio_row(f"vector env / loop over {n} single envs", vec, loop)
    ratio.target = 3.0
    return [vec, loop, one, ratio]


def _pyflyt(steps: int) -> float:
    """Seconds of ``steps`` random steps of PyFlyt's QuadX hover env (resetting at ends)."""
    import gymnasium
    import PyFlyt.gym_envs  # noqa: F401  (registers PyFlyt/*)

    env = gymnasium.make("PyFlyt/QuadX-Hover-v4")
    env.reset(seed=0)
    env.action_space.seed(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - t0
    env.close()
    return elapsed


def _rotorpy(steps: int) -> float:
    """Seconds of ``steps`` random steps of RotorPy's Quadrotor-v0 (a batched env of its
    own), one drone."""
    import torch
    from rotorpy.learning.quadrotor_environments import QuadrotorEnv
    from rotorpy.vehicles.crazyflie_params import quad_params

    initial = {"x": torch.zeros(1, 3), "v": torch.zeros(1, 3),
               "q": torch.tensor([[0.0, 0.0, 0.0, 1.0]]), "w": torch.zeros(1, 3),
               "wind": torch.zeros(1, 3), "rotor_speeds": torch.full((1, 4), 1788.53)}
    env = QuadrotorEnv(num_envs=1, initial_states=initial, control_mode="cmd_motor_speeds",
                       quad_params=quad_params)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(env.action_space.sample())
    elapsed = time.perf_counter() - t0
    env.close()
    return elapsed


def peers(config: EnvBenchConfig, one: Row) -> list[Row]:
    """Rows: each peer's steps/s (or why it could not run) and our single env over it."""
    rows = []
    for name, fly in (("PyFlyt QuadX-Hover-v4", _pyflyt), ("RotorPy Quadrotor-v0", _rotorpy)):
        try:
            samples = [config.steps / fly(config.steps) for _ in range(config.reps)]
        except Exception as exc:  # a peer's failure is its row, never the bench's
            rows.append(Row(f"{name}: could not run ({type(exc).__name__}: {exc})"[:150],
                            "steps/s", [], section=SECTION))
            continue
        peer = Row(f"{name}: steps/s", "steps/s", samples, section=SECTION,
                   note="the peer's Gymnasium quadrotor env, random actions, one env")
        rows += [peer, ratio_row(f"one Forest-v0 / {name}", one, peer)]
    return rows


def run(config: EnvBenchConfig) -> list[Row]:
    """All environment rows."""
    rows = ours(config)
    return rows + peers(config, rows[2])
