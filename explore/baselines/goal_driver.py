"""Drive the robots to goals chosen from outside, on the planners' motion core.

:class:`GoalDriver` is the planning core of :mod:`explore.baselines.motion_planners` with its
objective taken out: :meth:`GoalDriver.candidates` lists each row's candidate goals (the ``K``
frontier clusters nearest to the robot along its path, with their features, the cluster that
``nearest_frontier`` would go to first), the caller picks
one per row (:meth:`GoalDriver.choose`), and :meth:`GoalDriver.act` gives the actions that drive
there, step by step, until the goal ends (kernels: :mod:`explore.baselines.goal_rows`). It reads
only the belief, the pose and the collision flag, never the true map.
"""

from dataclasses import dataclass

import numpy as np
import torch

from explore.baselines.goal_rows import (
    FEATURES,
    MAX_CANDIDATES,
    GoalState,
    candidate_rows,
    drive_rows,
    gains_at,
    goal_state,
)
from explore.baselines.motion_planners import (
    NearestFrontierPlanner,
    NearestFrontierSettings,
    prior_array,
)
from explore.baselines.motion_rows import (
    RowMemo,
    RowState,
    ScratchByThread,
    row_memo,
    row_state,
)
from explore.baselines.settings_checks import check_within
from explore.sim.kernels import over_rows
from explore.sim.params import SimParams


@dataclass
class GoalDriverSettings(NearestFrontierSettings):
    """Settings of :class:`GoalDriver`: the planners' (search, timeout, blacklist, smallest
    cluster) and the number of candidates."""

    max_candidates: int = 8
    """candidate goals listed per row (the nearest clusters along the path), at most 127"""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_within(self, "max_candidates", 1, MAX_CANDIDATES)


