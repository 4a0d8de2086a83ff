"""What a run says when it ends: its figures, its checkpoint, and the command that comes next
(:func:`eval_command` after a finished run, the resume command after a stop request)."""

import logging
import shlex
from pathlib import Path

from omegaconf import DictConfig

from explore.config import EnvConfig
from explore.training.resume import resume_command

logger = logging.getLogger(__name__)


def eval_command(cfg: DictConfig, checkpoint: str | Path) -> str:
    """The ``eval.py`` command that compares the policy in ``checkpoint`` with the
    ``nearest_frontier`` planner on the run's held-out maps (HouseExpo: its ``eval_id_file``;
    procedural: its ``eval_map_seed`` plans, where not the default ones)."""
    words = ["python", "eval.py", f"policies=[{checkpoint},nearest_frontier]"]
    env, defaults = cfg.env, EnvConfig()
    if env.source == "houseexpo":
        words += ["env=houseexpo", f"maps.id_file={env.eval_id_file}"]
    else:
        if env.eval_map_seed != defaults.eval_map_seed:
            words.append(f"maps.seed={env.eval_map_seed}")
        if env.eval_num_maps != defaults.eval_num_maps:
            words.append(f"maps.num_maps={env.eval_num_maps}")
    return shlex.join(words)


def report_end(cfg: DictConfig, figures: dict, frames: int, last: Path, stopped: bool) -> None:
    """Log how the run ended at ``frames``: stopped (``last`` and how to resume it), or done
    (its held-out coverage, ``last`` and how to evaluate its ``best.pt``)."""
    if stopped:
        logger.info(
            "stopped at %d frames; checkpoint %s\nresume with: %s",
            frames,
            last,
            resume_command(last),
        )
        return
    best = last.with_name("best.pt")
    logger.info(
        "final greedy coverage at 200 steps on held-out maps: %.3f; checkpoint %s\n"
        "evaluate it with: %s",
        figures["eval/coverage_200"],
        last,
        eval_command(cfg, best if best.is_file() else last),
    )
