"""Laser ray casting over a robot's local window, batched, with tables precomputed per sector.

How it works. The full circle around the robot is cut into ``num_headings`` sectors of
``turn_deg`` degrees; the field of view of a robot with heading index ``h`` is ``fov_sectors``
consecutive sectors. Each beam is traced once, at table-building time, as the 4-connected
sequence of cells it crosses (a DDA from the centre of the robot's cell out to the laser range).
The beams of one sector form a prefix tree (a trie) of cells: a node is a path prefix, its
parent the prefix one cell shorter. A beam reveals a cell iff every cell before it on its path is
free, so in the trie ``visible(node) = visible(parent) and free(parent)``; the root of a sector
is visible iff the sector lies in the robot's field of view. That is one small gather per tree
level (depth ~ 46 at the preset) over ``[nodes, B]`` tensors whose rows are contiguous over the
batch, and no trigonometry at run time.

Why beams never leak between diagonal walls: consecutive cells of a 4-connected path share an
edge, so a beam going from cell (r, c) to (r+1, c+1) crosses (r+1, c) or (r, c+1) and stops if
both are occupied.

The ray origin is the centre of the robot's cell (up to half a cell, 3 cm at the preset, from the
robot's continuous position).
"""

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from explore.sim.params import SimParams


@dataclass(frozen=True)
class LaserTables:
    """Precomputed laser geometry (see module docstring). ``U`` cells, ``N`` trie nodes.

    Attributes:
        cell_offsets: ``[U, 2]`` int64 ``(d_row, d_col)`` of every cell a beam can reveal; row 0
            is the robot's own cell.
        node_cell: ``[N]`` int64 index into ``cell_offsets`` of each node's cell.
        level_starts: ``D + 2`` ints; the nodes of depth ``k`` are
            ``level_starts[k] : level_starts[k + 1]``.
            Depth 0 holds one root per sector, in sector order.
        parent_in_level: for depth ``k >= 1``, ``[n_k]`` int64 index of each node's parent
            within depth ``k - 1``.
        fov_sector_shift: sector ``s`` is in view of heading ``h`` iff
            ``(s - h - fov_sector_shift) % num_sectors < fov_sectors``.
    """

    cell_offsets: torch.Tensor
    node_cell: torch.Tensor
    level_starts: tuple[int, ...]
    parent_in_level: tuple[torch.Tensor, ...]
    num_sectors: int
    fov_sectors: int
    fov_sector_shift: int

    def to(self, device: torch.device | str) -> "LaserTables":
        return LaserTables(
            self.cell_offsets.to(device),
            self.node_cell.to(device),
            self.level_starts,
            tuple(p.to(device) for p in self.parent_in_level),
            self.num_sectors,
            self.fov_sectors,
            self.fov_sector_shift,
        )


def trace_beam(angle_rad: float, range_cells: float) -> list[tuple[int, int]]:
    """Cells crossed by a beam from the centre of cell (0, 0), in order, 4-connected.

    A cell is included when the beam enters it within ``range_cells``. Angles follow the pose
    convention of :mod:`explore.contract` (0 = +column, pi/2 = -row).

    Returns:
        list of ``(d_row, d_col)``, starting with ``(0, 0)``.
    """
    d_row, d_col = -math.sin(angle_rad), math.cos(angle_rad)
    step_r = 1 if d_row > 0 else -1
    step_c = 1 if d_col > 0 else -1
    t_delta_r = abs(1.0 / d_row) if abs(d_row) > 1e-12 else math.inf
    t_delta_c = abs(1.0 / d_col) if abs(d_col) > 1e-12 else math.inf
    t_next_r, t_next_c = 0.5 * t_delta_r, 0.5 * t_delta_c
    r = c = 0
    cells = [(0, 0)]
    while True:
        if t_next_r <= t_next_c:
            t, r = t_next_r, r + step_r
            t_next_r += t_delta_r
        else:
            t, c = t_next_c, c + step_c
            t_next_c += t_delta_c
        if t > range_cells:
            return cells
        cells.append((r, c))


def beam_angles(params: SimParams) -> np.ndarray:
    """``[num_sectors, beams_per_sector]`` global beam angles in radians.

    Sector ``s`` starts at ``s * turn + phase`` with ``phase = (-fov / 2) mod turn``, so the
    beams a robot of heading ``h`` uses are exactly
    ``h * turn - fov / 2 + (i + 0.5) * fov / num_beams``.
    """
    spacing = params.fov_deg / params.num_beams
    phase = (-params.fov_deg / 2) % params.turn_deg
    sector = np.arange(params.num_headings)[:, None] * params.turn_deg + phase
    beams = (np.arange(params.beams_per_sector)[None, :] + 0.5) * spacing
    return np.radians(sector + beams)


