"""How much better than a planner one-step departures can do, knowing the map (an upper bound).

    python -m explore.studies.lookahead env=houseexpo maps.id_file=small_medium_train_200 \\
        maps.limit=18 --planner nearest_frontier --out lookahead.json

The rollout algorithm (Bertsekas): at every step ``t`` of an episode, try each action after the
history so far, follow the planner from ``t + 1`` to the end of the budget, and keep the action
whose whole episode has the best coverage AUC (the planner's own action on ties; never a
forward move into a wall the belief knows, which the action mask of a policy rules out, and which
would only wait a step). The simulator is deterministic, so each trial is exact, and the result
is never worse than the planner. It reads the true map through its trials, which a robot cannot:
it measures the headroom a policy that departs from the planner could at best claim, and where
in the episode the departures pay.

Each trial replays the history from the episode's start (the env has no state copy), so an
episode of ``T`` steps costs ``T`` batched episodes over ``3 x maps`` rows; ``--trial-steps N``
tries departures at the first ``N`` steps only (``N`` batched episodes). ``--actions`` saves
every map's actions and every trial's value (``trial_auc``: the AUC each action leads to at each
trial step, the planner's exact ``Q(s, a)`` on that map), read back by :func:`read_actions`.
"""

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import step_mdp
from tqdm import tqdm

from explore.baselines import BASELINES, make_baseline
from explore.contract import ACTION_MASK_KEY, COVERAGE_KEY
from explore.envs.grid_explorer import GridExplorerEnv
from explore.evaluation.metrics import coverage_auc
from explore.evaluation.runner import study_setup


@dataclass
class Lookahead:
    """One-step-lookahead episodes on ``E`` maps of ``T`` steps."""

    actions: torch.Tensor
    """``[E, T]`` int64: the improved policy's actions"""
    planner_actions: torch.Tensor
    """``[E, T]`` int64: the planner's action after the same history"""
    planner_coverage: torch.Tensor
    """``[E, T + 1]``: the planner's own episodes"""
    coverage: torch.Tensor
    """``[E, T + 1]``: the improved policy's episodes"""
    trial_auc: torch.Tensor
    """``[E, N, A]`` float32: at each of the ``N`` trial steps, the coverage AUC of the whole
    episode that takes action ``a`` there (after the improved policy's history) and follows the
    planner after it; NaN where the action mask rules ``a`` out. Exact values ``Q(s_t, a)`` of
    the planner, read from the true map"""

    @property
    def departures(self) -> torch.Tensor:
        """``[E, T]`` bool: the steps where the improved policy leaves the planner."""
        return self.actions != self.planner_actions


def one_step_lookahead(
    planner: TensorDictModuleBase,
    env: GridExplorerEnv,
    map_index: torch.Tensor,
    start_seed: int,
    steps: int,
    progress: tqdm | None = None,
    trial_steps: int | None = None,
) -> Lookahead:
    """The rollout algorithm's episodes on the maps ``map_index`` ``[E]`` (see the module
    docstring).

    Args:
        planner: a baseline with ``reset()`` that acts on the bare env's ``belief`` and ``pose``.
        env: a :class:`GridExplorerEnv` of batch ``A x E`` (``A`` actions; row ``a + A * i``
            tries action ``a`` on map ``i``) whose episodes run ``steps`` steps or more.
        start_seed: seed of every episode's start pose.
        progress: a tqdm bar advanced by one per episode step simulated.
        trial_steps: try departures only at the first ``trial_steps`` steps (default all) and
            follow the planner after them: ``trial_steps`` batched episodes instead of
            ``steps``, for the early steps where most departures pay.
    """
    maps = map_index.numel()
    num_actions = int(env.action_spec.space.n)
    if env.batch_size != (num_actions * maps,):
        raise ValueError(f"env batch must be {num_actions} x {maps} maps, got {env.batch_size}")
    rows_map = map_index.repeat_interleave(num_actions)
    trial = torch.arange(num_actions).repeat(maps)
    actions = torch.zeros(maps, steps, dtype=torch.int64)
    planner_actions = torch.zeros(maps, steps, dtype=torch.int64)
    planner_coverage = coverage = None
    trial_steps = steps if trial_steps is None else min(trial_steps, steps)
    trial_auc = torch.zeros(maps, trial_steps, num_actions)
    for t in range(trial_steps):
        env.request_starts(rows_map, torch.full_like(rows_map, start_seed))
        td = env.reset()
        planner.reset()
        curves = [td[COVERAGE_KEY].reshape(-1)]
        followed = torch.zeros(maps * num_actions, steps, dtype=torch.int64)
        for s in range(steps):
            td = planner(td)  # every step: the planner keeps its plan and map layers up to date
            followed[:, s] = td["action"]
            if s < t:
                td["action"] = actions[:, s].repeat_interleave(num_actions)
            elif s == t:
                planner_actions[:, t] = td["action"].view(maps, num_actions)[:, 0]
                allowed = td[ACTION_MASK_KEY].view(maps, num_actions, num_actions)[:, 0]
                td["action"] = trial.clone()
            td = env.step(td)
            curves.append(td["next", COVERAGE_KEY].reshape(-1))
            td = step_mdp(td)
            if progress is not None:
                progress.update(1)
        curves = torch.stack(curves, 1).view(maps, num_actions, steps + 1)
        auc = coverage_auc(curves.flatten(0, 1)).view(maps, num_actions)
        own = planner_actions[:, t]
        own_auc = auc.gather(1, own[:, None]).squeeze(1)
        best = auc.masked_fill(~allowed, -torch.inf).max(1)  # no departure into a known wall
        trial_auc[:, t] = auc.masked_fill(~allowed, torch.nan)
        actions[:, t] = torch.where(best.values > own_auc, best.indices, own)
        if t == 0:
            planner_coverage = curves[torch.arange(maps), own]
        coverage = curves[torch.arange(maps), actions[:, t]]
    if trial_steps < steps:  # the planner's own actions after the last trial
        chosen = followed.view(maps, num_actions, steps)[torch.arange(maps), actions[:, t]]
        actions[:, trial_steps:] = planner_actions[:, trial_steps:] = chosen[:, trial_steps:]
    return Lookahead(actions, planner_actions, planner_coverage, coverage, trial_auc)


