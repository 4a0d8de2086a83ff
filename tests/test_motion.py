"""Robot motion: forward moves with sub-stepped collision, turns, and the disc never in a wall."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from explore.contract import FORWARD, FREE, OCCUPIED, TURN_LEFT, TURN_RIGHT
from explore.envs import GridExplorerEnv
from explore.maps import MapSet, procedural_mapset
from explore.sim.geometry import disc_offsets
from explore.sim.motion import candidate_poses, move
from explore.sim.params import SimParams

PRESET = SimParams()
OTHER = SimParams(forward_m=0.5, turn_deg=45, fov_deg=270, num_beams=270)
MARGIN = 40


def num_substeps(params: SimParams) -> int:
    """Fewest equal sub-steps of at most one robot radius that make one forward move."""
    return math.ceil(params.forward_cells / params.robot_radius_cells - 1e-9)


def padded_worlds(free: np.ndarray, batch: int) -> torch.Tensor:
    """``[batch, H + 2M, W + 2M]`` uint8 copies of ``free`` inside an occupied margin."""
    grid = np.full((free.shape[0] + 2 * MARGIN, free.shape[1] + 2 * MARGIN), OCCUPIED, np.uint8)
    grid[MARGIN:-MARGIN, MARGIN:-MARGIN] = np.where(free, FREE, OCCUPIED)
    return torch.from_numpy(grid).expand(batch, *grid.shape).contiguous()


def run_move(
    worlds: torch.Tensor,
    position: torch.Tensor,
    heading: torch.Tensor,
    action: torch.Tensor,
    params: SimParams,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    width = worlds.shape[2]
    disc = torch.from_numpy(disc_offsets(params.robot_radius_cells))
    disc_flat = disc[:, 0] * width + disc[:, 1]
    return move(
        worlds.view(-1), position, heading, action, disc_flat, tuple(worlds.shape[1:]), params
    )


def disc_hits_wall(world: np.ndarray, position: np.ndarray, radius_cells: float) -> bool:
    """Whether the disc footprint around the cell containing ``position`` touches OCCUPIED."""
    cell = np.floor(position).astype(np.int64)
    cells = cell + disc_offsets(radius_cells)
    return bool((world[cells[:, 0], cells[:, 1]] == OCCUPIED).any())


def forward_vector(heading_idx: int, params: SimParams) -> np.ndarray:
    angle = math.radians(heading_idx * params.turn_deg)
    return np.array([-math.sin(angle), math.cos(angle)]) * params.forward_cells


# ----------------------------------------------------------------------------- kernel tests
@pytest.mark.parametrize("params", [PRESET, OTHER], ids=["preset", "other"])
def test_free_forward_move_goes_exactly_forward_m_along_the_heading(params: SimParams) -> None:
    free = np.ones((100, 100), dtype=bool)
    headings = torch.arange(params.num_headings)
    n = headings.numel()
    start = torch.tensor([MARGIN + 50.3, MARGIN + 49.8]).expand(n, 2).contiguous()
    worlds = padded_worlds(free, n)
    position, heading, collided = run_move(
        worlds, start, headings, torch.full((n,), FORWARD), params
    )
    assert not collided.any()
    assert torch.equal(heading, headings)
    for h in range(n):
        moved = (position[h] - start[h]).numpy()
        np.testing.assert_allclose(moved, forward_vector(h, params), atol=1e-4)
        assert np.linalg.norm(moved) == pytest.approx(params.forward_m * params.cells_per_m)


@pytest.mark.parametrize("params", [PRESET, OTHER], ids=["preset", "other"])
def test_turns_change_heading_by_one_turn_and_keep_position(params: SimParams) -> None:
    free = np.ones((60, 60), dtype=bool)
    n = params.num_headings
    headings = torch.arange(n)
    start = torch.tensor([MARGIN + 30.5, MARGIN + 30.5]).expand(n, 2).contiguous()
    worlds = padded_worlds(free, n)
    for action, delta in ((TURN_LEFT, 1), (TURN_RIGHT, -1)):
        position, heading, collided = run_move(
            worlds, start.clone(), headings, torch.full((n,), action), params
        )
        assert torch.equal(position, start)
        assert torch.equal(heading, (headings + delta) % n)
        assert not collided.any()


@pytest.mark.parametrize("params", [PRESET, OTHER], ids=["preset", "other"])
def test_blocked_forward_move_stops_at_the_last_free_substep(params: SimParams) -> None:
    rng = np.random.default_rng(5)
    size = 120
    free = np.ones((size, size), dtype=bool)
    for _ in range(40):  # random wall segments and blocks
        r, c = rng.integers(0, size, 2)
        if rng.random() < 0.5:
            free[r : r + rng.integers(1, 4), c : c + rng.integers(5, 40)] = False
        else:
            free[r : r + rng.integers(5, 40), c : c + rng.integers(1, 4)] = False
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = False
    batch = 400
    worlds = padded_worlds(free, batch)
    world = worlds[0].numpy()
    radius = params.robot_radius_cells
    starts = []
    while len(starts) < batch:
        p = rng.uniform(MARGIN, MARGIN + size, 2)
        if not disc_hits_wall(world, p, radius):
            starts.append(p)
    start = torch.tensor(np.array(starts), dtype=torch.float32)
    headings = torch.from_numpy(rng.integers(0, params.num_headings, batch))
    position, _, collided = run_move(
        worlds, start.clone(), headings, torch.full((batch,), FORWARD), params
    )
    n = num_substeps(params)
    blocked_count = 0
    for b in range(batch):
        step = forward_vector(int(headings[b]), params)
        moved = (position[b] - start[b]).numpy().astype(np.float64)
        k = float(moved @ step / (step @ step)) * n  # sub-steps taken
        assert abs(k - round(k)) < 1e-3 and 0 <= round(k) <= n, (b, k)
        k = round(k)
        np.testing.assert_allclose(moved, step * k / n, atol=1e-3)
        assert bool(collided[b]) == (k < n)
        path = start[b].numpy().astype(np.float64)
        for j in range(1, k + 1):  # every sub-step taken is free
            assert not disc_hits_wall(world, path + step * j / n, radius), (b, j)
        if k < n:  # and the next one is blocked
            blocked_count += 1
            assert disc_hits_wall(world, path + step * (k + 1) / n, radius), (b, k)
    assert 20 < blocked_count < batch - 20  # both outcomes were exercised


def test_candidate_poses_are_the_unblocked_outcomes_of_each_action() -> None:
    params = PRESET
    n = params.num_headings
    free = np.ones((100, 100), dtype=bool)
    worlds = padded_worlds(free, n)
    headings = torch.arange(n)
    start = torch.tensor([MARGIN + 50.5, MARGIN + 50.5]).expand(n, 2).contiguous()
    pose = torch.cat([start, (headings * params.turn_rad)[:, None].float()], dim=-1)
    candidates = candidate_poses(pose, params)
    assert candidates.shape == (n, 3, 3)
    for action in (FORWARD, TURN_LEFT, TURN_RIGHT):
        position, heading, _ = run_move(
            worlds, start.clone(), headings, torch.full((n,), action), params
        )
        torch.testing.assert_close(candidates[:, action, :2], position, atol=1e-4, rtol=0)
        angle = heading.float() * params.turn_rad
        diff = torch.remainder(candidates[:, action, 2] - angle + math.pi, 2 * math.pi) - math.pi
        assert diff.abs().max() < 1e-5
        assert ((candidates[:, action, 2] >= 0) & (candidates[:, action, 2] < 2 * math.pi)).all()


# ----------------------------------------------------------------------------- env tests
def corridor_maps(length: int = 100) -> MapSet:
    """A vertical corridor 7 cells wide: the robot disc fits only on its centre column."""
    grid = np.full((length, 15), OCCUPIED, dtype=np.uint8)
    grid[1:-1, 4:11] = FREE
    return MapSet.from_grids([grid], ["corridor"], PRESET.cell_size_m, PRESET.robot_radius_m)


def start_facing(env: GridExplorerEnv, heading_idx: int, row_below: float = math.inf):
    """Reset with the first start seed whose start faces ``heading_idx`` (row < ``row_below``)."""
    for seed in range(2000):
        choice = {
            "start_map": torch.zeros(1, 1, dtype=torch.int64),
            "start_seed": torch.full((1, 1), seed, dtype=torch.int64),
        }
        td = env.reset(TensorDict(choice, batch_size=[1]))
        pose = td["pose"][0]
        if round(float(pose[2]) / env.params.turn_rad) == heading_idx and pose[0] < row_below:
            return td
    raise AssertionError("no start seed gives that heading")


def test_robot_facing_a_near_wall_stops_short_sets_collided_and_goes_on() -> None:
    params = SimParams(coverage_threshold=1.0)
    env = GridExplorerEnv(corridor_maps(), batch_size=1, params=params, seed=0)
    world = env.world()[0].numpy()
    td = start_facing(env, heading_idx=3, row_below=60)  # facing north (towards row 0)
    n = num_substeps(params)
    step = params.forward_m * params.cells_per_m
    saw_collision = False
    for _ in range(8):
        before = td["pose"][0].clone()
        td = env.step(td.set("action", torch.tensor([FORWARD])))["next"]
        after = td["pose"][0]
        moved = float(before[0] - after[0])  # rows travelled north
        assert float(after[1]) == pytest.approx(float(before[1]), abs=1e-4)
        assert not td["done"].any()
        if not td["collided"].item():
            assert moved == pytest.approx(step, abs=1e-4)
            assert not saw_collision  # once against the wall, it stays blocked
            continue
        saw_collision = True
        assert moved < step
        k = moved / (step / n)
        assert k == pytest.approx(round(k), abs=1e-3)
        here = after[:2].numpy().astype(np.float64)
        assert not disc_hits_wall(world, here, params.robot_radius_cells)
        ahead = here + np.array([-step / n, 0.0])
        assert disc_hits_wall(world, ahead, params.robot_radius_cells)
    assert saw_collision


def test_robot_touching_a_side_wall_does_not_move_and_collides() -> None:
    env = GridExplorerEnv(corridor_maps(), batch_size=1, params=SimParams(), seed=0)
    td = start_facing(env, heading_idx=0)  # facing east, the corridor wall 4 cells away
    before = td["pose"].clone()
    td = env.step(td.set("action", torch.tensor([FORWARD])))["next"]
    assert torch.equal(td["pose"], before)
    assert td["collided"].item()
    assert not td["done"].item()
    td = env.step(td.set("action", torch.tensor([TURN_LEFT])))["next"]
    assert not td["collided"].item()


def rollout_poses(env: GridExplorerEnv, steps: int, seed: int):
    generator = torch.Generator().manual_seed(seed)
    td = env.reset()
    batch = env.batch_size[0]
    for _ in range(steps):
        action = torch.randint(0, 3, (batch,), generator=generator)
        # bias towards forward moves so robots run into walls often
        action = torch.where(torch.rand(batch, generator=generator) < 0.5, FORWARD, action)
        before = td["pose"].clone()
        td = env.step(td.set("action", action))["next"]
        yield before, action, td


def discs_hit_walls(worlds: np.ndarray, positions: np.ndarray, radius_cells: float) -> np.ndarray:
    """``[B]`` bool: :func:`disc_hits_wall` for robot ``b`` in ``worlds[b]``."""
    cells = np.floor(positions).astype(np.int64)[:, None, :] + disc_offsets(radius_cells)
    batch = np.arange(len(positions))[:, None]
    return (worlds[batch, cells[..., 0], cells[..., 1]] == OCCUPIED).any(1)


def check_rollout(env: GridExplorerEnv, steps: int, seed: int) -> None:
    params = env.params
    n = num_substeps(params)
    collisions = 0
    for before, action, td in rollout_poses(env, steps, seed):
        after, collided = td["pose"], td["collided"][:, 0]
        hits = discs_hit_walls(env.world().numpy(), after[:, :2].numpy(), params.robot_radius_cells)
        assert not hits.any(), np.flatnonzero(hits)
        forward = action == FORWARD
        assert not (collided & ~forward).any()
        target = candidate_poses(before, params)[torch.arange(len(action)), action]
        free_move = ~collided
        torch.testing.assert_close(after[free_move, :2], target[free_move, :2], atol=1e-3, rtol=0)
        turn = (after[:, 2] - target[:, 2] + math.pi) % (2 * math.pi) - math.pi
        assert turn.abs().max() < 1e-4
        # blocked: a whole number (< n) of the n sub-steps along the heading
        step = (target[collided, :2] - before[collided, :2]).double()
        moved = (after[collided, :2] - before[collided, :2]).double()
        k = (moved * step).sum(-1) / (step * step).sum(-1) * n
        assert ((k - k.round()).abs() < 1e-3).all() and (k.round() < n).all()
        torch.testing.assert_close(moved, step * k.round()[:, None] / n, atol=1e-3, rtol=0)
        collisions += int(collided.sum())
    assert collisions > 0


def test_robot_disc_never_overlaps_a_wall_in_random_rollouts() -> None:
    maps = procedural_mapset(6, seed=11)
    check_rollout(GridExplorerEnv(maps, batch_size=12, seed=3), steps=80, seed=0)
    check_rollout(GridExplorerEnv(maps, batch_size=8, params=OTHER, seed=4), steps=60, seed=1)


@pytest.mark.slow
def test_robot_disc_never_overlaps_a_wall_in_long_rollouts() -> None:
    maps = procedural_mapset(32, seed=12)
    check_rollout(GridExplorerEnv(maps, batch_size=32, seed=5), steps=600, seed=2)


def test_env_turns_left_counter_clockwise_and_right_clockwise_in_place() -> None:
    maps = procedural_mapset(2, seed=13)
    env = GridExplorerEnv(maps, batch_size=4, params=OTHER, seed=6)
    td = env.reset()
    turn = math.radians(OTHER.turn_deg)
    for action, sign in [(TURN_LEFT, 1)] * 9 + [(TURN_RIGHT, -1)] * 5:
        before = td["pose"].clone()
        td = env.step(td.set("action", torch.full((4,), action)))["next"]
        assert torch.equal(td["pose"][:, :2], before[:, :2])
        change = (td["pose"][:, 2] - before[:, 2] - sign * turn + math.pi) % (2 * math.pi)
        assert ((change - math.pi).abs() < 1e-5).all()
        assert ((td["pose"][:, 2] >= 0) & (td["pose"][:, 2] < 2 * math.pi)).all()
        assert not td["collided"].any()
