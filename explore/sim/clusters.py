"""Frontier clusters: per-block frontier statistics, their 8-connected labelling, the cluster
closest to each robot.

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
of frontier blocks, not with the map area.
:class:`~explore.transforms.frontier_tracker.FrontierTracker` keeps per-row block statistics
between steps.
"""

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from explore.sim.frontier import frontier_mask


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
