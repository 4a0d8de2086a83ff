"""The goal-level lookahead: its trial of candidate 0 is nearest_frontier's episode, and what it
keeps is never worse than that."""

import torch

from explore.baselines.motion_planners import NearestFrontierPlanner
from explore.envs.grid_explorer import GridExplorerEnv
from explore.evaluation.metrics import coverage_auc
from explore.evaluation.protocol import run_episodes
from explore.maps import procedural_mapset
from explore.sim.params import SimParams
from explore.studies.goal_lookahead import goal_lookahead

PARAMS = SimParams(coverage_threshold=None)


def test_the_lookahead_starts_from_the_planner_and_never_falls_below_it() -> None:
    maps = procedural_mapset(2, seed=4)
    figures = goal_lookahead(maps, PARAMS, start_seed=0, steps=60, trial_steps=6, k=3)
    env = GridExplorerEnv(maps, batch_size=2, params=PARAMS, seed=0)
    curves = run_episodes(NearestFrontierPlanner(PARAMS), env, torch.arange(2), 0, 60)
    planner = coverage_auc(curves.coverage)
    assert torch.allclose(torch.tensor(figures["planner_auc"]), planner)
    assert torch.all(torch.tensor(figures["lookahead_auc"]) >= planner)
    assert all(len(c) >= 1 and all(0 <= j < 3 for j in c) for c in figures["choices"])
