"""The numba kernels of the global map and the APF reward against the torch code: the same
outputs, bit for bit (explore.sim.word_window_numba, explore.transforms.global_map_numba,
explore.transforms.frontier_tracker_numba and explore.transforms.apf_numba through the classes
that call them).

Rollouts run two composed envs with the same maps, seed and actions, one with
``kernel="torch"`` (the reference) and one with ``kernel="numba"``, and compare every tensordict
they return and the transforms' state.
"""

import threading

import pytest
import torch
from tensordict import TensorDict
from test_env import random_actions
from torchrl.envs import Compose, TransformedEnv

from explore.contract import FREE, OCCUPIED, UNKNOWN
from explore.envs import GridExplorerEnv
from explore.maps import MapSet
from explore.maps.procedural import generate_floor_plan, procedural_mapset
from explore.sim import kernels
from explore.sim.clusters import full_block_stats
from explore.sim.frontier import frontier_mask, update_radius_for
from explore.sim.kernels import numba_serves, over_rows
from explore.sim.params import SimParams
from explore.sim.word_window import (
    WordWindowCache,
    _numba_word_window,
    _torch_word_window,
)
from explore.transforms import (
    APFRewardTransform,
    GlobalMapTransform,
    frontier_tracker_numba,
    global_map_numba,
)
from explore.transforms.apf import nearest_obstacle_dist2
from explore.transforms.frontier_tracker import FrontierTracker

PARAMS = SimParams()
RADIUS = update_radius_for(PARAMS)
KERNELS = {
    "refresh_global_map": global_map_numba,
    "refresh_block_stats": frontier_tracker_numba,
    "closest_cluster_centres": frontier_tracker_numba,
}


def rectangular_maps() -> MapSet:
    """Two floor plans cut to 160 x 320 cells and walled in: the global map's canvas pads
    them with rows above and below."""
    grids = []
    for seed in (3, 4):
        grid = generate_floor_plan(seed, PARAMS.cells_per_m)[:160, :320].copy()
        grid[[0, -1], :] = OCCUPIED
        grid[:, [0, -1]] = OCCUPIED
        grids.append(grid)
    return MapSet.from_grids(grids, ["a", "b"], PARAMS.cell_size_m, PARAMS.robot_radius_m)


MAPS = {"square": procedural_mapset(3, seed=11), "rectangular": rectangular_maps()}


def make_env(kernel: str, maps: str, size: int, encoding: str, connectivity: int):
    cache = WordWindowCache()
    transforms = Compose(
        GlobalMapTransform(
            size=size,
            encoding=encoding,
            update_radius_cells=RADIUS,
            connectivity=connectivity,
            word_windows=cache,
            kernel=kernel,
        ),
        APFRewardTransform(
            lambda_=1.0,
            update_radius_cells=RADIUS,
            connectivity=connectivity,
            word_windows=cache,
            kernel=kernel,
        ),
    )
    return TransformedEnv(GridExplorerEnv(MAPS[maps], batch_size=4, seed=2), transforms)


