"""Planning over the robot's real moves: viewing poses of frontiers and an A* over (cell, heading).

The kernels here are the planning core of :mod:`explore.baselines.motion_planners`. They work on
one row at a time, on numpy arrays, compiled with numba; the policies loop over the rows that need
a new plan and keep the cheap per-step work (one table look-up per row) in the same compiled loop.

**Motion lattice.** A search state is a robot cell ``(r, c)`` and a heading index ``k``; it carries
the exact continuous position of the best path that reached it, in the env's *padded* float32
coordinates (``pose + margin``), so that every planned move is the move the env will make, bit
for bit: a forward move is checked at the env's own sub-step positions
(:func:`explore.sim.motion.forward_substeps`, float32), each of which must put the robot disc on
known free cells (unknown and off-map cells block), and lands on the last one; a turn changes the
heading index by one. Every action costs one step. The search is A* with the heuristic of
:func:`heuristic_steps`, a lower bound on the steps left taken from a geodesic distance field of
the target frontier cells (:func:`geodesic`). Keeping one position per (cell, heading) makes it a
hybrid A*: exact moves, merged states. On random rooms it finds as few steps as a brute-force
search over exact poses with nothing merged (``tests/test_motion_search.py``); merging can in
principle lose a path that only a different position in the same cell allows.

**Viewing poses.** The env's laser is a trie of beam cells per sector
(:mod:`explore.sim.raycast`); a pose *sees* a target frontier cell ``f`` when one of its beams
reaches ``f`` over known free cells and goes on into an ``UNKNOWN`` cell ``u`` within
``view_range`` cells: the env's laser, cast from that pose, reveals ``u`` (and ``f``). This is the
env's own visibility test on the known map, so a viewing pose never promises what the laser will
not deliver. A search may ask for a pose that reveals at least ``min_gain`` such unknown cells
(counted once per beam-tree node).

Distances of :func:`geodesic` are chamfer distances in fifths of a cell (5 per side step, 7 per
diagonal step between cells whose two shared neighbours are free too).
"""

import math
from typing import NamedTuple

import numba
import numpy as np
import torch

from explore.contract import FREE, UNKNOWN
from explore.sim.geometry import disc_offsets
from explore.sim.motion import forward_substeps
from explore.sim.params import SimParams
from explore.sim.raycast import laser_tables

SIDE = 5
"""Chamfer cost of a side step, in fifths of a cell (:func:`geodesic`)."""
DIAGONAL = 7
"""Chamfer cost of a diagonal step, in fifths of a cell."""
FAR = np.int32(2**30)
"""Geodesic distance of cells the field did not reach."""

_KEY_BITS = 23  # A* heap entries: (f, -g) above the state key


class SearchTables(NamedTuple):
    """Everything the kernels need from the simulator parameters, as numpy arrays (a named
    tuple, which the kernels take as one argument).

    Attributes:
        substeps: ``[K, S, 2]`` float32 displacement of each forward sub-step for each of the
            ``K`` headings, in cells (the last one is the whole move), exactly as the env adds
            them to its float32 positions.
        disc_half_width: ``[2 R + 1]`` int64: the robot disc covers, on row offset ``dr``
            (``|dr| <= R``), the columns within ``disc_half_width[dr + R]`` of its centre cell.
        node_dr, node_dc: ``[N]`` int64 cell offset of each laser trie node from the robot cell;
            the nodes are in depth-first order (a node, then its subtrees).
        node_parent: ``[N]`` int64 parent node (-1 for the sector roots).
        node_sector: ``[N]`` int64 laser sector of each node.
        node_dist2: ``[N]`` float64 squared distance of the node's cell centre from the robot's
            cell centre, cells^2.
        node_skip: ``[N]`` int64 the node after the subtree of each node.
        node_rank: ``[N]`` int64 the node's place in the env's laser order (by level: a beam
            cell before every cell further along any beam).
        node_reach2: ``[N]`` float64 the smallest ``node_dist2`` in the node's subtree.
        view_mask: ``[K]`` int64 bit mask of the sectors in the field of view of each heading.
        margin: the env's occupied margin in cells (padded position = pose + margin).
    """

    substeps: np.ndarray
    disc_half_width: np.ndarray
    node_dr: np.ndarray
    node_dc: np.ndarray
    node_parent: np.ndarray
    node_sector: np.ndarray
    node_dist2: np.ndarray
    node_skip: np.ndarray
    node_rank: np.ndarray
    node_reach2: np.ndarray
    view_mask: np.ndarray
    margin: int

    @property
    def num_headings(self) -> int:
        return self.substeps.shape[0]


