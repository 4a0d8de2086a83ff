"""Whether the belief shows when leaving the planner pays: the lookahead's exact advantages at
the states a robot sees, a regression onto them, and what its departures are worth."""

import json
import math

import pytest
import torch
from test_lookahead_demonstrations import setting  # noqa: F401  (the fixture)

from explore.contract import PLANNER_ACTION_KEY
from explore.evaluation.departure_values import (
    action_gaps,
    departure_figures,
    fit_gaps,
    gain_by_step,
    main,
    trial_states,
)
from explore.pipeline import make_env
from explore.policies import load_policy
from explore.studies.demonstrations import record_demonstrations

TRIALS = 6  # the fixture's lookahead tries departures at its first 6 steps


def _states(setting):  # noqa: F811
    cfg, maps, labels, result = setting
    labels = {**labels, "trial_auc": result.trial_auc}
    env = make_env(cfg.env, maps, num_envs=len(maps))
    return trial_states(record_demonstrations(env, labels), labels), result


def test_each_trial_state_carries_the_advantages_of_its_step(setting):  # noqa: F811
    states, result = _states(setting)
    maps = result.actions.shape[0]
    assert states.batch_size == (maps * TRIALS,)  # step-major, every map at every trial step
    advantage = states["advantage"].view(TRIALS, maps, 3).transpose(0, 1)
    own = result.trial_auc.gather(2, result.planner_actions[:, :TRIALS, None])
    assert torch.allclose(advantage, result.trial_auc - own, equal_nan=True)
    planner = states[PLANNER_ACTION_KEY].reshape(-1, 1)
    assert (states["advantage"].gather(1, planner) == 0).all()
    # the lookahead departs exactly where some allowed action has a positive advantage
    departs = advantage.nan_to_num(-1.0).amax(2) > 0
    assert torch.equal(departs, result.departures[:, :TRIALS])


def test_departures_are_valued_by_their_true_advantage():
    inf = float("inf")
    gaps = torch.tensor([[-inf, 3.0, 0.1], [-inf, -inf, 0.5], [1.0, -inf, -inf]])
    advantage = torch.tensor([[0.0, 0.02, -0.01], [0.0, math.nan, -0.03], [0.01, 0.0, 0.005]])
    figures = departure_figures(gaps, advantage, houses=2, thresholds=(0.0, 0.75, 5.0))
    # the lookahead takes the best allowed departure where it pays: 0.02 and 0.01
    assert math.isclose(figures["lookahead_gain_per_house"], (0.02 + 0.01) / 2, rel_tol=1e-6)
    everywhere, sure, never = (figures["by_threshold"][t] for t in ("0.0", "0.75", "5.0"))
    assert math.isclose(everywhere["gain_per_house"], (0.02 - 0.03 + 0.01) / 2, abs_tol=1e-7)
    assert everywhere["departing_share"] == 1.0
    assert math.isclose(everywhere["paying_share"], 2 / 3, rel_tol=1e-6)
    assert math.isclose(sure["gain_per_house"], (0.02 + 0.01) / 2, rel_tol=1e-6)
    assert never == {"departing_share": 0.0, "gain_per_house": 0.0, "paying_share": None}


def test_the_gain_is_placed_at_the_steps_where_departures_pay():
    nan = math.nan
    advantage = torch.tensor(
        [
            [0.0, 0.03, -0.02],  # step 0, house 1: turning left pays
            [-0.01, 0.0, 0.01],  # step 0, house 2: turning right pays, left is the planner's
            [0.0, -0.01, nan],  # step 1: nothing pays
            [0.01, nan, 0.0],  # step 1: forward pays
        ]
    )
    rows = gain_by_step(advantage, torch.tensor([0, 0, 1, 1]))
    assert [row["step"] for row in rows] == [0, 1]
    assert math.isclose(rows[0]["gain_share"], 0.04 / 0.05, rel_tol=1e-6)
    assert math.isclose(rows[1]["gain_share"], 0.01 / 0.05, rel_tol=1e-6)
    assert rows[0]["paying_share"] == 1.0 and rows[1]["paying_share"] == 0.5
    # left at step 0: +0.03 and 0 -> mean +0.015, better than forward (-0.005) or right (-0.005)
    assert math.isclose(rows[0]["best_fixed_action"], 0.015, rel_tol=1e-6)
    # step 1: forward +0.005, left -0.01 (one allowed), right 0 (one allowed)
    assert math.isclose(rows[1]["best_fixed_action"], 0.005, rel_tol=1e-6)


def test_the_fit_moves_the_gaps_towards_the_advantages(setting):  # noqa: F811
    states, _ = _states(setting)
    actor, _ = load_policy("dqn_houseexpo", num_envs=1)
    network = actor.module[0].module
    target = 100.0 * states["advantage"]
    departs = torch.isfinite(target).scatter(1, states[PLANNER_ACTION_KEY].reshape(-1, 1), False)

    def error(net):
        with torch.no_grad():
            return (action_gaps(net, states) - target)[departs].abs().mean().item()

    fitted = fit_gaps(network, states, updates=60, lr=1e-3, scale=100.0, batch_size=12)
    assert error(fitted) < 0.5 * error(network)
    assert not any(  # the policy it started from is left as it was
        torch.equal(a, b) for a, b in zip(fitted.parameters(), network.parameters(), strict=True)
    )


def test_the_command_line_cross_validates_over_houses(setting, tmp_path):  # noqa: F811
    cfg, maps, labels, result = setting
    path, out = tmp_path / "values.pt", tmp_path / "figures.json"
    torch.save({**labels, "trial_auc": result.trial_auc}, path)
    overrides = [
        "env.num_maps=2",
        "env.planner_hint.enabled=true",
        "env.planner_hint.planner=nearest_frontier",
        "env.frontier_field.enabled=true",
        "model.action_mask=true",
    ]
    argv = [str(path), "--config-name", "train", "--folds", "2", "--updates", "3"]
    figures = main([*argv, "--out", str(out), *overrides])
    assert json.loads(out.read_text()) == figures
    assert [fold["fitted"]["houses"] for fold in figures["folds"]] == [1, 1]
    assert sum(fold["fitted"]["states"] for fold in figures["folds"]) == len(maps) * TRIALS
    assert [row["step"] for row in figures["gain_by_step"]] == list(range(TRIALS))


def test_labels_without_trial_values_are_refused_before_the_replay(setting, tmp_path):  # noqa: F811
    _, _, labels, _ = setting
    path = tmp_path / "actions.pt"
    torch.save(labels, path)  # what the lookahead wrote before it saved trial_auc
    with pytest.raises(ValueError, match="the labels hold no trial_auc"):
        main([str(path), "--config-name", "train", "env.num_maps=2"])
