"""The policies an evaluation compares, each with the env it acts in, over one shared map set.

A policy is named by a string: a baseline name (:data:`explore.baselines.BASELINES`), a shipped
policy (:data:`explore.policies.SHIPPED`) or the path of a checkpoint written by ``train.py``,
of an exported policy or of a goal policy written by ``python -m explore.training.goal`` (it
acts in the bare env like a baseline: :class:`~explore.agents.goal_policy.GoalPolicy`).
:func:`lineup_problems` checks every name (and reads every file) before anything runs, so a
misspelt third policy never costs the first two's results.

Baselines act in the bare :class:`~explore.envs.GridExplorerEnv` (they read ``belief`` and
``pose``; the ``predicted_*`` ones behind the shipped map predictor,
:func:`~explore.prediction.free_prior.with_predicted_prior`); a learned policy acts in the
composed env of its training config (frames, global map: :func:`explore.policies.load_q_actor`)
with ``belief`` kept. Every env is built over the same :class:`~explore.maps.MapSet` with the
evaluation's simulator parameters, so all policies see the same maps, starts, sensor and
motion; reward shaping is off and episodes never terminate early.
"""

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from omegaconf import DictConfig
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from explore.agents.checkpoint import CheckpointError, read_checkpoint
from explore.agents.goal_policy import is_goal_policy, load_goal_policy
from explore.baselines import BASELINES, make_baseline
from explore.envs.grid_explorer import GridExplorerEnv
from explore.maps import MapSet
from explore.pipeline import sim_params
from explore.policies import load_q_actor, resolve_policy
from explore.prediction.free_prior import with_predicted_prior

PolicyFactory = Callable[[int], tuple[TensorDictModuleBase, EnvBase]]


def lineup_problems(names: Sequence[str]) -> list[str]:
    """One message per policy name that cannot be evaluated: neither a baseline nor a shipped
    policy nor a readable checkpoint or policy file (each file is read once, here)."""
    problems = []
    for name in names:
        if name in BASELINES:
            continue
        try:
            path = resolve_policy(name)
            if is_goal_policy(path):
                continue
            read_checkpoint(path)
        except FileNotFoundError as error:
            problems.append(f"policies: {error}; baselines: {', '.join(BASELINES)}")
        except CheckpointError as error:
            problems.append(f"policies: {error}")
    return problems


def policy_factory(
    name: str,
    env_cfg: DictConfig,
    maps: MapSet,
    baseline_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
    seed: int = 0,
    device: str = "cpu",
) -> PolicyFactory:
    """``make(num_envs) -> (policy, env)`` for the policy ``name`` (baseline or checkpoint;
    checked by :func:`lineup_problems`).

    Args:
        env_cfg: the evaluation env config (from :func:`explore.pipeline.eval_env_config`).
        baseline_kwargs: keyword arguments of each baseline, by name.
    """
    if name in BASELINES:
        params = sim_params(env_cfg)
        kwargs = dict((baseline_kwargs or {}).get(name, {}))

        def make_baseline_env(num_envs: int):
            env = GridExplorerEnv(
                maps, batch_size=num_envs, params=params, device=device, seed=seed
            )
            return with_predicted_prior(make_baseline(name, params, **kwargs)), env

        return make_baseline_env
    path = resolve_policy(name)
    if is_goal_policy(path):
        params = sim_params(env_cfg)

        def make_goal_policy_env(num_envs: int):
            env = GridExplorerEnv(
                maps, batch_size=num_envs, params=params, device=device, seed=seed
            )
            return load_goal_policy(path, params), env

        return make_goal_policy_env

    def make_learned(num_envs: int):
        return load_q_actor(path, env_cfg, maps, num_envs=num_envs, device=device, seed=seed)

    return make_learned
