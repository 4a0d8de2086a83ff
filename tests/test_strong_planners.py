"""The frontier planners over the robot's real moves: safety, termination, reset, registry."""

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import TransformedEnv

from explore.baselines import (
    BASELINES,
    ExploreLitePlanner,
    InfoGainFrontierPlanner,
    NearestFrontierPlanner,
    NearestFrontierPolicy,
    NearestFrontierSettings,
    make_baseline,
)
from explore.contract import ACTION_MASK_KEY, FORWARD, FREE, OCCUPIED, PLANNER_ACTION_KEY
from explore.envs import GridExplorerEnv
from explore.evaluation.protocol import run_episodes
from explore.maps import MapSet, generate_floor_plan
from explore.sim.params import SimParams
from explore.transforms import PlannerHintTransform

PARAMS = SimParams(coverage_threshold=None)
PLANNERS = (NearestFrontierPlanner, InfoGainFrontierPlanner, ExploreLitePlanner)


def houses(seeds: list[int]) -> MapSet:
    grids = [generate_floor_plan(s, 16.0, side_m=(7.0, 10.0), num_rooms=(3, 4)) for s in seeds]
    return MapSet.from_grids(grids, [f"h{s}" for s in seeds], 1 / 16, 0.2)


def rollout(policy, maps: MapSet, steps: int):
    """Step ``policy`` in the bare env; per step: actions ``[B]``, forward allowed by the known
    map ``[B]``, collided ``[B]``, no_goal ``[B]``, positions ``[B, 2]``, and final coverage."""
    env = GridExplorerEnv(maps, batch_size=len(maps), params=PARAMS, seed=0)
    env.request_starts(torch.arange(len(maps)), torch.zeros(len(maps), dtype=torch.int64))
    td = env.reset()
    policy.reset()
    log = {"action": [], "allowed": [], "collided": [], "no_goal": [], "position": []}
    for _ in range(steps):
        td = policy(td)
        log["action"].append(td["action"].clone())
        log["allowed"].append(td[ACTION_MASK_KEY][:, FORWARD].clone())
        log["no_goal"].append(policy.no_goal)
        td = env.step(td)["next"]
        log["collided"].append(td["collided"].reshape(-1).clone())
        log["position"].append(td["pose"][:, :2].clone())
    out = {k: torch.stack(v, 1) for k, v in log.items()}
    out["coverage"] = td["coverage"].reshape(-1)
    return out


@pytest.mark.parametrize("planner", PLANNERS)
def test_planners_never_move_forward_where_the_known_map_is_blocked(planner):
    out = rollout(planner(PARAMS), houses([0, 1, 2]), steps=150)
    forward = out["action"] == FORWARD
    assert not (forward & ~out["allowed"]).any()
    assert not out["collided"].any()
    assert (out["coverage"] > 0.95).all()


