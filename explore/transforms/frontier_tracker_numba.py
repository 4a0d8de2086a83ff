"""The frontier tracker's CPU kernels (numba), robot by robot: :func:`refresh_block_stats`
recounts the frontier blocks near each robot from the step's word window, and
:func:`closest_cluster_centres` finds the closest frontier cluster.

Their outputs are bit-identical to the batched torch code of
:class:`~explore.transforms.frontier_tracker.FrontierTracker` (the reference, and the CUDA
path): every count and sum is an integer or a float32 value produced by the same IEEE float32
operations in the same order, cluster sums are exact in float64 whatever their order, and ties
are broken as the torch code breaks them (the first cluster in raster order of its first
block). They release the GIL, and the tracker splits the robots among torch's threads
(:func:`explore.sim.kernels.over_rows`).
"""

import numba
import numpy as np

from explore.sim.word_window_numba import COLUMN_WEIGHTS, LANES, S2, S56, WindowArrays

_HALF = np.float32(0.5)


@numba.njit(cache=True, nogil=True)
def _block_stats(
    codes: np.ndarray, origin: tuple[int, int], block: tuple[int, int], height: int
) -> tuple[np.float32, np.float32, np.float32]:
    """Frontier cell count, row-centre sum and column-centre sum (float32) of the 8-cell
    ``block`` ``(row, col)``, read from one robot's window words ``codes`` ``[rows, w]``
    uint64 whose first map row and column are ``origin``; ``height`` map rows."""
    rows, words = codes.shape
    word = min(max(block[1] - origin[1] // 8, 0), words - 1)
    cells, row_sum, col_sum = 0, 0, 0
    for i in range(8):
        map_row = block[0] * 8 + i
        if map_row >= height:
            break
        local = min(max(map_row - origin[0], 0), rows - 1)
        frontier = (codes[local, word] >> S2) & LANES
        count = np.int64((frontier * LANES) >> S56)  # sums the 0/1 bytes
        cells += count
        row_sum += count * map_row
        col_sum += np.int64((frontier * COLUMN_WEIGHTS) >> S56)
    col_sum += cells * (block[1] * 8)
    cells_f = np.float32(cells)
    return cells_f, np.float32(row_sum) + _HALF * cells_f, np.float32(col_sum) + _HALF * cells_f


@numba.njit(cache=True, nogil=True)
def refresh_block_stats(
    window: WindowArrays, cell: np.ndarray, radius: int, height: int, span: int, stats: np.ndarray
) -> None:
    """``FrontierTracker.update`` with 8-cell blocks: recount the blocks near each robot.

    Blocks ``floor((cell - radius) / 8)`` (at least 0) to ``floor((cell + radius) / 8)`` (at
    most the last block), ``span`` per side (the last one repeated past it), each read from
    the window as :func:`explore.sim.word_window.word_block_stats` reads it.

    Args:
        window: the robots' windows, ``codes`` ``[N, rows, w]`` uint64 words.
        cell: ``[N, 2]`` int64 robot cells.
        radius: half-side (cells) of the refreshed square; height: map rows.
        stats: ``[N, h, w, 3]`` float32 (:func:`explore.sim.clusters.block_stats` of whole
            maps), updated in place.
    """
    last_block = (stats.shape[1] - 1, stats.shape[2] - 1)
    for n in range(len(cell)):
        codes, origin = window.codes[n], (window.row0[n], window.col0[n])
        first_r = max((cell[n, 0] - radius) // 8, 0)
        first_c = max((cell[n, 1] - radius) // 8, 0)
        last_r = min((cell[n, 0] + radius) // 8, last_block[0])
        last_c = min((cell[n, 1] + radius) // 8, last_block[1])
        for kr in range(span):
            block_row = min(first_r + kr, last_r)
            for kc in range(span):
                block_col = min(first_c + kc, last_c)
                values = _block_stats(codes, origin, (block_row, block_col), height)
                for k in range(3):
                    stats[n, block_row, block_col, k] = values[k]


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
