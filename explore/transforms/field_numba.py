"""The frontier field's CPU kernels (numba), one robot at a time: the blocks, the wavefront, the
image. Their outputs are identical to those of the batched torch kernels of
:mod:`explore.transforms.field_torch` (the reference, and the CUDA path), which
:class:`~explore.transforms.field_state.FieldState` runs everywhere else.

* :func:`refresh_blocks` recomputes the frontier and traversable blocks of a rectangle of
  blocks per row (around the robot after a step, the whole grid on a reset), block by block,
  stopping a block's scan as soon as its two flags are known.
* :func:`wavefront_rows` reproduces :func:`explore.sim.planning.wavefront` with the stop rule of
  :func:`~explore.transforms.field_torch.field_distances`. The torch wavefront is synchronous
  Bellman-Ford: sweep ``k`` sets every passable block to ``min(d, min over its 8 neighbours of
  d_nb + edge)`` of the distances after sweep ``k - 1``, in float32, so after ``k`` sweeps a
  block holds the shortest float32 length over paths of at most ``k`` edges (a shorter way with
  more edges arrives in a later sweep), and a row stops ``extra`` sweeps after the sweep that
  first reaches its robot's block or a neighbour of it, or when a sweep changes nothing. Its
  result depends on the number of sweeps, never on an order within a sweep (every block reads
  the previous sweep's values). This kernel runs the same sweeps sparsely: in sweep ``k`` only
  the blocks that changed in sweep ``k - 1`` push, with the values they had after it, to their
  neighbours (one that did not change has nothing new to offer), so each sweep ends with exactly
  the torch sweep's distances, at the cost of the blocks that change rather than of the grid.
* :func:`image_rows` draws the egocentric image (the codes, the steepest-descent path with
  ``argmin``'s first-of-equals rule, the crop gather) and :func:`distance_at_rows` reads
  :func:`~explore.transforms.field_torch.distance_at`.

They release the GIL (``nogil``) and :class:`~explore.transforms.field_state.FrontierField`
splits the robots among torch's threads (:func:`explore.sim.kernels.over_rows`). The kernels
take their arrays as structures (:class:`FlatField`, :class:`BlockGrids`, ...); block grids are
passed flattened, ``[N, h * w]`` (index ``row * w + col``). Every float is the same IEEE
float32 operation as in torch: ``d + 1`` and ``d + float32(sqrt 2)`` (adding to the minimum
of neighbours equals the minimum of the sums, rounding being monotonic).
"""

import math
from typing import NamedTuple

import numba
import numpy as np

from explore.contract import FREE, OCCUPIED, UNKNOWN
from explore.transforms.field_torch import FIELD_CLOSER, FIELD_FRONTIER, FIELD_PATH, FIELD_REACHABLE

#: the 8 moves of the block graph as ``torch``'s descent orders them: row-major around the block
_MOVE_ROW = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
_MOVE_COL = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)
_SQRT2 = np.float32(math.sqrt(2.0))
_ONE = np.float32(1.0)
#: ``[8]`` float32 edge length of each move, in blocks
_MOVE_LENGTH = np.array([_SQRT2, _ONE, _SQRT2, _ONE, _ONE, _SQRT2, _ONE, _SQRT2], np.float32)


def disc_half_widths(offsets: np.ndarray) -> np.ndarray:
    """``[2 R + 1]`` int64 half-width in columns of a disc footprint ``[K, 2]`` ``(d_row,
    d_col)`` (:func:`explore.sim.geometry.disc_offsets`) at each row offset ``-R .. R``, the
    runs :func:`explore.sim.planning.dilate` ORs; -1 where the footprint has no cell."""
    reach = int(np.abs(offsets).max())
    half = np.full(2 * reach + 1, -1, dtype=np.int64)
    for d_row, d_col in offsets:
        half[d_row + reach] = max(half[d_row + reach], abs(int(d_col)))
    return half


