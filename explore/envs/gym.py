"""A gymnasium view of one robot, for users of other RL libraries.

``gymnasium.make(explore.GYM_ENV_ID)`` (``"explore/GridExplorer-v0"``, registered by
``import explore``) gives a single-robot env on procedural floor plans with a 200-step time
limit. It steps the reference paper's training env (:func:`explore.pipeline.make_env` with its
default observation, no reward shaping) at batch size 1, so it observes what the Q-network
observes: ``observation [frames + 1, 64, 64]`` uint8, the last ``frames`` egocentric crops of the
belief (values 0-2, oldest first) and the global map (values 0-5), channel-first images.
``info`` carries ``coverage``, ``map_index``, ``collided`` (and ``belief [H, W]`` with
``with_belief=True``).

Seeding is gymnasium's: ``reset(seed=s)`` seeds :attr:`np_random`, and each episode's map and
start seed are drawn from it (:func:`draw_start`), so an episode is a pure function of the seed
and of how many episodes came before. :class:`~explore.envs.gym_vector.GridExplorerVectorEnv`
runs many of them in one batched simulator.
"""

import dataclasses
import sys
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from explore.config import EnvConfig
from explore.contract import (
    BELIEF_KEY,
    COLLIDED_KEY,
    COVERAGE_KEY,
    MAP_INDEX_KEY,
    NUM_ACTIONS,
    OBSERVATION_KEY,
)
from explore.maps import MapSet, procedural_mapset
from explore.pipeline import make_env, observation_levels
from explore.sim.params import SimParams

#: start seeds are drawn in ``[0, START_SEEDS)``, the range the simulator draws its own from
START_SEEDS = 2**31 - 1


def make_torchrl_env(
    num_envs: int,
    maps: MapSet | None,
    params: SimParams | None,
    with_belief: bool,
    max_episode_steps: int | None,
    device: str = "cpu",
) -> TransformedEnv:
    """The composed TorchRL env behind the gymnasium views: :func:`explore.pipeline.make_env`
    with the default ``env`` settings (4 frames, the global map, no reward shaping) over
    ``maps`` (default: 100 procedural floor plans, seed 0) and ``params`` (default: the
    ``houseexpo`` preset), truncating at ``max_episode_steps`` (None: never)."""
    params = params or SimParams()
    steps = sys.maxsize if max_episode_steps is None else max_episode_steps
    if steps < 1:
        raise ValueError(f"max_episode_steps must be >= 1 or None, got {max_episode_steps}")
    if maps is None:
        maps = procedural_mapset(
            100, seed=0, cells_per_m=params.cells_per_m, robot_radius_m=params.robot_radius_m
        )
    cfg = OmegaConf.merge(
        OmegaConf.structured(EnvConfig),
        {"sim": dataclasses.asdict(params), "max_steps": steps, "device": device},
    )
    return make_env(cfg, maps, seed=0, num_envs=num_envs, keep_belief=with_belief)


def image_space(env: TransformedEnv) -> spaces.Box:
    """The gymnasium space of one row's ``observation``: ``[C, 64, 64]`` uint8 with each
    channel's true bounds (``[0, 2]`` for a belief frame, ``[0, 5]`` for the global map)."""
    high = np.asarray(observation_levels(env), dtype=np.uint8) - 1
    shape = tuple(env.observation_spec[OBSERVATION_KEY].shape[1:])
    return spaces.Box(0, np.broadcast_to(high[:, None, None], shape).copy(), dtype=np.uint8)


#: the scalar ``info`` entries of each step and their types
INFO_TYPES = {COVERAGE_KEY: float, MAP_INDEX_KEY: int, COLLIDED_KEY: bool}


def draw_start(rng: np.random.Generator, num_maps: int) -> tuple[int, int]:
    """The ``(map index, start seed)`` of one episode, drawn from ``rng``."""
    return int(rng.integers(num_maps)), int(rng.integers(START_SEEDS))


def check_action(action: Any) -> int:
    """``action`` as an int; raises ValueError unless it is one of the ``NUM_ACTIONS``."""
    if not (np.ndim(action) == 0 and np.issubdtype(np.asarray(action).dtype, np.integer)):
        raise ValueError(f"action must be an int in [0, {NUM_ACTIONS}), got {action!r}")
    if not 0 <= int(action) < NUM_ACTIONS:
        raise ValueError(f"action must be in [0, {NUM_ACTIONS}), got {action!r}")
    return int(action)


class GridExplorerGymEnv(gymnasium.Env):
    """One robot of the reference paper's training env behind the gymnasium API.

    Args:
        maps: maps to draw episodes from (default: 100 procedural floor plans, seed 0).
        params: simulator parameters (default: the ``houseexpo`` preset).
        with_belief: also return the full ``belief [H, W]`` uint8 in ``info``.
        render_mode: ``"rgb_array"`` or None.
        max_episode_steps: truncate episodes at this many steps (None: never;
            ``gymnasium.make`` adds its own ``TimeLimit`` of 200 steps).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        maps: MapSet | None = None,
        params: SimParams | None = None,
        with_belief: bool = False,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._env = make_torchrl_env(1, maps, params, with_belief, max_episode_steps)
        self._with_belief = with_belief
        self.observation_space = image_space(self._env)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._td: TensorDictBase | None = None

    def _observe(self) -> tuple[np.ndarray, dict[str, Any]]:
        """This step's ``(observation, info)``."""
        td = self._td
        info = {key: kind(td[key].item()) for key, kind in INFO_TYPES.items()}
        if self._with_belief:
            info[BELIEF_KEY] = td[BELIEF_KEY][0].cpu().numpy().copy()
        return td[OBSERVATION_KEY][0].cpu().numpy(), info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode on a map and start drawn from :attr:`np_random` (``seed`` reseeds
        it). No ``options`` are taken."""
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        start_map, start_seed = draw_start(self.np_random, len(self._env.base_env.maps))
        self._env.base_env.request_starts(torch.tensor([start_map]), torch.tensor([start_seed]))
        self._td = self._env.reset()
        return self._observe()

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One move (0 forward, 1 turn left, 2 turn right); reward: newly known area, m^2."""
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        self._td["action"] = torch.tensor([check_action(action)])
        self._td = self._env.step(self._td)["next"]
        td = self._td
        observation, info = self._observe()
        return (
            observation,
            float(td["reward"]),
            bool(td["terminated"]),
            bool(td["truncated"]),
            info,
        )

    def render(self) -> np.ndarray | None:
        return self._env.base_env.render(0) if self.render_mode == "rgb_array" else None
