"""Train a goal-choosing Double DQN on the goal-level env (``configs/train_goal.yaml``)::

    python -m explore.training.goal env=houseexpo env.num_maps=2000 total_decisions=40000

One decision of :class:`~explore.envs.goal_env.GoalExplorerEnv` picks one of the ``K`` nearest
frontier clusters and the motion core drives there; the reward is the area found until the next
decision, discounted per env step. The learner is TorchRL's: ``DQNLoss`` (double-Q, a delayed
target copied every ``target_update_interval`` updates), its TD(0) target discounted by
``gamma ** decision_steps`` (the loss's ``steps_to_next_obs``, a semi-MDP; with ``n_step`` > 1,
over ``n`` chained decisions: :mod:`explore.training.semi_mdp`), a proportional
prioritized buffer and a ``Collector`` with epsilon-greedy over the action mask. With
``demo_weight`` > 0 DQfD's margin loss pulls towards a true-map oracle's choices (training houses
only): with ``demo_source=true_gain`` every decision collected is labelled by
:class:`~explore.training.goal_oracle.TrueGainOracle`, which drives the first
``demo_decisions`` decisions; with ``demo_source=lookahead`` the lookahead's demonstrations of
``demo_file`` (:mod:`explore.training.goal_demos`) fill a prioritized buffer of their own,
learnt from alone for ``demo_pretrain_updates`` updates and then ``demo_updates_per_batch``
times per batch, beside the updates on what is collected. The
network is :class:`~explore.agents.goal_qnet.GoalQNetwork`. Policy files
(:func:`~explore.agents.goal_policy.save_goal_policy`, which ``eval.py`` evaluates as any
policy) go to ``checkpoints/`` every ``checkpoint_every`` decisions and at the end, with
``train_log.csv`` beside them.
"""

import csv
import logging
import time
from pathlib import Path
from typing import NamedTuple

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate
from tqdm import tqdm, trange

from explore.agents.dqn import learn_step, seed_learning
from explore.agents.goal_policy import goal_actor, save_goal_policy
from explore.agents.goal_qnet import GoalQNetSettings, GoalQNetwork, context_transform
from explore.baselines.goal_driver import GoalDriverSettings
from explore.baselines.goal_rows import FEATURES
from explore.config import TEST_SPLIT  # registers goal_train_schema and the resolvers
from explore.contract import (
    ACTION_MASK_KEY,
    DECISION_STEPS_KEY,
    GLOBAL_MAP_KEY,
    GOAL_FEATURES_KEY,
)
from explore.envs import GoalEnvSettings, GoalExplorerEnv, GridExplorerEnv
from explore.envs.goal_env import TRANSITION_KEYS
from explore.maps.houseexpo import read_ids
from explore.pipeline import held_out_ids, make_maps, sim_params
from explore.prediction.free_prior import decision_free_prior
from explore.threads import use_threads
from explore.training.goal_demos import load_demos
from explore.training.goal_oracle import ORACLE_GOAL_KEY, FollowOracle, TrueGainOracle
from explore.training.semi_mdp import SemiMarkovNStep

logger = logging.getLogger(__name__)

LOG_FIELDS = (
    "decisions",
    "updates",
    "seconds",
    "steps_per_decision",
    "reward_per_step",
    "epsilon",
    "loss",
    "td_error",
    "grad_norm",
    "q_taken",
    "demo_margin_loss",
)
"""The columns of ``train_log.csv`` (the learner's are empty before learning starts)."""


def make_goal_env(cfg: DictConfig) -> GoalExplorerEnv:
    """The goal env over ``cfg.num_envs`` rows of the training maps of ``cfg.env`` (the
    held-out ``eval_id_file`` left out), never ending an episode before its 200 steps; with
    ``model.context_size``, its outputs hold the map image the network reads
    (:func:`~explore.agents.goal_qnet.context_transform`); with ``goal.reads_free_prior``, its
    driver counts the shipped map predictor's prior, predicted at every decision."""
    params = sim_params(cfg.env)
    base = GridExplorerEnv(
        make_maps(cfg.env), batch_size=cfg.num_envs, params=params, seed=cfg.seed
    )
    settings = GoalEnvSettings(**OmegaConf.to_container(cfg.goal), gamma=cfg.gamma)
    image = context_transform(GoalQNetSettings(**OmegaConf.to_container(cfg.model)))
    prior = decision_free_prior(settings)
    return GoalExplorerEnv(base, settings, free_prior=prior, map_image=image)


