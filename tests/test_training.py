"""The training pipeline: compact replay, checkpoints, a run that resumes (the config's checks:
tests/test_config.py)."""

import os
import shlex
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torchrl.collectors import Collector
from torchrl.data.postprocs import MultiStep

from explore.agents.checkpoint import (
    POLICY_FORMAT,
    REPLAY_DIR,
    CheckpointError,
    load_checkpoint,
    load_replay,
    read_checkpoint,
    save_checkpoint,
    save_replay,
)
from explore.agents.dqn import make_buffer, make_collector, make_explorer, make_q_actor
from explore.agents.replay import CompactTransitions, bytes_per_transition
from explore.contract import OBSERVATION_KEY
from explore.evaluation.metrics import coverage_auc
from explore.evaluation.protocol import run_episodes
from explore.pipeline import make_env, make_maps, observation_levels, planner_hint_channel
from explore.training import resumed_config, train
from explore.training.learner import learner_tensors, make_learner, save_learner
from explore.training.loop import learn
from explore.training.periodic_eval import evaluate, make_eval_env
from explore.training.resume import resume_command
from explore.training.schedule import Schedule

ROOT = Path(__file__).resolve().parents[1]


def smoke_config(*overrides: str):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose(config_name="smoke", overrides=list(overrides))


@pytest.fixture(scope="module")
def collected():
    """Two batches of transitions from the composed env under random actions."""
    cfg = smoke_config()
    env = make_env(cfg.env, make_maps(cfg.env), seed=0)
    collector = Collector(env, None, frames_per_batch=8 * 50, total_frames=8 * 100)
    data = torch.cat([batch.reshape(-1) for batch in collector])
    collector.shutdown()
    return data


def test_compact_transitions_rebuild_both_observations_exactly(collected):
    transform = CompactTransitions(tuple(collected[OBSERVATION_KEY].shape[-3:]))
    rebuilt = transform(transform.inv(collected.clone()))
    assert torch.equal(rebuilt[OBSERVATION_KEY], collected[OBSERVATION_KEY])
    assert torch.equal(rebuilt["next", OBSERVATION_KEY], collected["next", OBSERVATION_KEY])
    for key in ["action", ("next", "reward"), ("next", "done"), ("next", "terminated")]:
        assert torch.equal(rebuilt[key], collected[key])


def test_n_step_transitions_keep_their_full_next_observation(collected):
    batched = collected.reshape(8, -1)
    n_step = MultiStep(gamma=0.9, n_steps=3)(batched.clone()).reshape(-1)
    transform = CompactTransitions(tuple(collected[OBSERVATION_KEY].shape[-3:]), shifted_next=False)
    rebuilt = transform(transform.inv(n_step.clone()))
    assert torch.equal(rebuilt["next", OBSERVATION_KEY], n_step["next", OBSERVATION_KEY])
    assert torch.equal(rebuilt["steps_to_next_obs"], n_step["steps_to_next_obs"])
    assert not torch.equal(n_step["next", OBSERVATION_KEY], collected["next", OBSERVATION_KEY])


def test_a_stored_transition_takes_at_most_10_kb(collected):
    cfg = smoke_config()
    buffer = make_buffer(cfg.buffer, tuple(collected[OBSERVATION_KEY].shape[-3:]), 4)
    buffer.extend(collected)
    stored = buffer.storage.get(torch.arange(len(buffer)))
    assert bytes_per_transition(stored) <= 10 * 1024
    sample = buffer.sample()
    assert sample[OBSERVATION_KEY].shape[1:] == collected[OBSERVATION_KEY].shape[1:]


