"""The fused numba kernel against the torch kernels: bit-identical outputs, step by step, and
belief observations that never change once handed out, with no copy where nobody keeps them.

Every comparison runs two envs with the same maps, seed and actions, ``kernel="torch"`` (the
reference) and ``kernel="numba"``, and compares every key of every tensordict they return.
"""

import dataclasses
import multiprocessing
import os
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from test_env import random_actions, room_maps
from test_raycast import OTHER_PARAMS
from torchrl.envs import ExcludeTransform, TransformedEnv

from explore.contract import FORWARD
from explore.envs import GridExplorerEnv
from explore.maps import MapSet, load_houseexpo, procedural_mapset, rasterise, read_ids
from explore.sim.params import SimParams

pytest.importorskip("numba")

PRESET = SimParams()
#: the preset, the laser tests' other parameter sets, and a short forward move with 8 headings
PARAMS = [PRESET, *OTHER_PARAMS, SimParams(forward_m=0.5, turn_deg=45, fov_deg=270, num_beams=270)]
HOUSEEXPO = Path(
    os.environ.get(
        "EXPLORE_HOUSEEXPO_DIR", Path(__file__).resolve().parents[2] / "shared" / "houseexpo"
    )
)
# HouseExpo-style outlines in metres: a thin interior wall as a notch of the outline, as the
# dataset draws its walls.
HOUSES = [
    [[0, 0], [4, 0], [4, 3], [2.01, 3], [2.01, 1.0], [2.0, 1.0], [2.0, 3], [0, 3]],
    [
        [0, 0],
        [5, 0],
        [5, 2],
        [2.5, 2],
        [2.5, 4],
        [1.27, 4],
        [1.27, 2.4],
        [1.25, 2.4],
        [1.25, 4],
        [0, 4],
    ],
    [[0, 0], [6, 0], [6, 1.2], [3.03, 1.2], [3.03, 2.5], [3.0, 2.5], [3.0, 1.2], [0, 1.2]],
]


def ids(params: SimParams) -> str:
    return f"turn{params.turn_deg:g}-fov{params.fov_deg:g}-fwd{params.forward_m:g}"


def house_maps(params: SimParams) -> MapSet:
    grids = [rasterise(verts, params.cells_per_m) for verts in HOUSES]
    return MapSet.from_grids(grids, ["a", "b", "c"], params.cell_size_m, params.robot_radius_m)


def twins(maps: MapSet, batch: int, params: SimParams, seed: int = 0):
    return [
        GridExplorerEnv(maps, batch_size=batch, params=params, seed=seed, kernel=kernel)
        for kernel in ("torch", "numba")
    ]


def assert_identical(a: TensorDictBase, b: TensorDictBase, where: str) -> None:
    assert set(a.keys(True, True)) == set(b.keys(True, True)), where
    for key in a.keys(True, True):
        x, y = a.get(key), b.get(key)
        assert x.dtype == y.dtype and x.shape == y.shape, f"{where}: {key}"
        assert torch.equal(x, y), f"{where}: {key} differs in {int((x != y).sum())} entries"


def run_and_compare(
    envs: list[GridExplorerEnv], steps: int, seed: int, reset_every: int = 0
) -> dict[str, int]:
    """Step both envs through ``step_and_maybe_reset`` (TorchRL's automatic partial resets of
    done rows) with the same random actions, forcing a partial reset of chosen rows every
    ``reset_every`` steps; compare everything each returns and their last scans.

    Returns:
        how many collisions, terminations and forced resets the run went through.
    """
    batch = envs[0].batch_size[0]
    tds = [env.reset() for env in envs]
    assert_identical(*tds, "reset")
    generator = torch.Generator().manual_seed(seed)
    counts = {"collided": 0, "done": 0, "forced_resets": 0}
    for t, action in enumerate(random_actions(batch, steps, seed)):
        if reset_every and t % reset_every == reset_every - 1:
            mask = torch.rand(batch, 1, generator=generator) < 0.5
            mask[t % batch] = True
            start_map = torch.randint(-1, len(envs[0].maps), (batch, 1), generator=generator)
            start_seed = torch.randint(-1, 1000, (batch, 1), generator=generator)
            requests = [
                td.clone().update(
                    {"_reset": mask, "start_map": start_map, "start_seed": start_seed}
                )
                for td in tds
            ]
            tds = [env.reset(r) for env, r in zip(envs, requests, strict=True)]
            assert_identical(*tds, f"forced reset before step {t}")
            counts["forced_resets"] += int(mask.sum())
        pairs = [
            env.step_and_maybe_reset(td.set("action", action.clone()))
            for env, td in zip(envs, tds, strict=True)
        ]
        assert_identical(pairs[0][0], pairs[1][0], f"step {t}")
        assert_identical(pairs[0][1], pairs[1][1], f"step {t}, after automatic resets")
        assert torch.equal(envs[0].last_scan(), envs[1].last_scan()), f"step {t}: last scan"
        counts["collided"] += int(pairs[0][0]["next", "collided"].sum())
        counts["done"] += int(pairs[0][0]["next", "done"].sum())
        tds = [pair[1] for pair in pairs]
    assert torch.equal(envs[0].world(), envs[1].world())
    return counts