class GoalDriver:
    """Candidate goals and the motion that reaches them, for ``B`` rows (module docstring).

    Args:
        params: the env's simulator parameters.
        settings: :class:`GoalDriverSettings` (None: the defaults).

    Use, per decision: ``features, mask = driver.candidates(belief, pose, rows)``; then
    ``driver.choose(goal, rows)``; then, every env step, ``action = driver.act(belief, pose,
    collided)`` and step the rows where ``action >= 0`` until :attr:`driving` is all False.
    """

    num_features = len(FEATURES)

    def __init__(self, params: SimParams, settings: GoalDriverSettings | None = None) -> None:
        settings = GoalDriverSettings() if settings is None else settings
        core = NearestFrontierPlanner(params, settings)  # the planners' constants and tables
        self.params, self.settings = params, settings
        self.tables, self._config = core.tables, core._config
        self.max_candidates = settings.max_candidates
        self._state: RowState | None = None
        self._memo: RowMemo | None = None
        self._goals: GoalState | None = None
        self._scratch: ScratchByThread | None = None

    # ------------------------------------------------------------------ state
    def _ensure_state(self, num: int, height: int, width: int) -> None:
        if self._state is not None and self._state.fits.shape == (num, height, width):
            return
        if height * width * self.tables.num_headings >= 1 << 23:
            raise ValueError(f"maps of {height}x{width} cells are too large for the goal driver")
        self._state = row_state(num, height, width)
        self._memo = row_memo(num, self.tables.num_headings)
        self._goals = goal_state(num, height, width, self.max_candidates)
        self._scratch = ScratchByThread(
            height, width, self.tables.num_headings, self.settings.max_expansions
        )

    def _listed(self, what: str) -> GoalState:
        """The goal state, once :meth:`candidates` has made it."""
        if self._goals is None:
            raise RuntimeError(f"GoalDriver.{what} needs candidates: call candidates() first")
        return self._goals

    def stop(self, mask: torch.Tensor) -> None:
        """End the goals of the rows flagged by ``mask`` ``[B]`` bool (their episode ends)."""
        self._listed("stop").driving[mask.reshape(-1).cpu().numpy().astype(bool)] = False

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Forget the layers, blacklist, plan and goal of the rows flagged by ``mask`` ``[B]``
        bool (all rows if None); their next :meth:`candidates` starts afresh."""
        if self._state is None:
            return
        rows = slice(None) if mask is None else mask.reshape(-1).cpu().numpy().astype(bool)
        self._state.reset[rows] = True
        self._goals.goal[rows] = -1
        self._goals.target[rows] = -1
        self._goals.fresh[rows] = False
        self._goals.driving[rows] = False

    @property
    def driving(self) -> torch.Tensor:
        """``[B]`` bool: the row's goal has not ended (all False before the first choice)."""
        if self._goals is None:
            return torch.zeros(0, dtype=torch.bool)
        return torch.from_numpy(self._goals.driving.copy())

    @property
    def goal_cells(self) -> torch.Tensor:
        """``[B, K]`` int64 each listed candidate's cell nearest to the robot along its path
        (flat over the ``H x W`` canvas), -1 past the candidates listed."""
        return torch.from_numpy(self._listed("goal_cells").cell.copy())

    @property
    def targets(self) -> torch.Tensor:
        """``[B]`` int64 the unknown cell (flat over the canvas) that each row's latest goal
        was planned to reveal, -1 where it had no plan."""
        return torch.from_numpy(self._listed("targets").target.copy())

    def gains_at(
        self, belief: torch.Tensor, free_prior: torch.Tensor, cells: torch.Tensor
    ) -> torch.Tensor:
        """``[B, K]`` float32 the expected new area (m^2) within laser range of each cell of
        ``cells [B, K]`` int64 (flat, -1: none, 0 there), each unknown cell of ``belief
        [B, H, W]`` counted by ``free_prior [B, H, W]``'s probability of free, as the
        ``gain_m2`` feature counts it (:func:`~explore.baselines.goal_rows.gains_at`)."""
        prior = prior_array(free_prior, belief.shape)
        gains = np.zeros(tuple(cells.shape), dtype=np.float32)
        gains_at(
            np.ascontiguousarray(belief.cpu().numpy()),
            prior,
            np.ascontiguousarray(cells.to("cpu", torch.int64).numpy()),
            self._config.range_cells,
            self._config.cell_m,
            gains,
        )
        return torch.from_numpy(gains)

    # ------------------------------------------------------------- decisions
    def _inputs(self, belief: torch.Tensor, pose: torch.Tensor):
        """Numpy ``belief [B, H, W]`` uint8, padded ``pos [B, 2]`` float32, ``heading [B]``
        int64 index and ``angle [B]`` float64 rad, as the kernels read them."""
        num, height, width = belief.shape
        self._ensure_state(num, height, width)
        pose = pose.to("cpu", torch.float32)
        pos = (pose[:, :2] + float(self.tables.margin)).numpy()
        turns = torch.round(pose[:, 2] / self.params.turn_rad).to(torch.int64)
        heading = (turns % self.params.num_headings).numpy()
        angle = (heading * self.params.turn_rad).astype(np.float64)
        return np.ascontiguousarray(belief.cpu().numpy()), pos, heading, angle

    def _rows(self, rows: torch.Tensor | None, num: int) -> np.ndarray:
        if rows is None:
            return np.arange(num, dtype=np.int64)
        return rows.reshape(-1).to("cpu", torch.int64).numpy()

    def candidates(
        self,
        belief: torch.Tensor,
        pose: torch.Tensor,
        rows: torch.Tensor | None = None,
        free_prior: torch.Tensor | None = None,
        planner_only: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """List the candidate goals of ``rows`` (all rows if None) and forget their goals.

        Args:
            belief: ``[B, H, W]`` uint8; pose: ``[B, 3]`` (see :mod:`explore.contract`).
            rows: ``[R]`` int64 distinct rows.
            free_prior: ``[B, H, W]`` float32 probability of free, that the gain feature counts
                over unknown cells (None: each unknown cell counts 1).
            planner_only: ``[B]`` bool rows that will choose candidate 0 (rollouts that
                follow ``nearest_frontier``): each lists only the cluster of its planned
                viewing pose, flagged ``nearest_pose`` and with no other feature, which moves
                the same at a fraction of the cost (None: no row).

        Returns:
            ``features [B, K, F]`` float32 (:data:`~explore.baselines.goal_rows.FEATURES`,
            :func:`~explore.baselines.goal_rows.candidate_rows`; 0 outside ``rows`` and past
            the candidates listed) and ``mask [B, K]`` bool: True exactly where a candidate is
            listed; the candidates are in order of path length, except that the cluster of the
            nearest viewing pose (``nearest_pose`` 1) comes first: always choosing 0 is
            ``nearest_frontier``.
        """
        belief_np, pos, heading, angle = self._inputs(belief, pose)
        num, height, width = belief_np.shape
        prior = prior_array(free_prior, belief.shape)
        rows_np = self._rows(rows, num)
        quick = np.zeros(num, dtype=bool)
        if planner_only is not None:
            quick = planner_only.reshape(-1).cpu().numpy().astype(bool)
        features = np.zeros((num, self.max_candidates, self.num_features), dtype=np.float32)
        mask = np.zeros((num, self.max_candidates), dtype=bool)
        goals = self._goals
        goals.goal[rows_np], goals.fresh[rows_np], goals.driving[rows_np] = -1, False, False

        def run(part: slice) -> None:
            scratch, stamp = self._scratch.mine()
            stamp[0] = candidate_rows(
                belief_np,
                prior,
                pos,
                heading,
                angle,
                rows_np[part],
                quick,
                self._state,
                self._memo,
                goals,
                self.tables,
                self._config,
                scratch,
                stamp[0],
                features,
                mask,
            )

        over_rows(rows_np.shape[0], run)
        return torch.from_numpy(features), torch.from_numpy(mask)

    def choose(self, goal: torch.Tensor, rows: torch.Tensor | None = None) -> None:
        """Give each row of ``rows`` (all if None) the goal ``goal [B]`` int64, an index into
        its latest candidates; an index that names no candidate (-1, or past those listed)
        makes the row turn in place for one step."""
        num = self._listed("choose").goal.shape[0]
        rows_np = self._rows(rows, num)
        goal_np = goal.reshape(-1).to("cpu", torch.int64).numpy()[rows_np]
        listed = (goal_np >= 0) & (goal_np < self._goals.count[rows_np])
        self._goals.goal[rows_np] = np.where(listed, goal_np, -1)
        self._goals.fresh[rows_np] = True
        self._goals.driving[rows_np] = True

    def act(
        self,
        belief: torch.Tensor,
        pose: torch.Tensor,
        collided: torch.Tensor | None = None,
        rows: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """One step towards the goal of every row still :attr:`driving`
        (:func:`~explore.baselines.goal_rows.drive_rows`), or of those among ``rows``.

        Args:
            belief: ``[B, H, W]`` uint8; pose: ``[B, 3]``; collided: ``[B, 1]`` bool the last
                forward move collided (None: no collision).
            rows: ``[B]`` bool the rows to step (None: all); the others are left as they are.

        Returns:
            ``[B]`` int64 actions; -1 for rows that take no step (not driving, or whose goal
            ended now).
        """
        belief_np, pos, heading, _ = self._inputs(belief, pose)
        num, height, width = belief_np.shape
        if collided is None:
            collided_np = np.zeros(num, dtype=bool)
        else:
            collided_np = collided.reshape(-1).cpu().numpy().astype(bool)
        driving = self._goals.driving
        if rows is not None:
            driving = driving & rows.reshape(-1).cpu().numpy().astype(bool)
        rows_np = np.flatnonzero(driving).astype(np.int64)
        action = np.full(num, -1, dtype=np.int64)

        def run(part: slice) -> None:
            scratch, stamp = self._scratch.mine()
            stamp[0] = drive_rows(
                belief_np,
                pos,
                heading,
                collided_np,
                rows_np[part],
                self._state,
                self._memo,
                self._goals,
                self.tables,
                self._config,
                scratch,
                stamp[0],
                action,
            )

        over_rows(rows_np.shape[0], run)
        return torch.from_numpy(action)
