"""The global map's CPU kernel (numba): :func:`refresh_global_map`, robot by robot.

After each env step :class:`~explore.transforms.GlobalMapTransform` pools again the pixels of
its image near each robot from the step's :func:`~explore.sim.word_window.word_window`. The
batched torch code (``GlobalMapTransform._pool_words``, the reference and the CUDA path) does
it as a few dozen whole-batch tensor operations, whose temporaries cost more than the
arithmetic at a few hundred robots on a CPU; this kernel does the same one robot at a time, in
place. Every pixel is the OR of the same cell codes, so the images are bit-identical. It
releases the GIL, and the caller splits the robots among torch's threads
(:func:`explore.sim.kernels.over_rows`).
"""

from typing import NamedTuple

import numba
import numpy as np

from explore.sim.word_window import CODE_FREE, CODE_FRONTIER, CODE_OCCUPIED, CODE_OTHER
from explore.sim.word_window_numba import WindowArrays

#: ``"single"`` pixel value of a block's OR of cell codes (free 1, occupied 2, frontier 3)
_SINGLE_OF_CODE = np.array([0, 1, 2, 2, 3, 3, 3, 3], dtype=np.uint8)


class PoolGeometry(NamedTuple):
    """Where the refreshed pixels lie (:meth:`GlobalMapTransform._geometry`).

    Attributes:
        map_shape: ``(H, W)`` map cells.
        offset: the map's ``(row, col)`` on the canvas, cells.
        scale: cells per pixel.
        radius: half-side of the refreshed square around the robot, cells.
        span: pixels per side pooled around each robot.
        single: ``"single"`` encoding (one code layer) or ``"layers"`` (obstacle, frontier,
            free).
    """

    map_shape: tuple[int, int]
    offset: tuple[int, int]
    scale: int
    radius: int
    span: int
    single: bool


@numba.njit(cache=True, nogil=True)
def _first_pixel(cell: np.ndarray, geometry: PoolGeometry, size: int, axis: int) -> int:
    """First pooled pixel along ``axis`` for a robot at ``cell`` ``[2]`` int64."""
    start = (cell[axis] + geometry.offset[axis] - geometry.radius) // geometry.scale
    return min(max(start, 0), size - geometry.span)


@numba.njit(cache=True, nogil=True)
def _pool_bits(
    codes: np.ndarray,
    origin: tuple[int, int],
    first: np.ndarray,
    geometry: PoolGeometry,
    band: np.ndarray,
    bits: np.ndarray,
) -> None:
    """OR into ``bits`` ``[span, span]`` uint8 the codes of each pixel's ``scale x scale``
    cells, read from one robot's window ``codes`` ``[rows, 8 w]`` uint8 whose first map row and
    column are ``origin`` (rows and bytes clamped to the window, off-map cells read 0);
    ``first`` ``[2]`` the first pixel, ``band`` ``[span, 8 w]`` uint8 scratch."""
    rows, row_bytes = codes.shape
    height, width = geometry.map_shape
    scale, span = geometry.scale, geometry.span
    for p in range(span):
        band[p, :] = 0
        low = (first[0] + p) * scale - geometry.offset[0]
        for r in range(max(low, 0), min(low + scale, height)):
            source = codes[min(max(r - origin[0], 0), rows - 1)]
            for b in range(row_bytes):
                band[p, b] |= source[b]
    for q in range(span):
        low = (first[1] + q) * scale - geometry.offset[1]
        for c in range(max(low, 0), min(low + scale, width)):
            b = min(max(c - origin[1], 0), row_bytes - 1)
            for p in range(span):
                bits[p, q] |= band[p, b]


@numba.njit(cache=True, nogil=True)
def _write_pixels(
    cell: np.ndarray,
    first: np.ndarray,
    bits: np.ndarray,
    geometry: PoolGeometry,
    pooled: np.ndarray,
) -> None:
    """Write the pooled ``bits`` ``[span, span]`` of the pixels that meet the refreshed square
    around ``cell`` ``[2]`` into one robot's ``pooled`` ``[L, S, S]`` uint8."""
    scale, span, radius = geometry.scale, geometry.span, geometry.radius
    meets = np.empty((2, span), np.bool_)
    for axis in range(2):
        for k in range(span):
            low = (first[axis] + k) * scale - geometry.offset[axis]
            meets[axis, k] = low + scale > cell[axis] - radius and low <= cell[axis] + radius
    for p in range(span):
        if not meets[0, p]:
            continue
        row = first[0] + p
        for q in range(span):
            if not meets[1, q]:
                continue
            col, value = first[1] + q, bits[p, q]
            if geometry.single:
                pooled[0, row, col] = _SINGLE_OF_CODE[value & 7]
            else:
                pooled[0, row, col] = (value & CODE_OCCUPIED) > 0
                pooled[1, row, col] = (value & CODE_FRONTIER) > 0
                pooled[2, row, col] = (value & CODE_FREE) > 0


@numba.njit(cache=True, nogil=True)
def refresh_global_map(
    window: WindowArrays, cell: np.ndarray, geometry: PoolGeometry, pooled: np.ndarray
) -> bool:
    """``GlobalMapTransform._refresh_words``: pool the pixels near each robot from its window.

    Every pixel of the ``span x span`` pixels from ``clamp(floor((cell + offset - radius) /
    scale), 0, size - span)`` ORs the codes of its ``scale x scale`` map cells; the pixels that
    meet the square of half-side ``radius`` around the robot's cell are written to ``pooled``.

    Args:
        window: the robots' windows, ``codes`` ``[N, rows, 8 w]`` uint8 cell codes.
        cell: ``[N, 2]`` int64 robot cells.
        geometry: where the pixels lie and the encoding.
        pooled: ``[N, L, S, S]`` uint8 (``L = 1`` single: free 1, occupied 2, frontier 3;
            ``L = 3`` layers: obstacle, frontier, free), updated in place.

    Returns:
        False, with ``pooled`` untouched, where ``single`` and a pooled cell holds a value that
        is neither unknown, free nor occupied (the caller takes its exact path); else True.
    """
    num, _, row_bytes = window.codes.shape
    span, size = geometry.span, pooled.shape[2]
    bits = np.zeros((num, span, span), np.uint8)
    band = np.empty((span, row_bytes), np.uint8)
    first = np.empty((num, 2), np.int64)
    other = np.uint8(0)
    for n in range(num):
        for axis in range(2):
            first[n, axis] = _first_pixel(cell[n], geometry, size, axis)
        origin = (window.row0[n], window.col0[n])
        _pool_bits(window.codes[n], origin, first[n], geometry, band, bits[n])
        for p in range(span):
            for q in range(span):
                other |= bits[n, p, q]
    if geometry.single and other & CODE_OTHER:
        return False
    for n in range(num):
        _write_pixels(cell[n], first[n], bits[n], geometry, pooled[n])
    return True
