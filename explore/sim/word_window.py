"""Frontier tests on whole words: 8 cells of a belief row per int64 operation ("SWAR").

Cells are bytes, so a little-endian int64 word holds 8 neighbouring cells of a row (byte ``k``
is column ``8 w + k``). :func:`word_window` codes every cell of a window around each robot
(free, occupied, frontier; :data:`CODE_FREE` ...) in one pass over such words, and
:func:`word_block_stats` reads the :func:`~explore.sim.clusters.block_stats` of 8 x 8 blocks
from it. The incremental global map (:class:`~explore.transforms.GlobalMapTransform`) and the
frontier tracker (:class:`~explore.transforms.frontier_tracker.FrontierTracker`) both read the
window of one step; a :class:`WordWindowCache` lets them share it.

Kernels: the window has a compiled CPU version in :mod:`explore.sim.word_window_numba`,
bit-identical to the torch code here, which stays the reference and the CUDA path. Each user
takes a ``kernel`` argument (:data:`~explore.sim.kernels.KERNELS`;
:func:`~explore.sim.kernels.numba_serves` says which one runs).
"""

import sys
import weakref
from dataclasses import dataclass

import numpy as np
import torch

from explore.contract import FREE, OCCUPIED, UNKNOWN
from explore.sim import word_window_numba
from explore.sim.kernels import numba_serves, over_rows, rows_of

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

    def arrays(self, dtype: type = np.uint64) -> word_window_numba.WindowArrays:
        """The window as numpy views for the numba kernels (CPU), ``codes`` as ``dtype``
        (``np.uint64`` words or ``np.uint8`` cell codes)."""
        codes = self.codes.numpy().view(dtype)
        return word_window_numba.WindowArrays(codes, self.row0.numpy(), self.col0.numpy())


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


def _window_shape(reach: int) -> tuple[int, int]:
    """Rows and int64 words of the window of this reach."""
    return 2 * reach + 3, -(-(2 * reach + 10) // 8)


def _word_window(
    belief: torch.Tensor, cell: torch.Tensor, reach: int, connectivity: int, kernel: str = "auto"
) -> WordWindow:
    """:func:`word_window` without the cache, by the kernel ``kernel`` picks."""
    if numba_serves(kernel, belief.device):
        return _numba_word_window(belief, cell, reach, connectivity)
    return _torch_word_window(belief, cell, reach, connectivity)


def _numba_word_window(
    belief: torch.Tensor, cell: torch.Tensor, reach: int, connectivity: int
) -> WordWindow:
    """The window by :func:`~explore.sim.word_window_numba.word_window_codes` (CPU)."""
    num = belief.shape[0]
    window = WordWindow(
        torch.empty(num, *_window_shape(reach), dtype=torch.int64),
        torch.empty(num, dtype=torch.int64),
        torch.empty(num, dtype=torch.int64),
        reach,
    )
    words, cells, out = (
        belief.view(torch.int64).numpy().view(np.uint64),
        cell.numpy(),
        window.arrays(),
    )
    over_rows(
        num,
        lambda rows: word_window_numba.word_window_codes(
            words[rows], cells[rows], reach, connectivity, rows_of(out, rows)
        ),
    )
    return window


def _torch_word_window(
    belief: torch.Tensor, cell: torch.Tensor, reach: int, connectivity: int
) -> WordWindow:
    """The window by batched int64 tensor operations (any device; the reference)."""
    num, height, width = belief.shape
    device = belief.device
    rows, words = _window_shape(reach)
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


class WordWindowCache:
    """The last :func:`word_window` computed, for the transforms of one env step to share.

    :class:`~explore.transforms.GlobalMapTransform` and the
    :class:`~explore.transforms.frontier_tracker.FrontierTracker` of
    :class:`~explore.transforms.APFRewardTransform` read the same window of the same belief
    after each step; the pipeline (:func:`explore.pipeline.make_env`) creates one cache per env
    and hands it to both, so the window is computed once per step. A result is reused only
    for the same ``source`` tensor (by identity and version: an in-place write to the belief
    invalidates it), robot cells, reach, connectivity, shape and device; anything else
    recomputes it and replaces the kept one. The kernel is not part of the key: both give
    the same window.
    """

    def __init__(self) -> None:
        self._source: weakref.ref | None = None
        self._key: tuple | None = None
        self._cell: torch.Tensor | None = None
        self._window: WordWindow | None = None

    def get(
        self,
        belief: torch.Tensor,
        cell: torch.Tensor,
        reach: int,
        connectivity: int = 4,
        source: torch.Tensor | None = None,
        kernel: str = "auto",
    ) -> WordWindow:
        """:func:`word_window` of these arguments, computed at most once per step.

        Args:
            source: the belief tensor as the tensordict holds it (``belief`` may be a
                flattened view of it; default ``belief``): what identifies the step.
            kernel: what computes a window that is not kept (:data:`~explore.sim.kernels.KERNELS`).
        """
        source = belief if source is None else source
        key = (reach, connectivity, source._version, tuple(belief.shape), belief.device)
        if (
            self._source is not None
            and self._source() is source
            and self._key == key
            and torch.equal(self._cell, cell)
        ):
            return self._window
        window = _word_window(belief, cell, reach, connectivity, kernel)
        self._source, self._key = weakref.ref(source), key
        self._cell, self._window = cell.clone(), window
        return window

    def __reduce__(self) -> tuple:
        """Copies and pickles start empty (a weak reference cannot be pickled)."""
        return type(self), ()

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def word_window(
    belief: torch.Tensor,
    cell: torch.Tensor,
    reach: int,
    connectivity: int = 4,
    cache: WordWindowCache | None = None,
    source: torch.Tensor | None = None,
    kernel: str = "auto",
) -> WordWindow:
    """Cell codes (free, occupied, frontier) around each robot, exact within ``reach``.

    Needs :func:`word_window_applies`.

    Args:
        belief: ``[N, H, W]`` uint8.
        cell: ``[N, 2]`` int64 robot cells ``(row, col)``.
        reach: half-side in cells of the square that must be exact.
        connectivity: 4 or 8, the frontier test's neighbourhood.
        cache: the env step's shared :class:`WordWindowCache`, or None to compute it here.
        source: the key of ``cache`` (see :meth:`WordWindowCache.get`; default ``belief``).
        kernel: :data:`~explore.sim.kernels.KERNELS`; both give the same window.
    """
    if cache is None:
        return _word_window(belief, cell, reach, connectivity, kernel)
    return cache.get(belief, cell, reach, connectivity, source, kernel)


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