def two_rooms(gap_cells: int) -> MapSet:
    """A 5 m room and, behind a wall at 5 m, a 2.5 m room; the wall has an opening of
    ``gap_cells`` cells (0: a closed door), too narrow for the 0.4 m robot."""
    grid = np.full((64, 128), FREE, dtype=np.uint8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    grid[:, 80:82] = OCCUPIED
    if gap_cells:
        grid[30 : 30 + gap_cells, 80:82] = FREE
    return MapSet.from_grids([grid], [f"gap{gap_cells}"], 1 / 16, 0.2)


@pytest.mark.parametrize("gap_cells", [0, 4])
@pytest.mark.parametrize("planner", PLANNERS)
def test_a_room_out_of_reach_ends_in_no_goal_not_in_a_loop(planner, gap_cells):
    """Behind a closed door or a gap the robot cannot pass (its frontier seen through the gap),
    the planner explores what it can (through the gap: every plan reveals a cell more), then
    says 'no goal' and turns in place for good."""
    out = rollout(planner(PARAMS), two_rooms(gap_cells), steps=300)
    no_goal = out["no_goal"][0]
    assert no_goal[-60:].all()
    assert (out["action"][0, -60:] != FORWARD).all()
    assert torch.equal(out["position"][0, -60], out["position"][0, -1])
    assert not out["collided"].any()


def test_reset_rows_start_over_like_a_fresh_planner():
    maps = houses([3, 4])
    env = GridExplorerEnv(maps, batch_size=2, params=PARAMS, seed=0)
    env.request_starts(torch.arange(2), torch.zeros(2, dtype=torch.int64))
    td = env.reset()
    used = NearestFrontierPlanner(PARAMS)
    for _ in range(30):
        td = env.step(used(td))["next"]
    env.request_starts(torch.arange(2), torch.ones(2, dtype=torch.int64))
    td = env.reset()
    td["is_init"] = torch.ones(2, 1, dtype=torch.bool)
    fresh = NearestFrontierPlanner(PARAMS)
    for _ in range(30):
        a, b = used(td.clone())["action"], fresh(td.clone())["action"]
        assert torch.equal(a, b)
        td = env.step(td.set("action", a))["next"]


def test_asked_twice_about_one_state_the_planner_answers_the_same_and_keeps_its_plan():
    """A planner hint asks again about rows that did not reset (see PlannerHintTransform)."""
    maps = houses([5, 6])
    once = rollout(NearestFrontierPlanner(PARAMS), maps, steps=80)["action"]
    env = GridExplorerEnv(maps, batch_size=2, params=PARAMS, seed=0)
    env.request_starts(torch.arange(2), torch.zeros(2, dtype=torch.int64))
    td = env.reset()
    policy = NearestFrontierPlanner(PARAMS)
    for step in range(80):
        first = policy(td.clone())["action"]
        td = policy(td)
        assert torch.equal(first, td["action"])
        assert torch.equal(td["action"], once[:, step])
        td = env.step(td)["next"]


def test_a_robot_that_ignores_the_planner_still_gets_safe_advice():
    maps = houses([7])
    env = GridExplorerEnv(maps, batch_size=1, params=PARAMS, seed=0)
    td = env.reset()
    policy = NearestFrontierPlanner(PARAMS)
    generator = torch.Generator().manual_seed(0)
    for _ in range(100):
        advice = policy(td.clone())["action"]
        assert not bool(((advice == FORWARD) & ~td[ACTION_MASK_KEY][:, FORWARD]).any())
        td = env.step(td.set("action", torch.randint(3, (1,), generator=generator)))["next"]


def test_following_its_hint_is_running_the_planner():
    maps = houses([8, 9])
    index = torch.arange(len(maps))
    hinted = TransformedEnv(
        GridExplorerEnv(maps, batch_size=len(maps), params=PARAMS, seed=1),
        PlannerHintTransform(PARAMS, ExploreLitePlanner(PARAMS)),
    )
    follow = TensorDictModule(lambda hint: hint.clone(), [PLANNER_ACTION_KEY], ["action"])
    followed = run_episodes(follow, hinted, index, start_seed=0, steps=60)
    bare = GridExplorerEnv(maps, batch_size=len(maps), params=PARAMS, seed=1)
    planned = run_episodes(ExploreLitePlanner(PARAMS), bare, index, start_seed=0, steps=60)
    assert torch.equal(followed.coverage, planned.coverage)


def test_registry_keeps_the_greedy_planners_under_their_own_names():
    assert {"nearest_frontier", "info_gain_frontier", "explore_lite"} <= set(BASELINES)
    assert isinstance(make_baseline("nearest_frontier", PARAMS), NearestFrontierPlanner)
    assert isinstance(make_baseline("greedy_frontier", PARAMS), NearestFrontierPolicy)
    assert make_baseline("info_gain_frontier", PARAMS, lambda_=3.0).lambda_ == 3.0
    lite = make_baseline("explore_lite", PARAMS, min_frontier_size_m=0.5)
    assert lite.min_cluster_cells == 8
    with pytest.raises(ValueError, match="view_margin_m"):
        NearestFrontierPlanner(PARAMS, NearestFrontierSettings(view_margin_m=2.0))