# ----------------------------------------------------------------------------- bit-identical
@pytest.mark.parametrize("params", PARAMS, ids=ids)
@pytest.mark.parametrize("batch", [1, 5])
def test_fused_kernel_matches_torch_on_procedural_maps(params: SimParams, batch: int) -> None:
    params = dataclasses.replace(params, coverage_threshold=0.1)  # episodes end and restart
    maps = procedural_mapset(4, seed=3, cells_per_m=params.cells_per_m)
    counts = run_and_compare(twins(maps, batch, params, seed=batch), 60, seed=11, reset_every=9)
    assert counts["collided"] > 0 and counts["done"] > 0


def test_fused_kernel_split_among_threads_matches_torch(rows_in_threads) -> None:
    """Robots split among threads (``over_rows``) step exactly as the torch reference."""
    params = dataclasses.replace(PRESET, coverage_threshold=0.1)
    maps = procedural_mapset(4, seed=3, cells_per_m=params.cells_per_m)
    counts = run_and_compare(twins(maps, 7, params, seed=2), 60, seed=5, reset_every=9)
    assert counts["collided"] > 0 and counts["done"] > 0


@pytest.mark.parametrize("params", [PRESET, OTHER_PARAMS[0]], ids=ids)
def test_fused_kernel_matches_torch_on_houseexpo_like_maps(params: SimParams) -> None:
    counts = run_and_compare(twins(house_maps(params), 6, params), 60, seed=5, reset_every=13)
    assert counts["collided"] > 0


@pytest.mark.skipif(
    not (HOUSEEXPO / "json.tar.gz").is_file(), reason=f"HouseExpo not found at {HOUSEEXPO}"
)
def test_fused_kernel_matches_torch_on_houseexpo_maps(tmp_path) -> None:
    ids_ = read_ids(HOUSEEXPO / "small_medium_test_100.txt")[:4]
    maps = load_houseexpo(HOUSEEXPO, ids_, cache_dir=tmp_path, progress=False)
    run_and_compare(twins(maps, 8, PRESET), 50, seed=8, reset_every=17)


def test_fused_kernel_matches_torch_in_a_room_with_a_wall_in_front() -> None:
    """Forward into a wall over and over: the move stops at the last free sub-step."""
    envs = twins(room_maps(20), 2, SimParams(coverage_threshold=None))
    tds = [env.reset() for env in envs]
    for _ in range(6):
        action = torch.full((2,), FORWARD)
        tds = [
            env.step(td.set("action", action.clone())) for env, td in zip(envs, tds, strict=True)
        ]
        assert_identical(*tds, "forward")
        assert tds[0]["next", "collided"].any()
        tds = [td["next"] for td in tds]


def test_rollouts_are_identical_and_keep_every_steps_belief() -> None:
    """``rollout()`` keeps every tensordict until it stacks them: each keeps its own belief."""
    maps = procedural_mapset(3, seed=1)
    for break_when_any_done in (False, True):
        envs = twins(maps, 3, SimParams(coverage_threshold=0.2))
        outs = []
        for env in envs:
            torch.manual_seed(0)  # rollout's random policy draws from the global generator
            outs.append(env.rollout(40, break_when_any_done=break_when_any_done))
        assert_identical(*outs, f"rollout, break_when_any_done={break_when_any_done}")
        assert (outs[1]["next", "belief"][1:] != outs[1]["next", "belief"][:-1]).any()