class GoalLearner(NamedTuple):
    """What :func:`make_goal_learner` builds for a run."""

    net: GoalQNetwork
    explorer: TensorDictSequential
    """the greedy actor followed by ``greedy`` (with the oracle: its labeller first, and
    ``follow`` last)"""
    greedy: EGreedyModule
    follow: FollowOracle | None
    """the oracle's demonstrations (None: no oracle)"""
    loss: DQNLoss
    updater: HardUpdate
    buffer: TensorDictPrioritizedReplayBuffer
    demos: TensorDictPrioritizedReplayBuffer | None
    """the lookahead's demonstrations (None: ``demo_source`` is not ``lookahead``)"""
    optimizer: torch.optim.Optimizer


def make_goal_learner(cfg: DictConfig, env: GoalExplorerEnv) -> GoalLearner:
    """The network, explorer, loss, target updater, buffer and optimizer of the run."""
    net = GoalQNetwork(len(FEATURES), GoalQNetSettings(**OmegaConf.to_container(cfg.model)))
    actor = goal_actor(net, cfg.goal.max_candidates)
    greedy = EGreedyModule(
        env.action_spec_unbatched,
        eps_init=cfg.eps_init,
        eps_end=cfg.eps_end,
        annealing_num_steps=cfg.eps_decisions,
        action_mask_key=ACTION_MASK_KEY,
    )
    follow = None
    if cfg.demo_weight > 0 and cfg.demo_source == "true_gain":
        label = TrueGainOracle(env.base.world, env.driver, cfg.oracle_min_gain_m2)
        follow = FollowOracle(cfg.demo_decisions)
        explorer = TensorDictSequential(label, actor, greedy, follow)
    else:
        explorer = TensorDictSequential(actor, greedy)
    loss = DQNLoss(actor, loss_function="smooth_l1", delay_value=True, double_dqn=True)
    loss.make_value_estimator(gamma=cfg.gamma)
    loss.value_estimator.set_keys(steps_to_next_obs=("next", DECISION_STEPS_KEY))
    updater = HardUpdate(loss, value_network_update_interval=cfg.target_update_interval)
    buffer = prioritized_buffer(cfg, cfg.buffer.capacity)
    demos = lookahead_demos(cfg)
    optimizer = torch.optim.Adam(loss.value_network_params.values(True, True), lr=cfg.lr)
    return GoalLearner(net, explorer, greedy, follow, loss, updater, buffer, demos, optimizer)


def prioritized_buffer(cfg: DictConfig, capacity: int) -> TensorDictPrioritizedReplayBuffer:
    """A proportional prioritized buffer of ``capacity`` transitions, as ``cfg.buffer`` says."""
    return TensorDictPrioritizedReplayBuffer(
        alpha=cfg.buffer.alpha,
        beta=cfg.buffer.beta,
        priority_key="td_error",
        storage=LazyTensorStorage(capacity),
        batch_size=cfg.buffer.batch_size,
    )


def lookahead_demos(cfg: DictConfig) -> TensorDictPrioritizedReplayBuffer | None:
    """The demonstrations of ``cfg.demo_file`` in a buffer of their own, chained into
    ``n_step`` transitions as the collected decisions are (None unless
    ``demo_source=lookahead``). Refuses a file made on held-out or test-split houses."""
    if cfg.demo_source != "lookahead":
        return None
    held_out = held_out_ids(cfg.env)
    if cfg.env.source != "procedural":
        held_out |= set(read_ids(TEST_SPLIT))
    settings = GoalDriverSettings(**OmegaConf.to_container(cfg.goal))
    demos, _ = load_demos(cfg.demo_file, settings, held_out)
    demos = demos.select(*TRANSITION_KEYS, ORACLE_GOAL_KEY)
    ends = demos.get(("next", "done")).reshape(-1).nonzero().reshape(-1).tolist()
    chain = SemiMarkovNStep(cfg.n_step, cfg.gamma)
    starts = [0] + [end + 1 for end in ends[:-1]]
    transitions = torch.cat(
        [chain(demos[start : end + 1][None]) for start, end in zip(starts, ends, strict=True)]
    )
    buffer = prioritized_buffer(cfg, transitions.shape[0])
    buffer.extend(transitions)
    logger.info("%d lookahead demonstrations from %s", transitions.shape[0], cfg.demo_file)
    return buffer


