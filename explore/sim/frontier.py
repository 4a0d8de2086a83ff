"""Frontier cells of beliefs, and the windows of cells the incremental kernels read.

Definitions (cell values from :mod:`explore.contract`): a **frontier cell** is a known ``FREE``
cell with at least one ``UNKNOWN`` neighbour; the neighbourhood is 4-connected by default
(``connectivity=8`` adds the diagonals). Cells outside the map are not unknown, so the map
border never makes a frontier.

The kernels here serve every user of frontiers: clusters and their tracker
(:mod:`explore.sim.clusters`), the frontier field (:mod:`explore.transforms.field_torch`), the
transforms of :mod:`explore.transforms` and the classical baselines. Everything is batched over
the leading dimensions and device-agnostic.
"""

import math

import torch
import torch.nn.functional as F

from explore.contract import FREE, UNKNOWN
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


def check_connectivity(connectivity: int) -> None:
    """Raise ValueError unless ``connectivity`` is 4 or 8 (the frontier test's neighbourhood)."""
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
    check_connectivity(connectivity)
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
