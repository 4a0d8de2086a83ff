"""``FrontierFieldTransform``: which way the nearest frontier lies, as an egocentric image.

The seed's observation shows the agent its surroundings (the local crops) and the whole map
squeezed into 64 x 64 pixels; neither says how to *get* to the unexplored part of a house, which
is what a policy must learn after its first rooms are known. This transform writes that as one
extra egocentric channel, aligned pixel for pixel with ``local_map`` (robot at the centre,
facing up):

* a wavefront (:mod:`explore.sim.planning`) from every frontier block (a ``block x block``
  block holding at least ``min_frontier_cells`` frontier cells) through the traversable blocks
  of the known map (robot disc free of known obstacles) gives each block its path length ``d``
  to the nearest frontier, and ``d0`` is the robot's;
* each pixel of the ``[*B, 1, C, C]`` uint8 image shows the block of its map cell:
  ``FRONTIER = 4`` (a frontier block), ``PATH = 3`` (the way itself: from the robot's block,
  steepest descent of ``d`` over 8-neighbours, as far as the crop reaches), ``CLOSER = 2``
  (``d < d0``: nearer the frontier than the robot), ``REACHABLE = 1`` (a known way to a
  frontier, not shorter), ``0`` otherwise (walls, unknown or unreached blocks, outside the map;
  everything when no frontier is reachable).

The wavefront stops about 1 m of sweeps after it reaches the robot's block: the blocks on a
shorter way than the robot's are settled by then (near the robot, where the image looks), and
``REACHABLE`` marks the blocks up to about 1 m longer, so the cost is the path length to the
nearest frontier, not the house's size. Blocks are 4 cells (0.25 m) at the ``houseexpo``
preset: a block is traversable when the robot disc fits at one of its cells, and two such
cells in neighbouring 4-cell blocks are at most 7 cells apart, less than a wall plus the
robot's clearance on both of its sides (2 + 2 x 3.2 cells), so ways do not leak through walls;
8-cell blocks would leak. Values 0-4 fit the replay memory's 4 bits a pixel of the
non-frame channels.

Incremental state: with ``update_radius_cells`` set, the frontier and traversable blocks of
each row are kept between steps and refreshed only around the robot
(:func:`refresh_field_blocks`), which makes the transform about as cheap as the wavefront
itself; ``None`` recomputes them from the whole belief. ``forward`` (bare tensordicts, replay
pipelines) is always stateless.
"""

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite

from explore.contract import BELIEF_KEY, FREE, OCCUPIED, POSE_KEY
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
from explore.transforms.common import BeliefImageTransform, check_belief_pose, reset_rows

REACHABLE = 1
CLOSER = 2
PATH = 3
FRONTIER = 4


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
    reach = int(abs(offsets).max())
    halo = reach
    radius = radius_cells + reach
    span = (2 * radius + block - 1) // block + 1  # blocks a side
    side = span * block
    cell = cell_of(pose[:, :2])
    first = torch.div(cell - radius, block, rounding_mode="floor")  # [N, 2] first block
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
    robot_block = _block_of(pose, frontier.shape[1:], block)
    at_robot = torch.zeros_like(frontier)
    at_robot[torch.arange(num, device=frontier.device), robot_block[:, 0], robot_block[:, 1]] = 1
    return wavefront(frontier, traversable, stop_at=_grow(at_robot), extra_sweeps=extra)


def distance_at(distance: torch.Tensor, pose: torch.Tensor, block: int) -> torch.Tensor:
    """``[N]`` path length in blocks from each pose ``[N, 3]`` over ``distance`` ``[N, h, w]``
    (:func:`field_distances`): its block's, or one step more than its nearest neighbour's when
    the block itself is not traversable (a robot close to a wall)."""
    robot_block = _block_of(pose, distance.shape[1:], block)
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
    code[torch.isfinite(distance)] = REACHABLE
    code[distance < d0[:, None, None]] = CLOSER
    reach = params.crop_cells / 2 * params.crop_scale * math.sqrt(2)
    path = descent_path(distance, pose, block, math.ceil(reach / block))
    on_way = torch.isfinite(d0)  # rows with a reachable frontier
    flat_code = code.view(num, -1)
    flat_code[on_way] = flat_code[on_way].scatter(1, path[on_way], PATH)
    code[frontier] = FRONTIER
    # each crop pixel's map cell, then its block; cells off the map read 0
    cell = cell_of(pose[:, :2])
    heading = torch.round(pose[:, 2] / params.turn_rad).to(torch.int64) % params.num_headings
    offsets = crop_offsets(params, device).index_select(0, heading)  # [N, C, C, 2]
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
    block_rc = _block_of(pose, (height, width), block)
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


