"""How often a hinted policy does what its planner hint says, by phase of the episode, and
what its departures are worth when it trusts the planner by a bonus.

    python -m explore.studies.hint_agreement dqn_houseexpo \\
        --id-file small_medium_test_100
    python -m explore.studies.hint_agreement CHECKPOINT --id-file small_medium_train_200 \\
        --bonus 0 1 2 4

A policy trained with :class:`~explore.transforms.PlannerHintTransform` sees the action of a
frontier planner at every step; this measures, on the eval protocol's episodes (fixed starts,
greedy, the full step budget), the fraction of steps whose ``action`` equals
``planner_action`` over each phase.

For a goal policy (``dqn_goal_houseexpo``) it counts the decisions that choose another
frontier cluster than candidate 0, by phase of the episode: ``nearest_frontier``'s cluster, or
``predicted_nearest_frontier``'s for a policy that reads the map predictor.

With ``--bonus``, the policy acts through :class:`HintBonus` for each bonus in turn, and each
one's AUC is compared map by map with following the hint (the planner itself, on the same
episodes' starts): its paired difference, 95% bootstrap interval and maps better / worse.
"""

import argparse
import os

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from explore.agents.checkpoint import read_checkpoint
from explore.agents.goal_policy import (
    DEPARTURE_PHASES,
    GoalPolicy,
    goal_policy_config,
    is_goal_policy,
)
from explore.contract import PLANNER_ACTION_KEY
from explore.evaluation.metrics import coverage_auc
from explore.evaluation.paired import bootstrap_interval
from explore.evaluation.protocol import run_episodes
from explore.maps.houseexpo import HOUSEEXPO_PATH_VARIABLE
from explore.pipeline import load_maps
from explore.policies import load_policy, resolve_policy
from explore.threads import use_threads

PHASES = ((0, 25), (25, 50), (50, 100), (100, 200), (0, 200))


class _AgreementRecorder(TensorDictModuleBase):
    """``policy``, noting at every call whether its action is the planner's."""

    def __init__(self, policy: TensorDictModuleBase) -> None:
        super().__init__()
        self.policy = policy
        self.in_keys, self.out_keys = policy.in_keys, policy.out_keys
        self.same: list[torch.Tensor] = []

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if PLANNER_ACTION_KEY not in tensordict.keys():
            raise KeyError(f"the env writes no {PLANNER_ACTION_KEY!r}: it has no planner hint")
        tensordict = self.policy(tensordict)
        hint = tensordict.get(PLANNER_ACTION_KEY)
        self.same.append(tensordict.get("action").reshape(-1) == hint.reshape(-1))
        return tensordict


class HintBonus(TensorDictModuleBase):
    """A hinted Q-actor that trusts its planner by ``bonus``: it takes
    ``argmax_a Q(s, a) + bonus * [a == planner_action]`` (Q-values as the actor writes them in
    ``action_value`` ``[B, A]``, in the units of its returns: explored m^2 plus any shaping), so it
    leaves the planner only where its own values favour another action by more than
    ``bonus``. 0 is the actor's greedy policy; ``inf`` follows the hint."""

    def __init__(self, actor: TensorDictModuleBase, bonus: float) -> None:
        super().__init__()
        self.actor, self.bonus = actor, float(bonus)
        self.in_keys = [*actor.in_keys, PLANNER_ACTION_KEY]
        self.out_keys = list(actor.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        hint = tensordict.get(PLANNER_ACTION_KEY).reshape(-1)
        if self.bonus == float("inf"):
            return tensordict.set("action", hint.clone())
        tensordict = self.actor(tensordict)
        values = tensordict.get("action_value")
        bonus = torch.zeros_like(values).scatter_(1, hint[:, None], self.bonus)
        return tensordict.set("action", (values + bonus).argmax(1))


def hint_agreement(
    policy: TensorDictModuleBase,
    env: EnvBase,
    start_seed: int = 0,
    steps: int = 200,
    phases: tuple[tuple[int, int], ...] = PHASES,
) -> dict[str, float]:
    """Fraction of robot-steps in each ``(first, last)`` step range (end excluded) where the
    policy's action is the planner's, over :func:`~explore.evaluation.protocol.run_episodes`'
    episodes (env row ``i`` on map ``i``, the start of ``start_seed``).

    Raises:
        KeyError: the env writes no ``planner_action`` (no planner hint).
    """
    recorder = _AgreementRecorder(policy)
    run_episodes(recorder, env, torch.arange(env.batch_size[0]), start_seed, steps)
    agree = torch.stack(recorder.same).to(torch.float32)
    return {f"{a}-{b}": agree[a:b].mean().item() for a, b in phases if a < min(b, steps)}


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="shipped policy name or policy / checkpoint file")
    parser.add_argument("--id-file", required=True, help="HouseExpo ids to evaluate")
    parser.add_argument(
        "--houseexpo-path",
        default=os.environ.get(HOUSEEXPO_PATH_VARIABLE, "data/houseexpo/json.tar.gz"),
        help=f"HouseExpo's json.tar.gz (default: ${HOUSEEXPO_PATH_VARIABLE} or data/houseexpo/)",
    )
    parser.add_argument("--limit", type=int, default=None, help="keep the first maps only")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--bonus", type=float, nargs="+", default=None, help="act through HintBonus with each"
    )
    args = parser.parse_args(argv)
    use_threads(args.threads)
    path = resolve_policy(args.policy)
    goal = is_goal_policy(path)
    trained = OmegaConf.create(
        goal_policy_config(path) if goal else read_checkpoint(path)["config"]
    )
    env_cfg = OmegaConf.merge(trained.env, {"houseexpo_path": args.houseexpo_path})
    # the maps at the policy's own resolution
    maps = load_maps(env_cfg, id_file=args.id_file, limit=args.limit)
    actor, env = load_policy(args.policy, maps=maps, num_envs=len(maps))
    if goal:
        return goal_departures(actor, env)
    if args.bonus is not None:
        return bonus_comparison(actor, env, args.bonus)
    result = hint_agreement(actor, env)
    for phase, value in result.items():
        print(f"steps {phase}: the action is the planner's in {value:.3f} of steps")
    return result