def test_save_replay_makes_its_folder_and_reads_back_the_same_transitions(collected, tmp_path):
    cfg = smoke_config()
    shape = tuple(collected[OBSERVATION_KEY].shape[-3:])
    buffer = make_buffer(cfg.buffer, shape, 4)
    buffer.extend(collected)
    folder = tmp_path / "run" / "checkpoints" / REPLAY_DIR  # before any checkpoint made its parent
    size, _ = save_replay(buffer, folder)
    assert size > 0 and sorted(p.name for p in folder.parent.iterdir()) == [REPLAY_DIR]
    restored = make_buffer(cfg.buffer, shape, 4)
    assert load_replay(restored, folder) and len(restored) == len(buffer)
    index = torch.arange(len(buffer))
    assert (restored.storage.get(index) == buffer.storage.get(index)).all()  # packed as stored


def test_every_learner_tensor_is_on_the_configured_device(collected):
    cfg = smoke_config("device=cpu")
    device = torch.device(cfg.device)
    learner = make_learner(cfg, make_env(cfg.env, make_maps(cfg.env), seed=0))
    learner.buffer.extend(collected)
    figures = learn(learner, cfg)  # gradient steps: the optimiser's state exists
    assert figures["train/loss"] > 0
    tensors = learner_tensors(learner)
    for part in ("value_network_params", "target_value_network_params", "optimizer", "replay"):
        assert any(part in name for name in tensors), part
    assert {name: t.device for name, t in tensors.items() if t.device != device} == {}
    assert next(learner.explorer.parameters()).device == device
    assert learner.buffer.sample()[OBSERVATION_KEY].device == device


def test_checkpoint_of_another_network_is_refused(tmp_path):
    config = OmegaConf.to_container(smoke_config())
    state = {"config": config, "loss": {}, "optimizer": {}}
    path = save_checkpoint(tmp_path / "c.pt", state)
    with pytest.raises(ValueError, match="model"):
        load_checkpoint(path, smoke_config("model.hidden=64"))


def _policy_file(tmp_path, cfg):
    """An exported policy of ``cfg``'s network with random weights, and those weights."""
    env = make_env(cfg.env, make_maps(cfg.env), seed=0)
    weights = {k: torch.randn_like(v) for k, v in make_q_actor(cfg.model, env).state_dict().items()}
    state = {"format": POLICY_FORMAT, "q_network": weights, "config": OmegaConf.to_container(cfg)}
    return save_checkpoint(tmp_path / "policy.pt", state), weights, env


def test_init_from_starts_both_networks_from_the_policy_and_nothing_else(tmp_path):
    path, weights, env = _policy_file(tmp_path, smoke_config())
    learner = make_learner(smoke_config(f"init_from={path}"), env)
    assert all(torch.equal(v, weights[k]) for k, v in learner.actor.state_dict().items())
    online = learner.loss.value_network_params.flatten_keys()
    target = learner.loss.target_value_network_params.flatten_keys()
    assert all(torch.equal(online[k], target[k]) for k in online.keys())
    assert learner.frames == learner.updates == 0 and len(learner.buffer) == 0
    fresh = make_learner(smoke_config(), env)
    assert not any(torch.equal(v, weights[k]) for k, v in fresh.actor.state_dict().items())


def test_init_from_a_policy_of_another_network_names_the_mismatch(tmp_path):
    path, _, env = _policy_file(tmp_path, smoke_config())
    with pytest.raises(CheckpointError, match=r"init_from: .* model"):
        make_learner(smoke_config(f"init_from={path}", "model.hidden=64"), env)


