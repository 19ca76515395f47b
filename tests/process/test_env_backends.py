"""Two backends, one answer (docs/design.md §9): an environment flown over MAVLink, by a
lockstep vehicle process on ports the OS picks, finds step for step what the in-process
backend finds, for the same seed, options and actions: the same observations (exactly: both
are the onboard link's values), the same endings and crash reasons, the same rewards to the
float32 resolution of the ODOMETRY state the MAVLink backend's costs are computed from.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import training.envs  # noqa: E402, F401 (registers the environments)
from flightstack.core.params import iris_plus  # noqa: E402
from training.envs.spaces import action_from_rotor_speed  # noqa: E402

pytestmark = pytest.mark.timeout(120)

HOVER_RAD_S = iris_plus().hover_speed_rad_s
STATE_RTOL = 4 * float(np.finfo(np.float32).eps)
"""ODOMETRY carries the state as float32 (velocity in the body frame, rotated back to NED):
a few float32 ulps of the state's magnitude."""
REWARD_RTOL = 1e-5
"""The reward of a float32 state: the task cost's relative change under STATE_RTOL, largest
where the cost is smallest (a few units near hover, against 1e4 and more off it)."""


def hover_flight(steps: int, seed: int = 0, std_rad_s: float = 0.1) -> list[np.ndarray]:
    """Hover rotor speeds with noise of std_rad_s: flies the cap (2.5 s) without crashing."""
    rng = np.random.default_rng(seed)
    return [action_from_rotor_speed(np.full(4, HOVER_RAD_S) + rng.normal(0.0, std_rad_s, 4))
            for _ in range(steps)]


def pitched_flight(steps: int) -> list[np.ndarray]:
    """Four steps of a pitch torque, then noisier hover: it tilts and drifts backwards (into a
    tree of forest 445)."""
    pitch = action_from_rotor_speed(HOVER_RAD_S + np.array([6.0, -6.0, 6.0, -6.0]))
    return [pitch] * 4 + hover_flight(steps - 4, std_rad_s=0.5)


FALL = [np.full(4, -1.0, dtype=np.float32)] * 40
"""Every rotor at its least speed: the vehicle drops onto the ground."""


def fly(env, seed: int, actions, options=None) -> list[tuple]:
    """(observation, reward, terminated, truncated, info, state) of the reset and each step."""
    o, info = env.reset(seed=seed, options=options)
    out = [(o, 0.0, False, False, info, env.unwrapped._last.state)]
    for a in actions:
        o, reward, terminated, truncated, info = env.step(a)
        out.append((o, reward, terminated, truncated, info, env.unwrapped._last.state))
        if terminated or truncated:
            break
    return out


def assert_same_flight(inprocess: list[tuple], mavlink: list[tuple]) -> None:
    assert len(mavlink) == len(inprocess)
    for t, (a, b) in enumerate(zip(inprocess, mavlink, strict=True)):
        np.testing.assert_array_equal(b[0], a[0], err_msg=f"observation at step {t}")
        assert b[2:4] == a[2:4], f"ending at step {t}"
        assert b[4]["crash"] == a[4]["crash"], f"crash at step {t}"
        for key in ("world", "world_seed", "noise_seed", "split", "t_s"):
            assert b[4][key] == a[4][key], f"info[{key!r}] at step {t}"
        scale = max(float(np.max(np.abs(a[5]))), 1.0)
        np.testing.assert_allclose(b[5], a[5], rtol=0, atol=STATE_RTOL * scale,
                                   err_msg=f"state at step {t}")
        assert b[1] == pytest.approx(a[1], rel=REWARD_RTOL), f"reward at step {t}"


def both(world: str, **kwargs):
    return (gymnasium.make(f"mpcgps/{world}-v0", **kwargs),
            gymnasium.make(f"mpcgps/{world}-v0", backend="mavlink", **kwargs))


@pytest.mark.parametrize("observation", ["paper", "paper+range"])
def test_the_cylinder_task_flies_the_same_over_mavlink(observation):
    inprocess, mavlink = both("Cylinder", max_duration_s=2.0, observation=observation)
    try:
        # one vehicle flies all three: the reset after a crash and after the cap places it
        for seed, actions, crashes in ((3, hover_flight(40, seed=3), False), (4, FALL, True),
                                       (5, hover_flight(40, seed=5), False)):
            a = fly(inprocess, seed, actions)
            assert_same_flight(a, fly(mavlink, seed, actions))
            assert a[-1][2] == crashes and a[-1][3] == (not crashes)
            if crashes:
                assert "hit the ground" in a[-1][4]["crash"]
    finally:
        inprocess.close(), mavlink.close()


def test_forest_episodes_fly_the_same_in_each_episode_world():
    inprocess, mavlink = both("Forest", max_duration_s=2.5)
    try:
        first = fly(inprocess, 1, hover_flight(50, seed=1))
        assert_same_flight(first, fly(mavlink, 1, hover_flight(50, seed=1)))
        assert first[-1][3]
        crash = fly(inprocess, 6, pitched_flight(50))  # another forest: a new vehicle
        assert_same_flight(crash, fly(mavlink, 6, pitched_flight(50)))
        assert crash[-1][2] and "hit an obstacle" in crash[-1][4]["crash"]
        assert first[0][4]["world_seed"] != crash[0][4]["world_seed"]
        assert not np.array_equal(first[0][0][:30], crash[0][0][:30])  # the trees differ
        test = fly(inprocess, 2, hover_flight(20), {"split": "test"})
        assert_same_flight(test, fly(mavlink, 2, hover_flight(20), {"split": "test"}))
    finally:
        inprocess.close(), mavlink.close()


def test_gymnasium_and_stable_baselines3_checkers_pass_over_mavlink():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make("mpcgps/Cylinder-v0", backend="mavlink").unwrapped
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env)
            sb3_check_env(env, warn=True)
    finally:
        env.close()


def test_a_vehicle_that_cannot_start_is_a_one_line_error():
    env = gymnasium.make("mpcgps/Empty-v0", backend="mavlink", sensor_noise=11.0)
    with pytest.raises(RuntimeError, match="SIM_NOISE_SCALE must be in") as err:
        env.reset(seed=0)
    assert "\n" not in str(err.value)
    env.close()
