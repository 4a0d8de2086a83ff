"""The gymnasium vector env: made by ``make_vec``, step for step what gymnasium's own
``SyncVectorEnv`` makes of the single env, gymnasium's seeding, and the SB3 adapter."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.utils.passive_env_checker import check_obs, check_space
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import batch_space

from explore import GYM_ENV_ID
from explore.envs.gym_vector import GridExplorerVectorEnv
from explore.maps import procedural_mapset
from explore.sim.params import SimParams

MAPS = procedural_mapset(4, seed=0, side_m=(6.0, 10.0))


def make_vec(num_envs: int, mode: str = "vector_entry_point", **kwargs) -> VectorEnv:
    if mode == "sync":
        kwargs["vector_kwargs"] = {"autoreset_mode": AutoresetMode.SAME_STEP}
    return gymnasium.make_vec(GYM_ENV_ID, num_envs, vectorization_mode=mode, maps=MAPS, **kwargs)


def test_make_vec_gives_the_batched_vector_env_with_the_single_envs_spaces():
    envs = make_vec(3)
    assert isinstance(envs, GridExplorerVectorEnv) and isinstance(envs, VectorEnv)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    single = gymnasium.make(GYM_ENV_ID, maps=MAPS)
    assert envs.single_observation_space == single.observation_space
    assert envs.observation_space == batch_space(envs.single_observation_space, 3)
    assert envs.action_space == batch_space(single.action_space, 3)
    space = envs.single_observation_space
    check_space(
        space, "observation", gymnasium.utils.passive_env_checker._check_box_observation_space
    )
    # the paper's observation: 4 belief frames (0-2) and the global map (0-5), channel first
    assert space.shape == (5, 64, 64) and space.dtype == np.uint8
    assert space.high[:, 0, 0].tolist() == [2, 2, 2, 2, 5] and (space.low == 0).all()


@pytest.mark.parametrize("with_belief", [False, True])
def test_vector_env_steps_as_gymnasiums_sync_vector_env_of_the_single_env(with_belief):
    """Same seeds, same actions: observations, rewards, flags and infos (final observations
    and infos of autoreset rows included) equal those of gymnasium's reference vectoriser in
    its same-step mode, through truncations and terminations."""
    kwargs = dict(
        max_episode_steps=9, with_belief=with_belief, params=SimParams(coverage_threshold=0.2)
    )
    ours, reference = make_vec(3, **kwargs), make_vec(3, "sync", **kwargs)
    assert data_equivalence(ours.reset(seed=11), reference.reset(seed=11), exact=True)
    actions = np.random.default_rng(0).integers(3, size=(30, 3))
    ended = {"terminated": 0, "truncated": 0}
    for action in actions:
        got, want = ours.step(action), reference.step(action)
        assert data_equivalence(got, want, exact=True)
        ended["terminated"] += got[2].sum()
        ended["truncated"] += (got[3] & ~got[2]).sum()
    assert ended["terminated"] > 0 and ended["truncated"] > 0  # both kinds of autoreset seen


def test_observations_are_valid_and_later_steps_never_overwrite_them():
    envs = make_vec(4, max_episode_steps=5)
    obs, _ = envs.reset(seed=0)
    kept = [(obs, obs.copy())]
    for action in np.random.default_rng(1).integers(3, size=(12, 4)):
        obs, _, terminated, truncated, info = envs.step(action)
        assert obs in envs.observation_space
        for row in np.flatnonzero(terminated | truncated):
            check_obs(info["final_obs"][row], envs.single_observation_space, "step")
            kept.append((info["final_obs"][row], info["final_obs"][row].copy()))
        kept.append((obs, obs.copy()))
    for returned, copy in kept:
        np.testing.assert_array_equal(returned, copy)


def test_seeding_is_gymnasiums_an_int_seeds_row_i_with_seed_plus_i():
    envs = make_vec(3)
    by_int = envs.reset(seed=5)
    by_list = envs.reset(seed=[5, 6, 7])
    assert data_equivalence(by_int, by_list, exact=True)
    single = gymnasium.make(GYM_ENV_ID, maps=MAPS)
    for row, seed in enumerate([5, 6, 7]):
        obs, info = single.reset(seed=seed)
        np.testing.assert_array_equal(obs, by_int[0][row])
        assert info["map_index"] == by_int[1]["map_index"][row]
    again = envs.reset()  # no seed: the next episodes, not a replay
    assert not np.array_equal(again[0], by_int[0])


def test_bad_actions_and_seeds_are_refused_with_one_clear_message():
    envs = make_vec(2)
    with pytest.raises(RuntimeError, match="reset"):
        envs.step([0, 0])
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="2 ints"):
        envs.step([0, 1, 2])
    with pytest.raises(ValueError, match="2 ints"):
        envs.step([0.0, 1.0])
    with pytest.raises(ValueError, match=r"in \[0, 3\)"):
        envs.step([0, 3])
    with pytest.raises(ValueError, match="2 seeds"):
        envs.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="options"):
        envs.reset(options={"reset_mask": [True, False]})


def test_render_gives_one_rgb_image_per_row():
    envs = GridExplorerVectorEnv(2, maps=MAPS, render_mode="rgb_array")
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2
    assert all(f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3 for f in frames)


def test_vector_env_and_sync_vector_env_expose_the_same_info_keys():
    envs = make_vec(2)
    _, info = envs.reset(seed=0)
    assert set(info) == {
        "coverage",
        "_coverage",
        "map_index",
        "_map_index",
        "collided",
        "_collided",
    }
    assert isinstance(make_vec(2, "sync"), SyncVectorEnv)
