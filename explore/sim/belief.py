"""Belief update from one laser scan, confined to each robot's local window."""

import torch

from explore.contract import FREE, UNKNOWN
from explore.sim.raycast import LaserTables, visible_cells


def scan(
    world_flat: torch.Tensor,
    belief_flat: torch.Tensor,
    robot_flat: torch.Tensor,
    heading_idx: torch.Tensor,
    tables: LaserTables,
    window_flat: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Cast every robot's laser and write what it reveals into the beliefs, in place.

    Revealed cells take their true world value (no sensor noise), so a known cell never changes
    and the belief never loses a known cell.

    Args:
        world_flat: ``[B * Hp * Wp]`` uint8 padded worlds, flattened.
        belief_flat: ``[B * Hp * Wp]`` uint8 padded beliefs, flattened; updated in place.
        robot_flat: ``[B]`` int64 flat index of each robot's cell.
        heading_idx: ``[B]`` int64.
        window_flat: ``[U]`` int64 flat offsets of ``tables.cell_offsets``.

    Returns:
        ``newly_known`` ``[B]`` int64 cells that were UNKNOWN and are now known,
        ``newly_free`` ``[B]`` int64 of those that are FREE, and ``seen`` ``[U, B]`` bool.
    """
    shape = (window_flat.shape[0], robot_flat.shape[0])
    index = (window_flat[:, None] + robot_flat[None, :]).view(-1)
    world = world_flat.index_select(0, index).view(shape)
    free = world == FREE
    seen = visible_cells(free, heading_idx, tables)
    belief = belief_flat.index_select(0, index).view(shape)
    newly = seen & (belief == UNKNOWN)
    belief_flat.index_copy_(0, index, torch.where(newly, world, belief).view(-1))
    return newly.sum(0), (newly & free).sum(0), seen
