"""The training loop: Double DQN with proportional prioritized replay (the reference paper's
Algorithm 1), as TorchRL's DQN examples write it.

For each collected batch: extend the buffer; ``updates_per_batch`` times sample, loss, gradient
step, priorities, target update (:func:`learn`); anneal epsilon and beta; log; evaluate greedily
on held-out maps every ``eval.interval_frames`` (``best.pt`` at the best AUC); write ``last.pt``
on schedule. A stop request (Ctrl-C, SIGTERM) ends the run after its batch with ``last.pt``.
"""

import logging
import time
from functools import partial
from pathlib import Path

from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.record.loggers import get_logger
from tqdm.contrib.logging import logging_redirect_tqdm

from explore.agents.dqn import (
    learn_step,
    learning_rate,
    linear_schedule,
    make_collector,
    seed_learning,
    set_learning_rate,
)
from explore.contract import COVERAGE_KEY, EPISODE_REWARD_KEY, PLANNER_ACTION_KEY
from explore.memory import anonymous_rss_gb, peak_rss_gb
from explore.pipeline import make_env, make_maps
from explore.threads import use_threads
from explore.training.learner import Learner, make_learner, restore_learner, save_learner
from explore.training.periodic_eval import evaluate, make_eval_env
from explore.training.progress import Progress, log_figures
from explore.training.report import report_end
from explore.training.schedule import Schedule, collector_frames
from explore.training.signals import StopRequest

logger = logging.getLogger(__name__)

#: a resumed run's empty buffer holds this many batches before it takes a gradient step
REFILL_BATCHES = 4


def make_training_collector(cfg: DictConfig, env_fn, learner: Learner):
    """The collector of the frames the run has left (whole batches), acting with the
    exploring policy."""
    # The collector's random actions ignore action masks, and a masked action's Q-value is the
    # lowest float: with a masking actor the first frames come from epsilon-greedy at eps_init.
    fresh_start = learner.frames == 0 and not cfg.model.action_mask
    return make_collector(
        cfg.collector,
        env_fn,
        learner.explorer,
        collector_frames(cfg.total_frames, learner.frames, cfg.collector.frames_per_batch),
        cfg.init_random_frames if fresh_start else 0,
        n_steps=cfg.loss.n_steps,
        gamma=cfg.loss.gamma,
        policy_device=cfg.device,
        env_device=cfg.env.device,
    )


def episode_figures(data: TensorDictBase) -> dict[str, float]:
    """Mean coverage and return of the episodes that ended in the batch ``data``."""
    done = data["next", "done"].squeeze(-1)
    if not done.any():
        return {}
    return {
        "train/episode_coverage": data["next", COVERAGE_KEY][done].mean().item(),
        "train/episode_reward": data["next", EPISODE_REWARD_KEY][done].mean().item(),
    }


def learn(learner: Learner, cfg: DictConfig) -> dict[str, float]:
    """``updates_per_batch`` gradient steps at the scheduled learning rate, each: sample, Double
    DQN loss (plus the margin loss on the planner hint's actions with ``loss.demo_weight``),
    clipped step, priorities, target update. Returns the last step's figures."""
    lr = learning_rate(cfg.optim, learner.frames, cfg.total_frames)
    set_learning_rate(learner.optimizer, lr)
    demo = None
    if cfg.loss.demo_weight > 0:  # DQfD's margin loss on the planner's actions
        demo = (PLANNER_ACTION_KEY, cfg.loss.demo_weight, cfg.loss.demo_margin)
    for _ in range(cfg.updates_per_batch):
        step = learn_step(
            learner.buffer, learner.loss, learner.optimizer, cfg.loss.max_grad_norm, demo
        )
        learner.target_updater.step()
        learner.updates += 1
    return {"train/lr": lr, **{f"train/{k}": v for k, v in step.items()}}


def ready_to_learn(learner: Learner, cfg: DictConfig) -> bool:
    """Past ``init_random_frames``, with a buffer of a few batches (a resumed run's is empty)."""
    refilled = len(learner.buffer) >= learner.buffer.batch_size * REFILL_BATCHES
    return learner.frames >= cfg.init_random_frames and refilled


