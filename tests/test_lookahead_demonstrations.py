"""The lookahead's actions as demonstrations: replayed in the training env, from its starts."""

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from explore.baselines import make_baseline
from explore.contract import COVERAGE_KEY, DEMO_ACTION_KEY, PLANNER_ACTION_KEY
from explore.envs import GridExplorerEnv
from explore.evaluation.lookahead import one_step_lookahead
from explore.maps.houseexpo import read_ids
from explore.pipeline import eval_env_config, make_env, make_maps, sim_params
from explore.studies.demonstrations import (
    read_lookahead_actions,
    record_demonstrations,
    training_demonstrations,
)

ROOT = Path(__file__).resolve().parents[1]
STEPS = 16


@pytest.fixture(scope="module")
def setting():
    """The hinted training env's config on two procedural plans, and the lookahead's labels."""
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose(
            config_name="train",
            overrides=[
                "env.num_maps=2",
                "env.planner_hint.enabled=true",
                "env.planner_hint.planner=nearest_frontier",
                "env.frontier_field.enabled=true",
                "model.action_mask=true",
            ],
        )
    maps = make_maps(cfg.env, "train")
    params = sim_params(eval_env_config(cfg.env, STEPS))
    bare = GridExplorerEnv(maps, batch_size=3 * len(maps), params=params, seed=0)
    planner = make_baseline("nearest_frontier", params)
    result = one_step_lookahead(planner, bare, torch.arange(len(maps)), 0, STEPS, trial_steps=6)
    labels = {
        "maps": list(maps.names),
        "start_seed": 0,
        "planner": "nearest_frontier",
        "actions": result.actions,
        "planner_actions": result.planner_actions,
    }
    return cfg, maps, labels, result


def test_they_replay_the_lookahead_in_the_training_env(setting):
    cfg, maps, labels, result = setting
    env = make_env(cfg.env, maps, num_envs=len(maps))
    demos = record_demonstrations(env, labels)
    assert demos.batch_size == (len(maps) * STEPS,)  # step-major, no episode ended, none masked
    by_step = demos.view(STEPS, len(maps))
    assert torch.equal(by_step["action"].T, result.actions)
    assert torch.equal(by_step[DEMO_ACTION_KEY].T, result.actions)
    assert torch.equal(by_step[PLANNER_ACTION_KEY].T, result.planner_actions)
    assert torch.equal(by_step["next", COVERAGE_KEY].reshape(STEPS, -1).T, result.coverage[:, 1:])
    assert result.departures.any() and not result.departures[:, 6:].any()


def test_labels_of_another_planner_or_maps_are_refused(setting):
    cfg, maps, labels, _ = setting
    env = make_env(cfg.env, maps, num_envs=len(maps))
    other = {**labels, "planner_actions": labels["planner_actions"].clone()}
    other["planner_actions"][0, 3] = (other["planner_actions"][0, 3] + 1) % 3
    with pytest.raises(ValueError, match="step 3: the env's planner hint differs"):
        record_demonstrations(env, other)
    with pytest.raises(ValueError, match="the labels' 2 maps"):
        record_demonstrations(env, {**labels, "maps": labels["maps"][::-1]})


def test_a_malformed_actions_file_is_refused(setting, tmp_path):
    _, _, labels, _ = setting
    path = tmp_path / "labels.pt"
    torch.save({k: v for k, v in labels.items() if k != "start_seed"}, path)
    with pytest.raises(ValueError, match="'start_seed' is missing"):
        read_lookahead_actions(path)
    torch.save({**labels, "actions": labels["actions"][:1]}, path)
    with pytest.raises(ValueError, match=r"actions must be \[maps, steps\]"):
        read_lookahead_actions(path)
    torch.save({**labels, "trial_auc": torch.zeros(len(labels["maps"]), 999, 3)}, path)
    with pytest.raises(ValueError, match=r"trial_auc must be \[maps, trial steps"):
        read_lookahead_actions(path)
    path.write_text("not a tensor file")
    with pytest.raises(ValueError, match="not a lookahead --actions file"):
        read_lookahead_actions(path)
    torch.save(labels, path)
    assert read_lookahead_actions(path)["maps"] == labels["maps"]


def test_demonstrations_of_held_out_or_test_houses_are_refused(setting, tmp_path):
    cfg, _, labels, _ = setting
    path = tmp_path / "labels.pt"
    torch.save({**labels, "maps": ["procedural-1000003-0", "x"]}, path)
    with pytest.raises(ValueError, match="not among the env's 2 procedural training plans"):
        training_demonstrations(cfg, [path])
    test_house = read_ids("map_id_test")[0]
    torch.save({**labels, "maps": [test_house, labels["maps"][1]]}, path)
    with pytest.raises(ValueError, match="1 of its maps are held-out or test-split houses"):
        training_demonstrations(cfg, [path])
