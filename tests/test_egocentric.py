"""The egocentric crop: robot at pixel (C/2, C/2), crop row 0 straight ahead, right is +column.

Convention (explore.contract): pixel ``(i, j)`` shows the cell ``32 - i`` cells ahead of the robot
and ``j - 32`` cells to its right. A left turn of 90 degrees makes the old left the new ahead and
the old ahead the new right: a cell at (ahead a, right r) moves to (ahead -r, right a), so old
pixel ``(i, j)`` = (a = 32 - i, r = j - 32) becomes new pixel ``(32 - (-r), 32 + a) = (j, 64 - i)``.
"""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from explore.contract import FREE, OCCUPIED, TURN_LEFT, UNKNOWN
from explore.envs import GridExplorerEnv
from explore.maps import MapSet, procedural_mapset
from explore.sim.egocentric import crop_offsets, egocentric_crop
from explore.sim.geometry import disc_offsets
from explore.sim.params import SimParams

PRESET = SimParams()
SIDE = 160  # synthetic grids: SIDE x SIDE, robot at (80, 80)
ROBOT = (80, 80)


def crop_of(grid: np.ndarray, heading_idx: int, params: SimParams = PRESET) -> np.ndarray:
    """The ``[C, C]`` crop of ``grid`` for a robot at ``ROBOT`` facing ``heading_idx``."""
    width = grid.shape[1]
    offsets = crop_offsets(params)
    table = (offsets[..., 0] * width + offsets[..., 1]).flatten(1)
    robot = torch.tensor([ROBOT[0] * width + ROBOT[1]])
    flat = torch.from_numpy(np.ascontiguousarray(grid)).view(-1)
    return egocentric_crop(flat, robot, torch.tensor([heading_idx]), table)[0, 0].numpy()


def random_belief(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 3, (SIDE, SIDE)).astype(np.uint8)


@pytest.mark.parametrize("heading", range(PRESET.num_headings))
def test_left_quarter_turn_rotates_the_crop(heading: int) -> None:
    belief = random_belief(heading)  # asymmetric everywhere
    old = crop_of(belief, heading)
    new = crop_of(belief, (heading + 3) % PRESET.num_headings)  # 3 x 30 = 90 degrees left
    i, j = np.meshgrid(np.arange(1, 64), np.arange(64), indexing="ij")
    mismatch = new[j, 64 - i] != old[i, j]
    moved = np.argwhere(mismatch) + [1, 0]
    assert not mismatch.any(), f"old pixels (i, j) not found at (j, 64 - i): {moved.tolist()}"


@pytest.mark.parametrize(
    "heading, ahead_step, right_step",
    [(0, (0, 1), (1, 0)), (3, (-1, 0), (0, 1)), (6, (0, -1), (-1, 0)), (9, (1, 0), (0, -1))],
    ids=["east", "north", "west", "south"],
)
def test_crop_puts_the_robot_at_the_centre_ahead_up_and_right_right(
    heading: int, ahead_step: tuple, right_step: tuple
) -> None:
    for ahead, right, pixel in [
        (0, 0, (32, 32)),
        (10, 0, (22, 32)),
        (0, 5, (32, 37)),
        (-7, -3, (39, 29)),
        (31, 31, (1, 63)),
    ]:
        grid = np.full((SIDE, SIDE), FREE, dtype=np.uint8)
        r = ROBOT[0] + ahead * ahead_step[0] + right * right_step[0]
        c = ROBOT[1] + ahead * ahead_step[1] + right * right_step[1]
        grid[r, c] = OCCUPIED
        crop = crop_of(grid, heading)
        assert list(zip(*np.nonzero(crop == OCCUPIED), strict=True)) == [pixel], (ahead, right)


def test_crop_scale_spreads_the_map_over_the_crop() -> None:
    params = SimParams(crop_m=8.0)  # 2 cells per pixel
    grid = np.full((SIDE, SIDE), FREE, dtype=np.uint8)
    grid[ROBOT[0], ROBOT[1] + 10] = OCCUPIED  # 10 cells east = 5 pixels ahead
    crop = crop_of(grid, 0, params)
    assert crop[27, 32] == OCCUPIED
    assert (crop == OCCUPIED).sum() == 1


# --------------------------------------------------------------------------- in the env
def slit_maps() -> MapSet:
    """The disc fits at exactly one cell, (20, 12); a one-cell slit runs east of it to a wall at
    (20, 22), 10 cells east of the robot."""
    grid = np.full((41, 41), OCCUPIED, dtype=np.uint8)
    disc = disc_offsets(PRESET.robot_radius_cells)
    grid[20 + disc[:, 0], 12 + disc[:, 1]] = FREE
    grid[20, 12:22] = FREE
    return MapSet.from_grids([grid], ["slit"], PRESET.cell_size_m, PRESET.robot_radius_m)


def reset_with(env: GridExplorerEnv, map_index, start_seed):
    batch = env.batch_size[0]
    choice = {
        "start_map": torch.as_tensor(map_index, dtype=torch.int64).reshape(batch, 1),
        "start_seed": torch.as_tensor(start_seed, dtype=torch.int64).reshape(batch, 1),
    }
    return env.reset(TensorDict(choice, batch_size=[batch]))


def test_env_crop_shows_a_wall_ten_cells_east_at_row_22_when_facing_east() -> None:
    env = GridExplorerEnv(slit_maps(), batch_size=1, seed=0)
    for seed in range(500):
        td = reset_with(env, [0], [seed])
        if td["pose"][0, 2] == 0.0:
            break
    else:
        raise AssertionError("no start seed faces east")
    assert td["pose"][0, :2].tolist() == [20.5, 12.5]
    crop = td["local_map"][0, 0]
    assert crop[22, 32] == OCCUPIED
    assert (crop[23:33, 32] == FREE).all()
    assert (crop[:22, 32] == UNKNOWN).all()  # nothing seen through the wall


def test_env_crop_is_the_belief_around_the_robot() -> None:
    maps = procedural_mapset(3, seed=5)
    env = GridExplorerEnv(maps, batch_size=6, seed=1)
    td = env.reset()
    generator = torch.Generator().manual_seed(0)
    pad = 60
    for _ in range(15):
        belief = torch.nn.functional.pad(td["belief"], (pad, pad, pad, pad), value=UNKNOWN)
        for b in range(6):
            row, col, heading = td["pose"][b].tolist()
            cell = (math.floor(row) + pad, math.floor(col) + pad)
            h = round(heading / PRESET.turn_rad) % PRESET.num_headings
            offsets = crop_offsets(PRESET)[h]
            expected = belief[b][cell[0] + offsets[..., 0], cell[1] + offsets[..., 1]]
            assert torch.equal(td["local_map"][b, 0], expected), b
        action = torch.randint(0, 3, (6,), generator=generator)
        td = env.step(td.set("action", action))["next"]


def test_env_crop_turns_with_the_robot() -> None:
    maps = procedural_mapset(2, seed=9)
    env = GridExplorerEnv(maps, batch_size=8, seed=2)
    td = reset_with(env, [0, 1] * 4, list(range(8)))
    old = td["local_map"][:, 0].clone()
    for _ in range(3):
        td = env.step(td.set("action", torch.full((8,), TURN_LEFT)))["next"]
    new = td["local_map"][:, 0]
    i, j = torch.meshgrid(torch.arange(1, 64), torch.arange(64), indexing="ij")
    known = old[:, i, j] != UNKNOWN  # known cells keep their value, so they must reappear
    assert known.any()
    assert torch.equal(new[:, j, 64 - i][known], old[:, i, j][known])
