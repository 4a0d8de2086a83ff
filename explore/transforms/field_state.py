"""The frontier field of every batch row as one explicit state, and the settings that update it.

:class:`FieldState` is what the field knows about each row after an observation: its frontier
and traversable blocks and the geodesic distances of the wavefront
(:mod:`explore.transforms.field_torch`). :class:`FrontierField` holds the settings (block size,
frontier threshold, update radius) and updates a state after a reset or a step, either with
the batched torch kernels of :mod:`explore.transforms.field_torch` (the reference; any device) or,
on CPU, with the per-robot kernels of :mod:`explore.transforms.field_numba`,
whose states and images are identical to the torch ones.

Reading the distances elsewhere (a planner, a reward): ``state.distance[n, i, j]`` is the
length in blocks of the shortest known way from block ``(i, j)`` (cells ``4 i .. 4 i + 3`` at
``block=4``) to the nearest frontier block, through traversable blocks; multiply by ``block *
cell_size_m`` for metres. It is exact for the blocks whose way is shorter than the robot's and
for those up to about 1 m longer (the wavefront's stop rule), larger or ``inf`` farther out;
:meth:`FrontierField.distance_at` gives the way from any pose, ``state.robot_distance`` the
robot's own. A consumer that runs after the transform reads ``transform.field_state`` and
must not write into it.
"""

from typing import NamedTuple

import numpy as np
import torch

from explore.sim.egocentric import crop_offsets
from explore.sim.geometry import disc_offsets
from explore.sim.kernels import check_kernel, numba_serves, over_rows, rows_of
from explore.sim.params import SimParams
from explore.transforms import field_numba
from explore.transforms.field_numba import BlockGrids, BlockRule, FlatField, RefreshSquare
from explore.transforms.field_torch import (
    distance_at,
    field_blocks,
    field_distances,
    field_image,
    heading_index,
    path_moves,
    refresh_field_blocks,
    refresh_window,
    sweeps_after_robot,
)


class FieldState(NamedTuple):
    """The frontier field of ``N`` rows as of their latest observation (see the module
    docstring for how to read it). Updates may write into these tensors in place.

    Attributes:
        frontier: ``[N, h, w]`` bool frontier blocks.
        traversable: ``[N, h, w]`` bool blocks the robot disc fits in.
        distance: ``[N, h, w]`` float32 path length in blocks to the nearest frontier block,
            ``inf`` where unreached.
        robot_distance: ``[N]`` float32 the robot's own (``d0``; ``inf``: no frontier reached).
        seen: ``[N, H, W]`` uint8 the beliefs the blocks were computed from, kept by the numba
            kernels after their first step to refresh only the blocks whose cells changed;
            None otherwise.
    """

    frontier: torch.Tensor
    traversable: torch.Tensor
    distance: torch.Tensor
    robot_distance: torch.Tensor
    seen: torch.Tensor | None = None


