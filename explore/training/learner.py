"""What a run trains and checkpoints: the networks, their optimiser and exploration, the replay
buffer and the counters (:class:`Learner`), built from a config (:func:`make_learner`), written
to ``last.pt`` / ``best.pt`` (:func:`save_learner`) and read back (:func:`restore_learner`)."""

import logging
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.data import TensorDictPrioritizedReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from explore.agents.checkpoint import (
    REPLAY_DIR,
    load_checkpoint,
    load_initial_weights,
    load_replay,
    save_checkpoint,
    save_replay,
)
from explore.agents.dqn import make_buffer, make_explorer, make_loss, make_optimizer, make_q_actor
from explore.contract import OBSERVATION_KEY
from explore.pipeline import observation_levels, planner_hint_channel
from explore.policies import resolve_policy

logger = logging.getLogger(__name__)


@dataclass
class Learner:
    """The networks, their optimiser and exploration, the replay buffer, and the counters
    (frames collected, gradient steps, best held-out AUC so far)."""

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


def make_learner(cfg: DictConfig, env: EnvBase) -> Learner:
    """A fresh learner on ``cfg.device`` for the observations and actions of ``env``; with
    ``cfg.init_from`` (and no ``cfg.resume``, which restores its own weights) its online and
    target networks start from that checkpoint's or policy's online network."""
    actor = make_q_actor(cfg.model, env, device=cfg.device)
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
            device=cfg.device,
        ),
    )


def learner_tensors(learner: Learner) -> dict[str, torch.Tensor]:
    """Every tensor the learner computes with, by name: both Q-networks' parameters (the loss
    module's), the exploration's state, the optimiser's state and the replay storage."""
    tensors = {f"loss.{k}": v for k, v in learner.loss.state_dict().items()}
    tensors |= {f"exploration.{k}": v for k, v in learner.greedy.state_dict().items()}
    for i, state in enumerate(learner.optimizer.state.values()):
        tensors |= {f"optimizer.{i}.{k}": v for k, v in state.items() if torch.is_tensor(v)}
    if learner.buffer.storage.initialized:
        stored = learner.buffer.storage._storage.flatten_keys()
        tensors |= {f"replay.{k}": v for k, v in stored.items()}
    return tensors


def restore_learner(learner: Learner, cfg: DictConfig) -> None:
    """Continue from the checkpoint ``cfg.resume``: weights, optimiser, epsilon, counters, RNG,
    and with ``checkpoint.save_replay`` the replay buffer saved next to it (else the buffer
    starts empty and is refilled before learning)."""
    state = load_checkpoint(cfg.resume, cfg)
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


def save_learner(learner: Learner, cfg: DictConfig, name: str) -> Path:
    """Write ``<checkpoint.dir>/<name>`` (what :func:`restore_learner` reads back) with the
    run's config; with ``checkpoint.save_replay`` the replay buffer goes with ``last.pt``."""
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
        },
    )
