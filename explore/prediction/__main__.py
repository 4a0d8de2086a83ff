"""``python -m explore.prediction [prediction=procedural|houseexpo] [stage=...] [key=value ...]``

Stages (``stage=``): ``pairs`` (make the pair caches), ``train`` (pairs if needed, then train or
resume), ``score`` (the held-out table of the best checkpoint), ``all`` (train, then score).
Every stage resumes: run the same command again after a stop. Settings:
``configs/predict_train.yaml`` and the ``configs/prediction/`` group
(:class:`~explore.prediction.stages.PredictionConfig`).
"""

import logging

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from explore.prediction.stages import PredictionConfig, make_pairs, run_scoring, run_training

STAGES = ("pairs", "train", "score", "all")
logger = logging.getLogger(__name__)


def config_of(cfg: DictConfig) -> PredictionConfig:
    """The typed :class:`PredictionConfig` of the ``prediction`` node (a misspelt key, a wrong
    type or an impossible value fails here, naming it)."""
    merged = OmegaConf.merge(OmegaConf.structured(PredictionConfig), cfg.prediction)
    return OmegaConf.to_object(merged)


@hydra.main(config_path="../../configs", config_name="predict_train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    if cfg.stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, got {cfg.stage!r}")
    config = config_of(cfg)
    torch.set_num_threads(config.threads)
    if cfg.stage == "pairs":
        make_pairs(config)
    if cfg.stage in ("train", "all"):
        state = run_training(config)
        logger.info("trained %d steps in %.1f min", state["step"], state["elapsed_s"] / 60)
    if cfg.stage in ("score", "all"):
        report = run_scoring(config)
        logger.info(
            "scores of step %d:\n%s", report["step"], (config.run_dir / "scores.md").read_text()
        )


if __name__ == "__main__":
    main()
