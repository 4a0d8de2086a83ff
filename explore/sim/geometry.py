"""Grid geometry shared by the map loaders and the simulator: the robot disc footprint."""

import math

import numpy as np


def disc_offsets(radius_cells: float) -> np.ndarray:
    """Cell offsets covered by a disc of ``radius_cells`` centred on a cell centre.

    A cell ``(r + dr, c + dc)`` belongs to the footprint of a robot at cell ``(r, c)`` when its
    centre lies within ``radius_cells`` of the robot's cell centre.

    Returns:
        ``[K, 2]`` int64 array of ``(d_row, d_col)``, ``(0, 0)`` first.
    """
    if radius_cells < 0:
        raise ValueError(f"radius_cells must be >= 0, got {radius_cells}")
    r = int(math.floor(radius_cells))
    d = np.arange(-r, r + 1)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    inside = dr**2 + dc**2 <= radius_cells**2 + 1e-9
    offsets = np.stack([dr[inside], dc[inside]], axis=1).astype(np.int64)
    order = np.argsort((offsets**2).sum(1), kind="stable")
    return offsets[order]
