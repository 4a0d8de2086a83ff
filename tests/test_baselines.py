"""Classical baselines: uniform random, nearest frontier, information-gain frontier."""

import math

import pytest
import torch
from tensordict import TensorDict

from explore.baselines import (
    GreedyInfoGainSettings,
    InfoGainFrontierPolicy,
    NearestFrontierPolicy,
    RandomPolicy,
    RandomSettings,
    make_baseline,
)
from explore.contract import (
    BELIEF_KEY,
    COLLIDED_KEY,
    FORWARD,
    FREE,
    MAP_INDEX_KEY,
    OCCUPIED,
    POSE_KEY,
    TURN_LEFT,
    TURN_RIGHT,
    UNKNOWN,
)
from explore.envs import GridExplorerEnv
from explore.evaluation.protocol import run_episodes
from explore.maps import MapSet, generate_floor_plan
from explore.sim.params import SimParams

PARAMS = SimParams(coverage_threshold=None)


def simple_maps(seeds: list[int]) -> MapSet:
    """Small procedural houses: 6-8 m sides, 2-3 rooms."""
    grids = [generate_floor_plan(s, 16.0, side_m=(6.0, 8.0), num_rooms=(2, 3)) for s in seeds]
    return MapSet.from_grids(grids, [f"simple-{s}" for s in seeds], 1 / 16, 0.2)


def run(policy, maps: MapSet, steps: int = 200):
    env = GridExplorerEnv(maps, batch_size=len(maps), params=PARAMS)
    return run_episodes(policy, env, torch.arange(len(maps)), start_seed=0, steps=steps)


def test_nearest_frontier_covers_a_simple_house_within_the_budget():
    curves = run(NearestFrontierPolicy(PARAMS), simple_maps([0]))
    assert curves.coverage[0, -1] >= 0.95


def test_frontier_policies_never_drive_into_walls():
    maps = simple_maps([1, 2])
    for policy in (NearestFrontierPolicy(PARAMS), InfoGainFrontierPolicy(PARAMS)):
        curves = run(policy, maps, steps=120)
        assert curves.collisions.sum() == 0
        assert (curves.coverage[:, -1] > 0.8).all()


def corridor_belief() -> torch.Tensor:
    """A known corridor (rows 40-56) with a small unknown pocket 1.5 m west of the robot and a
    large unknown hall 2.5 m east of it; everything else known occupied."""
    belief = torch.full((96, 112), OCCUPIED, dtype=torch.uint8)
    belief[40:57, 20:81] = FREE
    belief[40:57, 16:20] = UNKNOWN  # pocket, closed by the wall at column 15
    belief[8:90, 81:111] = UNKNOWN  # hall
    return belief[None]


def first_action(policy, belief: torch.Tensor) -> int:
    pose = torch.tensor([[48.5, 44.5, math.pi / 2]])  # facing north, along neither frontier
    td = TensorDict(
        {BELIEF_KEY: belief, POSE_KEY: pose, COLLIDED_KEY: torch.zeros(1, 1, dtype=torch.bool)},
        batch_size=[1],
    )
    return int(policy(td)["action"])


def test_info_gain_picks_the_frontier_with_more_to_see_and_nearest_the_closer_one():
    belief = corridor_belief()
    assert first_action(NearestFrontierPolicy(PARAMS), belief) == TURN_LEFT  # west: the pocket
    assert first_action(InfoGainFrontierPolicy(PARAMS), belief) == TURN_RIGHT  # east: the hall
    # with path length weighted heavily (eq. 1's lambda) the near pocket wins again
    heavy = InfoGainFrontierPolicy(PARAMS, GreedyInfoGainSettings(lambda_=100.0))
    assert first_action(heavy, belief) == TURN_LEFT


