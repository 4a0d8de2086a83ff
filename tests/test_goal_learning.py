"""The goal-level learner: its policy of env steps makes the goal env's decisions, a saved
policy loads back and is evaluated as any policy, and the TD target discounts gamma^k."""

import csv
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from explore.agents.goal_policy import (
    GoalPolicy,
    is_goal_policy,
    load_goal_policy,
    save_goal_policy,
)
from explore.agents.goal_qnet import GoalQNetSettings, GoalQNetwork
from explore.baselines.goal_driver import GoalDriverSettings
from explore.baselines.goal_rows import FEATURES
from explore.baselines.motion_planners import (
    NearestFrontierPlanner,
    PredictedNearestFrontierSettings,
)
from explore.config import goal_train_config_problems
from explore.contract import (
    FOLLOW_PLANNER_KEY,
    GLOBAL_MAP_KEY,
    GOAL_FEATURES_KEY,
    GOAL_MASK_KEY,
)
from explore.envs import GoalEnvSettings, GoalExplorerEnv, GridExplorerEnv
from explore.evaluation.lineup import lineup_problems
from explore.evaluation.protocol import run_episodes
from explore.maps import procedural_mapset
from explore.prediction.free_prior import decision_free_prior, with_predicted_prior
from explore.sim.params import SimParams
from explore.training.goal import make_goal_learner, train_goal
from explore.transforms.global_map import LAYERS

PARAMS = SimParams(coverage_threshold=None)
K = 8


class Nearest(TensorDictModuleBase):
    """Always the first candidate (the nearest along the robot's path)."""

    in_keys = [GOAL_MASK_KEY]
    out_keys = ["action"]

    def forward(self, tensordict):
        tensordict.set("action", torch.zeros(tensordict.batch_size[0], dtype=torch.int64))
        return tensordict


def test_the_policy_of_env_steps_makes_the_goal_envs_decisions():
    maps = procedural_mapset(3, seed=5)
    base = GridExplorerEnv(maps, batch_size=3, params=PARAMS, seed=0)
    env = GoalExplorerEnv(base, GoalEnvSettings(max_candidates=K, gamma=1.0))
    env.request_starts(torch.arange(3), torch.zeros(3, dtype=torch.int64))  # as run_episodes
    td = env.reset()
    decisions = 0
    while not td["done"].all():
        td["action"] = torch.zeros(3, dtype=torch.int64)
        td = env.step(td)["next"]
        decisions += int((td["decision_steps"] > 0).sum())
    goal_coverage = td["coverage"].reshape(-1)
    policy = GoalPolicy(Nearest(), PARAMS, GoalDriverSettings(max_candidates=K))
    base = GridExplorerEnv(maps, batch_size=3, params=PARAMS, seed=0)
    curves = run_episodes(policy, base, torch.arange(3), 0, 200)
    assert torch.equal(curves.coverage[:, -1], goal_coverage)
    assert policy.decisions.sum() == decisions
    assert policy.departures.sum() == 0  # always the nearest viewing pose's cluster
    assert policy.decisions[0] > 0  # the first 25 steps decide


class FollowsPlanner(Nearest):
    """Always the first candidate, saying so (``follow_planner``); records the candidates
    listed."""

    def __init__(self):
        super().__init__()
        self.listed = []

    def forward(self, tensordict):
        self.listed.append(tensordict.get(GOAL_MASK_KEY).sum(1))
        tensordict.set(FOLLOW_PLANNER_KEY, torch.ones(tensordict.batch_size[0], dtype=torch.bool))
        return super().forward(tensordict)


def test_a_chooser_that_follows_the_planner_lists_only_its_cluster_and_moves_the_same():
    maps = procedural_mapset(3, seed=5)
    coverage = []
    for chooser in (Nearest(), FollowsPlanner()):
        policy = GoalPolicy(chooser, PARAMS, GoalDriverSettings(max_candidates=K))
        base = GridExplorerEnv(maps, batch_size=3, params=PARAMS, seed=0)
        coverage.append(run_episodes(policy, base, torch.arange(3), 0, 120).coverage)
    assert torch.equal(coverage[0], coverage[1])
    listed = torch.cat(chooser.listed[1:])  # after its first decision, only the planner's
    assert (listed <= 1).all() and (listed == 1).any()


def test_with_the_predictors_prior_candidate_0_moves_as_predicted_nearest_frontier():
    maps = procedural_mapset(3, seed=5)
    settings = GoalDriverSettings(max_candidates=K, reads_free_prior=True, min_expected_gain_m2=1.0)
    policy = GoalPolicy(Nearest(), PARAMS, settings, free_prior=decision_free_prior(settings))
    planner = with_predicted_prior(
        NearestFrontierPlanner(PARAMS, PredictedNearestFrontierSettings(prior_every_k_steps=1))
    )
    coverage = [
        run_episodes(chooser, GridExplorerEnv(maps, 3, PARAMS, seed=0), torch.arange(3), 0, 120)
        for chooser in (policy, planner)
    ]
    assert torch.equal(coverage[0].coverage, coverage[1].coverage)
    without = GoalPolicy(Nearest(), PARAMS, GoalDriverSettings(max_candidates=K))
    alone = run_episodes(without, GridExplorerEnv(maps, 3, PARAMS, seed=0), torch.arange(3), 0, 120)
    assert not torch.equal(alone.coverage, coverage[0].coverage)  # the prior changes the moves