def test_failed_checkpoint_write_keeps_the_previous_one(tmp_path, monkeypatch):
    path = save_checkpoint(tmp_path / "c.pt", {"frames": 1})

    def broken_save(obj, f):
        Path(f).write_bytes(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError):
        save_checkpoint(path, {"frames": 2})
    assert torch.load(path, weights_only=True) == {"frames": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.pt"]


def test_the_periodic_evaluation_averages_every_start_pose(tmp_path):
    cfg = smoke_config(f"checkpoint.dir={tmp_path}", "eval.starts=2")
    env = make_eval_env(cfg)
    learner = make_learner(cfg, make_env(cfg.env, make_maps(cfg.env), seed=0))
    figures = evaluate(learner, cfg, env)
    index = torch.arange(env.batch_size[0])
    single = [
        coverage_auc(run_episodes(learner.actor, env, index, seed, cfg.eval.steps).coverage)
        for seed in (0, 1)
    ]
    assert not torch.equal(single[0], single[1])  # the two starts make different episodes
    assert figures["eval/coverage_auc"] == pytest.approx(torch.cat(single).mean().item())
    assert learner.best_auc == figures["eval/coverage_auc"] and (tmp_path / "best.pt").is_file()


def resumed_smoke_config(*overrides: str):
    """What ``train.py --config-name smoke OVERRIDES`` trains with (a resume: its checkpoint's
    config, changed by ``overrides``)."""
    return resumed_config(smoke_config(*overrides), overrides)[0]


@pytest.mark.slow
def test_smoke_training_runs_then_resumes_from_its_checkpoint(tmp_path):
    # the learning rate anneals from 2.5e-4 to 1e-5 over 4096 frames, across the resume
    first = (f"checkpoint.dir={tmp_path}", "optim.lr_end=1e-5", "optim.lr_annealing_frames=4096")
    cfg = smoke_config(*first)
    figures = train(cfg, tmp_path)
    assert 0.0 < figures["eval/coverage_200"] <= 1.0
    assert figures["train/lr"] == pytest.approx(2.5e-4 - (2.5e-4 - 1e-5) * 2048 / 4096)
    state = torch.load(tmp_path / "last.pt", weights_only=True)
    assert state["frames"] == cfg.total_frames and state["updates"] > 0
    # the resume names neither the annealing nor the checkpoint folder: the checkpoint has them
    resumed = resumed_smoke_config(f"resume={tmp_path / 'last.pt'}", "total_frames=2560")
    train(resumed, tmp_path)
    state = torch.load(tmp_path / "last.pt", weights_only=True)
    assert state["frames"] == 2560
    assert state["optimizer"]["param_groups"][0]["lr"] == pytest.approx(
        2.5e-4 - (2.5e-4 - 1e-5) * 2560 / 4096
    )


def _stored_run(tmp_path, *overrides: str) -> Path:
    """A training checkpoint of an untrained smoke run with ``overrides``, at
    ``<tmp_path>/run/checkpoints/last.pt``."""
    folder = tmp_path / "run" / "checkpoints"
    cfg = smoke_config(f"checkpoint.dir={folder}", *overrides)
    learner = make_learner(cfg, make_env(cfg.env, make_maps(cfg.env), seed=0))
    return save_learner(learner, cfg, "last.pt")


def test_a_resume_continues_the_run_as_configured_and_names_what_it_changes(tmp_path):
    path = _stored_run(tmp_path, "env.num_envs=4", "total_frames=4096", "seed=3")
    run, changed = resumed_config(smoke_config(f"resume={path}"), [f"resume={path}"])
    assert (run.env.num_envs, run.total_frames, run.seed) == (4, 4096, 3)
    assert changed == [] and run.resume == str(path)
    assert run.checkpoint.dir == str(path.parent)  # it writes next to what it continues
    overrides = [f"resume={path}", "total_frames=8192", "updates_per_batch=3"]
    run, changed = resumed_config(smoke_config(*overrides), overrides)
    assert (run.env.num_envs, run.total_frames, run.updates_per_batch) == (4, 8192, 3)
    assert changed == [
        "total_frames: checkpoint 4096, now 8192",
        "updates_per_batch: checkpoint 2, now 3",
    ]
    # a group named on the command line replaces the checkpoint's group
    overrides = [f"resume={path}", "model=qnet_small"]
    run, changed = resumed_config(smoke_config(*overrides), overrides)
    assert run.model.hidden == 128 and run.env.num_envs == 4
    assert "model.hidden: checkpoint 256, now 128" in changed


def test_the_resume_command_continues_from_the_checkpoint_alone():
    assert shlex.split(resume_command("runs/x y/last.pt")) == [
        "python",
        "train.py",
        "resume=runs/x y/last.pt",
    ]


@pytest.mark.slow
def test_a_run_killed_with_sigkill_resumes_losing_at_most_one_interval(tmp_path):
    overrides = [
        f"checkpoint.dir={tmp_path}",
        f"hydra.run.dir={tmp_path / 'run'}",
        "total_frames=100000",
        "checkpoint.interval_frames=256",
    ]
    process = subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), "--config-name", "smoke", *overrides],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    checkpoint = tmp_path / "last.pt"
    deadline = time.time() + 240
    while time.time() < deadline and not (
        checkpoint.exists() and torch.load(checkpoint, weights_only=True)["frames"] >= 1024
    ):
        time.sleep(0.5)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    frames = torch.load(checkpoint, weights_only=True)["frames"]
    assert frames >= 1024
    train(resumed_smoke_config(f"resume={checkpoint}", f"total_frames={frames + 512}"), tmp_path)
    assert torch.load(checkpoint, weights_only=True)["frames"] == frames + 512


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["multi", "ray"])
def test_scale_out_collectors_deliver_whole_batches(backend):
    cfg = smoke_config(f"collector.backend={backend}", "collector.num_workers=2")
    maps = make_maps(cfg.env)
    probe = make_env(cfg.env, maps)
    actor = make_q_actor(cfg.model, probe)
    explorer, _ = make_explorer(cfg.exploration, actor, probe)
    if backend == "ray":
        ray = pytest.importorskip("ray")
        ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True)
    try:
        collector = make_collector(
            cfg.collector, partial(make_env, cfg.env, maps), explorer, 4 * 256, 0
        )
        batches = [batch for batch in collector]
        collector.shutdown()
    finally:
        if backend == "ray":
            ray.shutdown()
    assert sum(b.numel() for b in batches) == 4 * 256
    assert all(b.reshape(-1)[OBSERVATION_KEY].shape[1:] == (5, 64, 64) for b in batches)


