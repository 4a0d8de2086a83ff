"""What a prior over the unseen map can add to each planner's rule: the rule with no prior, with
the map predictor's, and with the true map's (an oracle, never a baseline).

    python -m explore.studies.prior_ceiling env=houseexpo maps.id_file=small_medium_train_200 \\
        --rule info_gain_frontier --rule distance_advantage:gain_weight=0.25 --out ceiling.json

A rule is a planner whose objective has the gain term ``I(x)`` (the expected new area within
laser range of a frontier cluster, :mod:`explore.baselines.motion_planners`), written
``name[:setting=value,...]``. Each rule runs with each prior of ``--priors``:

* ``belief``: every unknown cell may be free (the rule as shipped);
* ``predicted``: each unknown cell counts the shipped map predictor's probability of free
  (:func:`~explore.prediction.free_prior.with_predicted_prior`, every ``prior_every_k_steps``
  steps, a setting of the rule);
* ``oracle``: each unknown cell counts 1 if the true map has it free, else 0
  (:class:`TrueMapPrior`, which reads the env's true map: no robot can).

The rule ``goal_oracle[:min_gain_m2=...]`` (with ``--priors oracle``) is the goal-level oracle
that goal training learns from (:class:`~explore.training.goal_oracle.TrueGainOracle`): the goal
driver's candidates, the first that promises ``min_gain_m2`` of true new area.

Every run is on the same maps and starts as ``eval.py`` (the ``configs/eval.yaml`` overrides
given), next to ``--reference`` (``nearest_frontier``), with the paired AUC difference per
house-size tercile; a second table gives what each prior adds to its rule (paired against the
rule with no prior). The tables go to stdout, the figures to ``--out``.
"""

import argparse
import json
import time

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from explore.agents.goal_policy import GoalPolicy
from explore.baselines import make_baseline
from explore.contract import FREE, FREE_PRIOR_KEY
from explore.envs.grid_explorer import GridExplorerEnv
from explore.evaluation.metrics import COVERAGE_STEPS, per_map_metrics, size_terciles, summarise
from explore.evaluation.paired import paired_differences
from explore.evaluation.protocol import evaluate
from explore.evaluation.runner import study_setup
from explore.prediction.free_prior import WithFreePrior, with_predicted_prior
from explore.prediction.model import load_predictor
from explore.prediction.transform import SHIPPED_WEIGHTS
from explore.training.goal_oracle import TrueGainOracle

PRIORS = ("belief", "predicted", "oracle")


class TrueMapPrior(TensorDictModuleBase):
    """``free_prior [B, H, W] float32``: 1 where the env's true map is free, else 0. It reads the
    true map (:meth:`GridExplorerEnv.world`): an oracle for measuring a ceiling, never a policy.
    """

    def __init__(self, env: GridExplorerEnv) -> None:
        super().__init__()
        self.env = env
        self.in_keys = []
        self.out_keys = [FREE_PRIOR_KEY]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(FREE_PRIOR_KEY, (self.env.world() == FREE).to(torch.float32))
        return tensordict


def parse_rule(text: str) -> tuple[str, dict]:
    """``"name:key=value,key=value"`` -> ``(name, {key: float or int})``."""
    name, _, rest = text.partition(":")
    values = {}
    for item in filter(None, rest.split(",")):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"rule {text!r}: {item!r} is not key=value")
        values[key] = int(value) if value.lstrip("-").isdigit() else float(value)
    return name, values


GOAL_ORACLE = "goal_oracle"
"""The rule name of :class:`~explore.training.goal_oracle.TrueGainOracle` choosing the goal
env's candidates (its only setting ``min_gain_m2``; run it with ``--priors oracle``)."""


def rule_factory(name: str, values: dict, prior: str, maps, params, seed: int):
    """``make(num_envs) -> (policy, env)`` of the rule ``name`` with ``values`` and ``prior``."""
    predictor = load_predictor(SHIPPED_WEIGHTS) if prior == "predicted" else None

    def make(num_envs: int):
        env = GridExplorerEnv(maps, batch_size=num_envs, params=params, seed=seed)
        if name == GOAL_ORACLE:  # the goal-level oracle (it reads the true map itself)
            policy = GoalPolicy(None, params)
            policy.chooser = TrueGainOracle(env.world, policy.driver, out_key="action", **values)
            return policy, env
        if prior == "belief":
            return make_baseline(name, params, **values), env
        planner = make_baseline(name, params, **{**values, "reads_free_prior": True})
        if prior == "oracle":
            return WithFreePrior(TrueMapPrior(env), planner), env
        return with_predicted_prior(planner, predictor), env

    return make


