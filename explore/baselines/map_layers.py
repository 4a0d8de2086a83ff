"""The known-map layers the planners over real moves search on, kept up to date per step.

:func:`update_layers` computes, from one ``[H, W]`` belief, where the robot disc fits on known free
cells and which cells are frontier cells; :func:`refresh_layers` recomputes them only around the
cells that changed. :func:`forward_ok` checks a forward move against the first layer at the env's
sub-steps, :func:`label_clusters` groups frontier cells into clusters. Compiled with numba, one
row at a time.
"""

import numba
import numpy as np

from explore.contract import FREE, UNKNOWN


@numba.njit(cache=True, nogil=True)
def update_layers(
    belief: np.ndarray,
    fits: np.ndarray,
    frontier: np.ndarray,
    half_width: np.ndarray,
    row0: int,
    row1: int,
    col0: int,
    col1: int,
) -> None:
    """Recompute two layers of one belief inside rows ``[row0, row1)`` x cols ``[col0, col1)``
    (clipped to the map), in place.

    Args:
        belief: ``[H, W]`` uint8.
        fits: ``[H, W]`` bool: the robot disc centred on the cell lies on known free cells only
            (cells off the map are not free).
        frontier: ``[H, W]`` bool: known free cell with an unknown 4-neighbour.
        half_width: ``[2 R + 1]`` int64 (``SearchTables.disc_half_width``): the disc covers,
            on row offset ``dr``, the columns within ``half_width[dr + R]`` of its centre.
    """
    height, width = belief.shape
    r0, r1, c0, c1 = max(row0, 0), min(row1, height), max(col0, 0), min(col1, width)
    if r0 >= r1 or c0 >= c1:
        return
    reach = (half_width.shape[0] - 1) // 2
    widest = half_width.max()
    # clear[i, j]: free columns on both sides of (r0 - reach + i, c0 + j), at most `widest`;
    # -1 where that cell is not free
    clear = np.full((r1 - r0 + 2 * reach, c1 - c0), -1, dtype=np.int64)
    for i in range(clear.shape[0]):
        r = r0 - reach + i
        if r < 0 or r >= height:
            continue
        for c in range(c0, c1):
            if belief[r, c] != FREE:
                continue
            k = 0
            while (
                k < widest
                and c - k - 1 >= 0
                and c + k + 1 < width
                and belief[r, c - k - 1] == FREE
                and belief[r, c + k + 1] == FREE
            ):
                k += 1
            clear[i, c - c0] = k
    for r in range(r0, r1):
        for c in range(c0, c1):
            if belief[r, c] != FREE:
                fits[r, c] = False
                frontier[r, c] = False
                continue
            frontier[r, c] = (
                (r > 0 and belief[r - 1, c] == UNKNOWN)
                or (r + 1 < height and belief[r + 1, c] == UNKNOWN)
                or (c > 0 and belief[r, c - 1] == UNKNOWN)
                or (c + 1 < width and belief[r, c + 1] == UNKNOWN)
            )
            ok = True
            for i in range(half_width.shape[0]):
                if clear[r - r0 + i, c - c0] < half_width[i]:
                    ok = False
                    break
            fits[r, c] = ok