def _start_smoke_run(*overrides: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), "--config-name", "smoke", *overrides],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


@pytest.mark.slow
def test_sigint_finishes_the_batch_writes_last_pt_and_resumes_in_the_same_directory(tmp_path):
    run = tmp_path / "run"
    # checkpoints by frames come only at the end: last.pt can only come from the signal
    process = _start_smoke_run(
        f"hydra.run.dir={run}", "total_frames=100000", "checkpoint.interval_frames=100000"
    )
    log = run / "dqn" / "scalars" / "train" / "epsilon.csv"
    deadline = time.time() + 240
    while time.time() < deadline and not (log.is_file() and len(log.read_text().splitlines()) > 2):
        time.sleep(0.5)
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=240)
    assert process.returncode == 130, output
    last = run / "checkpoints" / "last.pt"
    # the checkpoint alone continues the run (its directory follows from the checkpoint's)
    assert f"resume with: python train.py resume={last}\n" in output
    assert f"resume={last}" in (run / "train.log").read_text()  # the log holds what was printed
    frames = read_checkpoint(last)["frames"]
    assert 0 < frames < 100000
    assert log.read_text().splitlines()[0] == "frames,train/epsilon"  # a CSV header
    # resuming writes into the run's own directory, not a new one, and names what it changes
    resumed = _start_smoke_run(f"resume={last}", f"total_frames={frames + 256}")
    output, _ = resumed.communicate(timeout=240)
    assert resumed.returncode == 0, output
    changed = f"changed on this command line: total_frames: checkpoint 100000, now {frames + 256}"
    assert changed in output
    continued = OmegaConf.load(run / ".hydra" / "config.yaml")  # what the resume ran with
    assert continued.checkpoint.interval_frames == 100000 and continued.total_frames == frames + 256
    assert "evaluate it with: python eval.py 'policies=[" in output
    assert read_checkpoint(last)["frames"] == frames + 256
    rows = log.read_text().splitlines()
    assert rows[0] == "frames,train/epsilon" and rows.count(rows[0]) == 1
    assert int(rows[-1].split(",")[0]) == frames + 256