def train_goal(cfg: DictConfig, run_dir: Path) -> dict:
    """Run the training of the module docstring into ``run_dir``; returns the last figures."""
    use_threads(cfg.threads)
    seed_learning(cfg.seed)
    env = make_goal_env(cfg)
    net, explorer, greedy, follow, loss, updater, buffer, demos, optimizer = make_goal_learner(
        cfg, env
    )
    collector = Collector(
        env,
        explorer,
        frames_per_batch=cfg.decisions_per_batch,
        total_frames=cfg.total_decisions,
        # the oracle labels what the policy collects: no random decisions without a label
        init_random_frames=cfg.init_random_decisions if follow is None else 0,
        auto_register_policy_transforms=False,
    )
    stored = list(TRANSITION_KEYS)
    if follow is not None:
        stored.append(ORACLE_GOAL_KEY)
    if net.context is not None:
        stored += [GLOBAL_MAP_KEY, ("next", GLOBAL_MAP_KEY)]
    margin = (ORACLE_GOAL_KEY, cfg.demo_weight, cfg.demo_margin)
    demo = None if follow is None else margin

    def learn(source: TensorDictPrioritizedReplayBuffer, labels) -> dict:
        figures = learn_step(
            source, loss, optimizer, cfg.max_grad_norm, labels, observation_key=GOAL_FEATURES_KEY
        )
        updater.step()
        return figures

    checkpoints = run_dir / "checkpoints"
    checkpoints.mkdir(parents=True, exist_ok=True)
    config = OmegaConf.to_container(cfg, resolve=True)
    decisions, updates, next_save, start = 0, 0, cfg.checkpoint_every, time.perf_counter()
    figures: dict = {}
    chain = SemiMarkovNStep(cfg.n_step, cfg.gamma)
    with (
        open(run_dir / "train_log.csv", "w", newline="") as log,
        tqdm(total=cfg.total_decisions, desc="goal decisions", unit="decision") as bar,
    ):
        writer = csv.DictWriter(log, fieldnames=LOG_FIELDS, extrasaction="ignore")
        writer.writeheader()
        for _ in trange(cfg.demo_pretrain_updates if demos is not None else 0, desc="pretrain"):
            figures = learn(demos, margin)
            updates += 1
        for data in collector:
            flat = data.reshape(-1)
            transitions = chain(data.select(*stored))
            if transitions is not None:
                buffer.extend(transitions)
            decisions += flat.numel()
            greedy.step(flat.numel())
            if follow is not None:
                follow.step(flat.numel())
            steps = flat.get(("next", DECISION_STEPS_KEY)).float()
            figures = {
                "decisions": decisions,
                "steps_per_decision": steps.mean().item(),
                "reward_per_step": (flat.get(("next", "reward")).sum() / steps.sum()).item(),
                "epsilon": greedy.eps.item(),
            }
            if decisions >= cfg.init_random_decisions:
                for _ in range(cfg.updates_per_batch):
                    figures.update(learn(buffer, demo))
                    updates += 1
                for _ in range(cfg.demo_updates_per_batch if demos is not None else 0):
                    figures.update(learn(demos, margin))
                    updates += 1
            collector.update_policy_weights_()
            figures.update(updates=updates, seconds=time.perf_counter() - start)
            writer.writerow(figures)
            log.flush()
            bar.update(flat.numel())
            bar.set_postfix(
                td=f"{figures.get('td_error', 0.0):.3f}", eps=f"{figures['epsilon']:.2f}"
            )
            if decisions >= next_save:
                save_goal_policy(checkpoints / f"decisions_{decisions}.pt", net, config, figures)
                next_save += cfg.checkpoint_every
    collector.shutdown()
    save_goal_policy(checkpoints / "last.pt", net, config, figures)
    logger.info(
        "trained %d decisions, %d updates in %.0f s", decisions, updates, figures["seconds"]
    )
    return figures


@hydra.main(config_path="../../configs", config_name="train_goal", version_base="1.3")
def main(cfg: DictConfig) -> None:
    train_goal(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