def label(name: str, values: dict, prior: str) -> str:
    """The run's name in the table: ``name[settings] (prior)``."""
    settings = ",".join(f"{k}={v}" for k, v in values.items())
    return f"{name}[{settings}] ({prior})" if settings else f"{name} ({prior})"


def markdown(summaries: dict, paired: dict, seconds: dict, reference: str, steps: int) -> str:
    """One row per run: AUC over all houses and by tercile, coverage at the budget ``steps``,
    and the paired AUC difference against ``reference`` with its 95% interval."""
    lines = [
        f"| run | AUC | small | medium | large | cov@{steps} | AUC - {reference} [95%] | s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for run, groups in summaries.items():
        auc = [groups[g]["auc"]["mean"] for g in ("all", "small", "medium", "large")]
        diff = "-"
        if run in paired:
            d = paired[run]["all"]["auc"]
            diff = f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]"
        lines.append(
            f"| {run} | "
            + " | ".join(f"{a:.3f}" for a in auc)
            + f" | {groups['all'][f'coverage_{steps}']['mean']:.3f} | {diff} | {seconds[run]:.0f} |"
        )
    return "\n".join(lines) + "\n"


def prior_gains(metrics: dict, runs: dict, terciles: list[str]) -> dict:
    """For each rule, what each prior adds to it: :func:`paired_differences` of its runs with
    a prior against its ``belief`` run, ``{rule: {prior run: {group: {metric: ...}}}}``."""
    out = {}
    for run, (name, values, prior) in runs.items():
        base = label(name, values, "belief")
        if prior == "belief" or base not in metrics:
            continue
        pair = {base: metrics[base], run: metrics[run]}
        out.setdefault(base, {}).update(paired_differences(pair, base, terciles))
    return out


def gains_markdown(gains: dict) -> str:
    """One row per (rule, prior): the paired AUC difference against the rule without a prior,
    over all houses and by tercile, with 95% intervals."""
    lines = [
        "| rule | prior | all | small | medium | large |",
        "|---|---|---|---|---|---|",
    ]
    for base, runs in gains.items():
        for run, groups in runs.items():
            cells = []
            for group in ("all", "small", "medium", "large"):
                d = groups[group]["auc"]
                cells.append(f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]")
            prior = run[run.rindex("(") + 1 : -1]
            lines.append(f"| {base.rsplit(' (', 1)[0]} | {prior} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rule", action="append", required=True, help="name[:key=value,...]")
    parser.add_argument("--priors", nargs="+", default=list(PRIORS), choices=PRIORS)
    parser.add_argument("--reference", default="nearest_frontier")
    args, cfg, maps, params = study_setup(parser, argv)
    map_index = torch.arange(len(maps))
    terciles = size_terciles(maps.component_free_cells.to(torch.float32))
    runs = {label(args.reference, {}, "belief"): (args.reference, {}, "belief")}
    for text in args.rule:
        name, values = parse_rule(text)
        for prior in args.priors:
            runs[label(name, values, prior)] = (name, values, prior)
    metrics, summaries, seconds = {}, {}, {}
    for run, (name, values, prior) in runs.items():
        make = rule_factory(name, values, prior, maps, params, cfg.seed)
        start = time.perf_counter()
        curves = evaluate(make, map_index, cfg.start_seed, cfg.steps, cfg.batch_size, desc=run)
        seconds[run] = time.perf_counter() - start
        steps = sorted({*COVERAGE_STEPS, cfg.steps})
        metrics[run] = per_map_metrics(curves.coverage, curves.collisions, steps)
        summaries[run] = summarise(metrics[run], terciles)
    reference = label(args.reference, {}, "belief")
    paired = paired_differences(metrics, reference, terciles)
    gains = prior_gains(metrics, runs, terciles)
    print(markdown(summaries, paired, seconds, reference, cfg.steps))
    print(gains_markdown(gains))
    figures = {
        "maps": list(maps.names),
        "terciles": terciles,
        "prior_gains": gains,
        "summaries": summaries,
        "paired": paired,
        "seconds": seconds,
        "auc_per_map": {run: m["auc"].tolist() for run, m in metrics.items()},
    }
    if args.out is not None:
        args.out.write_text(json.dumps(figures, indent=1))
    return figures


if __name__ == "__main__":
    main()