def goal_departures(policy: GoalPolicy, env: EnvBase, steps: int = 200) -> dict[str, float]:
    """A goal policy's decisions on ``env``'s maps (row ``i`` on map ``i``, start seed 0), and
    the share of them that choose another cluster than ``nearest_frontier``'s, by phase of the
    episode (:data:`~explore.agents.goal_policy.DEPARTURE_PHASES`). Printed and returned."""
    run_episodes(policy, env, torch.arange(env.batch_size[0]), 0, steps)
    ends = (*DEPARTURE_PHASES[1:], steps)
    result = {}
    for k, (first, last) in enumerate(zip(DEPARTURE_PHASES, ends, strict=True)):
        if first >= steps:
            break
        last = min(last, steps)
        decisions, departures = int(policy.decisions[k]), int(policy.departures[k])
        result[f"{first + 1}-{last}"] = departures / max(decisions, 1)
        print(f"steps {first + 1}-{last}: {departures} of {decisions} decisions depart")
    total, departed = int(policy.decisions.sum()), int(policy.departures.sum())
    result["all"] = departed / max(total, 1)
    print(f"all steps: {departed} of {total} decisions depart ({result['all']:.3f})")
    return result


def bonus_comparison(
    actor: TensorDictModuleBase, env: EnvBase, bonuses: list[float], steps: int = 200
) -> dict[str, dict[str, float]]:
    """Each :class:`HintBonus` of ``actor`` against following the hint, on ``env``'s maps (row
    ``i`` on map ``i``, start seed 0): AUC, its paired difference to the planner's with a 95%
    bootstrap interval over maps, maps better / worse, and the share of steps departing.
    Printed, and returned by bonus."""
    index = torch.arange(env.batch_size[0])
    planner = coverage_auc(
        run_episodes(HintBonus(actor, float("inf")), env, index, 0, steps).coverage
    )
    print(f"following the hint (the planner): AUC {planner.mean():.4f}")
    figures = {}
    for bonus in bonuses:
        recorder = _AgreementRecorder(HintBonus(actor, bonus))
        auc = coverage_auc(run_episodes(recorder, env, index, 0, steps).coverage)
        gain = auc - planner
        low, high = bootstrap_interval(gain)
        figures[str(bonus)] = row = {
            "auc": auc.mean().item(),
            "gain": gain.mean().item(),
            "low": low,
            "high": high,
            "better": int((gain > 0).sum()),
            "worse": int((gain < 0).sum()),
            "departures": 1.0 - torch.stack(recorder.same).float().mean().item(),
        }
        print(
            f"bonus {bonus:g}: AUC {row['auc']:.4f}, {row['gain']:+.4f} [{low:+.4f}, {high:+.4f}] "
            f"against the planner, {row['better']} maps better / {row['worse']} worse, departs "
            f"in {row['departures']:.2%} of steps"
        )
    return figures


if __name__ == "__main__":
    main()
