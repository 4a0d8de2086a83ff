"""Frontier clusters: per-block frontier statistics, their 8-connected labelling, the cluster
closest to each robot, and :class:`FrontierTracker`, which keeps the statistics between steps.

One implementation serves :class:`~explore.transforms.APFRewardTransform` and the classical
baselines. Definitions (frontier cells as in :mod:`explore.sim.frontier`):

* a **cluster** is an 8-connected component of frontier cells; clusters smaller than
  ``min_size`` cells are dropped. With ``block > 1`` the components are taken on a grid of
  ``block x block`` blocks instead (two blocks are connected when they are 8-neighbours and both
  hold frontier cells), so frontier pieces less than ``block`` cells apart share a cluster.
  ``block=1`` is exact; sizes and centres always count the frontier cells themselves;
* a cluster's **centre** is the mean of its cells' centres ``(row + 0.5, col + 0.5)`` in cells;
* the **closest** cluster is the one whose centre is nearest (Euclidean) to the robot.

Everything is batched over any leading dimensions and device-agnostic. Labelling runs on the
sparse set of frontier blocks (hooking and pointer jumping), so its cost grows with the number
of frontier blocks, not with the map area. :class:`FrontierTracker` keeps per-row block
statistics and refreshes only a window around each robot after a step.
"""

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from explore.sim.frontier import check_connectivity, frontier_mask, window_frontier
from explore.sim.kernels import check_kernel, numba_serves, over_rows
from explore.sim.word_window import (
    WordWindowCache,
    transform_kernels,
    word_block_stats,
    word_window,
    word_window_applies,
)


