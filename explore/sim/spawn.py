"""Start poses drawn reproducibly from (map, seed), without a Python loop over the batch."""

import torch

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
    spawn_cells: torch.Tensor,
    spawn_offsets: torch.Tensor,
    num_headings: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One start cell and heading per robot, a pure function of (map index, seed).

    Args:
        map_index: ``[R]`` int64 map of each robot.
        start_seed: ``[R]`` int64 seed of each episode.
        spawn_cells: ``[S]`` int64 flat canvas indices of all maps' start cells (CSR values).
        spawn_offsets: ``[N + 1]`` int64 CSR offsets.

    Returns:
        ``start_flat`` ``[R]`` int64 flat canvas index of the start cell, ``heading_idx`` ``[R]``.
    """
    first = spawn_offsets[map_index]
    count = spawn_offsets[map_index + 1] - first
    salt = torch.arange(2, device=map_index.device)
    cell_pick = hash31(map_index, start_seed, salt[0])
    heading_pick = hash31(map_index, start_seed, salt[1])
    return spawn_cells[first + cell_pick % count], heading_pick % num_headings
