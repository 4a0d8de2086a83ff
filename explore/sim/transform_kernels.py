"""Compiled CPU kernels (numba) of the per-step work of the global map and the APF reward.

After each env step :class:`~explore.transforms.GlobalMapTransform` and
:class:`~explore.transforms.APFRewardTransform` redo a little work per robot: code the cells of a
window around it (:func:`word_window_codes`, the
:func:`~explore.sim.word_window.word_window`), pool the pixels of the global map that the
window refreshes (:func:`refresh_global_map`), recount the frontier blocks near the robot
(:func:`refresh_block_stats`, for :class:`~explore.sim.clusters.FrontierTracker`), find the
closest frontier cluster (:func:`closest_cluster_centres`) and the nearest obstacle of each
candidate pose (:func:`nearest_obstacle_dist2`). The batched torch code does each of these as a
few dozen whole-batch tensor operations; at a batch of a few hundred robots on a CPU their
temporaries and per-operation overhead cost more than the arithmetic. These kernels do the same
one robot at a time, in place, with no temporaries.

Their outputs are bit-identical to the torch code's, which stays the reference the tests hold
them to and the CUDA path: the window's 64-bit words are built by the same bit operations
(unsigned here: the bits are the same), every count and sum is an integer or a float32 value
produced by the same IEEE float32 operations in the same order, cluster sums are exact in
float64 whatever their order, and ties are broken as the torch code breaks them (the first
cluster in raster order of its first block, the nearest obstacle column in the torch search
order). They release the GIL (``nogil``), and their callers split the robots among torch's
threads (:func:`explore.sim.kernels.over_rows`), like :mod:`explore.sim.fused_step`'s.
"""

import numba
import numpy as np

from explore.contract import FREE, OCCUPIED, UNKNOWN

_LANES = np.uint64(0x0101010101010101)
_LOW7 = np.uint64(0x7F7F7F7F7F7F7F7F)
_COLUMN_WEIGHTS = np.uint64(0x0001020304050607)
_UNKNOWN_LANES = np.uint64(0x0101010101010101 * UNKNOWN)
_FREE_LANES = np.uint64(0x0101010101010101 * FREE)
_OCCUPIED_LANES = np.uint64(0x0101010101010101 * OCCUPIED)
# shift counts as uint64: a uint64 shifted by a signed count would become a float
_S1, _S2, _S3, _S7, _S8, _S56 = (np.uint64(k) for k in (1, 2, 3, 7, 8, 56))
_HALF = np.float32(0.5)
#: ``"single"`` pixel value of a block's OR of cell codes (free 1, occupied 2, frontier 3)
_SINGLE_OF_CODE = np.array([0, 1, 2, 2, 3, 3, 3, 3], dtype=np.uint8)
_CODE_FREE, _CODE_OCCUPIED, _CODE_FRONTIER, _CODE_OTHER = 1, 2, 4, 8


@numba.njit(cache=True, nogil=True)
def _bytes_equal(word: np.uint64, lanes: np.uint64) -> np.uint64:
    """1 in the low bit of every byte of ``word`` equal to that byte of ``lanes``, else 0."""
    diff = word ^ lanes
    high = ((diff & _LOW7) + _LOW7) | diff  # high bit of a byte set iff the byte is nonzero
    return (~high >> _S7) & _LANES