def block_stats(frontier: torch.Tensor, origin: torch.Tensor, block: int) -> torch.Tensor:
    """Per-block frontier statistics of windows whose sides are whole numbers of blocks.

    Args:
        frontier: ``[N, h, w]`` bool, ``h`` and ``w`` multiples of ``block``.
        origin: ``[N, 2]`` int64 map cell of each window's top-left corner.
        block: block side in cells.

    Returns:
        ``[N, h / block, w / block, 3]`` float32: frontier cell count, sum of their row centres,
        sum of their column centres (cells, map coordinates).
    """
    num, height, width = frontier.shape
    rows_b, cols_b = height // block, width // block
    device = frontier.device
    # one matmul sums each cell row over every block's columns: counts and local column sums
    col = torch.arange(width, device=device)
    weights = torch.zeros(width, 2 * cols_b, device=device)
    weights[col, col // block] = 1.0
    weights[col, cols_b + col // block] = col.to(torch.float32)
    per_row = frontier.to(torch.float32).view(num * height, width) @ weights
    per_row = per_row.view(num, rows_b, block, 2 * cols_b)
    row_counts = per_row[..., :cols_b]  # [N, rows_b, block, cols_b]
    local_row = torch.arange(height, device=device, dtype=torch.float32).view(rows_b, block, 1)
    count = row_counts.sum(2)
    origin_f = origin.to(torch.float32)[:, None, None, :] + 0.5
    sum_row = (row_counts * local_row).sum(2) + count * origin_f[..., 0]
    sum_col = per_row[..., cols_b:].sum(2) + count * origin_f[..., 1]
    return torch.stack([count, sum_row, sum_col], dim=-1)


def full_block_stats(frontier: torch.Tensor, block: int) -> torch.Tensor:
    """:func:`block_stats` of whole maps ``[N, H, W]`` bool, padded up to whole blocks."""
    num, height, width = frontier.shape
    pad_h, pad_w = -height % block, -width % block
    padded = F.pad(frontier, (0, pad_w, 0, pad_h))
    origin = torch.zeros(num, 2, dtype=torch.int64, device=frontier.device)
    return block_stats(padded, origin, block)


def label_components(occupied: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """8-connected components of the set cells of ``[N, h, w]`` bool grids.

    Hooking and pointer jumping on the sparse set of cells: every cell's label is the index of
    the smallest cell of its component.

    Returns:
        ``flat`` ``[K]`` int64 flat indices (into ``occupied.view(-1)``) of the set cells, in
        increasing order, and ``root`` ``[K]`` int64 position in ``flat`` of each cell's
        component representative.
    """
    num, height, width = occupied.shape
    flat = occupied.reshape(-1).nonzero().squeeze(1)
    count = flat.numel()
    device = occupied.device
    if count == 0:
        return flat, flat.clone()
    # padded coordinates: neighbours across a map edge or across rows never coincide
    pwidth = width + 2
    grid_row = flat // width
    padded = (grid_row + 1 + 2 * (grid_row // height)) * pwidth + flat % width + 1
    offsets = torch.tensor(
        [dr * pwidth + dc for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc], device=device
    )
    query = padded[:, None] + offsets
    pos = torch.searchsorted(padded, query).clamp_(max=count - 1)
    own = torch.arange(count, device=device)
    neighbours = torch.where(padded[pos] == query, pos, own[:, None]).T.contiguous()  # [8, K]
    label = own
    while True:
        # a chain of elementwise minima: amin over the short leading dim is far slower on CPU
        low = label
        for near in label[neighbours].unbind(0):
            low = torch.minimum(low, near)
        hooked = label.scatter_reduce(0, label, low, "amin")
        hooked = torch.minimum(hooked, low)
        while True:
            jumped = hooked[hooked]
            if torch.equal(jumped, hooked):
                break
            hooked = jumped
        if torch.equal(hooked, label):
            return flat, label
        label = hooked


@dataclass(frozen=True)
class FrontierClusters:
    """Frontier clusters of each batch row, padded to the largest count ``K``.

    Attributes:
        centres: ``[*B, K, 2]`` float32 ``(row, col)`` cluster centres in cells.
        sizes: ``[*B, K]`` int64 frontier cells per cluster; 0 marks padding.
    """

    centres: torch.Tensor
    sizes: torch.Tensor

    @property
    def valid(self) -> torch.Tensor:
        """``[*B, K]`` bool: the entry is a cluster (not padding)."""
        return self.sizes > 0


def clusters_from_stats(stats: torch.Tensor, min_size: int = 1) -> FrontierClusters:
    """Clusters from per-block statistics (see :func:`block_stats`).

    Args:
        stats: ``[*B, h, w, 3]`` float32 count, row-centre sum, column-centre sum per block.
        min_size: smallest cluster kept, in frontier cells.

    Returns:
        :class:`FrontierClusters` with batch shape ``*B``.
    """
    batch_shape, (height, width) = stats.shape[:-3], stats.shape[-3:-1]
    flat_stats = stats.reshape(-1, height, width, 3)
    num = flat_stats.shape[0]
    count = flat_stats[..., 0]
    flat, root = label_components(count > 0)
    per_cell = flat_stats.view(-1, 3).index_select(0, flat).to(torch.float64)
    sums = torch.zeros_like(per_cell).index_add_(0, root, per_cell)
    is_root = (root == torch.arange(root.numel(), device=root.device)) & (sums[:, 0] >= min_size)
    sums = sums[is_root]
    row = flat[is_root] // (height * width)
    per_row = torch.bincount(row, minlength=num)
    most = int(per_row.max()) if num else 0
    start = torch.cumsum(per_row, 0) - per_row
    slot = row * most + torch.arange(row.numel(), device=row.device) - start[row]
    centres = torch.zeros(num * most, 2, dtype=torch.float32, device=stats.device)
    sizes = torch.zeros(num * most, dtype=torch.int64, device=stats.device)
    centres[slot] = (sums[:, 1:] / sums[:, :1]).to(torch.float32)
    sizes[slot] = sums[:, 0].round().to(torch.int64)
    return FrontierClusters(centres.view(*batch_shape, most, 2), sizes.view(*batch_shape, most))


def frontier_clusters(
    belief: torch.Tensor, min_size: int = 1, block: int = 1, connectivity: int = 4
) -> FrontierClusters:
    """Frontier clusters of full beliefs ``[*B, H, W]`` uint8 (``block=1``: exact 8-connected).

    See the module docstring for the definitions; ``min_size`` is in frontier cells.
    """
    frontier = frontier_mask(belief, connectivity).reshape(-1, *belief.shape[-2:])
    stats = full_block_stats(frontier, block)
    return clusters_from_stats(stats.view(*belief.shape[:-2], *stats.shape[1:]), min_size)


def closest_cluster(
    clusters: FrontierClusters, position: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Centre of the cluster nearest to each robot.

    Args:
        clusters: batch shape ``*B``.
        position: ``[*B, 2]`` float ``(row, col)`` in cells.

    Returns:
        centre ``[*B, 2]`` float32 (zeros where there is none) and found ``[*B]`` bool.
    """
    dist2 = (clusters.centres - position[..., None, :].to(torch.float32)).square().sum(-1)
    dist2 = dist2.masked_fill(~clusters.valid, float("inf"))
    found = clusters.valid.any(-1)
    if dist2.shape[-1] == 0:
        return position.new_zeros(*position.shape[:-1], 2, dtype=torch.float32), found
    best = dist2.argmin(-1, keepdim=True)
    centre = clusters.centres.gather(-2, best[..., None].expand(*best.shape, 2)).squeeze(-2)
    return centre.masked_fill(~found[..., None], 0.0), found


class FrontierTracker(nn.Module):
    """Per-row frontier block statistics, refreshed only near each robot after a step.

    After a step only cells within ``update_radius_cells`` of the robot can change (the laser
    range plus one cell, for the frontier test's neighbours); :meth:`update` recomputes the
    blocks that meet that square and keeps the others. ``update_radius_cells=None`` recomputes
    every block at every update (for envs whose beliefs may change anywhere).

    The statistics ``stats`` (``[N, h, w, 3]`` float32, :func:`block_stats` of the whole maps,
    None before the first reset or update) are a registered buffer, so ``.to(device)`` and
    ``state_dict()`` see them.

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
            codes, row0 = window.codes.numpy().view(np.uint64), window.row0.numpy()
            col0, cells, stats = window.col0.numpy(), cell.numpy(), self.stats.numpy()
            over_rows(
                num,
                lambda rows: transform_kernels.refresh_block_stats(
                    codes[rows],
                    row0[rows],
                    col0[rows],
                    cells[rows],
                    radius,
                    belief.shape[1],
                    span,
                    stats[rows],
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
            lambda rows: transform_kernels.closest_cluster_centres(
                stats[rows], at[rows], min_size, goal_np[rows], found_np[rows]
            ),
        )
        return goal, found

    def clusters(self, min_size: int = 1) -> FrontierClusters:
        """Clusters of the tracked beliefs (batch ``[N]``)."""
        if self.stats is None:
            raise RuntimeError("FrontierTracker.clusters called before reset or update")
        return clusters_from_stats(self.stats, min_size)
