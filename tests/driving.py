"""Driving a planner on a fixed belief, for the tests of where a rule chooses to go."""

import torch
from tensordict import TensorDict

from explore.sim.motion import candidate_poses
from explore.sim.params import SimParams


def columns_driven(planner, td: TensorDict, params: SimParams, steps: int) -> torch.Tensor:
    """``[steps]`` the robot's column after each of ``planner``'s actions on the one-row ``td``,
    the robot moved by the kinematics and the belief fixed (a plan used up without revealing
    its target is given up, so the first plans say where the rule chose to go)."""
    cols = []
    for _ in range(steps):
        action = planner(td)["action"]
        td["pose"] = candidate_poses(td["pose"], params)[torch.arange(1), action]
        cols.append(td["pose"][0, 1])
    return torch.stack(cols)