@lru_cache(maxsize=8)
def _build_tables(params: SimParams) -> LaserTables:
    cell_index: dict[tuple[int, int], int] = {(0, 0): 0}
    nodes: list[tuple[int, int, int]] = []  # (depth, parent node id, cell index)
    for sector_angles in beam_angles(params):
        node_of_prefix: dict[tuple, int] = {}
        for angle in sector_angles:
            prefix: tuple = ()
            parent = -1
            for depth, cell in enumerate(trace_beam(float(angle), params.laser_range_cells)):
                prefix = prefix + (cell,)
                if prefix not in node_of_prefix:
                    node_of_prefix[prefix] = len(nodes)
                    nodes.append((depth, parent, cell_index.setdefault(cell, len(cell_index))))
                parent = node_of_prefix[prefix]
    depth = np.array([n[0] for n in nodes])
    order = np.argsort(depth, kind="stable")  # depth-major, sector order kept within a depth
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    level_starts = np.searchsorted(depth[order], np.arange(depth.max() + 2))
    parents = []
    for k in range(1, depth.max() + 1):
        ids = order[level_starts[k] : level_starts[k + 1]]
        parent_rank = rank[[nodes[i][1] for i in ids]]
        parents.append(torch.as_tensor(parent_rank - level_starts[k - 1], dtype=torch.int64))
    offsets = np.zeros((len(cell_index), 2), dtype=np.int64)
    for cell, i in cell_index.items():
        offsets[i] = cell
    node_cell = np.array([nodes[i][2] for i in order])
    if np.bincount(node_cell).max() > 255:
        raise ValueError(f"laser range {params.laser_range_m} m is too long for byte-lane counts")
    phase = (-params.fov_deg / 2) % params.turn_deg
    shift = round((-params.fov_deg / 2 - phase) / params.turn_deg)
    return LaserTables(
        cell_offsets=torch.as_tensor(offsets),
        node_cell=torch.as_tensor(node_cell, dtype=torch.int64),
        level_starts=tuple(int(x) for x in level_starts),
        parent_in_level=tuple(parents),
        num_sectors=params.num_headings,
        fov_sectors=params.fov_sectors,
        fov_sector_shift=shift,
    )


def laser_tables(params: SimParams, device: torch.device | str = "cpu") -> LaserTables:
    """The laser tables for ``params`` on ``device`` (built once per parameter set)."""
    return _build_tables(params).to(device)


def sectors_in_view(heading_idx: torch.Tensor, tables: LaserTables) -> torch.Tensor:
    """``[num_sectors, B]`` bool: which sectors each robot's field of view covers.

    Args:
        heading_idx: ``[B]`` int64 heading index (heading = index * turn).
    """
    sector = torch.arange(tables.num_sectors, device=heading_idx.device)[:, None]
    rel = (sector - heading_idx[None, :] - tables.fov_sector_shift) % tables.num_sectors
    return rel < tables.fov_sectors


def visible_cells(
    free: torch.Tensor, heading_idx: torch.Tensor, tables: LaserTables
) -> torch.Tensor:
    """Which window cells the laser reveals, for a batch of robots.

    Args:
        free: ``[U, B]`` bool, ``free[u, b]``: cell ``tables.cell_offsets[u]`` around robot
            ``b`` is free (any other value stops a beam).
        heading_idx: ``[B]`` int64 heading indices.

    Returns:
        ``[U, B]`` bool: revealed cells (free cells before and the occupied cell where each
        beam stops, within range and field of view).
    """
    batch = free.shape[1]
    lanes = -(-batch // 8) * 8  # rows of 0/1 bytes, read as int64 words of 8 robots each
    free_u8 = _pad_lanes(free, lanes)
    in_view = _pad_lanes(sectors_in_view(heading_idx, tables), lanes)
    node_free = free_u8.view(torch.int64).index_select(0, tables.node_cell)
    visible = torch.empty_like(node_free)
    starts = tables.level_starts
    visible[: starts[1]] = in_view.view(torch.int64)
    for k, parent in enumerate(tables.parent_in_level, start=1):
        passed = visible[starts[k - 1] : starts[k]] & node_free[starts[k - 1] : starts[k]]
        torch.index_select(passed, 0, parent, out=visible[starts[k] : starts[k + 1]])
    # Byte lanes add without carries: a cell has fewer than 256 nodes (checked when built).
    hits = torch.zeros_like(free_u8).view(torch.int64)
    hits.index_add_(0, tables.node_cell, visible)
    return hits.view(torch.uint8)[:, :batch] > 0


def _pad_lanes(mask: torch.Tensor, lanes: int) -> torch.Tensor:
    """``[R, B]`` bool -> ``[R, lanes]`` contiguous uint8 of 0/1, zero-padded (a view if it can)."""
    if mask.shape[1] == lanes and mask.is_contiguous():
        return mask.view(torch.uint8)
    padded = torch.zeros(mask.shape[0], lanes, dtype=torch.uint8, device=mask.device)
    padded[:, : mask.shape[1]] = mask
    return padded