def _block_of(pose: torch.Tensor, blocks_shape: tuple[int, int], block: int) -> torch.Tensor:
    """``[N, 2]`` int64 block of each pose ``[N, 3]``, clamped onto the block grid."""
    last = torch.tensor([blocks_shape[0] - 1, blocks_shape[1] - 1], device=pose.device)
    return torch.minimum((cell_of(pose[:, :2]) // block).clamp_min(0), last)


def _grow(mask: torch.Tensor) -> torch.Tensor:
    """``[N, h, w]`` bool -> the mask grown by its 8 neighbours."""
    return torch.isfinite(relax(torch.where(mask, 0.0, math.inf)))


class FrontierFieldTransform(BeliefImageTransform):
    """Write the ``[*B, 1, C, C]`` uint8 frontier-field image (see the module docstring), and
    optionally reward progress along it.

    Progress reward (``progress_coef > 0``): after each step the reward gains
    ``progress_coef * progress``, where ``progress`` (metres, also written under
    ``progress_key`` as ``[*B, 1]`` float32) is how much the step shortened the way to the
    nearest frontier, both ends measured on the field of the observation the action was chosen
    from: ``clamp(d_t(p_t) - d_t(p_{t+1}), -forward_m, forward_m)``, and ``-forward_m`` when the
    new position lies beyond that field's reach. Turns in place score 0, so do steps when no
    frontier was reachable. Unlike a potential on the current nearest frontier, revealing that
    frontier (which makes the next one farther) is never punished. The transform remembers the
    field of the last observation for this, so the reward needs the env loop (reset, step);
    ``forward`` only writes the image.

    Args:
        params: the env's simulator parameters (crop, turn step, robot radius, forward move).
        block: planning block side in cells (4 = 0.25 m at the ``houseexpo`` preset; at most
            the robot's diameter, or walls may leak).
        min_frontier_cells: frontier cells a block needs to count as a frontier block.
        update_radius_cells: half-side of the square around the robot where one env step can
            change the belief's frontier cells (e.g. :func:`explore.sim.frontier.update_radius_for`
            for :class:`~explore.envs.GridExplorerEnv`): the transform keeps each row's blocks
            between steps and refreshes only there (a reset recomputes the reset rows). None
            (default) recomputes the blocks from the whole belief every time, which is right
            for envs whose beliefs can change anywhere.
        progress_coef: weight of the progress reward (0: the reward is left alone).
        in_keys: ``(belief_key, pose_key)``; the reward is the env's ``"reward"``.
        out_key: where the image goes.
        progress_key: where the progress goes (only with ``progress_coef > 0``).
    """

    def __init__(
        self,
        params: SimParams,
        block: int = 4,
        min_frontier_cells: int = 2,
        update_radius_cells: int | None = None,
        progress_coef: float = 0.0,
        in_keys: Sequence = (BELIEF_KEY, POSE_KEY),
        out_key: str = "frontier_field",
        progress_key: str = "frontier_progress",
    ) -> None:
        if block < 1 or block > 15:
            raise ValueError(f"block must be in [1, 15] cells, got {block}")
        if not 1 <= min_frontier_cells <= block * block:
            raise ValueError(
                f"min_frontier_cells must be in [1, block**2 = {block * block}], got "
                f"{min_frontier_cells}"
            )
        if progress_coef < 0:
            raise ValueError(f"progress_coef must be >= 0, got {progress_coef}")
        if len(in_keys) != 2:
            raise ValueError(f"in_keys must be (belief_key, pose_key), got {in_keys}")
        out_keys = [out_key] + ([progress_key] if progress_coef > 0 else [])
        super().__init__(in_keys=list(in_keys), out_keys=out_keys)
        self.params = params
        self.block = block
        self.min_frontier_cells = min_frontier_cells
        self.update_radius_cells = update_radius_cells
        self.progress_coef = progress_coef
        self._blocks: tuple[torch.Tensor, torch.Tensor] | None = None
        self._map_shape: tuple[int, int] | None = None
        self._last: tuple[torch.Tensor, torch.Tensor] | None = None  # distances, d_t(p_t)

    def _full(self, belief: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return field_blocks(belief, self.params, self.block, self.min_frontier_cells)

    def _state_matches(self, belief: torch.Tensor) -> bool:
        blocks = self._blocks
        return (
            blocks is not None
            and blocks[0].shape[0] == belief.shape[0]
            and blocks[0].device == belief.device
            and self._map_shape == tuple(belief.shape[1:])
        )

    def _update_blocks(
        self, belief: torch.Tensor, pose: torch.Tensor, mode: str, rows: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The blocks of ``belief`` ``[N, H, W]``: from scratch, or from the kept ones."""
        if mode == "stateless" or self.update_radius_cells is None:
            return self._full(belief)
        if not self._state_matches(belief) or (mode == "reset" and rows is None):
            self._blocks, self._map_shape = self._full(belief), tuple(belief.shape[1:])
        elif mode == "reset":
            if bool(rows.any()):
                index = rows.nonzero().squeeze(1)
                for kept, fresh in zip(self._blocks, self._full(belief[index]), strict=True):
                    kept[index] = fresh
        else:
            refresh_field_blocks(
                belief,
                pose,
                *self._blocks,
                self.params,
                self.block,
                self.min_frontier_cells,
                self.update_radius_cells,
            )
        return self._blocks

    def _progress(self, pose: torch.Tensor) -> torch.Tensor:
        """``[N]`` metres the last step shortened the way, on the previous field."""
        distance, before = self._last
        after = distance_at(distance, pose, self.block)
        step = self.params.forward_m
        progress = ((before - after) * self.block * self.params.cell_size_m).clamp(-step, step)
        progress = torch.where(torch.isfinite(after), progress, -step)
        return torch.where(torch.isfinite(before), progress, 0.0)

    def _image(
        self, tensordict: TensorDictBase, mode: str, reset_td: TensorDictBase | None = None
    ) -> TensorDictBase:
        """Write the image (and on a step the progress reward) into ``tensordict``; ``mode``
        is ``"stateless"``, ``"reset"`` or ``"step"`` (``reset_td`` carries the ``"_reset"``
        flags of a reset)."""
        belief, pose = check_belief_pose(
            tensordict.get(self.in_keys[0], None),
            tensordict.get(self.in_keys[1], None),
            self.in_keys,
            type(self).__name__,
        )
        batch_shape = belief.shape[:-2]
        flat_belief = belief.reshape(-1, *belief.shape[-2:])
        flat_pose = pose.reshape(-1, 3)
        rows = reset_rows(reset_td, batch_shape) if mode == "reset" else None
        frontier, traversable = self._update_blocks(flat_belief, flat_pose, mode, rows)
        extra = sweeps_after_robot(self.params, self.block)
        distance = field_distances(frontier, traversable, flat_pose, self.block, extra)
        if self.progress_coef > 0 and mode != "stateless":
            progress = torch.zeros(flat_pose.shape[0], device=flat_pose.device)
            if mode == "step" and self._last is not None:
                progress = self._progress(flat_pose)
                reward = tensordict.get("reward")
                tensordict.set("reward", reward + self.progress_coef * progress.view_as(reward))
            tensordict.set(self.out_keys[1], progress.view(*batch_shape, 1))
        if mode != "stateless":
            self._last = (distance, distance_at(distance, flat_pose, self.block))
        image = field_image(
            distance, frontier, flat_pose, tuple(belief.shape[-2:]), self.params, self.block
        )
        tensordict.set(self.out_keys[0], image.view(*batch_shape, *image.shape[1:]))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """The image, and the progress (metres, declared as an observation like the APF
        reward's ``R_e``: a second reward key would make ``env.reward_key`` ambiguous)."""
        device = self._belief_device(observation_spec)
        side = self.params.crop_cells
        observation_spec[self.out_keys[0]] = Bounded(
            0, FRONTIER, (*observation_spec.shape, 1, side, side), dtype=torch.uint8, device=device
        )
        if self.progress_coef > 0:
            step = self.params.forward_m
            observation_spec[self.out_keys[1]] = Bounded(
                -step, step, (*observation_spec.shape, 1), dtype=torch.float32, device=device
            )
        return observation_spec
