"""What train.py refuses before it writes anything: the official test split, an unreadable or
mismatched checkpoint, a missing policy; and what it says at the end of a run."""

import logging
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from explore.config import TrainConfig, train_config_problems, upgrade_config
from explore.maps.houseexpo import read_ids
from explore.pipeline import make_env, make_maps
from explore.training.checks import CheckTrainConfig, training_problems
from explore.training.learner import make_learner, save_learner
from explore.training.report import eval_command
from explore.training.schedule import collector_frames

ROOT = Path(__file__).resolve().parents[1]


def config(name: str, *overrides: str, hydra: bool = False):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides), return_hydra_config=hydra)


def split_problems(*overrides: str) -> list[str]:
    return [
        p
        for p in train_config_problems(config("train", "env=houseexpo", *overrides))
        if "official test split" in p
    ]


@pytest.mark.parametrize(
    "override", ["env.id_file=map_id_test", "env.eval_id_file=small_medium_test_100"]
)
def test_a_test_split_list_is_refused_for_training_and_for_choosing_checkpoints(override):
    (problem,) = split_problems(override)
    assert problem.startswith(override.replace("=", "='") + "'")
    assert "eval.py evaluates on the test split" in problem


@pytest.mark.parametrize("key", ["env.id_file", "env.eval_id_file"])
def test_an_id_file_is_checked_by_content_not_by_name(tmp_path, key):
    train, test = read_ids("map_id_train"), read_ids("map_id_test")
    mixed = tmp_path / "my_houses.txt"
    mixed.write_text("\n".join([*train[:5], test[7], *train[5:8]]) + "\n")
    (problem,) = split_problems(f"{key}={mixed}")
    assert "holds 1 houses" in problem and test[7] in problem
    clean = tmp_path / "map_id_test_free.txt"
    clean.write_text("\n".join(train[:8]) + "\n")
    assert split_problems(f"{key}={clean}") == []


def test_the_default_houseexpo_lists_are_not_refused():
    assert split_problems() == []


def _truncated_checkpoint(tmp_path) -> Path:
    cfg = config("smoke", f"checkpoint.dir={tmp_path / 'run' / 'checkpoints'}")
    path = save_learner(make_learner(cfg, make_env(cfg.env, make_maps(cfg.env))), cfg, "last.pt")
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    return path


def test_a_truncated_checkpoint_gets_one_whole_message_and_exit_2(tmp_path, capsys):
    path = _truncated_checkpoint(tmp_path)
    with pytest.raises(SystemExit) as stop:
        CheckTrainConfig().on_run_start(config("smoke", f"resume={path}", hydra=True))
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0] == "invalid config:" and len(lines) == 2
    assert lines[1].strip().startswith(f"resume='{path}': {path} is truncated or corrupted")
    assert lines[1].endswith(")")  # whole, not cut mid-word


@pytest.mark.slow
def test_a_truncated_checkpoint_leaves_its_run_directory_as_it_was(tmp_path):
    path = _truncated_checkpoint(tmp_path)
    run = subprocess.run(
        [sys.executable, "train.py", f"resume={path}"], cwd=ROOT, capture_output=True, text=True
    )
    assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 2 and not run.stdout
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["checkpoints"]


def test_a_resume_may_not_change_the_network_nor_start_from_a_missing_file(tmp_path):
    path = _truncated_checkpoint(tmp_path).with_name("whole.pt")
    cfg = config("smoke", f"checkpoint.dir={path.parent}")
    save_learner(make_learner(cfg, make_env(cfg.env, make_maps(cfg.env))), cfg, path.name)
    overrides = [f"resume={path}", "model.hidden=64"]
    (problem,) = training_problems(config("smoke", *overrides), overrides)
    assert problem.startswith(f"resume='{path}': resume: {path} does not match the config")
    assert "model: checkpoint" in problem
    assert training_problems(config("smoke", f"resume={path}"), [f"resume={path}"]) == []
    missing = ["resume=/nonexistent/last.pt"]
    (problem,) = training_problems(config("smoke", *missing), missing)
    assert problem == "resume='/nonexistent/last.pt': no checkpoint or policy file at " + (
        "/nonexistent/last.pt"
    )
    (problem,) = training_problems(config("smoke", "init_from=dqn_mars"))
    assert problem.startswith("init_from='dqn_mars': policy 'dqn_mars' is neither a shipped")


def test_the_run_ends_with_the_command_that_evaluates_its_checkpoint(tmp_path):
    best = tmp_path / "run" / "checkpoints" / "best.pt"
    houseexpo = shlex.split(eval_command(config("hinted"), best))
    assert houseexpo == [
        "python",
        "eval.py",
        f"policies=[{best},nearest_frontier]",
        "env=houseexpo",
        "maps.id_file=small_medium_train_200",
    ]
    smoke = shlex.split(eval_command(config("smoke"), best))
    assert smoke[3:] == ["maps.num_maps=4"]  # its held-out plans: the first 4 of the default seed


def test_the_collector_gathers_whole_batches_and_says_so_once(caplog):
    with caplog.at_level(logging.INFO, logger="explore.training.schedule"):
        assert collector_frames(2048, 0, 256) == 2048
        assert not caplog.records
        assert collector_frames(600_000, 0, 1024) == 586 * 1024
        assert collector_frames(600_000, 300 * 1024, 1024) == 286 * 1024
    assert len(caplog.records) == 2 and "ends at 600064 frames" in caplog.records[0].getMessage()


def test_a_checkpoint_that_stored_the_removed_demos_group_still_reads():
    stored = {"demos": {"pretrain_updates": 0, "lookahead_actions": []}, "seed": 4}
    upgraded = upgrade_config(stored)
    assert upgraded.seed == 4 and "demos" not in upgraded


def test_the_config_module_imports_neither_the_policies_nor_the_training_package():
    code = "import sys, explore.config; print(sorted(m for m in sys.modules if m.startswith(("
    code += "'explore.policies', 'explore.training'))))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr
    assert "demos" not in TrainConfig.__dataclass_fields__


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_a_device_torch_cannot_use_is_refused():
    problems = train_config_problems(config("smoke", "device=cuda", "env.device=gpu"))
    assert problems == [
        "device='cuda': torch sees no CUDA device on this machine",
        "env.device='gpu' is not a torch device (cpu, cuda, cuda:1, ...)",
    ]
