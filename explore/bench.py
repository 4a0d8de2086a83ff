"""``python -m explore.bench``: throughput and memory figures of the simulator, as JSON.

Figures (one JSON object on stdout, progress on stderr):

* ``base_env``: :class:`~explore.envs.GridExplorerEnv` steps per second for each batch size, on
  each device, stepping through TorchRL's ``step_and_maybe_reset`` (what a collector calls) with
  uniform random actions; ``reset_ms`` for a full reset and ``partial_reset_ms`` for one row;
  ``state_bytes_per_env`` for the env's own tensors per batch row.

Speed figures are not tests: run this on an otherwise idle machine and report the command.
"""

import argparse
import json
import sys
import time

import torch
from tensordict import TensorDictBase

from explore.envs import GridExplorerEnv
from explore.maps import procedural_mapset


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


def bench_base_env(maps, batch_sizes, steps: int, device: str) -> dict:
    """Steps/s, reset cost and memory of the base env for each batch size on ``device``."""
    results = {}
    for num in batch_sizes:
        env = GridExplorerEnv(maps, batch_size=num, device=device, seed=0)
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
        results[str(num)] = {
            "steps_per_s": round(num / seconds),
            "step_ms": round(seconds * 1e3, 3),
            "reset_ms": round(reset_ms, 2),
            "partial_reset_ms": round(partial_ms, 2),
            "state_bytes_per_env": _state_bytes(env),
        }
        print(f"base env {device} B={num}: {results[str(num)]}", file=sys.stderr)
    return results


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 16, 256, 1024])
    parser.add_argument("--steps", type=int, default=50, help="timed steps per figure")
    parser.add_argument("--maps", type=int, default=64, help="procedural maps (seed 0)")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--devices", nargs="+", default=None, help="default: cpu (+cuda)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    devices = args.devices or ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    maps = procedural_mapset(args.maps, seed=0)
    report = {
        "config": {
            "threads": args.threads,
            "maps": f"{args.maps} procedural (seed 0), canvas {tuple(maps.occupancy.shape[1:])}",
            "torch": torch.__version__,
        },
        "base_env": {d: bench_base_env(maps, args.batch_sizes, args.steps, d) for d in devices},
    }
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
