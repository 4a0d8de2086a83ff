"""The whole base step as one compiled CPU kernel (numba): motion, laser, belief, crop, mask.

:func:`fused_step` does, one robot at a time and without temporaries, what the batched torch
kernels of this package do one stage at a time over the batch: the forward move in sub-steps
with the disc checked against the world (:func:`explore.sim.motion.move`), the laser scan and
belief update (:func:`explore.sim.belief.scan`), the reward and coverage counts, the egocentric
crop (:func:`explore.sim.egocentric.egocentric_crop`) and the forward entry of the action mask
(:func:`explore.sim.motion.forward_known_blocked`). Its outputs are bit-identical to theirs: every
float is produced by the same IEEE float32 operations in the same order, and every table that
involves a transcendental function (heading vectors, sub-step fractions, headings in radians)
is computed by the torch code itself in :func:`fused_tables`. The torch kernels stay the
reference the tests hold this kernel to, and the CUDA path.

The laser walks the tries of :mod:`explore.sim.raycast` depth-first instead of level by level: a
node is visible iff its parent is visible and the parent's cell is free, so a preorder walk of an
in-view sector that jumps over the subtree of every cell that is not free visits exactly the
visible nodes, with no per-node state: the work per robot is the number of trie nodes it sees.

It steps the robots of ``rows`` one after another and releases the GIL (``nogil``), so the env
splits a batch's robots among torch's threads with :func:`explore.sim.kernels.over_rows`, each
thread running this kernel on its own rows. Those are Python threads, not numba's OpenMP layer
(``prange``): once an OpenMP pool has started, a forked child process hangs in its first
OpenMP region (measured: even where torch runs on one thread, which otherwise forks safely).

Coordinates are padded grid cells as in :mod:`explore.sim.grid` (``[B, Hp, Wp]`` uint8 grids with
an occupied margin of ``M`` cells around the ``H x W`` map canvas); flat offsets are over ``Wp``.
"""

from typing import NamedTuple

import numba
import numpy as np
import torch

from explore.contract import FORWARD, FREE, NUM_ACTIONS, OCCUPIED, TURN_LEFT, TURN_RIGHT, UNKNOWN
from explore.sim.egocentric import crop_offsets
from explore.sim.geometry import disc_offsets
from explore.sim.motion import forward_substeps
from explore.sim.params import SimParams
from explore.sim.raycast import laser_tables

#: an empty box's (row_min, col_min) and (row_max, col_max): any scan widens it to its reach
_EMPTY_MIN = np.iinfo(np.int64).max
_EMPTY_MAX = np.iinfo(np.int64).min


class FusedTables(NamedTuple):
    """Everything :func:`fused_step` needs besides the state, for one parameter set and grid.

    Attributes:
        step: ``[num_headings, 2]`` float32 forward move ``(d_row, d_col)`` in cells per heading.
        fractions: ``[K]`` float32 sub-step fractions of the move, the last one 1.
        disc: ``[D]`` int64 flat offsets of the robot footprint.
        cell_offsets: ``[U, 2]`` int64 ``(d_row, d_col)`` of the laser cells (robot's cell first).
        cell_flat: ``[U]`` int64 flat offsets of the laser cells.
        node_cell: ``[N]`` int64 laser cell of each trie node, sectors one after the other, each
            in depth-first preorder.
        node_span: ``[N]`` int64 size of each node's subtree (itself included).
        sector_start: ``[S + 1]`` int64; sector ``s`` holds nodes ``sector_start[s]`` up to
            ``sector_start[s + 1]``.
        fov_sectors, fov_sector_shift: sector ``s`` is in view of heading ``h`` iff
            ``(s - h - fov_sector_shift) % S < fov_sectors``.
        reach: largest ``|d_row|`` or ``|d_col|`` of a laser cell.
        crop: ``[num_headings, C * C]`` int64 flat offsets of the egocentric crop pixels.
        heading_rad: ``[num_headings]`` float32 heading of each index in radians.
        margin: ``M``, cells of occupied margin around the canvas.
        canvas: ``(H, W)`` of the map canvas.
        cell_area_m2: float32 area of a cell.
        coverage_threshold: float32 coverage at which an episode terminates (inf: never).
    """

    step: np.ndarray
    fractions: np.ndarray
    disc: np.ndarray
    cell_offsets: np.ndarray
    cell_flat: np.ndarray
    node_cell: np.ndarray
    node_span: np.ndarray
    sector_start: np.ndarray
    fov_sectors: int
    fov_sector_shift: int
    reach: int
    crop: np.ndarray
    heading_rad: np.ndarray
    margin: int
    canvas: tuple[int, int]
    cell_area_m2: np.float32
    coverage_threshold: np.float32


