"""Demonstrations of where to go: a lookahead over the goal env's candidates on the true map,
for DQfD (``demo_source=lookahead`` in ``configs/train_goal.yaml``), from training houses only::

    python -m explore.training.goal_demos --out demos.pt env=houseexpo env.num_maps=300

The rollout algorithm with ``nearest_frontier`` as its base policy: at each decision made in
the first ``trial_steps`` env steps, try each of the first ``tried`` candidates after the choices
kept so far, then candidate 0 (``nearest_frontier``'s cluster) to the end of the budget, and keep
the candidate whose whole episode has the best coverage AUC (candidate 0 on ties). Later
decisions are the planner's. The simulator and the driver are deterministic, so each trial is
exact and the result never worse than the planner. Each round replays the episodes from their
start, one row per house and candidate tried; every decision that takes candidate 0 lists only
the planner's cluster, at the cost of its search alone (``follow_planner``). It reads the
true map through its trials: its choices are labels and a measured ceiling, never a policy.

:func:`record_demos` then plays the kept choices in :class:`~explore.envs.goal_env.GoalExplorerEnv`
and keeps every decision as a transition labelled with its choice (:data:`ORACLE_GOAL_KEY`).
"""

import argparse
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import step_mdp
from tqdm import tqdm

from explore.agents.goal_policy import GoalPolicy
from explore.baselines.goal_driver import GoalDriverSettings
from explore.config import goal_train_config_problems
from explore.contract import EPISODE_STEPS_KEY, FOLLOW_PLANNER_KEY, GOAL_MASK_KEY
from explore.envs.goal_env import TRANSITION_KEYS, GoalEnvSettings, GoalExplorerEnv
from explore.envs.grid_explorer import GridExplorerEnv
from explore.evaluation.metrics import coverage_auc
from explore.evaluation.protocol import run_episodes
from explore.evaluation.runner import CONFIGS
from explore.maps import MapSet
from explore.pipeline import eval_env_config, make_maps, sim_params
from explore.prediction.free_prior import decision_free_prior
from explore.sim.params import SimParams
from explore.threads import use_threads
from explore.training.goal_oracle import ORACLE_GOAL_KEY

DEMOS_KIND = "goal_lookahead_demos"
"""The ``kind`` entry of a demonstrations file (:func:`save_demos`)."""


class ScriptedChooser(TensorDictModuleBase):
    """Row ``r`` takes ``scripts[r][i]`` at its ``i``-th decision and candidate 0 after its
    script ends (``follow_planner`` where its next choice is 0); it records the episode step and
    the number of candidates listed at each scripted decision."""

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
        follow = torch.zeros(mask.shape[0], dtype=torch.bool)
        for row in mask.any(1).nonzero().reshape(-1).tolist():
            i, script = int(self.count[row]), self.scripts[row]
            if i < len(script):
                self.listed[row, i], self.step_of[row, i] = int(mask[row].sum()), int(steps[row])
                action[row] = script[i]
            follow[row] = i + 1 >= len(script) or script[i + 1] == 0
            self.count[row] += 1
        tensordict.set("action", action)
        tensordict.set(FOLLOW_PLANNER_KEY, follow)
        return tensordict


def scripted_aucs(scripts, maps, params, map_index, start_seed, steps, settings):
    """One episode per script on the maps ``map_index [R]``: ``(auc [R], chooser)``."""
    chooser = ScriptedChooser(scripts)
    policy = GoalPolicy(chooser, params, settings, free_prior=decision_free_prior(settings))
    env = GridExplorerEnv(maps, batch_size=len(scripts), params=params, seed=0)
    curves = run_episodes(policy, env, map_index, start_seed, steps)
    return coverage_auc(curves.coverage), chooser


