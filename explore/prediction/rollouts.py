"""Training pairs from the simulator: beliefs of ``nearest_frontier`` rollouts with random
actions mixed in, each with the true map it was explored on.

Each episode runs :class:`~explore.baselines.NearestFrontierPlanner` on one house from a start
that is a pure function of (house, seed). Every step the row takes a uniformly random action
instead of the planner's with probability ``epsilon``, drawn once per episode uniformly in
``[0, epsilon_max]``, so the beliefs range from a planner's tidy sweeps to ragged random walks.
The belief is captured after ``captures_per_episode`` distinct step counts drawn uniformly in
``[min_step, max_step]``. Everything is a pure function of the maps, the settings and the seed.
"""

from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from tensordict import TensorDictBase

from explore.baselines import make_baseline
from explore.contract import NUM_ACTIONS
from explore.envs import GridExplorerEnv
from explore.maps import MapSet
from explore.sim import SimParams


@dataclass
class RolloutSettings:
    """How the beliefs of the training pairs are made (module docstring).

    Attributes:
        episodes_per_house: episodes run on each house (each from its own start).
        captures_per_episode: beliefs kept per episode, at distinct steps.
        min_step, max_step: the range of the capture steps (env steps after the reset).
        epsilon_max: each episode's probability of a random action is uniform in
            ``[0, epsilon_max]``.
        batch_size: episodes run side by side (env rows).
    """

    episodes_per_house: int = 1
    captures_per_episode: int = 4
    min_step: int = 10
    max_step: int = 200
    epsilon_max: float = 0.3
    batch_size: int = 32

    def __post_init__(self) -> None:
        for name in ("episodes_per_house", "captures_per_episode", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"RolloutSettings.{name} must be >= 1, got {getattr(self, name)}")
        if not 1 <= self.min_step <= self.max_step:
            raise ValueError(
                f"RolloutSettings.min_step and max_step must satisfy 1 <= min_step <= max_step, "
                f"got {self.min_step}, {self.max_step}"
            )
        if self.captures_per_episode > self.max_step - self.min_step + 1:
            raise ValueError(
                f"RolloutSettings.captures_per_episode={self.captures_per_episode} exceeds the "
                f"{self.max_step - self.min_step + 1} steps in [min_step, max_step]"
            )
        if not 0.0 <= self.epsilon_max <= 1.0:
            raise ValueError(
                f"RolloutSettings.epsilon_max must be in [0, 1], got {self.epsilon_max}"
            )


class Pairs(NamedTuple):
    """Captured beliefs and their true maps, ``K`` of them, over the MapSet's canvas.

    Attributes:
        belief: ``[K, H, W]`` uint8 beliefs.
        world: ``[K, H, W]`` uint8 true maps (``FREE`` / ``OCCUPIED``).
        map_index: ``[K]`` int64, which map of the MapSet.
        step: ``[K]`` int64, env steps taken before the capture.
    """

    belief: torch.Tensor
    world: torch.Tensor
    map_index: torch.Tensor
    step: torch.Tensor


def num_batches(maps: MapSet, settings: RolloutSettings) -> int:
    """How many batches :func:`rollout_pairs` yields for ``maps``."""
    episodes = len(maps) * settings.episodes_per_house
    return -(-episodes // settings.batch_size)


def _batch_seed(seed: int, batch: int) -> int:
    """The generator seed of batch ``batch`` of a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, batch]).generate_state(1, np.uint64)[0] >> 1)


def _episode_plan(
    batch: int, maps: MapSet, settings: RolloutSettings, seed: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Batch ``batch``'s episodes: map indices, start seeds, epsilons ``[B]``, capture steps
    ``[B, K]`` and which rows are real episodes ``[B]`` (the last batch wraps round)."""
    size = settings.batch_size
    generator = torch.Generator().manual_seed(_batch_seed(seed, batch))
    episode = batch * size + torch.arange(size)
    valid = episode < len(maps) * settings.episodes_per_house
    map_index = episode % len(maps)
    start_seed = torch.randint(2**31 - 1, (size,), generator=generator)
    epsilon = torch.rand(size, generator=generator) * settings.epsilon_max
    span = settings.max_step - settings.min_step + 1
    order = torch.rand(size, span, generator=generator).argsort(dim=1)
    steps = order[:, : settings.captures_per_episode] + settings.min_step
    return map_index, start_seed, epsilon, steps, valid


def _act(
    planner, td: TensorDictBase, epsilon: torch.Tensor, generator: torch.Generator
) -> TensorDictBase:
    """The planner's actions, each replaced by a random one with its row's ``epsilon``."""
    td = planner(td)
    size = epsilon.shape[0]
    explore = torch.rand(size, generator=generator) < epsilon
    random_action = torch.randint(NUM_ACTIONS, (size,), generator=generator)
    td.set("action", torch.where(explore, random_action, td.get("action")))
    return td


def rollout_pairs(
    maps: MapSet, params: SimParams, settings: RolloutSettings, seed: int, first_batch: int = 0
) -> Iterator[Pairs]:
    """Run the episodes of ``maps`` (each map ``episodes_per_house`` times, in order) batch by
    batch from ``first_batch`` and yield each batch's captured :class:`Pairs`.

    ``params.coverage_threshold`` is ignored: episodes run to their last capture step.
    """
    params = SimParams(**{**params.__dict__, "coverage_threshold": None})
    env = GridExplorerEnv(maps, batch_size=settings.batch_size, params=params, seed=seed)
    planner = make_baseline("nearest_frontier", params)
    for batch in range(first_batch, num_batches(maps, settings)):
        map_index, start_seed, epsilon, steps, valid = _episode_plan(batch, maps, settings, seed)
        generator = torch.Generator().manual_seed(int(start_seed[0]))
        env.request_starts(map_index, start_seed)
        td = env.reset()
        planner.reset()
        world = env.world().clone()
        captured = []
        for step in range(1, int(steps.max()) + 1):
            td = env.step(_act(planner, td, epsilon, generator))["next"]
            rows = ((steps == step).any(1) & valid).nonzero().squeeze(1)
            if rows.numel():
                belief = td.get("belief")[rows].clone()
                captured.append((belief, rows, torch.full_like(rows, step)))
        belief, rows, step = (torch.cat(parts) for parts in zip(*captured, strict=True))
        yield Pairs(belief, world[rows], map_index[rows], step)