def test_the_planner_hint_channel_is_rebuilt_not_stored():
    overrides = ("env.frontier_field.enabled=true", "env.planner_hint.enabled=true")
    cfg = smoke_config(*overrides)
    env = make_env(cfg.env, make_maps(cfg.env), seed=0)
    collector = Collector(env, None, frames_per_batch=8 * 20, total_frames=8 * 20)
    data = next(iter(collector)).reshape(-1)
    collector.shutdown()
    shape = tuple(data[OBSERVATION_KEY].shape[-3:])
    assert shape[0] == 7  # 4 frames, global map, frontier field, planner hint
    levels = observation_levels(env)
    assert levels == (3, 3, 3, 3, 6, 5, 4)
    hinted = CompactTransitions(shape, hint_channel=planner_hint_channel(cfg.env), levels=levels)
    stored = hinted.inv(data.clone())
    rebuilt = hinted(stored)
    assert torch.equal(rebuilt[OBSERVATION_KEY], data[OBSERVATION_KEY])
    assert torch.equal(rebuilt["next", OBSERVATION_KEY], data["next", OBSERVATION_KEY])
    assert bytes_per_transition(stored) <= 10_000  # frames 5 x 820 B, 2 x 2 global x 1,366 B
    full = CompactTransitions(shape, levels=levels).inv(data.clone())
    # the hint channels of both observations, 64 x 64 at 4 values: 4 pixels a byte
    assert bytes_per_transition(full) - bytes_per_transition(stored) == 2 * 64 * 64 // 4
    with pytest.raises(ValueError, match="is not the planner hint"):
        CompactTransitions(shape, hint_channel=5).inv(data.clone())  # the frontier field


def test_last_pt_is_due_by_frames_or_by_wall_time():
    cfg = smoke_config("checkpoint.interval_frames=1024", "checkpoint.interval_minutes=10")
    schedule = Schedule(cfg, frames=0)
    assert not schedule.checkpoint_due(512)
    assert schedule.checkpoint_due(1024) and not schedule.checkpoint_due(1536)
    schedule.last_save -= 10 * 60  # ten minutes later, still short of 2048 frames
    assert schedule.checkpoint_due(1792) and schedule.next_checkpoint == 2048
    assert schedule.evaluation_due(1024) and not schedule.evaluation_due(1280)


@pytest.mark.slow
def test_save_replay_lets_a_resumed_run_keep_its_buffer(tmp_path):
    ckpt = tmp_path / "run" / "checkpoints"  # not there yet, as in a fresh run's directory
    cfg = smoke_config(f"checkpoint.dir={ckpt}", "checkpoint.save_replay=true")
    train(cfg, tmp_path)
    resumed = resumed_smoke_config(
        f"resume={ckpt / 'last.pt'}", f"total_frames={cfg.total_frames + 256}"
    )
    assert resumed.checkpoint.save_replay  # the run's own setting
    train(resumed, tmp_path)
    buffer = make_buffer(cfg.buffer, (5, 64, 64), 4, levels=(3, 3, 3, 3, 6))
    assert load_replay(buffer, ckpt / REPLAY_DIR)
    assert len(buffer) == cfg.total_frames + 256  # the first run's transitions, then 256 more
    assert buffer.sample()[OBSERVATION_KEY].shape[1:] == (5, 64, 64)
    other = make_buffer(cfg.buffer, (5, 64, 64), 4, levels=(3, 3, 3, 3, 16))  # 4-bit globals
    with pytest.raises(CheckpointError, match="global: 1366 bytes, expected 2048"):
        load_replay(other, ckpt / REPLAY_DIR)