def unknown_area_in_range(belief: torch.Tensor) -> torch.Tensor:
    """Brute force ``I(x)``: for each 4x4 block ``x``, the m^2 of the unknown cells of the
    blocks whose centre lies within laser range of ``x``'s centre. ``[1, H, W]`` -> ``[h, w]``."""
    cell_blocks = (belief[0] == UNKNOWN).nonzero() // 4  # [U, 2]
    height, width = (-(-side // 4) for side in belief.shape[1:])
    blocks = torch.cartesian_prod(torch.arange(height), torch.arange(width))  # [h * w, 2]
    squared = ((blocks[:, None] - cell_blocks[None]) ** 2).sum(-1)  # [h * w, U]
    in_range = (squared <= (PARAMS.laser_range_cells / 4) ** 2).sum(1)
    return (in_range * PARAMS.cell_area_m2).view(height, width).float()


def test_information_gain_counts_unknown_area_within_laser_range():
    policy = InfoGainFrontierPolicy(PARAMS)
    belief = corridor_belief()
    gain = policy.information_gain(belief)  # [1, h, w] m^2
    torch.testing.assert_close(gain[0], unknown_area_in_range(belief))
    pocket, hall = gain[0, 48 // 4, 20 // 4].item(), gain[0, 48 // 4, 80 // 4].item()
    assert pocket == 17 * 4 / 256  # the whole pocket is in range, counted exactly
    assert hall > 5 * pocket


def test_reset_forgets_goals_and_is_init_resets_rows():
    policy = NearestFrontierPolicy(PARAMS)
    belief = corridor_belief().expand(2, -1, -1).clone()
    pose = torch.tensor([[48.5, 44.5, math.pi / 2]] * 2)
    td = TensorDict(
        {BELIEF_KEY: belief, POSE_KEY: pose, COLLIDED_KEY: torch.zeros(2, 1, dtype=torch.bool)},
        batch_size=[2],
    )
    policy(td)
    assert (policy._goal >= 0).all()
    td["is_init"] = torch.tensor([[True], [False]])
    policy.reset(td["is_init"])
    assert policy._goal.tolist()[0] == -1 and policy._goal.tolist()[1] >= 0


def test_random_policy_is_uniform_and_reproducible_per_map():
    td = TensorDict({MAP_INDEX_KEY: torch.arange(64)[:, None]}, batch_size=[64])
    policy = RandomPolicy(PARAMS, RandomSettings(seed=3))
    actions = torch.stack([policy(td.clone())["action"] for _ in range(50)])  # [50, 64]
    counts = torch.bincount(actions.flatten(), minlength=3).float() / actions.numel()
    assert (counts - 1 / 3).abs().max() < 0.05
    # the same map gets the same actions in another batch layout; another seed, others
    solo = RandomPolicy(PARAMS, RandomSettings(seed=3))
    td5 = TensorDict({MAP_INDEX_KEY: torch.tensor([[5]])}, batch_size=[1])
    assert torch.equal(torch.cat([solo(td5.clone())["action"] for _ in range(50)]), actions[:, 5])
    other = RandomPolicy(PARAMS, RandomSettings(seed=4))
    assert not torch.equal(torch.stack([other(td.clone())["action"] for _ in range(50)]), actions)


def test_make_baseline_knows_every_name():
    assert isinstance(make_baseline("greedy_frontier", PARAMS), NearestFrontierPolicy)
    assert make_baseline("info_gain_frontier", PARAMS, lambda_=2.0).lambda_ == 2.0
    with pytest.raises(ValueError, match="unknown planner 'oracle'"):
        make_baseline("oracle", PARAMS)


def test_a_collision_blocks_the_cells_ahead_for_the_rest_of_the_episode():
    belief = corridor_belief()
    east = torch.tensor([[48.5, 60.5, 0.0]])

    def act(policy, collided: bool) -> int:
        td = TensorDict(
            {
                BELIEF_KEY: belief,
                POSE_KEY: east,
                COLLIDED_KEY: torch.tensor([[collided]]),
            },
            batch_size=[1],
        )
        return int(policy(td)["action"])

    assert act(InfoGainFrontierPolicy(PARAMS), collided=False) == FORWARD  # towards the hall
    policy = InfoGainFrontierPolicy(PARAMS)
    assert act(policy, collided=True) != FORWARD  # the move just failed: not again
    assert act(policy, collided=False) != FORWARD  # nor later in the episode
    policy.reset()
    assert act(policy, collided=False) == FORWARD
