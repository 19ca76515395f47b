"""The batched environment (training/envs/vector.py; docs/design.md §9): the same episodes,
step for step, as Gymnasium's SyncVectorEnv of the single environments with the same seeds,
through crashes, time-outs and NEXT_STEP autoresets."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.vector import AutoresetMode  # noqa: E402

import training.envs  # noqa: E402, F401
from training.envs.vector import QuadrotorVectorEnv  # noqa: E402

N = 3
STEPS = 60


def both(observation: str):
    """The batched env and SyncVectorEnv of single envs, Forest, 1 s episodes."""
    kwargs = {"num_envs": N, "observation": observation, "max_duration_s": 1.0}
    return (gymnasium.make_vec("mpcgps/Forest-v0", vectorization_mode="vector_entry_point",
                               **kwargs),
            gymnasium.make_vec("mpcgps/Forest-v0", vectorization_mode="sync", **kwargs))


def assert_same(ours, theirs, what: str):
    for a, b, name in zip(ours[:-1], theirs[:-1], ("obs", "reward", "terminated", "truncated"),
                          strict=False):
        assert np.asarray(a).dtype == np.asarray(b).dtype, f"{what}: {name} dtype"
        np.testing.assert_array_equal(a, b, err_msg=f"{what}: {name}")
    ours_info, theirs_info = ours[-1], theirs[-1]
    assert set(ours_info) == set(theirs_info), what
    for key, value in theirs_info.items():
        assert ours_info[key].dtype == value.dtype, f"{what}: info {key} dtype"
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
