"""Beliefs and true maps at the predictor's coarse resolution (``c x c`` cells per pixel).

The predictor works on pixels of ``c x c`` cells (``c = cells_per_pixel``, 4 = 0.25 m at the
``houseexpo`` preset). A belief ``[B, H, W] uint8`` is first padded with ``OCCUPIED`` (outside
the map, :mod:`explore.contract`) to ``[B, H', W']`` with ``H'``, ``W'`` multiples of
``c * multiple`` (``multiple``: the network's total stride), then counted per pixel:

* :func:`pixel_counts` -> ``[B, 3, h, w] uint8``: free, occupied and frontier cells of each pixel
  (``unknown = c^2 - free - occupied``), the compact form the training cache stores;
* :func:`input_features` -> ``[B, 4, h, w] float32``: the network's input, the fractions of free,
  occupied and unknown cells and whether the pixel holds a frontier cell;
* :func:`target_free` -> ``[B, h, w] uint8``: free cells of each pixel of the true map, the soft
  target ``free / c^2``. Outside the house counts as occupied, as it is in the world maps.
"""

import torch
import torch.nn.functional as F

from explore.contract import FREE, OCCUPIED
from explore.sim.frontier import frontier_mask

NUM_COUNTS = 3
"""Channels of :func:`pixel_counts`: free, occupied, frontier."""
NUM_FEATURES = 4
"""Channels of :func:`input_features`: free, occupied, unknown fractions, frontier."""


def check_grid(grid: torch.Tensor, name: str = "belief") -> None:
    """Raise ValueError unless ``grid`` is a ``[B, H, W]`` uint8 tensor."""
    if grid.dtype != torch.uint8 or grid.ndim != 3:
        raise ValueError(
            f"{name} must be a [B, H, W] uint8 tensor, got shape {tuple(grid.shape)} "
            f"and dtype {grid.dtype}"
        )


def padded_shape(height: int, width: int, cells_per_pixel: int, multiple: int) -> tuple[int, int]:
    """``(H', W')``: the smallest sizes ``>= (height, width)`` that are multiples of
    ``cells_per_pixel * multiple`` cells."""
    step = cells_per_pixel * multiple
    return -(-height // step) * step, -(-width // step) * step


def pad_grid(grid: torch.Tensor, cells_per_pixel: int, multiple: int = 1) -> torch.Tensor:
    """``[B, H, W] uint8`` -> ``[B, H', W']`` padded at the bottom and right with ``OCCUPIED``
    (see :func:`padded_shape`)."""
    height, width = padded_shape(*grid.shape[-2:], cells_per_pixel, multiple)
    pad = (0, width - grid.shape[-1], 0, height - grid.shape[-2])
    return F.pad(grid, pad, value=OCCUPIED) if any(pad) else grid


def _block_sum(mask: torch.Tensor, cells_per_pixel: int) -> torch.Tensor:
    """``[B, H, W] bool`` (``H``, ``W`` multiples of ``c``) -> ``[B, H / c, W / c] uint8``
    cells set per pixel: the sum along each row of ``c`` cells, then down ``c`` rows (two
    passes over contiguous memory)."""
    num, height, width = mask.shape
    c = cells_per_pixel
    rows = mask.view(num, height, width // c, c).to(torch.uint8).sum(-1, dtype=torch.uint8)
    return rows.view(num, height // c, c, width // c).sum(2, dtype=torch.uint8)


def pixel_counts(belief: torch.Tensor, cells_per_pixel: int, multiple: int = 1) -> torch.Tensor:
    """``[B, H, W] uint8`` belief -> ``[B, 3, h, w] uint8`` free, occupied and frontier cells
    per pixel of the padded belief (module docstring); ``cells_per_pixel <= 15``."""
    check_grid(belief)
    if not 1 <= cells_per_pixel <= 15:
        raise ValueError(f"cells_per_pixel must be in [1, 15], got {cells_per_pixel}")
    padded = pad_grid(belief, cells_per_pixel, multiple)
    layers = (padded == FREE, padded == OCCUPIED, frontier_mask(padded))
    return torch.stack([_block_sum(layer, cells_per_pixel) for layer in layers], dim=1)


def input_features(counts: torch.Tensor, cells_per_pixel: int) -> torch.Tensor:
    """``[B, 3, h, w] uint8`` pixel counts -> ``[B, 4, h, w] float32`` network input: free,
    occupied and unknown fractions, frontier present (0 or 1)."""
    area = float(cells_per_pixel**2)
    free, occupied, frontier = counts.to(torch.float32).unbind(1)
    unknown = area - free - occupied
    return torch.stack([free / area, occupied / area, unknown / area, (frontier > 0).float()], 1)


def target_free(world: torch.Tensor, cells_per_pixel: int, multiple: int = 1) -> torch.Tensor:
    """``[B, H, W] uint8`` true maps -> ``[B, h, w] uint8`` free cells per pixel of the padded
    map (outside the map is occupied)."""
    check_grid(world, "world")
    return _block_sum(pad_grid(world, cells_per_pixel, multiple) == FREE, cells_per_pixel)


def unknown_fraction(counts: torch.Tensor, cells_per_pixel: int) -> torch.Tensor:
    """``[B, 3, h, w] uint8`` pixel counts -> ``[B, h, w] float32`` unknown cells / ``c^2``."""
    area = float(cells_per_pixel**2)
    return (area - counts[:, 0].float() - counts[:, 1].float()) / area


def near_frontier_pixels(counts: torch.Tensor, reach_px: int) -> torch.Tensor:
    """``[B, 3, h, w] uint8`` pixel counts -> ``[B, h, w] bool``: pixels within ``reach_px``
    pixels (a square, Chebyshev distance) of a pixel holding a frontier cell."""
    frontier = (counts[:, 2:3] > 0).float()
    near = F.max_pool2d(frontier, 2 * reach_px + 1, stride=1, padding=reach_px)
    return near[:, 0] > 0