@numba.njit(cache=True, nogil=True)
def refresh_layers(
    belief: np.ndarray,
    seen: np.ndarray,
    fits: np.ndarray,
    frontier: np.ndarray,
    half_width: np.ndarray,
    row0: int,
    row1: int,
    col0: int,
    col1: int,
) -> bool:
    """Bring the layers of :func:`update_layers` up to date inside rows ``[row0, row1)`` x
    cols ``[col0, col1)``, recomputing them only around the cells where ``belief`` differs
    from ``seen`` (``[H, W]`` uint8, the belief the layers were computed from; updated in
    place). A layer cell depends on the belief within the disc's reach (and its 4-neighbours),
    so the cells compared are the box grown by that reach, and the layers recomputed are those
    within that reach of a changed cell: the same layers as :func:`update_layers` on the box.
    Returns whether any cell changed."""
    height, width = belief.shape
    grow_r = max((half_width.shape[0] - 1) // 2, 1)
    grow_c = max(half_width.max(), 1)
    lo_r, hi_r, lo_c, hi_c = height, -1, width, -1
    for r in range(max(row0 - grow_r, 0), min(row1 + grow_r, height)):
        for c in range(max(col0 - grow_c, 0), min(col1 + grow_c, width)):
            if belief[r, c] != seen[r, c]:
                seen[r, c] = belief[r, c]
                lo_r, hi_r = min(lo_r, r), max(hi_r, r)
                lo_c, hi_c = min(lo_c, c), max(hi_c, c)
    if hi_r >= 0:
        update_layers(
            belief,
            fits,
            frontier,
            half_width,
            lo_r - grow_r,
            hi_r + grow_r + 1,
            lo_c - grow_c,
            hi_c + grow_c + 1,
        )
    return hi_r >= 0


@numba.njit(cache=True, nogil=True)
def forward_ok(
    fits: np.ndarray, pos_r: float, pos_c: float, heading: int, substeps: np.ndarray, margin: int
) -> bool:
    """Whether the forward move from padded position ``(pos_r, pos_c)`` (float32) along heading
    index ``heading`` keeps the disc on known free cells at every one of the env's sub-steps."""
    height, width = fits.shape
    for k in range(substeps.shape[1]):
        r = np.int64(np.floor(np.float32(pos_r) + substeps[heading, k, 0])) - margin
        c = np.int64(np.floor(np.float32(pos_c) + substeps[heading, k, 1])) - margin
        if r < 0 or r >= height or c < 0 or c >= width or not fits[r, c]:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def label_clusters(
    frontier: np.ndarray,
    blacklist: np.ndarray,
    min_cells: int,
    box: np.ndarray,
    seen: np.ndarray,
    mark: int,
    buffer: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Clusters of frontier cells: 8-connected components of ``frontier & ~blacklist`` (both
    ``[H, W]`` bool) with at least ``min_cells`` cells.

    Args:
        box: ``[4]`` int64 rows ``[box[0], box[1])`` x cols ``[box[2], box[3])`` that hold every
            frontier cell (the whole map, or less when the caller knows where they are: the
            clusters are the same, found in the same raster order).
        seen: ``[H * W]`` int32 scratch: a cell is labelled where it equals ``mark``, which must
            differ from every earlier call's.
        buffer: ``[H * W]`` int64 scratch.

    Returns:
        ``cells [M]`` int64 flat cells of the kept clusters grouped by cluster (each in the
        order of a breadth-first walk from its first cell in raster order), and ``starts [C + 1]``
        int64 (cluster ``i`` holds ``cells[starts[i]:starts[i + 1]]``).
    """
    height, width = frontier.shape
    starts = [0]
    count = 0
    for r0 in range(max(box[0], 0), min(box[1], height)):
        for c0 in range(max(box[2], 0), min(box[3], width)):
            seed = r0 * width + c0
            if not frontier[r0, c0] or blacklist[r0, c0] or seen[seed] == mark:
                continue
            first = count
            seen[seed] = mark
            buffer[count] = seed
            count += 1
            head = first
            while head < count:
                cell = buffer[head]
                head += 1
                r, c = cell // width, cell % width
                for dr in range(-1, 2):
                    for dc in range(-1, 2):
                        rr, cc = r + dr, c + dc
                        if rr < 0 or rr >= height or cc < 0 or cc >= width:
                            continue
                        nb = rr * width + cc
                        if seen[nb] != mark and frontier[rr, cc] and not blacklist[rr, cc]:
                            seen[nb] = mark
                            buffer[count] = nb
                            count += 1
            if count - first < min_cells:
                count = first  # labelled, too small to keep
            else:
                starts.append(count)
    return buffer[:count].copy(), np.array(starts, dtype=np.int64)


@numba.njit(cache=True, nogil=True)
def frontier_box(frontier: np.ndarray, box: np.ndarray) -> None:
    """Write into ``box`` ``[4]`` int64 the bounding rows and cols ``[r0, r1, c0, c1)`` of the
    true cells of ``frontier`` ``[H, W]`` bool (an empty box when there are none)."""
    height, width = frontier.shape
    box[0], box[1], box[2], box[3] = height, 0, width, 0
    for r in range(height):
        for c in range(width):
            if frontier[r, c]:
                box[0], box[1] = min(box[0], r), max(box[1], r + 1)
                box[2], box[3] = min(box[2], c), max(box[3], c + 1)
