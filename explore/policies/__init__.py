"""Learned policies: load one as a TorchRL actor with the env it observes through, export a
``train.py`` checkpoint, and the policies shipped with explore.

Shipped policies are ``<name>.pt`` files written by :func:`export_policy`, each described by
``<name>.md`` (its model card). :data:`SHIPPED` maps each name to its file; a name works wherever
a policy file does (``python eval.py policies=[dqn_houseexpo]``, :func:`load_q_actor`).

    python -m explore.policies CHECKPOINT OUT.pt   # export a train.py checkpoint
"""

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from torchrl.envs import Compose, InitTracker, StepCounter, TransformedEnv
from torchrl.modules import QValueActor

from explore.agents.checkpoint import (
    POLICY_FORMAT,
    CheckpointError,
    is_exported_policy,
    online_weights,
    read_checkpoint,
    save_checkpoint,
)
from explore.agents.dqn import make_q_actor
from explore.agents.goal_policy import (
    GoalPolicy,
    goal_policy_config,
    is_goal_policy,
    load_goal_policy,
)
from explore.config import OBSERVATION_SETTINGS
from explore.envs import GridExplorerEnv
from explore.maps import MapSet
from explore.pipeline import eval_env_config, load_maps, make_env, sim_params

logger = logging.getLogger(__name__)

_HERE = Path(__file__).resolve().parent
SHIPPED = {path.stem: path for path in sorted(_HERE.glob("*.pt"))}


def resolve_policy(name: str) -> Path:
    """The file of a shipped policy name (:data:`SHIPPED`) or of a path; raises
    FileNotFoundError naming both when it is neither."""
    if name in SHIPPED:
        return SHIPPED[name]
    if Path(name).is_file():
        return Path(name)
    raise FileNotFoundError(
        f"policy {name!r} is neither a shipped policy ({', '.join(SHIPPED) or 'none'}) nor a file"
    )


def load_q_actor(
    path: str | Path, env_cfg: DictConfig, maps: MapSet, **env_kwargs: Any
) -> tuple[QValueActor, TransformedEnv]:
    """The greedy Q-actor of a ``train.py`` checkpoint or exported policy, and its composed env.

    The env is :func:`~explore.pipeline.make_env` with the policy's observation settings
    (:data:`~explore.config.OBSERVATION_SETTINGS`) and everything else from ``env_cfg``
    (the evaluation's simulator, no APF reward, no early termination), keeping ``belief``.

    Args:
        path: checkpoint file (``checkpoints/last.pt``), exported policy file or shipped policy
            name, read by :func:`~explore.agents.checkpoint.read_checkpoint`.
        env_cfg: the evaluation's ``env`` config.
        maps: the evaluation's maps.
        env_kwargs: ``num_envs``, ``device``, ``seed`` for ``make_env``.

    Returns:
        ``(actor, env)``.
    """
    path = resolve_policy(str(path))
    state = read_checkpoint(path)
    trained = OmegaConf.create(state["config"])
    env = OmegaConf.create(OmegaConf.to_container(env_cfg, resolve=True))
    for key in OBSERVATION_SETTINGS:
        OmegaConf.update(env, key, OmegaConf.select(trained.env, key))
    trained_sim = dict(trained.env.sim, coverage_threshold=None)
    if trained_sim != dict(env["sim"], coverage_threshold=None):
        logger.warning("%s was trained with other simulator settings: %s", path, trained_sim)
    env_obj = make_env(env, maps, keep_belief=True, **env_kwargs)
    actor = make_q_actor(trained.model, env_obj)
    actor.load_state_dict(online_weights(state, path))
    return actor.eval(), env_obj


def load_policy(
    name: str = "dqn_houseexpo",
    maps: MapSet | None = None,
    num_envs: int = 1,
    device: str = "cpu",
    seed: int = 0,
    steps: int = 200,
) -> tuple[QValueActor | GoalPolicy, TransformedEnv]:
    """A shipped or exported policy as a TorchRL policy, with the env it acts in.

    Args:
        name: shipped policy name (:data:`SHIPPED`) or a policy / checkpoint / goal policy file.
        maps: a :class:`~explore.maps.MapSet`; default: 16 procedural plans (seed ``seed``) at
            the policy's simulator resolution.
        num_envs, device, seed: of the env.
        steps: episode budget (``StepCounter``); no early termination, no reward shaping.

    Returns:
        ``(policy, env)``, e.g. ``env.rollout(steps, policy)``. For a ``train.py`` policy: a
        greedy ``QValueActor`` (``observation`` -> ``action``) and the composed env of its
        training config (:func:`explore.pipeline.make_env`, keeping ``belief``). For a goal
        policy (``dqn_goal_houseexpo``): a :class:`~explore.agents.goal_policy.GoalPolicy`
        (``belief``, ``pose``, ``collided`` -> ``action``, on the CPU; ``is_init`` starts its rows
        afresh) and the simulator.
    """
    path = resolve_policy(name)
    goal = is_goal_policy(path)
    config = goal_policy_config(path) if goal else read_checkpoint(path)["config"]
    env_cfg = eval_env_config(OmegaConf.create(config).env, steps)
    if maps is None:
        procedural = OmegaConf.merge(env_cfg, {"source": "procedural"})
        maps = load_maps(procedural, num_maps=16, seed=seed)
    if not goal:
        return load_q_actor(path, env_cfg, maps, num_envs=num_envs, device=device, seed=seed)
    params = sim_params(env_cfg)
    base = GridExplorerEnv(maps, batch_size=num_envs, params=params, device=device, seed=seed)
    env = TransformedEnv(base, Compose(StepCounter(max_steps=steps), InitTracker()))
    return load_goal_policy(path, params), env


def export_policy(checkpoint: str | Path, out: str | Path) -> Path:
    """Write the greedy policy of a ``train.py`` checkpoint, without what only training needs
    (target network, optimiser, RNG states): the online Q-network's weights, the run's config
    and its counters. About a quarter of the checkpoint's size.

    Raises:
        CheckpointError: ``checkpoint`` is not a ``train.py`` checkpoint.
    """
    state = read_checkpoint(checkpoint)
    if is_exported_policy(state):
        raise CheckpointError(f"{checkpoint} is already an exported policy")
    policy = {
        "format": POLICY_FORMAT,
        "q_network": online_weights(state, checkpoint),
        "config": state["config"],
        "frames": state.get("frames"),
        "updates": state.get("updates"),
    }
    return save_checkpoint(out, policy)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Export a train.py checkpoint as a policy file.")
    parser.add_argument("checkpoint")
    parser.add_argument("out")
    args = parser.parse_args(argv)
    path = export_policy(args.checkpoint, args.out)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
