"""How much better than ``nearest_frontier`` a choice of goals can do, knowing the map (a ceiling
for the goal-level env's action space).

    python -m explore.studies.goal_lookahead env=houseexpo maps.id_file=small_medium_train_200 \\
        maps.limit=18 --trial-steps 40 --out goal_lookahead.json

The rollout algorithm over the goal driver's candidates: at each decision made in the first
``--trial-steps`` env steps, try each listed candidate after the choices so far, then always
candidate 0 (the cluster of the nearest viewing pose: ``nearest_frontier``) to the end of the
budget, and keep the candidate whose whole episode has the best coverage AUC (candidate 0 on
ties). Later decisions are ``nearest_frontier``'s. The simulator and the driver are
deterministic, so each trial is exact and the result never worse than the planner; it reads the
true map through its trials, so it is a ceiling, not a policy. Each trial replays the episode
from its start (``K`` rows per house, one per candidate), one round per decision tried.
"""

import argparse
import json

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tqdm import tqdm

from explore.agents.goal_policy import GoalPolicy
from explore.baselines.goal_driver import GoalDriverSettings
from explore.contract import EPISODE_STEPS_KEY, GOAL_MASK_KEY
from explore.envs.grid_explorer import GridExplorerEnv
from explore.evaluation.metrics import coverage_auc
from explore.evaluation.protocol import run_episodes
from explore.evaluation.runner import study_setup


class ScriptedChooser(TensorDictModuleBase):
    """Row ``r`` takes ``scripts[r][i]`` at its ``i``-th decision, candidate 0 after its script
    ends; it records the episode step and the candidates listed at each scripted decision."""

    def __init__(self, scripts: list[list[int]]) -> None:
        super().__init__()
        self.in_keys, self.out_keys = [GOAL_MASK_KEY, EPISODE_STEPS_KEY], ["action"]
        self.scripts = scripts
        self.count = torch.zeros(len(scripts), dtype=torch.int64)
        self.listed: dict[tuple[int, int], int] = {}  # (row, decision) -> candidates listed
        self.step_of: dict[tuple[int, int], int] = {}  # (row, decision) -> episode step

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        mask = tensordict.get(GOAL_MASK_KEY)
        steps = tensordict.get(EPISODE_STEPS_KEY).reshape(-1)
        action = torch.zeros(mask.shape[0], dtype=torch.int64)
        for row in mask.any(1).nonzero().reshape(-1).tolist():
            i = int(self.count[row])
            self.listed[row, i], self.step_of[row, i] = int(mask[row].sum()), int(steps[row])
            if i < len(self.scripts[row]):
                action[row] = self.scripts[row][i]
            self.count[row] += 1
        tensordict.set("action", action)
        return tensordict


def episodes(scripts, maps, params, map_index, start_seed, steps, settings):
    """Run one episode per script; returns ``(auc [R], chooser)``."""
    chooser = ScriptedChooser(scripts)
    policy = GoalPolicy(chooser, params, settings)
    env = GridExplorerEnv(maps, batch_size=len(scripts), params=params, seed=0)
    curves = run_episodes(policy, env, map_index, start_seed, steps)
    return coverage_auc(curves.coverage), chooser


def goal_lookahead(maps, params, start_seed: int, steps: int, trial_steps: int, k: int) -> dict:
    """The ceiling of the module docstring on every map of ``maps``: per map the planner's AUC,
    the lookahead's, its choices and at which decisions it departed."""
    settings = GoalDriverSettings(max_candidates=k)
    num = len(maps)
    map_index = torch.arange(num).repeat_interleave(k)
    prefixes: list[list[int]] = [[] for _ in range(num)]
    active = [True] * num
    best_auc = torch.zeros(num)
    planner_auc = None
    with tqdm(desc="decisions tried", unit="round") as bar:
        while any(active):
            scripts = [prefixes[e] + [j] for e in range(num) for j in range(k)]
            auc, chooser = episodes(scripts, maps, params, map_index, start_seed, steps, settings)
            auc = auc.reshape(num, k)
            if planner_auc is None:
                planner_auc = auc[:, 0].clone()
            for e in range(num):
                if not active[e]:
                    continue
                d, row = len(prefixes[e]), e * k
                listed = chooser.listed.get((row, d), 0)
                if chooser.step_of.get((row, d), steps) >= trial_steps or listed == 0:
                    active[e] = False
                    best_auc[e] = auc[e, 0]
                    continue
                values = auc[e, :listed]
                choice = int(values.argmax()) if values.max() > values[0] + 1e-6 else 0
                prefixes[e].append(choice)
                best_auc[e] = values[choice]
            bar.update(1)
    return {
        "planner_auc": planner_auc.tolist(),
        "lookahead_auc": best_auc.tolist(),
        "choices": prefixes,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trial-steps", type=int, default=40)
    parser.add_argument("--candidates", type=int, default=8)
    args, cfg, maps, params = study_setup(parser, argv)
    figures = goal_lookahead(
        maps, params, cfg.start_seed, cfg.steps, args.trial_steps, args.candidates
    )
    planner, lookahead = (
        torch.tensor(figures["planner_auc"]),
        torch.tensor(figures["lookahead_auc"]),
    )
    gain = lookahead - planner
    departures = sum(sum(c != 0 for c in choices) for choices in figures["choices"])
    tried = sum(len(choices) for choices in figures["choices"])
    print(
        f"{len(maps)} houses: nearest_frontier {planner.mean():.3f}, goal lookahead "
        f"{lookahead.mean():.3f} (+{gain.mean():.3f}; gains on {(gain > 0).sum()} houses); "
        f"departed at {departures} of {tried} decisions tried"
    )
    figures["maps"] = list(maps.names)
    if args.out is not None:
        args.out.write_text(json.dumps(figures, indent=1))
    return figures


if __name__ == "__main__":
    main()
