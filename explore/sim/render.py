"""RGB pictures of an exploring robot: world, belief, robot and laser, for plots and GIFs."""

import numpy as np
import torch

from explore.contract import FREE, OCCUPIED, UNKNOWN

#: colours (RGB uint8) of the picture's layers
COLOURS = {
    "unknown_free": (200, 200, 200),  # free space not yet seen
    "unknown_wall": (120, 120, 120),  # walls not yet seen
    "free": (255, 255, 255),
    "wall": (20, 20, 20),
    "laser": (255, 210, 80),
    "frontier": (40, 160, 255),
    "robot": (220, 40, 40),
}


def render_frame(
    world: torch.Tensor,
    belief: torch.Tensor,
    pose: torch.Tensor,
    laser: torch.Tensor | None = None,
    frontier: torch.Tensor | None = None,
    robot_radius_cells: float = 3.2,
) -> np.ndarray:
    """Draw one robot's episode state.

    Args:
        world: ``[H, W]`` uint8 true map (FREE / OCCUPIED).
        belief: ``[H, W]`` uint8 belief (UNKNOWN / FREE / OCCUPIED).
        pose: ``[3]`` float ``(row, col, heading_rad)`` in cells.
        laser: optional ``[H, W]`` bool, cells the last scan revealed.
        frontier: optional ``[H, W]`` bool frontier cells.
        robot_radius_cells: radius of the robot disc drawn.

    Returns:
        ``[H, W, 3]`` uint8 RGB image, row 0 at the top.
    """
    world = world.cpu().numpy()
    belief = belief.cpu().numpy()
    image = np.empty((*world.shape, 3), dtype=np.uint8)
    image[world == FREE] = COLOURS["unknown_free"]
    image[world == OCCUPIED] = COLOURS["unknown_wall"]
    image[belief == FREE] = COLOURS["free"]
    image[belief == OCCUPIED] = COLOURS["wall"]
    if laser is not None:
        image[laser.cpu().numpy() & (belief != UNKNOWN)] = COLOURS["laser"]
    if frontier is not None:
        image[frontier.cpu().numpy()] = COLOURS["frontier"]
    row, col, heading = (float(x) for x in pose.cpu())
    rr, cc = np.mgrid[: world.shape[0], : world.shape[1]]
    robot = (rr + 0.5 - row) ** 2 + (cc + 0.5 - col) ** 2 <= robot_radius_cells**2
    image[robot] = COLOURS["robot"]
    for t in np.linspace(0, 2 * robot_radius_cells, 12):  # heading tick
        r, c = int(row - t * np.sin(heading)), int(col + t * np.cos(heading))
        if 0 <= r < world.shape[0] and 0 <= c < world.shape[1]:
            image[r, c] = COLOURS["wall"]
    return image
