"""GoalExplorerEnv and its GoalDriver: a chosen goal is driven to, the mask marks the listed
candidates, rows decide at different env steps within the budget, the reward is the discounted
newly known area, the driver never reads the true map, TorchRL's checks and a collector."""

import numpy as np
import pytest
import torch
from scipy import ndimage
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs, step_mdp
from torchrl.modules import MaskedCategorical

from explore.baselines.goal_driver import GoalDriver, GoalDriverSettings
from explore.baselines.motion_planners import NearestFrontierPlanner
from explore.contract import FREE, OCCUPIED, UNKNOWN
from explore.envs import GoalEnvSettings, GoalExplorerEnv, GridExplorerEnv
from explore.maps import MapSet, procedural_mapset
from explore.sim.params import SimParams
from explore.transforms.global_map import LAYERS, GlobalMapTransform

PARAMS = SimParams(coverage_threshold=None)
PATH, GAIN, SIZE, SPREAD, FORWARD_M, LEFT_M, NEAREST_POSE = range(7)


@pytest.fixture(scope="module")
def maps() -> MapSet:
    return procedural_mapset(4, seed=11)


def corridor_maps() -> MapSet:
    """One map: a corridor 20 cells (1.25 m) wide and 390 cells long, running west-east."""
    grid = np.full((40, 400), OCCUPIED, dtype=np.uint8)
    grid[10:30, 5:395] = FREE
    return MapSet.from_grids([grid], ["corridor"], PARAMS.cell_size_m, PARAMS.robot_radius_m)


def facing_along(env: GoalExplorerEnv) -> TensorDict:
    """Reset ``env`` (one row) to the first start seed whose robot faces east or west along the
    corridor: it sees one end of its corridor ahead, and the cells behind it are unknown."""
    for seed in range(200):
        td = env.reset(TensorDict({"start_seed": torch.tensor([[seed]])}, batch_size=[1]))
        if abs(torch.sin(td["pose"][0, 2])) < 1e-4:
            return td
    raise AssertionError("no start faces along the corridor")


def random_choice(td: TensorDict, generator: torch.Generator) -> torch.Tensor:
    """``[B]`` a uniformly random candidate among those ``action_mask`` allows."""
    weights = td["action_mask"].to(torch.float32)
    return torch.multinomial(weights, 1, generator=generator).reshape(-1)


def record_advances(env: GoalExplorerEnv) -> list[tuple[torch.Tensor, torch.Tensor, TensorDict]]:
    """Make ``env.base.advance`` record each call's ``(action, rows, outputs)``."""
    calls = []
    advance = env.base.advance

    def recorded(action: torch.Tensor, rows: torch.Tensor) -> TensorDict:
        out = advance(action, rows)
        calls.append((action.clone(), rows.clone(), out.clone()))
        return out

    env.base.advance = recorded
    return calls


def known_cells(belief: torch.Tensor) -> torch.Tensor:
    """``[B]`` int64 known cells of each row's belief."""
    return (belief != UNKNOWN).flatten(1).sum(1)


# ----------------------------------------------------------------------------- driving
@pytest.mark.parametrize("side", ["west", "east"])
def test_choosing_a_corridor_end_drives_the_robot_there(side: str) -> None:
    env = GoalExplorerEnv(GridExplorerEnv(corridor_maps(), batch_size=1, params=PARAMS, seed=0))
    td = facing_along(env)
    assert td["goal_mask"][0].sum() == 2  # the end ahead and the cells behind the robot
    start_col = float(td["pose"][0, 1])
    extent = (td["belief"][0] != UNKNOWN).any(0).nonzero().reshape(-1)
    west_end, east_end = int(extent.min()), int(extent.max())
    for _ in range(6):
        cols = env.driver.goal_cells[0] % env.base.maps.width
        listed = td["goal_mask"][0]
        if side == "west":
            action = torch.where(listed, cols, 10**9).argmin()
        else:
            action = torch.where(listed, cols, -1).argmax()
        known = known_cells(td["belief"])
        td = step_mdp(env.step(td.set("action", action.reshape(1))))
        target = int(env.driver.targets[0])  # the unknown cell the goal's plan was to reveal
        assert target >= 0 and td["belief"][0].reshape(-1)[target] != UNKNOWN
        assert known_cells(td["belief"]) > known
    extent = (td["belief"][0] != UNKNOWN).any(0).nonzero().reshape(-1)
    col = float(td["pose"][0, 1])
    if side == "west":
        assert int(extent.min()) < west_end - 32 and col < start_col - 16
    else:
        assert int(extent.max()) > east_end + 32 and col > start_col + 16
        assert int(extent.min()) == west_end  # it never turned back


