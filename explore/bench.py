"""``python -m explore.bench``: throughput and memory figures of the simulator, as JSON.

Figures (one JSON object on stdout, progress on stderr):

* ``base_env``: :class:`~explore.envs.GridExplorerEnv` steps per second for each batch size, on
  each device, stepping through TorchRL's ``step_and_maybe_reset`` (what a collector calls) with
  uniform random actions; ``reset_ms`` for a full reset and ``partial_reset_ms`` for one row
  (``partial_reset_own_ms``: the env's own ``_reset`` of that row alone, without TorchRL's merge
  of the returned keys into every row, which is most of ``partial_reset_ms`` at large B);
  ``state_bytes_per_env`` for the env's own tensors per batch row. ``--kernel`` picks its step
  kernel (default ``auto``: the fused numba kernel on CPU); the composed envs below always use
  the default.
* ``full_env``: the composed training env of ``configs/env/procedural.yaml`` (CatFrames,
  GlobalMapTransform and APFRewardTransform on, ``apf.enabled=true``) at B=256;
  ``full_env_frontier_field`` the same with the FrontierFieldTransform and its progress reward,
  ``full_env_planner_hint`` with the PlannerHintTransform too (its default planner,
  ``greedy_frontier``), ``full_env_nearest_hint`` with ``nearest_frontier`` as the hint's
  planner (the shipped ``dqn_houseexpo``'s observation);
  ``full_env_map_prediction_every_10_staggered`` the frontier field's env with the
  MapPredictionTransform too (``predicted_map``, not observed), every row predicted again once
  every 10 steps, the rows taking turns (about B / 10 rows a step).
* ``gym_vector``: the gymnasium vector env (:class:`~explore.envs.gym_vector.
  GridExplorerVectorEnv`, numpy in and out, same-step autoreset) at B=256 beside the TorchRL env
  it steps (``torchrl_steps_per_s``: its ``torchrl_env``, the composed training env with the
  reference paper's observation and no reward shaping, through ``step_and_maybe_reset``), their
  steps interleaved on the same maps and actions; ``ratio`` = gymnasium / TorchRL steps/s.
* ``training``: the default ``configs/train.yaml`` loop (collector, prioritized replay,
  Double DQN updates) for a few batches after warm-up: frames collected per second (collection
  only), gradient updates per second, the milliseconds of an update and of sampling (and
  unpacking) one batch alone, and replay bytes per stored transition; ``--train-overrides``
  measures it for another config (``model=qnet_small``).

The default is a quick pass (a few minutes on a 2-core CPU); ``--full`` measures every batch size
over more steps. JSON goes to stdout alone (and to ``--out FILE``); progress and logs go to
stderr. Speed figures are not tests: run this on an otherwise idle machine and report the
command.
"""

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase

from explore.agents.dqn import (
    learn_step,
    make_buffer,
    make_collector,
    make_explorer,
    make_loss,
    make_optimizer,
    make_q_actor,
)
from explore.agents.replay import bytes_per_transition
from explore.config import validate_train_config
from explore.contract import OBSERVATION_KEY
from explore.envs import GridExplorerEnv
from explore.envs.gym_vector import GridExplorerVectorEnv
from explore.maps import procedural_mapset
from explore.memory import keep_freed_memory
from explore.pipeline import make_env, make_maps, observation_levels, planner_hint_channel
from explore.sim.kernels import KERNELS
from explore.threads import use_threads


def _timed_steps(env, steps: int, warmup: int = 3) -> float:
    """Seconds per ``step_and_maybe_reset`` call, median over ``steps`` calls."""
    generator = torch.Generator().manual_seed(0)
    num = env.batch_size[0]
    actions = torch.randint(3, (steps + warmup, num), generator=generator).to(env.device)
    td = env.reset()
    times = []
    for i in range(steps + warmup):
        td["action"] = actions[i]
        start = time.perf_counter()
        _, td = env.step_and_maybe_reset(td)
        if env.device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    times = sorted(times[warmup:])
    return times[len(times) // 2]


def _state_bytes(env: GridExplorerEnv) -> int:
    tensors = [v for v in vars(env).values() if isinstance(v, torch.Tensor)]
    per_row = sum(t.numel() * t.element_size() for t in tensors if t.shape[:1] == env.batch_size)
    observation = env.reset()
    assert isinstance(observation, TensorDictBase)
    out = sum(v.numel() * v.element_size() for v in observation.values(True, True))
    return (per_row + out) // env.batch_size[0]


def bench_base_env(maps, batch_sizes, steps: int, device: str, kernel: str = "auto") -> dict:
    """Steps/s, reset cost and memory of the base env for each batch size on ``device``."""
    results = {}
    for num in batch_sizes:
        env = GridExplorerEnv(maps, batch_size=num, device=device, seed=0, kernel=kernel)
        seconds = _timed_steps(env, steps)
        start = time.perf_counter()
        env.reset()
        reset_ms = (time.perf_counter() - start) * 1e3
        td = env.reset()
        reset_mask = torch.zeros(num, 1, dtype=torch.bool, device=env.device)
        reset_mask[0] = True
        td["_reset"] = reset_mask
        start = time.perf_counter()
        env.reset(td)
        partial_ms = (time.perf_counter() - start) * 1e3
        del td  # nobody keeps a belief view, as in training: no copy-on-write below
        request = TensorDict({"_reset": reset_mask}, batch_size=(num,), device=env.device)
        start = time.perf_counter()
        env._reset(request)  # the env's own work, without TorchRL's merge into every row
        partial_own_ms = (time.perf_counter() - start) * 1e3
        results[str(num)] = {
            "steps_per_s": round(num / seconds),
            "step_ms": round(seconds * 1e3, 3),
            "reset_ms": round(reset_ms, 2),
            "partial_reset_ms": round(partial_ms, 2),
            "partial_reset_own_ms": round(partial_own_ms, 2),
            "state_bytes_per_env": _state_bytes(env),
        }
        print(f"base env {device} {env.kernel} B={num}: {results[str(num)]}", file=sys.stderr)
    return results


def _train_config(overrides: list[str]) -> DictConfig:
    """``configs/train.yaml`` with ``overrides``, checked like ``python train.py`` checks it."""
    configs = Path(__file__).resolve().parents[1] / "configs"
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name="train", overrides=overrides)
    validate_train_config(cfg)
    return cfg