# ----------------------------------------------------------------------------- belief views
def test_a_belief_handed_out_never_changes_however_long_it_is_held() -> None:
    maps = procedural_mapset(3, seed=2)
    torch_env, env = twins(maps, 4, SimParams(coverage_threshold=0.3))
    tds = [torch_env.reset(), env.reset()]
    kept: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    for t, action in enumerate(random_actions(4, 40, seed=3)):
        pairs = [
            e.step_and_maybe_reset(td.set("action", action.clone()))
            for e, td in zip((torch_env, env), tds, strict=True)
        ]
        tds = [pair[1] for pair in pairs]
        belief = pairs[1][0]["next", "belief"]
        if t % 7 == 0:  # a whole belief, or one row of it with the tensordict dropped
            held = belief if t % 14 else belief[2]
            expected = pairs[0][0]["next", "belief"] if t % 14 else pairs[0][0]["next", "belief"][2]
            kept.append((held, held.clone(), expected))
        del pairs, belief
        for held, snapshot, expected in kept:
            assert torch.equal(held, snapshot) and torch.equal(held, expected), f"step {t}"
        if t == 25:
            kept.clear()  # released after more steps than the views remember: copied whole
    assert env._views.num_buffers <= env._views.capacity


def test_no_belief_copy_where_nobody_keeps_the_belief() -> None:
    """A pipeline that drops the belief writes every step into the same buffer."""
    env = TransformedEnv(
        GridExplorerEnv(procedural_mapset(2, seed=0), batch_size=3, seed=0),
        ExcludeTransform("belief"),
    )
    td = env.reset()
    for action in random_actions(3, 20, seed=0):
        _, td = env.step_and_maybe_reset(td.set("action", action))
    assert env.base_env._views.num_buffers == 1


def test_a_step_loop_that_keeps_the_last_tensordicts_runs_on_three_buffers() -> None:
    env = GridExplorerEnv(procedural_mapset(2, seed=0), batch_size=3, seed=0)
    td = env.reset()
    for action in random_actions(3, 20, seed=0):
        _, td = env.step_and_maybe_reset(td.set("action", action))
    assert env._views.num_buffers == 3


def _step_in_child(env: GridExplorerEnv, td: TensorDictBase) -> None:
    env.step(td.set("action", torch.zeros(env.batch_size, dtype=torch.int64)))


def test_a_forked_process_can_step_an_env_its_parent_stepped(rows_in_threads) -> None:
    """The kernel starts no OpenMP pool (it would hang forked workers), and the threads that
    ``over_rows`` splits robots among are made anew in the child."""
    env = GridExplorerEnv(procedural_mapset(2, seed=0), batch_size=4, seed=0)
    td = env.step(env.reset().set("action", torch.zeros(4, dtype=torch.int64)))["next"]
    child = multiprocessing.get_context("fork").Process(target=_step_in_child, args=(env, td))
    child.start()
    child.join(timeout=60)
    if child.exitcode is None:
        child.kill()
    assert child.exitcode == 0


# ----------------------------------------------------------------------------- construction
def test_kernel_auto_picks_the_fused_kernel_on_cpu_and_unknown_kernels_are_refused() -> None:
    maps = procedural_mapset(1, seed=0)
    assert GridExplorerEnv(maps).kernel == "numba"
    assert GridExplorerEnv(maps, kernel="torch").kernel == "torch"
    with pytest.raises(ValueError, match="kernel"):
        GridExplorerEnv(maps, kernel="cython")


def test_a_partial_reset_leaves_the_other_rows_observations_as_they_were() -> None:
    """The env's own reset output (``_reset``; ``reset()`` then merges it into the caller's
    tensordict row by row): other rows keep their last observation, in both kernels."""
    envs = twins(procedural_mapset(3, seed=0), 4, PRESET)
    tds = [env.reset() for env in envs]
    for action in random_actions(4, 5, seed=1):
        tds = [
            env.step(td.set("action", action.clone()))["next"]
            for env, td in zip(envs, tds, strict=True)
        ]
    request = TensorDict({"_reset": torch.tensor([[False], [True], [False], [False]])}, [4])
    outs = [env._reset(request.clone()) for env in envs]
    assert_identical(*outs, "partial reset")
    keep = torch.tensor([True, False, True, True])
    for key in ("belief", "local_map", "pose", "coverage", "action_mask", "collided"):
        assert torch.equal(outs[1][key][keep], tds[1][key][keep]), key
    assert not torch.equal(outs[1]["belief"][1], tds[1]["belief"][1])