def test_candidate_features_are_in_the_robots_frame() -> None:
    env = GoalExplorerEnv(GridExplorerEnv(corridor_maps(), batch_size=1, params=PARAMS, seed=0))
    td = facing_along(env)
    features = td["goal_features"][0, :2]
    ahead = features[:, FORWARD_M].argmax()
    behind = 1 - ahead
    assert features[ahead, FORWARD_M] > 1.0 and features[behind, FORWARD_M] < 0.1
    assert features[:, LEFT_M].abs().max() < 0.7  # within the corridor's half width
    assert features[ahead, PATH] >= features[ahead, FORWARD_M] - 0.1
    assert torch.all(features[:, SPREAD] > 1.0)  # the two ends are apart
    assert torch.all(features[:, SIZE] > 0) and torch.all(features[:, GAIN] > 0)
    half = torch.full(td["belief"].shape, 0.5)  # a prior: every cell free with probability 0.5
    weighed, _ = env.driver.candidates(td["belief"], td["pose"], free_prior=half)
    assert torch.equal(weighed[0, :2, GAIN], features[:, GAIN] / 2)
    assert torch.equal(weighed[0, :2, PATH], features[:, PATH])


def test_a_choice_past_the_listed_candidates_turns_in_place_for_one_step() -> None:
    env = GoalExplorerEnv(GridExplorerEnv(corridor_maps(), batch_size=1, params=PARAMS, seed=0))
    td = facing_along(env)
    out = env.step(td.set("action", torch.tensor([5])))["next"]
    assert out["decision_steps"].item() == 1
    assert torch.equal(out["pose"][0, :2], td["pose"][0, :2])
    turned = out["pose"][0, 2] - td["pose"][0, 2]
    assert torch.isclose(torch.remainder(turned, 2 * torch.pi), torch.tensor(PARAMS.turn_rad))


def test_the_gain_feature_counts_the_free_prior_of_a_module(maps: MapSet) -> None:
    half = TensorDictModule(
        lambda belief: torch.full(belief.shape, 0.5), in_keys=["belief"], out_keys=["free_prior"]
    )
    plain, weighed = make_env(maps), make_env(maps, free_prior=half)
    for env in (plain, weighed):
        env.request_starts(torch.tensor(START_MAPS), torch.tensor(START_SEEDS))
    a, b = plain.reset()["goal_features"], weighed.reset()["goal_features"]
    assert torch.equal(b[..., GAIN], a[..., GAIN] / 2) and a[..., GAIN].sum() > 0
    assert torch.equal(b[..., PATH], a[..., PATH])


def test_the_mask_marks_exactly_the_listed_candidates(maps: MapSet) -> None:
    settings = GoalEnvSettings(max_candidates=127)
    env = GoalExplorerEnv(GridExplorerEnv(maps, batch_size=4, params=PARAMS, seed=2), settings)
    narrow = GoalExplorerEnv(
        GridExplorerEnv(maps, batch_size=4, params=PARAMS, seed=2),
        GoalEnvSettings(max_candidates=2),
    )
    td, td_narrow = env.reset(), narrow.reset()
    generator = torch.Generator().manual_seed(0)
    for _ in range(3):
        mask, cells = td["goal_mask"], env.driver.goal_cells
        count = mask.sum(1)
        assert torch.equal(mask, torch.arange(127) < count[:, None])  # the first `count` slots
        assert torch.equal(cells >= 0, mask)
        assert torch.all(td["goal_features"][~mask] == 0)
        path = td["goal_features"][..., PATH]
        # nearest first, after the cluster of the nearest viewing pose
        assert torch.all((path[:, 2:] >= path[:, 1:-1]) | ~mask[:, 2:])
        planned = td["goal_features"][..., NEAREST_POSE]
        assert torch.all(planned[:, 1:] == 0) and torch.all(planned[:, 0] <= mask[:, 0].float())
        assert torch.equal(td_narrow["goal_mask"].sum(1), count.clamp(max=2))
        for b in range(4):
            belief = td["belief"][b].numpy()
            free, unknown = belief == FREE, np.pad(belief == UNKNOWN, 1)
            frontier = free & (
                unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
            )
            labels, _ = ndimage.label(frontier, structure=np.ones((3, 3)))
            listed = labels.reshape(-1)[cells[b, : count[b]].numpy()]
            assert np.all(listed > 0) and len(set(listed.tolist())) == count[b]  # distinct
            assert all((labels == k).sum() >= settings.min_cluster_cells for k in listed)
        action = random_choice(td, generator)
        td = step_mdp(env.step(td.set("action", action)))
        td_narrow = step_mdp(narrow.step(td_narrow.set("action", action.clamp(max=1))))


# ----------------------------------------------------------------------------- decisions
START_MAPS, START_SEEDS = [0, 1, 2], [4, 5, 6]


