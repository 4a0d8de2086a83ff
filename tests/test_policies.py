"""Exported and shipped policies: same actions as the checkpoint they come from, clear errors."""

import pytest
import torch
from hydra import compose, initialize_config_dir
from test_eval import CONFIGS, write_checkpoint

from explore.agents.checkpoint import CheckpointError, read_checkpoint
from explore.agents.goal_policy import is_goal_policy
from explore.pipeline import eval_env_config, make_maps
from explore.policies import SHIPPED, export_policy, load_policy, load_q_actor, resolve_policy


def eval_env_cfg():
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose(config_name="train", overrides=["env.num_maps=2"])
    return eval_env_config(cfg.env, 10), make_maps(cfg.env, "train")


def test_exported_policy_gives_the_checkpoints_q_values(tmp_path):
    checkpoint = write_checkpoint(tmp_path / "last.pt")
    exported = export_policy(checkpoint, tmp_path / "policy.pt")
    assert exported.stat().st_size < checkpoint.stat().st_size / 1.5
    env_cfg, maps = eval_env_cfg()
    actor_a, env = load_q_actor(checkpoint, env_cfg, maps, num_envs=2)
    actor_b, _ = load_q_actor(exported, env_cfg, maps, num_envs=2)
    td = env.reset()
    torch.testing.assert_close(actor_a(td.clone())["action_value"], actor_b(td)["action_value"])


def test_not_a_policy_file_is_named(tmp_path):
    bad = tmp_path / "bad.pt"
    torch.save({"weights": 1}, bad)
    with pytest.raises(
        ValueError, match="bad.pt is neither a train.py checkpoint nor an exported policy"
    ):
        export_policy(bad, tmp_path / "out.pt")
    env_cfg, maps = eval_env_cfg()
    with pytest.raises(ValueError, match="neither a train.py checkpoint nor an exported policy"):
        load_q_actor(bad, env_cfg, maps)
    with pytest.raises(FileNotFoundError, match="neither a shipped policy"):
        resolve_policy(str(tmp_path / "missing.pt"))


@pytest.mark.parametrize("name", sorted(n for n in SHIPPED if not is_goal_policy(SHIPPED[n])))
def test_shipped_policy_loads_acts_and_has_a_model_card(name):
    env_cfg, maps = eval_env_cfg()
    actor, env = load_q_actor(name, env_cfg, maps, num_envs=2)
    td = env.rollout(5, actor, break_when_any_done=False)
    assert td["action"].shape == (2, 5)
    card = SHIPPED[name].with_suffix(".md").read_text()
    for field in ("frames", "wall time", "hardware", "seed", "python train.py", "python eval.py"):
        assert field in card.lower()
    # the card states the training the file itself holds
    state = read_checkpoint(SHIPPED[name])
    assert f"Frames: {state['frames']:,}. Gradient updates: {state['updates']:,}." in card


@pytest.mark.parametrize("name", sorted(n for n in SHIPPED if is_goal_policy(SHIPPED[n])))
def test_shipped_goal_policy_loads_explores_and_has_a_model_card(name):
    policy, env = load_policy(name, num_envs=2)
    td = env.rollout(40, policy, break_when_any_done=False)
    assert td["action"].shape == (2, 40) and (td["next", "coverage"][:, -1] > 0.05).all()
    card = SHIPPED[name].with_suffix(".md").read_text()
    for field in ("decisions", "wall time", "hardware", "seed", "explore.training.goal"):
        assert field in card.lower()
    figures = torch.load(SHIPPED[name], weights_only=True)["figures"]
    assert f"Decisions: {figures['decisions']:,}. Gradient updates: {figures['updates']:,}." in card


def test_unreadable_files_get_one_message_naming_them(tmp_path):
    random_bytes = tmp_path / "random.pt"
    random_bytes.write_bytes(bytes(range(256)) * 8)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(write_checkpoint(tmp_path / "last.pt").read_bytes()[:5000])
    for path in (random_bytes, truncated):
        with pytest.raises(CheckpointError, match=path.name) as error:
            read_checkpoint(path)
        assert "weights_only" not in str(error.value)  # never a hint to load unsafely
