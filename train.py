"""Train Double DQN with proportional prioritized replay (the reference paper's Algorithm 1).

    python train.py                                  # procedural maps, CPU, ~20 min (2 cores)
    python train.py env=houseexpo total_frames=2_000_000
    python train.py env.global_map=false env.apf.lambda_=1.0   # the reference paper's variants
    python train.py resume=checkpoints/last.pt       # continue a run (+ the overrides it printed)
    python train.py --config-name hinted init_from=dqn_houseexpo   # fine-tune a policy
    python train.py --config-name hinted init_from=dqn_houseexpo total_frames=0 \
        'demos.lookahead_actions=[actions.pt]' demos.pretrain_updates=4000   # DQfD pre-training

Collect with TorchRL's collector, extend the prioritized buffer, sample, Double DQN loss,
gradient step, write |TD error| back as priorities, update the target, anneal epsilon and beta,
evaluate greedily on held-out maps, checkpoint (``last.pt``, and ``best.pt`` at the best
held-out AUC so far). Components come from ``explore.agents.dqn``.
"""

import logging
import os
import shlex
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data import TensorDictPrioritizedReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate
from torchrl.record.loggers import CSVLogger, Logger, get_logger
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from explore.agents.checkpoint import (
    REPLAY_DIR,
    config_differences,
    load_checkpoint,
    load_initial_weights,
    load_replay,
    save_checkpoint,
    save_replay,
)
from explore.agents.demonstrations import training_demonstrations
from explore.agents.dqn import (
    learn_step,
    learning_rate,
    linear_schedule,
    make_buffer,
    make_collector,
    make_explorer,
    make_loss,
    make_optimizer,
    make_q_actor,
    set_learning_rate,
)
from explore.contract import (
    COVERAGE_KEY,
    DEMO_ACTION_KEY,
    EPISODE_REWARD_KEY,
    OBSERVATION_KEY,
    PLANNER_ACTION_KEY,
)
from explore.evaluation.metrics import coverage_at, coverage_auc
from explore.evaluation.protocol import EpisodeCurves, run_episodes
from explore.memory import anonymous_rss_gb, keep_freed_memory, peak_rss_gb
from explore.pipeline import (
    eval_env_config,
    make_env,
    make_maps,
    observation_levels,
    planner_hint_channel,
)
from explore.policies import resolve_policy
from explore.threads import use_threads

logger = logging.getLogger("train")


@dataclass
class Learner:
    """What a run trains and checkpoints: the networks, their optimiser and exploration, the
    replay buffer, and the counters (frames collected, gradient steps, best held-out AUC)."""

    actor: QValueActor
    explorer: TensorDictSequential
    greedy: EGreedyModule
    loss: DQNLoss
    target_updater: HardUpdate | SoftUpdate
    optimizer: torch.optim.Optimizer
    buffer: TensorDictPrioritizedReplayBuffer
    frames: int = 0
    updates: int = 0
    best_auc: float = -1.0
    arguments: tuple[str, ...] = ()
    """the run's ``train.py`` arguments (config name, overrides; no ``resume=``), saved in its
    checkpoints so that a resume can say how to continue it"""


def make_learner(cfg: DictConfig, env: EnvBase) -> Learner:
    """A fresh learner for the observations and actions of ``env``; with ``cfg.init_from``
    (and no ``cfg.resume``, which restores its own weights) its online and target networks
    start from that checkpoint's or policy's online network."""
    actor = make_q_actor(cfg.model, env)
    if cfg.init_from is not None and cfg.resume is None:
        actor.load_state_dict(load_initial_weights(resolve_policy(cfg.init_from), cfg))
        logger.info("online and target networks start from %s", cfg.init_from)
    explorer, greedy = make_explorer(cfg.exploration, actor, env)
    loss, target_updater = make_loss(cfg.loss, actor)
    observation_shape = tuple(env.observation_spec[OBSERVATION_KEY].shape[-3:])
    return Learner(
        actor=actor,
        explorer=explorer,
        greedy=greedy,
        loss=loss,
        target_updater=target_updater,
        optimizer=make_optimizer(cfg.optim, loss),
        buffer=make_buffer(
            cfg.buffer,
            observation_shape,
            cfg.env.frames,
            cfg.loss.n_steps,
            hint_channel=planner_hint_channel(cfg.env),
            levels=observation_levels(env),
        ),
    )


