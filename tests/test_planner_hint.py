"""PlannerHintTransform: following its hint is frontier exploration; the margin loss on it."""

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from explore.agents.dqn import demo_margin_loss, make_q_actor
from explore.baselines import NearestFrontierPolicy
from explore.config import ConfigError, TrainConfig, validate_train_config
from explore.contract import PLANNER_ACTION_KEY
from explore.envs import GridExplorerEnv
from explore.evaluation.protocol import run_episodes
from explore.maps.procedural import procedural_mapset
from explore.pipeline import make_env
from explore.sim.params import SimParams
from explore.transforms import PlannerHintTransform

ROOT = Path(__file__).resolve().parents[1]
PARAMS = SimParams()
MAPS = procedural_mapset(4, seed=3)


def follow_the_hint() -> TensorDictModule:
    return TensorDictModule(lambda hint: hint.clone(), ["planner_action"], ["action"])


def test_following_the_hint_is_nearest_frontier_exploration():
    index = torch.arange(len(MAPS))
    hinted = TransformedEnv(
        GridExplorerEnv(MAPS, batch_size=len(MAPS), seed=1),
        PlannerHintTransform(PARAMS, NearestFrontierPolicy(PARAMS)),
    )
    followed = run_episodes(follow_the_hint(), hinted, index, start_seed=0, steps=60)
    bare = GridExplorerEnv(MAPS, batch_size=len(MAPS), seed=1)
    planned = run_episodes(NearestFrontierPolicy(PARAMS), bare, index, start_seed=0, steps=60)
    assert torch.equal(followed.coverage, planned.coverage)
    assert (followed.coverage[:, -1] > followed.coverage[:, 0]).all()


def test_image_shows_the_action_and_specs_hold():
    env = TransformedEnv(
        GridExplorerEnv(MAPS, batch_size=2, seed=0),
        PlannerHintTransform(PARAMS, NearestFrontierPolicy(PARAMS)),
    )
    check_env_specs(env)
    td = env.rollout(5, follow_the_hint())
    image = td["next", "planner_hint"]
    assert image.shape == (2, 5, 1, PARAMS.crop_cells, PARAMS.crop_cells)
    expected = (td["next", "planner_action"] + 1).to(torch.uint8)[..., None, None, None]
    assert torch.equal(image, expected.expand_as(image))


def test_a_partial_reset_forgets_only_the_reset_rows_goals():
    transform = PlannerHintTransform(PARAMS, NearestFrontierPolicy(PARAMS))
    env = TransformedEnv(GridExplorerEnv(MAPS, batch_size=2, seed=0), transform)
    td = env.reset()
    for _ in range(10):
        td = env.step(follow_the_hint()(td))["next"]
    goals = transform.planner._goal.clone()
    assert (goals >= 0).all()
    td["_reset"] = torch.tensor([[True], [False]])
    out = env.reset(td)
    # row 0 starts afresh: its hint is a new planner's; row 1 kept its goal
    fresh = NearestFrontierPolicy(PARAMS)
    action = fresh(out[:1].select("belief", "pose").clone())["action"]
    assert out["planner_action"][0] == action[0]
    assert transform.planner._goal[0] == fresh._goal[0]
    assert transform.planner._goal[1] == goals[1]


def test_margin_loss_is_dqfd_large_margin_term():
    cfg = OmegaConf.structured(TrainConfig)  # the schema's defaults
    cfg.env.num_envs = 2
    env = make_env(cfg.env, MAPS)
    actor = make_q_actor(cfg.model, env)
    values = actor(TensorDict({"observation": env.reset()["observation"]}, [2]))["action_value"]
    fixed = values.detach()
    demo = fixed.argmin(1)  # the worst action: it loses by the gap plus the margin
    got = demo_margin_loss(values, demo, margin=0.8)
    want = (fixed.amax(1) + 0.8 - fixed.min(1).values).mean()
    assert got.item() == pytest.approx(want.item(), rel=1e-5)
    best = fixed.argmax(1)  # the best action wins unless another is within the margin
    gap = fixed.amax(1) - fixed.topk(2, dim=1).values[:, 1]
    got = demo_margin_loss(values, best, margin=0.8)
    assert got.item() == pytest.approx((0.8 - gap).clamp(min=0).mean().item(), rel=1e-5)
    got.backward()
    assert any(p.grad is not None for p in actor.parameters())
    masked = fixed.clone()
    masked[0, 1] = torch.finfo(masked.dtype).min  # row 0's demonstrated action is masked
    assert demo_margin_loss(masked, torch.tensor([1, 1]), 0.8) == pytest.approx(
        demo_margin_loss(masked[1:], torch.tensor([1]), 0.8).item() / 2, rel=1e-5
    )


def test_margin_loss_without_the_hint_is_a_config_error():
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["loss.demo_weight=1.0"])
    with pytest.raises(ConfigError, match="needs env.planner_hint.enabled"):
        validate_train_config(cfg)


@pytest.mark.parametrize("planner", ["nearest_frontier", "info_gain_frontier", "explore_lite"])
def test_the_hint_can_come_from_a_planner_over_real_moves(planner):
    cfg = OmegaConf.structured(TrainConfig)
    cfg.env.num_envs, cfg.env.planner_hint.enabled = 2, True
    cfg.env.planner_hint.planner = planner
    env = make_env(cfg.env, procedural_mapset(2, seed=0))
    check_env_specs(env)
    rollout = env.rollout(5)
    assert rollout[PLANNER_ACTION_KEY].shape == (2, 5)
    hint = rollout["observation"][:, :, -1]  # the last channel: the planner's action + 1
    assert torch.equal(
        hint, (rollout[PLANNER_ACTION_KEY] + 1)[..., None, None].expand_as(hint).to(hint.dtype)
    )
