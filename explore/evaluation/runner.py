"""``run_evaluation(cfg)``: all of ``python eval.py`` but Hydra (see ``configs/eval.yaml``).

Loads the maps once, runs every policy on every map from the same start (``start_seed``; with
``starts`` > 1, from that many starts, each per-map figure the mean over them) for the full
``steps`` budget, computes the metrics, writes the report (with ``compare_to``, the paired
comparison of :mod:`explore.evaluation.paired`) and the GIF, and returns the summaries.
"""

import argparse
import json
import logging
import re
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from explore.config import CheckConfig, ConfigError, validate_eval_config
from explore.evaluation.lineup import lineup_problems, policy_factory
from explore.evaluation.metrics import (
    mean_over_starts,
    per_map_metrics,
    size_terciles,
    summarise,
)
from explore.evaluation.paired import paired_differences, paired_markdown
from explore.evaluation.protocol import EpisodeCurves, evaluate
from explore.evaluation.report import write_gif, write_report
from explore.maps import MapSet
from explore.pipeline import eval_env_config, load_maps, sim_params
from explore.sim.params import SimParams
from explore.threads import use_threads

logger = logging.getLogger(__name__)

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def validate_eval_run(cfg: DictConfig) -> None:
    """Raise :class:`~explore.config.ConfigError` listing every impossible value of ``cfg``
    (:func:`~explore.config.validate_eval_config`), or else every policy of ``cfg.policies``
    that cannot be evaluated (:func:`~explore.evaluation.lineup.lineup_problems`)."""
    validate_eval_config(cfg)
    problems = lineup_problems(cfg.policies)
    if problems:
        raise ConfigError("cannot evaluate:\n  " + "\n  ".join(problems))


class CheckEvalRun(CheckConfig):
    """Hydra callback of ``configs/eval.yaml``: :func:`validate_eval_run` before Hydra creates
    the run directory, so a refused command prints one message, writes nothing and exits with
    status 2."""

    def __init__(self) -> None:
        self.validate = validate_eval_run


def load_eval_maps(cfg: DictConfig) -> MapSet:
    """The maps of ``cfg.maps`` (:func:`explore.pipeline.load_maps`) with the simulator
    resolution of ``cfg.env.sim``: ``maps.num_maps`` procedural plans from ``maps.seed``, or the
    HouseExpo ids of ``maps.ids`` / ``maps.id_file``; ``maps.limit`` keeps the first maps only.
    """
    selection = cfg.maps
    return load_maps(
        cfg.env,
        num_maps=selection.num_maps if cfg.env.source == "procedural" else None,
        seed=selection.seed,
        id_file=selection.id_file,
        ids=list(selection.ids) if selection.ids is not None else None,
        limit=selection.limit,
    )


def eval_setup(overrides: list[str]) -> tuple[DictConfig, MapSet, SimParams]:
    """``configs/eval.yaml`` composed with ``overrides`` (maps, env), its maps and the
    evaluation's simulator parameters (no early termination, the ``steps`` budget): what a
    tool that runs its own episodes on the evaluation's houses starts from."""
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(config_name="eval", overrides=overrides)
    return cfg, load_eval_maps(cfg), sim_params(eval_env_config(cfg.env, cfg.steps))


def study_setup(
    parser: argparse.ArgumentParser, argv: list[str] | None
) -> tuple[argparse.Namespace, DictConfig, MapSet, SimParams]:
    """Parse a study's command line with the options every study shares added to ``parser``
    (``--threads``, ``--out`` for its JSON figures, and ``configs/eval.yaml`` overrides), set
    the threads, and return the arguments with :func:`eval_setup`'s config, maps and
    parameters."""
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    parser.add_argument("overrides", nargs="*", help="configs/eval.yaml overrides (maps, env)")
    args = parser.parse_args(argv)
    use_threads(args.threads)
    return (args, *eval_setup(args.overrides))


def run_evaluation(cfg: DictConfig, out_dir: str | Path) -> dict:
    """Evaluate ``cfg.policies`` and write the report into ``out_dir``.

    Returns:
        ``{"summary": {policy: {group: stats}}, "table": markdown, "seconds": {policy: s}}``.
    """
    validate_eval_run(cfg)
    use_threads(cfg.threads)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    maps = load_eval_maps(cfg)
    env_cfg = eval_env_config(cfg.env, cfg.steps)
    map_index = torch.arange(len(maps))
    free_area = maps.component_free_cells.cpu().to(torch.float32) * maps.cell_size_m**2
    terciles = size_terciles(free_area)
    baseline_kwargs = OmegaConf.to_container(cfg.baselines, resolve=True)
    curves, metrics, summaries, seconds = {}, {}, {}, {}
    gif_frames = None
    gif = cfg.gif
    for name in cfg.policies:
        make = policy_factory(name, env_cfg, maps, baseline_kwargs, cfg.seed, cfg.device)
        record = gif.map if gif.policy == name else None
        start = time.perf_counter()
        per_start = [
            evaluate(
                make,
                map_index,
                cfg.start_seed + k,
                cfg.steps,
                cfg.batch_size,
                record if k == 0 else None,  # the GIF shows the first start
                desc=f"{name}" if cfg.starts == 1 else f"{name} start {k + 1}/{cfg.starts}",
            )
            for k in range(cfg.starts)
        ]
        seconds[name] = time.perf_counter() - start
        curves[name] = EpisodeCurves.mean(per_start)
        metrics[name] = mean_over_starts(
            [per_map_metrics(c.coverage, c.collisions) for c in per_start]
        )
        summaries[name] = summarise(metrics[name], terciles)
        if record is not None:
            gif_frames, curves[name].frames = curves[name].frames, []
    meta = {
        "maps": len(maps),
        "skipped_maps": list(maps.skipped),
        "start_seed": cfg.start_seed,
        "starts": cfg.starts,
        "steps": cfg.steps,
        "seconds": seconds,
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    table = write_report(out_dir, curves, metrics, summaries, maps.names, free_area, terciles, meta)
    if cfg.compare_to is not None:
        paired = paired_differences(metrics, cfg.compare_to, terciles)
        (out_dir / "paired.json").write_text(json.dumps(paired, indent=1))
        (out_dir / "paired.md").write_text(paired_markdown(paired, cfg.compare_to))
    if gif_frames:  # last, so that tables are on disk whatever happens to the picture
        slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(gif.policy)).strip("_")
        path = out_dir / f"episode_{slug}_{maps.names[gif.map]}.gif"
        coverage = curves[gif.policy].coverage[gif.map].tolist()
        write_gif(gif_frames, path, fps=gif.fps, scale=gif.scale, coverage=coverage)
    return {"summary": summaries, "table": table, "seconds": seconds}