def search_tables(params: SimParams) -> SearchTables:
    """The :class:`SearchTables` of ``params`` (sub-steps computed by the env's own kernel)."""
    num = params.num_headings
    _, substeps = forward_substeps(torch.zeros(num, 2), torch.arange(num), params)
    laser = laser_tables(params)
    starts = laser.level_starts
    parent = np.full(laser.node_cell.numel(), -1, dtype=np.int64)
    for level, in_level in enumerate(laser.parent_in_level, start=1):
        parent[starts[level] : starts[level + 1]] = starts[level - 1] + in_level.numpy()
    sector = np.empty_like(parent)
    sector[: starts[1]] = np.arange(starts[1])
    for node in range(starts[1], len(parent)):
        sector[node] = sector[parent[node]]
    offsets = laser.cell_offsets.numpy()[laser.node_cell.numpy()]
    order, skip = _depth_first(parent)
    new_index = np.empty_like(order)
    new_index[order] = np.arange(len(order))
    parent = np.where(parent[order] >= 0, new_index[np.maximum(parent[order], 0)], -1)
    offsets, sector = offsets[order], sector[order]
    dist2 = (offsets.astype(np.float64) ** 2).sum(1)
    reach2 = dist2.copy()
    for node in range(len(order) - 1, -1, -1):  # children come after their parent
        if parent[node] >= 0:
            reach2[parent[node]] = min(reach2[parent[node]], reach2[node])
    disc = disc_offsets(params.robot_radius_cells)
    reach = int(np.abs(disc[:, 0]).max())
    half_width = np.array(
        [np.abs(disc[disc[:, 0] == dr, 1]).max() for dr in range(-reach, reach + 1)]
    )
    heading = np.arange(num)[:, None]
    in_view = (np.arange(num)[None, :] - heading - laser.fov_sector_shift) % num < laser.fov_sectors
    return SearchTables(
        substeps=substeps.numpy().astype(np.float32),
        disc_half_width=half_width.astype(np.int64),
        node_dr=np.ascontiguousarray(offsets[:, 0]),
        node_dc=np.ascontiguousarray(offsets[:, 1]),
        node_parent=parent,
        node_sector=sector,
        node_dist2=dist2,
        node_skip=skip,
        node_rank=order,
        node_reach2=reach2,
        view_mask=(in_view * (1 << np.arange(num))[None, :]).sum(1).astype(np.int64),
        margin=params.margin_cells,
    )


