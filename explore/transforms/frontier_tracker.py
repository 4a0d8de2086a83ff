"""``FrontierTracker``: the frontier block statistics of every row, kept between env steps.

:class:`~explore.transforms.APFRewardTransform` needs the frontier cluster closest to each robot
after every step (:mod:`explore.sim.clusters` defines clusters and their statistics). Only the
cells near the robot change in a step, so the tracker keeps each row's block statistics and
refreshes the blocks near the robot. Its CPU kernels
(:mod:`explore.transforms.frontier_tracker_numba`) give the same statistics and goals as the
batched torch code here.
"""

import torch
from torch import nn

from explore.sim.clusters import (
    FrontierClusters,
    block_stats,
    closest_cluster,
    clusters_from_stats,
    full_block_stats,
)
from explore.sim.frontier import check_connectivity, frontier_mask, window_frontier
from explore.sim.kernels import check_kernel, numba_serves, over_rows, rows_of
from explore.sim.word_window import (
    WordWindowCache,
    word_block_stats,
    word_window,
    word_window_applies,
)
from explore.transforms import frontier_tracker_numba


class FrontierTracker(nn.Module):
    """Per-row frontier block statistics, refreshed only near each robot after a step.

    After a step only cells within ``update_radius_cells`` of the robot can change (the laser
    range plus one cell, for the frontier test's neighbours); :meth:`update` recomputes the
    blocks that meet that square and keeps the others. ``update_radius_cells=None`` recomputes
    every block at every update (for envs whose beliefs may change anywhere).

    The statistics ``stats`` (``[N, h, w, 3]`` float32,
    :func:`~explore.sim.clusters.block_stats` of the whole maps, None before the first reset or
    update) are a registered buffer, so ``.to(device)`` and ``state_dict()`` see them.

    Args:
        block: block side in cells for clustering (see the module docstring).
        connectivity: 4 or 8, for the unknown-neighbour test.
        update_radius_cells: half-side of the square refreshed around the robot, or None.
        word_windows: the env step's shared :class:`~explore.sim.word_window.WordWindowCache`
            (8-cell blocks read their cells from its window); None computes the window alone.
        kernel: :data:`~explore.sim.kernels.KERNELS`: what refreshes 8-cell blocks and
            finds the closest cluster (:meth:`closest`); the results are the same.
    """

    def __init__(
        self,
        block: int = 4,
        connectivity: int = 4,
        update_radius_cells: int | None = None,
        word_windows: WordWindowCache | None = None,
        kernel: str = "auto",
    ) -> None:
        super().__init__()
        check_connectivity(connectivity)
        check_kernel(kernel)
        if block < 1:
            raise ValueError(f"block must be >= 1, got {block}")
        if update_radius_cells is not None and update_radius_cells < 0:
            raise ValueError(f"update_radius_cells must be >= 0 or None, got {update_radius_cells}")
        self.block = block
        self.connectivity = connectivity
        self.update_radius_cells = update_radius_cells
        self.word_windows = word_windows
        self.kernel = kernel
        self.stats: torch.Tensor | None
        self.register_buffer("stats", None)

    def extra_repr(self) -> str:
        return (
            f"block={self.block}, connectivity={self.connectivity}, "
            f"update_radius_cells={self.update_radius_cells}, kernel={self.kernel!r}"
        )

    def _full(self, belief: torch.Tensor) -> torch.Tensor:
        return full_block_stats(frontier_mask(belief, self.connectivity), self.block)

    def matches(self, belief: torch.Tensor) -> bool:
        """Whether the state was built for beliefs of this ``[N, H, W]`` shape and device."""
        if self.stats is None or self.stats.device != belief.device:
            return False
        num, height, width = belief.shape
        block = self.block
        return self.stats.shape[:3] == (num, -(-height // block), -(-width // block))

    def reset(self, belief: torch.Tensor, rows: torch.Tensor | None = None) -> None:
        """Recompute the rows flagged by ``rows`` ``[N]`` bool (all rows if None or no state)."""
        if rows is None or not self.matches(belief):
            self.stats = self._full(belief)
        elif bool(rows.any()):
            index = rows.nonzero().squeeze(1)
            self.stats[index] = self._full(belief[index])

    def update(
        self, belief: torch.Tensor, position: torch.Tensor, source: torch.Tensor | None = None
    ) -> None:
        """Refresh the blocks near each robot.

        Args:
            belief: ``[N, H, W]`` uint8 beliefs after the step.
            position: ``[N, 2]`` float ``(row, col)`` in cells, robots after the step.
            source: the belief tensor as its tensordict holds it: the key under which the
                shared ``word_windows`` keeps this step's window (default ``belief``).
        """
        radius = self.update_radius_cells
        if radius is None or not self.matches(belief):
            self.stats = self._full(belief)
            return
        num, rows_b, cols_b, _ = self.stats.shape
        block = self.block
        if block == 8 and word_window_applies(belief, radius + 8):
            self._update_words(belief, position, source)
            return
        span = (min(rows_b, 2 * radius // block + 2), min(cols_b, 2 * radius // block + 2))
        cell = torch.floor(position).to(torch.int64)
        first = torch.div(cell - radius, block, rounding_mode="floor")
        limit = torch.tensor([rows_b - span[0], cols_b - span[1]], device=belief.device)
        first = torch.minimum(first.clamp(min=0), limit)
        origin = first * block
        _, frontier = window_frontier(
            belief, origin, (span[0] * block, span[1] * block), self.connectivity
        )
        stats = block_stats(frontier, origin, block)
        device = belief.device
        block_rows = first[:, :1] + torch.arange(span[0], device=device)
        block_cols = first[:, 1:] + torch.arange(span[1], device=device)
        base = torch.arange(num, device=device)[:, None, None] * rows_b + block_rows[:, :, None]
        index = base * cols_b + block_cols[:, None, :]
        self.stats.view(-1, 3).index_copy_(0, index.view(-1), stats.view(-1, 3))

    def _update_words(
        self, belief: torch.Tensor, position: torch.Tensor, source: torch.Tensor | None
    ) -> None:
        """:meth:`update` of 8-cell blocks, read from a
        :func:`~explore.sim.word_window.word_window` of the cells around each robot."""
        radius = self.update_radius_cells
        num, rows_b, cols_b, _ = self.stats.shape
        cell = torch.floor(position).to(torch.int64)
        window = word_window(
            belief, cell, radius + 8, self.connectivity, self.word_windows, source, self.kernel
        )
        span = min(max(rows_b, cols_b), 2 * radius // 8 + 2)
        if numba_serves(self.kernel, belief.device):
            arrays, cells, stats = window.arrays(), cell.numpy(), self.stats.numpy()
            over_rows(
                num,
                lambda rows: frontier_tracker_numba.refresh_block_stats(
                    rows_of(arrays, rows), cells[rows], radius, belief.shape[1], span, stats[rows]
                ),
            )
            return
        limit = torch.tensor([rows_b - 1, cols_b - 1], device=belief.device)
        first = torch.div(cell - radius, 8, rounding_mode="floor").clamp(min=0)
        last = torch.minimum(torch.div(cell + radius, 8, rounding_mode="floor"), limit)
        stats, blocks = word_block_stats(window, first, last, span, belief.shape[1])
        base = torch.arange(num, device=belief.device)[:, None, None] * rows_b
        index = (base + blocks[:, 0, :, None]) * cols_b + blocks[:, 1, None, :]
        self.stats.view(-1, 3).index_copy_(0, index.view(-1), stats.view(-1, 3))

    def closest(
        self, position: torch.Tensor, min_size: int = 1
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:func:`closest_cluster` of :meth:`clusters` ``(min_size)`` to ``[N, 2]`` float32
        positions (cells): centres ``[N, 2]`` float32 and found ``[N]`` bool."""
        if self.stats is None:
            raise RuntimeError("FrontierTracker.closest called before reset or update")
        if not numba_serves(self.kernel, self.stats.device):
            return closest_cluster(self.clusters(min_size), position)
        num = self.stats.shape[0]
        goal = torch.empty(num, 2, dtype=torch.float32)
        found = torch.empty(num, dtype=torch.bool)
        stats = self.stats.contiguous().numpy()
        at = position.to(torch.float32).contiguous().numpy()
        goal_np, found_np = goal.numpy(), found.numpy()
        over_rows(
            num,
            lambda rows: frontier_tracker_numba.closest_cluster_centres(
                stats[rows], at[rows], min_size, goal_np[rows], found_np[rows]
            ),
        )
        return goal, found

    def clusters(self, min_size: int = 1) -> FrontierClusters:
        """Clusters of the tracked beliefs (batch ``[N]``)."""
        if self.stats is None:
            raise RuntimeError("FrontierTracker.clusters called before reset or update")
        return clusters_from_stats(self.stats, min_size)
