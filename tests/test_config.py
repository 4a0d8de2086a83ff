"""The typed config schema: compose-time type and key checks, one message per bad value, older
checkpoints' configs upgraded in one place."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from explore.config import (
    OBSERVATION_SETTINGS,
    RENAMED_KEYS,
    ConfigError,
    TrainConfig,
    range_problems,
    upgrade_config,
    validate_eval_config,
    validate_train_config,
)
from explore.policies import SHIPPED
from explore.transforms import TRANSFORMS

ROOT = Path(__file__).resolve().parents[1]


def config(name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


def problems(*overrides: str) -> list[str]:
    with pytest.raises(ConfigError) as error:
        validate_train_config(config("smoke", *overrides))
    return [line.strip() for line in str(error.value).splitlines()[1:]]


def test_the_default_configs_are_valid():
    validate_train_config(config("smoke"))
    validate_train_config(config("train"))
    validate_eval_config(config("eval"))


@pytest.mark.parametrize(
    "override",
    ["env.num_envz=3", "env.num_envs=many", "env.sim.turn=30", "model.channels=[a]", "lr=1"],
)
def test_a_misspelt_key_or_a_wrong_type_fails_at_compose_time(override):
    with pytest.raises(ConfigCompositionException):
        config("smoke", override)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("env.num_envs=0", "env.num_envs=0 must be >= 1"),
        ("updates_per_batch=0", "updates_per_batch=0 must be >= 1"),
        ("init_random_frames=-1", "init_random_frames=-1 must be >= 0"),
        ("optim.lr=-0.001", "optim.lr=-0.001 must be > 0"),
        ("optim.lr_end=0", "optim.lr_end=0.0 must be > 0"),
        ("buffer.alpha=2", "buffer.alpha=2.0 must be in [0, 1]"),
        ("loss.gamma=0", "loss.gamma=0.0 must be in (0, 1]"),
        ("model.channels=[16,0,32]", "model: channels=[16, 0, 32] must be three values >= 1"),
        ("eval.steps=40", "eval.steps=40 must be >= 200"),
        ("env.apf.lambda_=-1", "env.apf: lambda_ must be >= 0, got -1.0"),
        ("collector.backend=carrier_pigeon", "collector.backend='carrier_pigeon' must be one of"),
        ("env.source=mars", "env.source='mars' must be one of"),
        ("collector.frames_per_batch=250", "multiple of env.num_envs"),
        ("buffer.capacity=16", "buffer.capacity=16 must be >= buffer.batch_size=32"),
        ("eval.num_envs=5", "eval.num_envs=5 is more than the env.eval_num_maps=4 held-out"),
        ("env.sim.turn_deg=7", "env.sim: SimParams.turn_deg=7.0 must divide 360 degrees"),
        ("env.frontier_field.block=16", "env.frontier_field: block must be in [1, 15]"),
        ("env.planner_hint.min_cluster_cells=0", "env.planner_hint: min_cluster_cells must be"),
        ("env.planner_hint.planner=oracle", "env.planner_hint: planner must be one of"),
        ("env.global_map.encoding=rgb", "env.global_map: encoding must be one of"),
        ("env.apf.xi=0", "env.apf: "),
        ("env.frontier_field.progress_coef=1", "progress_coef > 0 needs env.frontier_field"),
    ],
)
def test_each_impossible_value_gets_its_own_message(override, message):
    found = problems(override)
    assert len(found) == 1 and message in found[0], found


def test_houseexpo_without_its_data_names_each_missing_file():
    found = problems("env=houseexpo", "env.houseexpo_path=/nonexistent/houseexpo.tar.gz")
    assert any(line.startswith("env.houseexpo_path='/nonexistent") for line in found)


def test_every_problem_is_listed_at_once():
    found = problems("env.num_envs=0", "updates_per_batch=0", "env.max_steps=-4", "seed=-1")
    assert [line.split("=")[0] for line in found] == [
        "env.num_envs",
        "env.max_steps",
        "seed",
        "updates_per_batch",
    ]


def test_eval_config_ranges_and_baseline_arguments_are_checked():
    cfg = config("eval", "steps=0", "maps.limit=0", "baselines.greedy_frontier.block=0")
    with pytest.raises(ConfigError) as error:
        validate_eval_config(cfg)
    lines = [line.strip() for line in str(error.value).splitlines()[1:]]
    assert lines[0] == "maps.limit=0 must be >= 1" and lines[1] == "steps=0 must be >= 1"
    assert lines[2] == "baselines.greedy_frontier: GreedyFrontierSettings.block=0 must be >= 1"


def test_eval_compare_to_must_be_an_evaluated_policy():
    cfg = config("eval", "policies=[random,nearest_frontier]", "compare_to=greedy_frontier")
    with pytest.raises(ConfigError, match="compare_to='greedy_frontier' is not one of"):
        validate_eval_config(cfg)
    validate_eval_config(config("eval", "policies=[random,nearest_frontier]", "compare_to=random"))


@pytest.mark.slow
def test_a_refused_command_creates_no_run_directory(tmp_path):
    run_dir = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "train.py", "--config-name", "smoke", "env.num_envs=0"]
        + [f"hydra.run.dir={run_dir}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert "env.num_envs=0 must be >= 1" in result.stderr
    assert not run_dir.exists()


def leaves(tree: dict, prefix: str = "") -> dict:
    """``{"a.b": value}`` for every leaf of a nested dict."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict) and value:
            out.update(leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


#: stored settings this version drops: the collecting policy's device is the learner's ``device``
DROPPED = {"collector.device"}


def renamed(flat: dict) -> dict:
    """:func:`leaves` of an older config under today's names (``RENAMED_KEYS``), without the
    settings this version drops."""
    return {RENAMED_KEYS.get(key, key): value for key, value in flat.items() if key not in DROPPED}


#: settings of the transforms' nodes that older configs lack (the transforms' defaults then)
TRANSFORM_SETTINGS_SINCE = {
    "env.apf.enabled",
    "env.apf.min_cluster_size",
    "env.apf.cluster_block",
    "env.apf.obstacle_radius_m",
    "env.apf.connectivity",
    "env.global_map.connectivity",
    "env.map_prediction.enabled",
    "env.map_prediction.weights",
    "env.map_prediction.size",
    "env.map_prediction.refresh",
    "env.map_prediction.every_k_steps",
}


def test_an_old_policys_config_upgrades_keeping_every_value():
    # the config stored by the policy shipped before 2026-12-21 (tests/data)
    stored = json.loads((ROOT / "tests" / "data" / "old_policy_config.json").read_text())
    upgraded = upgrade_config(stored)
    assert OmegaConf.get_type(upgraded) is TrainConfig
    new = leaves(OmegaConf.to_container(upgraded))
    assert renamed(leaves(stored)).items() <= new.items()
    assert new.keys() - renamed(leaves(stored)).keys() == TRANSFORM_SETTINGS_SINCE | {
        "checkpoint.interval_minutes",
        "device",
        "checkpoint.save_replay",
        "env.kernel",
        "env.planner_hint.planner",
        "eval.starts",
        "eval.steps",
        "logger.project",
        "init_from",
        "model.kernels",
        "model.strides",
        "optim.lr_annealing_frames",
        "optim.lr_end",
    }
    assert range_problems(upgraded, TrainConfig) == []


def test_the_shipped_policys_config_is_complete_and_in_range():
    stored = torch.load(SHIPPED["dqn_houseexpo"], weights_only=True)["config"]
    upgraded = upgrade_config(stored)
    new = leaves(OmegaConf.to_container(upgraded))
    assert renamed(leaves(stored)).items() <= new.items()
    added_since = {"init_from", "optim.lr_end", "optim.lr_annealing_frames", "eval.starts"}
    added_since |= {"device", *TRANSFORM_SETTINGS_SINCE}
    assert new.keys() - renamed(leaves(stored)).keys() <= added_since  # added after it was trained
    assert range_problems(upgraded, TrainConfig) == []
    # a config from before those settings gets what its run had: no init, a constant rate
    older = {**stored, "optim": {k: stored["optim"][k] for k in ("lr", "eps")}}
    older.pop("init_from")
    upgraded = upgrade_config(older)
    assert upgraded.init_from is None and upgraded.optim.lr_end is None


def test_an_older_config_gets_the_values_its_run_had_in_effect():
    stored = torch.load(SHIPPED["dqn_houseexpo"], weights_only=True)["config"]
    env = {k: v for k, v in stored["env"].items() if k not in ("planner_hint", "frontier_field")}
    loss = {k: v for k, v in stored["loss"].items() if k not in ("demo_weight", "demo_margin")}
    model = {k: v for k, v in stored["model"].items() if k != "action_mask"}
    older = {**stored, "env": env, "loss": loss, "model": model}
    upgraded = upgrade_config(older)
    assert not upgraded.env.planner_hint.enabled and not upgraded.env.frontier_field.enabled
    assert upgraded.env.frontier_field.progress_coef == 0.0
    assert upgraded.loss.demo_weight == 0.0 and not upgraded.model.action_mask
    assert upgraded.env.sim == stored["env"]["sim"]
    assert range_problems(upgraded, TrainConfig) == []


@pytest.mark.parametrize("lambda_, enabled", [(0.0, False), (1.0, True)])
def test_an_older_apf_weight_becomes_its_switch_and_new_configs_upgrade_unchanged(lambda_, enabled):
    stored = json.loads((ROOT / "tests" / "data" / "old_policy_config.json").read_text())
    stored["env"]["apf"]["lambda_"] = lambda_
    stored["env"]["global_map"], stored["env"]["global_encoding"] = False, "layers"
    upgraded = upgrade_config(stored)
    assert upgraded.env.apf.enabled is enabled and upgraded.env.apf.lambda_ == lambda_
    assert not upgraded.env.global_map.enabled and upgraded.env.global_map.encoding == "layers"
    again = upgrade_config(OmegaConf.to_container(upgraded))
    assert OmegaConf.to_container(again) == OmegaConf.to_container(upgraded)


def test_the_env_group_has_one_node_per_registered_transform_with_its_defaults():
    env = OmegaConf.structured(TrainConfig).env
    for name, entry in TRANSFORMS.items():
        defaults = OmegaConf.to_container(OmegaConf.structured(entry.settings))
        node = OmegaConf.to_container(env[name])
        assert node.pop("enabled") is (name == "global_map")  # the reference paper's default
        assert node == defaults
    assert OBSERVATION_SETTINGS == (
        "frames",
        "global_map.enabled",
        "global_map.encoding",
        "global_map.connectivity",
        "frontier_field.enabled",
        "frontier_field.block",
        "frontier_field.min_frontier_cells",
        "planner_hint.enabled",
        "planner_hint.planner",
        "planner_hint.block",
        "planner_hint.min_cluster_cells",
    )


def test_a_stored_config_the_schema_does_not_know_is_refused():
    with pytest.raises(ConfigError, match="warp_drive"):
        upgrade_config({"env": {"warp_drive": True}})
