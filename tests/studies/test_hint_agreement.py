"""How often a hinted policy takes its planner's action, and a policy that trusts the planner
by a bonus."""

from math import inf

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs import TransformedEnv

from explore.agents.dqn import make_q_actor
from explore.agents.goal_policy import GoalPolicy
from explore.baselines import NearestFrontierPolicy
from explore.config import TrainConfig
from explore.contract import PLANNER_ACTION_KEY
from explore.envs import GridExplorerEnv
from explore.maps.procedural import procedural_mapset
from explore.pipeline import make_env
from explore.sim.params import SimParams
from explore.studies.hint_agreement import (
    HintBonus,
    bonus_comparison,
    goal_departures,
    hint_agreement,
)
from explore.transforms import PlannerHintTransform

PARAMS = SimParams()
MAPS = procedural_mapset(4, seed=3)


def follow_the_hint() -> TensorDictModule:
    return TensorDictModule(lambda hint: hint.clone(), ["planner_action"], ["action"])


def test_agreement_is_one_when_following_the_hint_and_zero_when_never():
    env = TransformedEnv(
        GridExplorerEnv(MAPS, batch_size=2, seed=0),
        PlannerHintTransform(PARAMS, NearestFrontierPolicy(PARAMS)),
    )
    assert set(hint_agreement(follow_the_hint(), env, steps=30).values()) == {1.0}
    contrary = TensorDictModule(lambda hint: (hint + 1) % 3, ["planner_action"], ["action"])
    result = hint_agreement(contrary, env, steps=30)
    assert list(result) == ["0-25", "25-50", "0-200"] and set(result.values()) == {0.0}
    with pytest.raises(KeyError, match="no planner hint"):
        hint_agreement(contrary, GridExplorerEnv(MAPS, batch_size=2, seed=0), steps=5)


def test_a_hint_bonus_departs_only_where_the_values_favour_another_action_by_more():
    values = torch.tensor([[5.0, 6.5, 0.0], [5.0, 5.5, 0.0], [1.0, 0.0, 9.0]])
    actor = TensorDictModule(lambda obs: values.clone(), ["observation"], ["action_value"])
    td = TensorDict(
        {"observation": torch.zeros(3, 1), PLANNER_ACTION_KEY: torch.tensor([0, 0, 1])}, [3]
    )
    actions = {b: HintBonus(actor, b)(td.clone())["action"].tolist() for b in (0, 1, 10, inf)}
    assert actions[0] == [1, 1, 2]  # the greedy action
    assert actions[1] == [1, 0, 2]  # 6.5 beats 5 + 1; 5.5 does not
    assert actions[10] == actions[inf] == [0, 0, 1]  # the planner's


def test_a_bonus_comparison_of_an_infinite_bonus_is_the_planner():
    cfg = OmegaConf.structured(TrainConfig)
    cfg.env.num_envs, cfg.env.planner_hint.enabled = 2, True
    env = make_env(cfg.env, MAPS.subset([0, 1]))
    actor = make_q_actor(cfg.model, env)
    figures = bonus_comparison(actor, env, [inf, 0.0], steps=20)
    assert figures["inf"]["gain"] == 0.0 and figures["inf"]["departures"] == 0.0
    assert figures["inf"]["better"] == figures["inf"]["worse"] == 0
    assert 0.0 <= figures["0.0"]["departures"] <= 1.0  # an untrained network's own choices


def test_a_goal_policy_that_always_takes_the_planners_cluster_never_departs():
    def choose(mask: torch.Tensor, last: bool) -> torch.Tensor:
        return (mask.sum(1) - 1).clamp(min=0) if last else torch.zeros(mask.shape[0], dtype=int)

    for last, departs in ((False, False), (True, True)):
        chooser = TensorDictModule(lambda m, last=last: choose(m, last), ["goal_mask"], ["action"])
        policy = GoalPolicy(chooser, PARAMS)
        result = goal_departures(policy, GridExplorerEnv(MAPS, batch_size=2, seed=0), steps=40)
        assert list(result) == ["1-25", "26-40", "all"]
        assert (result["all"] > 0) == departs