def resume(learner: Learner, cfg: DictConfig) -> None:
    """Continue from the checkpoint ``cfg.resume``: weights, optimiser, epsilon, counters, RNG,
    and with ``checkpoint.save_replay`` the replay buffer saved next to it (else the buffer
    starts empty and is refilled before learning). Settings that differ from the checkpoint's
    config (a longer ``total_frames``, or overrides forgotten) are logged as a warning."""
    state = load_checkpoint(cfg.resume, cfg)
    changed = config_differences(state, cfg)
    if changed:
        saved = state.get("arguments")  # checkpoints written before it have none
        logger.warning(
            "resume: %d setting(s) differ from the config saved in %s, and this run uses the "
            "new values: %s. To continue the run as it was, %s",
            len(changed),
            cfg.resume,
            "; ".join(changed),
            "pass its overrides again."
            if saved is None
            else f"run: {resume_command(saved, cfg.resume)}",
        )
    learner.loss.load_state_dict(state["loss"])
    learner.optimizer.load_state_dict(state["optimizer"])
    learner.greedy.load_state_dict(state["exploration"])
    learner.frames, learner.updates = state["frames"], state["updates"]
    learner.best_auc = state["best_auc"]  # a resumed run keeps the better best.pt
    torch.set_rng_state(state["rng"])
    if cfg.checkpoint.save_replay and load_replay(
        learner.buffer, Path(cfg.resume).parent / REPLAY_DIR
    ):
        logger.info("replay buffer restored: %d transitions", len(learner.buffer))


def checkpoint(learner: Learner, cfg: DictConfig, name: str) -> Path:
    """Write ``<checkpoint.dir>/<name>`` (what :func:`resume` reads back); with
    ``checkpoint.save_replay`` the replay buffer goes with ``last.pt``."""
    if name == "last.pt" and cfg.checkpoint.save_replay:
        size, seconds = save_replay(learner.buffer, Path(cfg.checkpoint.dir) / REPLAY_DIR)
        logger.info("replay buffer saved: %.1f MB in %.1f s", size / 1e6, seconds)
    return save_checkpoint(
        Path(cfg.checkpoint.dir) / name,
        {
            "loss": learner.loss.state_dict(),
            "optimizer": learner.optimizer.state_dict(),
            "exploration": learner.greedy.state_dict(),
            "frames": learner.frames,
            "updates": learner.updates,
            "best_auc": learner.best_auc,
            "rng": torch.get_rng_state(),
            "config": OmegaConf.to_container(cfg, resolve=True),
            "arguments": list(learner.arguments),
        },
    )


def resume_command(arguments: list[str] | tuple[str, ...], path: str | Path) -> str:
    """The shell command that continues a run started with ``arguments`` (its config name and
    overrides, see :func:`run_arguments`) from the checkpoint at ``path``."""
    return shlex.join(["python", "train.py", *arguments, f"resume={path}"])


