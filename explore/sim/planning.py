"""Batched path planning on a coarse grid of the known map, in torch (no loop over the batch).

The frontier planners (:mod:`explore.baselines.frontier`) and the frontier field
(:mod:`explore.transforms.field_torch`) work on **blocks** of ``block x block`` map cells
(4 cells = 0.25 m at the ``houseexpo`` preset). A block is *traversable* when it holds a
known free cell where the robot disc touches no known occupied cell (obstacles inflated by the
robot radius, exactly, at the map's resolution); unknown cells do not block planning, the
executor of the policies refuses moves into them.

Path lengths come from a wavefront: Bellman-Ford relaxation of an 8-connected grid graph with
edge lengths 1 (sides) and sqrt(2) (diagonals), in blocks, one batched ``[B, h, w]`` sweep per
iteration. After ``k`` sweeps every block has its shortest distance over paths of at most ``k``
edges, so a wavefront that stops a few sweeps after it reaches the robot gives exact
(up to those few edges) distances near the robot at the cost of the path length only.
"""

import math

import numpy as np
import torch
import torch.nn.functional as F

from explore.contract import FREE, OCCUPIED
from explore.sim.geometry import disc_offsets

_SQRT2 = math.sqrt(2.0)


def block_grid_shape(height: int, width: int, block: int) -> tuple[int, int]:
    """Blocks covering an ``H x W`` canvas (the last blocks may stick out)."""
    return -(-height // block), -(-width // block)


def _pad_to_blocks(grid: torch.Tensor, block: int) -> torch.Tensor:
    height, width = grid.shape[-2:]
    return F.pad(grid, (0, -width % block, 0, -height % block))


def block_counts(mask: torch.Tensor, block: int) -> torch.Tensor:
    """``[B, H, W]`` bool -> ``[B, h, w]`` float32 set cells per block (``block <= 15``)."""
    cells = _pad_to_blocks(mask.view(torch.uint8), block)
    num, height, width = cells.shape
    rows = cells.view(num, height, width // block, block).sum(-1, dtype=torch.uint8)
    counts = rows.view(num, height // block, block, width // block).sum(2, dtype=torch.uint8)
    return counts.to(torch.float32)


def block_any(mask: torch.Tensor, block: int) -> torch.Tensor:
    """``[B, H, W]`` bool -> ``[B, h, w]`` bool: the block holds a set cell."""
    cells = _pad_to_blocks(mask.view(torch.uint8), block)
    num, height, width = cells.shape
    rows = cells.view(num, height // block, block, width).amax(2)
    return rows.view(num, height // block, width // block, block).amax(-1).view(torch.bool)


def dilate(mask: torch.Tensor, offsets: np.ndarray) -> torch.Tensor:
    """Cells within a footprint of a set cell: ``[B, H, W]`` bool dilated by ``offsets``
    ``[K, 2]`` ``(d_row, d_col)``, a footprint made of one centred run of columns per row
    offset (a disc). Shifted ORs of byte grids, one per column and per row offset."""
    reach = int(np.abs(offsets).max()) if len(offsets) else 0
    half_width = {
        int(dr): int(np.abs(offsets[offsets[:, 0] == dr, 1]).max())
        for dr in np.unique(offsets[:, 0])
    }
    height, width = mask.shape[-2:]
    padded = F.pad(mask.view(torch.uint8), (reach, reach, reach, reach))
    runs = {0: padded[:, :, reach : reach + width]}
    for k in range(1, max(half_width.values()) + 1):
        left = padded[:, :, reach - k : reach - k + width]
        right = padded[:, :, reach + k : reach + k + width]
        runs[k] = runs[k - 1] | left | right
    out = torch.zeros_like(mask, dtype=torch.uint8)
    for dr, k in half_width.items():
        out |= runs[k][:, reach + dr : reach + dr + height]
    return out.view(torch.bool)


def traversable_blocks(belief: torch.Tensor, block: int, radius_cells: float) -> torch.Tensor:
    """Where the planner may route the robot (see the module docstring): blocks holding a known
    free cell where the robot disc of ``radius_cells`` touches no known occupied cell.

    Args:
        belief: ``[B, H, W]`` uint8 beliefs.
        block: block side in cells.
        radius_cells: robot radius in cells.

    Returns:
        ``[B, h, w]`` bool.
    """
    near_wall = dilate(belief == OCCUPIED, disc_offsets(radius_cells))
    return block_any((belief == FREE) & ~near_wall, block)


def relax(distance: torch.Tensor) -> torch.Tensor:
    """One sweep: ``min(d, min over 8 neighbours (d_nb + edge length))`` of ``[B, h, w]``
    float32 distances (``inf`` = unreached)."""
    height, width = distance.shape[-2:]
    padded = F.pad(distance, (1, 1, 1, 1), value=math.inf)
    # sides first, then the diagonals: two shifted minimums of each kind
    sides = torch.minimum(
        torch.minimum(padded[:, :-2, 1:-1], padded[:, 2:, 1:-1]),
        torch.minimum(padded[:, 1:-1, :-2], padded[:, 1:-1, 2:]),
    )
    diagonals = torch.minimum(
        torch.minimum(padded[:, :-2, :-2], padded[:, :-2, 2:]),
        torch.minimum(padded[:, 2:, :-2], padded[:, 2:, 2:]),
    )
    return torch.minimum(distance, torch.minimum(sides + 1.0, diagonals + _SQRT2))


def wavefront(
    sources: torch.Tensor,
    traversable: torch.Tensor,
    stop_at: torch.Tensor | None = None,
    extra_sweeps: int = 0,
    max_sweeps: int | None = None,
) -> torch.Tensor:
    """Path lengths in blocks from the nearest source block, through traversable blocks.

    Sources need not be traversable (a frontier block next to a wall is still a goal); distances
    are written into traversable blocks only.

    Args:
        sources: ``[B, h, w]`` bool, distance 0.
        traversable: ``[B, h, w]`` bool.
        stop_at: optional ``[B, h, w]`` bool: each row stops ``extra_sweeps`` sweeps after one of
            its ``stop_at`` blocks is reached; other rows (and all rows if None) run until their
            distances settle.
        max_sweeps: cap on the number of sweeps (default: ``4 (h + w)``).

    Returns:
        ``[B, h, w]`` float32, ``inf`` where unreached (and on non-traversable, non-source blocks).

    Rows that stop leave the sweeps (their distances are final), so a batch costs about the sum
    of its rows' path lengths, not the longest times the batch size; a row's result never
    depends on the batch.
    """
    num, height, width = sources.shape
    device = sources.device
    max_sweeps = max_sweeps if max_sweeps is not None else 4 * (height + width)
    out = torch.where(sources, 0.0, math.inf)
    rows = torch.arange(num, device=device)  # the rows still sweeping
    distance, passable = out, traversable | sources
    if stop_at is not None:
        # the stop blocks as flat indices into the rows' grids, and the row each belongs to
        stop_row, stop_flat = stop_at.flatten(1).nonzero(as_tuple=True)
        remaining = torch.full((num,), extra_sweeps, device=device)
    for _ in range(max_sweeps):
        new = torch.where(passable, relax(distance), distance)
        active = (new != distance).flatten(1).any(1)
        distance = new
        if stop_at is not None:
            reached = torch.isfinite(distance.view(-1)[stop_row * height * width + stop_flat])
            hit = torch.zeros(len(rows), dtype=torch.bool, device=device)
            hit.index_put_((stop_row,), reached, accumulate=True)
            remaining -= hit.to(remaining.dtype)
            active &= remaining >= 0
        if bool(active.all()):
            continue
        out[rows] = distance
        if not bool(active.any()):
            return out
        keep = active.nonzero().squeeze(1)
        rows, distance, passable = rows[keep], distance[keep], passable[keep]
        if stop_at is not None:
            remaining = remaining[keep]
            position = torch.full((len(active),), -1, dtype=torch.int64, device=device)
            position[keep] = torch.arange(len(keep), device=device)
            kept = position[stop_row] >= 0
            stop_row, stop_flat = position[stop_row[kept]], stop_flat[kept]
    out[rows] = distance
    return out


def goal_distance(distance: torch.Tensor) -> torch.Tensor:
    """Distances extended by one sweep into non-traversable blocks: the length of a path that
    ends with one step from a traversable block onto a goal block that is not traversable."""
    return relax(distance)