def test_a_saved_goal_policy_loads_back_and_is_evaluated_as_any_policy(tmp_path):
    torch.manual_seed(0)
    net = GoalQNetwork(len(FEATURES), GoalQNetSettings(hidden=16))
    config = {"goal": {"max_candidates": K}}
    path = tmp_path / "goal.pt"
    save_goal_policy(path, net, config, {"decisions": 0})
    assert is_goal_policy(path) and lineup_problems([str(path)]) == []
    loaded = load_goal_policy(path, PARAMS)
    features, mask = torch.rand(4, K, len(FEATURES)), torch.rand(4, K) > 0.3
    mask[:, 0] = True
    inputs = TensorDict(
        {GOAL_FEATURES_KEY: features, GOAL_MASK_KEY: mask, "action_mask": mask}, batch_size=[4]
    )
    chosen = loaded.chooser(inputs)["action"]
    expected = net(features, mask).masked_fill(~mask, -torch.inf).argmax(1)
    assert torch.equal(chosen, expected)
    maps = procedural_mapset(2, seed=1)
    curves = run_episodes(loaded, GridExplorerEnv(maps, 2, PARAMS, seed=0), torch.arange(2), 0, 30)
    assert curves.coverage.shape == (2, 31) and bool((curves.collisions == 0).all())


def test_a_file_that_is_not_a_goal_policy_or_does_not_fit_is_refused(tmp_path):
    path = tmp_path / "other.pt"
    torch.save({"kind": "something else"}, path)
    assert not is_goal_policy(path)
    with pytest.raises(ValueError, match="not a goal policy"):
        load_goal_policy(path, PARAMS)
    save_goal_policy(path, GoalQNetwork(len(FEATURES) - 1), {"goal": {}}, {})
    with pytest.raises(ValueError, match="goal features"):
        load_goal_policy(path, PARAMS)
    save_goal_policy(path, GoalQNetwork(len(FEATURES)), {"goal": {}}, {})
    saved = torch.load(path)
    saved["model"] = {"hidden": 128, "context_channels": 0}  # an older version's settings
    torch.save(saved, path)
    with pytest.raises(ValueError, match="network settings"):
        load_goal_policy(path, PARAMS)


def test_a_network_that_reads_the_map_image_scores_by_it_and_refuses_to_go_without():
    torch.manual_seed(0)
    net = GoalQNetwork(len(FEATURES), GoalQNetSettings(hidden=16, context_size=16))
    features, mask = torch.rand(2, K, len(FEATURES)), torch.ones(2, K, dtype=torch.bool)
    image = torch.randint(0, 3, (2, len(LAYERS), 16, 16), dtype=torch.uint8)
    values = net(features, mask, image)
    assert not torch.allclose(values, net(features, mask, torch.zeros_like(image)))
    order = torch.randperm(K)  # the candidates are still scored alike in any order
    assert torch.allclose(net(features[:, order], mask, image), values[:, order])
    with pytest.raises(ValueError, match="pass global_map"):
        net(features, mask)


class Recorder(TensorDictModuleBase):
    """A chooser that records the map image and the values of the chooser it wraps."""

    def __init__(self, chooser):
        super().__init__()
        self.chooser, self.seen = chooser, []
        self.in_keys, self.out_keys = chooser.in_keys, ["action"]

    def forward(self, tensordict):
        out = self.chooser(tensordict)
        self.seen.append(out.select(GLOBAL_MAP_KEY, "action_value", "action").clone())
        return out