#: the frontier field and its progress reward (the shipped policy's observation and reward)
FIELD_OVERRIDES = ["env.frontier_field.enabled=true", "env.frontier_field.progress_coef=1.0"]
#: and the planner hint, its default planner
HINT_OVERRIDES = [*FIELD_OVERRIDES, "env.planner_hint.enabled=true"]
#: and the hint of the planner over real moves (the shipped dqn_houseexpo's observation)
NEAREST_HINT_OVERRIDES = [*HINT_OVERRIDES, "env.planner_hint.planner=nearest_frontier"]
#: the frontier field's env and the map prediction, each row refreshed once every 10 steps in turn
PREDICTION_OVERRIDES = [
    *FIELD_OVERRIDES,
    "env.map_prediction.enabled=true",
    "env.map_prediction.every_k_steps=10",
]


def bench_full_env(num: int, steps: int, device: str, overrides: tuple[str, ...] = ()) -> dict:
    """Steps/s of the composed training env with the reference paper's transforms on, plus
    ``overrides``."""
    cfg = _train_config(
        [f"env.num_envs={num}", "env.apf.enabled=true", f"env.device={device}", *overrides]
    )
    env = make_env(cfg.env, procedural_mapset(64, seed=0), seed=0)
    seconds = _timed_steps(env, steps)
    result = {"steps_per_s": round(num / seconds), "step_ms": round(seconds * 1e3, 3)}
    print(f"full env {device} B={num} {' '.join(overrides)}: {result}", file=sys.stderr)
    return result


