"""Stable-Baselines3 on the gymnasium vector env: the VecEnv adapter keeps SB3's conventions, and
PPO with ``CnnPolicy`` learns to explore better than random actions on the same maps and starts."""

import gymnasium
import numpy as np
import pytest
import torch
from torch import nn

from explore import GYM_ENV_ID
from explore.maps import procedural_mapset

pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, NatureCNN  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv  # noqa: E402

from explore.envs.sb3 import SB3VecEnv  # noqa: E402

MAPS = procedural_mapset(16, seed=0, side_m=(6.0, 10.0))


def make_vec(num_envs: int, max_episode_steps: int) -> gymnasium.vector.VectorEnv:
    return gymnasium.make_vec(
        GYM_ENV_ID,
        num_envs,
        vectorization_mode="vector_entry_point",
        maps=MAPS,
        max_episode_steps=max_episode_steps,
    )


def test_adapter_hands_sb3_the_final_observation_and_the_truncation_flag():
    vector = make_vec(3, max_episode_steps=4)
    env = SB3VecEnv(vector)
    assert isinstance(env, VecEnv) and env.observation_space == vector.single_observation_space
    env.seed(3)
    first = env.reset()
    np.testing.assert_array_equal(first, vector.reset(seed=3)[0])  # seeds reach the rows
    env.seed(3)
    env.reset()
    for _ in range(4):
        obs, rewards, dones, infos = env.step(np.array([0, 1, 2]))
        assert rewards.dtype == np.float32 and len(infos) == 3
        assert all("coverage" in info for info in infos)
    assert dones.all()  # the fourth step truncates every row, which starts afresh at once
    for row, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"] in vector.single_observation_space
        assert not np.array_equal(info["terminal_observation"], obs[row])


def test_cnn_policy_takes_the_observation_as_an_image_and_trains_on_it():
    model = PPO(
        "CnnPolicy",
        SB3VecEnv(make_vec(2, max_episode_steps=4)),
        n_steps=4,
        batch_size=8,
        n_epochs=1,
        policy_kwargs={"normalize_images": False},
        device="cpu",
    )
    assert isinstance(model.policy.features_extractor, NatureCNN)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(8)
    after = model.policy.parameters()
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))


def test_adapter_refuses_a_vector_env_that_autoresets_on_the_next_step():
    sync = gymnasium.make_vec(GYM_ENV_ID, 2, vectorization_mode="sync", maps=MAPS)
    with pytest.raises(ValueError, match="same-step autoreset"):
        SB3VecEnv(sync)


def episode_returns(policy, num_envs: int, steps: int, seed: int) -> np.ndarray:
    """Area explored (m^2) in the first episode of each row, the rows' starts fixed by
    ``seed``; ``policy(obs) -> actions``."""
    envs = make_vec(num_envs, steps)
    obs, _ = envs.reset(seed=seed)
    total, running = np.zeros(num_envs), np.ones(num_envs, dtype=bool)
    while running.any():
        obs, reward, terminated, truncated, _ = envs.step(policy(obs))
        total += reward * running
        running &= ~(terminated | truncated)
    return total


class SmallCNN(BaseFeaturesExtractor):
    """Two conv layers and a linear one, a fifth of the cost of SB3's default ``NatureCNN``
    on these ``[5, 64, 64]`` observations."""

    def __init__(self, observation_space: gymnasium.spaces.Box, features_dim: int = 128) -> None:
        super().__init__(observation_space, features_dim)
        channels = observation_space.shape[0]
        self.net = nn.Sequential(
            nn.Conv2d(channels, 16, kernel_size=4, stride=4),  # 16 x 16
            nn.ReLU(),
            nn.Conv2d(16, 32, kernel_size=4, stride=2),  # 7 x 7
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(32 * 7 * 7, features_dim),
            nn.ReLU(),
        )

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.net(observations)


@pytest.mark.slow
def test_ppo_cnn_policy_explores_more_than_random_actions():
    """4,096 steps of PPO, then the first 50-step episode of 256 rows on the training maps:
    the learned (sampled) actions against uniform random ones from the same starts."""
    steps, rows = 50, 256
    model = PPO(
        "CnnPolicy",
        SB3VecEnv(make_vec(16, steps)),
        n_steps=64,
        batch_size=256,
        n_epochs=10,
        learning_rate=1e-3,
        ent_coef=0.01,
        policy_kwargs={"normalize_images": False, "features_extractor_class": SmallCNN},
        seed=0,
        device="cpu",
    )
    model.learn(4096)
    random_actions = np.random.default_rng(0)
    learned = episode_returns(
        lambda o: model.predict(o, deterministic=False)[0], rows, steps, seed=10_000
    )
    uniform = episode_returns(
        lambda o: random_actions.integers(3, size=len(o)), rows, steps, seed=10_000
    )
    gain = learned - uniform  # paired: the same maps and starts
    standard_error = gain.std(ddof=1) / np.sqrt(rows)
    # four standard errors: a chance of about 3e-5 that a policy no better than random passes
    assert gain.mean() > 4 * standard_error, (learned.mean(), uniform.mean(), standard_error)
