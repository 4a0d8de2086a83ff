"""Frontier cells, their 8-connected clusters and the cluster closest to each robot.

One implementation serves :class:`~explore.transforms.GlobalMapTransform`,
:class:`~explore.transforms.APFRewardTransform` and the classical baselines.

Definitions (cell values from :mod:`explore.contract`):

* a **frontier cell** is a known ``FREE`` cell with at least one ``UNKNOWN`` neighbour; the
  neighbourhood is 4-connected by default (``connectivity=8`` adds the diagonals). Cells outside
  the map are not unknown, so the map border never makes a frontier;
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

import math
import sys
import weakref
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from explore.contract import FREE, OCCUPIED, UNKNOWN
from explore.sim.params import SimParams

OUTSIDE = 255
"""Value of cells outside the map in :func:`gather_windows`: neither unknown, free nor occupied."""


def update_radius_for(params: SimParams) -> int:
    """Half-side in cells of the square around the robot where one step of
    :class:`~explore.envs.GridExplorerEnv` can change a cell's frontier status: the laser range
    (cells are revealed up to ``ceil(range)`` cells from the robot's cell) plus one neighbour."""
    return math.ceil(params.laser_range_cells) + 2


def _check_belief(belief: torch.Tensor) -> None:
    if belief.dtype != torch.uint8 or belief.ndim < 2:
        raise ValueError(
            f"belief must be a [*B, H, W] uint8 tensor, got shape {tuple(belief.shape)} "
            f"and dtype {belief.dtype}"
        )


def _frontier_inner(cells: torch.Tensor, connectivity: int) -> torch.Tensor:
    """``[N, h + 2, w + 2]`` uint8 cells with a one-cell halo -> ``[N, h, w]`` bool frontier."""
    unknown = cells == UNKNOWN
    near = unknown[:, :-2, 1:-1] | unknown[:, 2:, 1:-1]
    near |= unknown[:, 1:-1, :-2]
    near |= unknown[:, 1:-1, 2:]
    if connectivity == 8:
        near |= unknown[:, :-2, :-2]
        near |= unknown[:, :-2, 2:]
        near |= unknown[:, 2:, :-2]
        near |= unknown[:, 2:, 2:]
    return near & (cells[:, 1:-1, 1:-1] == FREE)


def _check_connectivity(connectivity: int) -> None:
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")


def frontier_mask(belief: torch.Tensor, connectivity: int = 4) -> torch.Tensor:
    """Frontier cells of every belief (full maps).

    Args:
        belief: ``[*B, H, W]`` uint8 (``UNKNOWN`` / ``FREE`` / ``OCCUPIED``).
        connectivity: 4 (edge neighbours) or 8 (with diagonals) for the unknown-neighbour test.

    Returns:
        ``[*B, H, W]`` bool.
    """
    _check_belief(belief)
    _check_connectivity(connectivity)
    flat = belief.reshape(-1, *belief.shape[-2:])
    padded = F.pad(flat, (1, 1, 1, 1), value=OUTSIDE)
    return _frontier_inner(padded, connectivity).view(belief.shape)


def gather_cells(
    grid: torch.Tensor,
    rows: torch.Tensor,
    cols: torch.Tensor,
    fill: int = OUTSIDE,
    grid_index: torch.Tensor | None = None,
) -> torch.Tensor:
    """Copy the cells at the crossings of given rows and columns; cells off the grid read
    ``fill``.

    Args:
        grid: ``[N, H, W]`` uint8.
        rows: ``[M, h]`` int64 row of each window row (may lie outside the grid).
        cols: ``[M, w]`` int64 column of each window column (may lie outside the grid).
        grid_index: ``[M]`` int64 grid of each window; None means window ``m`` reads grid ``m``.

    Returns:
        ``[M, h, w]`` uint8, ``out[m, i, j] = grid[grid_index[m], rows[m, i], cols[m, j]]``.
    """
    num, height, width = grid.shape
    if grid_index is None:
        grid_index = torch.arange(num, device=grid.device)
    row_index = grid_index[:, None] * height + rows.clamp(0, height - 1)
    band = grid.reshape(num * height, width).index_select(0, row_index.view(-1))
    band = band.view(-1, rows.shape[1], width)
    window = band.gather(2, cols.clamp(0, width - 1)[:, None, :].expand(-1, rows.shape[1], -1))
    # integer indices: the cost grows with the number of off-grid rows and columns only
    out_m, out_i = ((rows < 0) | (rows >= height)).nonzero(as_tuple=True)
    window[out_m, out_i, :] = fill
    out_m, out_j = ((cols < 0) | (cols >= width)).nonzero(as_tuple=True)
    window[out_m, :, out_j] = fill
    return window


def gather_windows(
    grid: torch.Tensor, origin: torch.Tensor, shape: tuple[int, int]
) -> torch.Tensor:
    """Rectangular windows ``[N, h, w]`` uint8 with top-left cells ``origin`` ``[N, 2]`` int64
    out of grids ``[N, H, W]`` uint8; cells off the grid read ``OUTSIDE``."""
    device = grid.device
    rows = origin[:, :1] + torch.arange(shape[0], device=device)
    cols = origin[:, 1:] + torch.arange(shape[1], device=device)
    return gather_cells(grid, rows, cols)


def window_frontier(
    belief: torch.Tensor, origin: torch.Tensor, shape: tuple[int, int], connectivity: int = 4
) -> tuple[torch.Tensor, torch.Tensor]:
    """Cells and frontier cells of one window per belief, exact up to the window's edges.

    Args:
        belief: ``[N, H, W]`` uint8.
        origin: ``[N, 2]`` int64 top-left cell of each window (may lie partly outside the map).
        shape: ``(h, w)``.

    Returns:
        cells ``[N, h, w]`` uint8 (``OUTSIDE`` off the map) and frontier ``[N, h, w]`` bool.
    """
    halo = gather_windows(belief, origin - 1, (shape[0] + 2, shape[1] + 2))
    return halo[:, 1:-1, 1:-1], _frontier_inner(halo, connectivity)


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


class FrontierTracker:
    """Per-row frontier block statistics, refreshed only near each robot after a step.

    After a step only cells within ``update_radius_cells`` of the robot can change (the laser
    range plus one cell, for the frontier test's neighbours); :meth:`update` recomputes the
    blocks that meet that square and keeps the others. ``update_radius_cells=None`` recomputes
    every block at every update (for envs whose beliefs may change anywhere).

    Args:
        block: block side in cells for clustering (see the module docstring).
        connectivity: 4 or 8, for the unknown-neighbour test.
        update_radius_cells: half-side of the square refreshed around the robot, or None.
    """

    def __init__(
        self, block: int = 4, connectivity: int = 4, update_radius_cells: int | None = None
    ) -> None:
        _check_connectivity(connectivity)
        if block < 1:
            raise ValueError(f"block must be >= 1, got {block}")
        if update_radius_cells is not None and update_radius_cells < 0:
            raise ValueError(f"update_radius_cells must be >= 0 or None, got {update_radius_cells}")
        self.block = block
        self.connectivity = connectivity
        self.update_radius_cells = update_radius_cells
        self.stats: torch.Tensor | None = None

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
            source: the belief tensor as its tensordict holds it, to share the
                :func:`word_window` of this step with other users (default ``belief``).
        """
        radius = self.update_radius_cells
        if radius is None or not self.matches(belief):
            self.stats = self._full(belief)
            return
        num, rows_b, cols_b, _ = self.stats.shape
        block = self.block
        if block == 8 and word_window_applies(belief, radius + 8):
            cell = torch.floor(position).to(torch.int64)
            window = word_window(belief, cell, radius + 8, self.connectivity, source)
            limit = torch.tensor([rows_b - 1, cols_b - 1], device=belief.device)
            first = torch.div(cell - radius, 8, rounding_mode="floor").clamp(min=0)
            last = torch.minimum(torch.div(cell + radius, 8, rounding_mode="floor"), limit)
            span = min(max(rows_b, cols_b), 2 * radius // 8 + 2)
            stats, blocks = word_block_stats(window, first, last, span, belief.shape[1])
            base = torch.arange(num, device=belief.device)[:, None, None] * rows_b
            index = (base + blocks[:, 0, :, None]) * cols_b + blocks[:, 1, None, :]
            self.stats.view(-1, 3).index_copy_(0, index.view(-1), stats.view(-1, 3))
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

    def clusters(self, min_size: int = 1) -> FrontierClusters:
        """Clusters of the tracked beliefs (batch ``[N]``)."""
        if self.stats is None:
            raise RuntimeError("FrontierTracker.clusters called before reset or update")
        return clusters_from_stats(self.stats, min_size)


# ------------------------------------------------------------------ shared word windows
# Cells are bytes, so a little-endian int64 word holds 8 neighbouring cells of a row (byte k is
# column 8 w + k). The frontier test then runs on whole words ("SWAR"), 8 cells per operation.
_LANES = 0x0101010101010101
_LOW7 = 0x7F7F7F7F7F7F7F7F
_COLUMN_WEIGHTS = 0x0001020304050607  # (word * this) >> 56 sums k * byte_k over 0/1 bytes
CODE_FREE, CODE_OCCUPIED, CODE_FRONTIER, CODE_OTHER = 1, 2, 4, 8
"""Bits of each cell byte of :class:`WordWindow` ``codes`` (``CODE_OTHER``: a value that is
neither ``UNKNOWN``, ``FREE`` nor ``OCCUPIED``)."""


def _bytes_equal(words: torch.Tensor, value: int, out: torch.Tensor | None = None) -> torch.Tensor:
    """1 in the low bit of every byte of ``words`` that equals ``value``, 0 elsewhere (exact).

    In place on ``out`` where given (fresh full-window tensors cost page faults on CPU)."""
    if out is None:
        out = torch.empty_like(words)
    if value:
        torch.bitwise_xor(words, _LANES * value, out=out)
        high = out & _LOW7
        high += _LOW7
        high |= out  # high bit of a byte set iff the byte is nonzero
    else:
        high = torch.bitwise_and(words, _LOW7, out=out)
        high += _LOW7
        high |= words
    torch.bitwise_not(high, out=out)
    out >>= 7
    out &= _LANES
    return out


@dataclass(frozen=True)
class WordWindow:
    """Per-cell codes of one window per belief, 8 cells per int64 word.

    Attributes:
        codes: ``[N, h, w]`` int64; each byte is one cell, ``CODE_*`` bits.
        row0: ``[N]`` int64 map row of window row 0.
        col0: ``[N]`` int64 map column of window byte 0 (a multiple of 8).
        reach: the window is exact for every cell within ``reach`` (Chebyshev) of the robot's
            cell that lies on the map.
    """

    codes: torch.Tensor
    row0: torch.Tensor
    col0: torch.Tensor
    reach: int


def word_window_applies(belief: torch.Tensor, reach: int) -> bool:
    """Whether :func:`word_window` can serve ``[N, H, W]`` uint8 beliefs for this reach."""
    height, width = belief.shape[-2:]
    return (
        sys.byteorder == "little"
        and belief.is_contiguous()
        and width % 8 == 0
        and height >= 2 * reach + 3
        and width >= 8 * -(-(2 * reach + 10) // 8)
    )


def _word_window(
    belief: torch.Tensor, cell: torch.Tensor, reach: int, connectivity: int
) -> WordWindow:
    num, height, width = belief.shape
    device = belief.device
    rows, words = 2 * reach + 3, -(-(2 * reach + 10) // 8)
    row0 = (cell[:, 0] - reach - 1).clamp(0, height - rows)
    word0 = torch.div(cell[:, 1] - reach - 1, 8, rounding_mode="floor").clamp(0, width // 8 - words)
    flat = belief.view(torch.int64)  # [N, H, W / 8]
    stride = flat.stride()
    view = flat.as_strided(
        (num, height - rows + 1, width // 8 - words + 1, rows, words),
        (stride[0], stride[1], 1, stride[1], 1),
    )
    x = view[torch.arange(num, device=device), row0, word0]  # [N, rows, words]
    unknown = _bytes_equal(x, UNKNOWN)
    # neighbours across a window edge read 0: exact at the map's edges, ignored elsewhere
    near = unknown << 8  # left neighbours
    near[..., 1:] |= unknown[..., :-1] >> 56
    right = unknown >> 8
    right[..., :-1] |= unknown[..., 1:] << 56
    near |= right
    if connectivity == 8:
        vertical = right.bitwise_or_(unknown).bitwise_or_(near)
    else:
        vertical = unknown
    near[:, 1:] |= vertical[:, :-1]
    near[:, :-1] |= vertical[:, 1:]
    free = _bytes_equal(x, FREE, out=right if connectivity == 4 else None)
    near &= free  # frontier
    occupied = _bytes_equal(x, OCCUPIED)
    # CODE_OTHER: neither unknown, free nor occupied (x is no longer needed)
    codes = torch.bitwise_or(unknown, free, out=x)
    codes |= occupied
    codes ^= _LANES
    codes <<= 3
    codes |= free
    occupied <<= 1
    codes |= occupied
    near <<= 2
    codes |= near
    return WordWindow(codes, row0, word0 * 8, reach)


_shared: dict = {}


def word_window(
    belief: torch.Tensor,
    cell: torch.Tensor,
    reach: int,
    connectivity: int = 4,
    source: torch.Tensor | None = None,
) -> WordWindow:
    """Cell codes (free, occupied, frontier) around each robot, exact within ``reach``.

    The last result is kept, keyed on ``source`` (the belief tensor as the tensordict holds it;
    default ``belief``) by identity and version, the cells, reach and connectivity, so the
    transforms of one env step compute it once. Needs :func:`word_window_applies`.

    Args:
        belief: ``[N, H, W]`` uint8.
        cell: ``[N, 2]`` int64 robot cells ``(row, col)``.
        reach: half-side in cells of the square that must be exact.
    """
    source = belief if source is None else source
    key = (reach, connectivity, source._version, tuple(belief.shape), belief.device)
    ref = _shared.get("source")
    if (
        ref is not None
        and ref() is source
        and _shared["key"] == key
        and torch.equal(_shared["cell"], cell)
    ):
        return _shared["window"]
    window = _word_window(belief, cell, reach, connectivity)
    _shared.update(source=weakref.ref(source), key=key, cell=cell.clone(), window=window)
    return window


def word_block_stats(
    window: WordWindow, first: torch.Tensor, last: torch.Tensor, span: int, height: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`block_stats` of 8 x 8 blocks read from a :class:`WordWindow`.

    Args:
        first, last: ``[N, 2]`` int64 first and last block ``(row, col)`` wanted; block ``first
            + k`` for ``k < span``, repeating ``last`` past it.
        height: map rows (a partial last block row counts the map's cells only).

    Returns:
        stats ``[N, span, span, 3]`` float32 and the blocks ``[N, 2, span]`` int64 they are of.
    """
    codes = window.codes
    num, rows, words = codes.shape
    device = codes.device
    steps = torch.arange(span, device=device)
    blocks = torch.minimum(first[..., None] + steps, last[..., None])  # [N, 2, span]
    map_row = blocks[:, 0, :, None] * 8 + torch.arange(8, device=device)  # [N, span, 8]
    local_row = (map_row - window.row0[:, None, None]).clamp(0, rows - 1).view(num, -1, 1)
    word = (blocks[:, 1] - window.col0[:, None] // 8).clamp(0, words - 1)  # [N, span]
    picked = codes.gather(1, local_row.expand(-1, -1, words))  # [N, span * 8, words]
    picked = picked.gather(2, word[:, None, :].expand(-1, span * 8, -1))  # one word per block
    frontier = (picked >> 2) & _LANES
    frontier *= (map_row < height).view(num, -1, 1)
    count = ((frontier * _LANES) >> 56).view(num, span, 8, span)  # wraps: sums the 0/1 bytes
    col_sum = ((frontier * _COLUMN_WEIGHTS) >> 56).view(num, span, 8, span)
    cells = count.sum(2)  # [N, span, span]
    row_sum = (count * map_row.view(num, span, 8, 1)).sum(2)
    col_sum = col_sum.sum(2) + cells * (blocks[:, 1, None, :] * 8)
    cells_f = cells.to(torch.float32)
    stats = torch.stack(
        [
            cells_f,
            row_sum.to(torch.float32) + 0.5 * cells_f,
            col_sum.to(torch.float32) + 0.5 * cells_f,
        ],
        dim=-1,
    )
    return stats, blocks
