"""GlobalMapTransform and APFRewardTransform: outputs, maths, and TorchRL conformance."""

import doctest
import importlib
import math
import pickle
from functools import partial

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from test_env import random_actions
from torch import nn
from torchrl.data import Bounded, Categorical, Composite, LazyTensorStorage, ReplayBuffer, Unbounded
from torchrl.envs import Compose, EnvBase, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from explore.baselines import NearestFrontierPolicy
from explore.config import TrainConfig
from explore.contract import FREE, OCCUPIED, UNKNOWN
from explore.envs import GridExplorerEnv
from explore.maps.procedural import procedural_mapset
from explore.pipeline import make_env as make_training_env
from explore.sim import word_window
from explore.sim.frontier import update_radius_for
from explore.sim.params import SimParams
from explore.sim.word_window import WordWindowCache
from explore.transforms import (
    LAYERS,
    APFRewardTransform,
    APFSettings,
    EnvParts,
    FrontierFieldSettings,
    FrontierFieldTransform,
    GlobalMapSettings,
    GlobalMapTransform,
    PlannerHintSettings,
    PlannerHintTransform,
    RewardTermsSum,
)
from explore.transforms import TRANSFORMS as TRANSFORMS_REGISTRY
from explore.transforms.global_map import GLOBAL_FRONTIER, GLOBAL_HEADING, GLOBAL_ROBOT

RADIUS = update_radius_for(SimParams())
MAPS = procedural_mapset(3, seed=11)


def make_env(batch: int = 2, seed: int = 0) -> GridExplorerEnv:
    return GridExplorerEnv(MAPS, batch_size=batch, seed=seed)


def make_transform(name: str, stateful: bool = True):
    radius = RADIUS if stateful else None
    if name == "global_map":
        return GlobalMapTransform(update_radius_cells=radius)
    if name == "global_map_layers":
        return GlobalMapTransform(encoding="layers", update_radius_cells=radius)
    if name == "frontier_field":
        return FrontierFieldTransform(SimParams(), update_radius_cells=radius)
    if name == "planner_hint":
        return PlannerHintTransform(SimParams(), NearestFrontierPolicy(SimParams()))
    return APFRewardTransform(update_radius_cells=radius)


TRANSFORMS = ["global_map", "global_map_layers", "frontier_field", "planner_hint", "apf"]


def make_transformed(name: str, batch: int = 2) -> TransformedEnv:
    return TransformedEnv(make_env(batch), make_transform(name))


def pose(row: float, col: float, heading: float = 0.0) -> torch.Tensor:
    return torch.tensor([[row, col, heading]], dtype=torch.float32)