def goal_lookahead(
    maps: MapSet,
    params: SimParams,
    start_seed: int,
    steps: int,
    trial_steps: int,
    tried: int,
    settings: GoalDriverSettings | None = None,
) -> dict:
    """The lookahead of the module docstring on every map of ``maps``, trying the first
    ``tried`` candidates of each decision in the first ``trial_steps`` env steps of ``steps``.

    Returns:
        ``planner_auc`` and ``lookahead_auc`` (per map), ``choices`` (per map, the candidate
        kept at each decision tried; the planner's afterwards) and ``steps_of`` (the episode
        step of each).
    """
    settings = GoalDriverSettings() if settings is None else settings
    if not 2 <= tried <= settings.max_candidates:
        raise ValueError(
            f"tried={tried} must be from 2 to the candidates listed ({settings.max_candidates})"
        )
    num = len(maps)
    prefixes: list[list[int]] = [[] for _ in range(num)]
    steps_of: list[list[int]] = [[] for _ in range(num)]
    planner_auc, _ = scripted_aucs(
        [[] for _ in range(num)], maps, params, torch.arange(num), start_seed, steps, settings
    )
    best_auc = planner_auc.clone()  # each row's kept script, then candidate 0
    active = list(range(num))
    with tqdm(total=num, desc="houses labelled", unit="house") as bar:
        while active:
            # candidate 0 after the kept choices is the kept episode itself: best_auc
            scripts = [prefixes[e] + [j] for e in active for j in range(1, tried)]
            map_index = torch.tensor(active).repeat_interleave(tried - 1)
            auc, chooser = scripted_aucs(
                scripts, maps, params, map_index, start_seed, steps, settings
            )
            auc = auc.reshape(len(active), tried - 1)
            still = []
            for i, e in enumerate(active):
                d, row = len(prefixes[e]), i * (tried - 1)
                listed = min(chooser.listed.get((row, d), 0), tried)
                step = chooser.step_of.get((row, d), steps)
                if step >= trial_steps or listed == 0:
                    bar.update(1)
                    continue
                values = torch.cat([best_auc[e : e + 1], auc[i, : listed - 1]])
                choice = int(values.argmax()) if values.max() > values[0] + 1e-6 else 0
                prefixes[e].append(choice)
                steps_of[e].append(step)
                best_auc[e] = values[choice]
                still.append(e)
            active = still
            bar.set_postfix(active=len(active))
    return {
        "planner_auc": planner_auc.tolist(),
        "lookahead_auc": best_auc.tolist(),
        "choices": prefixes,
        "steps_of": steps_of,
    }


def record_demos(
    maps: MapSet,
    params: SimParams,
    choices: list[list[int]],
    settings: GoalEnvSettings,
    start_seed: int,
) -> TensorDictBase:
    """Play ``choices`` (one script per map, candidate 0 after it) in the goal env, one row per
    map, and keep every decision: ``[N]`` transitions of :data:`TRANSITION_KEYS`, each labelled
    with its choice under :data:`ORACLE_GOAL_KEY`, in episode order map after map (with
    ``map`` ``[N]`` int64 and ``("next", "done")`` closing each episode)."""
    num = len(maps)
    base = GridExplorerEnv(maps, batch_size=num, params=params, seed=0)
    env = GoalExplorerEnv(base, settings, free_prior=decision_free_prior(settings))
    env.request_starts(torch.arange(num), torch.full((num,), start_seed))
    chooser = ScriptedChooser(choices)
    td = env.reset()
    finished = torch.zeros(num, dtype=torch.bool)
    decisions: list[list[TensorDictBase]] = [[] for _ in range(num)]
    while not finished.all():
        td = env.step(chooser(td))
        kept = td.select(*TRANSITION_KEYS)
        kept.set(ORACLE_GOAL_KEY, td.get("action").clone())
        for row in (~finished).nonzero().reshape(-1).tolist():
            decisions[row].append(kept[row].clone())
        finished |= td.get(("next", "done")).reshape(-1)
        td = step_mdp(td)
    rows = []
    for row, episode in enumerate(decisions):
        stacked = torch.stack(episode)
        stacked.set("map", torch.full((len(episode),), row, dtype=torch.int64))
        rows.append(stacked)
    return torch.cat(rows)


