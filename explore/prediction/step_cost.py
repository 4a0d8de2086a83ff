"""Per-step cost of :class:`~explore.prediction.transform.MapPredictionTransform` beside the
base env and the frontier field, at one batch size (random actions, procedural maps)::

    python -m explore.prediction.step_cost [--batch 256] [--steps 4] [--every 10] [--weights PATH]

Prints one line per configuration: the mean seconds of ``env.step`` over ``--steps`` steps
after two warm-up steps and the transform's share (that minus the base env's). The refresh
every ``--every`` steps refreshes the rows in turn, about ``B / every`` a step, so every step
costs about the same. Without ``--weights`` (and without shipped weights) the network is freshly
initialised: the cost is the same.
"""

import argparse
import statistics
import time

import torch
from torchrl.envs import TransformedEnv

from explore.envs import GridExplorerEnv
from explore.maps import procedural_mapset
from explore.prediction.model import MapPredictor, load_predictor
from explore.prediction.transform import (
    SHIPPED_WEIGHTS,
    MapPredictionSettings,
    MapPredictionTransform,
)
from explore.sim import SimParams
from explore.sim.frontier import update_radius_for
from explore.transforms import FrontierFieldTransform


def mean_step_s(env, steps: int, warmup: int = 2) -> float:
    """Mean seconds of one ``env.step`` with random actions, after ``warmup`` steps."""
    generator = torch.Generator().manual_seed(0)
    td = env.reset()
    times = []
    for _ in range(steps + warmup):
        td["action"] = torch.randint(3, env.batch_size, generator=generator)
        start = time.perf_counter()
        td = env.step(td)["next"]
        times.append(time.perf_counter() - start)
    return statistics.fmean(times[warmup:])


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--every", type=int, default=10)
    parser.add_argument("--weights", default=None)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    params = SimParams()
    maps = procedural_mapset(64, seed=0)
    weights = args.weights or (SHIPPED_WEIGHTS if SHIPPED_WEIGHTS.is_file() else None)
    predictor = load_predictor(weights) if weights else MapPredictor()

    def env_with(transform=None):
        env = GridExplorerEnv(maps, batch_size=args.batch, params=params, seed=0)
        return env if transform is None else TransformedEnv(env, transform)

    field = FrontierFieldTransform(params, update_radius_cells=update_radius_for(params))
    configurations = {
        "base env": None,
        "+ frontier field": field,
        "+ prediction, every step": MapPredictionSettings(),
        "+ prediction, changed rows": MapPredictionSettings(refresh="changed"),
        f"+ prediction, every {args.every} steps in turn": MapPredictionSettings(
            every_k_steps=args.every
        ),
    }
    results = {}
    for name, setting in configurations.items():
        transform = setting
        if isinstance(setting, MapPredictionSettings):
            transform = MapPredictionTransform(setting, predictor)
        results[name] = mean_step_s(env_with(transform), args.steps)
        extra = results[name] - results["base env"]
        print(f"B={args.batch} {name}: {results[name] * 1e3:.1f} ms/step (+{extra * 1e3:.1f})")
    return results


if __name__ == "__main__":
    main()
