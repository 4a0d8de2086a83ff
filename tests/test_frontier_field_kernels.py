"""The frontier field's numba kernels against its torch kernels: identical images, progress
rewards and field states, step by step over real episodes with partial resets, and identical
wavefront distances on grids where the wavefront's stop rule cuts ways short."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from explore.envs import GridExplorerEnv
from explore.maps.procedural import procedural_mapset
from explore.sim.frontier import update_radius_for
from explore.sim.params import SimParams
from explore.sim.planning import wavefront
from explore.transforms import FrontierFieldTransform
from explore.transforms.field_state import FrontierField
from explore.transforms.field_torch import FIELD_CLOSER, FIELD_PATH, distance_at, field_distances

PARAMS = SimParams()
RADIUS = update_radius_for(PARAMS)
KEYS = ("frontier_field", "frontier_progress", "reward")


def twin_envs(num: int, update_radius_cells: int | None, progress_coef: float):
    maps = procedural_mapset(num, seed=7)
    return [
        TransformedEnv(
            GridExplorerEnv(maps, batch_size=num, seed=3),
            FrontierFieldTransform(
                PARAMS,
                update_radius_cells=update_radius_cells,
                progress_coef=progress_coef,
                kernel=kernel,
            ),
        )
        for kernel in ("torch", "numba")
    ]


def assert_same_field(reference: FrontierFieldTransform, fast: FrontierFieldTransform, where):
    for name, x in reference.field_state._asdict().items():
        y = getattr(fast.field_state, name)
        if name != "seen":  # the numba kernels' own record of the beliefs
            assert torch.equal(x, y), f"{where}: {name} differs in {int((x != y).sum())}"


@pytest.mark.parametrize(
    "update_radius_cells, progress_coef, split",
    [(RADIUS, 1.0, False), (RADIUS, 0.0, False), (None, 0.5, False), (RADIUS, 1.0, True)],
)
def test_numba_field_equals_torch_along_episodes_with_partial_resets(
    request, update_radius_cells, progress_coef, split
):
    """Also with the robots split among threads (``split``: ``over_rows``)."""
    if split:
        request.getfixturevalue("rows_in_threads")
    num = 4
    envs = twin_envs(num, update_radius_cells, progress_coef)
    tds = [env.reset() for env in envs]
    generator = torch.Generator().manual_seed(1)
    seen = torch.zeros(5, dtype=torch.bool)  # every field code turns up
    for step in range(70):
        action = torch.randint(0, 3, (num,), generator=generator)
        reset = torch.zeros(num, 1, dtype=torch.bool)
        reset[step % num] = step % 17 == 16  # partial resets of one row, then another
        out = []
        for env, td in zip(envs, tds, strict=True):
            td["action"] = action.clone()
            if bool(reset.any()):
                td["_reset"] = reset.clone()
                out.append(env.reset(td))
            else:
                out.append(env.step(td)["next"])
        tds = out
        for key in KEYS:
            if key in tds[0].keys():
                assert torch.equal(tds[0][key], tds[1][key]), f"step {step}: {key}"
        assert_same_field(envs[0].transform, envs[1].transform, f"step {step}")
        seen[tds[1]["frontier_field"].unique().long()] = True
    assert seen.all()
    if progress_coef > 0:
        assert (tds[1]["frontier_progress"] != 0).any()


def test_numba_forward_on_a_bare_tensordict_equals_torch():
    maps = procedural_mapset(3, seed=2)
    env = GridExplorerEnv(maps, batch_size=3, seed=0)
    td = env.rollout(25, break_when_any_done=False)["next"]  # [3, 25]: a batch of 2 dims
    bare = TensorDict(belief=td["belief"], pose=td["pose"], batch_size=td.batch_size)
    images = [
        FrontierFieldTransform(PARAMS, kernel=kernel)(bare.clone())["frontier_field"]
        for kernel in ("torch", "numba")
    ]
    assert torch.equal(images[0], images[1])
    assert (images[1] == FIELD_PATH).any() and (images[1] == FIELD_CLOSER).any()


def maze_blocks(seed: int, size: int = 24) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random block grids: traversable blocks with walls, a few frontier blocks, and a robot
    pose ``[N, 3]`` on a traversable block (cells, ``block=4``)."""
    generator = torch.Generator().manual_seed(seed)
    traversable = torch.rand(6, size, size, generator=generator) > 0.35
    frontier = torch.rand(6, size, size, generator=generator) > 0.985
    pose = torch.zeros(6, 3)
    for n in range(6):
        free = traversable[n].nonzero()
        pick = free[torch.randint(len(free), (1,), generator=generator)][0]
        pose[n, :2] = pick.float() * 4 + 1.5
    return frontier, traversable, pose


@pytest.mark.parametrize("extra", [0, 1, 4])
@pytest.mark.parametrize("seed", range(4))
def test_numba_wavefront_reproduces_the_torch_sweeps_and_their_stop(seed, extra):
    """The torch wavefront's distances depend on how many sweeps it ran (a way with more
    edges than the sweeps is not seen yet); the numba wavefront gives the same, stop
    included, not the settled shortest ways."""
    frontier, traversable, pose = maze_blocks(seed)
    field = FrontierField(PARAMS, 4, 2, RADIUS, kernel="numba")
    fast = field._with_distances(frontier, traversable, pose, None, None)
    reference = field_distances(frontier, traversable, pose, 4, extra)
    if extra == field._extra:
        assert torch.equal(fast.distance, reference)
        assert torch.equal(fast.robot_distance, distance_at(reference, pose, 4))
    field._extra = extra
    fast = field._with_distances(frontier, traversable, pose, None, None)
    assert torch.equal(fast.distance, reference)
    settled = wavefront(frontier, traversable)
    assert (torch.isfinite(settled) & ~torch.isfinite(fast.distance)).any()  # it stopped


def test_numba_wavefront_keeps_the_longer_ways_of_too_few_sweeps():
    """Where the shortest way to a block has more edges than the sweeps run, the block keeps
    a longer way of fewer edges: both kernels, the same values."""
    longer = 0
    for seed in range(4):
        frontier, traversable, pose = maze_blocks(seed)
        field = FrontierField(PARAMS, 4, 2, RADIUS, kernel="numba")
        fast = field._with_distances(frontier, traversable, pose, None, None).distance
        settled = wavefront(frontier, traversable)
        reached = torch.isfinite(fast)
        longer += int((fast[reached] > settled[reached]).sum())
    assert longer > 0


def test_field_state_holds_the_distances_the_progress_reward_reads():
    """``field_state`` is the field of the last observation: its ``robot_distance`` is the
    way from the last pose over its ``distance`` grid, on either kernel."""
    for env in twin_envs(2, RADIUS, 1.0):
        td = env.rollout(12, break_when_any_done=False)
        state = env.transform.field_state
        pose = td["next", "pose"][:, -1]
        assert state.distance.shape == state.frontier.shape == state.traversable.shape
        assert state.distance.dtype == torch.float32
        assert torch.equal(state.robot_distance, distance_at(state.distance, pose, 4))
        assert torch.isfinite(state.robot_distance).all()


def test_unknown_kernels_raise():
    with pytest.raises(ValueError, match="kernel must be one of"):
        FrontierFieldTransform(PARAMS, kernel="fast")
