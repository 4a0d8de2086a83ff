"""Factories for Double DQN with proportional prioritized replay, all from TorchRL.

One ``make_*`` per component, each reading its own config group (``configs/<group>/``):
the Q-actor and its epsilon-greedy explorer (``model``), the loss and target updater (``loss``),
the prioritized replay buffer (``buffer``), the collector (``collector``), the optimiser
(``optim``). The reference paper's Algorithm 1 is the loop in :mod:`explore.training.loop`.
"""

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import fields

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import TensorDictPrioritizedReplayBuffer
from torchrl.data.postprocs import MultiStep
from torchrl.envs import EnvBase
from torchrl.modules import EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from explore.agents.qnet import QNetSettings, QNetwork
from explore.agents.replay import CompactTransitions, RowGatherStorage
from explore.contract import ACTION_MASK_KEY, OBSERVATION_KEY


def qnet_settings(cfg: DictConfig) -> QNetSettings:
    """The :class:`~explore.agents.qnet.QNetSettings` of a ``model`` config group."""
    values = OmegaConf.to_container(cfg, resolve=True)
    return QNetSettings(**{f.name: values[f.name] for f in fields(QNetSettings)})


def make_q_actor(cfg: DictConfig, env: EnvBase, device: str | torch.device = "cpu") -> QValueActor:
    """The greedy Q-value actor on ``device``: ``observation`` -> ``action``, ``action_value``;
    with ``cfg.action_mask`` it never picks an action the env's ``action_mask`` rules out (nor
    does Double DQN's choice of the next action, which goes through the same actor)."""
    channels = env.observation_spec[OBSERVATION_KEY].shape[-3]
    net = QNetwork(
        in_channels=channels,
        settings=qnet_settings(cfg),
        input_size=env.observation_spec[OBSERVATION_KEY].shape[-1],
    )
    return QValueActor(
        TensorDictModule(net.to(device), in_keys=[OBSERVATION_KEY], out_keys=["action_value"]),
        in_keys=["action_value"],
        spec=env.action_spec_unbatched.to(device),
        action_mask_key=ACTION_MASK_KEY if cfg.action_mask else None,
    )


def make_explorer(
    cfg: DictConfig, actor: QValueActor, env: EnvBase
) -> tuple[TensorDictSequential, EGreedyModule]:
    """``actor`` followed by epsilon-greedy, annealed linearly over ``cfg.annealing_frames``,
    on the actor's device; random actions respect the actor's action mask."""
    device = next(actor.parameters()).device
    greedy = EGreedyModule(
        env.action_spec_unbatched.to(device),
        eps_init=cfg.eps_init,
        eps_end=cfg.eps_end,
        annealing_num_steps=cfg.annealing_frames,
        action_mask_key=actor.module[-1].action_mask_key,  # the QValueModule's
    )
    return TensorDictSequential(actor, greedy.to(device)), greedy


def make_loss(cfg: DictConfig, actor: QValueActor) -> tuple[DQNLoss, HardUpdate | SoftUpdate]:
    """Double DQN loss (``delay_value=True``, ``double_dqn=True``) and its target updater, on
    the actor's device."""
    loss = DQNLoss(actor, loss_function=cfg.loss_function, delay_value=True, double_dqn=True)
    loss.make_value_estimator(gamma=cfg.gamma)
    loss.to(next(actor.parameters()).device)
    if cfg.target_update == "hard":
        updater = HardUpdate(loss, value_network_update_interval=cfg.hard_update_interval)
    else:
        updater = SoftUpdate(loss, tau=cfg.soft_update_tau)
    return loss, updater


def make_buffer(
    cfg: DictConfig,
    observation_shape: tuple[int, int, int],
    num_frames: int,
    n_steps: int = 1,
    hint_channel: int | None = None,
    levels: Sequence[int] | None = None,
    device: str | torch.device = "cpu",
):
    """Proportional prioritized replay (alpha, beta) over packed transitions
    (:class:`~explore.agents.replay.CompactTransitions`; ``hint_channel``: the observation's
    planner-hint channel, rebuilt from the stored actions; ``levels``: the values each channel
    takes, :func:`explore.pipeline.observation_levels`), stored on ``device`` and gathered by
    :class:`~explore.agents.replay.RowGatherStorage` (the priorities stay on the CPU)."""
    transform = CompactTransitions(
        observation_shape,
        num_frames=num_frames,
        shifted_next=n_steps == 1,
        hint_channel=hint_channel,
        levels=levels,
    )
    return TensorDictPrioritizedReplayBuffer(
        alpha=cfg.alpha,
        beta=cfg.beta_init,
        priority_key="td_error",
        storage=RowGatherStorage(cfg.capacity, device=device),
        batch_size=cfg.batch_size,
        transform=transform,
    )


