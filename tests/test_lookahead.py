"""The one-step lookahead over a planner: never worse than it, and a real trajectory."""

import json

import pytest
import torch
from test_strong_planners import PARAMS, houses

from explore.baselines import NearestFrontierPlanner
from explore.contract import ACTION_MASK_KEY, COVERAGE_KEY
from explore.envs import GridExplorerEnv
from explore.evaluation.lookahead import main, one_step_lookahead
from explore.evaluation.metrics import coverage_auc
from explore.evaluation.protocol import run_episodes
from explore.studies.demonstrations import read_lookahead_actions

STEPS = 24


@pytest.fixture(scope="module")
def lookahead():
    maps = houses([3, 8])
    env = GridExplorerEnv(maps, batch_size=3 * len(maps), params=PARAMS, seed=0)
    result = one_step_lookahead(NearestFrontierPlanner(PARAMS), env, torch.arange(2), 0, STEPS)
    return maps, result


def test_the_lookahead_is_never_worse_than_its_planner_and_departs_only_to_gain(lookahead):
    maps, result = lookahead
    # the planner's own episodes, as the evaluation runs them
    env = GridExplorerEnv(maps, batch_size=len(maps), params=PARAMS, seed=0)
    alone = run_episodes(NearestFrontierPlanner(PARAMS), env, torch.arange(2), 0, STEPS)
    assert torch.equal(result.planner_coverage, alone.coverage)
    gain = coverage_auc(result.coverage) - coverage_auc(result.planner_coverage)
    assert (gain >= 0).all()
    # no departure, no gain; a departure only where it finds more (and here it does)
    assert result.departures.any()
    assert torch.equal(result.departures.any(1), gain > 0)


def test_replaying_its_actions_reproduces_its_episodes(lookahead):
    maps, result = lookahead
    env = GridExplorerEnv(maps, batch_size=len(maps), params=PARAMS, seed=0)
    env.request_starts(torch.arange(2), torch.zeros(2, dtype=torch.int64))
    td = env.reset()
    curve = [td[COVERAGE_KEY].reshape(-1)]
    for t in range(STEPS):
        td["action"] = result.actions[:, t]
        td = env.step(td)["next"]
        curve.append(td[COVERAGE_KEY].reshape(-1))
    assert torch.equal(torch.stack(curve, 1), result.coverage)


def test_its_trial_values_are_the_episodes_each_action_leads_to(lookahead):
    _, result = lookahead
    values = result.trial_auc
    assert values.shape == (2, STEPS, 3)
    chosen = values.gather(2, result.actions[:, :, None]).squeeze(2)
    own = values.gather(2, result.planner_actions[:, :, None]).squeeze(2)
    # the planner's own action at step 0 is the planner's episode, the last choice the result's
    assert torch.allclose(own[:, 0], coverage_auc(result.planner_coverage))
    assert torch.allclose(chosen[:, -1], coverage_auc(result.coverage))
    # taking the choice at t - 1 and following the planner is following the planner from t
    assert torch.allclose(own[:, 1:], chosen[:, :-1])
    # the choice is the best allowed action; a masked one (NaN) is never chosen
    assert torch.equal(chosen, values.nan_to_num(-torch.inf).amax(2))
    assert values.isnan().any() and not chosen.isnan().any()


def test_after_its_trial_steps_it_follows_the_planner_and_never_departs_into_a_known_wall():
    maps = houses([3, 8])
    env = GridExplorerEnv(maps, batch_size=3 * len(maps), params=PARAMS, seed=0)
    planner = NearestFrontierPlanner(PARAMS)
    result = one_step_lookahead(planner, env, torch.arange(2), 0, STEPS, trial_steps=5)
    assert result.departures[:, :5].any() and not result.departures[:, 5:].any()
    # replayed: the first 5 actions forced, then the planner's own, which are the result's
    env = GridExplorerEnv(maps, batch_size=len(maps), params=PARAMS, seed=0)
    env.request_starts(torch.arange(2), torch.zeros(2, dtype=torch.int64))
    td = env.reset()
    planner.reset()
    for t in range(STEPS):
        td = planner(td)
        if t < 5:
            assert td[ACTION_MASK_KEY].gather(1, result.actions[:, t : t + 1]).all()
            td["action"] = result.actions[:, t]
        assert torch.equal(td["action"], result.actions[:, t])
        td = env.step(td)["next"]
    assert torch.equal(td[COVERAGE_KEY].reshape(-1), result.coverage[:, -1])


def test_the_command_line_writes_its_figures(tmp_path):
    out = tmp_path / "lookahead.json"
    actions = tmp_path / "actions.pt"
    argv = ["--out", str(out), "--actions", str(actions), "--trial-steps", "4"]
    figures = main([*argv, "maps.num_maps=1", "steps=8"])
    assert json.loads(out.read_text()) == figures
    labels = read_lookahead_actions(actions)
    assert labels["actions"].shape == (1, 8) and labels["trial_steps"] == 4
    assert labels["trial_auc"].shape == (1, 4, 3)
    assert labels["actions"].dtype == torch.int64  # stored as int8
    assert figures["lookahead_auc"] >= figures["planner_auc"]
    assert 0.0 <= figures["departure_share"] <= 1.0


def test_an_env_of_the_wrong_batch_is_refused():
    maps = houses([3])
    env = GridExplorerEnv(maps, batch_size=2, params=PARAMS, seed=0)
    with pytest.raises(ValueError, match="3 x 1 maps"):
        one_step_lookahead(NearestFrontierPlanner(PARAMS), env, torch.arange(1), 0, 4)