def test_training_with_the_map_image_and_the_prior_saves_a_policy_that_reads_both(tmp_path):
    cfg = short_run(
        "total_decisions=64",
        "init_random_decisions=16",
        "buffer.batch_size=8",
        "checkpoint_every=64",
        "model.context_size=16",
        "goal.reads_free_prior=true",
        "goal.min_expected_gain_m2=1.0",
    )
    figures = train_goal(cfg, tmp_path)  # the loss reads the stored images: it fails without
    assert figures["updates"] == 4 * (1 + (64 - 16) // 16)
    policy = load_goal_policy(tmp_path / "checkpoints" / "last.pt", PARAMS)
    assert policy.free_prior is not None
    policy.chooser = recorder = Recorder(policy.chooser)
    maps = procedural_mapset(2, seed=1)
    run_episodes(policy, GridExplorerEnv(maps, 2, PARAMS, seed=0), torch.arange(2), 0, 60)
    first, last = recorder.seen[0], recorder.seen[-1]
    assert first[GLOBAL_MAP_KEY].shape == (2, len(LAYERS), 16, 16)
    free = LAYERS.index("free")
    assert (last[GLOBAL_MAP_KEY][:, free].sum() > first[GLOBAL_MAP_KEY][:, free].sum()).item()
    assert (first[GLOBAL_MAP_KEY][:, LAYERS.index("robot")].amax((1, 2)) == 2).all()


def test_the_td_target_discounts_the_next_value_by_gamma_to_the_decisions_steps():
    configs = Path(__file__).resolve().parents[1] / "configs"
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name="train_goal", overrides=["num_envs=2", "env.num_maps=2"])
    maps = procedural_mapset(2, seed=0)
    env = GoalExplorerEnv(GridExplorerEnv(maps, 2, PARAMS, seed=0), GoalEnvSettings())
    loss = make_goal_learner(cfg, env).loss
    bias = 2.0  # the target network's value of every goal: its last bias only
    for key, value in loss.target_value_network_params.flatten_keys(".").items():
        if not key.endswith("scale"):
            value.data.fill_(bias if key.endswith("head.2.bias") else 0.0)
    batch = 3
    features, mask = torch.rand(batch, K, len(FEATURES)), torch.ones(batch, K, dtype=torch.bool)
    steps = torch.tensor([[1], [4], [9]])
    td = TensorDict(
        {
            GOAL_FEATURES_KEY: features,
            GOAL_MASK_KEY: mask,
            "action_mask": mask,
            "action": torch.zeros(batch, dtype=torch.int64),
            "next": {
                GOAL_FEATURES_KEY: features,
                GOAL_MASK_KEY: mask,
                "action_mask": mask,
                "reward": torch.ones(batch, 1),
                "done": torch.zeros(batch, 1, dtype=torch.bool),
                "terminated": torch.zeros(batch, 1, dtype=torch.bool),
                "decision_steps": steps,
            },
        },
        batch_size=[batch],
    )
    target = loss.value_estimator.value_estimate(td, target_params=loss.target_value_network_params)
    expected = 1.0 + cfg.gamma ** steps.to(torch.float32) * bias
    assert torch.allclose(target.reshape(-1), expected.reshape(-1))


def short_run(*overrides: str):
    """``configs/train_goal.yaml`` for a run of a few batches on 4 procedural rows."""
    configs = Path(__file__).resolve().parents[1] / "configs"
    small = ["num_envs=4", "env.num_maps=4", "decisions_per_batch=16"]
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        return compose(config_name="train_goal", overrides=[*small, *overrides])


def test_a_short_training_run_writes_its_policies_and_its_log(tmp_path):
    cfg = short_run(
        "total_decisions=96",
        "init_random_decisions=32",
        "checkpoint_every=48",
        "buffer.batch_size=16",
    )
    figures = train_goal(cfg, tmp_path)
    # learning from the batch that brings the buffer to init_random_decisions on
    assert figures["decisions"] == 96 and figures["updates"] == 4 * (1 + (96 - 32) // 16)
    names = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert names == ["decisions_48.pt", "decisions_96.pt", "last.pt"]
    assert all(is_goal_policy(tmp_path / "checkpoints" / n) for n in names)
    with open(tmp_path / "train_log.csv", newline="") as log:
        rows = list(csv.DictReader(log))
    assert len(rows) == 96 // 16
    assert rows[0]["q_taken"] == "" and rows[-1]["q_taken"] != ""  # once learning
    assert rows[-1]["demo_margin_loss"] == ""  # no oracle


def test_two_runs_with_the_same_seed_learn_the_same_network(tmp_path):
    cfg = short_run("total_decisions=64", "init_random_decisions=16", "buffer.batch_size=8")
    nets = []
    for run in ("a", "b"):
        train_goal(cfg, tmp_path / run)
        nets.append(torch.load(tmp_path / run / "checkpoints" / "last.pt")["state_dict"])
    assert all(torch.equal(nets[0][key], nets[1][key]) for key in nets[0])


def test_learning_from_the_oracle_with_n_step_returns_logs_its_margin_loss(tmp_path):
    cfg = short_run(
        "total_decisions=64",
        "init_random_decisions=16",
        "buffer.batch_size=8",
        "demo_weight=1.0",
        "demo_decisions=32",
        "n_step=3",
    )
    assert goal_train_config_problems(cfg) == []
    figures = train_goal(cfg, tmp_path)
    assert figures["decisions"] == 64 and figures["demo_margin_loss"] >= 0


def test_an_impossible_goal_training_setting_is_refused_by_its_name():
    configs = Path(__file__).resolve().parents[1] / "configs"
    overrides = [
        "lr=-1.0",
        "goal.max_candidates=0",
        "buffer.capacity=8",
        "total_decisions=4",
        "demo_decisions=10",
        "model.context_size=4",
    ]
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name="train_goal", overrides=overrides)
    problems = "\n".join(goal_train_config_problems(cfg))
    names = ("lr=-1.0", "max_candidates", "buffer.capacity=8", "total_decisions=4", "demo_")
    for name in (*names, "context_size"):
        assert name in problems
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name="train_goal")
    assert goal_train_config_problems(cfg) == []