_ACTIONS_FIELDS = {
    "maps": list,
    "start_seed": int,
    "planner": str,
    "trial_steps": int,
    "actions": torch.Tensor,
    "planner_actions": torch.Tensor,
    "trial_auc": torch.Tensor,
}


def read_actions(path: str | Path) -> dict:
    """An ``--actions`` file: ``maps`` (names, ``E``), ``start_seed``, ``planner``,
    ``trial_steps`` (``N``), ``actions`` and ``planner_actions`` (``[E, T]``, stored int8,
    returned int64) and ``trial_auc`` (``[E, N, A]`` float32, NaN for masked actions).

    Raises:
        ValueError: the file is not one, naming what is missing or malformed.
    """
    try:
        labels = torch.load(path, weights_only=True)
    except Exception as err:
        raise ValueError(f"{path}: not a lookahead --actions file ({err})") from None
    if not isinstance(labels, dict):
        raise ValueError(f"{path}: not a lookahead --actions file (a {type(labels).__name__})")
    for key, kind in _ACTIONS_FIELDS.items():
        if not isinstance(labels.get(key), kind):
            raise ValueError(f"{path}: {key!r} is missing or not a {kind.__name__}")
    shape = (len(labels["maps"]), labels["actions"].shape[-1])
    for key in ("actions", "planner_actions"):
        if tuple(labels[key].shape) != shape:
            raise ValueError(f"{path}: {key} must be [maps, steps] = {list(shape)}")
        labels[key] = labels[key].to(torch.int64)
    if labels["trial_auc"].shape[:2] != (shape[0], labels["trial_steps"]):
        raise ValueError(f"{path}: trial_auc must be [maps, trial_steps, actions]")
    return labels


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--planner", default="nearest_frontier", choices=sorted(BASELINES))
    parser.add_argument(
        "--trial-steps", type=int, default=None, help="try departures at the first N steps only"
    )
    parser.add_argument(
        "--actions", type=Path, default=None, help="save the maps' actions (torch.save) here"
    )
    args, cfg, maps, params = study_setup(parser, argv)
    planner = make_baseline(args.planner, params)
    env = GridExplorerEnv(maps, batch_size=3 * len(maps), params=params, seed=cfg.seed)
    trials = min(args.trial_steps or cfg.steps, cfg.steps)
    with tqdm(total=trials * cfg.steps, desc=f"lookahead on {args.planner}", unit="step") as bar:
        result = one_step_lookahead(
            planner, env, torch.arange(len(maps)), cfg.start_seed, cfg.steps, bar, trials
        )
    if args.actions is not None:
        torch.save(
            {
                "maps": list(maps.names),
                "start_seed": cfg.start_seed,
                "planner": args.planner,
                "trial_steps": trials,
                "actions": result.actions.to(torch.int8),  # actions are 0-2
                "planner_actions": result.planner_actions.to(torch.int8),
                "trial_auc": result.trial_auc,
            },
            args.actions,
        )
    planner_auc, improved_auc = coverage_auc(result.planner_coverage), coverage_auc(result.coverage)
    gain = improved_auc - planner_auc
    figures = {
        "planner": args.planner,
        "trial_steps": trials,
        "maps": list(maps.names),
        "planner_auc": planner_auc.mean().item(),
        "lookahead_auc": improved_auc.mean().item(),
        "gain": gain.mean().item(),
        "gain_per_map": gain.tolist(),
        "departure_share": result.departures.float().mean().item(),
        "departure_share_by_phase": {
            f"{a}-{b}": result.departures[:, a:b].float().mean().item()
            for a, b in ((0, 25), (25, 50), (50, 100), (100, cfg.steps))
            if a < cfg.steps
        },
    }
    print(
        f"{args.planner} AUC {figures['planner_auc']:.4f}, one-step lookahead with the map "
        f"{figures['lookahead_auc']:.4f} (+{figures['gain']:.4f}) on {len(maps)} maps; it departs "
        f"in {figures['departure_share']:.1%} of steps",
        file=sys.stderr,
    )
    if args.out is not None:
        args.out.write_text(json.dumps(figures, indent=1))
    return figures


if __name__ == "__main__":
    main()
