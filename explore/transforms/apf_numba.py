"""The APF reward's CPU kernel (numba): :func:`nearest_obstacle_dist2`, point by point.

It finds what :func:`explore.transforms.apf.nearest_obstacle_dist2` finds with batched torch
operations (the reference, and the CUDA path): the same cells read in the same order, every
distance the same float32 operations, ties broken as there (the nearest obstacle column in the
torch search order). It releases the GIL, and the caller splits the robots among torch's threads
(:func:`explore.sim.kernels.over_rows`).
"""

import numba
import numpy as np

from explore.contract import OCCUPIED

_HALF = np.float32(0.5)


@numba.njit(cache=True, nogil=True)
def _row_nearest(
    belief: np.ndarray, row: int, p_row: np.float32, p_col: np.float32, reach: int
) -> np.float32:
    """Squared distance from point ``(p_row, p_col)`` to the nearest occupied cell of one
    belief row ``row`` ``[W]`` within ``reach`` columns of the point's cell (``inf``: none),
    its columns read nearest first: 0, -1, 1, -2, 2, ... (times -1 in the cell's right half)."""
    c_col = np.int64(np.floor(p_col))
    sign = -1 if p_col - np.float32(c_col) >= _HALF else 1
    for step in range(2 * reach + 1):
        col = c_col + sign * ((step + 1) // 2) * (1 if step % 2 == 0 else -1)
        if col < 0 or col >= belief.shape[0] or belief[col] != OCCUPIED:
            continue
        d_col = np.float32(col) + _HALF - p_col
        d_row = np.float32(row) + _HALF - p_row
        return d_row * d_row + d_col * d_col
    return np.float32(np.inf)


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
    height = belief.shape[1]
    reach = int(radius_cells) + 1
    cap = np.float32(radius_cells**2)
    for n in range(num):
        for k in range(count):
            p_row, p_col = points[n, k, 0], points[n, k, 1]
            c_row = np.int64(np.floor(p_row))
            best = np.float32(np.inf)
            for row in range(max(c_row - reach, 0), min(c_row + reach + 1, height)):
                dist2 = _row_nearest(belief[n, row], row, p_row, p_col, reach)
                if dist2 < best:
                    best = dist2
            out[n, k] = min(best, cap)
