"""The stages of ``python -m explore.prediction``: pairs, training, score; each resumable.

:class:`PredictionConfig` is the whole run, one dataclass per component (the ``prediction``
config group fills it); every stage reads it and the files the stages before it wrote.
"""

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import torch

from explore.prediction.dataset import build_cache, iter_cells, load_coarse
from explore.prediction.houses import HouseSettings, load_houses
from explore.prediction.model import PredictorSettings, load_predictor
from explore.prediction.predict import predict_free
from explore.prediction.rollouts import RolloutSettings
from explore.prediction.scoring import METRICS, score
from explore.prediction.training import Checkpoint, TrainSettings, train
from explore.sim import SimParams

logger = logging.getLogger(__name__)


@dataclass
class PredictionConfig:
    """A map-predictor run: its houses, rollouts, network, training and where files go.

    Attributes:
        name: the run's name (its directory under ``output_dir``).
        houses: :class:`~explore.prediction.houses.HouseSettings`.
        rollout: how the training pairs are made; ``val_rollout``: the validation pairs.
        rollout_seed, val_rollout_seed: the seeds of the two sets of rollouts.
        model: :class:`~explore.prediction.model.PredictorSettings`.
        train: :class:`~explore.prediction.training.TrainSettings`.
        cache_dir: where pair caches go (uint8 shards, reused by every run that makes the same
            pairs).
        output_dir: where run directories go (checkpoints, log, scores).
        threads: torch threads of every stage.
    """

    name: str = "procedural"
    houses: HouseSettings = field(default_factory=HouseSettings)
    rollout: RolloutSettings = field(default_factory=RolloutSettings)
    val_rollout: RolloutSettings = field(default_factory=RolloutSettings)
    rollout_seed: int = 0
    val_rollout_seed: int = 1
    model: PredictorSettings = field(default_factory=PredictorSettings)
    train: TrainSettings = field(default_factory=TrainSettings)
    cache_dir: str = "outputs/prediction/pairs"
    output_dir: str = "outputs/prediction"
    threads: int = 1

    @property
    def run_dir(self) -> Path:
        return Path(self.output_dir) / self.name


def make_val_pairs(config: PredictionConfig, params: SimParams | None = None) -> Path:
    """Build (or finish) the validation pair cache and return its directory; it keeps the
    full-resolution cells (the score is computed cell by cell)."""
    params = params or SimParams()
    maps = load_houses(config.houses, "val", params)
    return build_cache(
        config.cache_dir,
        maps,
        params,
        config.val_rollout,
        config.val_rollout_seed,
        config.model.cells_per_pixel,
        keep_cells=True,
    )


def make_pairs(config: PredictionConfig, params: SimParams | None = None) -> tuple[Path, Path]:
    """Build (or finish) both pair caches; returns the training and validation directories."""
    params = params or SimParams()
    val_dir = make_val_pairs(config, params)
    logger.info("validation pairs: %s", val_dir)
    maps = load_houses(config.houses, "train", params)
    train_dir = build_cache(
        config.cache_dir,
        maps,
        params,
        config.rollout,
        config.rollout_seed,
        config.model.cells_per_pixel,
    )
    logger.info("training pairs: %s", train_dir)
    return train_dir, val_dir


def run_training(config: PredictionConfig, progress: bool = True) -> dict:
    """Make the pairs if needed, then train (or resume) in :attr:`PredictionConfig.run_dir`."""
    train_dir, val_dir = make_pairs(config)
    train_pairs, val_pairs = load_coarse(train_dir), load_coarse(val_dir)
    logger.info(
        "%d training pairs (%.0f MB), %d validation pairs",
        train_pairs.counts.shape[0],
        (train_pairs.counts.numel() + train_pairs.target.numel()) / 1e6,
        val_pairs.counts.shape[0],
    )
    return train(train_pairs, val_pairs, config.model, config.train, config.run_dir, progress)


def run_scoring(config: PredictionConfig, params: SimParams | None = None) -> dict:
    """Score the run's best checkpoint and the trivial priors on the validation pairs, cell by
    cell (:mod:`explore.prediction.scoring`); writes ``scores.json`` and ``scores.md`` in the
    run directory and returns the scores."""
    params = params or SimParams()
    val_dir = make_val_pairs(config, params)
    best = Checkpoint(config.run_dir).best
    if not best.is_file():
        raise FileNotFoundError(f"no checkpoint at {best}: train first (stage=train)")
    model = load_predictor(best)
    saved = torch.load(best, map_location="cpu", weights_only=True)
    scores = score(
        {"predictor": lambda belief: predict_free(model, belief)},
        iter_cells(val_dir),
        params.laser_range_cells,
    )
    report = {"checkpoint": str(best), "step": saved["step"], "scores": scores}
    (config.run_dir / "scores.json").write_text(json.dumps(report, indent=1))
    (config.run_dir / "scores.md").write_text(score_table(scores))
    return report


def score_table(scores: dict[str, dict[str, float]]) -> str:
    """A markdown table of :func:`run_scoring`'s scores."""
    lines = [
        "| prediction | " + " | ".join(METRICS) + " | cells |",
        "|---" * (len(METRICS) + 2) + "|",
    ]
    for name, row in scores.items():
        values = " | ".join(f"{row[m]:.4f}" for m in METRICS)
        lines.append(f"| {name} | {values} | {row['cells']:,} |")
    return "\n".join(lines) + "\n"