# ------------------------------------------------------------------ global map outputs
def test_one_cell_wall_and_frontier_survive_downsampling():
    belief = torch.full((1, 128, 128), FREE, dtype=torch.uint8)
    belief[0, 37, 90] = OCCUPIED  # a one-cell wall
    belief[0, 100, 13] = UNKNOWN  # its FREE neighbours are frontier cells
    td = TensorDict(belief=belief, pose=pose(4.0, 4.0), batch_size=[1])
    single = GlobalMapTransform(size=16)(td.clone())["global_map"][0, 0]  # 8 cells per pixel
    assert single[37 // 8, 90 // 8] == OCCUPIED
    assert single[100 // 8, 13 // 8] == GLOBAL_FRONTIER
    layers = GlobalMapTransform(size=16, encoding="layers")(td.clone())["global_map"][0]
    assert layers[LAYERS.index("obstacle"), 37 // 8, 90 // 8] == 1
    assert layers[LAYERS.index("obstacle")].sum() == 1
    assert layers[LAYERS.index("frontier"), 100 // 8, 13 // 8] == 1
    assert layers[LAYERS.index("free")].all()


def test_aspect_ratio_is_kept_by_padding():
    belief = torch.full((1, 40, 80), OCCUPIED, dtype=torch.uint8)
    td = TensorDict(belief=belief, pose=pose(20.0, 40.0), batch_size=[1])
    image = GlobalMapTransform(size=16, encoding="layers")(td)["global_map"][0]
    obstacle = image[LAYERS.index("obstacle")]
    # 5 cells per pixel on an 80 x 80 canvas: the 40 map rows fill pixel rows 4..11, centred
    assert obstacle[4:12].all()
    assert not obstacle[:4].any() and not obstacle[12:].any()


@pytest.mark.parametrize(
    "heading, step", [(0.0, (0, 1)), (math.pi / 2, (-1, 0)), (math.pi, (0, -1))]
)
def test_robot_pose_drawn_at_the_right_place(heading, step):
    belief = torch.full((1, 64, 64), FREE, dtype=torch.uint8)
    td = TensorDict(belief=belief, pose=pose(21.3, 42.9, heading), batch_size=[1])
    single = GlobalMapTransform(size=16)(td.clone())["global_map"][0, 0]  # 4 cells per pixel
    centre = (21 // 4, 42 // 4)
    ahead = (centre[0] + step[0], centre[1] + step[1])
    assert single[centre] == GLOBAL_ROBOT and single[ahead] == GLOBAL_HEADING
    assert ((single == GLOBAL_ROBOT).sum(), (single == GLOBAL_HEADING).sum()) == (1, 1)
    robot = GlobalMapTransform(size=16, encoding="layers")(td.clone())["global_map"][0, 2]
    assert robot[centre] == 2 and robot[ahead] == 1 and robot.sum() == 3


@pytest.mark.parametrize("encoding", ["single", "layers"])
def test_incremental_global_map_equals_full_rendering_after_env_steps(encoding):
    stateful = GlobalMapTransform(encoding=encoding, update_radius_cells=RADIUS)
    env = TransformedEnv(make_env(3), stateful)
    stateless = GlobalMapTransform(encoding=encoding)
    td = env.rollout(40, break_when_any_done=False)
    expected = stateless(td["next"].exclude("global_map"))["global_map"]
    assert torch.equal(td["next", "global_map"], expected)


# ------------------------------------------------------------------------- APF maths
def numpy_energy(point, goal, belief, theta, beta, xi, cell_m, radius_m):
    rows, cols = np.nonzero(belief == OCCUPIED)
    d_obstacle2 = ((rows + 0.5 - point[0]) ** 2 + (cols + 0.5 - point[1]) ** 2).min() * cell_m**2
    d_obstacle2 = min(d_obstacle2, radius_m**2)
    d_goal2 = ((point[0] - goal[0]) ** 2 + (point[1] - goal[1]) ** 2) * cell_m**2
    return theta * d_goal2 + beta / (d_obstacle2 + xi)  # eqs 6-7


def hand_made_transition(action: int = 0) -> TensorDict:
    belief = torch.full((1, 48, 48), FREE, dtype=torch.uint8)
    belief[0, :, 40:] = UNKNOWN  # frontier: column 39, rows 0..47 -> centre (24, 39.5)
    belief[0, 30, 5:30] = OCCUPIED  # a wall below the robot
    td = TensorDict(
        belief=belief,
        pose=pose(24.5, 10.5, 0.0),
        action=torch.tensor([action]),
        reward=torch.tensor([[0.25]]),
        batch_size=[1],
    )
    return td


def test_apf_matches_direct_numpy_evaluation_of_eqs_6_to_9():
    theta, beta, xi, lam, cell_m, radius_m = 0.3, 0.5, 0.05, 2.0, 0.0625, 1.0
    params = SimParams()
    transform = APFRewardTransform(
        theta=theta, beta=beta, xi=xi, lambda_=lam, cell_size_m=cell_m, sim_params=params
    )
    belief = hand_made_transition()["belief"][0].numpy()
    goal = (24.0, 39.5)
    start = (24.5, 10.5)
    step = params.forward_cells
    candidates = [(start[0], start[1] + step), start, start]  # forward (heading 0), left, right
    args = (goal, belief, theta, beta, xi, cell_m, radius_m)
    delta = np.array([numpy_energy(start, *args) - numpy_energy(c, *args) for c in candidates])
    probs = np.exp(delta) / np.exp(delta).sum()  # eq 9
    total = RewardTermsSum(transform.reward_terms)
    for action in range(3):
        out = transform(hand_made_transition(action))
        r_e = out["apf_reward"].item()
        assert r_e == pytest.approx(probs[action], rel=1e-4)
        assert out["reward"].item() == 0.25  # the term alone; the sum adds it
        assert total(out)["reward"].item() == pytest.approx(0.25 + lam * probs[action], rel=1e-4)


def test_lambda_zero_leaves_reward_unchanged():
    transform = APFRewardTransform(lambda_=0.0)
    out = RewardTermsSum(transform.reward_terms)(transform(hand_made_transition()))
    assert out["reward"].item() == 0.25
    assert out["apf_reward"].item() > 0


def test_shaping_is_a_softmax_over_actions():
    transform = APFRewardTransform()
    values = [transform(hand_made_transition(a))["apf_reward"].item() for a in range(3)]
    assert sum(values) == pytest.approx(1.0, rel=1e-5)
    assert values[0] > values[1] == pytest.approx(values[2])  # forward approaches the frontier


def test_no_frontier_gives_zero_shaping():
    td = hand_made_transition()
    td["belief"][td["belief"] == UNKNOWN] = OCCUPIED
    out = APFRewardTransform()(td)
    assert out["apf_reward"].item() == 0.0
    assert out["reward"].item() == 0.25


def test_custom_candidate_poses_are_used():
    def backwards(pose_: torch.Tensor) -> torch.Tensor:
        return torch.stack([pose_ - torch.tensor([0.0, 8.0, 0.0])] * 3, dim=-2)

    out = APFRewardTransform(candidate_poses_fn=backwards)(hand_made_transition())
    assert out["apf_reward"].item() == pytest.approx(1 / 3)


def test_incremental_apf_equals_stateless_after_env_steps():
    env = TransformedEnv(make_env(3), APFRewardTransform(update_radius_cells=RADIUS))
    td = env.rollout(40, break_when_any_done=False)
    stateless = APFRewardTransform()
    expected = stateless(td.exclude("apf_reward", ("next", "apf_reward")))
    torch.testing.assert_close(td["next", "apf_reward"], expected["apf_reward"])
    assert (td["next", "apf_reward"] > 0).any()


# ---------------------------------------------------------- declaration and state
@pytest.mark.parametrize("module", ["global_map", "frontier_field", "planner_hint", "apf"])
def test_docstring_examples_run(module):
    result = doctest.testmod(importlib.import_module(f"explore.transforms.{module}"))
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize(
    "name, buffers",
    [
        ("global_map", ["_pooled"]),
        (
            "frontier_field",
            ["_frontier_blocks", "_traversable_blocks", "_last_distance", "_last_robot_distance"],
        ),
        ("apf", ["_delta", "_found", "_tracker.stats"]),
    ],
)
def test_row_state_lives_in_registered_buffers(name, buffers):
    transform = make_transform(name)
    assert not transform.state_dict()  # nothing before the first reset
    TransformedEnv(make_env(2), transform).rollout(3)
    state = transform.state_dict()
    assert set(buffers) <= set(state)
    assert all(state[key].shape[0] == 2 for key in buffers)  # one row per env


def test_a_shared_word_window_cache_computes_once_and_changes_nothing(monkeypatch):
    calls = []
    compute = word_window._word_window

    def counted(*args):
        calls.append(args)
        return compute(*args)

    monkeypatch.setattr(word_window, "_word_window", counted)

    def rollout(cache):
        transforms = Compose(
            GlobalMapTransform(update_radius_cells=RADIUS, word_windows=cache),
            APFRewardTransform(update_radius_cells=RADIUS, word_windows=cache),
        )
        torch.manual_seed(0)
        calls.clear()
        td = TransformedEnv(make_env(3), transforms).rollout(20, break_when_any_done=False)
        return td, len(calls)

    cache = WordWindowCache()
    shared, shared_calls = rollout(cache)
    alone, alone_calls = rollout(None)
    assert 0 < shared_calls < alone_calls
    assert (shared == alone).all()
    assert isinstance(pickle.loads(pickle.dumps(cache)), WordWindowCache)


# ------------------------------------------------------------------ TorchRL conformance
@pytest.mark.parametrize("name", TRANSFORMS)
def test_transform_passes_check_env_specs_on_its_env(name):
    check_env_specs(make_transformed(name))


@pytest.mark.parametrize("name", TRANSFORMS)
def test_transform_inside_serial_env(name):
    env = SerialEnv(2, partial(make_transformed, name))
    check_env_specs(env)
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("name", TRANSFORMS)
def test_transform_inside_parallel_env(name):
    env = ParallelEnv(2, partial(make_transformed, name), mp_start_method="spawn")
    try:
        check_env_specs(env)
    finally:
        env.close()


@pytest.mark.parametrize("name", TRANSFORMS)
def test_transform_wrapped_around_serial_env(name):
    env = TransformedEnv(SerialEnv(2, partial(make_env, 2)), make_transform(name))
    check_env_specs(env)
    td = env.rollout(3)
    assert td.batch_size == (2, 2, 3)
    env.close()


def test_both_transforms_inside_compose_with_partial_resets():
    env = TransformedEnv(make_env(3), Compose(make_transform("global_map"), make_transform("apf")))
    check_env_specs(env)
    td = env.reset()
    td["action"] = torch.zeros(3, dtype=torch.int64)
    td = env.step(td)
    reset = td["next"].clone()
    reset["_reset"] = torch.tensor([[True], [False], [False]])
    out = env.reset(reset)
    fresh = GlobalMapTransform()(out.exclude("global_map"))["global_map"]
    assert torch.equal(out["global_map"], fresh)


def test_global_map_on_a_bare_tensordict_and_in_front_of_a_model():
    belief = torch.full((4, 2, 50, 70), FREE, dtype=torch.uint8)
    td = TensorDict(belief=belief, pose=torch.full((4, 2, 3), 10.0), batch_size=[4, 2])
    model = TensorDictModule(
        nn.Sequential(nn.Flatten(-3), nn.LazyLinear(3)), in_keys=["global_map"], out_keys=["q"]
    )
    policy = nn.Sequential(GlobalMapTransform(size=32), _ToFloat(), model)
    out = policy(td)
    assert out["global_map"].shape == (4, 2, 1, 32, 32)
    assert out["q"].shape == (4, 2, 3)


class _ToFloat(nn.Module):
    def forward(self, td):
        td["global_map"] = td["global_map"].float()
        return td


def test_global_map_as_replay_buffer_transform():
    env = make_env(2)
    data = env.rollout(5, break_when_any_done=False).exclude("next")
    buffer = ReplayBuffer(storage=LazyTensorStorage(20), batch_size=4)
    buffer.append_transform(GlobalMapTransform())
    buffer.extend(data.reshape(-1))
    sample = buffer.sample()
    assert sample["global_map"].shape == (4, 1, 64, 64)
    assert sample["global_map"].dtype == torch.uint8


def test_apf_as_replay_buffer_transform():
    env = make_env(2)
    data = env.rollout(5, break_when_any_done=False).reshape(-1)
    buffer = ReplayBuffer(storage=LazyTensorStorage(20), batch_size=4)
    buffer.append_transform(APFRewardTransform())
    buffer.extend(data)
    sample = buffer.sample()
    assert ((sample["apf_reward"] >= 0) & (sample["apf_reward"] <= 1)).all()


class TinyBeliefEnv(EnvBase):
    """Not GridExplorerEnv: random beliefs on a 12 x 16 grid, a drifting pose, unit reward."""

    def __init__(self, batch: int = 3):
        super().__init__(batch_size=torch.Size([batch]))
        self.observation_spec = Composite(
            belief=Bounded(0, 2, (batch, 12, 16), dtype=torch.uint8),
            pose=Unbounded((batch, 3), dtype=torch.float32),
            shape=(batch,),
        )
        self.action_spec = Categorical(3, (batch,))
        self.reward_spec = Unbounded((batch, 1))
        self._generator = torch.Generator().manual_seed(0)

    def _observe(self) -> TensorDict:
        batch = self.batch_size[0]
        belief = torch.randint(0, 3, (batch, 12, 16), generator=self._generator).to(torch.uint8)
        pose_ = torch.rand(batch, 3, generator=self._generator) * torch.tensor([12.0, 16.0, 6.0])
        done = torch.zeros(batch, 1, dtype=torch.bool)
        return TensorDict(
            belief=belief, pose=pose_, done=done, terminated=done.clone(), batch_size=[batch]
        )

    def _reset(self, tensordict=None, **kwargs):
        return self._observe()

    def _step(self, tensordict):
        out = self._observe()
        out["reward"] = torch.ones(self.batch_size[0], 1)
        return out

    def _set_seed(self, seed):
        self._generator.manual_seed(seed or 0)


def test_both_transforms_on_a_foreign_env():
    apf = APFRewardTransform(theta=0.1)
    env = TransformedEnv(
        TinyBeliefEnv(),
        Compose(
            GlobalMapTransform(size=8, encoding="layers"),
            FrontierFieldTransform(SimParams(crop_m=1.0, crop_cells=16)),
            apf,
            RewardTermsSum(apf.reward_terms),
        ),
    )
    check_env_specs(env)
    td = env.rollout(4)
    assert td["next", "global_map"].shape == (3, 4, 4, 8, 8)
    assert td["next", "frontier_field"].shape == (3, 4, 1, 16, 16)
    torch.testing.assert_close(td["next", "reward"], 1 + td["next", "apf_reward"])


# ------------------------------------------------------------------------ bad inputs
@pytest.mark.parametrize(
    "belief, pose_, message",
    [
        (torch.zeros(2, 8, 8), torch.zeros(2, 3), "'belief' must be a \\[\\*B, H, W\\] uint8"),
        (
            torch.zeros(2, 8, 8, dtype=torch.uint8),
            torch.zeros(2, 2),
            "'pose' must be a \\[\\*B, 3\\]",
        ),
        (
            torch.zeros(2, 8, 8, dtype=torch.uint8),
            torch.zeros(2, 3, dtype=torch.float64),
            "'pose' must be .* float32",
        ),
    ],
)
def test_bad_inputs_raise_naming_the_key(belief, pose_, message):
    td = TensorDict(
        belief=belief,
        pose=pose_,
        action=torch.zeros(2, dtype=torch.int64),
        batch_size=[2],
    )
    with pytest.raises(ValueError, match=message):
        GlobalMapTransform()(td.clone())
    with pytest.raises(ValueError, match=message):
        FrontierFieldTransform(SimParams())(td.clone())
    with pytest.raises(ValueError, match=message):
        APFRewardTransform()(td.clone())


def test_missing_keys_raise_naming_the_key():
    td = TensorDict(belief=torch.zeros(2, 8, 8, dtype=torch.uint8), batch_size=[2])
    with pytest.raises(KeyError, match="'pose'"):
        GlobalMapTransform()(td)
    with pytest.raises(KeyError, match="'pose'"):
        FrontierFieldTransform(SimParams())(td)
    td["pose"] = torch.zeros(2, 3)
    with pytest.raises(KeyError, match="'action'"):
        APFRewardTransform()(td)
    td["action"] = torch.zeros(2, 2, 2, dtype=torch.int64)
    with pytest.raises(ValueError, match="'action' must be"):
        APFRewardTransform()(td)


# ------------------------------------------------- the registry and the reward's terms
@pytest.mark.parametrize("name", list(TRANSFORMS_REGISTRY))
def test_every_registered_transform_builds_from_its_default_settings(name):
    entry = TRANSFORMS_REGISTRY[name]
    settings = entry.settings()
    parts = EnvParts(SimParams(), RADIUS, WordWindowCache())
    transform = TRANSFORMS_REGISTRY.build(name, parts, settings=settings)
    transforms = [transform]
    if transform.reward_terms:
        transforms.append(RewardTermsSum(transform.reward_terms))
    env = TransformedEnv(make_env(2), Compose(*transforms))
    check_env_specs(env)
    td = env.rollout(3)
    assert all(key in td["next"].keys() for key in transform.image_keys)


def test_settings_refuse_impossible_values_naming_the_setting():
    with pytest.raises(ValueError, match="encoding must be one of"):
        GlobalMapSettings(encoding="rgb")
    with pytest.raises(ValueError, match="min_frontier_cells must be in"):
        FrontierFieldSettings(block=2, min_frontier_cells=5)
    with pytest.raises(ValueError, match="planner must be one of"):
        PlannerHintSettings(planner="oracle")
    with pytest.raises(ValueError, match="xi must be > 0"):
        APFSettings(xi=0.0)
    with pytest.raises(ValueError, match="either settings or encoding"):
        GlobalMapTransform(GlobalMapSettings(), encoding="layers")


def composed_rewards(env_cfg, actions: torch.Tensor) -> TensorDict:
    """The composed env's transitions under ``actions`` ``[steps, B]``."""
    env = make_training_env(env_cfg, MAPS, seed=4, num_envs=actions.shape[1])
    td = env.reset()
    out = []
    for action in actions:
        td["action"] = action
        transition, td = env.step_and_maybe_reset(td)
        out.append(transition["next"].clone())
    return torch.stack(out)


def test_the_training_reward_is_the_area_plus_the_weighted_terms_in_pipeline_order():
    """``reward = (area + progress_coef * progress) + lambda_ * R_e``, each step in float32,
    the terms added in the order the transforms run (the field, then the APF)."""
    schema = OmegaConf.structured(TrainConfig).env
    shaped = OmegaConf.merge(
        schema,
        {"frontier_field": {"enabled": True, "progress_coef": 0.7}, "apf": {"enabled": True}},
    )
    shaped.apf.lambda_ = 1.3
    plain = OmegaConf.merge(shaped, {"frontier_field": {"progress_coef": 0.0}})
    plain.apf.enabled = False
    actions = random_actions(3, 30, seed=6)
    got, area = composed_rewards(shaped, actions), composed_rewards(plain, actions)
    expected = (area["reward"] + 0.7 * got["frontier_progress"]) + 1.3 * got["apf_reward"]
    assert torch.equal(got["reward"], expected)
    assert torch.equal(got["episode_reward"], area["episode_reward"])  # the area alone
    assert (got["frontier_progress"] != 0).any() and (got["apf_reward"] > 0).any()


# ------------------------------------------------------- APF: TorchRL's checklist
def shaped_env(batch: int = 2) -> TransformedEnv:
    apf = APFRewardTransform(update_radius_cells=RADIUS)
    return TransformedEnv(make_env(batch), Compose(apf, RewardTermsSum(apf.reward_terms)))


def apf_around(base: EnvBase) -> TransformedEnv:
    apf = APFRewardTransform(update_radius_cells=RADIUS)
    return TransformedEnv(base, Compose(apf, RewardTermsSum(apf.reward_terms)))


def check_apf_rollout(env: EnvBase) -> None:
    check_env_specs(env)
    td = env.rollout(4, break_when_any_done=False)
    r_e = td["next", "apf_reward"]
    assert ((r_e >= 0) & (r_e <= 1)).all() and (r_e > 0).any()
    assert (td["next", "reward"] >= r_e).all()  # the area is never negative


def apf_bare_transition() -> TensorDict:
    """A bare tensordict of one step of 3 robots: ``belief``, ``pose``, ``action``, ``reward``
    at the root, as TorchRL's reward transforms read them."""
    td = make_env(3).rollout(2, break_when_any_done=False)[:, 1]
    return TensorDict(
        belief=td["belief"],
        pose=td["pose"],
        action=td["action"],
        reward=td["next", "reward"],
        batch_size=[3],
    )


def test_apf_alone_on_its_env():
    check_apf_rollout(shaped_env())


def test_apf_inside_serial_env():
    env = SerialEnv(2, shaped_env)
    try:
        check_apf_rollout(env)
    finally:
        env.close()


@pytest.mark.slow
def test_apf_inside_parallel_env():
    env = ParallelEnv(2, shaped_env, mp_start_method="spawn")
    try:
        check_apf_rollout(env)
    finally:
        env.close()


def test_apf_wrapped_around_serial_env():
    env = apf_around(SerialEnv(2, partial(make_env, 2)))
    try:
        check_apf_rollout(env)
    finally:
        env.close()


@pytest.mark.slow
def test_apf_wrapped_around_parallel_env():
    env = apf_around(ParallelEnv(2, partial(make_env, 2), mp_start_method="spawn"))
    try:
        check_apf_rollout(env)
    finally:
        env.close()


def test_apf_on_a_bare_tensordict_reads_the_steps_keys_at_the_root():
    td = apf_bare_transition()
    out = APFRewardTransform()(td.clone())
    assert out["apf_reward"].shape == (3, 1) and torch.equal(out["reward"], td["reward"])
    assert "next" not in out.keys()


def test_apf_inside_compose_adds_its_weighted_term():
    td = apf_bare_transition()
    apf = APFRewardTransform(lambda_=0.5)
    out = Compose(apf, RewardTermsSum(apf.reward_terms))(td.clone())
    assert torch.equal(out["reward"], td["reward"] + 0.5 * out["apf_reward"])


def test_apf_in_front_of_a_model():
    model = TensorDictModule(nn.Linear(1, 3), in_keys=["apf_reward"], out_keys=["q"])
    out = nn.Sequential(APFRewardTransform(), model)(apf_bare_transition())
    assert out["q"].shape == (3, 3)


def test_reward_terms_sum_in_a_replay_buffer_of_transitions():
    data = shaped_env().rollout(5, break_when_any_done=False).reshape(-1)
    buffer = ReplayBuffer(storage=LazyTensorStorage(20), batch_size=4)
    buffer.append_transform(
        RewardTermsSum({("next", "apf_reward"): -1.0}, reward_key=("next", "reward"))
    )
    buffer.extend(data)
    sample = buffer.sample()
    assert (sample["next", "reward"] >= -1e-6).all()  # the area again: the term taken off
