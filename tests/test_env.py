"""GridExplorerEnv: specs, laser belief against the reference tracer, reward and coverage,
termination, resets, seeding, constructor checks and rendering."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from test_raycast import OTHER_PARAMS, random_world, reference_visible
from torchrl.envs.utils import check_env_specs

from explore.contract import FORWARD, FREE, OCCUPIED, TURN_LEFT, UNKNOWN
from explore.envs import GridExplorerEnv
from explore.maps import MapSet, procedural_mapset
from explore.sim.geometry import disc_offsets
from explore.sim.params import SimParams

PRESET = SimParams()


@pytest.fixture(scope="module")
def maps() -> MapSet:
    return procedural_mapset(6, seed=21)


def room_maps(side: int = 20) -> MapSet:
    grid = np.full((side, side), OCCUPIED, dtype=np.uint8)
    grid[1:-1, 1:-1] = FREE
    return MapSet.from_grids([grid], ["room"], PRESET.cell_size_m, PRESET.robot_radius_m)


def choose(env: GridExplorerEnv, map_index, start_seed, reset=None) -> TensorDict:
    """A reset tensordict that picks each row's map and start seed."""
    batch = env.batch_size[0]
    out = {
        "start_map": torch.as_tensor(map_index, dtype=torch.int64).reshape(batch, 1),
        "start_seed": torch.as_tensor(start_seed, dtype=torch.int64).reshape(batch, 1),
    }
    if reset is not None:
        out["_reset"] = torch.as_tensor(reset, dtype=torch.bool).reshape(batch, 1)
    return TensorDict(out, batch_size=[batch])