def rollout(env: TransformedEnv, steps: int = 36) -> list[TensorDict]:
    """Every tensordict of ``steps`` steps, one row reset by hand every 9 steps."""
    actions = random_actions(4, steps, seed=1)
    td = env.reset()
    out = [td.clone()]
    for i in range(steps):
        td["action"] = actions[i]
        transition, td = env.step_and_maybe_reset(td)
        out.append(transition.clone())
        if i % 9 == 4:
            td["_reset"] = torch.arange(4)[:, None] == (i // 9)
            td = env.reset(td)
            out.append(td.clone())
    return out


def state(env: TransformedEnv) -> dict:
    global_map, apf = env.transform
    return {**global_map.state_dict(), **apf.state_dict()}


@pytest.mark.parametrize(
    "maps, size, encoding, connectivity, split",
    [
        ("square", 64, "single", 4, None),
        ("square", 64, "layers", 8, None),
        ("square", 24, "single", 8, None),
        ("rectangular", 64, "single", 4, None),
        ("rectangular", 40, "layers", 4, None),
        ("square", 64, "single", 8, "split among threads"),
    ],
)
def test_numba_kernels_match_torch_over_rollouts_with_partial_resets(
    monkeypatch, request, maps, size, encoding, connectivity, split
):
    """Also with the robots split among threads (``over_rows``; the last case)."""
    if split:
        request.getfixturevalue("rows_in_threads")
    reference_env = make_env("torch", maps, size, encoding, connectivity)
    reference = rollout(reference_env)
    calls = []
    for name, module in KERNELS.items():
        kernel = getattr(module, name)
        spy = lambda *args, _k=kernel, _n=name: calls.append(_n) or _k(*args)  # noqa: E731
        monkeypatch.setattr(module, name, spy)
    fast_env = make_env("numba", maps, size, encoding, connectivity)
    fast = rollout(fast_env)
    assert set(calls) == set(KERNELS)  # the fast path ran
    assert len(fast) == len(reference)
    for got, expected in zip(fast, reference, strict=True):
        assert set(got.keys(True)) == set(expected.keys(True))
        assert (got == expected).all()
    for key, value in state(reference_env).items():
        assert torch.equal(state(fast_env)[key], value), key
    assert (torch.cat([td["next", "apf_reward"] for td in reference[1:] if "next" in td]) > 0).any()


def random_beliefs(shape, seed: int, unknown: float = 0.3) -> torch.Tensor:
    """Free and occupied cells with patches of unknown ones, so frontiers are plentiful."""
    generator = torch.Generator().manual_seed(seed)
    belief = torch.where(torch.rand(shape, generator=generator) < 0.2, OCCUPIED, FREE)
    coarse = torch.rand(shape[0], shape[1] // 8, shape[2] // 8, generator=generator) < unknown
    patches = coarse.repeat_interleave(8, 1).repeat_interleave(8, 2)
    return torch.where(patches, UNKNOWN, belief).to(torch.uint8)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_numba_word_window_equals_torch_word_window(connectivity):
    belief = random_beliefs((6, 96, 112), seed=5)
    belief[0, 30:40, 30:40] = 200  # outside the contract: flagged the same way
    cell = torch.tensor([[48, 48], [0, 0], [95, 111], [3, 110], [94, 2], [50, 7]])
    for reach in (8, 20, 30):
        fast = _numba_word_window(belief, cell, reach, connectivity)
        reference = _torch_word_window(belief, cell, reach, connectivity)
        assert torch.equal(fast.codes, reference.codes)
        assert torch.equal(fast.row0, reference.row0)
        assert torch.equal(fast.col0, reference.col0)


def test_numba_obstacle_distances_equal_torch():
    belief = random_beliefs((5, 64, 72), seed=7)
    belief[1] = FREE  # no obstacle within reach: capped
    belief[2, 20:40] = UNKNOWN
    generator = torch.Generator().manual_seed(0)
    points = torch.rand(5, 40, 2, generator=generator) * torch.tensor([80.0, 90.0]) - 8.0
    points[:, :8] = torch.floor(points[:, :8]) + 0.5  # ties between left and right columns
    points[:, 8:12] = torch.floor(points[:, 8:12])
    for radius_cells in (4.0, 10.5, 16.0):
        fast = nearest_obstacle_dist2(belief, points, radius_cells, "numba")
        reference = nearest_obstacle_dist2(belief, points, radius_cells, "torch")
        assert torch.equal(fast, reference)
    assert (reference == 16.0**2).any() and (reference < 1.0).any()


@pytest.mark.parametrize("block", [1, 4, 8])
def test_numba_closest_cluster_equals_torch(block):
    belief = random_beliefs((6, 80, 96), seed=9, unknown=0.05)
    belief[0] = FREE  # no frontier at all
    belief[1, :, 48:] = UNKNOWN  # one long frontier
    belief[2, :, ::24] = UNKNOWN  # equally sized clusters side by side
    position = torch.tensor(
        [[10.0, 10.0], [40.5, 20.5], [40.0, 36.0], [0.0, 0.0], [79.9, 95.9], [33.3, 44.4]]
    )
    trackers = {}
    for kernel in ("torch", "numba"):
        trackers[kernel] = FrontierTracker(block=block, kernel=kernel)
        trackers[kernel].reset(belief)
    kept = []
    for min_size in (1, 8, 40):
        goal, found = trackers["numba"].closest(position, min_size)
        expected_goal, expected_found = trackers["torch"].closest(position, min_size)
        assert torch.equal(found, expected_found) and torch.equal(goal, expected_goal)
        kept.append(found)
    assert not kept[0][0] and kept[0][1:].all() and not kept[-1].all()


@pytest.mark.parametrize("kernel", ["torch", "numba"])
def test_tracker_blocks_stay_exact_after_env_steps(kernel):
    env = GridExplorerEnv(MAPS["square"], batch_size=3, seed=3)
    tracker = FrontierTracker(block=8, update_radius_cells=RADIUS, kernel=kernel)
    td = env.reset()
    tracker.reset(td["belief"])
    for action in random_actions(3, 30, seed=2):
        td["action"] = action
        td = env.step(td)["next"]
        tracker.update(td["belief"], td["pose"][:, :2])
    assert torch.equal(tracker.stats, full_block_stats(frontier_mask(td["belief"]), 8))


def stepped_global_map(kernel: str, belief: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
    """The ``"single"`` global map of ``after``, refreshed from the state of ``belief``."""
    transform = GlobalMapTransform(size=32, update_radius_cells=10, kernel=kernel)
    pose = torch.tensor([[40.5, 40.5, 0.0], [20.5, 60.5, 1.0]])
    td = TensorDict(belief=belief, pose=pose, batch_size=[2])
    transform._reset(td.clone(), td)
    moved = TensorDict(belief=after, pose=pose + torch.tensor([2.0, 3.0, 0.0]), batch_size=[2])
    return transform._step(td, moved)["global_map"]


def test_values_outside_the_contract_take_the_exact_path_on_both_kernels():
    belief = random_beliefs((2, 96, 96), seed=3)
    after = belief.clone()
    after[0, 38:46, 40:48] = FREE
    after[1, 22, 60:63] = 200  # neither unknown, free nor occupied
    fast = stepped_global_map("numba", belief, after)
    reference = stepped_global_map("torch", belief, after)
    assert torch.equal(fast, reference)
    assert torch.equal(
        reference,
        GlobalMapTransform(size=32)(
            TensorDict(
                belief=after,
                pose=torch.tensor([[42.5, 43.5, 0.0], [22.5, 63.5, 1.0]]),
                batch_size=[2],
            )
        )["global_map"],
    )


def test_kernel_choice_is_checked():
    with pytest.raises(ValueError, match="kernel must be one of"):
        GlobalMapTransform(kernel="fast")
    with pytest.raises(ValueError, match="kernel must be one of"):
        APFRewardTransform(kernel="cuda")
    with pytest.raises(ValueError, match="runs on CPU only"):
        numba_serves("numba", torch.device("meta"))
    assert not numba_serves("auto", torch.device("meta"))
    assert numba_serves("auto", torch.device("cpu")) and not numba_serves(
        "torch", torch.device("cpu")
    )


def test_over_rows_splits_a_batch_into_ordered_parts_on_several_threads(rows_in_threads):
    parts = over_rows(10, lambda rows: (rows.start, rows.stop, threading.current_thread()))
    assert [(lo, hi) for lo, hi, _ in parts] == [(k, k + 1) for k in range(10)]  # 3 x 4 > 10
    parts = over_rows(30, lambda rows: (rows.start, rows.stop, threading.current_thread()))
    assert [lo for lo, *_ in parts] == [0, 2, 5, 7, 10, 12, 15, 17, 20, 22, 25, 27]
    assert [hi for _, hi, _ in parts] == [lo for lo, *_ in parts[1:]] + [30]
    names = {thread.name for *_, thread in parts} - {threading.current_thread().name}
    assert all(name.startswith("explore-rows") for name in names)


def test_over_rows_keeps_a_small_batch_on_the_calling_thread():
    torch.set_num_threads(2)
    try:
        few = 2 * kernels.MIN_ROWS_PER_THREAD - 1
        assert over_rows(few, lambda rows: (rows, threading.current_thread())) == [
            (slice(0, few), threading.current_thread())
        ]
        assert len(over_rows(few + 1, lambda rows: rows)) == 2 * kernels.SLICES_PER_THREAD
    finally:
        torch.set_num_threads(1)
