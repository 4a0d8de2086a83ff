"""Flat indexing into batches of grids, and local windows cut out of them.

The env stores its maps as ``[B, Hp, Wp]`` uint8 tensors with an occupied margin (see
:attr:`explore.sim.params.SimParams.margin_cells`) and ``Wp`` a multiple of 8. A cell
``(b, r, c)`` has flat index ``b * Hp * Wp + r * Wp + c``.

Kernels do not read the full grids cell by cell: each step first copies every robot's local
window (``2R + 1`` rows around its cell) out of the grids, 8 cells at a time as int64 words, and
then works inside those windows, which fit in cache. A window keeps the byte misalignment of its
first word instead of shifting it away: the robot's cell sits at ``window_base[b]`` in the
flattened windows, and a cell ``(d_row, d_col)`` away from it at
``window_base[b] + d_row * window_width + d_col``.
"""

from dataclasses import dataclass

import torch


def cell_of(position: torch.Tensor) -> torch.Tensor:
    """``[..., 2]`` float ``(row, col)`` in cells -> ``[..., 2]`` int64 cell containing it."""
    return torch.floor(position).to(torch.int64)


def unpack_cells(bits: torch.Tensor) -> torch.Tensor:
    """``[*, W / 8]`` uint8 cell bits (bit ``j`` of byte ``k`` is cell ``8 k + j``, numpy's
    ``packbits(..., bitorder="little")``) -> ``[*, W]`` bool."""
    shifts = torch.arange(8, dtype=torch.uint8, device=bits.device)
    return ((bits[..., None] >> shifts) & 1).flatten(-2).bool()


def flat_offsets(offsets: torch.Tensor, width: int) -> torch.Tensor:
    """``[..., 2]`` int64 ``(d_row, d_col)`` -> ``[...]`` int64 flat offsets, rows of ``width``."""
    return offsets[..., 0] * width + offsets[..., 1]


@dataclass(frozen=True)
class Windows:
    """Where each robot's local window lies in the grids and in the cut-out window tensor.

    Attributes:
        words: ``[B * (2R + 1) * K]`` int64 indices of the grid words that make the windows.
        base: ``[B]`` int64 flat index of each robot's cell in the flattened windows.
        shape: ``(B, 2R + 1, 8K)`` of the window tensor (uint8).
    """

    words: torch.Tensor
    base: torch.Tensor
    shape: tuple[int, int, int]

    @property
    def width(self) -> int:
        return self.shape[2]

    def cut(self, grids: torch.Tensor) -> torch.Tensor:
        """Copy the windows out of ``grids`` ``[B, Hp, Wp]`` uint8 -> ``[B, 2R + 1, 8K]`` uint8."""
        words = grids.view(-1).view(torch.int64).index_select(0, self.words)
        return words.view(torch.uint8).view(self.shape)

    def paste(self, grids: torch.Tensor, windows: torch.Tensor) -> None:
        """Write ``windows`` (as returned by :meth:`cut`, possibly modified) back into ``grids``."""
        source = windows.reshape(-1).view(torch.int64)
        grids.view(-1).view(torch.int64).index_copy_(0, self.words, source)


def locate_windows(
    cell: torch.Tensor,
    grid_shape: tuple[int, int],
    radius: int,
    grid_index: torch.Tensor | None = None,
) -> Windows:
    """The windows of ``2 * radius + 1`` rows and at least as many columns around each cell.

    Args:
        cell: ``[R, 2]`` int64 robot cells; every window must lie inside the grid (the margin
            guarantees it).
        grid_shape: ``(Hp, Wp)``, ``Wp`` a multiple of 8.
        radius: ``R`` in cells.
        grid_index: ``[R]`` int64 grid of each cell (default: cell ``i`` in grid ``i``).
    """
    height, width = grid_shape
    if width % 8:
        raise ValueError(f"grid width must be a multiple of 8, got {width}")
    side = 2 * radius + 1
    num_words = (side + 7 + 7) // 8
    batch = cell.shape[0]
    device = cell.device
    first_col = cell[:, 1] - radius
    aligned = torch.div(first_col, 8, rounding_mode="floor") * 8
    rows = cell[:, 0, None] - radius + torch.arange(side, device=device)
    if grid_index is None:
        grid_index = torch.arange(batch, device=device)
    row_start = grid_index[:, None] * (height * width) + rows * width
    words = (row_start + aligned[:, None])[:, :, None] // 8 + torch.arange(num_words, device=device)
    shape = (batch, side, 8 * num_words)
    base = (
        torch.arange(batch, device=device) * (side * shape[2])
        + radius * shape[2]
        + radius
        + (first_col - aligned)
    )
    return Windows(words.view(-1), base, shape)