def make_env(maps: MapSet, free_prior=None, **settings) -> GoalExplorerEnv:
    base = GridExplorerEnv(maps, batch_size=len(START_MAPS), params=PARAMS, seed=5)
    return GoalExplorerEnv(base, GoalEnvSettings(**settings), free_prior)


def run_episode(env: GoalExplorerEnv, seed: int) -> tuple[TensorDict, list[TensorDict]]:
    """Reset to :data:`START_MAPS` / :data:`START_SEEDS`, then random masked choices until
    every row is done; the reset's outputs and the steps' ``next`` outputs."""
    generator = torch.Generator().manual_seed(seed)
    env.request_starts(torch.tensor(START_MAPS), torch.tensor(START_SEEDS))
    td = env.reset()
    first, outputs = td.clone(), []
    while not td["done"].all():
        td = env.step(td.set("action", random_choice(td, generator)))
        outputs.append(td["next"].clone())
        td = step_mdp(td)
    return first, outputs


def test_rows_decide_at_different_steps_and_move_as_the_base_env_would(maps: MapSet) -> None:
    budget = 60
    env = make_env(maps, budget_steps=budget)
    calls = record_advances(env)
    _, outputs = run_episode(env, seed=1)
    decision_steps = torch.stack([o["decision_steps"].reshape(-1) for o in outputs])
    episode_steps = torch.stack([o["episode_steps"].reshape(-1) for o in outputs])
    assert (decision_steps.min(1).values < decision_steps.max(1).values).any()
    assert torch.all(episode_steps <= budget)
    assert torch.equal(decision_steps.sum(0), torch.full((len(START_MAPS),), budget))
    assert torch.equal(episode_steps, decision_steps.cumsum(0))
    assert outputs[-1]["truncated"].all()
    for b, (start_map, start_seed) in enumerate(zip(START_MAPS, START_SEEDS, strict=True)):
        steps = [(a[b], out) for a, rows, out in calls if b in rows.tolist()]
        assert len(steps) == budget
        alone = GridExplorerEnv(maps, batch_size=1, params=PARAMS, seed=0)
        start = {"start_map": [[start_map]], "start_seed": [[start_seed]]}
        alone.reset(TensorDict({k: torch.tensor(v) for k, v in start.items()}, batch_size=[1]))
        for action, out in steps:
            single = alone.step(TensorDict({"action": action.reshape(1)}, batch_size=[1]))
            assert torch.equal(single["next", "coverage"][0], out["coverage"][b])
            assert torch.equal(single["next", "pose"][0], out["pose"][b])


def test_always_choosing_candidate_0_moves_as_nearest_frontier_does(maps: MapSet) -> None:
    budget = 80
    env = make_env(maps, budget_steps=budget)
    calls = record_advances(env)
    env.request_starts(torch.tensor(START_MAPS), torch.tensor(START_SEEDS))
    td = env.reset()
    while not td["done"].all():
        assert torch.all(td["goal_features"][:, 0, NEAREST_POSE] == 1)
        td = step_mdp(env.step(td.set("action", torch.zeros(len(START_MAPS), dtype=torch.int64))))
    base = GridExplorerEnv(maps, batch_size=len(START_MAPS), params=PARAMS, seed=5)
    planner = NearestFrontierPlanner(PARAMS)
    base.request_starts(torch.tensor(START_MAPS), torch.tensor(START_SEEDS))
    planned = base.reset()
    actions = []
    for _ in range(budget):
        planned = planner(planned)
        actions.append(planned["action"].clone())
        planned = step_mdp(base.step(planned))
    for b in range(len(START_MAPS)):
        driven = [int(a[b]) for a, rows, _ in calls if b in rows.tolist()]
        assert driven == [int(a[b]) for a in actions]


@pytest.mark.parametrize("gamma", [0.9, 1.0])
def test_the_reward_is_the_discounted_newly_known_area(maps: MapSet, gamma: float) -> None:
    env = make_env(maps, budget_steps=40, gamma=gamma)
    calls = record_advances(env)
    first, outputs = run_episode(env, seed=2)
    call = 0
    known = known_cells(first["belief"])
    for out in outputs:
        expected = torch.zeros(3, dtype=torch.float64)
        for j in range(int(out["decision_steps"].max())):
            _, rows, step = calls[call]
            call += 1
            weight = torch.tensor([gamma**j]).to(torch.float64)
            expected[rows] += weight * step["reward"].reshape(-1)[rows].to(torch.float64)
        reward = out["reward"].reshape(-1).to(torch.float64)
        torch.testing.assert_close(reward, expected, rtol=1e-6, atol=1e-6)
        if gamma == 1.0:  # the newly known area of the decision
            newly_known = (known_cells(out["belief"]) - known).to(torch.float64)
            torch.testing.assert_close(reward, newly_known * PARAMS.cell_area_m2, rtol=0, atol=1e-4)
        known = known_cells(out["belief"])
    assert call == len(calls)


