"""Robot motion with collision: forward moves in sub-steps, turns by a fixed angle."""

import math

import torch

from explore.contract import FORWARD, OCCUPIED, TURN_LEFT, TURN_RIGHT
from explore.sim.grid import cell_of
from explore.sim.params import SimParams


def heading_vectors(heading_idx: torch.Tensor, params: SimParams) -> torch.Tensor:
    """``[B]`` int64 heading indices -> ``[B, 2]`` float32 forward unit vectors (d_row, d_col)."""
    angle = heading_idx.to(torch.float32) * params.turn_rad
    return torch.stack([-torch.sin(angle), torch.cos(angle)], dim=-1)


def disc_blocked(
    world_flat: torch.Tensor,
    position: torch.Tensor,
    disc: torch.Tensor,
    grid_shape: tuple[int, int],
) -> torch.Tensor:
    """Whether the robot disc at each candidate position overlaps an occupied cell.

    Args:
        world_flat: ``[B * Hp * Wp]`` uint8 padded worlds, flattened.
        position: ``[B, K, 2]`` float32 candidate positions of each robot (padded coordinates).
        disc: ``[D]`` int64 flat offsets of the disc footprint.
        grid_shape: ``(Hp, Wp)``.

    Returns:
        ``[B, K]`` bool.
    """
    batch, k = position.shape[:2]
    cells = cell_of(position)
    flat = cells[..., 0] * grid_shape[1] + cells[..., 1]
    flat = flat + torch.arange(batch, device=flat.device)[:, None] * (grid_shape[0] * grid_shape[1])
    cells_flat = (flat[..., None] + disc).view(-1)
    return (world_flat.index_select(0, cells_flat) == OCCUPIED).view(batch, k, -1).any(-1)


def forward_substeps(
    position: torch.Tensor, heading_idx: torch.Tensor, params: SimParams
) -> tuple[torch.Tensor, torch.Tensor]:
    """The forward move of every robot and the positions it is checked at.

    Args:
        position: ``[B, 2]`` float32 ``(row, col)`` in cells.
        heading_idx: ``[B]`` int64.

    Returns:
        the move ``[B, 2]`` (cells) and the ``K`` sub-step positions ``[B, K, 2]``, at most one
        robot radius apart, the last one the full move.
    """
    num_sub = max(1, math.ceil(params.forward_cells / params.robot_radius_cells - 1e-9))
    fractions = torch.arange(1, num_sub + 1, device=position.device) / num_sub
    step = heading_vectors(heading_idx, params) * params.forward_cells
    return step, position[:, None, :] + fractions[None, :, None] * step[:, None, :]


def forward_known_blocked(
    belief_flat: torch.Tensor,
    position: torch.Tensor,
    heading_idx: torch.Tensor,
    disc: torch.Tensor,
    grid_shape: tuple[int, int],
    params: SimParams,
) -> torch.Tensor:
    """``[B]`` bool: the forward move would collide with a cell the belief already knows to be
    occupied (at one of its sub-steps). Unknown cells never block: the move may still collide
    with what is not seen yet. Arguments as :func:`move`, with padded beliefs for worlds."""
    _, candidates = forward_substeps(position, heading_idx, params)
    return disc_blocked(belief_flat, candidates, disc, grid_shape).any(1)


def move(
    world_flat: torch.Tensor,
    position: torch.Tensor,
    heading_idx: torch.Tensor,
    action: torch.Tensor,
    disc: torch.Tensor,
    grid_shape: tuple[int, int],
    params: SimParams,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Apply one action to every robot.

    Forward moves ``params.forward_cells`` along the heading in sub-steps of at most one robot
    radius; the robot stops at the last sub-step where its disc is free, and ``collided`` is set
    if any sub-step was blocked. Left and right change the heading index by +1 / -1.

    Args:
        world_flat: ``[B * Hp * Wp]`` uint8 padded worlds.
        position: ``[B, 2]`` float32 ``(row, col)`` in padded cell coordinates.
        heading_idx: ``[B]`` int64.
        action: ``[B]`` int64 in ``{FORWARD, TURN_LEFT, TURN_RIGHT}``.
        disc: ``[D]`` int64 flat offsets of the robot footprint.

    Returns:
        new position ``[B, 2]``, new heading index ``[B]``, collided ``[B]`` bool.
    """
    step, candidates = forward_substeps(position, heading_idx, params)
    num_sub = candidates.shape[1]
    blocked = disc_blocked(world_flat, candidates, disc, grid_shape)
    free_steps = torch.cumprod(~blocked, dim=1).sum(1)
    forward = action == FORWARD
    moved = torch.where(forward, free_steps, 0).to(position.dtype) / num_sub
    new_position = position + moved[:, None] * step
    collided = forward & (free_steps < num_sub)
    turn = (action == TURN_LEFT).to(torch.int64) - (action == TURN_RIGHT).to(torch.int64)
    new_heading = (heading_idx + turn) % params.num_headings
    return new_position, new_heading, collided


def candidate_poses(pose: torch.Tensor, params: SimParams) -> torch.Tensor:
    """Where each action would take each robot if nothing blocked it (kinematics only).

    Args:
        pose: ``[*B, 3]`` float32 ``(row, col, heading_rad)`` (see :mod:`explore.contract`).

    Returns:
        ``[*B, 3, 3]`` float32 poses after ``FORWARD``, ``TURN_LEFT``, ``TURN_RIGHT`` (in action
        order), headings wrapped to ``[0, 2 pi)``.
    """
    row, col, heading = pose.unbind(-1)
    step = params.forward_cells
    forward = torch.stack(
        [row - step * torch.sin(heading), col + step * torch.cos(heading), heading], dim=-1
    )
    two_pi = 2 * math.pi
    left = torch.stack([row, col, (heading + params.turn_rad) % two_pi], dim=-1)
    right = torch.stack([row, col, (heading - params.turn_rad) % two_pi], dim=-1)
    out = torch.empty(*pose.shape[:-1], 3, 3, dtype=pose.dtype, device=pose.device)
    out[..., FORWARD, :] = forward
    out[..., TURN_LEFT, :] = left
    out[..., TURN_RIGHT, :] = right
    return out
