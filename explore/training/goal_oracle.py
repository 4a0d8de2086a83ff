"""A true-map oracle over the goal env's candidates: labels to learn from, and a ceiling.

:class:`TrueGainOracle` picks, among the candidates listed (the nearest viewing pose's cluster
first, then the others nearest first), the first whose expected new area under the *true* map
(the unknown cells within laser range of its nearest cell that are free on the true map) is at
least ``min_gain_m2``; candidate 0 when none is. It is the goal-level form of the best oracle
rule of ``docs/studies/prior_ceiling.md`` (``nearest_frontier`` over the clusters worth a visit
under the true map). It reads the true map: its choices are training labels (DQfD's margin
loss) and a measured ceiling, never a policy to ship.
"""

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from explore.baselines.goal_driver import GoalDriver
from explore.contract import BELIEF_KEY, FREE, GOAL_CELLS_KEY, GOAL_MASK_KEY

ORACLE_GOAL_KEY = "oracle_goal"
"""``[B]`` int64: the oracle's candidate, where :class:`TrueGainOracle` writes it for learning."""


class TrueGainOracle(TensorDictModuleBase):
    """The oracle's choice (module docstring): reads ``belief [B, H, W]``, ``goal_cells
    [B, K]`` and ``goal_mask [B, K]``, writes ``out_key`` ``[B]`` int64.

    Args:
        world: returns the true maps of the rows, ``[B, H, W]`` uint8 (e.g.
            :meth:`GridExplorerEnv.world`).
        driver: the goal driver whose gain it counts (its laser range and cell size).
        min_gain_m2: the true new area a candidate must promise, m^2.
        out_key: where the choice goes (``action`` to act, :data:`ORACLE_GOAL_KEY` to label).
    """

    def __init__(
        self,
        world: Callable[[], torch.Tensor],
        driver: GoalDriver,
        min_gain_m2: float = 1.0,
        out_key: str = ORACLE_GOAL_KEY,
    ) -> None:
        super().__init__()
        if min_gain_m2 < 0:
            raise ValueError(f"min_gain_m2 must be at least 0, got {min_gain_m2}")
        self.world, self.driver, self.min_gain_m2 = world, driver, min_gain_m2
        self.in_keys = [BELIEF_KEY, GOAL_CELLS_KEY, GOAL_MASK_KEY]
        self.out_keys = [out_key]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        belief = tensordict.get(BELIEF_KEY)
        free = (self.world() == FREE).to(torch.float32)
        gains = self.driver.gains_at(belief, free, tensordict.get(GOAL_CELLS_KEY))
        worth = (gains >= self.min_gain_m2) & tensordict.get(GOAL_MASK_KEY).cpu()
        choice = torch.where(worth.any(1), worth.to(torch.int8).argmax(1), 0)
        tensordict.set(self.out_keys[0], choice.to(torch.int64).to(belief.device))
        return tensordict


class FollowOracle(TensorDictModuleBase):
    """The oracle's demonstrations: while fewer than ``decisions`` decisions have been taken
    (counted by :meth:`step`), ``action`` becomes the oracle's label :data:`ORACLE_GOAL_KEY`;
    afterwards it passes ``action`` on unchanged."""

    def __init__(self, decisions: int) -> None:
        super().__init__()
        self.in_keys = [ORACLE_GOAL_KEY, "action"]
        self.out_keys = ["action"]
        self.decisions, self.taken = decisions, 0

    def step(self, count: int) -> None:
        """Count ``count`` more decisions taken."""
        self.taken += count

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.taken < self.decisions:
            tensordict.set("action", tensordict.get(ORACLE_GOAL_KEY).clone())
        return tensordict
