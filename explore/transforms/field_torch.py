"""The frontier field: which way the nearest frontier lies, as an egocentric image.

The reference paper's observation shows the agent its surroundings (the local crops) and the
whole map squeezed into 64 x 64 pixels; neither says how to *get* to the unexplored part of a
house, which is what a policy must learn after its first rooms are known. These kernels draw
that as one extra egocentric channel (:class:`~explore.transforms.FrontierFieldTransform`
writes it), aligned pixel for pixel with ``local_map`` (robot at the centre, facing up):

* a wavefront (:mod:`explore.sim.planning`) from every frontier block (a ``block x block``
  block holding at least ``min_frontier_cells`` frontier cells) through the traversable blocks
  of the known map (robot disc free of known obstacles) gives each block its path length ``d``
  to the nearest frontier, and ``d0`` is the robot's;
* each pixel of the ``[N, 1, C, C]`` uint8 image shows the block of its map cell:
  ``FIELD_FRONTIER = 4`` (a frontier block), ``FIELD_PATH = 3`` (the way itself: from the
  robot's block, steepest descent of ``d`` over 8-neighbours, as far as the crop reaches),
  ``FIELD_CLOSER = 2`` (``d < d0``: nearer the frontier than the robot),
  ``FIELD_REACHABLE = 1`` (a known way to a frontier, not shorter), ``0`` otherwise (walls,
  unknown or unreached blocks, outside the map; everything when no frontier is reachable).

The wavefront stops about 1 m of sweeps after it reaches the robot's block: the blocks on a
shorter way than the robot's are settled by then (near the robot, where the image looks), and
``FIELD_REACHABLE`` marks the blocks up to about 1 m longer, so the cost is the path length to
the nearest frontier, not the house's size. Blocks are 4 cells (0.25 m) at the ``houseexpo``
preset: a block is traversable when the robot disc fits at one of its cells, and two such
cells in neighbouring 4-cell blocks are at most 7 cells apart, less than a wall plus the
robot's clearance on both of its sides (2 + 2 x 3.2 cells), so ways do not leak through walls;
8-cell blocks would leak. Values 0-4 fit the replay memory's 4 bits a pixel of the
non-frame channels.

Incremental use: the frontier and traversable blocks of each row (:func:`field_blocks`) can be
kept between steps and refreshed only around the robot (:func:`refresh_field_blocks`), which
costs about as much as the wavefront itself.

These batched torch kernels are the reference and the CUDA path; on CPU,
:class:`~explore.transforms.field_state.FrontierField` runs the per-robot numba kernels of
:mod:`explore.transforms.field_numba` instead, with identical results (the wavefront's
sweep-by-sweep semantics included), and holds the per-row state as a
:class:`~explore.transforms.field_state.FieldState`.
"""

import math

import torch

from explore.contract import FREE, OCCUPIED
from explore.sim.egocentric import crop_offsets
from explore.sim.frontier import frontier_mask, gather_windows, window_frontier
from explore.sim.geometry import disc_offsets
from explore.sim.grid import cell_of
from explore.sim.params import SimParams
from explore.sim.planning import (
    block_any,
    block_counts,
    dilate,
    relax,
    traversable_blocks,
    wavefront,
)

FIELD_REACHABLE = 1
"""A block with a known way to a frontier, not shorter than the robot's."""
FIELD_CLOSER = 2
"""A block nearer the frontier than the robot's (``d < d0``)."""
FIELD_PATH = 3
"""A block on the robot's way to the nearest frontier."""
FIELD_FRONTIER = 4
"""A frontier block; also the image's largest value."""


