"""GridExplorerEnv.advance: a step of some rows only, the others left exactly as they were."""

import pytest
import torch
from tensordict import TensorDict
from test_env import choose, random_actions

from explore.envs import GridExplorerEnv
from explore.maps import MapSet, procedural_mapset

KEYS = ("belief", "pose", "local_map", "coverage", "collided", "action_mask", "terminated")


@pytest.fixture(scope="module")
def maps() -> MapSet:
    return procedural_mapset(4, seed=5)


def subsets(batch: int, steps: int, seed: int) -> torch.Tensor:
    """``[steps, batch]`` bool: which rows each step advances (about half, at random)."""
    return torch.rand(steps, batch, generator=torch.Generator().manual_seed(seed)) < 0.5


@pytest.mark.parametrize("kernel", ["numba", "torch"])
def test_advancing_a_subset_equals_stepping_those_rows_alone(maps: MapSet, kernel: str) -> None:
    batch, steps = 4, 12
    env = GridExplorerEnv(maps, batch_size=batch, seed=0, kernel=kernel)
    alone = [GridExplorerEnv(maps, batch_size=1, seed=0, kernel=kernel) for _ in range(batch)]
    env.reset(choose(env, [0, 1, 2, 3], [7, 8, 9, 10]))
    latest = [e.reset(choose(e, [b], [7 + b])) for b, e in enumerate(alone)]
    actions, chosen = random_actions(batch, steps, seed=3), subsets(batch, steps, seed=4)
    for t in range(steps):
        out = env.advance(actions[t], chosen[t].nonzero().reshape(-1))
        for b, single in enumerate(alone):
            if chosen[t, b]:
                td = TensorDict({"action": actions[t, b : b + 1]}, batch_size=[1])
                latest[b] = single.step(td)["next"]
                assert torch.equal(out["reward"][b], latest[b]["reward"][0])
            else:
                assert out["reward"][b].item() == 0.0
            for key in KEYS:
                assert torch.equal(out[key][b], latest[b][key][0]), (t, b, key)


def test_the_fused_and_torch_kernels_advance_alike(maps: MapSet) -> None:
    batch, steps = 3, 10
    envs = [GridExplorerEnv(maps, batch_size=batch, seed=0, kernel=k) for k in ("numba", "torch")]
    for env in envs:
        env.reset(choose(env, [0, 2, 3], [1, 2, 3]))
    actions, chosen = random_actions(batch, steps, seed=5), subsets(batch, steps, seed=6)
    for t in range(steps):
        rows = chosen[t].nonzero().reshape(-1)
        fused, reference = (env.advance(actions[t], rows) for env in envs)
        for key in (*KEYS, "reward"):
            assert torch.equal(fused[key], reference[key]), (t, key)


def test_advance_refuses_repeated_or_outside_rows(maps: MapSet) -> None:
    env = GridExplorerEnv(maps, batch_size=2, seed=0)
    env.reset()
    with pytest.raises(ValueError, match="distinct"):
        env.advance(torch.zeros(2, dtype=torch.int64), torch.tensor([1, 1]))
    with pytest.raises(IndexError, match="rows must be in"):
        env.advance(torch.zeros(2, dtype=torch.int64), torch.tensor([2]))
    with pytest.raises(ValueError, match="action must have shape"):
        env.advance(torch.zeros(3, dtype=torch.int64), torch.tensor([0]))
