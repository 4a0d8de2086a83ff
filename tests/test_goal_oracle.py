"""The true-map oracle over the goal candidates: its gain counts the unknown cells that the true
map has free within laser range, it picks the first candidate that promises enough, and its
demonstrations last as long as asked."""

import math

import numpy as np
import torch
from tensordict import TensorDict

from explore.baselines.goal_driver import GoalDriver
from explore.contract import BELIEF_KEY, FREE, GOAL_CELLS_KEY, GOAL_MASK_KEY, OCCUPIED, UNKNOWN
from explore.sim.params import SimParams
from explore.training.goal_oracle import ORACLE_GOAL_KEY, FollowOracle, TrueGainOracle

PARAMS = SimParams(coverage_threshold=None)
H, W = 120, 200


def scene() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``belief [1, H, W]``: known free on the left third, unknown elsewhere; ``world``: free
    only in a room around the cell ``(60, 150)``; three candidate cells along row 60."""
    belief = torch.full((1, H, W), UNKNOWN, dtype=torch.uint8)
    belief[0, :, :60] = FREE
    world = torch.full((1, H, W), OCCUPIED, dtype=torch.uint8)
    world[0, :, :60] = FREE
    world[0, 40:80, 130:170] = FREE
    cells = torch.tensor([[60 * W + 62, 60 * W + 100, 60 * W + 150]])
    return belief, world, cells


def test_the_gain_counts_the_unknown_cells_free_on_the_true_map_within_range() -> None:
    belief, world, cells = scene()
    driver = GoalDriver(PARAMS)
    free = (world == FREE).to(torch.float32)
    gains = driver.gains_at(belief, free, cells)
    rows, cols = np.mgrid[:H, :W]
    radius = PARAMS.laser_range_cells
    for j, cell in enumerate(cells[0].tolist()):
        near = (rows - cell // W) ** 2 + (cols - cell % W) ** 2 <= radius**2
        count = (near & (belief[0].numpy() == UNKNOWN) & free[0].numpy().astype(bool)).sum()
        assert math.isclose(gains[0, j].item(), count * PARAMS.cell_size_m**2, rel_tol=1e-5)
    assert gains[0, 0] == 0 and gains[0, 2] > 1.0  # nothing free to find next to the known part


def test_the_oracle_picks_the_first_candidate_that_promises_enough() -> None:
    belief, world, cells = scene()
    oracle = TrueGainOracle(lambda: world, GoalDriver(PARAMS), min_gain_m2=1.0)
    td = TensorDict(
        {BELIEF_KEY: belief, GOAL_CELLS_KEY: cells, GOAL_MASK_KEY: torch.ones(1, 3, dtype=bool)},
        batch_size=[1],
    )
    assert oracle(td)[ORACLE_GOAL_KEY].tolist() == [2]
    td[GOAL_MASK_KEY] = torch.tensor([[True, True, False]])  # the room's candidate not listed
    assert oracle(td)[ORACLE_GOAL_KEY].tolist() == [0]


def test_the_demonstrations_last_the_decisions_asked_then_the_policy_acts() -> None:
    follow = FollowOracle(decisions=4)
    td = TensorDict({ORACLE_GOAL_KEY: torch.tensor([3, 1]), "action": torch.tensor([0, 0])}, [2])
    assert follow(td.clone())["action"].tolist() == [3, 1]
    follow.step(4)
    assert follow(td.clone())["action"].tolist() == [0, 0]
