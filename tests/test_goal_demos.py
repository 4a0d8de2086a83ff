"""The lookahead's demonstrations: its trial of candidate 0 is nearest_frontier's episode, what
it keeps is never worse, its choices replay in the goal env as labelled transitions, a file of
them is refused where it does not fit, and goal training learns from them."""

import pytest
import torch

from explore.baselines.goal_driver import GoalDriverSettings
from explore.baselines.motion_planners import NearestFrontierPlanner
from explore.config import goal_train_config_problems
from explore.envs import GoalEnvSettings
from explore.envs.grid_explorer import GridExplorerEnv
from explore.evaluation.metrics import coverage_auc
from explore.evaluation.protocol import run_episodes
from explore.maps import procedural_mapset
from explore.sim.params import SimParams
from explore.training.goal import train_goal
from explore.training.goal_demos import (
    goal_lookahead,
    load_demos,
    record_demos,
    save_demos,
)
from explore.training.goal_oracle import ORACLE_GOAL_KEY
from tests.test_goal_learning import short_run

PARAMS = SimParams(coverage_threshold=None)
STEPS = 60


@pytest.fixture(scope="module")
def lookahead():
    maps = procedural_mapset(2, seed=4)
    return maps, goal_lookahead(maps, PARAMS, start_seed=0, steps=STEPS, trial_steps=6, tried=3)


def test_the_lookahead_starts_from_the_planner_and_never_falls_below_it(lookahead) -> None:
    maps, figures = lookahead
    env = GridExplorerEnv(maps, batch_size=2, params=PARAMS, seed=0)
    curves = run_episodes(NearestFrontierPlanner(PARAMS), env, torch.arange(2), 0, STEPS)
    planner = coverage_auc(curves.coverage)
    assert torch.allclose(torch.tensor(figures["planner_auc"]), planner)
    assert torch.all(torch.tensor(figures["lookahead_auc"]) >= planner)
    assert all(len(c) >= 1 and all(0 <= j < 3 for j in c) for c in figures["choices"])
    assert all(all(s < 6 for s in steps) for steps in figures["steps_of"])


def test_the_choices_replay_as_transitions_labelled_with_them(lookahead) -> None:
    maps, figures = lookahead
    settings = GoalEnvSettings(budget_steps=STEPS, gamma=1.0)
    demos = record_demos(maps, PARAMS, figures["choices"], settings, start_seed=0)
    for row, choices in enumerate(figures["choices"]):
        episode = demos[demos.get("map") == row]
        labels = episode.get(ORACLE_GOAL_KEY).tolist()
        assert labels == episode.get("action").tolist()
        assert labels[: len(choices)] == choices and not any(labels[len(choices) :])
        done = episode.get(("next", "done")).reshape(-1)
        assert done[-1] and not done[:-1].any()
        assert int(episode.get(("next", "decision_steps")).sum()) == STEPS


def test_a_demonstrations_file_is_refused_where_it_does_not_fit(lookahead, tmp_path) -> None:
    maps, figures = lookahead
    settings = GoalEnvSettings(budget_steps=STEPS)
    demos = record_demos(maps, PARAMS, figures["choices"], settings, start_seed=0)
    path = tmp_path / "demos.pt"
    meta = {"goal": vars(GoalDriverSettings())}
    save_demos(path, demos, list(maps.names), meta)
    loaded, names = load_demos(path, GoalDriverSettings(), held_out=set())
    assert names == list(maps.names) and torch.equal(loaded.get("action"), demos.get("action"))
    with pytest.raises(ValueError, match="held-out"):
        load_demos(path, GoalDriverSettings(), held_out={maps.names[1]})
    with pytest.raises(ValueError, match="max_candidates"):
        load_demos(path, GoalDriverSettings(max_candidates=4), held_out=set())
    torch.save({"kind": "something else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a demonstrations file"):
        load_demos(tmp_path / "other.pt", GoalDriverSettings(), held_out=set())


def test_goal_training_learns_from_the_lookahead_demonstrations(lookahead, tmp_path) -> None:
    maps, figures = lookahead
    settings = GoalEnvSettings()
    demos = record_demos(maps, PARAMS, figures["choices"], settings, start_seed=0)
    path = tmp_path / "demos.pt"
    save_demos(path, demos, list(maps.names), {"goal": vars(GoalDriverSettings())})
    cfg = short_run(
        "total_decisions=64",
        "init_random_decisions=16",
        "buffer.batch_size=8",
        "demo_weight=1.0",
        "demo_source=lookahead",
        f"demo_file={path}",
        "demo_pretrain_updates=5",
        "n_step=3",
    )
    assert goal_train_config_problems(cfg) == []
    figures = train_goal(cfg, tmp_path / "run")
    # each batch of 16 from the 16th decision: 4 updates on collected ones, 1 on the demos
    assert figures["updates"] == 5 + (4 + 1) * (1 + (64 - 16) // 16)
    assert figures["demo_margin_loss"] >= 0


def test_the_lookahead_oracle_needs_its_file_cannot_drive_and_holds_no_map_image(tmp_path) -> None:
    cfg = short_run(
        "demo_source=lookahead",
        f"demo_file={tmp_path / 'none.pt'}",
        "demo_decisions=8",
        "model.context_size=16",
    )
    problems = "\n".join(goal_train_config_problems(cfg))
    for name in ("is no file", "demo_weight > 0", "demo_decisions=8", "hold no map image"):
        assert name in problems
    cfg = short_run(f"demo_file={tmp_path / 'none.pt'}")
    assert "needs demo_source=lookahead" in "\n".join(goal_train_config_problems(cfg))