def make_collector(
    cfg: DictConfig,
    env_fn: Callable[[], EnvBase],
    policy: TensorDictSequential,
    total_frames: int,
    init_random_frames: int,
    n_steps: int = 1,
    gamma: float = 0.99,
    policy_device: str | torch.device = "cpu",
    env_device: str | torch.device = "cpu",
):
    """The collector ``cfg.backend`` names: ``sync`` (one process, the batched env),
    ``multi`` (``cfg.num_workers`` processes, ``MultiSyncCollector``) or ``ray``
    (``Collector(backend="ray")``, needs the ``ray`` extra). With ``n_steps > 1`` batches are
    post-processed into n-step transitions (``MultiStep``: discounted n-step rewards, the next
    observation ``n`` steps ahead, ``steps_to_next_obs`` for the loss's ``gamma ** n``).
    The env steps on ``env_device``, the policy acts on ``policy_device`` (the collector moves
    each step's data across), and the batches it hands out are on the CPU."""
    common = dict(
        postproc=MultiStep(gamma=gamma, n_steps=n_steps) if n_steps > 1 else None,
        frames_per_batch=cfg.frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        policy_device=policy_device,
        env_device=env_device,
        storing_device="cpu",
    )
    # a feed-forward Q-network needs no InitTracker; TorchRL 0.14 warns unless told so (its
    # RayCollector takes no such argument)
    local = dict(common, auto_register_policy_transforms=False)
    if cfg.backend == "sync":
        return Collector(env_fn(), policy, **local)
    if cfg.backend == "multi":
        return MultiSyncCollector([env_fn] * cfg.num_workers, policy, **local)
    if cfg.backend == "ray":
        return Collector(
            env_fn,
            policy,
            backend="ray",
            num_collectors=cfg.num_workers,
            sync=True,
            backend_options=dict(cfg.ray_options),
            **common,
        )
    raise ValueError(f"collector.backend must be sync, multi or ray, got {cfg.backend!r}")


def make_optimizer(cfg: DictConfig, loss: DQNLoss) -> torch.optim.Optimizer:
    """Adam over the online Q-network's parameters, as one fused kernel over all of them
    (``fused=True``: no Python loop over the parameters in each update)."""
    return torch.optim.Adam(loss.parameters(), lr=cfg.lr, eps=cfg.eps, fused=True)


def learning_rate(cfg: DictConfig, frames: int, total_frames: int) -> float:
    """The ``optim`` config's learning rate once ``frames`` frames have been collected: ``lr``,
    or with ``lr_end`` linear from ``lr`` to ``lr_end`` over ``lr_annealing_frames`` (null: the
    run's ``total_frames``), then ``lr_end``. A function of the frame count alone, so a resumed
    run continues on the same schedule."""
    if cfg.lr_end is None:
        return cfg.lr
    duration = cfg.lr_annealing_frames or total_frames
    return linear_schedule(cfg.lr, cfg.lr_end, duration, frames)


def set_learning_rate(optimizer: torch.optim.Optimizer, lr: float) -> None:
    """Give every parameter group of ``optimizer`` the learning rate ``lr``."""
    for group in optimizer.param_groups:
        group["lr"] = lr


