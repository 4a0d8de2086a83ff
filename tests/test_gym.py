"""The gymnasium env: registered, passes gymnasium's checker, observes the reference paper's
images, steps the same simulator."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from explore import GYM_ENV_ID
from explore.envs.gym import GridExplorerGymEnv
from explore.maps import procedural_mapset
from explore.sim.params import SimParams


@pytest.fixture(scope="module")
def small_maps():
    return procedural_mapset(4, seed=0)


def test_registered_env_passes_gymnasium_checker():
    env = gymnasium.make(GYM_ENV_ID)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == 200


def test_observation_is_the_training_envs_frames_and_global_map(small_maps):
    env = GridExplorerGymEnv(small_maps, with_belief=True)
    obs, info = env.reset(seed=3)
    assert obs.shape == (5, 64, 64) and obs.dtype == np.uint8 and obs in env.observation_space
    # at reset every frame of the stack is the first crop of the belief
    assert all(np.array_equal(obs[i], obs[3]) for i in range(3))
    # oldest first: after a step the previous newest crop is the second newest
    after, *_ = env.step(1)
    np.testing.assert_array_equal(after[2], obs[3])
    assert not np.array_equal(after[3], obs[3])  # a turn rotates the egocentric crop
    assert set(np.unique(after[:4])) <= {0, 1, 2} and after[4].max() <= 5


def test_episode_truncates_at_max_episode_steps(small_maps):
    env = gymnasium.make(GYM_ENV_ID, maps=small_maps, max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(1)[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_same_seed_gives_the_same_episode(small_maps):
    env = GridExplorerGymEnv(small_maps)
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=7)
        trace = [obs.ravel(), [info["map_index"]]]
        for action in [0, 1, 0, 2, 0]:
            obs, reward, *_ = env.step(action)
            trace += [obs.ravel(), [reward]]
        runs.append(np.concatenate(trace))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_reward_is_newly_known_area_of_the_belief(small_maps):
    env = GridExplorerGymEnv(small_maps, with_belief=True)
    _, info = env.reset(seed=1)
    cell_area = SimParams().cell_area_m2
    for action in [0, 0, 1, 0]:
        before = np.count_nonzero(info["belief"])
        _, reward, _, _, info = env.step(action)
        assert reward == pytest.approx((np.count_nonzero(info["belief"]) - before) * cell_area)


def test_invalid_action_is_refused(small_maps):
    env = GridExplorerGymEnv(small_maps)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(3)


def test_render_gives_an_rgb_image(small_maps):
    env = GridExplorerGymEnv(small_maps, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
