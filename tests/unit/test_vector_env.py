"""The batched environment (training/envs/vector.py; docs/design.md §9): the same episodes,
step for step, as Gymnasium's SyncVectorEnv of the single environments with the same seeds,
through crashes, time-outs and NEXT_STEP autoresets."""

from __future__ import annotations

import numba
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.vector import AutoresetMode  # noqa: E402

import training.envs  # noqa: E402, F401
from training.envs.vector import QuadrotorVectorEnv  # noqa: E402

N = 3
STEPS = 60


def both(observation: str, mode: AutoresetMode = AutoresetMode.NEXT_STEP, threads: int = 1):
    """The batched env (its kernel on threads) and SyncVectorEnv of single envs, Forest, 1 s
    episodes."""
    kwargs = {"num_envs": N, "observation": observation, "max_duration_s": 1.0}
    return (gymnasium.make_vec("mpcgps/Forest-v0", vectorization_mode="vector_entry_point",
                               autoreset_mode=mode, threads=threads, **kwargs),
            gymnasium.make_vec("mpcgps/Forest-v0", vectorization_mode="sync",
                               vector_kwargs={"autoreset_mode": mode}, **kwargs))


def assert_same(ours, theirs, what: str):
    for a, b, name in zip(ours[:-1], theirs[:-1], ("obs", "reward", "terminated", "truncated"),
                          strict=False):
        assert np.asarray(a).dtype == np.asarray(b).dtype, f"{what}: {name} dtype"
        np.testing.assert_array_equal(a, b, err_msg=f"{what}: {name}")
    assert_same_info(ours[-1], theirs[-1], what)


def assert_same_info(ours_info: dict, theirs_info: dict, what: str):
    assert set(ours_info) == set(theirs_info), what
    for key, value in theirs_info.items():
        if isinstance(value, dict):
            assert_same_info(ours_info[key], value, f"{what}: {key}")
            continue
        assert ours_info[key].dtype == value.dtype, f"{what}: info {key} dtype"
        if key == "final_obs":
            for a, b in zip(ours_info[key], value, strict=True):
                np.testing.assert_array_equal(a, b, err_msg=f"{what}: final_obs")
            continue
        np.testing.assert_array_equal(ours_info[key], value, err_msg=f"{what}: info {key}")


@pytest.mark.parametrize("observation", ["paper", "paper+range"])
def test_the_batch_flies_the_sync_vector_envs_episodes(observation):
    vector, sync = both(observation)
    assert isinstance(vector.unwrapped, QuadrotorVectorEnv)
    assert vector.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert vector.observation_space == sync.observation_space
    assert vector.action_space == sync.action_space
    assert_same(vector.reset(seed=5), sync.reset(seed=5), "reset")
    rng = np.random.default_rng(0)
    hover = -0.34  # about the hover command: vehicle 0 mostly hovers, the others climb out
    crashes = autoresets = timeouts = 0
    ended = np.zeros(N, bool)
    for t in range(STEPS):
        actions = rng.uniform(-1.0, 1.0, (N, 4)).astype(np.float32)
        actions[0] = hover + 0.05 * actions[0]
        ours, theirs = vector.step(actions), sync.step(actions)
        assert_same(ours, theirs, f"step {t}")
        assert vector.observation_space.contains(ours[0])
        autoresets += int(ended.sum())
        crashes += int(ours[2].sum())
        timeouts += int(ours[3].sum())
        assert all(ours[-1]["crash"][ours[2]])
        ended = ours[2] | ours[3]
    assert crashes and timeouts and autoresets >= crashes
    vector.close()
    sync.close()


def test_seeds_map_as_sync_vector_env_does():
    vector, sync = both("paper")
    for seed in (17, [3, None, 4]):
        ours, theirs = vector.reset(seed=seed)[1], sync.reset(seed=seed)[1]
        if seed == 17:
            np.testing.assert_array_equal(ours["world_seed"], theirs["world_seed"])
            single = gymnasium.make("mpcgps/Forest-v0").reset(seed=18)[1]
            assert ours["world_seed"][1] == single["world_seed"]
        else:
            assert ours["noise_seed"][0] == theirs["noise_seed"][0]
            assert ours["noise_seed"][2] == theirs["noise_seed"][2]
    with pytest.raises(ValueError, match="seeds"):
        vector.reset(seed=[1, 2])


def test_same_step_autoreset_flies_the_sync_vector_envs_episodes():
    """On every thread numba has: the vehicles spread over them fly the same episodes."""
    vector, sync = both("paper", AutoresetMode.SAME_STEP, numba.config.NUMBA_NUM_THREADS)
    assert vector.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert_same(vector.reset(seed=9), sync.reset(seed=9), "reset")
    rng = np.random.default_rng(1)
    finals = 0
    for t in range(STEPS):
        actions = rng.uniform(-1.0, 1.0, (N, 4)).astype(np.float32)
        ours, theirs = vector.step(actions), sync.step(actions)
        assert_same(ours, theirs, f"step {t}")
        finals += int(ours[-1].get("_final_obs", np.zeros(N, bool)).sum())
    assert finals >= 2
    with pytest.raises(Exception, match="autoreset_mode must be one of"):
        QuadrotorVectorEnv(2, "forest", autoreset_mode=AutoresetMode.DISABLED)
    for threads in (0, numba.config.NUMBA_NUM_THREADS + 1, 1.5):
        with pytest.raises(Exception, match="threads must be an int from 1 to"):
            QuadrotorVectorEnv(2, "forest", threads=threads)


def test_stable_baselines3_steps_the_batch_as_its_own_dummy_vec_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    from training.rl.batched import BatchedVecEnv

    kwargs = {"world": "forest", "max_duration_s": 1.0}
    ours = BatchedVecEnv(N, **kwargs)
    theirs = make_vec_env("mpcgps/Forest-v0", n_envs=N, env_kwargs=kwargs)
    for env in (ours, theirs):
        env.seed(21)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    rng = np.random.default_rng(2)
    dones = 0
    for t in range(STEPS):
        actions = rng.uniform(-1.0, 1.0, (N, 4)).astype(np.float32)
        obs, rewards, done, infos = ours.step(actions)
        obs_b, rewards_b, done_b, infos_b = theirs.step(actions)
        np.testing.assert_array_equal(obs, obs_b, err_msg=f"step {t}")
        np.testing.assert_allclose(rewards, rewards_b, rtol=1e-6)
        np.testing.assert_array_equal(done, done_b)
        for a, b in zip(infos, infos_b, strict=True):
            assert a["crash"] == b["crash"] and a["progress_m"] == b["progress_m"]
            if "terminal_observation" in b:
                np.testing.assert_array_equal(a["terminal_observation"],
                                              b["terminal_observation"])
                assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
        dones += int(done.sum())
    assert dones >= 2