class FrontierField:
    """Compute and update :class:`FieldState` for one setting.

    Args:
        params: simulator parameters (robot radius, crop, turn step).
        block: planning block side in cells.
        min_frontier_cells: frontier cells a block needs to count as a frontier block.
        update_radius_cells: half-side of the square around the robot where one step can
            change frontier cells (:meth:`step` refreshes only there); None recomputes the
            blocks from the whole belief.
        kernel: ``"torch"`` (the reference), ``"numba"`` (CPU only) or ``"auto"`` (numba on
            CPU tensors, else torch).
    """

    def __init__(
        self,
        params: SimParams,
        block: int,
        min_frontier_cells: int,
        update_radius_cells: int | None,
        kernel: str = "auto",
    ) -> None:
        check_kernel(kernel)
        self.params = params
        self.block = block
        self.min_frontier_cells = min_frontier_cells
        self.update_radius_cells = update_radius_cells
        self.kernel = kernel
        self._extra = sweeps_after_robot(params, block)
        half_width = field_numba.disc_half_widths(disc_offsets(params.robot_radius_cells))
        self._rule = BlockRule(block, min_frontier_cells, half_width)
        crop = crop_offsets(params).flatten(1, 2).transpose(1, 2)  # [headings, 2, C * C]
        self._crop = crop.to(torch.int32).contiguous().numpy()

    def _numba(self, tensor: torch.Tensor) -> bool:
        """Whether the numba kernels update states of ``tensor``'s device."""
        return numba_serves(self.kernel, tensor.device)

    def reset(
        self,
        belief: torch.Tensor,
        pose: torch.Tensor,
        state: FieldState | None = None,
        rows: torch.Tensor | None = None,
    ) -> FieldState:
        """The field after a reset: the blocks of the ``rows`` (``[N]`` bool) recomputed from
        the whole belief, every row's when ``state`` or ``rows`` is None or without an update
        radius; then every row's distances.

        Args:
            belief: ``[N, H, W]`` uint8 beliefs.
            pose: ``[N, 3]`` float32 poses.
            state: the rows' field before the reset (for the rows not reset).
        """
        seen = None
        if state is None or rows is None or self.update_radius_cells is None:
            frontier, traversable = self._full_blocks(belief)
        else:
            frontier, traversable = state.frontier, state.traversable
            if self._numba(belief):
                seen = state.seen
            if bool(rows.any()):
                index = rows.nonzero().squeeze(1)
                self._recompute_rows(belief, frontier, traversable, index)
                if seen is not None:
                    seen[index] = belief[index]
        return self._with_distances(frontier, traversable, pose, state, seen)

    def step(self, state: FieldState, belief: torch.Tensor, pose: torch.Tensor) -> FieldState:
        """The field after a step: ``state``'s blocks refreshed around the poses ``[N, 3]``
        (recomputed from the beliefs ``[N, H, W]`` uint8 without an update radius), then its
        distances."""
        if self.update_radius_cells is None:
            return self.reset(belief, pose, state)
        frontier, traversable, seen = state.frontier, state.traversable, None
        if self._numba(belief):
            first, span = refresh_window(pose, self.params, self.block, self.update_radius_cells)
            seen = state.seen
            if seen is None or seen.shape != belief.shape:
                rows = np.arange(len(belief), dtype=np.int64)
                self._refresh(belief, frontier, traversable, rows, first.numpy(), span)
                seen = belief.clone()
            else:
                grids, old = belief.contiguous().numpy(), seen.numpy()
                cell = self._pose_blocks(pose, frontier.shape)[0]
                square = RefreshSquare(first.numpy(), span)
                blocks = BlockGrids(frontier.numpy(), traversable.numpy())
                over_rows(
                    len(grids),
                    lambda rows: field_numba.refresh_changed_blocks(
                        grids[rows],
                        old[rows],
                        cell[rows],
                        self.update_radius_cells,
                        rows_of(square, rows),
                        rows_of(blocks, rows),
                        self._rule,
                    ),
                )
        else:
            refresh_field_blocks(
                belief,
                pose,
                frontier,
                traversable,
                self.params,
                self.block,
                self.min_frontier_cells,
                self.update_radius_cells,
            )
        return self._with_distances(frontier, traversable, pose, state, seen)

    def distance_at(self, state: FieldState, pose: torch.Tensor) -> torch.Tensor:
        """``[N]`` float32 path length in blocks from each pose ``[N, 3]`` to the nearest
        frontier over ``state``'s distances
        (:func:`~explore.transforms.field_torch.distance_at`)."""
        return self._distance_at(state.distance, pose)

    def image(
        self, state: FieldState, pose: torch.Tensor, map_shape: tuple[int, int]
    ) -> torch.Tensor:
        """The ``[N, 1, C, C]`` uint8 frontier-field image of ``state`` seen from the poses
        ``[N, 3]`` (:func:`~explore.transforms.field_torch.field_image`); ``map_shape`` ``(H, W)``
        of the beliefs, cells."""
        if not self._numba(pose):
            return field_image(
                state.distance, state.frontier, pose, map_shape, self.params, self.block
            )
        num, _, blocks_w = state.frontier.shape
        side = self.params.crop_cells
        image = torch.empty((num, 1, side, side), dtype=torch.uint8)
        cell, robot_block = self._pose_blocks(pose, state.frontier.shape)
        field = self._flat(state.frontier, state.traversable, state.distance)
        robots = field_numba.Robots(robot_block, cell, heading_index(pose, self.params).numpy())
        shape = (int(map_shape[0]), int(map_shape[1]))
        geometry = field_numba.ImageGeometry(
            self._crop, shape, blocks_w, self.block, path_moves(self.params, self.block)
        )
        pixels = image.view(num, -1).numpy()
        over_rows(
            num,
            lambda rows: field_numba.image_rows(
                rows_of(field, rows), rows_of(robots, rows), geometry, pixels[rows]
            ),
        )
        return image

    @staticmethod
    def _flat(
        frontier: torch.Tensor, traversable: torch.Tensor, distance: torch.Tensor
    ) -> FlatField:
        """Numpy views of ``[N, h, w]`` blocks and distances, flattened to ``[N, h * w]``."""
        num = len(frontier)
        return FlatField(
            frontier.view(num, -1).numpy(),
            traversable.view(num, -1).numpy(),
            distance.view(num, -1).numpy(),
        )

    # ------------------------------------------------------------------ blocks
    def _full_blocks(self, belief: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[N, h, w]`` bool frontier and traversable blocks of beliefs ``[N, H, W]``."""
        if not self._numba(belief):
            return field_blocks(belief, self.params, self.block, self.min_frontier_cells)
        num, height, width = belief.shape
        shape = (num, -(-height // self.block), -(-width // self.block))
        frontier = torch.empty(shape, dtype=torch.bool)
        traversable = torch.empty(shape, dtype=torch.bool)
        self._recompute_rows(belief, frontier, traversable, torch.arange(num))
        return frontier, traversable

    def _recompute_rows(
        self,
        belief: torch.Tensor,
        frontier: torch.Tensor,
        traversable: torch.Tensor,
        index: torch.Tensor,
    ) -> None:
        """Recompute, in place, the blocks of the rows ``index`` ``[M]`` int64 from their
        whole beliefs."""
        if not self._numba(belief):
            fresh = field_blocks(belief[index], self.params, self.block, self.min_frontier_cells)
            frontier[index], traversable[index] = fresh
            return
        first = np.zeros((len(index), 2), dtype=np.int64)
        span = max(frontier.shape[1:])
        self._refresh(belief, frontier, traversable, index.numpy(), first, span)

    def _refresh(
        self,
        belief: torch.Tensor,
        frontier: torch.Tensor,
        traversable: torch.Tensor,
        rows: np.ndarray,
        first: np.ndarray,
        span: int,
    ) -> None:
        """:func:`~explore.transforms.field_numba.refresh_blocks` on the tensors' memory."""
        grids = belief.contiguous().numpy()
        blocks = BlockGrids(frontier.numpy(), traversable.numpy())
        square = RefreshSquare(first, span)
        over_rows(
            len(rows),
            lambda part: field_numba.refresh_blocks(
                grids, rows[part], rows_of(square, part), blocks, self._rule
            ),
        )

    # --------------------------------------------------------------- distances
    def _with_distances(
        self,
        frontier: torch.Tensor,
        traversable: torch.Tensor,
        pose: torch.Tensor,
        state: FieldState | None,
        seen: torch.Tensor | None,
    ) -> FieldState:
        """The state of these blocks (computed from ``seen``, if kept) with every row's
        wavefront distances; ``state``'s distance tensor is reused where its shape fits."""
        if not self._numba(pose):
            distance = field_distances(frontier, traversable, pose, self.block, self._extra)
        else:
            fits = state is not None and state.distance.shape == frontier.shape
            distance = state.distance if fits else torch.empty(frontier.shape, dtype=torch.float32)
            field = self._flat(frontier, traversable, distance)
            robot_block = self._pose_blocks(pose, frontier.shape)[1]
            over_rows(
                len(frontier),
                lambda rows: field_numba.wavefront_rows(
                    rows_of(field, rows), robot_block[rows], frontier.shape[2], self._extra
                ),
            )
        robot_distance = self._distance_at(distance, pose)
        return FieldState(frontier, traversable, distance, robot_distance, seen)

    def _pose_blocks(
        self, pose: torch.Tensor, blocks_shape: torch.Size
    ) -> tuple[np.ndarray, np.ndarray]:
        """``[N, 2]`` int64 cells and blocks of poses ``[N, 3]`` on a ``[N, h, w]`` grid."""
        pose = pose.contiguous().numpy()
        return field_numba.pose_blocks(pose, self.block, blocks_shape[1], blocks_shape[2])

    def _distance_at(self, distance: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
        """:meth:`distance_at` over distances ``[N, h, w]`` float32."""
        if not self._numba(pose):
            return distance_at(distance, pose, self.block)
        blocks = self._pose_blocks(pose, distance.shape)[1]
        flat = distance.view(len(pose), -1).numpy()
        at = field_numba.distance_at_rows(flat, blocks, distance.shape[2])
        return torch.from_numpy(at)