def test_the_driver_never_reads_the_true_map(maps: MapSet) -> None:
    env_a = make_env(maps, budget_steps=40)
    _, outputs_a = run_episode(env_a, seed=3)
    # cells still unknown at the end, far from every known cell: no laser or move reached them
    known = (outputs_a[-1]["belief"] != UNKNOWN).to(torch.float32)[:, None]
    near = torch.nn.functional.max_pool2d(known, 2 * 40 + 1, stride=1, padding=40)[:, 0] > 0
    env_b = make_env(maps, budget_steps=40)
    base = env_b.base
    original_reset = base._reset

    def reset_and_rewrite(tensordict=None, **kwargs):
        out = original_reset(tensordict, **kwargs)
        world = base.world()  # a view of the env's true map
        world[~near] = torch.where(world[~near] == FREE, OCCUPIED, FREE).to(torch.uint8)
        return out

    base._reset = reset_and_rewrite
    _, outputs_b = run_episode(env_b, seed=3)
    assert (~near).any() and len(outputs_a) == len(outputs_b)
    for a, b in zip(outputs_a, outputs_b, strict=True):
        for key in ("goal_features", "goal_mask", "reward", "decision_steps", "belief", "pose"):
            assert torch.equal(a[key], b[key]), key


def test_rows_split_among_threads_decide_and_move_alike(request, maps: MapSet) -> None:
    _, one_thread = run_episode(make_env(maps, budget_steps=40), seed=5)
    request.getfixturevalue("rows_in_threads")
    _, split = run_episode(make_env(maps, budget_steps=40), seed=5)
    assert len(one_thread) == len(split)
    for a, b in zip(one_thread, split, strict=True):
        for key in ("goal_features", "goal_mask", "reward", "decision_steps", "pose"):
            assert torch.equal(a[key], b[key]), key


# ----------------------------------------------------------------------------- TorchRL
@pytest.mark.parametrize("batch", [1, 3])
@pytest.mark.parametrize("map_image", [None, 16])
def test_check_env_specs_passes(maps: MapSet, batch: int, map_image: int | None) -> None:
    base = GridExplorerEnv(maps, batch_size=batch, params=PARAMS, seed=0)
    image = None if map_image is None else GlobalMapTransform(encoding="layers", size=map_image)
    env = GoalExplorerEnv(base, GoalEnvSettings(budget_steps=30), map_image=image)
    check_env_specs(env)
    if image is not None:
        assert env.reset()["global_map"].shape == (batch, len(LAYERS), map_image, map_image)


def test_a_partial_reset_restarts_only_the_flagged_rows(maps: MapSet) -> None:
    env = make_env(maps, budget_steps=50)
    generator = torch.Generator().manual_seed(4)
    td = env.reset()
    for _ in range(3):
        td = step_mdp(env.step(td.set("action", random_choice(td, generator))))
    flagged = torch.tensor([[False], [True], [False]])
    out = env.reset(td.clone().set("_reset", flagged))
    assert out["episode_steps"].reshape(-1).tolist()[1] == 0
    for b in (0, 2):
        for key in ("goal_features", "goal_mask", "belief", "pose", "episode_steps"):
            assert torch.equal(out[key][b], td[key][b]), key
    assert out["episode_steps"][0] > 0 and not out["done"].any()


def test_a_collector_runs_a_random_masked_policy(maps: MapSet) -> None:
    def sample(mask: torch.Tensor) -> torch.Tensor:
        return MaskedCategorical(logits=torch.zeros(mask.shape), mask=mask).sample()

    policy = TensorDictModule(sample, in_keys=["action_mask"], out_keys=["action"])
    env = make_env(maps, budget_steps=30)
    collector = Collector(
        env,
        policy,
        frames_per_batch=3 * 8,
        total_frames=3 * 16,
        auto_register_policy_transforms=False,
    )
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    for batch in batches:
        picked = batch["action_mask"].gather(-1, batch["action"][..., None])
        assert picked.all()
        assert torch.all(batch["next", "decision_steps"] >= 1)
        assert torch.all(batch["next", "episode_steps"] <= 30)
    assert torch.cat([b["next", "done"] for b in batches]).any()  # episodes ended and restarted


def test_settings_refuse_impossible_values() -> None:
    for name, value in (("gamma", 1.5), ("budget_steps", 0), ("max_candidates", 0)):
        with pytest.raises(ValueError, match=name):
            GoalEnvSettings(**{name: value})
    with pytest.raises(ValueError, match="max_candidates"):
        GoalDriverSettings(max_candidates=128)
    with pytest.raises(RuntimeError, match="candidates"):
        GoalDriver(PARAMS).choose(torch.zeros(1, dtype=torch.int64))
