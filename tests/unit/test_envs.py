"""The Gymnasium environments (training/envs; docs/design.md §9): registered per world, passing
Gymnasium's and Stable-Baselines3's own checkers, reproducible, rewarding minus the paper's task
cost, ending as the vehicle does, and observing what the onboard link carries."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import training.envs  # noqa: E402
from flightstack.core import messages  # noqa: E402
from flightstack.core.codec import mavlink  # noqa: E402
from flightstack.core.layout import CONTROL_PERIOD_S, OBSERVATION_WITH_RANGE  # noqa: E402
from flightstack.core.observation import observation_from_messages  # noqa: E402
from flightstack.core.registry import WORLDS, WorldSpec, registered  # noqa: E402
from flightstack.core.splits import TEST, TRAINING  # noqa: E402
from groundstation.cost import TaskCost  # noqa: E402
from training.envs.spaces import action_from_rotor_speed, rotor_speed_from_action  # noqa: E402


def make(world: str = "Cylinder", **kwargs):
    return gymnasium.make(f"mpcgps/{world}-v0", **kwargs)


def hover_action(env) -> np.ndarray:
    return action_from_rotor_speed(np.full(4, env.unwrapped.scenario.nominal_params
                                           .hover_speed_rad_s))


def test_every_registered_world_is_an_environment():
    ids = training.envs.ENVIRONMENTS
    assert ids == tuple(training.envs.env_id(w.name) for w in WORLDS)
    assert {"mpcgps/Cylinder-v0", "mpcgps/Hallway-v0", "mpcgps/Forest-v0",
            "mpcgps/WindingHallway-v0", "mpcgps/Empty-v0"} <= set(ids)
    for env_id in ids:
        assert env_id in gymnasium.registry


@pytest.mark.parametrize("env_id", training.envs.ENVIRONMENTS)
def test_gymnasium_and_stable_baselines3_checkers_pass(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make(env_id, render_mode="rgb_array", observation="paper+range").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=False)
        sb3_check_env(env, warn=True)
    assert env.observation_space.shape == (OBSERVATION_WITH_RANGE.size,)
    env.close()


def test_a_toy_world_becomes_an_environment_without_another_file():
    toy = WorldSpec("toy-field", "flightstack.core.worlds:empty_world", "a toy world")
    with registered(toy):
        assert "mpcgps/ToyField-v0" in training.envs.register_environments()
        env = gymnasium.make("mpcgps/ToyField-v0")
        _, info = env.reset(seed=0)
        assert info["world"] == "toy-field"
        env.close()


def fly(env, seed, actions, options=None):
    o, info = env.reset(seed=seed, options=options)
    out = [(o, 0.0, False, False, info)]
    for a in actions:
        step = env.step(a)
        out.append(step)
        if step[2] or step[3]:
            break
    return out


def test_the_same_seed_makes_the_same_episode_and_another_seed_another():
    rng = np.random.default_rng(7)
    actions = [hover_action(make()) + rng.normal(0, 0.02, 4).astype(np.float32)
               for _ in range(40)]
    one, two, other = (fly(make("Forest"), seed, actions) for seed in (11, 11, 12))
    assert len(one) == len(two)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
    assert one[0][4]["world_seed"] != other[0][4]["world_seed"]
    assert one[0][4]["world_seed"] in TRAINING
    assert not np.array_equal(one[1][0], other[1][0])


def test_the_reward_is_minus_the_paper_task_cost_of_each_step():
    env = make("Hallway", sensor_noise=0.0)
    o, info = env.reset(seed=3)
    inner = env.unwrapped
    cost = TaskCost.for_world(inner.episode.world, inner.scenario.nominal_params)
    a = hover_action(env)
    for _ in range(10):
        x = inner._last.state.copy()
        _, reward, terminated, _, info = env.step(a)
        u = rotor_speed_from_action(a)
        assert reward == pytest.approx(-cost.value(np.stack([x, x]), u[None])[0], rel=1e-12)
        assert info["cost"] == -reward and not terminated
    assert info["t_s"] == pytest.approx(10 * CONTROL_PERIOD_S)


def test_a_crash_terminates_with_its_cause_and_the_cost_until_the_cap():
    env = make("Cylinder", max_duration_s=5.0)
    env.reset(seed=0)
    stopped = np.full(4, -1.0, dtype=np.float32)  # every rotor at its least speed: it falls
    t, terminated = 0, False
    while not terminated and t < 100:
        _, reward, terminated, truncated, info = env.step(stopped)
        t += 1
    assert terminated and not truncated
    assert "ground" in info["crash"]
    assert info["cost"] > 1e3 * (100 - t)  # the still vehicle misses v* by 1.5 m/s each step
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(stopped)


def test_an_episode_is_truncated_at_the_cap():
    env = make("Empty", max_duration_s=0.5)
    env.reset(seed=0)
    endings = [env.step(hover_action(env))[2:4] for _ in range(10)]
    assert endings[:9] == [(False, False)] * 9 and endings[9] == (False, True)


def test_the_test_split_flies_the_task_test_world_from_its_start():
    env = make("Cylinder")
    _, info = env.reset(seed=5, options={"split": "test"})
    assert info["world"] == "forest" and info["world_seed"] in TEST
    _, info = env.reset(seed=5, options={"split": "test", "world_seed": 100_007})
    assert info["world_seed"] == 100_007
    with pytest.raises(Exception, match="outside the test range"):
        env.reset(options={"split": "test", "world_seed": 5})
    with pytest.raises(Exception, match="unknown reset option"):
        env.reset(options={"splitt": "test"})


def test_the_training_split_starts_across_the_task_conditions():
    env = make("Cylinder")
    easts = [env.reset(seed=s)[1] and env.unwrapped.episode.start.p_ned_m[1]
             for s in range(40)]
    spread = WORLDS["cylinder"].conditions.spread_m
    assert max(easts) <= spread and min(easts) >= -spread
    assert max(easts) - min(easts) > spread  # drawn across the spread, not one start


def test_the_observation_is_what_the_onboard_link_carries():
    env = make("Forest", observation="paper+range")
    o, _ = env.reset(seed=2)
    a = hover_action(env)
    for _ in range(5):
        o, *_ = env.step(a)
    frame = env.unwrapped._backend.simulation.frame
    r = messages.record(t_s=frame.t_s, ranges_m=frame.ranges_m, v_est_ned_m_s=frame.v_ned_m_s,
                        q_est_wxyz=frame.q_est_wxyz, gyro_frd_rad_s=frame.gyro_frd_rad_s,
                        range_down_m=frame.range_down_m)
    link = mavlink.MAVLink(None)
    decoded = {name: link.decode(bytearray(messages.build(name, r).pack(link)))
               for name in ("OBSTACLE_DISTANCE", "VISION_SPEED_ESTIMATE", "ATTITUDE_QUATERNION",
                            "DISTANCE_SENSOR")}
    onboard = observation_from_messages(decoded["OBSTACLE_DISTANCE"],
                                        decoded["VISION_SPEED_ESTIMATE"],
                                        decoded["ATTITUDE_QUATERNION"],
                                        decoded["DISTANCE_SENSOR"])
    np.testing.assert_array_equal(o, onboard.astype(np.float32))


def test_actions_map_onto_the_motor_command_range():
    assert rotor_speed_from_action([-1, 0, 1, 2]).tolist() == [100.0, 600.0, 1100.0, 1100.0]
    w = np.array([123.0, 456.0, 789.0, 1011.0])
    np.testing.assert_allclose(rotor_speed_from_action(action_from_rotor_speed(w)), w,
                               rtol=1e-6)
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([math.nan, 0, 0, 0], dtype=np.float32))


def test_render_draws_the_vehicle_from_above_and_the_side():
    env = make("Forest", render_mode="rgb_array")
    env.reset(seed=1)
    env.step(hover_action(env))
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 20


def test_bad_keywords_are_one_line_errors():
    for kwargs, words in (({"backend": "gazebo"}, "backend must be one of"),
                          ({"observation": "state"}, "observation must be one of"),
                          ({"model_error": "wind"}, "model error must be one of"),
                          ({"max_duration_s": 0.0}, "max_duration_s"),
                          ({"sensor_noise": -1}, "sensor_noise")):
        with pytest.raises(Exception, match=words) as err:
            make(**kwargs)
        assert "\n" not in str(err.value)


def test_the_readme_and_usage_examples_run_as_written():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    for doc, heading in ((root / "README.md", "## Your own learning algorithm"),
                         (root / "docs" / "usage.md", "## Gymnasium environments")):
        text = doc.read_text()
        section = text[text.index(heading):]
        start = section.index("```python\n") + len("```python\n")
        code = section[start:section.index("\n```", start)]
        scope: dict = {}
        exec(compile(code, str(doc), "exec"), scope)  # noqa: S102 - the project's own docs
        assert scope["observation" if "observation" in scope else "obs"].shape[0] >= 40


def test_record_video_films_an_episode(tmp_path):
    """Gymnasium's RecordVideo makes a video of an episode from the rgb_array frames: one frame
    per step and the reset's, at the environment's control rate."""
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo
    from moviepy import VideoFileClip

    folder = tmp_path / "videos"
    env = RecordVideo(make("Forest", render_mode="rgb_array", max_duration_s=1.0), folder,
                      episode_trigger=lambda episode: True, name_prefix="forest")
    env.reset(seed=3)
    steps, ended = 0, False
    while not ended:
        _, _, terminated, truncated, _ = env.step(hover_action(env))
        steps, ended = steps + 1, terminated or truncated
    frame = env.render()
    env.close()
    (video,) = folder.glob("forest-episode-0.mp4")
    clip = VideoFileClip(str(video))
    try:
        assert clip.fps == pytest.approx(1.0 / CONTROL_PERIOD_S)
        assert clip.size == [frame.shape[1], frame.shape[0]]
        assert clip.duration == pytest.approx((steps + 1) * CONTROL_PERIOD_S, abs=0.06)
        assert len(np.unique(clip.get_frame(clip.duration / 2).reshape(-1, 3), axis=0)) > 20
    finally:
        clip.close()