def random_actions(batch: int, steps: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    actions = torch.randint(0, 3, (steps, batch), generator=generator)
    forward = torch.rand(steps, batch, generator=generator) < 0.4
    return torch.where(forward, FORWARD, actions)


def heading_index(pose: torch.Tensor, params: SimParams) -> int:
    return round(float(pose[2]) / params.turn_rad) % params.num_headings


# ----------------------------------------------------------------------------- specs
@pytest.mark.parametrize("batch", [1, 8])
def test_check_env_specs_passes(maps: MapSet, batch: int) -> None:
    check_env_specs(GridExplorerEnv(maps, batch_size=batch, seed=0))


# ----------------------------------------------------------------------------- laser
@pytest.mark.parametrize("params", [PRESET, OTHER_PARAMS[0]], ids=["preset", "turn45-fov270"])
def test_belief_is_what_the_reference_laser_revealed_along_the_trajectory(
    params: SimParams,
) -> None:
    rng = np.random.default_rng(99)
    frees = [random_world(rng, size=80, density=0.015, walls=8) for _ in range(3)]
    grids = [np.where(f, FREE, OCCUPIED).astype(np.uint8) for f in frees]
    world_maps = MapSet.from_grids(grids, ["a", "b", "c"], params.cell_size_m, 0.2)
    batch = 4
    env = GridExplorerEnv(world_maps, batch_size=batch, params=params, seed=0)
    td = env.reset(choose(env, [0, 1, 2, 0], [5, 6, 7, 8]))
    seen: list[set] = [set() for _ in range(batch)]
    actions = random_actions(batch, 12, seed=1)
    for t in range(len(actions) + 1):
        for b in range(batch):
            free = frees[int(td["map_index"][b])]
            cell = tuple(int(x) for x in td["pose"][b, :2].floor())
            scan = reference_visible(free, cell, heading_index(td["pose"][b], params), params)
            last_scan = set(zip(*np.nonzero(env.last_scan()[b].numpy()), strict=True))
            assert last_scan == scan, f"step {t} row {b}: last_scan differs from the reference"
            seen[b] |= scan
            belief = td["belief"][b].numpy()
            known = set(zip(*np.nonzero(belief != UNKNOWN), strict=True))
            assert known == seen[b], (
                f"step {t} row {b}: env-only {sorted(known - seen[b])[:5]}, "
                f"reference-only {sorted(seen[b] - known)[:5]}"
            )
        if t < len(actions):
            td = env.step(td.set("action", actions[t]))["next"]


def test_nothing_beyond_range_or_behind_the_robot_is_revealed_at_reset(maps: MapSet) -> None:
    env = GridExplorerEnv(maps, batch_size=16, seed=4)
    td = env.reset()
    reach = PRESET.laser_range_cells
    for b in range(16):
        row, col, heading = td["pose"][b].tolist()
        origin = np.floor([row, col]) + 0.5
        cells = np.argwhere(td["belief"][b].numpy() != UNKNOWN)
        lo, hi = cells - origin, cells + 1 - origin  # square extent relative to the origin
        nearest = np.where(lo > 0, lo, np.where(hi < 0, hi, 0.0))
        assert (np.hypot(nearest[:, 0], nearest[:, 1]) <= reach + 1e-6).all()
        forward = np.array([-np.sin(heading), np.cos(heading)])
        corners = np.stack(
            [lo, hi, np.stack([lo[:, 0], hi[:, 1]], 1), np.stack([hi[:, 0], lo[:, 1]], 1)], 1
        )  # [K, 4, 2]
        behind = (corners @ forward).max(1) <= 0  # the whole square behind the robot
        own = (cells == np.floor([row, col])).all(1)
        assert not (behind & ~own).any(), cells[behind & ~own][:5]


# ----------------------------------------------------------------------------- rollout facts
@pytest.fixture(scope="module")
def rollout(maps: MapSet) -> dict:
    """Beliefs, rewards, coverages of a random-action rollout (B=8, 80 steps)."""
    env = GridExplorerEnv(maps, batch_size=8, seed=7)
    td = env.reset()
    out = {"belief": [td["belief"].clone()], "coverage": [td["coverage"].clone()], "reward": []}
    out["map_index"] = td["map_index"][:, 0].clone()
    out["world"] = env.world().clone()
    for action in random_actions(8, 80, seed=3):
        td = env.step(td.set("action", action))["next"]
        out["belief"].append(td["belief"].clone())
        out["coverage"].append(td["coverage"].clone())
        out["reward"].append(td["reward"].clone())
    out["belief"] = torch.stack(out["belief"])
    out["coverage"] = torch.stack(out["coverage"])[..., 0]
    out["reward"] = torch.stack(out["reward"])[..., 0]
    out["maps"] = maps
    return out


def test_belief_never_loses_a_cell_and_known_cells_equal_the_world(rollout: dict) -> None:
    belief, world = rollout["belief"], rollout["world"]
    known = belief != UNKNOWN
    assert (known[1:] >= known[:-1]).all()  # once known, always known
    assert (belief == torch.where(known, world, UNKNOWN)).all()
    assert known[-1].sum() > known[0].sum()


def test_reward_is_newly_known_cells_times_cell_area(rollout: dict) -> None:
    known = (rollout["belief"] != UNKNOWN).flatten(2).sum(-1)  # [T + 1, B]
    expected = (known[1:] - known[:-1]).to(torch.float64) * PRESET.cell_size_m**2
    torch.testing.assert_close(rollout["reward"].to(torch.float64), expected, rtol=1e-6, atol=0)
    assert (rollout["reward"] > 0).any()


def test_coverage_is_known_free_over_the_start_component_and_never_decreases(
    rollout: dict,
) -> None:
    maps, coverage = rollout["maps"], rollout["coverage"]
    known_free = (rollout["belief"] == FREE).flatten(2).sum(-1).to(torch.float64)
    denominator = maps.component_free_cells[rollout["map_index"]].to(torch.float64)
    torch.testing.assert_close(coverage.to(torch.float64), known_free / denominator)
    assert (coverage[1:] >= coverage[:-1]).all()
    assert ((coverage > 0) & (coverage <= 1)).all()


# ----------------------------------------------------------------------------- termination
def test_episode_terminates_when_coverage_reaches_the_threshold() -> None:
    params = SimParams(coverage_threshold=0.97)
    env = GridExplorerEnv(room_maps(20), batch_size=1, params=params, seed=0)
    td = env.reset(choose(env, [0], [3]))
    assert td["coverage"].item() < params.coverage_threshold
    assert not td["done"].any()
    ended = False
    for _ in range(params.num_headings):
        td = env.step(td.set("action", torch.tensor([TURN_LEFT])))["next"]
        reached = td["coverage"] >= params.coverage_threshold
        assert torch.equal(td["terminated"], reached)
        assert torch.equal(td["done"], reached)
        assert not td["truncated"].any()
        ended |= bool(reached.item())
    assert ended


def test_no_coverage_threshold_never_terminates() -> None:
    env = GridExplorerEnv(
        room_maps(20), batch_size=1, params=SimParams(coverage_threshold=None), seed=0
    )
    td = env.reset(choose(env, [0], [3]))
    for _ in range(PRESET.num_headings):
        td = env.step(td.set("action", torch.tensor([TURN_LEFT])))["next"]
        assert not td["done"].any() and not td["terminated"].any()
    assert td["coverage"].item() > 0.97  # it would have terminated at the preset threshold


def test_a_small_threshold_lets_reset_succeed_and_ends_the_episode_at_once() -> None:
    params = SimParams(coverage_threshold=0.05)
    env = GridExplorerEnv(room_maps(20), batch_size=2, params=params, seed=0)
    td = env.reset()  # the first scan already covers more than 5%: reset must not fail
    assert not td["done"].any()
    td = env.step(td.set("action", torch.tensor([TURN_LEFT, FORWARD])))["next"]
    assert td["terminated"].all() and td["done"].all()


# ----------------------------------------------------------------------------- resets
def test_partial_reset_keeps_other_rows_and_restarts_the_flagged_ones(maps: MapSet) -> None:
    """Rows 0 and 2 restart on maps 4 and 5; rows 1 and 3 go on exactly like a twin env's."""
    env, twin = (GridExplorerEnv(maps, batch_size=4, seed=5) for _ in range(2))
    td, twin_td = (e.reset(choose(e, [0, 1, 2, 3], [10, 11, 12, 13])) for e in (env, twin))
    for action in random_actions(4, 30, seed=2):
        td = env.step(td.set("action", action))["next"]
        twin_td = twin.step(twin_td.set("action", action.clone()))["next"]
    mask = torch.tensor([True, False, True, False])
    keep = ~mask
    request = td.clone()  # TorchRL's partial reset: the current data plus the "_reset" flags
    request["_reset"] = mask[:, None]
    request["start_map"] = torch.where(mask[:, None], torch.tensor([[4], [4], [5], [5]]), -1)
    request["start_seed"] = torch.tensor([[40], [41], [42], [43]])
    td = env.reset(request)

    fresh_env = GridExplorerEnv(maps, batch_size=2, seed=123)
    fresh = fresh_env.reset(choose(fresh_env, [4, 5], [40, 42]))
    keys = ("belief", "pose", "coverage", "local_map", "collided", "map_index", "done")
    for key in keys:
        assert torch.equal(td[key][keep], twin_td[key][keep]), key
        assert torch.equal(td[key][mask], fresh[key]), key
    for action in random_actions(4, 10, seed=4):
        td = env.step(td.set("action", action))["next"]
        twin_td = twin.step(twin_td.set("action", action.clone()))["next"]
        fresh = fresh_env.step(fresh.set("action", action[mask]))["next"]
        for key in (*keys, "reward"):
            assert torch.equal(td[key][keep], twin_td[key][keep]), key
            assert torch.equal(td[key][mask], fresh[key]), key


def test_same_seed_and_actions_give_the_same_episode(maps: MapSet) -> None:
    envs = [GridExplorerEnv(maps, batch_size=5, seed=42) for _ in range(2)]
    tds = [env.reset() for env in envs]
    assert (tds[0] == tds[1]).all()
    first_pose = tds[0]["pose"].clone()
    for action in random_actions(5, 25, seed=9):
        tds = [
            env.step(td.set("action", action.clone())) for env, td in zip(envs, tds, strict=True)
        ]
        assert (tds[0] == tds[1]).all()
        tds = [td["next"] for td in tds]
    # both envs keep drawing the same new episodes; another seed draws others
    assert (envs[0].reset() == envs[1].reset()).all()
    other = GridExplorerEnv(maps, batch_size=5, seed=43).reset()
    assert not torch.equal(other["pose"], first_pose)


def test_start_pose_is_a_function_of_map_index_and_start_seed(maps: MapSet) -> None:
    a = GridExplorerEnv(maps, batch_size=3, seed=1)
    b = GridExplorerEnv(maps, batch_size=1, seed=2)
    a.reset()
    td_a = a.reset(choose(a, [0, 3, 5], [7, 123456, 99]))
    td_b = b.reset(choose(b, [3], [123456]))  # another env, batch size, generator and row
    for key in ("pose", "belief", "local_map", "coverage"):
        assert torch.equal(td_a[key][1], td_b[key][0]), key
    poses = {tuple(b.reset(choose(b, [3], [s]))["pose"][0].tolist()) for s in range(20)}
    assert len(poses) > 10  # the seed does choose the start


def test_start_is_where_the_disc_fits_in_the_main_region(maps: MapSet) -> None:
    env = GridExplorerEnv(maps, batch_size=64, seed=8)
    disc = disc_offsets(PRESET.robot_radius_cells)
    headings = set()
    for _ in range(3):
        td = env.reset()
        world = env.world().numpy()
        for b in range(64):
            m = int(td["map_index"][b])
            row, col, heading = td["pose"][b].tolist()
            cell = np.floor([row, col]).astype(np.int64)
            assert row - cell[0] == 0.5 and col - cell[1] == 0.5  # at a cell centre
            footprint = cell + disc
            assert (world[b][footprint[:, 0], footprint[:, 1]] == FREE).all()
            main = maps.spawn_cells_of(m)
            assert int(cell[0] * maps.width + cell[1]) in set(main.tolist())
            headings.add(heading_index(td["pose"][b], PRESET))
            assert abs(heading - heading_index(td["pose"][b], PRESET) * PRESET.turn_rad) < 1e-5
    assert len(headings) == PRESET.num_headings


def test_reset_rejects_a_map_index_out_of_range(maps: MapSet) -> None:
    env = GridExplorerEnv(maps, batch_size=1, seed=0)
    with pytest.raises(IndexError, match="start_map"):
        env.reset(choose(env, [len(maps)], [0]))


# ----------------------------------------------------------------------------- constructor
def test_constructor_rejects_maps_for_another_cell_size(maps: MapSet) -> None:
    with pytest.raises(ValueError, match="cells_per_m"):
        GridExplorerEnv(maps, params=SimParams(cells_per_m=20))


def test_constructor_rejects_maps_for_another_robot_radius(maps: MapSet) -> None:
    with pytest.raises(ValueError, match="robot_radius_m"):
        GridExplorerEnv(maps, params=SimParams(robot_radius_m=0.25))


@pytest.mark.parametrize("batch_size", [0, -3, (2, 2), ()])
def test_constructor_rejects_bad_batch_sizes(maps: MapSet, batch_size) -> None:
    with pytest.raises(ValueError, match="batch_size"):
        GridExplorerEnv(maps, batch_size=batch_size)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"turn_deg": 7}, "turn_deg"),
        ({"laser_range_m": -1.0}, "laser_range_m"),
        ({"laser_range_m": 0.0}, "laser_range_m"),
        ({"forward_m": 0.0}, "forward_m"),
        ({"fov_deg": 100}, "fov_deg"),  # not a whole number of 30 degree turns
        ({"fov_deg": 720, "turn_deg": 30}, "fov_deg"),
        ({"num_beams": 100}, "num_beams"),  # not a whole number of beams per sector
        ({"num_beams": 0}, "num_beams"),
        ({"crop_cells": 63}, "crop_cells"),
        ({"coverage_threshold": 0.0}, "coverage_threshold"),
        ({"coverage_threshold": 1.5}, "coverage_threshold"),
        ({"cells_per_m": -16.0}, "cells_per_m"),
    ],
)
def test_impossible_sim_params_raise_naming_the_parameter(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        SimParams(**kwargs)


def test_constructing_an_env_without_a_seed_leaves_the_global_rng_alone(maps: MapSet) -> None:
    torch.manual_seed(0)
    expected = torch.rand(4)
    torch.manual_seed(0)
    GridExplorerEnv(maps, batch_size=1)
    assert torch.equal(torch.rand(4), expected)


# ----------------------------------------------------------------------------- render
def test_render_returns_an_rgb_image_of_the_map_size() -> None:
    small = np.full((30, 45), OCCUPIED, dtype=np.uint8)
    small[1:-1, 1:-1] = FREE
    big = np.full((70, 52), OCCUPIED, dtype=np.uint8)
    big[1:-1, 1:-1] = FREE
    two = MapSet.from_grids([small, big], ["small", "big"], PRESET.cell_size_m, 0.2)
    env = GridExplorerEnv(two, batch_size=2, seed=0)
    env.reset(choose(env, [0, 1], [0, 0]))
    for row, shape in ((0, (30, 45)), (1, (70, 52))):
        image = env.render(row)
        assert isinstance(image, np.ndarray)
        assert image.dtype == np.uint8 and image.shape == (*shape, 3)
        assert len(np.unique(image.reshape(-1, 3), axis=0)) >= 3  # walls, free, robot at least


def test_reset_requests_pass_through_a_transformed_env_and_are_used_up(maps: MapSet) -> None:
    from torchrl.envs import StepCounter, TransformedEnv

    env = TransformedEnv(GridExplorerEnv(maps, batch_size=4, seed=0), StepCounter(3))
    env.base_env.request_starts(torch.tensor([4, 4, 5, 5]), torch.tensor([1, 2, 3, 4]))
    td = env.reset()
    assert td["map_index"].flatten().tolist() == [4, 4, 5, 5]
    direct = GridExplorerEnv(maps, batch_size=4, seed=9).reset(
        choose(env.base_env, [4, 4, 5, 5], [1, 2, 3, 4])
    )
    assert torch.equal(td["pose"], direct["pose"])
    # automatic resets after the 3-step budget draw fresh maps, not the request again
    rollout = env.rollout(3 * 8, break_when_any_done=False, tensordict=td)
    assert len(set(rollout["map_index"].flatten().tolist())) > 2
