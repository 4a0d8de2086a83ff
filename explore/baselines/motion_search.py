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
the target frontier cells (:mod:`explore.baselines.geodesic`). Keeping one position per (cell,
heading) makes it a hybrid A*: exact moves, merged states. On random rooms it finds as few steps
as a brute-force search over exact poses with nothing merged (``tests/test_motion_search.py``);
merging can in principle lose a path that only a different position in the same cell allows.

**Viewing poses.** The env's laser is a trie of beam cells per sector
(:mod:`explore.sim.raycast`); a pose *sees* a target frontier cell ``f`` when one of its beams
reaches ``f`` over known free cells and goes on into an ``UNKNOWN`` cell ``u`` within
``view_range`` cells: the env's laser, cast from that pose, reveals ``u`` (and ``f``). This is the
env's own visibility test on the known map, so a viewing pose never promises what the laser will
not deliver. A search may ask for a pose that reveals at least ``min_gain`` such unknown cells
(counted once per beam-tree node).

The map layers the search runs on are :mod:`explore.baselines.map_layers`'s, its distance field
:mod:`explore.baselines.geodesic`'s.
"""

import math
from typing import NamedTuple

import numba
import numpy as np
import torch

from explore.baselines.geodesic import FAR, SIDE, GeodesicField, field_value
from explore.baselines.map_layers import forward_ok
from explore.contract import FREE, UNKNOWN
from explore.sim.geometry import disc_offsets
from explore.sim.motion import forward_substeps
from explore.sim.params import SimParams
from explore.sim.raycast import laser_tables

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
        belief, fits: ``[H, W]`` (:mod:`explore.baselines.map_layers`); target: ``[H, W]`` bool
            target cells.
        field: the undirected geodesic field of the targets (opened stopped at the start cell,
            its bound settled by :func:`~explore.baselines.geodesic.field_bound`), grown as the
            search reads it.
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
