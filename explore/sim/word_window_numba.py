"""The word window's CPU kernel (numba): :func:`word_window_codes`, robot by robot.

It codes the cells of a window around each robot exactly as the batched torch code of
:mod:`explore.sim.word_window` does (the reference, and the CUDA path), by the same bit
operations on the same little-endian 64-bit words (unsigned here: the bits are the same). The
constants below are the words' lanes and shifts as ``uint64`` for the kernels that read a
window (:mod:`explore.transforms.global_map_numba`,
:mod:`explore.transforms.frontier_tracker_numba`).
"""

from typing import NamedTuple

import numba
import numpy as np

from explore.contract import FREE, OCCUPIED, UNKNOWN

LANES = np.uint64(0x0101010101010101)
"""The low bit of every byte."""
COLUMN_WEIGHTS = np.uint64(0x0001020304050607)
"""``(word * this) >> 56`` sums ``k * byte_k`` over 0/1 bytes."""
_LOW7 = np.uint64(0x7F7F7F7F7F7F7F7F)
_UNKNOWN_LANES = np.uint64(0x0101010101010101 * UNKNOWN)
_FREE_LANES = np.uint64(0x0101010101010101 * FREE)
_OCCUPIED_LANES = np.uint64(0x0101010101010101 * OCCUPIED)
# shift counts as uint64: a uint64 shifted by a signed count would become a float
S1, S2, S3, S7, S8, S56 = (np.uint64(k) for k in (1, 2, 3, 7, 8, 56))


class WindowArrays(NamedTuple):
    """A :class:`~explore.sim.word_window.WordWindow` as numpy arrays (the kernels' view).

    Attributes:
        codes: ``[N, rows, w]`` uint64 words (or ``[N, rows, 8 w]`` uint8 cell codes).
        row0: ``[N]`` int64 map row of window row 0.
        col0: ``[N]`` int64 map column of window byte 0 (a multiple of 8).
    """

    codes: np.ndarray
    row0: np.ndarray
    col0: np.ndarray


@numba.njit(cache=True, nogil=True)
def _bytes_equal(word: np.uint64, lanes: np.uint64) -> np.uint64:
    """1 in the low bit of every byte of ``word`` equal to that byte of ``lanes``, else 0."""
    diff = word ^ lanes
    high = ((diff & _LOW7) + _LOW7) | diff  # high bit of a byte set iff the byte is nonzero
    return (~high >> S7) & LANES


@numba.njit(cache=True, nogil=True)
def _frontier_neighbours(
    unknown: np.ndarray, connectivity: int, vertical: np.ndarray, across: np.ndarray
) -> None:
    """For one window's unknown bits ``[rows, w]``: ``across`` the left and right unknown
    neighbours of each cell, ``vertical`` what a cell passes to the rows above and below it
    (itself, and with 8-connectivity its left and right neighbours)."""
    rows, width = unknown.shape
    for i in range(rows):
        for j in range(width):
            u = unknown[i, j]
            side = (u << S8) | (u >> S8)  # left and right neighbours
            if j > 0:
                side |= unknown[i, j - 1] >> S56
            if j < width - 1:
                side |= unknown[i, j + 1] << S56
            across[i, j] = side
            vertical[i, j] = u | side if connectivity == 8 else u


@numba.njit(cache=True, nogil=True)
def word_window_codes(
    words: np.ndarray, cell: np.ndarray, reach: int, connectivity: int, out: WindowArrays
) -> None:
    """The cell codes of :func:`explore.sim.word_window.word_window`, robot by robot.

    Args:
        words: ``[N, H, W / 8]`` uint64, the beliefs' cells 8 per little-endian word.
        cell: ``[N, 2]`` int64 robot cells ``(row, col)``.
        reach: the window is exact within ``reach`` cells (Chebyshev) of the robot.
        connectivity: 4 or 8, the frontier test's neighbourhood.
        out: written: each robot's window origin (``row0``, ``col0``) and its ``codes``
            ``[N, rows, w]`` uint64 (``CODE_*`` bits per byte); neighbours across the
            window's edge count as known.
    """
    codes = out.codes
    num, rows, width = codes.shape
    unknown = np.empty((rows, width), np.uint64)
    vertical = np.empty((rows, width), np.uint64)
    across = np.empty((rows, width), np.uint64)
    for n in range(num):
        r0 = min(max(cell[n, 0] - reach - 1, 0), words.shape[1] - rows)
        w0 = min(max((cell[n, 1] - reach - 1) // 8, 0), words.shape[2] - width)
        out.row0[n], out.col0[n] = r0, 8 * w0
        for i in range(rows):
            for j in range(width):
                unknown[i, j] = _bytes_equal(words[n, r0 + i, w0 + j], _UNKNOWN_LANES)
        _frontier_neighbours(unknown, connectivity, vertical, across)
        for i in range(rows):
            for j in range(width):
                near = across[i, j]
                if i > 0:
                    near |= vertical[i - 1, j]
                if i < rows - 1:
                    near |= vertical[i + 1, j]
                x = words[n, r0 + i, w0 + j]
                free = _bytes_equal(x, _FREE_LANES)
                occupied = _bytes_equal(x, _OCCUPIED_LANES)
                other = (unknown[i, j] | free | occupied) ^ LANES
                codes[n, i, j] = (other << S3) | free | (occupied << S1) | ((near & free) << S2)