def anneal(learner: Learner, cfg: DictConfig, frames: int) -> dict[str, float]:
    """Step epsilon by the ``frames`` just collected and set beta for the frame count."""
    learner.greedy.step(frames)
    sampler = learner.buffer.sampler
    sampler.beta = linear_schedule(cfg.buffer.beta_init, 1.0, cfg.total_frames, learner.frames)
    return {"train/epsilon": learner.greedy.eps.item(), "train/beta": sampler.beta}


def machine_figures(learner: Learner, start: float, start_frames: int) -> dict[str, float]:
    """Frames per second since the run (or resume) started, and the process's memory."""
    elapsed = max(time.perf_counter() - start, 1e-9)
    figures = {"train/frames_per_s": (learner.frames - start_frames) / elapsed}
    if (rss := peak_rss_gb()) is not None:
        figures["train/peak_rss_gb"] = rss
    if (anonymous := anonymous_rss_gb()) is not None:
        figures["train/anon_rss_gb"] = anonymous
    return figures


def train(cfg: DictConfig, run_dir: Path) -> dict:
    """Run one training, logging under ``run_dir``; returns the final figures.

    ``cfg`` is a ``configs/train.yaml`` config that :func:`explore.training.checks.
    validate_training` accepts; with ``resume`` it is the checkpoint's own config
    (:func:`explore.training.resume.resumed_config`). SIGINT / SIGTERM end the run after the
    current batch with ``last.pt`` written (:class:`StopRequest`); the returned figures then
    hold ``stopped_by`` (the signal's exit code).
    """
    seed_learning(cfg.seed)
    logger.info("run directory %s", run_dir)
    use_threads(cfg.threads)
    eval_env = make_eval_env(cfg)
    env_fn = partial(make_env, cfg.env, make_maps(cfg.env, "train"), seed=cfg.seed)
    learner = make_learner(cfg, env_fn())
    if cfg.resume is not None:
        restore_learner(learner, cfg)
        logger.info("resumed from %s at %d frames", cfg.resume, learner.frames)
    scalars = get_logger(
        cfg.logger.backend,
        logger_name=str(run_dir),
        experiment_name=cfg.logger.experiment_name,
        **({"project": cfg.logger.project} if cfg.logger.backend == "wandb" else {}),
    )
    collector = make_training_collector(cfg, env_fn, learner)
    schedule, stop = Schedule(cfg, learner.frames), StopRequest()
    progress = Progress(cfg.total_frames, learner.frames)
    start, start_frames = time.perf_counter(), learner.frames
    progress.phase("refill" if cfg.resume is not None else "train")
    figures: dict = {}
    with logging_redirect_tqdm([logging.root, logging.getLogger("torchrl")]):
        for data in collector:  # collect
            learner.frames += data.numel()
            learner.buffer.extend(data.reshape(-1))  # extend
            fresh = episode_figures(data)
            if ready_to_learn(learner, cfg):  # sample, loss, step, priorities, target
                fresh.update(learn(learner, cfg))
                progress.phase("train")
            fresh.update(anneal(learner, cfg, data.numel()))
            collector.update_policy_weights_()  # the new weights and epsilon
            fresh["train/updates"] = float(learner.updates)
            fresh.update(machine_figures(learner, start, start_frames))
            progress.update(data, {**figures, **fresh})
            if schedule.evaluation_due(learner.frames):  # evaluate
                shown = progress.current
                progress.phase("evaluating")
                fresh.update(evaluate(learner, cfg, eval_env))
                progress.phase(shown)
            if schedule.checkpoint_due(learner.frames):
                save_learner(learner, cfg, "last.pt")
            log_figures(scalars, fresh, learner.frames, run_dir)  # log
            figures.update(fresh)
            if stop.signal is not None:
                break
        progress.close()
        collector.shutdown()
        if stop.signal is None and schedule.final_evaluation_due(learner.frames):
            final = evaluate(learner, cfg, eval_env)
            log_figures(scalars, final, learner.frames, run_dir)
            figures.update(final)
        path = save_learner(learner, cfg, "last.pt")
    stop.restore()
    figures["wall_time_s"] = time.perf_counter() - start
    if stop.signal is not None:
        figures["stopped_by"] = stop.exit_code
    report_end(cfg, figures, learner.frames, path, stopped=stop.signal is not None)
    return figures
