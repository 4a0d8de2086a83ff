"""Run policies on fixed maps and start poses for the full step budget, recording curves.

Every episode of an evaluation starts on a given map (``map_index``) from the start pose that
(map, ``start_seed``) determines, and runs exactly ``steps`` steps: the env must not terminate
early (``SimParams(coverage_threshold=None)``) so that curves of different policies compare.
Actions are greedy (``ExplorationType.DETERMINISTIC``).
"""

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp
from tqdm import tqdm

from explore.contract import (
    BELIEF_KEY,
    COLLIDED_KEY,
    COVERAGE_KEY,
)
from explore.envs.grid_explorer import GridExplorerEnv
from explore.sim.frontier import frontier_mask


@dataclass
class EpisodeCurves:
    """Per-episode curves of one evaluation, ``E`` episodes, ``T`` steps.

    Attributes:
        coverage: ``[E, T + 1]`` float32 coverage after each step (index 0: after reset).
        area_m2: ``[E, T + 1]`` float32 cumulative newly known area (m^2, free and occupied).
        collisions: ``[E, T]`` bool, the step's forward move was blocked (float32, the share
            of the starts, for a mean over starts: :meth:`mean`).
        map_index: ``[E]`` int64.
        frames: RGB pictures ``[h, w, 3]`` uint8 of the recorded episode after reset and after
            each step (empty when none was recorded).
    """

    coverage: torch.Tensor
    area_m2: torch.Tensor
    collisions: torch.Tensor
    map_index: torch.Tensor
    frames: list[np.ndarray] = field(default_factory=list)

    @staticmethod
    def mean(parts: list["EpisodeCurves"]) -> "EpisodeCurves":
        """Per-episode means of evaluations of the same maps from different start poses:
        coverage, area and the share of them whose step collided (float32); the frames of the
        first. One part is returned as it is."""
        if len(parts) == 1:
            return parts[0]
        return EpisodeCurves(
            coverage=torch.stack([p.coverage for p in parts]).mean(0),
            area_m2=torch.stack([p.area_m2 for p in parts]).mean(0),
            collisions=torch.stack([p.collisions.to(torch.float32) for p in parts]).mean(0),
            map_index=parts[0].map_index,
            frames=parts[0].frames,
        )

    @staticmethod
    def cat(parts: list["EpisodeCurves"]) -> "EpisodeCurves":
        """Episodes of several runs, in order (frames of all runs, in order)."""
        return EpisodeCurves(
            coverage=torch.cat([p.coverage for p in parts]),
            area_m2=torch.cat([p.area_m2 for p in parts]),
            collisions=torch.cat([p.collisions for p in parts]),
            map_index=torch.cat([p.map_index for p in parts]),
            frames=[f for p in parts for f in p.frames],
        )


def _frame(env: EnvBase, td: TensorDict, row: int) -> np.ndarray:
    base = env.base_env if isinstance(env, TransformedEnv) else env
    frontier = frontier_mask(td[BELIEF_KEY][row]) if BELIEF_KEY in td.keys() else None
    return base.render(row, frontier=frontier)


@torch.no_grad()
def run_episodes(
    policy: TensorDictModuleBase,
    env: EnvBase,
    map_index: torch.Tensor,
    start_seed: int,
    steps: int,
    record_row: int | None = None,
    progress: tqdm | None = None,
) -> EpisodeCurves:
    """Run ``policy`` greedily in ``env`` (batch ``B``) on the ``B`` given maps.

    A policy with a ``reset(mask)`` method (the baselines) is reset before the episodes.

    Args:
        map_index: ``[B]`` int64 maps, one per env row.
        start_seed: seed of every row's start pose.
        steps: episode length; the env must not end episodes before (no early termination).
        record_row: env row whose episode is drawn into ``frames`` (with its frontier cells when
            the env outputs ``belief``), or None.
        progress: a tqdm bar advanced by one per step.

    ``area_m2`` sums the env's reward, so evaluate on an env without reward shaping.
    """
    num = env.batch_size[0]
    if map_index.shape != (num,):
        raise ValueError(f"map_index must have shape ({num},), got {tuple(map_index.shape)}")
    base = env
    while not isinstance(base, GridExplorerEnv):  # through TransformedEnv and the like
        base = base.base_env
    base.request_starts(map_index, torch.full((num,), start_seed))
    td = env.reset()
    if callable(getattr(policy, "reset", None)):
        policy.reset()
    coverage = [td[COVERAGE_KEY].reshape(num)]
    area = [torch.zeros(num, device=env.device)]
    collisions = []
    frames = [] if record_row is None else [_frame(env, td, record_row)]
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for step in range(steps):
            td = env.step(policy(td))
            nxt = td["next"]
            if step < steps - 1 and nxt["done"].any():
                raise RuntimeError("an episode ended before the step budget: disable termination")
            coverage.append(nxt[COVERAGE_KEY].reshape(num))
            area.append(area[-1] + nxt["reward"].reshape(num))
            collisions.append(nxt[COLLIDED_KEY].reshape(num))
            if record_row is not None:
                frames.append(_frame(env, nxt, record_row))
            td = step_mdp(td)
            if progress is not None:
                progress.update(1)
    return EpisodeCurves(
        coverage=torch.stack(coverage, 1).cpu(),
        area_m2=torch.stack(area, 1).cpu(),
        collisions=torch.stack(collisions, 1).cpu(),
        map_index=map_index.cpu(),
        frames=frames,
    )


def evaluate(
    make: Callable[[int], tuple[TensorDictModuleBase, EnvBase]],
    map_index: torch.Tensor,
    start_seed: int,
    steps: int,
    batch_size: int,
    record_map: int | None = None,
    desc: str = "eval",
) -> EpisodeCurves:
    """Run one policy on every map of ``map_index`` ``[E]``, ``batch_size`` maps at a time.

    Args:
        make: ``make(num_envs) -> (policy, env)`` with an env of batch ``num_envs`` over the
            map set ``map_index`` points into.
        record_map: position in ``map_index`` of the episode to draw, or None.
        desc: label of the tqdm bar (one tick per batched step).

    Returns:
        the curves of the ``E`` episodes, in the order of ``map_index``.
    """
    chunks = torch.split(map_index, batch_size)
    parts = []
    with tqdm(total=len(chunks) * steps, desc=desc, unit="step") as bar:
        start = 0
        for chunk in chunks:
            policy, env = make(chunk.numel())
            row = None
            if record_map is not None and start <= record_map < start + chunk.numel():
                row = record_map - start
            parts.append(run_episodes(policy, env, chunk, start_seed, steps, row, bar))
            start += chunk.numel()
    return EpisodeCurves.cat(parts)