@numba.njit(cache=True, nogil=True)
def word_window_codes(
    words: np.ndarray,
    cell: np.ndarray,
    reach: int,
    connectivity: int,
    row0: np.ndarray,
    col0: np.ndarray,
    codes: np.ndarray,
) -> None:
    """The cell codes of :func:`explore.sim.word_window.word_window`, robot by robot.

    Args:
        words: ``[N, H, W / 8]`` uint64, the beliefs' cells 8 per little-endian word.
        cell: ``[N, 2]`` int64 robot cells ``(row, col)``.
        reach: the window is exact within ``reach`` cells (Chebyshev) of the robot.
        connectivity: 4 or 8, the frontier test's neighbourhood.
        row0, col0: ``[N]`` int64, written: the window's first map row and column (a
            multiple of 8).
        codes: ``[N, rows, w]`` uint64, written (``CODE_*`` bits per byte); neighbours across
            the window's edge count as known.
    """
    num, rows, width = codes.shape
    unknown = np.empty((rows, width), np.uint64)
    vertical = np.empty((rows, width), np.uint64)
    across = np.empty((rows, width), np.uint64)
    for n in range(num):
        r0 = min(max(cell[n, 0] - reach - 1, 0), words.shape[1] - rows)
        w0 = min(max((cell[n, 1] - reach - 1) // 8, 0), words.shape[2] - width)
        row0[n], col0[n] = r0, 8 * w0
        for i in range(rows):
            for j in range(width):
                unknown[i, j] = _bytes_equal(words[n, r0 + i, w0 + j], _UNKNOWN_LANES)
        for i in range(rows):
            for j in range(width):
                u = unknown[i, j]
                side = (u << _S8) | (u >> _S8)  # left and right neighbours
                if j > 0:
                    side |= unknown[i, j - 1] >> _S56
                if j < width - 1:
                    side |= unknown[i, j + 1] << _S56
                across[i, j] = side
                # 8-connectivity: the diagonal neighbours are the vertical ones' left and right
                vertical[i, j] = u | side if connectivity == 8 else u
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
                other = (unknown[i, j] | free | occupied) ^ _LANES
                codes[n, i, j] = (other << _S3) | free | (occupied << _S1) | ((near & free) << _S2)


@numba.njit(cache=True, nogil=True)
def refresh_global_map(
    codes: np.ndarray,
    row0: np.ndarray,
    col0: np.ndarray,
    cell: np.ndarray,
    map_shape: tuple[int, int],
    offset: tuple[int, int],
    scale: int,
    radius: int,
    span: int,
    single: bool,
    pooled: np.ndarray,
) -> bool:
    """``GlobalMapTransform._refresh_words``: pool the pixels near each robot from its window.

    Every pixel of the ``span x span`` pixels from ``clamp(floor((cell + offset - radius) /
    scale), 0, size - span)`` ORs the codes of its ``scale x scale`` map cells (window rows and
    bytes clamped to the window, off-map cells read 0); the pixels that meet the square of
    half-side ``radius`` around the robot's cell are written to ``pooled``.

    Args:
        codes: ``[N, rows, 8 w]`` uint8 window cell codes; ``row0``, ``col0`` ``[N]`` int64
            their first map row and column.
        cell: ``[N, 2]`` int64 robot cells.
        map_shape: ``(H, W)``; offset: the map's ``(row, col)`` on the canvas (cells).
        scale: cells per pixel; radius: the refreshed half-side (cells); span: pixels per side.
        single: ``"single"`` encoding (``pooled`` ``[N, 1, S, S]``: free 1, occupied 2,
            frontier 3) or ``"layers"`` (``[N, 3, S, S]`` obstacle, frontier, free).
        pooled: ``[N, L, S, S]`` uint8, updated in place.

    Returns:
        False, with ``pooled`` untouched, where ``single`` and a pooled cell holds a value that
        is neither unknown, free nor occupied (the caller takes its exact path); else True.
    """
    num, rows, row_bytes = codes.shape
    height, width = map_shape
    size = pooled.shape[2]
    bits = np.zeros((num, span, span), np.uint8)
    band = np.empty((span, row_bytes), np.uint8)
    first = np.empty((num, 2), np.int64)
    other = np.uint8(0)
    for n in range(num):
        for axis in range(2):
            start = (cell[n, axis] + offset[axis] - radius) // scale
            first[n, axis] = min(max(start, 0), size - span)
        for p in range(span):
            band[p, :] = 0
            low = (first[n, 0] + p) * scale - offset[0]
            for r in range(max(low, 0), min(low + scale, height)):
                source = codes[n, min(max(r - row0[n], 0), rows - 1)]
                for b in range(row_bytes):
                    band[p, b] |= source[b]
        for q in range(span):
            low = (first[n, 1] + q) * scale - offset[1]
            for c in range(max(low, 0), min(low + scale, width)):
                b = min(max(c - col0[n], 0), row_bytes - 1)
                for p in range(span):
                    bits[n, p, q] |= band[p, b]
        for p in range(span):
            for q in range(span):
                other |= bits[n, p, q]
    if single and other & _CODE_OTHER:
        return False
    for n in range(num):
        meets = np.empty((2, span), np.bool_)
        for axis in range(2):
            for k in range(span):
                low = (first[n, axis] + k) * scale - offset[axis]
                meets[axis, k] = (
                    low + scale > cell[n, axis] - radius and low <= cell[n, axis] + radius
                )
        for p in range(span):
            if not meets[0, p]:
                continue
            row = first[n, 0] + p
            for q in range(span):
                if not meets[1, q]:
                    continue
                col, value = first[n, 1] + q, bits[n, p, q]
                if single:
                    pooled[n, 0, row, col] = _SINGLE_OF_CODE[value & 7]
                else:
                    pooled[n, 0, row, col] = (value & _CODE_OCCUPIED) > 0
                    pooled[n, 1, row, col] = (value & _CODE_FRONTIER) > 0
                    pooled[n, 2, row, col] = (value & _CODE_FREE) > 0
    return True


@numba.njit(cache=True, nogil=True)
def refresh_block_stats(
    codes: np.ndarray,
    row0: np.ndarray,
    col0: np.ndarray,
    cell: np.ndarray,
    radius: int,
    height: int,
    span: int,
    stats: np.ndarray,
) -> None:
    """``FrontierTracker.update`` with 8-cell blocks: recount the blocks near each robot.

    Blocks ``floor((cell - radius) / 8)`` (at least 0) to ``floor((cell + radius) / 8)`` (at
    most the last block), ``span`` per side (the last one repeated past it), each read from
    the window as :func:`explore.sim.word_window.word_block_stats` reads it.

    Args:
        codes: ``[N, rows, w]`` uint64 window words; ``row0``, ``col0`` ``[N]`` int64 their
            first map row and column.
        cell: ``[N, 2]`` int64 robot cells.
        radius: half-side (cells) of the refreshed square; height: map rows.
        stats: ``[N, h, w, 3]`` float32 (:func:`explore.sim.clusters.block_stats` of whole
            maps), updated in place.
    """
    num, rows, words = codes.shape
    last_block = (stats.shape[1] - 1, stats.shape[2] - 1)
    for n in range(num):
        first_r = max((cell[n, 0] - radius) // 8, 0)
        first_c = max((cell[n, 1] - radius) // 8, 0)
        last_r = min((cell[n, 0] + radius) // 8, last_block[0])
        last_c = min((cell[n, 1] + radius) // 8, last_block[1])
        for kr in range(span):
            block_row = min(first_r + kr, last_r)
            for kc in range(span):
                block_col = min(first_c + kc, last_c)
                word = min(max(block_col - col0[n] // 8, 0), words - 1)
                cells, row_sum, col_sum = 0, 0, 0
                for i in range(8):
                    map_row = block_row * 8 + i
                    if map_row >= height:
                        break
                    local = min(max(map_row - row0[n], 0), rows - 1)
                    frontier = (codes[n, local, word] >> _S2) & _LANES
                    count = np.int64((frontier * _LANES) >> _S56)  # sums the 0/1 bytes
                    cells += count
                    row_sum += count * map_row
                    col_sum += np.int64((frontier * _COLUMN_WEIGHTS) >> _S56)
                col_sum += cells * (block_col * 8)
                cells_f = np.float32(cells)
                stats[n, block_row, block_col, 0] = cells_f
                stats[n, block_row, block_col, 1] = np.float32(row_sum) + _HALF * cells_f
                stats[n, block_row, block_col, 2] = np.float32(col_sum) + _HALF * cells_f


@numba.njit(cache=True, nogil=True)
def _component_sums(
    count: np.ndarray, stats: np.ndarray, seed: int, mark: int, seen: np.ndarray, queue: np.ndarray
) -> tuple[float, float, float]:
    """Mark the 8-connected component of frontier blocks holding block ``seed`` (flat index
    of ``count`` ``[h, w]``) in ``seen`` with ``mark``; its float64 sums of ``stats`` ``[h *
    w, 3]`` (exact: the sums are of integers and half-integers)."""
    height, width = count.shape
    seen.flat[seed] = mark
    queue[0], size, head = seed, 1, 0
    total, row_sum, col_sum = 0.0, 0.0, 0.0
    while head < size:
        block = queue[head]
        head += 1
        total += np.float64(stats[block, 0])
        row_sum += np.float64(stats[block, 1])
        col_sum += np.float64(stats[block, 2])
        r, c = block // width, block % width
        for rr in range(max(r - 1, 0), min(r + 2, height)):
            for cc in range(max(c - 1, 0), min(c + 2, width)):
                if seen[rr, cc] != mark and count[rr, cc] > 0:
                    seen[rr, cc] = mark
                    queue[size] = rr * width + cc
                    size += 1
    return total, row_sum, col_sum


@numba.njit(cache=True, nogil=True)
def closest_cluster_centres(
    stats: np.ndarray, position: np.ndarray, min_size: int, goal: np.ndarray, found: np.ndarray
) -> None:
    """``closest_cluster(clusters_from_stats(stats, min_size), position)``, robot by robot.

    Clusters are the 8-connected components of the blocks holding frontier cells, kept when
    they hold at least ``min_size`` cells; a cluster's centre is its cells' mean centre. They
    are visited in raster order of their first block, the torch code's order, so the first of
    equally close clusters wins as there.

    Args:
        stats: ``[N, h, w, 3]`` float32 block statistics (count, row sum, column sum).
        position: ``[N, 2]`` float32 robot ``(row, col)`` in cells.
        goal: ``[N, 2]`` float32, written: the closest centre (zeros where there is none).
        found: ``[N]`` bool, written: whether there is a cluster.
    """
    num, height, width, _ = stats.shape
    seen = np.zeros((height, width), np.int64)  # the robot's mark: n + 1
    queue = np.empty(height * width, np.int64)
    for n in range(num):
        count = stats[n, :, :, 0]
        flat = stats[n].reshape(height * width, 3)
        best = np.float32(np.inf)
        goal[n, 0], goal[n, 1], found[n] = 0.0, 0.0, False
        for r in range(height):
            for c in range(width):
                if not count[r, c] > 0 or seen[r, c] == n + 1:
                    continue
                total, row_sum, col_sum = _component_sums(
                    count, flat, r * width + c, n + 1, seen, queue
                )
                if total < min_size:
                    continue
                centre_r, centre_c = np.float32(row_sum / total), np.float32(col_sum / total)
                d_r, d_c = centre_r - position[n, 0], centre_c - position[n, 1]
                dist2 = d_r * d_r + d_c * d_c
                if dist2 < best or not found[n]:
                    best, found[n] = dist2, True
                    goal[n, 0], goal[n, 1] = centre_r, centre_c


@numba.njit(cache=True, nogil=True)
def nearest_obstacle_dist2(
    belief: np.ndarray, points: np.ndarray, radius_cells: float, out: np.ndarray
) -> None:
    """:func:`explore.transforms.apf.nearest_obstacle_dist2`, point by point.

    Each row of the square within ``int(radius_cells) + 1`` cells of the point's cell is read
    in the torch search order of its columns (nearest first), up to its first occupied cell.

    Args:
        belief: ``[N, H, W]`` uint8.
        points: ``[N, P, 2]`` float32 ``(row, col)`` in cells.
        out: ``[N, P]`` float32, written: squared distances (cells^2), at most
            ``radius_cells ** 2``.
    """
    num, count = points.shape[:2]
    height, width = belief.shape[1:]
    reach = int(radius_cells) + 1
    cap = np.float32(radius_cells**2)
    for n in range(num):
        for k in range(count):
            p_row, p_col = points[n, k, 0], points[n, k, 1]
            c_row, c_col = np.int64(np.floor(p_row)), np.int64(np.floor(p_col))
            sign = -1 if p_col - np.float32(c_col) >= _HALF else 1  # right half: +1 first
            best = np.float32(np.inf)
            for row in range(c_row - reach, c_row + reach + 1):
                if row < 0 or row >= height:
                    continue
                for step in range(2 * reach + 1):
                    # 0, -1, 1, -2, 2, ... (times sign)
                    col = c_col + sign * ((step + 1) // 2) * (1 if step % 2 == 0 else -1)
                    if col < 0 or col >= width or belief[n, row, col] != OCCUPIED:
                        continue
                    d_col = np.float32(col) + _HALF - p_col
                    d_row = np.float32(row) + _HALF - p_row
                    dist2 = d_row * d_row + d_col * d_col
                    if dist2 < best:
                        best = dist2
                    break
            out[n, k] = min(best, cap)
