"""Egocentric crops of the belief: robot at the crop centre, facing up."""

from functools import lru_cache

import numpy as np
import torch

from explore.sim.params import SimParams


@lru_cache(maxsize=8)
def _crop_offsets(params: SimParams) -> torch.Tensor:
    n = params.crop_cells
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    ahead = (n // 2 - i) * params.crop_scale  # cells in front of the robot
    right = (j - n // 2) * params.crop_scale  # cells to its right
    # Headings a quarter turn apart get exactly rotated offsets, so rounding ties break alike.
    quarter = params.num_headings // 4 if params.num_headings % 4 == 0 else params.num_headings
    tables = []
    for h in range(params.num_headings):
        angle = np.radians((h % quarter) * params.turn_deg)
        d_row, d_col = -np.sin(angle), np.cos(angle)  # forward; right is (d_col, -d_row)
        # rint rounds ties symmetrically (rint(-x) = -rint(x)), so it commutes with the rotation
        off_row = np.rint(ahead * d_row + right * d_col).astype(np.int64)
        off_col = np.rint(ahead * d_col - right * d_row).astype(np.int64)
        for _ in range(h // quarter):  # a quarter turn left: (d_row, d_col) -> (-d_col, d_row)
            off_row, off_col = -off_col, off_row
        tables.append(np.stack([off_row, off_col], axis=-1))
    return torch.as_tensor(np.stack(tables))


def crop_offsets(params: SimParams, device: torch.device | str = "cpu") -> torch.Tensor:
    """``[num_headings, C, C, 2]`` int64 ``(d_row, d_col)`` from the robot cell to each crop pixel.

    Pixel ``(i, j)`` of the crop of a robot facing heading ``h`` shows the map cell at
    ``ahead = (C/2 - i) * s`` cells in front of the robot and ``right = (j - C/2) * s`` cells to
    its right (``s = params.crop_scale``), rounded to the nearest cell. The robot's own cell is
    pixel ``(C/2, C/2)``; crop row 0 is straight ahead.
    """
    return _crop_offsets(params).to(device)


def egocentric_crop(
    grid_flat: torch.Tensor, robot_flat: torch.Tensor, heading_idx: torch.Tensor, flat_table
) -> torch.Tensor:
    """Gather each robot's egocentric crop.

    Args:
        grid_flat: ``[B * Hp * Wp]`` uint8 padded grids (beliefs), flattened.
        robot_flat: ``[B]`` int64 flat index of each robot's cell.
        heading_idx: ``[B]`` int64.
        flat_table: ``[num_headings, C * C]`` int64 flat offsets (``crop_offsets`` flattened for
            the grid width).

    Returns:
        ``[B, 1, C, C]`` uint8.
    """
    side = int(round(flat_table.shape[1] ** 0.5))
    index = (robot_flat[:, None] + flat_table.index_select(0, heading_idx)).view(-1)
    return grid_flat.index_select(0, index).view(-1, 1, side, side)
