"""The greedy evaluation on held-out maps during training; ``best.pt`` at each best AUC."""

import copy

import torch
from omegaconf import DictConfig
from torchrl.envs import EnvBase

from explore.evaluation.metrics import coverage_at, coverage_auc
from explore.evaluation.protocol import EpisodeCurves, run_episodes
from explore.pipeline import eval_env_config, make_env, make_maps
from explore.training.learner import Learner, save_learner


def make_eval_env(cfg: DictConfig) -> EnvBase:
    """The periodic evaluation's env: the held-out maps, ``eval.steps`` steps, no early
    termination, no reward shaping."""
    maps = make_maps(cfg.env, "eval")
    return make_env(
        eval_env_config(cfg.env, cfg.eval.steps),
        maps,
        seed=cfg.seed,
        num_envs=min(cfg.eval.num_envs, len(maps)),
    )


def evaluate(learner: Learner, cfg: DictConfig, env: EnvBase) -> dict[str, float]:
    """Greedy episodes on the held-out maps, from ``eval.starts`` start poses each; ``best.pt``
    when their AUC is a new best. Returns ``eval/coverage_200`` and ``eval/coverage_auc``
    (means over every episode). A learner on another device than the env's acts through a copy
    of its online network on the env's device."""
    actor = learner.actor
    if next(actor.parameters()).device != env.device:
        actor = copy.deepcopy(actor).to(env.device)
    index = torch.arange(env.batch_size[0])
    curves = EpisodeCurves.cat(
        [
            run_episodes(actor, env, index, start_seed=seed, steps=cfg.eval.steps)
            for seed in range(cfg.eval.starts)
        ]
    )
    result = {
        "eval/coverage_200": coverage_at(curves.coverage, 200).mean().item(),
        "eval/coverage_auc": coverage_auc(curves.coverage).mean().item(),
    }
    if result["eval/coverage_auc"] > learner.best_auc:  # model selection on held-out maps
        learner.best_auc = result["eval/coverage_auc"]
        save_learner(learner, cfg, "best.pt")
    return result