@numba.njit(cache=True, nogil=True)
def pose_blocks(
    pose: np.ndarray, block: int, blocks_h: int, blocks_w: int
) -> tuple[np.ndarray, np.ndarray]:
    """``[N, 2]`` int64 cell of each pose ``[N, 3]`` float32
    (:func:`explore.sim.grid.cell_of`) and ``[N, 2]`` int64 its block clamped onto the
    ``blocks_h x blocks_w`` grid (:func:`~explore.transforms.field_torch.block_of`)."""
    cell = np.empty((len(pose), 2), dtype=np.int64)
    robot_block = np.empty((len(pose), 2), dtype=np.int64)
    for n in range(len(pose)):
        for i, blocks in ((0, blocks_h), (1, blocks_w)):
            cell[n, i] = np.int64(np.floor(pose[n, i]))
            robot_block[n, i] = min(max(cell[n, i] // block, 0), blocks - 1)
    return cell, robot_block


@numba.njit(cache=True, nogil=True)
def _frontier_cell(cells: np.ndarray, row: int, col: int) -> bool:
    """Whether FREE cell ``(row, col)`` of one belief ``[H, W]`` has an UNKNOWN 4-neighbour
    (:func:`explore.sim.frontier.frontier_mask`; off the map is not unknown)."""
    height, width = cells.shape
    return (
        (row > 0 and cells[row - 1, col] == UNKNOWN)
        or (row + 1 < height and cells[row + 1, col] == UNKNOWN)
        or (col > 0 and cells[row, col - 1] == UNKNOWN)
        or (col + 1 < width and cells[row, col + 1] == UNKNOWN)
    )


@numba.njit(cache=True, nogil=True)
def _disc_clear(cells: np.ndarray, row: int, col: int, half_width: np.ndarray) -> bool:
    """Whether the robot disc at cell ``(row, col)`` of one belief ``[H, W]`` touches no
    OCCUPIED cell (``half_width``: :func:`disc_half_widths`; off the map is not occupied)."""
    height, width = cells.shape
    reach = (len(half_width) - 1) // 2
    for i in range(len(half_width)):
        half = half_width[i]
        r = row + i - reach
        if half < 0 or r < 0 or r >= height:
            continue
        for c in range(max(col - half, 0), min(col + half + 1, width)):
            if cells[r, c] == OCCUPIED:
                return False
    return True


@numba.njit(cache=True, nogil=True)
def _block_flags(
    cells: np.ndarray,
    block_row: int,
    block_col: int,
    block: int,
    min_frontier_cells: int,
    half_width: np.ndarray,
) -> tuple[bool, bool]:
    """Whether block ``(block_row, block_col)`` of one belief ``[H, W]`` is a frontier block
    and whether it is traversable; the scan stops once both are known."""
    height, width = cells.shape
    count, clear = 0, False
    for row in range(block_row * block, min(block_row * block + block, height)):
        for col in range(block_col * block, min(block_col * block + block, width)):
            if cells[row, col] != FREE:
                continue
            if count < min_frontier_cells and _frontier_cell(cells, row, col):
                count += 1
            if not clear:
                clear = _disc_clear(cells, row, col, half_width)
        if clear and count >= min_frontier_cells:
            break
    return count >= min_frontier_cells, clear


class BlockRule(NamedTuple):
    """What decides a block's two flags (:func:`~explore.transforms.field_torch.field_blocks`).

    Attributes:
        block: block side in cells.
        min_frontier_cells: frontier cells a frontier block holds.
        half_width: the robot disc (:func:`disc_half_widths`).
    """

    block: int
    min_frontier_cells: int
    half_width: np.ndarray


class BlockGrids(NamedTuple):
    """The frontier and traversable blocks of every row: ``[N, h, w]`` bool each."""

    frontier: np.ndarray
    traversable: np.ndarray


class RefreshSquare(NamedTuple):
    """The square of blocks refreshed per row: ``first`` ``[N, 2]`` int64 first block (row,
    col; may lie off the grid: only its blocks on the grid are written), ``span`` blocks a
    side."""

    first: np.ndarray
    span: int


class FlatField(NamedTuple):
    """The block grids of every row flattened, ``[N, h * w]`` (index ``row * w + col``):
    ``frontier`` and ``traversable`` bool, ``distance`` float32 (``inf`` where unreached)."""

    frontier: np.ndarray
    traversable: np.ndarray
    distance: np.ndarray


class Robots(NamedTuple):
    """Where each robot is: ``block`` and ``cell`` ``[N, 2]`` int64 (its block on the grid,
    its cell), ``heading`` ``[N]`` int64 heading index."""

    block: np.ndarray
    cell: np.ndarray
    heading: np.ndarray


class ImageGeometry(NamedTuple):
    """How :func:`image_rows` draws.

    Attributes:
        crop: ``[num_headings, 2, C * C]`` int32 ``d_row`` and ``d_col`` of each crop pixel
            (:func:`explore.sim.egocentric.crop_offsets`).
        map_shape: ``(H, W)`` of the beliefs, cells.
        blocks_w: ``w``, blocks per grid row.
        block: block side in cells.
        path_length: moves of the descent path drawn.
    """

    crop: np.ndarray
    map_shape: tuple[int, int]
    blocks_w: int
    block: int
    path_length: int


class Scratch(NamedTuple):
    """:func:`_sweeps`' scratch for one row of ``h * w`` blocks: ``changed`` ``[2, h * w]``
    int64 and ``values`` ``[2, h * w]`` float32 (the blocks changed in the last sweep and
    their values, double-buffered), ``stamp`` ``[h * w]`` int64 (stamps below the current
    mark are stale)."""

    changed: np.ndarray
    values: np.ndarray
    stamp: np.ndarray


@numba.njit(cache=True, nogil=True)
def refresh_blocks(
    belief: np.ndarray, rows: np.ndarray, square: RefreshSquare, grids: BlockGrids, rule: BlockRule
) -> None:
    """Recompute, in place, the blocks of :func:`~explore.transforms.field_torch.field_blocks`
    in a square of blocks per listed row.

    Args:
        belief: ``[N, H, W]`` uint8 beliefs.
        rows: ``[M]`` int64 rows to refresh; ``square`` one square per listed row.
        grids: every row's blocks, written.
        rule: the block size, frontier threshold and robot disc.
    """
    frontier, traversable = grids
    block, min_cells, half_width = rule
    blocks_h, blocks_w = frontier.shape[1:]
    first, span = square.first, square.span
    for m in range(len(rows)):
        n = rows[m]
        for block_row in range(max(first[m, 0], 0), min(first[m, 0] + span, blocks_h)):
            for block_col in range(max(first[m, 1], 0), min(first[m, 1] + span, blocks_w)):
                flags = _block_flags(belief[n], block_row, block_col, block, min_cells, half_width)
                frontier[n, block_row, block_col], traversable[n, block_row, block_col] = flags


@numba.njit(cache=True, nogil=True)
def _row_differs(cells: np.ndarray, old: np.ndarray, first: int, end: int) -> bool:
    """Whether two rows of cells ``[W]`` uint8 differ in columns ``first .. end - 1``."""
    differs = 0
    for col in range(first, end):  # no branch: the compiler vectorises it
        differs |= cells[col] ^ old[col]
    return differs != 0


@numba.njit(cache=True, nogil=True)
def _mark_changed(
    cells: np.ndarray,
    old: np.ndarray,
    cell: np.ndarray,
    radius_cells: int,
    bounds: tuple[int, int, int, int],
    reads: tuple[int, int],
    dirty: np.ndarray,
) -> None:
    """Flag in ``dirty`` ``[h, w]`` the blocks of ``bounds`` ``(row0, col0, row1, col1)`` that
    read a cell within ``radius_cells`` of ``cell`` ``[2]`` where one belief ``cells`` ``[H,
    W]`` differs from ``old``, and bring ``old`` up to date there; ``reads`` ``(halo,
    block)``: a block reads its cells and those up to ``halo`` cells around them."""
    height, width = cells.shape
    row0, col0, row1, col1 = bounds
    halo, block = reads
    first_col = max(cell[1] - radius_cells, 0)
    end_col = min(cell[1] + radius_cells + 1, width)
    for row in range(max(cell[0] - radius_cells, 0), min(cell[0] + radius_cells + 1, height)):
        if not _row_differs(cells[row], old[row], first_col, end_col):
            continue
        for col in range(first_col, end_col):
            if cells[row, col] == old[row, col]:
                continue
            old[row, col] = cells[row, col]
            for block_row in range(
                max((row - halo) // block, row0), min((row + halo) // block + 1, row1)
            ):
                for block_col in range(
                    max((col - halo) // block, col0), min((col + halo) // block + 1, col1)
                ):
                    dirty[block_row, block_col] = True


@numba.njit(cache=True, nogil=True)
def refresh_changed_blocks(
    belief: np.ndarray,
    seen: np.ndarray,
    cell: np.ndarray,
    radius_cells: int,
    square: RefreshSquare,
    grids: BlockGrids,
    rule: BlockRule,
) -> None:
    """:func:`refresh_blocks` of every row, restricted to the blocks of its square that read a
    cell where ``belief`` differs from ``seen``, the belief the blocks were computed from
    (the others would come out as they are); ``seen`` is then brought up to date there.

    Only the cells within ``radius_cells`` of the robot are compared: the update radius
    promises that the step changed no other cell, which is also what makes the torch refresh
    of the square equal to a full recompute. A block reads its cells and those up to ``halo =
    max(1, disc reach)`` cells around them (an unknown neighbour, a wall under the disc).

    Args:
        belief: ``[N, H, W]`` uint8 beliefs.
        seen: ``[N, H, W]`` uint8, updated in place where compared.
        cell: ``[N, 2]`` int64 cell of each robot.
        radius_cells: the update radius.
        square, grids, rule: as in :func:`refresh_blocks`, every row listed.
    """
    frontier, traversable = grids
    block, min_cells, half_width = rule
    blocks_h, blocks_w = frontier.shape[1:]
    first, span = square.first, square.span
    reads = (max(1, (len(half_width) - 1) // 2), block)
    dirty = np.zeros((blocks_h, blocks_w), dtype=np.bool_)
    for n in range(len(belief)):
        row0, col0 = max(first[n, 0], 0), max(first[n, 1], 0)
        row1, col1 = min(first[n, 0] + span, blocks_h), min(first[n, 1] + span, blocks_w)
        if row0 >= row1 or col0 >= col1:
            continue
        cells, bounds = belief[n], (row0, col0, row1, col1)
        _mark_changed(cells, seen[n], cell[n], radius_cells, bounds, reads, dirty)
        for block_row in range(row0, row1):
            for block_col in range(col0, col1):
                if dirty[block_row, block_col]:
                    dirty[block_row, block_col] = False
                    flags = _block_flags(cells, block_row, block_col, block, min_cells, half_width)
                    frontier[n, block_row, block_col] = flags[0]
                    traversable[n, block_row, block_col] = flags[1]


@numba.njit(cache=True, nogil=True)
def _seed_frontier(frontier: np.ndarray, distance: np.ndarray, scratch: Scratch) -> int:
    """Set one row's ``distance`` ``[h * w]`` to 0 at its frontier blocks and ``inf`` elsewhere,
    and list the frontier blocks as changed (buffer 0); returns how many there are."""
    size = 0
    for b in range(len(distance)):
        distance[b] = np.inf
        if frontier[b]:
            distance[b] = 0.0
            scratch.changed[0, size] = b
            scratch.values[0, size] = 0.0
            size += 1
    return size


@numba.njit(cache=True, nogil=True)
def _sweep(
    traversable: np.ndarray,
    frontier: np.ndarray,
    distance: np.ndarray,
    blocks_w: int,
    now: int,
    size: int,
    scratch: Scratch,
    mark: int,
) -> int:
    """One sweep over one row's blocks: the ``size`` blocks of buffer ``now`` push their values
    to their neighbours; the blocks that improve are listed in buffer ``1 - now`` (stamped
    ``mark``). Returns how many there are."""
    blocks_h = len(distance) // blocks_w
    following = 0
    for i in range(size):
        at, value = scratch.changed[now, i], scratch.values[now, i]
        at_row, at_col = at // blocks_w, at % blocks_w
        for k in range(8):
            row, col = at_row + _MOVE_ROW[k], at_col + _MOVE_COL[k]
            if row < 0 or row >= blocks_h or col < 0 or col >= blocks_w:
                continue
            to = row * blocks_w + col
            offer = value + _MOVE_LENGTH[k]
            if (traversable[to] or frontier[to]) and offer < distance[to]:
                distance[to] = offer
                if scratch.stamp[to] != mark:
                    scratch.stamp[to] = mark
                    scratch.changed[1 - now, following] = to
                    following += 1
    return following


@numba.njit(cache=True, nogil=True)
def _sweeps(
    field: FlatField,
    n: int,
    blocks_w: int,
    stops: np.ndarray,
    limits: tuple[int, int],
    scratch: Scratch,
    mark: int,
) -> int:
    """Row ``n``'s wavefront (see the module docstring), written into ``field.distance[n]``;
    ``stops`` the flat stop blocks; ``limits`` ``(extra, max_sweeps)``. Returns the next
    unused stamp."""
    frontier, traversable, distance = field.frontier[n], field.traversable[n], field.distance[n]
    extra, max_sweeps = limits
    size = _seed_frontier(frontier, distance, scratch)
    now, remaining = 0, extra
    for _ in range(max_sweeps):
        mark += 1
        size = _sweep(traversable, frontier, distance, blocks_w, now, size, scratch, mark)
        now = 1 - now
        for i in range(size):
            scratch.values[now, i] = distance[scratch.changed[now, i]]
        for stop in stops:
            if distance[stop] < np.inf:
                remaining -= 1
                break
        if size == 0 or remaining < 0:
            break
    return mark


@numba.njit(cache=True, nogil=True)
def wavefront_rows(field: FlatField, robot_block: np.ndarray, blocks_w: int, extra: int) -> None:
    """Every row's path lengths in blocks to the nearest frontier block, as
    :func:`~explore.transforms.field_torch.field_distances` (see the module docstring).

    Args:
        field: every row's blocks; its ``distance`` is written (``inf`` where unreached).
        robot_block: ``[N, 2]`` int64 block of each robot, on the grid.
        blocks_w: ``w``.
        extra: sweeps after a robot's block or a neighbour of it is reached.
    """
    num, size = field.distance.shape
    blocks_h = size // blocks_w
    scratch = Scratch(
        np.empty((2, size), dtype=np.int64),
        np.empty((2, size), dtype=np.float32),
        np.zeros(size, dtype=np.int64),
    )
    stops = np.empty(9, dtype=np.int64)
    mark = 0
    for n in range(num):
        count = 0
        for d_row in range(-1, 2):
            for d_col in range(-1, 2):
                row, col = robot_block[n, 0] + d_row, robot_block[n, 1] + d_col
                if 0 <= row < blocks_h and 0 <= col < blocks_w:
                    stops[count] = row * blocks_w + col
                    count += 1
        limits = (extra, 4 * (blocks_h + blocks_w))
        mark = _sweeps(field, n, blocks_w, stops[:count], limits, scratch, mark)


@numba.njit(cache=True, nogil=True)
def _neighbour(distance: np.ndarray, blocks_w: int, at: int, k: int) -> np.float32:
    """Distance of move ``k``'s neighbour of flat block ``at`` (``inf`` off the grid)."""
    row, col = at // blocks_w + _MOVE_ROW[k], at % blocks_w + _MOVE_COL[k]
    if row < 0 or row * blocks_w >= len(distance) or col < 0 or col >= blocks_w:
        return np.float32(np.inf)
    return distance[row * blocks_w + col]


@numba.njit(cache=True, nogil=True)
def _distance_at(distance: np.ndarray, blocks_w: int, at: int) -> np.float32:
    """``relax`` of one row's distances ``[h * w]`` at flat block ``at``: its own distance or
    one move more than a neighbour's, whichever is less."""
    best = distance[at]
    for k in range(8):
        best = min(best, _neighbour(distance, blocks_w, at, k) + _MOVE_LENGTH[k])
    return best


@numba.njit(cache=True, nogil=True)
def distance_at_rows(distance: np.ndarray, robot_block: np.ndarray, blocks_w: int) -> np.ndarray:
    """``[N]`` float32 :func:`~explore.transforms.field_torch.distance_at` of distances ``[N, h *
    w]`` float32 at blocks ``[N, 2]`` int64."""
    out = np.empty(len(distance), dtype=np.float32)
    for n in range(len(distance)):
        at = robot_block[n, 0] * blocks_w + robot_block[n, 1]
        out[n] = _distance_at(distance[n], blocks_w, at)
    return out


@numba.njit(cache=True, nogil=True)
def _descend(
    distance: np.ndarray, blocks_w: int, at: int, value: np.float32, path: np.ndarray
) -> int:
    """The descent of :func:`~explore.transforms.field_torch.descent_path` from flat block ``at``
    of distance ``value`` over one row's distances ``[h * w]``: writes its blocks into ``path``
    (``[length + 1]`` int64, ``at`` first) and returns how many it has (it may end early)."""
    path[0] = at
    for i in range(1, len(path)):
        which = 0
        score = _neighbour(distance, blocks_w, at, 0) + _MOVE_LENGTH[0]
        for k in range(1, 8):
            offer = _neighbour(distance, blocks_w, at, k) + _MOVE_LENGTH[k]
            if offer < score:
                which, score = k, offer
        best = _neighbour(distance, blocks_w, at, which)
        if not best < value:
            return i
        at += _MOVE_ROW[which] * blocks_w + _MOVE_COL[which]
        value = best
        path[i] = at
    return len(path)


@numba.njit(cache=True, nogil=True)
def _cell_blocks(size: int, margin: int, block: int, stride: int, off_grid: int) -> np.ndarray:
    """``[size + 2 margin]`` int64: for cell ``i - margin`` of a map side, ``(i - margin) //
    block * stride``, and ``off_grid`` off the map."""
    out = np.full(size + 2 * margin, off_grid, dtype=np.int64)
    for i in range(size):
        out[i + margin] = i // block * stride
    return out


@numba.njit(cache=True, nogil=True)
def _code_blocks(
    field: FlatField, n: int, robot_cell: np.ndarray, d0: np.float32, reads: tuple, code: np.ndarray
) -> None:
    """Write into ``code`` ``[h * w + 1]`` uint8 the image code of row ``n``'s blocks within
    ``span`` blocks of the robot's cell; ``reads`` ``(on_path [h * w] bool, blocks_w, block,
    span)``; ``d0`` the robot's distance."""
    on_path, blocks_w, block, span = reads
    frontier, distance = field.frontier[n], field.distance[n]
    size = len(distance)
    row0, col0 = robot_cell[0] // block, robot_cell[1] // block
    for block_r in range(max(row0 - span, 0), min(row0 + span + 1, size // blocks_w)):
        for b in range(
            block_r * blocks_w + max(col0 - span, 0),
            block_r * blocks_w + min(col0 + span + 1, blocks_w),
        ):
            value = 0
            if frontier[b]:
                value = FIELD_FRONTIER
            elif on_path[b]:
                value = FIELD_PATH
            elif distance[b] < d0:
                value = FIELD_CLOSER
            elif distance[b] < np.inf:
                value = FIELD_REACHABLE
            code[b] = value


@numba.njit(cache=True, nogil=True)
def image_rows(
    field: FlatField, robots: Robots, geometry: ImageGeometry, image: np.ndarray
) -> None:
    """Every row's frontier-field image, as :func:`~explore.transforms.field_torch.field_image`.

    Args:
        field: every row's blocks and distances (:func:`wavefront_rows`).
        robots: each robot's block, cell and heading index.
        geometry: the crop offsets (at most ``reach`` in size), map and block sizes, and the
            drawn path's length.
        image: ``[N, C * C]`` uint8, written.
    """
    height, width = geometry.map_shape
    blocks_w, block, crop = geometry.blocks_w, geometry.block, geometry.crop
    size = field.distance.shape[1]
    reach = np.abs(crop).max()
    # a pixel's block is block_row[row + reach] + block_col[col + reach] (clamped to ``size``,
    # a code of 0, off the map); its code comes from the blocks around the robot
    block_row = _cell_blocks(height, reach, block, blocks_w, size)
    block_col = _cell_blocks(width, reach, block, 1, size)
    code = np.zeros(size + 1, dtype=np.uint8)
    on_path = np.zeros(size, dtype=np.bool_)
    path = np.empty(geometry.path_length + 1, dtype=np.int64)
    reads = (on_path, blocks_w, block, reach // block + 1)  # span: blocks robot to pixel
    for n in range(len(field.distance)):
        distance, cell = field.distance[n], robots.cell[n]
        at = robots.block[n, 0] * blocks_w + robots.block[n, 1]
        d0 = _distance_at(distance, blocks_w, at)
        steps = _descend(distance, blocks_w, at, d0, path) if d0 < np.inf else 0
        on_path[path[:steps]] = True
        _code_blocks(field, n, cell, d0, reads, code)
        on_path[path[:steps]] = False
        d_row, d_col = crop[robots.heading[n], 0], crop[robots.heading[n], 1]
        row, col = cell[0] + reach, cell[1] + reach
        last_row, last_col = len(block_row) - 1, len(block_col) - 1
        for p in range(len(d_row)):  # a robot off the map reads the margins' off_grid
            pixel_row = block_row[min(max(row + d_row[p], 0), last_row)]
            pixel_col = block_col[min(max(col + d_col[p], 0), last_col)]
            image[n, p] = code[min(pixel_row + pixel_col, size)]
