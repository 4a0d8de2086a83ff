"""The planners over real moves take the same actions as the recorded reference run.

``tests/data/motion_planner_actions.npz`` holds the actions of every planner, recorded from the
planner before its per-step work was made incremental (scratch buffers, bounded cluster scans,
lazy geodesic fields, layers updated where the belief changed): in charge of the robot, and as a
hint next to random moves (re-planning nearly every step) with a partial reset. Regenerate it
only for a deliberate change of behaviour: ``python tests/test_motion_planner_actions.py``.
"""

from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from explore.baselines import ExploreLitePlanner, InfoGainFrontierPlanner, NearestFrontierPlanner
from explore.envs import GridExplorerEnv
from explore.maps import MapSet, generate_floor_plan
from explore.sim.params import SimParams

PARAMS = SimParams(coverage_threshold=None)
PLANNERS = {
    "nearest": NearestFrontierPlanner,
    "info_gain": InfoGainFrontierPlanner,
    "explore_lite": ExploreLitePlanner,
}
RECORDED = Path(__file__).parent / "data" / "motion_planner_actions.npz"
STEPS = 120
RESET_STEP, RESET_ROWS = 70, [0, 2]


def houses(seeds: list[int]) -> MapSet:
    grids = [generate_floor_plan(s, 16.0, side_m=(7.0, 10.0), num_rooms=(3, 4)) for s in seeds]
    return MapSet.from_grids(grids, [f"h{s}" for s in seeds], 1 / 16, 0.2)


def actions_of(planner_cls, drives: bool) -> np.ndarray:
    """``[B, STEPS]`` int8 planner actions on four houses: the planner drives the robot, or the
    robot moves at random (seeded) and the planner is asked each step, like the planner hint;
    rows ``RESET_ROWS`` reset at step ``RESET_STEP`` (env and planner)."""
    maps = houses([3, 4, 5, 6])
    num = len(maps)
    env = GridExplorerEnv(maps, batch_size=num, params=PARAMS, seed=0)
    env.request_starts(torch.arange(num), torch.zeros(num, dtype=torch.int64))
    planner = planner_cls(PARAMS)
    generator = torch.Generator().manual_seed(1)
    td = env.reset()
    out = []
    for step in range(STEPS):
        if step == RESET_STEP:
            mask = torch.zeros(num, dtype=torch.bool)
            mask[RESET_ROWS] = True
            env.request_starts(torch.arange(num), torch.ones(num, dtype=torch.int64))
            td = env.reset(TensorDict({"_reset": mask[:, None]}, batch_size=[num]))
            planner.reset(mask)
        td = planner(td)
        out.append(td["action"].numpy().astype(np.int8))
        if not drives:
            td["action"] = torch.randint(3, (num,), generator=generator)
        td = env.step(td)["next"]
    return np.stack(out, 1)


@pytest.mark.parametrize("split", [False, True], ids=["one thread", "rows split among threads"])
@pytest.mark.parametrize("drives", [True, False], ids=["drives", "hint"])
@pytest.mark.parametrize("name", list(PLANNERS))
def test_planner_actions_match_the_recorded_reference(request, name, drives, split):
    """Also with the rows split among threads (``over_rows``, each with its own scratch)."""
    if split:
        request.getfixturevalue("rows_in_threads")
    recorded = np.load(RECORDED)[f"{name}_{'drives' if drives else 'hint'}"]
    np.testing.assert_array_equal(actions_of(PLANNERS[name], drives), recorded)


if __name__ == "__main__":
    np.savez_compressed(
        RECORDED,
        **{
            f"{name}_{mode}": actions_of(cls, mode == "drives")
            for name, cls in PLANNERS.items()
            for mode in ("drives", "hint")
        },
    )