def save_demos(path: str | Path, demos: TensorDictBase, names: list[str], meta: dict) -> None:
    """Write ``demos`` (:func:`record_demos`) with the names of their maps and ``meta`` (the
    driver's settings under ``goal``, the lookahead's figures)."""
    torch.save(
        {"kind": DEMOS_KIND, "transitions": demos.to_dict(), "maps": names, "meta": meta}, path
    )


def load_demos(
    path: str | Path, settings: GoalDriverSettings, held_out: set[str]
) -> tuple[TensorDictBase, list[str]]:
    """The transitions and map names of a file written by :func:`save_demos`.

    Raises:
        ValueError: the file is not a demonstrations file, its driver lists candidates another
            way than ``settings``, or it was made on a map of ``held_out`` (ids evaluated on).
    """
    saved = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(saved, dict) or saved.get("kind") != DEMOS_KIND:
        raise ValueError(f"{path} is not a demonstrations file (python -m {__name__})")
    theirs = saved["meta"]["goal"]
    ours = {key: value for key, value in vars(settings).items() if key in theirs}
    if ours != theirs:
        differ = sorted(key for key in theirs if theirs[key] != ours.get(key))
        raise ValueError(
            f"{path} was made with other goal driver settings ({', '.join(differ)}) than this "
            "run's goal group"
        )
    shared = sorted(set(saved["maps"]) & held_out)
    if shared:
        raise ValueError(
            f"{path} holds demonstrations on {len(shared)} held-out houses (e.g. {shared[0]}): "
            "make them on training houses only"
        )
    transitions = TensorDict.from_dict(
        saved["transitions"], batch_size=[saved["transitions"]["action"].shape[0]]
    )
    return transitions, saved["maps"]


def main(argv: list[str] | None = None) -> Path:
    """Label the training maps of a ``configs/train_goal.yaml`` config (``env.num_maps`` of
    them; overrides as for training, its checks hold, the test split refused) and write the
    demonstrations to ``--out``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trial-steps", type=int, default=40)
    parser.add_argument("--tried", type=int, default=4, help="candidates tried per decision")
    parser.add_argument("--start-seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("overrides", nargs="*", help="configs/train_goal.yaml overrides")
    args = parser.parse_args(argv)
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(config_name="train_goal", overrides=args.overrides)
    problems = goal_train_config_problems(cfg)
    if problems:
        raise SystemExit("goal_demos: " + "; ".join(problems))
    use_threads(cfg.threads)
    maps = make_maps(cfg.env)
    settings = GoalEnvSettings(**OmegaConf.to_container(cfg.goal), gamma=cfg.gamma)
    budget = settings.budget_steps
    trials = sim_params(eval_env_config(cfg.env, budget))  # AUCs over whole budgets
    figures = goal_lookahead(
        maps, trials, args.start_seed, budget, args.trial_steps, args.tried, settings
    )
    params = sim_params(cfg.env)  # the transitions as training collects them
    demos = record_demos(maps, params, figures["choices"], settings, args.start_seed)
    planner, lookahead = (torch.tensor(figures[key]) for key in ("planner_auc", "lookahead_auc"))
    departures = sum(sum(c != 0 for c in choices) for choices in figures["choices"])
    print(
        f"{len(maps)} houses: nearest_frontier {planner.mean():.3f}, lookahead "
        f"{lookahead.mean():.3f}; {departures} departures in {demos.shape[0]} decisions"
    )
    meta = {
        "goal": OmegaConf.to_container(cfg.goal),
        "trial_steps": args.trial_steps,
        "tried": args.tried,
        "start_seed": args.start_seed,
        **figures,
    }
    save_demos(args.out, demos, list(maps.names), meta)
    return args.out


if __name__ == "__main__":
    main()