def _depth_first(parent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth-first order of a forest given by ``parent`` ``[N]`` int64 (-1: a root; parents
    before children), children by index: ``(order [N]`` old index of each new node, ``skip [N]``
    new index after each new node's subtree)."""
    children: list[list[int]] = [[] for _ in parent]
    roots = []
    for node, up in enumerate(parent):
        (children[up] if up >= 0 else roots).append(node)
    order, skip = [], np.zeros(len(parent), dtype=np.int64)
    stack = [(node, False) for node in reversed(roots)]
    while stack:
        node, done = stack.pop()
        if done:
            skip[node] = len(order)
            continue
        order.append(node)
        stack.append((node, True))
        stack.extend((child, False) for child in reversed(children[node]))
    order = np.array(order, dtype=np.int64)
    return order, skip[order]


def heuristic_offset(view_range_cells: float) -> float:
    """Geodesic distance (cells) within which a viewing pose of a target may lie, when its
    beams reveal cells up to ``view_range_cells`` away: the target cell is on such a beam and a
    beam's cells are 4-connected, so its chamfer length is at most sqrt(2) times that range,
    plus the robot cell's half diagonal."""
    return math.sqrt(2.0) * view_range_cells + 2.0


def step_reach(params: SimParams) -> float:
    """Largest drop of the chamfer field (cells) over one forward move: the octile length of the
    move's 8-connected cell path, at most ``forward (cos a + (sqrt 2 - 1) sin a)`` at the
    headings' worst angle ``a``, plus one diagonal for the cell rounding at each end."""
    angles = np.radians(np.arange(params.num_headings) * params.turn_deg)
    d_row, d_col = np.abs(np.sin(angles)), np.abs(np.cos(angles))
    octile = np.maximum(d_row, d_col) + (math.sqrt(2.0) - 1) * np.minimum(d_row, d_col)
    return float(params.forward_cells * octile.max()) + 2 * math.sqrt(2.0)


# --------------------------------------------------------------------------- heaps


@numba.njit(cache=True, nogil=True)
def _push(heap: np.ndarray, size: int, item: int) -> int:
    """Push ``item`` onto the int64 min-heap ``heap[:size]``; returns the new size."""
    i = size
    heap[i] = item
    while i > 0:
        up = (i - 1) >> 1
        if heap[up] <= item:
            break
        heap[i] = heap[up]
        i = up
    heap[i] = item
    return size + 1


@numba.njit(cache=True, nogil=True)
def _pop(heap: np.ndarray, size: int) -> tuple[int, int]:
    """Pop the smallest item of ``heap[:size]``: ``(item, new size)``."""
    top = heap[0]
    size -= 1
    last = heap[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and heap[child + 1] < heap[child]:
            child += 1
        if heap[child] >= last:
            break
        heap[i] = heap[child]
        i = child
    if size > 0:
        heap[i] = last
    return top, size


# ------------------------------------------------------------------ map layers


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
        half_width: ``[2 R + 1]`` int64 (:attr:`SearchTables.disc_half_width`): the disc covers,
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


# ------------------------------------------------------------------- geodesics


_BUCKETS = 8  # a circular bucket per distance, more than the longest step (DIAGONAL)
FIELD_META = 7 + _BUCKETS
"""Length of a geodesic field's ``meta`` array (:func:`field_open`)."""


class GeodesicField(NamedTuple):
    """A chamfer geodesic field grown on demand (:func:`field_open`), over maps of ``H * W``
    cells.

    Attributes:
        dist: ``[H * W]`` int32 tentative distances, :data:`FAR` where not reached yet.
        buckets: ``[_BUCKETS, H * W]`` int32 the cells waiting at each distance (a cell enters
            a bucket at most once per distance).
        touched: ``[H * W]`` int64 the cells whose ``dist`` was set.
        meta: ``[FIELD_META]`` int64: cells waiting, stop bound (:data:`FAR` until the stop
            cell is settled), touched count, stop cell, slack, directed, the distance being
            settled, then the size of each bucket.
    """

    dist: np.ndarray
    buckets: np.ndarray
    touched: np.ndarray
    meta: np.ndarray


@numba.njit(cache=True, nogil=True)
def field_scratch(cells: int) -> GeodesicField:
    """An empty :class:`GeodesicField` for maps of ``cells`` cells."""
    return GeodesicField(
        np.full(cells, FAR, dtype=np.int32),
        np.empty((_BUCKETS, cells), dtype=np.int32),
        np.empty(cells, dtype=np.int64),
        np.zeros(FIELD_META, dtype=np.int64),
    )


class SearchScratch(NamedTuple):
    """The scratch of :func:`pose_search` over maps of ``H * W`` cells and ``K`` headings,
    reused across searches: an entry is valid where its stamp equals the search's ``stamp``.

    Attributes:
        g: ``[H * W * K]`` int32 steps from the start to each state.
        stamp: ``[H * W * K]`` int32 the search that wrote the state's entries.
        parent: ``[H * W * K]`` int32 parent state * 4 + the action from it.
        pos: ``[H * W * K, 2]`` float32 padded position of the best path to each state.
        cast_stamp: ``[H * W]`` int32 the search that cast from the cell (:func:`cast_view`).
        cast_mask: ``[H * W]`` int64 the seeing sectors' bit mask of each cast cell.
        cast_u: ``[H * W, K]`` int64 the unknown cell each seeing sector reveals.
        cast_count: ``[H * W, K]`` int64 how many unknown cells each sector reveals.
        heap: ``[3 max_expansions + 8]`` int64 the A* heap.
    """

    g: np.ndarray
    stamp: np.ndarray
    parent: np.ndarray
    pos: np.ndarray
    cast_stamp: np.ndarray
    cast_mask: np.ndarray
    cast_u: np.ndarray
    cast_count: np.ndarray
    heap: np.ndarray


def search_scratch(cells: int, num_headings: int, max_expansions: int) -> SearchScratch:
    """Empty :class:`SearchScratch` for maps of ``cells`` cells and ``max_expansions``."""
    states = cells * num_headings
    return SearchScratch(
        g=np.zeros(states, dtype=np.int32),
        stamp=np.zeros(states, dtype=np.int32),
        parent=np.zeros(states, dtype=np.int32),
        pos=np.zeros((states, 2), dtype=np.float32),
        cast_stamp=np.zeros(cells, dtype=np.int32),
        cast_mask=np.zeros(cells, dtype=np.int64),
        cast_u=np.zeros((cells, num_headings), dtype=np.int64),
        cast_count=np.zeros((cells, num_headings), dtype=np.int64),
        heap=np.empty(3 * max_expansions + 8, dtype=np.int64),
    )


class SearchConfig(NamedTuple):
    """What bounds a :func:`pose_search`, from the planner's settings.

    Attributes:
        view_range2: squared reach of a viewing pose's beams, cells^2 (:func:`cast_view`).
        offset: cells of :func:`heuristic_offset`.
        reach: cells of :func:`step_reach`.
        max_expansions: the search gives up after this many expanded states.
    """

    view_range2: float
    offset: float
    reach: float
    max_expansions: int


@numba.njit(cache=True, nogil=True)
def field_open(
    sources: np.ndarray, directed: bool, stop_cell: int, slack: int, field: GeodesicField
) -> None:
    """Start the chamfer geodesic field of ``sources`` (``[S]`` int64 flat cells at distance 0;
    ``directed``, ``stop_cell``, ``slack``: :func:`geodesic`), to be grown on demand by
    :func:`field_value`; forgets the previous field held in the same scratch.

    The field grows as Dijkstra's algorithm with a bucket queue (Dial's): chamfer distances
    are integers and a step adds at most :data:`DIAGONAL`, so the cells waiting to be settled
    lie in ``_BUCKETS`` circular buckets, one per distance. ``field`` is the scratch it is
    grown in (:func:`field_scratch` before the first call).
    """
    dist, buckets, touched, meta = field
    for i in range(meta[2]):
        dist[touched[i]] = FAR
    meta[7:] = 0
    count = 0
    for s in sources:
        if dist[s] != 0:
            dist[s] = 0
            touched[count] = s
            count += 1
            buckets[0, meta[7]] = s
            meta[7] += 1
    meta[0], meta[1], meta[2] = count, FAR, count
    meta[3], meta[4], meta[5], meta[6] = stop_cell, slack, directed, 0


@numba.njit(cache=True, nogil=True)
def _field_grow(belief: np.ndarray, fits: np.ndarray, until: int, field: GeodesicField) -> None:
    """Settle the field's cells in order of distance until the next distance is at least
    ``until``, beyond the stop bound, or no cell waits (:func:`geodesic`)."""
    height, width = belief.shape
    dist, buckets, touched, meta = field
    waiting, bound, count, stop_cell, directed, d = (
        meta[0],
        meta[1],
        meta[2],
        meta[3],
        meta[5],
        meta[6],
    )
    while waiting > 0:
        slot = d % _BUCKETS
        if meta[7 + slot] == 0:
            d += 1
            continue
        if d >= until or d > bound:
            break
        while meta[7 + slot] > 0:  # a step adds at least SIDE: this bucket only shrinks
            meta[7 + slot] -= 1
            waiting -= 1
            cell = np.int64(buckets[slot, meta[7 + slot]])
            if d != dist[cell]:
                continue
            if cell == stop_cell:
                bound = 2 * d + meta[4]
            r, c = cell // width, cell % width
            open_from = fits[r, c] or d == 0 or not directed  # d == 0: a source
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    if dr == 0 and dc == 0:
                        continue
                    rr, cc = r + dr, c + dc
                    if rr < 0 or rr >= height or cc < 0 or cc >= width or belief[rr, cc] != FREE:
                        continue
                    if not open_from and fits[rr, cc]:
                        continue
                    if dr != 0 and dc != 0:
                        if belief[r, cc] != FREE or belief[rr, c] != FREE:
                            continue
                        nd = d + DIAGONAL
                    else:
                        nd = d + SIDE
                    nb = rr * width + cc
                    if nd < dist[nb]:
                        if dist[nb] == FAR:
                            touched[count] = nb
                            count += 1
                        dist[nb] = nd
                        to = 7 + nd % _BUCKETS
                        buckets[nd % _BUCKETS, meta[to]] = nb
                        meta[to] += 1
                        waiting += 1
        d += 1
    meta[0], meta[1], meta[2], meta[6] = waiting, bound, count, d


@numba.njit(cache=True, nogil=True)
def field_value(belief: np.ndarray, fits: np.ndarray, cell: int, field: GeodesicField) -> int:
    """The field's distance at flat ``cell``, exactly as :func:`geodesic` gives it (fifths of a
    cell; :data:`FAR` where not reached or beyond the stop bound), growing the field as far as
    that needs: once the next cell to settle is no nearer than ``cell``, ``cell`` is final."""
    dist = field.dist
    while True:
        d = dist[cell]
        _field_grow(belief, fits, d, field)
        if dist[cell] == d:
            break
    return dist[cell] if dist[cell] <= field.meta[1] else FAR


@numba.njit(cache=True, nogil=True)
def field_bound(belief: np.ndarray, fits: np.ndarray, field: GeodesicField) -> int:
    """Settle the stop cell and return the stop bound ``2 d(stop cell) + slack`` (:data:`FAR`
    when the stop cell is not reached): the bound of :func:`geodesic`, from then on in force."""
    meta = field.meta
    d = field_value(belief, fits, meta[3], field)
    if meta[1] == FAR and d < FAR:
        meta[1] = 2 * d + meta[4]
    return meta[1]


@numba.njit(cache=True, nogil=True)
def field_save(
    field: GeodesicField, saved_cells: np.ndarray, saved_dist: np.ndarray, saved_meta: np.ndarray
) -> bool:
    """Copy the field held in the scratch (:func:`field_open`) into ``saved_cells``,
    ``saved_dist`` (``[C]`` int32: its reached cells and their distances) and ``saved_meta``
    (``[FIELD_META]`` int64), for :func:`field_restore`; False (nothing saved) when it has
    reached more than ``C`` cells."""
    dist, touched, meta = field.dist, field.touched, field.meta
    count = meta[2]
    if count > saved_cells.shape[0]:
        return False
    for i in range(count):
        saved_cells[i] = touched[i]
        saved_dist[i] = dist[touched[i]]
    saved_meta[:] = meta
    return True


@numba.njit(cache=True, nogil=True)
def field_restore(
    stop_cell: int,
    saved_cells: np.ndarray,
    saved_dist: np.ndarray,
    saved_meta: np.ndarray,
    field: GeodesicField,
) -> None:
    """Put a field saved by :func:`field_save` back into the scratch, as if just opened with
    the same sources on the same map but stopped at ``stop_cell``: its settled cells stay
    settled (their distances do not depend on the stop cell), the cells that were waiting
    wait again, and the stop bound is unknown until :func:`field_bound`."""
    dist, buckets, touched, meta = field
    for i in range(meta[2]):
        dist[touched[i]] = FAR
    count, level = saved_meta[2], saved_meta[6]
    meta[7:] = 0
    waiting = 0
    for i in range(count):
        cell, d = np.int64(saved_cells[i]), saved_dist[i]
        touched[i] = cell
        dist[cell] = d
        if d >= level:  # not settled yet
            slot = d % _BUCKETS
            buckets[slot, meta[7 + slot]] = cell
            meta[7 + slot] += 1
            waiting += 1
    meta[0], meta[1], meta[2], meta[3] = waiting, FAR, count, stop_cell
    meta[4], meta[5], meta[6] = saved_meta[4], saved_meta[5], level


@numba.njit(cache=True, nogil=True)
def geodesic(
    belief: np.ndarray,
    fits: np.ndarray,
    sources: np.ndarray,
    directed: bool,
    stop_cell: int,
    slack: int,
) -> np.ndarray:
    """Chamfer geodesic distance (fifths of a cell) over known free cells from ``sources``.

    Args:
        belief: ``[H, W]`` uint8; fits: ``[H, W]`` bool (:func:`update_layers`).
        sources: ``[S]`` int64 flat cells at distance 0.
        directed: path distances of the robot: from a cell where the disc fits (or a source)
            any free neighbour may follow, from any other free cell only free cells where the
            disc does not fit either (a path may end in a gap too narrow for the robot, not go
            through it).
        stop_cell: once this flat cell is settled, stop at ``2 d(stop_cell) + slack`` (-1: run
            to the end).

    Returns:
        ``[H * W]`` int32, :data:`FAR` where not reached (and beyond the stop bound).
    """
    cells = belief.size
    field = field_scratch(cells)
    field_open(sources, directed, stop_cell, slack, field)
    _field_grow(belief, fits, FAR + 1, field)
    dist, bound = field.dist, field.meta[1]
    if bound < FAR:
        for i in range(cells):
            if dist[i] > bound:
                dist[i] = FAR
    return dist


@numba.njit(cache=True, nogil=True)
def heuristic_steps(dist: int, bound: int, offset: float, reach: float) -> float:
    """A* heuristic: a lower bound on the steps from a cell at chamfer distance ``dist`` (fifths
    of a cell, :data:`FAR` beyond the field's ``bound``) of the targets to a viewing pose: the
    distance less ``offset`` cells (:func:`heuristic_offset`), over the ``reach`` cells one move
    covers at most (:func:`step_reach`)."""
    d = (bound if dist >= FAR else dist) / SIDE - offset
    return d / reach if d > 0 else 0.0


# ---------------------------------------------------------------- viewing poses


@numba.njit(cache=True, nogil=True)
def cast_view(
    belief: np.ndarray,
    target: np.ndarray,
    r: int,
    c: int,
    tables: SearchTables,
    view_range2: float,
    out_u: np.ndarray,
    out_count: np.ndarray,
) -> int:
    """Which laser sectors of a robot in cell ``(r, c)`` see a target frontier cell.

    Sector ``s`` sees one when a beam of it reaches a cell of ``target`` (``[H, W]`` bool) over
    known free cells and continues into an ``UNKNOWN`` cell within ``sqrt(view_range2)`` cells of
    the robot cell: the env's laser reveals that cell from any pose in ``(r, c)`` whose field of
    view covers ``s``. The trie is walked depth first (:class:`SearchTables`), past the subtrees
    that no beam enters and those wholly out of range.

    Args:
        tables: the laser trie (``node_*``) of :class:`SearchTables`.
        out_u: ``[K]`` int64, written: for each seeing sector the flat unknown cell it reveals
            (the first in the laser's order, ``node_rank``).
        out_count: ``[K]`` int64, written: how many such unknown cells (trie nodes) each sector
            reveals.

    Returns:
        the bit mask of the seeing sectors.
    """
    height, width = belief.shape
    node_dr, node_dc, node_parent = tables.node_dr, tables.node_dc, tables.node_parent
    node_sector, node_dist2, node_skip = tables.node_sector, tables.node_dist2, tables.node_skip
    node_rank, node_reach2 = tables.node_rank, tables.node_reach2
    mask = 0
    out_count[:] = 0
    first = np.empty(out_u.shape[0], dtype=np.int64)
    num = node_dr.shape[0]
    n = 0
    while n < num:
        rr, cc = r + node_dr[n], c + node_dc[n]
        if node_reach2[n] > view_range2 or rr < 0 or rr >= height or cc < 0 or cc >= width:
            n = node_skip[n]
            continue
        value = belief[rr, cc]
        parent = node_parent[n]
        if value == UNKNOWN and parent >= 0 and node_dist2[n] <= view_range2:
            sector = node_sector[n]
            if target[r + node_dr[parent], c + node_dc[parent]]:
                if not (mask >> sector) & 1 or node_rank[n] < first[sector]:
                    mask |= 1 << sector
                    first[sector] = node_rank[n]
                    out_u[sector] = rr * width + cc
                out_count[sector] += 1
        n = n + 1 if value == FREE else node_skip[n]
    return mask


# ---------------------------------------------------------------------- search


@numba.njit(cache=True, nogil=True)
def _viewing_gain(
    belief: np.ndarray,
    target: np.ndarray,
    cell: int,
    heading: int,
    tables: SearchTables,
    view_range2: float,
    scratch: SearchScratch,
    stamp: int,
) -> tuple[int, int, int]:
    """What a robot in flat ``cell`` with heading index ``heading`` sees of the targets
    (:func:`cast_view`, cast once per cell and search): ``(seeing sectors' bit mask, unknown
    cells they reveal, the first seeing sector's unknown cell or -1)``."""
    width = belief.shape[1]
    if scratch.cast_stamp[cell] != stamp:
        scratch.cast_stamp[cell] = stamp
        scratch.cast_mask[cell] = cast_view(
            belief,
            target,
            cell // width,
            cell % width,
            tables,
            view_range2,
            scratch.cast_u[cell],
            scratch.cast_count[cell],
        )
    seeing = scratch.cast_mask[cell] & tables.view_mask[heading]
    gain = 0
    first_u = -1
    for s in range(tables.substeps.shape[0]):
        if (seeing >> s) & 1:
            gain += scratch.cast_count[cell, s]
            if first_u < 0:
                first_u = scratch.cast_u[cell, s]
    return seeing, gain, first_u


@numba.njit(cache=True, nogil=True)
def _expand(
    belief: np.ndarray,
    fits: np.ndarray,
    state: int,
    g: int,
    field: GeodesicField,
    bound: int,
    tables: SearchTables,
    config: SearchConfig,
    scratch: SearchScratch,
    stamp: int,
    size: int,
) -> tuple[int, bool]:
    """Push the successors of ``state`` (``g`` steps from the start) that this search reaches
    in fewer steps than before onto the heap ``scratch.heap[:size]``: ``(new size, whether the
    heap is full)``."""
    width = belief.shape[1]
    substeps, margin = tables.substeps, tables.margin
    num = substeps.shape[0]
    last = substeps.shape[1] - 1
    limit = 1 << _KEY_BITS
    heading = state % num
    pos_r, pos_c = scratch.pos[state, 0], scratch.pos[state, 1]
    for action in range(3):  # FORWARD, TURN_LEFT, TURN_RIGHT
        if action == 0:
            if not forward_ok(fits, pos_r, pos_c, heading, substeps, margin):
                continue
            nr = np.float32(pos_r + substeps[heading, last, 0])
            nc = np.float32(pos_c + substeps[heading, last, 1])
            nh = heading
        else:
            nr, nc = pos_r, pos_c
            nh = (heading + 1) % num if action == 1 else (heading - 1) % num
        cr = np.int64(np.floor(nr)) - margin
        cc = np.int64(np.floor(nc)) - margin
        nxt = (cr * width + cc) * num + nh
        ng = g + 1
        if ng > 1022 or nxt >= limit:
            continue
        if scratch.stamp[nxt] == stamp and scratch.g[nxt] <= ng:
            continue
        scratch.stamp[nxt] = stamp
        scratch.g[nxt] = ng
        scratch.parent[nxt] = state * 4 + action
        scratch.pos[nxt, 0] = nr
        scratch.pos[nxt, 1] = nc
        d = field_value(belief, fits, cr * width + cc, field)
        f = ng + heuristic_steps(d, bound, config.offset, config.reach)
        entry = ((np.int64(f * 1000) << 10) | (1023 - ng)) << _KEY_BITS
        size = _push(scratch.heap, size, entry | nxt)
        if size >= scratch.heap.shape[0] - 3:
            return size, True
    return size, False


@numba.njit(cache=True, nogil=True)
def _trace_plan(
    scratch: SearchScratch, goal: int, num_headings: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The actions to state ``goal`` (-1: none) and the pose before each, from the search's
    parent links (:func:`pose_search`'s first three results)."""
    length = scratch.g[goal] if goal >= 0 else 0
    actions = np.empty(length, dtype=np.int8)
    positions = np.empty((length, 2), dtype=np.float32)
    headings = np.empty(length, dtype=np.int64)
    state = goal
    for i in range(length - 1, -1, -1):
        link = scratch.parent[state]
        actions[i] = link % 4
        state = link // 4
        positions[i] = scratch.pos[state]
        headings[i] = state % num_headings
    return actions, positions, headings


@numba.njit(cache=True, nogil=True)
def pose_search(
    belief: np.ndarray,
    fits: np.ndarray,
    target: np.ndarray,
    field: GeodesicField,
    start_r: float,
    start_c: float,
    start_heading: int,
    tables: SearchTables,
    config: SearchConfig,
    min_gain: int,
    scratch: SearchScratch,
    stamp: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """A* over (cell, heading) from a pose to the nearest viewing pose of a target cell.

    Args:
        belief, fits: ``[H, W]`` (:func:`update_layers`); target: ``[H, W]`` bool target cells.
        field: the undirected geodesic field of the targets (:func:`field_open`, stopped at
            the start cell, its bound settled by :func:`field_bound`), grown as the search
            reads it.
        start_r, start_c: padded float32 position (pose + ``tables.margin``); start_heading:
            index.
        config: the search's bounds (:class:`SearchConfig`).
        min_gain: a viewing pose must reveal at least this many unknown cells (trie nodes)
            behind target cells.
        scratch: :func:`search_scratch`; ``stamp`` must differ from every earlier call's.

    Returns:
        ``[L]`` int8 actions (``FORWARD``, ``TURN_LEFT``, ``TURN_RIGHT``) of an optimal path (in
        steps, over the lattice of the module docstring), the pose before each action
        (``[L, 2]`` float32 padded position, ``[L]`` int64 heading index), and the flat unknown
        cell that the laser reveals at its end; ``L = 0`` and -1 when no viewing pose is
        reachable.
    """
    width = belief.shape[1]
    num = tables.substeps.shape[0]
    limit = 1 << _KEY_BITS
    bound = field.meta[1]
    sr = np.int64(np.floor(np.float32(start_r))) - tables.margin
    sc = np.int64(np.floor(np.float32(start_c))) - tables.margin
    start = (sr * width + sc) * num + start_heading
    scratch.stamp[start] = stamp
    scratch.g[start] = 0
    scratch.parent[start] = -1
    scratch.pos[start, 0] = np.float32(start_r)
    scratch.pos[start, 1] = np.float32(start_c)
    d0 = field_value(belief, fits, sr * width + sc, field)
    h0 = heuristic_steps(d0, bound, config.offset, config.reach)
    size = _push(scratch.heap, 0, ((np.int64(h0 * 1000) << 10 | 1023) << _KEY_BITS) | start)
    cast_reach = (config.offset + 1.0) * SIDE
    expansions = 0
    goal = -1
    goal_u = -1
    while size > 0 and expansions < config.max_expansions:
        item, size = _pop(scratch.heap, size)
        state = item & (limit - 1)
        g = 1023 - ((item >> _KEY_BITS) & 1023)
        if g != scratch.g[state]:
            continue
        expansions += 1
        cell = state // num
        if field_value(belief, fits, cell, field) <= cast_reach:
            seeing, gain, u = _viewing_gain(
                belief, target, cell, state % num, tables, config.view_range2, scratch, stamp
            )
            if seeing and gain >= min_gain:
                goal, goal_u = state, u
                break
        size, full = _expand(
            belief, fits, state, g, field, bound, tables, config, scratch, stamp, size
        )
        if full:
            break
    actions, positions, headings = _trace_plan(scratch, goal, num)
    return actions, positions, headings, goal_u