class StepOutputs(NamedTuple):
    """Per-robot outputs :func:`fused_step` writes (rows it does not process stay untouched).

    Attributes:
        local_map: ``[B, 1, C, C]`` uint8 egocentric crops of the belief.
        action_mask: ``[B, NUM_ACTIONS]`` bool.
        pose: ``[B, 3]`` float32 ``(row, col)`` in canvas cells and heading in radians.
        reward: ``[B, 1]`` float32 newly known area in m^2.
        coverage: ``[B, 1]`` float32 known free cells over the start component's free cells.
        collided: ``[B, 1]`` bool.
        terminated: ``[B, 1]`` bool, coverage reached the threshold.
        new_cells: ``[B, U]`` int32 canvas flat indices (``r * W + c``) of the cells each robot
            revealed this call, in its first ``new_count`` entries.
        new_count: ``[B]`` int64.
    """

    local_map: np.ndarray
    action_mask: np.ndarray
    pose: np.ndarray
    reward: np.ndarray
    coverage: np.ndarray
    collided: np.ndarray
    terminated: np.ndarray
    new_cells: np.ndarray
    new_count: np.ndarray


def _preorder(tables) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The depth-major tries of ``tables`` (a :class:`~explore.sim.raycast.LaserTables`) in
    depth-first preorder: node cells ``[N]``, subtree sizes ``[N]`` and sector starts ``[S + 1]``.
    """
    starts = tables.level_starts
    children: list[list[int]] = [[] for _ in range(starts[-1])]
    for k, parent in enumerate(tables.parent_in_level, start=1):
        for i, p in enumerate(parent.tolist()):
            children[starts[k - 1] + p].append(starts[k] + i)
    span = np.ones(starts[-1], dtype=np.int64)
    for node in reversed(range(starts[-1])):  # depth-major: children come after their parent
        span[node] += sum(span[c] for c in children[node])
    order: list[int] = []
    sector_start = [0]
    for root in range(starts[1]):  # one root per sector, in sector order
        stack = [root]
        while stack:
            node = stack.pop()
            order.append(node)
            stack.extend(reversed(children[node]))
        sector_start.append(len(order))
    preorder = np.array(order, dtype=np.int64)
    return tables.node_cell.numpy()[preorder], span[preorder], np.array(sector_start, np.int64)


def fused_tables(
    params: SimParams, grid_shape: tuple[int, int], canvas: tuple[int, int], margin: int
) -> FusedTables:
    """The tables of :func:`fused_step` for ``params`` on padded grids of ``grid_shape``
    ``(Hp, Wp)`` around a canvas of ``canvas`` ``(H, W)`` cells with ``margin`` cells of margin.
    """
    width = grid_shape[1]
    num_headings = params.num_headings
    headings = torch.arange(num_headings)
    step, candidates = forward_substeps(torch.zeros(num_headings, 2), headings, params)
    num_sub = candidates.shape[1]
    fractions = torch.arange(1, num_sub + 1) / num_sub  # as forward_substeps makes them
    disc = disc_offsets(params.robot_radius_cells)
    laser = laser_tables(params)
    offsets = laser.cell_offsets.numpy()
    node_cell, node_span, sector_start = _preorder(laser)
    crop = crop_offsets(params).numpy()
    threshold = params.coverage_threshold
    return FusedTables(
        step=step.numpy(),
        fractions=fractions.numpy(),
        disc=disc[:, 0] * width + disc[:, 1],
        cell_offsets=offsets.copy(),
        cell_flat=offsets[:, 0] * width + offsets[:, 1],
        node_cell=node_cell,
        node_span=node_span,
        sector_start=sector_start,
        fov_sectors=laser.fov_sectors,
        fov_sector_shift=laser.fov_sector_shift,
        reach=int(np.abs(offsets).max()),
        crop=np.ascontiguousarray((crop[..., 0] * width + crop[..., 1]).reshape(num_headings, -1)),
        heading_rad=(headings.to(torch.float32) * params.turn_rad).numpy(),
        margin=margin,
        canvas=canvas,
        cell_area_m2=np.float32(params.cell_area_m2),
        coverage_threshold=np.float32(np.inf if threshold is None else threshold),
    )


@numba.njit(cache=True, nogil=True)
def _disc_hits(grid: np.ndarray, row, col, width: int, disc: np.ndarray) -> bool:
    """Whether the disc at float32 ``(row, col)`` overlaps an OCCUPIED cell of ``grid`` (one
    robot's flattened ``[Hp * Wp]`` grid)."""
    centre = int(np.floor(row)) * width + int(np.floor(col))
    for d in disc:
        if grid[centre + d] == OCCUPIED:
            return True
    return False


class FusedState(NamedTuple):
    """The env state :func:`fused_step` reads and updates, one entry per robot ``B``.

    Attributes:
        world: ``[B, Hp, Wp]`` uint8 padded worlds (FREE / OCCUPIED).
        belief: ``[B, Hp, Wp]`` uint8 padded beliefs; revealed cells take their world value.
        observed: ``[B, H, W]`` uint8 copy of the beliefs over the canvas; revealed canvas cells
            are written here too.
        position: ``[B, 2]`` float32 ``(row, col)`` in padded cells.
        heading: ``[B]`` int64 heading indices.
        known_free: ``[B]`` int64 known free cells.
        component_free: ``[B]`` int64 free cells of each start's component (read only).
        box: ``[B, 4]`` int64 ``(row_min, row_max, col_min, col_max)`` (inclusive, padded cells)
            enclosing every cell each belief may know; widened to each scan's reach.
    """

    world: np.ndarray
    belief: np.ndarray
    observed: np.ndarray
    position: np.ndarray
    heading: np.ndarray
    known_free: np.ndarray
    component_free: np.ndarray
    box: np.ndarray


@numba.njit(cache=True, nogil=True)
def _move(grid: np.ndarray, row, col, h: int, act: int, tables: FusedTables, grid_width: int):
    """One robot's action from float32 ``(row, col)`` and heading index ``h`` on its flattened
    world ``grid``: ``(row, col, h, collided)`` after it (a forward move stops at the last free
    sub-step)."""
    step, fractions = tables.step, tables.fractions
    num_headings, num_sub = step.shape[0], fractions.shape[0]
    collided = False
    if act == FORWARD:
        step_row, step_col = step[h, 0], step[h, 1]
        free_steps = 0
        while free_steps < num_sub:
            frac = fractions[free_steps]
            if _disc_hits(
                grid, row + frac * step_row, col + frac * step_col, grid_width, tables.disc
            ):
                break
            free_steps += 1
        moved = np.float32(free_steps) / np.float32(num_sub)
        row = row + moved * step_row
        col = col + moved * step_col
        collided = free_steps < num_sub
    elif act == TURN_LEFT:
        h = (h + 1) % num_headings
    elif act == TURN_RIGHT:
        h = (h - 1) % num_headings
    return row, col, h, collided


@numba.njit(cache=True, nogil=True)
def _scan(
    grid: np.ndarray,
    known: np.ndarray,
    seen: np.ndarray,
    cell_row: int,
    cell_col: int,
    h: int,
    tables: FusedTables,
    grid_width: int,
    new_cells: np.ndarray,
) -> tuple[int, int, int]:
    """The laser of a robot in padded cell ``(cell_row, cell_col)`` with heading ``h``: a
    preorder walk of each in-view sector over the visible nodes only, revealing their world
    values in its flattened belief ``known`` (and canvas cells in ``seen``, listed in
    ``new_cells``). Returns ``(cells revealed, free ones among them, canvas cells listed)``."""
    node_cell, node_span, sector_start = tables.node_cell, tables.node_span, tables.sector_start
    cell_offsets, cell_flat = tables.cell_offsets, tables.cell_flat
    fov_sectors, fov_sector_shift = tables.fov_sectors, tables.fov_sector_shift
    height, width = tables.canvas
    margin = tables.margin
    num_sectors = sector_start.shape[0] - 1
    centre = cell_row * grid_width + cell_col
    newly, newly_free, count = 0, 0, 0
    for s in range(num_sectors):
        if (s - h - fov_sector_shift) % num_sectors >= fov_sectors:
            continue
        node, end = sector_start[s], sector_start[s + 1]
        while node < end:
            u = node_cell[node]
            f = centre + cell_flat[u]
            value = grid[f]
            if known[f] == UNKNOWN:
                known[f] = value
                newly += 1
                if value == FREE:
                    newly_free += 1
                # canvas cells only (MapSet maps have occupied borders: beams stop there)
                r = cell_row + cell_offsets[u, 0] - margin
                c = cell_col + cell_offsets[u, 1] - margin
                if 0 <= r < height and 0 <= c < width:
                    seen[r * width + c] = value
                    new_cells[count] = r * width + c
                    count += 1
            node += 1 if value == FREE else node_span[node]
    return newly, newly_free, count


@numba.njit(cache=True, nogil=True)
def _forward_blocked(known: np.ndarray, row, col, h: int, tables: FusedTables, grid_width: int):
    """Whether the forward move from float32 ``(row, col)`` along ``h`` would hit a known
    OCCUPIED cell of the flattened belief ``known`` at one of its sub-steps."""
    step, fractions = tables.step, tables.fractions
    for k in range(fractions.shape[0]):
        frac = fractions[k]
        step_row, step_col = step[h, 0], step[h, 1]
        if _disc_hits(known, row + frac * step_row, col + frac * step_col, grid_width, tables.disc):
            return True
    return False


@numba.njit(cache=True, nogil=True)
def fused_step(
    state: FusedState,
    action: np.ndarray,
    rows: np.ndarray,
    moving: bool,
    tables: FusedTables,
    out: StepOutputs,
) -> None:
    """Step (``moving``) or first-scan (not ``moving``) the robots of ``rows``, in place.

    A step applies each robot's action (a forward move stops at the last free sub-step), then
    scans; a first scan (at reset) only scans. Either way it writes every output of
    :class:`StepOutputs` for those rows (``reward`` and ``collided`` are 0 / False on a first
    scan) and leaves every other row alone.

    Args:
        state: the env state (:class:`FusedState`), updated.
        action: ``[B]`` int64 (read when ``moving``).
        rows: ``[R]`` int64 robots to process, each at most once.
        moving: whether to apply the actions first.
        tables: :func:`fused_tables` of the grids.
        out: where to write the outputs of ``rows``.
    """
    position, heading, box = state.position, state.heading, state.box
    reach, margin = tables.reach, tables.margin
    grid_width = state.world.shape[2]
    world_flat = state.world.reshape(state.world.shape[0], -1)
    belief_flat = state.belief.reshape(state.belief.shape[0], -1)
    observed_flat = state.observed.reshape(state.observed.shape[0], -1)
    local_flat = out.local_map.reshape(out.local_map.shape[0], -1)
    for i in range(rows.shape[0]):
        b = rows[i]
        grid, known = world_flat[b], belief_flat[b]
        row, col, h = position[b, 0], position[b, 1], heading[b]
        collided = False
        if moving:
            row, col, h, collided = _move(grid, row, col, h, action[b], tables, grid_width)
            position[b, 0], position[b, 1] = row, col
            heading[b] = h
        cell_row, cell_col = int(np.floor(row)), int(np.floor(col))
        newly, newly_free, count = _scan(
            grid,
            known,
            observed_flat[b],
            cell_row,
            cell_col,
            h,
            tables,
            grid_width,
            out.new_cells[b],
        )
        box[b, 0] = min(box[b, 0], cell_row - reach)
        box[b, 1] = max(box[b, 1], cell_row + reach)
        box[b, 2] = min(box[b, 2], cell_col - reach)
        box[b, 3] = max(box[b, 3], cell_col + reach)
        state.known_free[b] += newly_free
        out.new_count[b] = count
        # crop and action mask read the updated belief
        centre = cell_row * grid_width + cell_col
        crop, local = tables.crop[h], local_flat[b]
        for k in range(crop.shape[0]):
            local[k] = known[centre + crop[k]]
        for a in range(NUM_ACTIONS):
            out.action_mask[b, a] = True
        out.action_mask[b, FORWARD] = not _forward_blocked(known, row, col, h, tables, grid_width)
        coverage = np.float32(state.known_free[b]) / np.float32(state.component_free[b])
        out.coverage[b, 0] = coverage
        out.terminated[b, 0] = coverage >= tables.coverage_threshold
        out.reward[b, 0] = np.float32(newly) * tables.cell_area_m2
        out.collided[b, 0] = collided
        out.pose[b, 0] = row - np.float32(margin)
        out.pose[b, 1] = col - np.float32(margin)
        out.pose[b, 2] = tables.heading_rad[h]


@numba.njit(cache=True, nogil=True)
def _load_map(world: np.ndarray, bits: np.ndarray, margin: int) -> None:
    """Write one ``[H, W / 8]`` bit-packed map into its ``[Hp, Wp]`` world at ``margin``."""
    for r in range(bits.shape[0]):
        out = world[margin + r]
        for k in range(bits.shape[1]):
            byte = bits[r, k]
            for j in range(8):
                out[margin + 8 * k + j] = OCCUPIED if (byte >> j) & 1 else FREE


@numba.njit(cache=True, nogil=True)
def start_rows(
    world: np.ndarray,
    belief: np.ndarray,
    observed: np.ndarray,
    box: np.ndarray,
    loaded: np.ndarray,
    rows: np.ndarray,
    map_index: np.ndarray,
    occupancy_bits: np.ndarray,
    margin: int,
) -> np.ndarray:
    """Start new episodes in ``rows``: forget what their beliefs know and load their maps.

    Only the boxes where the beliefs may know something are cleared, and a world is rewritten
    only where its row holds another map; the occupied margin never changes.

    Args:
        world, belief, observed, box: as in :class:`FusedState`; updated (boxes emptied).
        loaded: ``[B]`` int64 map each world row holds (-1: none yet); updated.
        rows: ``[R]`` int64 rows to start.
        map_index: ``[R]`` int64 map of each of them.
        occupancy_bits: ``[N, H, W / 8]`` uint8 maps, one bit per cell (1: OCCUPIED), padded to
            the canvas with OCCUPIED (:attr:`explore.maps.MapSet.occupancy_bits`).
        margin: ``M`` cells.

    Returns:
        ``[R, 4]`` int64 ``(row_start, row_stop, col_start, col_stop)`` of the canvas box of
        ``observed`` cleared in each row (half-open, possibly empty).
    """
    height, words = occupancy_bits.shape[1:]
    width = 8 * words
    cleared = np.zeros((rows.shape[0], 4), dtype=np.int64)
    for i in range(rows.shape[0]):
        b = rows[i]
        r0, r1, c0, c1 = box[b, 0], box[b, 1] + 1, box[b, 2], box[b, 3] + 1
        if r0 < r1 and c0 < c1:
            belief[b, r0:r1, c0:c1] = UNKNOWN
            r0, r1 = max(r0 - margin, 0), min(r1 - margin, height)
            c0, c1 = max(c0 - margin, 0), min(c1 - margin, width)
            if r0 < r1 and c0 < c1:
                observed[b, r0:r1, c0:c1] = UNKNOWN
                cleared[i, 0], cleared[i, 1], cleared[i, 2], cleared[i, 3] = r0, r1, c0, c1
        box[b, 0], box[b, 2] = _EMPTY_MIN, _EMPTY_MIN
        box[b, 1], box[b, 3] = _EMPTY_MAX, _EMPTY_MAX
        if loaded[b] != map_index[i]:
            _load_map(world[b], occupancy_bits[map_index[i]], margin)
            loaded[b] = map_index[i]
    return cleared


def empty_box(num: int) -> np.ndarray:
    """``[num, 4]`` int64 empty boxes for :func:`fused_step` (nothing known yet)."""
    box = np.empty((num, 4), dtype=np.int64)
    box[:, 0::2] = _EMPTY_MIN
    box[:, 1::2] = _EMPTY_MAX
    return box