def demo_margin_loss(values: torch.Tensor, demo: torch.Tensor, margin: float) -> torch.Tensor:
    """DQfD's large-margin loss (Hester et al. 2018, eq. 2) of the demonstrated actions:
    ``mean(max_a [Q(s, a) + margin * (a != a_E)] - Q(s, a_E))`` over ``[N, A]`` online action
    values (masked actions at the lowest float, as ``QValueModule`` writes them), so that
    ``a_E = demo`` ``[N]`` int64 wins by at least ``margin`` unless the TD loss says otherwise.
    Rows whose demonstrated action the action mask rules out count 0."""
    demo = demo.reshape(-1, 1)
    demo_value = values.gather(1, demo).squeeze(1)
    bonus = torch.full_like(values, margin).scatter(1, demo, 0.0)
    gap = (values + bonus).amax(1) - demo_value
    allowed = torch.isfinite(demo_value) & (demo_value > torch.finfo(values.dtype).min / 2)
    return torch.where(allowed, gap, 0.0).mean()


@contextmanager
def online_action_values(
    loss: DQNLoss, observation: torch.Tensor, observation_key: str = OBSERVATION_KEY
) -> Iterator[list]:
    """While open, catch the action values (with their graph) that ``loss``'s online network
    computes for ``observation``, the sample's own tensor: ``DQNLoss`` evaluates it exactly once,
    for ``Q(s, a)``, so the margin loss needs no pass of its own (a quarter of an update).
    Yields the list the values are appended to."""
    caught = []

    def catch(module, args, output):
        if output.get(observation_key) is observation:
            caught.append(output.get("action_value"))

    handle = loss.value_network.register_forward_hook(catch)
    try:
        yield caught
    finally:
        handle.remove()


def seed_learning(seed: int) -> None:
    """Seed what a training run draws from: torch's generator (initial weights, epsilon-greedy)
    and numpy's global one, from which TorchRL's prioritized sampler draws its batches."""
    torch.manual_seed(seed)
    np.random.seed(seed)  # noqa: NPY002 -- the sampler reads the legacy global generator


def learn_step(
    buffer: TensorDictPrioritizedReplayBuffer,
    loss: DQNLoss,
    optimizer: torch.optim.Optimizer,
    max_grad_norm: float,
    demo: tuple[str, float, float] | None = None,
    observation_key: str = OBSERVATION_KEY,
) -> dict[str, float]:
    """One gradient step of Algorithm 1: sample, Double DQN loss, clipped step, priorities.

    ``DQNLoss`` writes the squared TD error; the priority is ``p = |delta|``, so its square root
    goes back to the buffer. ``demo = (key, weight, margin)`` adds ``weight`` times
    :func:`demo_margin_loss` on the actions stored under ``key``. Both it and ``q_taken`` read
    the online values the loss computed anyway (:func:`online_action_values` of the network's
    input ``observation_key``).

    Returns:
        loss, mean |TD error|, gradient norm and ``q_taken`` (the mean online ``Q(s, a)`` of the
        stored actions before the step, to hold against the discounted return) of the step, and
        the margin loss with ``demo``.
    """
    sample = buffer.sample()
    observation = sample.get(observation_key)
    with online_action_values(loss, observation, observation_key) as values:
        loss_td = loss(sample)
    total = loss_td["loss"]
    if len(values) != 1 or not values[0].requires_grad:
        raise RuntimeError(
            f"DQNLoss evaluated the sampled observation {len(values)} times, expected once "
            "with gradients (the margin loss and q_taken read that pass)"
        )
    taken = values[0].detach().gather(1, sample.get("action").reshape(-1, 1))
    figures = {"q_taken": taken.mean().item()}
    if demo is not None:
        key, weight, margin = demo
        margin_loss = demo_margin_loss(values[0], sample.get(key), margin)
        total = total + weight * margin_loss
        figures["demo_margin_loss"] = margin_loss.item()
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    grad_norm = torch.nn.utils.clip_grad_norm_(loss.parameters(), max_grad_norm)
    optimizer.step()
    td_error = sample.get("td_error").sqrt()
    sample.set("td_error", td_error)
    buffer.update_tensordict_priority(sample)
    return {
        "loss": loss_td["loss"].item(),
        "td_error": td_error.mean().item(),
        "grad_norm": grad_norm.item(),
        **figures,
    }


def linear_schedule(start: float, end: float, duration: int, t: int) -> float:
    """``start`` -> ``end`` linearly over ``duration`` steps, then ``end`` (CleanRL style)."""
    return end + (start - end) * max(0.0, 1.0 - t / max(duration, 1))
