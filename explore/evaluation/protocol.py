"""Run policies on fixed maps and start poses for the full step budget, recording curves.

Every episode of an evaluation starts on a given map (``map_index``) from the start pose that
(map, ``start_seed``) determines, and runs exactly ``steps`` steps: the env must not terminate
early (``SimParams(coverage_threshold=None)``) so that curves of different policies compare.
"""

from dataclasses import dataclass

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from explore.contract import COLLIDED_KEY, COVERAGE_KEY, MAP_INDEX_KEY, START_SEED_KEY


@dataclass
class EpisodeCurves:
    """Per-episode curves of one evaluation, ``E`` episodes, ``T`` steps.

    Attributes:
        coverage: ``[E, T + 1]`` float32 coverage after each step (index 0: after reset).
        area_m2: ``[E, T + 1]`` float32 cumulative newly known area (m^2).
        collisions: ``[E, T]`` bool, the step's forward move was blocked.
        map_index: ``[E]`` int64.
    """

    coverage: torch.Tensor
    area_m2: torch.Tensor
    collisions: torch.Tensor
    map_index: torch.Tensor


@torch.no_grad()
def run_episodes(
    policy: TensorDictModuleBase,
    env: EnvBase,
    map_index: torch.Tensor,
    start_seed: int,
    steps: int,
) -> EpisodeCurves:
    """Run ``policy`` greedily in ``env`` (batch ``B``) on the ``B`` given maps.

    Args:
        map_index: ``[B]`` int64 maps, one per env row.
        start_seed: seed of every row's start pose.
        steps: episode length; the env must not end episodes before (no early termination).

    ``area_m2`` sums the env's reward, so evaluate on an env without reward shaping.
    """
    num = env.batch_size[0]
    if map_index.shape != (num,):
        raise ValueError(f"map_index must have shape ({num},), got {tuple(map_index.shape)}")
    reset = TensorDict(
        {
            MAP_INDEX_KEY: map_index.reshape(num, 1).to(env.device),
            START_SEED_KEY: torch.full((num, 1), start_seed, device=env.device),
        },
        batch_size=[num],
    )
    td = env.reset(reset)
    coverage = [td[COVERAGE_KEY].reshape(num)]
    area = [torch.zeros(num, device=env.device)]
    collisions = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for step in range(steps):
            td = env.step(policy(td))
            nxt = td["next"]
            if step < steps - 1 and nxt["done"].any():
                raise RuntimeError("an episode ended before the step budget: disable termination")
            coverage.append(nxt[COVERAGE_KEY].reshape(num))
            area.append(area[-1] + nxt["reward"].reshape(num))
            collisions.append(nxt[COLLIDED_KEY].reshape(num))
            td = step_mdp(td)
    return EpisodeCurves(
        coverage=torch.stack(coverage, 1).cpu(),
        area_m2=torch.stack(area, 1).cpu(),
        collisions=torch.stack(collisions, 1).cpu(),
        map_index=map_index.cpu(),
    )