def run_arguments(config_name: str | None, overrides: list[str]) -> tuple[str, ...]:
    """``train.py``'s arguments that define a run: ``--config-name`` unless it is the default
    ``train``, then the command-line overrides without ``resume=`` (a resume names its own
    checkpoint)."""
    name = () if config_name in (None, "train") else ("--config-name", config_name)
    return (*name, *(o for o in overrides if not o.startswith("resume=")))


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
    when their AUC is a new best."""
    index = torch.arange(env.batch_size[0])
    curves = EpisodeCurves.cat(
        [
            run_episodes(learner.actor, env, index, start_seed=seed, steps=cfg.eval.steps)
            for seed in range(cfg.eval.starts)
        ]
    )
    result = {
        "eval/coverage_200": coverage_at(curves.coverage, 200).mean().item(),
        "eval/coverage_auc": coverage_auc(curves.coverage).mean().item(),
    }
    if result["eval/coverage_auc"] > learner.best_auc:  # model selection on held-out maps
        learner.best_auc = result["eval/coverage_auc"]
        checkpoint(learner, cfg, "best.pt")
    return result


def pretrain(
    learner: Learner, cfg: DictConfig, eval_env: EnvBase, scalars: Logger, run_dir: Path
) -> dict[str, float]:
    """DQfD's pre-training phase (Hester et al. 2018): ``demos.pretrain_updates`` gradient
    steps on the lookahead's demonstrations alone (:mod:`explore.agents.demonstrations`), in a
    prioritized buffer of their own (1-step transitions), with the margin loss on their actions,
    at ``optim.lr``.
    Evaluates every ``demos.eval_interval_updates`` steps; its figures are logged against
    gradient steps as ``pretrain/*``. Returns the last ones."""
    demos = training_demonstrations(cfg, seed=cfg.seed)
    departures = (demos[DEMO_ACTION_KEY] != demos[PLANNER_ACTION_KEY]).float().mean().item()
    logger.info(
        "pre-training on %d demonstrated transitions (%.1f%% leave the planner), %d steps",
        len(demos),
        100 * departures,
        cfg.demos.pretrain_updates,
    )
    buffer = make_buffer(
        OmegaConf.merge(cfg.buffer, {"capacity": max(len(demos), cfg.buffer.batch_size)}),
        tuple(demos[OBSERVATION_KEY].shape[-3:]),
        cfg.env.frames,
        1,  # recorded 1-step transitions, whatever loss.n_steps the collection phase uses
        hint_channel=planner_hint_channel(cfg.env),
        levels=observation_levels(eval_env),
    )
    buffer.extend(demos)
    del demos
    set_learning_rate(learner.optimizer, cfg.optim.lr)
    demo = (DEMO_ACTION_KEY, cfg.loss.demo_weight, cfg.loss.demo_margin)
    figures: dict[str, float] = {}
    for step in tqdm(range(1, cfg.demos.pretrain_updates + 1), desc="pretrain", unit="update"):
        fresh = learn_step(buffer, learner.loss, learner.optimizer, cfg.loss.max_grad_norm, demo)
        learner.target_updater.step()
        learner.updates += 1
        if step % cfg.demos.eval_interval_updates == 0 or step == cfg.demos.pretrain_updates:
            fresh.update(evaluate(learner, cfg, eval_env))
            figures = {f"pretrain/{k.split('/')[-1]}": v for k, v in fresh.items()}
            log(scalars, figures, learner.updates, run_dir)
            logger.info(
                "pre-training step %d: held-out AUC %.4f", step, figures["pretrain/coverage_auc"]
            )
    return figures


def iteration(learner: Learner, cfg: DictConfig, data: TensorDictBase) -> dict[str, float]:
    """One step of Algorithm 1 for a collected batch: store it, ``updates_per_batch`` gradient
    steps (once past ``init_random_frames`` and with a buffer refilled after a resume), anneal
    epsilon and beta. Returns what the batch measured."""
    batch = data.numel()
    learner.frames += batch
    learner.greedy.step(batch)
    learner.buffer.extend(data.reshape(-1))
    done = data["next", "done"].squeeze(-1)
    fresh = {}
    if done.any():
        fresh["train/episode_coverage"] = data["next", COVERAGE_KEY][done].mean().item()
        fresh["train/episode_reward"] = data["next", EPISODE_REWARD_KEY][done].mean().item()
    refill = learner.buffer.batch_size * 4  # a resumed run refills its empty buffer first
    if learner.frames >= cfg.init_random_frames and len(learner.buffer) >= refill:
        lr = learning_rate(cfg.optim, learner.frames, cfg.total_frames)
        set_learning_rate(learner.optimizer, lr)
        fresh["train/lr"] = lr
        demo = None  # DQfD margin loss on the planner's actions
        if cfg.loss.demo_weight > 0:
            demo = (PLANNER_ACTION_KEY, cfg.loss.demo_weight, cfg.loss.demo_margin)
        for _ in range(cfg.updates_per_batch):
            step = learn_step(
                learner.buffer, learner.loss, learner.optimizer, cfg.loss.max_grad_norm, demo
            )
            learner.target_updater.step()
            learner.updates += 1
        fresh.update({f"train/{k}": v for k, v in step.items()})
    learner.buffer.sampler.beta = linear_schedule(
        cfg.buffer.beta_init, 1.0, cfg.total_frames, learner.frames
    )
    fresh["train/epsilon"] = learner.greedy.eps.item()
    fresh["train/beta"] = learner.buffer.sampler.beta
    fresh["train/updates"] = float(learner.updates)
    return fresh


def log(logger: Logger, figures: dict[str, float], frames: int, run_dir: Path) -> None:
    """Log ``figures`` at ``frames``; a CSV log file gets a ``frames,<name>`` header first."""
    for name, value in figures.items():
        if isinstance(logger, CSVLogger):
            path = run_dir / logger.exp_name / "scalars" / f"{name}.csv"
            if not path.is_file():
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(f"frames,{name}\n")
        logger.log_scalar(name, value, step=frames)


class StopRequest:
    """SIGINT / SIGTERM ask the run to stop after the current batch (it then writes
    ``last.pt`` and exits 130 / 143); a second one stops at once, leaving the checkpoints
    already written (atomic) as they are."""

    EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}

    def __init__(self) -> None:
        self.signal: int | None = None
        self._previous = {sig: signal.signal(sig, self._handle) for sig in self.EXIT_CODES}

    def _handle(self, signum: int, frame: object) -> None:
        if self.signal is not None:
            print("\nsecond stop request: exiting now, without a new checkpoint", file=sys.stderr)
            os._exit(self.EXIT_CODES[signum])
        self.signal = signum
        print(
            f"\n{signal.Signals(signum).name}: stopping after this batch and writing last.pt "
            f"(again to stop now)",
            file=sys.stderr,
        )

    @property
    def exit_code(self) -> int:
        return self.EXIT_CODES[self.signal]

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


class Progress:
    """The training bar: one frame rate (the mean since the run started, so the ETA does not
    swing), coverage of the last :attr:`EPISODES` episodes (blank until one ends), the loss
    and epsilon, and the phase (``train``, ``refill`` after a resume, ``evaluating``)."""

    EPISODES = 100

    def __init__(self, total: int, initial: int) -> None:
        self.bar = tqdm(
            total=total,
            initial=initial,
            unit="frame",
            desc="train",
            smoothing=0,
            dynamic_ncols=True,
        )
        self.coverage: deque[float] = deque(maxlen=self.EPISODES)
        self._phase = "train"

    def phase(self, name: str) -> None:
        """Show ``name`` before the bar (redrawn at once: an evaluation blocks the bar)."""
        if name != self._phase:
            self._phase = name
            self.bar.set_description(name, refresh=True)

    def update(self, frames: int, data: TensorDictBase, figures: dict[str, float]) -> None:
        done = data["next", "done"].squeeze(-1)
        self.coverage.extend(data["next", COVERAGE_KEY][done].reshape(-1).tolist())
        postfix = {"cov": f"{sum(self.coverage) / len(self.coverage):.2f}" if self.coverage else ""}
        if "train/loss" in figures:
            postfix["loss"] = f"{figures['train/loss']:.3g}"
        postfix["eps"] = f"{figures['train/epsilon']:.2f}"
        self.bar.set_postfix(postfix, refresh=False)
        self.bar.update(frames)

    def close(self) -> None:
        self.bar.close()


class Schedule:
    """When the next held-out evaluation and ``last.pt`` are due: every ``eval.interval_frames``
    frames, and every ``checkpoint.interval_frames`` frames or ``checkpoint.interval_minutes``
    of wall time, whichever comes first."""

    def __init__(self, cfg: DictConfig, frames: int) -> None:
        self.eval_interval = cfg.eval.interval_frames
        self.checkpoint_interval = cfg.checkpoint.interval_frames
        self.checkpoint_minutes = cfg.checkpoint.interval_minutes
        self.next_eval = self._next(frames, self.eval_interval)
        self.next_checkpoint = self._next(frames, self.checkpoint_interval)
        self.last_save = time.perf_counter()

    @staticmethod
    def _next(frames: int, interval: int) -> int:
        return (frames // interval + 1) * interval

    def evaluation_due(self, frames: int) -> bool:
        """Whether to evaluate at ``frames`` (then the next one is scheduled)."""
        if frames < self.next_eval:
            return False
        self.next_eval += self.eval_interval
        return True

    def final_evaluation_due(self, frames: int) -> bool:
        """Whether the run ends at ``frames`` past its last evaluation."""
        return self.next_eval - self.eval_interval < frames

    def checkpoint_due(self, frames: int) -> bool:
        """Whether to write ``last.pt`` at ``frames`` (then the next one is scheduled)."""
        minutes = (time.perf_counter() - self.last_save) / 60
        if frames < self.next_checkpoint and minutes < self.checkpoint_minutes:
            return False
        self.last_save = time.perf_counter()
        self.next_checkpoint = self._next(frames, self.checkpoint_interval)
        return True


def make_training_collector(cfg: DictConfig, env_fn, learner: Learner):
    """The collector of the frames the run has left, acting with the exploring policy."""
    # The collector's random actions ignore action masks, and a masked action's Q-value is the
    # lowest float: with a masking actor the first frames come from epsilon-greedy at eps_init.
    fresh_start = learner.frames == 0 and not cfg.model.action_mask
    return make_collector(
        cfg.collector,
        env_fn,
        learner.explorer,
        cfg.total_frames - learner.frames,
        cfg.init_random_frames if fresh_start else 0,
        n_steps=cfg.loss.n_steps,
        gamma=cfg.loss.gamma,
    )


def report_end(figures: dict, learner: Learner, path: Path, stop: StopRequest) -> None:
    """Say how the run ended, with its checkpoint (and how to resume after a stop request)."""
    if stop.signal is not None:
        figures["stopped_by"] = stop.exit_code
        logger.info(
            "stopped at %d frames; checkpoint %s\nresume with: %s",
            learner.frames,
            path,
            resume_command(learner.arguments, path),
        )
    else:
        logger.info(
            "final greedy coverage at 200 steps on held-out maps: %.3f; checkpoint %s",
            figures["eval/coverage_200"],
            path,
        )


def train(cfg: DictConfig, run_dir: Path, arguments: tuple[str, ...] = ()) -> dict:
    """Run one training, logging under ``run_dir``; returns the final figures. ``arguments``
    (:func:`run_arguments`) go into its checkpoints and into the resume command it prints.

    ``cfg`` is a ``configs/train.yaml`` config that :func:`explore.config.validate_train_config`
    accepts (``python train.py`` checks it when Hydra has composed it). SIGINT / SIGTERM end
    the run after the current batch with ``last.pt`` written (:class:`StopRequest`); the
    returned figures then hold ``stopped_by`` (the signal's exit code). With
    ``demos.pretrain_updates`` a fresh run first pre-trains on demonstrations (:func:`pretrain`);
    ``total_frames=0`` ends it there, with ``last.pt``.
    """
    torch.manual_seed(cfg.seed)
    logger.info("run directory %s", run_dir)
    use_threads(cfg.threads)
    eval_env = make_eval_env(cfg)
    if cfg.total_frames > 0:
        env_fn = partial(make_env, cfg.env, make_maps(cfg.env, "train"), seed=cfg.seed)
    # pre-training only collects nothing: the held-out env's specs are the training env's
    learner = make_learner(cfg, env_fn() if cfg.total_frames > 0 else eval_env)
    learner.arguments = tuple(arguments)
    if cfg.resume is not None:
        resume(learner, cfg)
        logger.info("resumed from %s at %d frames", cfg.resume, learner.frames)
    scalars = get_logger(
        cfg.logger.backend,
        logger_name=str(run_dir),
        experiment_name=cfg.logger.experiment_name,
        **({"project": cfg.logger.project} if cfg.logger.backend == "wandb" else {}),
    )
    figures: dict = {}
    if cfg.demos.pretrain_updates > 0 and cfg.resume is None:
        figures.update(pretrain(learner, cfg, eval_env, scalars, run_dir))
    if cfg.total_frames == 0:  # pre-training only
        path = checkpoint(learner, cfg, "last.pt")
        logger.info("pre-training only: no frames collected; checkpoint %s", path)
        return figures
    collector = make_training_collector(cfg, env_fn, learner)
    schedule, stop = Schedule(cfg, learner.frames), StopRequest()
    progress = Progress(cfg.total_frames, learner.frames)
    start, start_frames, start_updates = time.perf_counter(), learner.frames, learner.updates
    # a resumed run takes no gradient step until its empty buffer holds a few batches
    resting = "refill" if cfg.resume is not None else "train"
    progress.phase(resting)
    with logging_redirect_tqdm([logging.root, logging.getLogger("torchrl")]):
        for data in collector:
            fresh = iteration(learner, cfg, data)  # logged now
            collector.update_policy_weights_()
            elapsed = time.perf_counter() - start
            fresh["train/frames_per_s"] = (learner.frames - start_frames) / max(elapsed, 1e-9)
            if (rss := peak_rss_gb()) is not None:
                fresh["train/peak_rss_gb"] = rss
            if (anonymous := anonymous_rss_gb()) is not None:
                fresh["train/anon_rss_gb"] = anonymous
            progress.update(data.numel(), data, {**figures, **fresh})
            if schedule.evaluation_due(learner.frames):
                progress.phase("evaluating")
                fresh.update(evaluate(learner, cfg, eval_env))
            resting = "train" if learner.updates > start_updates else resting
            progress.phase(resting)
            if schedule.checkpoint_due(learner.frames):
                checkpoint(learner, cfg, "last.pt")
            log(scalars, fresh, learner.frames, run_dir)
            figures.update(fresh)
            if stop.signal is not None:
                break
        progress.close()
        collector.shutdown()
        if stop.signal is None and schedule.final_evaluation_due(learner.frames):
            final = evaluate(learner, cfg, eval_env)
            log(scalars, final, learner.frames, run_dir)
            figures.update(final)
        path = checkpoint(learner, cfg, "last.pt")
    stop.restore()
    figures["wall_time_s"] = time.perf_counter() - start
    report_end(figures, learner, path, stop)
    return figures


@hydra.main(config_path="configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    keep_freed_memory()
    hydra_cfg = HydraConfig.get()
    arguments = run_arguments(hydra_cfg.job.config_name, list(hydra_cfg.overrides.task))
    figures = train(cfg, Path(hydra_cfg.runtime.output_dir), arguments)
    if "stopped_by" in figures:
        sys.exit(figures["stopped_by"])


if __name__ == "__main__":
    main()
