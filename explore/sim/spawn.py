"""Start poses drawn reproducibly from (map, seed), without a Python loop over the batch."""

import torch

from explore.sim.grid import unpack_cells

_MASK31 = (1 << 31) - 1


def hash31(*values: torch.Tensor) -> torch.Tensor:
    """A deterministic integer hash of int64 tensors (broadcast), in ``[0, 2**31)``.

    Every intermediate product stays below ``2**62``, so results are identical on every device.
    """
    h = torch.zeros_like(torch.broadcast_tensors(*values)[0], dtype=torch.int64)
    for v in values:
        h = (h ^ (v.to(torch.int64) & _MASK31)) * 0x2C1B3C6D & _MASK31
        h = (h ^ (h >> 15)) * 0x297A2D39 & _MASK31
        h = h ^ (h >> 13)
    return h


def draw_starts(
    map_index: torch.Tensor,
    start_seed: torch.Tensor,
    spawn_bits: torch.Tensor,
    spawn_row_ends: torch.Tensor,
    num_headings: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One start cell and heading per robot, a pure function of (map index, seed).

    The start is spawn cell ``k = hash % count`` of the map in row-major order.

    Args:
        map_index: ``[R]`` int64 map of each robot.
        start_seed: ``[R]`` int64 seed of each episode.
        spawn_bits: ``[N, H, W / 8]`` uint8 spawn cells of every map
            (:attr:`explore.maps.MapSet.spawn_bits`: bit ``j`` of byte ``k`` is column ``8 k + j``).
        spawn_row_ends: ``[N, H]`` int32 running spawn-cell counts per canvas row
            (:attr:`explore.maps.MapSet.spawn_row_ends`).

    Returns:
        ``start_flat`` ``[R]`` int64 flat canvas index of the start cell, ``heading_idx`` ``[R]``.
    """
    ends = spawn_row_ends[map_index].to(torch.int64)  # [R, H]
    salt = torch.arange(2, device=map_index.device)
    cell_pick = hash31(map_index, start_seed, salt[0]) % ends[:, -1]
    heading_pick = hash31(map_index, start_seed, salt[1])
    row = torch.searchsorted(ends, cell_pick[:, None], right=True)  # [R, 1]: first end > k
    before = torch.where(row > 0, ends.gather(1, (row - 1).clamp(min=0)), 0)[:, 0]
    bits = spawn_bits[map_index, row[:, 0]]  # [R, W / 8]
    cells = unpack_cells(bits).to(torch.int64)  # [R, W]
    col = (cells.cumsum(1) > (cell_pick - before)[:, None]).to(torch.int8).argmax(1)
    return row[:, 0] * cells.shape[1] + col, heading_pick % num_headings