def bench_gym_vector(maps, num: int, steps: int, device: str, warmup: int = 3) -> dict:
    """Steps/s of the gymnasium vector env and of the TorchRL env behind it (a twin of its
    ``torchrl_env`` stepped through ``step_and_maybe_reset``), their steps interleaved so that
    both see the same load; medians over ``steps`` steps each."""
    gym_env = GridExplorerVectorEnv(num, maps=maps, device=device)
    torchrl_env = GridExplorerVectorEnv(num, maps=maps, device=device).torchrl_env
    actions = np.random.default_rng(0).integers(3, size=(steps + warmup, num))
    gym_env.reset(seed=0)
    td = torchrl_env.reset()
    gym_times, torchrl_times = [], []
    for action in actions:
        start = time.perf_counter()
        td["action"] = torch.as_tensor(action, device=torchrl_env.device)
        _, td = torchrl_env.step_and_maybe_reset(td)
        middle = time.perf_counter()
        gym_env.step(action)
        torchrl_times.append(middle - start)
        gym_times.append(time.perf_counter() - middle)
    gym_s = sorted(gym_times[warmup:])[steps // 2]
    torchrl_s = sorted(torchrl_times[warmup:])[steps // 2]
    result = {
        "steps_per_s": round(num / gym_s),
        "step_ms": round(gym_s * 1e3, 3),
        "torchrl_steps_per_s": round(num / torchrl_s),
        "torchrl_step_ms": round(torchrl_s * 1e3, 3),
        "ratio": round(torchrl_s / gym_s, 3),
    }
    print(f"gym vector env {device} B={num}: {result}", file=sys.stderr)
    return result


def bench_training(batches: int, overrides: tuple[str, ...] = ()) -> dict:
    """Collection frames/s, gradient updates/s, the share of an update spent sampling (and
    unpacking) the batch, and replay bytes/transition at the defaults plus ``overrides``."""
    cfg = _train_config(list(overrides))
    maps = make_maps(cfg.env, "train")
    env = make_env(cfg.env, maps, seed=0)
    actor = make_q_actor(cfg.model, env)
    explorer, _ = make_explorer(cfg.exploration, actor, env)
    loss, _ = make_loss(cfg.loss, actor)
    optimizer = make_optimizer(cfg.optim, loss)
    shape = tuple(env.observation_spec[OBSERVATION_KEY].shape[-3:])
    buffer = make_buffer(
        cfg.buffer,
        shape,
        cfg.env.frames,
        hint_channel=planner_hint_channel(cfg.env),
        levels=observation_levels(env),
    )
    total = cfg.collector.frames_per_batch * (batches + 1)
    collector = make_collector(cfg.collector, lambda: env, explorer, total, 0)
    collect_s, frames = 0.0, 0
    start = time.perf_counter()
    for i, data in enumerate(collector):
        if i:  # the first batch warms up
            collect_s += time.perf_counter() - start
            frames += data.numel()
        buffer.extend(data.reshape(-1))
        start = time.perf_counter()
    collector.shutdown()
    update_times, sample_times = [], []
    for _ in range(cfg.updates_per_batch * batches):
        t0 = time.perf_counter()
        learn_step(buffer, loss, optimizer, cfg.loss.max_grad_norm)
        t1 = time.perf_counter()
        buffer.sample()
        update_times.append(t1 - t0)
        sample_times.append(time.perf_counter() - t1)
    stored = buffer.storage.get(torch.arange(len(buffer)))
    result = {
        "collect_frames_per_s": round(frames / collect_s),
        "updates_per_s": round(len(update_times) / sum(update_times), 2),
        "update_ms": round(sum(update_times) / len(update_times) * 1e3, 2),
        "sample_ms": round(sum(sample_times) / len(sample_times) * 1e3, 2),
        "sample_share_of_update": round(sum(sample_times) / sum(update_times), 3),
        "batch_size": cfg.buffer.batch_size,
        "overrides": list(overrides),
        "replay_bytes_per_transition": round(bytes_per_transition(stored)),
        "num_envs": cfg.env.num_envs,
    }
    print(f"training: {result}", file=sys.stderr)
    return result


#: ``--full`` settings; the quick default measures fewer batch sizes over fewer steps
FULL = {"batch_sizes": [1, 16, 256, 1024], "steps": 50, "train_batches": 4}
QUICK = {"batch_sizes": [1, 256], "steps": 20, "train_batches": 2}


def _logs_to_stderr() -> None:
    """TorchRL's console logger writes to stdout; move it to stderr so stdout is JSON alone."""
    for handler in logging.getLogger("torchrl").handlers:
        if isinstance(handler, logging.StreamHandler):
            handler.setStream(sys.stderr)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--full",
        action="store_true",
        help=f"every figure at full length {FULL} (default: quick, {QUICK})",
    )
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=None)
    parser.add_argument("--steps", type=int, default=None, help="timed steps per figure")
    parser.add_argument("--maps", type=int, default=64, help="procedural maps (seed 0)")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--devices", nargs="+", default=None, help="default: cpu (+cuda)")
    parser.add_argument("--kernel", choices=KERNELS, default="auto", help="base env step kernel")
    parser.add_argument("--full-env-batch", type=int, default=256)
    parser.add_argument("--train-batches", type=int, default=None, help="0 skips the training loop")
    parser.add_argument(
        "--train-overrides",
        nargs="*",
        default=[],
        help="config overrides of the training loop's figure, e.g. model=qnet_small",
    )
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    preset = FULL if args.full else QUICK
    batch_sizes = args.batch_sizes or preset["batch_sizes"]
    steps = args.steps or preset["steps"]
    train_batches = preset["train_batches"] if args.train_batches is None else args.train_batches
    _logs_to_stderr()
    keep_freed_memory()
    use_threads(args.threads)
    devices = args.devices or ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    maps = procedural_mapset(args.maps, seed=0)
    report = {
        "config": {
            "threads": args.threads,
            "steps": steps,
            "maps": f"{args.maps} procedural (seed 0), canvas {(maps.height, maps.width)}",
            "torch": torch.__version__,
            "base_env_kernel": args.kernel,
        },
        "base_env": {d: bench_base_env(maps, batch_sizes, steps, d, args.kernel) for d in devices},
        "full_env": {d: bench_full_env(args.full_env_batch, steps, d) for d in devices},
        "full_env_frontier_field": {
            d: bench_full_env(args.full_env_batch, steps, d, tuple(FIELD_OVERRIDES))
            for d in devices
        },
        "full_env_planner_hint": {
            d: bench_full_env(args.full_env_batch, steps, d, tuple(HINT_OVERRIDES)) for d in devices
        },
        "full_env_nearest_hint": {
            d: bench_full_env(args.full_env_batch, steps, d, tuple(NEAREST_HINT_OVERRIDES))
            for d in devices
        },
        "full_env_map_prediction_every_10_staggered": {
            d: bench_full_env(args.full_env_batch, steps, d, tuple(PREDICTION_OVERRIDES))
            for d in devices
        },
        "gym_vector": {d: bench_gym_vector(maps, args.full_env_batch, steps, d) for d in devices},
    }
    if train_batches:
        report["training"] = bench_training(train_batches, tuple(args.train_overrides))
    text = json.dumps(report, indent=2)
    if args.out is not None:
        args.out.write_text(text + "\n")
    print(text)
    return report


if __name__ == "__main__":
    main()