def field_blocks(
    belief: torch.Tensor, params: SimParams, block: int, min_frontier_cells: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frontier blocks and traversable blocks of whole beliefs.

    Args:
        belief: ``[N, H, W]`` uint8 beliefs.
        params: simulator parameters (robot radius).
        block: planning block side in cells.
        min_frontier_cells: frontier cells a block needs to count as a frontier block.

    Returns:
        ``frontier`` and ``traversable``, ``[N, h, w]`` bool each.
    """
    frontier = block_counts(frontier_mask(belief), block) >= min_frontier_cells
    return frontier, traversable_blocks(belief, block, params.robot_radius_cells)


def refresh_field_blocks(
    belief: torch.Tensor,
    pose: torch.Tensor,
    frontier: torch.Tensor,
    traversable: torch.Tensor,
    params: SimParams,
    block: int,
    min_frontier_cells: int,
    radius_cells: int,
) -> None:
    """Recompute, in place, the blocks of :func:`field_blocks` that meet the square of
    half-side ``radius_cells`` (plus the robot disc) around each robot: after a step only the
    cells near the robot change, so this equals a full recompute at a fraction of its cost.

    Args:
        belief: ``[N, H, W]`` uint8 beliefs after the step.
        pose: ``[N, 3]`` float32 poses after the step.
        frontier, traversable: ``[N, h, w]`` bool blocks of the beliefs before the step.
    """
    offsets = disc_offsets(params.robot_radius_cells)
    halo = int(abs(offsets).max())
    first, span = refresh_window(pose, params, block, radius_cells)
    side = span * block
    inner, frontier_cells = window_frontier(belief, first * block, (side, side))
    cells = gather_windows(belief, first * block - halo, (side + 2 * halo, side + 2 * halo))
    near_wall = dilate(cells == OCCUPIED, offsets)[:, halo : halo + side, halo : halo + side]
    new_frontier = block_counts(frontier_cells, block) >= min_frontier_cells
    new_traversable = block_any((inner == FREE) & ~near_wall, block)
    num, height, width = frontier.shape
    blocks = first[..., None] + torch.arange(span, device=belief.device)  # [N, 2, span]
    rows = blocks[:, 0, :, None].expand(-1, -1, span)
    cols = blocks[:, 1, None, :].expand(-1, span, -1)
    keep = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    row_of = torch.arange(num, device=belief.device)[:, None, None].expand_as(rows)
    index = (row_of[keep], rows[keep], cols[keep])
    frontier.index_put_(index, new_frontier[keep])
    traversable.index_put_(index, new_traversable[keep])


def refresh_window(
    pose: torch.Tensor, params: SimParams, block: int, radius_cells: int
) -> tuple[torch.Tensor, int]:
    """The square of blocks :func:`refresh_field_blocks` recomputes around each pose ``[N, 3]``:
    ``[N, 2]`` int64 first block (row, col; may lie off the grid) and its side in blocks."""
    radius = radius_cells + int(abs(disc_offsets(params.robot_radius_cells)).max())
    span = (2 * radius + block - 1) // block + 1
    first = torch.div(cell_of(pose[:, :2]) - radius, block, rounding_mode="floor")
    return first, span


def field_distances(
    frontier: torch.Tensor, traversable: torch.Tensor, pose: torch.Tensor, block: int, extra: int
) -> torch.Tensor:
    """Path lengths in blocks to the nearest frontier block: a wavefront that stops ``extra``
    sweeps after it reaches each robot's block or one of its neighbours.

    Args:
        frontier, traversable: ``[N, h, w]`` bool blocks (:func:`field_blocks`).
        pose: ``[N, 3]`` float32 poses.

    Returns:
        ``[N, h, w]`` float32, ``inf`` where unreached.
    """
    num = frontier.shape[0]
    robot_block = block_of(pose, frontier.shape[1:], block)
    at_robot = torch.zeros_like(frontier)
    at_robot[torch.arange(num, device=frontier.device), robot_block[:, 0], robot_block[:, 1]] = 1
    return wavefront(frontier, traversable, stop_at=_grow(at_robot), extra_sweeps=extra)


def distance_at(distance: torch.Tensor, pose: torch.Tensor, block: int) -> torch.Tensor:
    """``[N]`` path length in blocks from each pose ``[N, 3]`` over ``distance`` ``[N, h, w]``
    (:func:`field_distances`): its block's, or one step more than its nearest neighbour's when
    the block itself is not traversable (a robot close to a wall)."""
    robot_block = block_of(pose, distance.shape[1:], block)
    rows = torch.arange(distance.shape[0], device=distance.device)
    return relax(distance)[rows, robot_block[:, 0], robot_block[:, 1]]


def field_image(
    distance: torch.Tensor,
    frontier: torch.Tensor,
    pose: torch.Tensor,
    map_shape: tuple[int, int],
    params: SimParams,
    block: int,
) -> torch.Tensor:
    """The frontier-field image of each robot (see the module docstring).

    Args:
        distance: ``[N, h, w]`` float32 (:func:`field_distances`).
        frontier: ``[N, h, w]`` bool frontier blocks (:func:`field_blocks`).
        pose: ``[N, 3]`` float32 poses (row, col in cells; heading in radians).
        map_shape: ``(H, W)`` of the beliefs, cells.
        params: simulator parameters (crop size and scale, turn step).
        block: planning block side in cells.

    Returns:
        ``[N, 1, C, C]`` uint8, ``C = params.crop_cells``.
    """
    num, blocks_h, blocks_w = frontier.shape
    height, width = map_shape
    device = frontier.device
    d0 = distance_at(distance, pose, block)
    code = torch.zeros_like(distance, dtype=torch.uint8)
    code[torch.isfinite(distance)] = FIELD_REACHABLE
    code[distance < d0[:, None, None]] = FIELD_CLOSER
    path = descent_path(distance, pose, block, path_moves(params, block))
    on_way = torch.isfinite(d0)  # rows with a reachable frontier
    flat_code = code.view(num, -1)
    flat_code[on_way] = flat_code[on_way].scatter(1, path[on_way], FIELD_PATH)
    code[frontier] = FIELD_FRONTIER
    # each crop pixel's map cell, then its block; cells off the map read 0
    cell = cell_of(pose[:, :2])
    offsets = crop_offsets(params, device).index_select(0, heading_index(pose, params))
    cells = cell[:, None, None, :] + offsets
    inside = (cells >= 0).all(-1) & (cells[..., 0] < height) & (cells[..., 1] < width)
    flat = (cells[..., 0] // block) * blocks_w + cells[..., 1] // block
    rows = torch.arange(num, device=device)
    flat = torch.where(inside, flat, 0) + rows[:, None, None] * (blocks_h * blocks_w)
    image = code.view(-1).index_select(0, flat.view(-1)).view(flat.shape)
    return image.masked_fill_(~inside, 0)[:, None]


def descent_path(
    distance: torch.Tensor, pose: torch.Tensor, block: int, length: int
) -> torch.Tensor:
    """The first ``length`` blocks of each robot's way to the nearest frontier: from its block,
    step after step to the 8-neighbour on a shortest way (least distance plus step length, so
    a straight step wins a tie with a diagonal one) while that shortens the distance.

    Args:
        distance: ``[N, h, w]`` float32 (:func:`field_distances`).
        pose: ``[N, 3]`` float32 poses.

    Returns:
        ``[N, length + 1]`` int64 flat block indices (``row * w + col``) of the path, robot's
        block first; a path that ends early repeats its last block.
    """
    num, height, width = distance.shape
    device = distance.device
    padded = torch.nn.functional.pad(distance, (1, 1, 1, 1), value=math.inf).view(num, -1)
    side = width + 2
    moves = torch.tensor(
        [-side - 1, -side, -side + 1, -1, 1, side - 1, side, side + 1], device=device
    )
    block_rc = block_of(pose, (height, width), block)
    at = (block_rc[:, 0] + 1) * side + block_rc[:, 1] + 1  # flat index into the padded grid
    value = distance_at(distance, pose, block)
    path = [at]
    lengths = torch.tensor([math.sqrt(2), 1, math.sqrt(2), 1, 1, math.sqrt(2), 1, math.sqrt(2)])
    lengths = lengths.to(device)
    for _ in range(length):
        neighbours = padded.gather(1, at[:, None] + moves)
        which = (neighbours + lengths).argmin(1)  # on a shortest way: d(next) + edge = d(here)
        best = neighbours.gather(1, which[:, None]).squeeze(1)
        shorter = best < value
        at = torch.where(shorter, at + moves[which], at)
        value = torch.where(shorter, best, value)
        path.append(at)
    flat = torch.stack(path, dim=1)
    return (flat // side - 1) * width + flat % side - 1


def path_moves(params: SimParams, block: int) -> int:
    """Moves of the way :func:`field_image` draws: enough to leave the crop."""
    reach = params.crop_cells / 2 * params.crop_scale * math.sqrt(2)
    return math.ceil(reach / block)


def heading_index(pose: torch.Tensor, params: SimParams) -> torch.Tensor:
    """``[N]`` int64 index of the heading step nearest each pose's heading (``pose`` ``[N, 3]``),
    the crop orientation of :func:`explore.sim.egocentric.crop_offsets`."""
    return torch.round(pose[:, 2] / params.turn_rad).to(torch.int64) % params.num_headings


def sweeps_after_robot(params: SimParams, block: int) -> int:
    """Wavefront sweeps after the robot's block is reached: about 1 m."""
    return math.ceil(params.cells_per_m / block)


def frontier_field(
    belief: torch.Tensor,
    pose: torch.Tensor,
    params: SimParams,
    block: int = 4,
    min_frontier_cells: int = 2,
) -> torch.Tensor:
    """The ``[N, 1, C, C]`` uint8 frontier-field image of beliefs ``[N, H, W]`` uint8 seen
    from poses ``[N, 3]`` (see the module docstring), computed from scratch."""
    frontier, traversable = field_blocks(belief, params, block, min_frontier_cells)
    distance = field_distances(
        frontier, traversable, pose, block, sweeps_after_robot(params, block)
    )
    return field_image(distance, frontier, pose, tuple(belief.shape[1:]), params, block)


def block_of(pose: torch.Tensor, blocks_shape: tuple[int, int], block: int) -> torch.Tensor:
    """``[N, 2]`` int64 block of each pose ``[N, 3]``, clamped onto the block grid."""
    last = torch.tensor([blocks_shape[0] - 1, blocks_shape[1] - 1], device=pose.device)
    return torch.minimum((cell_of(pose[:, :2]) // block).clamp_min(0), last)


def _grow(mask: torch.Tensor) -> torch.Tensor:
    """``[N, h, w]`` bool -> the mask grown by its 8 neighbours."""
    return torch.isfinite(relax(torch.where(mask, 0.0, math.inf)))
