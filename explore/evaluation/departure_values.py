"""Can a robot's belief tell when leaving its planner pays? Cross-validated on exact values.

    python -m explore.evaluation.departure_values values_a.pt values_b.pt --folds 3 \\
        --out departure_values.json

The one-step lookahead (:mod:`explore.evaluation.lookahead`, ``--actions``) saves, at each of its
trial steps, the coverage AUC that each action leads to when the planner is followed after it:
the planner's exact ``Q(s, a)`` on that house. The advantage of leaving the planner there,
``A(s, a) = Q(s, a) - Q(s, planner's action)``, is what a hinted policy would need to know to
depart only where it pays; the lookahead reads it from the map.

This tool asks how much of it the belief shows. It replays the files in the training env of a
``train.py`` config (default ``--config-name hinted``: the shipped policy's observation,
:func:`~explore.studies.demonstrations.training_demonstrations`) and regresses a hinted
Q-network's action gaps ``q(s, a) - q(s, planner)`` onto ``scale * A(s, a)`` (Huber loss),
starting from a policy's weights, on the houses of all folds but one. On the houses of the
fold left out it departs wherever a predicted gap exceeds a threshold ``tau`` and sums the true
advantages of those departures: the AUC per house that such a policy gains at those states (to
first order: each departure is valued as if it were the episode's only one). The lookahead's
own gain, the sum of the positive advantages, is the figure to hold it against. Before fitting,
it prints where in the episode that gain lies (:func:`gain_by_step`); ``--out`` writes both.
"""

import argparse
import copy
import json
import sys
from pathlib import Path

import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from tensordict import TensorDictBase
from tqdm import tqdm

import explore.config  # noqa: F401  (registers the config schemas)
from explore.contract import MAP_INDEX_KEY, OBSERVATION_KEY, PLANNER_ACTION_KEY
from explore.policies import load_policy
from explore.studies.demonstrations import read_lookahead_actions, training_demonstrations
from explore.threads import use_threads

#: thresholds on the predicted gap (in units of ``scale`` x AUC) at which departures are counted
THRESHOLDS = (0.0, 0.25, 0.5, 1.0, 2.0)


def trial_values(labels: dict) -> torch.Tensor:
    """The lookahead's ``trial_auc`` ``[maps, trial steps, actions]`` of ``labels``.

    Raises:
        ValueError: the labels hold none (written by the lookahead before it saved them).
    """
    values = labels.get("trial_auc")
    if values is None:
        raise ValueError("the labels hold no trial_auc: rerun the lookahead with --actions")
    return values


def trial_states(transitions: TensorDictBase, labels: dict) -> TensorDictBase:
    """The recorded ``transitions`` (:func:`~explore.studies.demonstrations.record_demonstrations`
    of ``labels``) at the lookahead's trial steps, each with ``advantage`` ``[N, A]``:
    ``trial_auc[map, step, a] - trial_auc[map, step, planner's action]`` (NaN where the action
    mask ruled ``a`` out).

    Raises:
        ValueError: the labels hold no ``trial_auc`` (written by the lookahead before it saved
            them).
    """
    values = trial_values(labels)
    row = transitions.get(MAP_INDEX_KEY).reshape(-1)
    step = transitions.get("step_count").reshape(-1)
    kept = step < values.shape[1]
    states = transitions[kept]
    auc = values[row[kept], step[kept]]
    own = auc.gather(1, states.get(PLANNER_ACTION_KEY).reshape(-1, 1))
    states.set("advantage", auc - own)
    return states


def action_gaps(network: torch.nn.Module, states: TensorDictBase) -> torch.Tensor:
    """``[N, A]`` ``q(s, a) - q(s, planner's action)`` of ``network`` on ``states``."""
    q = network(states.get(OBSERVATION_KEY))
    return q - q.gather(1, states.get(PLANNER_ACTION_KEY).reshape(-1, 1))


def fit_gaps(
    network: torch.nn.Module,
    states: TensorDictBase,
    updates: int,
    lr: float,
    scale: float,
    batch_size: int = 128,
    seed: int = 0,
) -> torch.nn.Module:
    """A copy of ``network`` after ``updates`` Adam steps of the Huber regression of its action
    gaps onto ``scale * advantage`` over the departures of ``states`` (the actions other than
    the planner's that the mask allows)."""
    network = copy.deepcopy(network).train()
    optimizer = torch.optim.Adam(network.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    for _ in tqdm(range(updates), desc="fitting the gaps", unit="update", leave=False):
        batch = states[torch.randint(len(states), (batch_size,), generator=generator)]
        gaps, target = action_gaps(network, batch), scale * batch.get("advantage")
        planner = batch.get(PLANNER_ACTION_KEY).reshape(-1, 1)
        departs = torch.isfinite(target).scatter(1, planner, False)
        loss = F.huber_loss(gaps[departs], target[departs])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return network.eval()


def departure_figures(
    gaps: torch.Tensor, advantage: torch.Tensor, houses: int, thresholds=THRESHOLDS
) -> dict:
    """What departing where a predicted gap exceeds each threshold is worth.

    Args:
        gaps: ``[N, A]`` predicted gaps, ``-inf`` at the planner's action and masked actions.
        advantage: ``[N, A]`` true advantages (NaN where masked; 0 at the planner's action).
        houses: how many houses the ``N`` states come from.

    Returns:
        the lookahead's gain per house (the positive advantages' sum), the correlation of the
        best predicted and the best true departure, and per threshold the share of states
        departing, the gain per house and the share of departures that pay.
    """
    best_gap, choice = gaps.max(1)
    true = advantage.nan_to_num(-torch.inf)
    departing_true = true.masked_fill(gaps == -torch.inf, -torch.inf).amax(1)
    chosen = true.gather(1, choice[:, None]).squeeze(1)
    finite = torch.isfinite(best_gap) & torch.isfinite(departing_true)
    pair = torch.stack([best_gap[finite], departing_true[finite]])
    figures = {
        "states": len(gaps),
        "houses": houses,
        "lookahead_gain_per_house": departing_true.clamp(min=0).sum().item() / houses,
        "correlation": torch.corrcoef(pair)[0, 1].item(),
        "by_threshold": {},
    }
    for tau in thresholds:
        depart = best_gap > tau
        figures["by_threshold"][str(tau)] = {
            "departing_share": depart.float().mean().item(),
            "gain_per_house": chosen[depart].sum().item() / houses,
            "paying_share": (chosen[depart] > 0).float().mean().item() if depart.any() else None,
        }
    return figures


def gain_by_step(advantage: torch.Tensor, step: torch.Tensor) -> list[dict]:
    """Where in the episode the lookahead's gain lies, per trial step.

    Args:
        advantage: ``[N, A]`` true advantages of the trial states (NaN where masked).
        step: ``[N]`` each state's step in its episode.

    Returns:
        per step ``t`` (ascending): ``gain_share``, its part of the positive advantages' sum;
        ``paying_share``, the share of its states where some departure pays; and
        ``best_fixed_action``, the highest mean advantage of one action taken at every state
        of that step where the mask allows it (below 0: no fixed first move beats the
        planner, the gain is house by house).
    """
    best = advantage.nan_to_num(-torch.inf).amax(1).clamp(min=0)
    total = best.sum().item()
    rows = []
    for t in step.unique().tolist():
        at = step == t
        rows.append(
            {
                "step": t,
                "gain_share": best[at].sum().item() / total if total > 0 else 0.0,
                "paying_share": (best[at] > 0).float().mean().item(),
                "best_fixed_action": advantage[at].nanmean(0).nan_to_num(-torch.inf).max().item(),
            }
        )
    return rows


def _departure_gaps(network: torch.nn.Module, states: TensorDictBase) -> torch.Tensor:
    """``network``'s gaps on ``states``, ``-inf`` where no departure is allowed."""
    with torch.no_grad():
        gaps = torch.cat([action_gaps(network, chunk) for chunk in states.split(512)])
    gaps = gaps.masked_fill(~torch.isfinite(states.get("advantage")), -torch.inf)
    return gaps.scatter(1, states.get(PLANNER_ACTION_KEY).reshape(-1, 1), -torch.inf)


def cross_validate(
    network: torch.nn.Module, states: TensorDictBase, house: torch.Tensor, folds: int, **fit
) -> list[dict]:
    """:func:`departure_figures` of each fold's held-out houses (``house`` ``[N]``: each
    state's), with ``network`` fitted by :func:`fit_gaps` (``fit``) on the other folds' states,
    and of ``network`` itself on the same houses (``"unfitted"``)."""
    houses = house.unique()
    order = houses[torch.randperm(len(houses), generator=torch.Generator().manual_seed(0))]
    results = []
    for k in tqdm(range(folds), desc="folds", unit="fold"):
        held_out = torch.isin(house, order[k::folds])
        test, count = states[held_out], house[held_out].unique().numel()
        fitted = fit_gaps(network, states[~held_out], **fit)
        results.append(
            {
                "fitted": departure_figures(
                    _departure_gaps(fitted, test), test["advantage"], count
                ),
                "unfitted": departure_figures(
                    _departure_gaps(network, test), test["advantage"], count
                ),
            }
        )
    return results


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "inputs", nargs="+", help="lookahead --actions files, then train.py config overrides"
    )
    parser.add_argument("--config-name", default="hinted", help="train.py config of the env")
    parser.add_argument("--init", default="dqn_houseexpo", help="policy whose weights are fitted")
    parser.add_argument("--folds", type=int, default=3)
    parser.add_argument("--updates", type=int, default=1200)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--scale", type=float, default=100.0, help="advantage units per AUC")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    args = parser.parse_intermixed_args(argv)
    files = [Path(item) for item in args.inputs if "=" not in item]
    overrides = [item for item in args.inputs if "=" in item]
    use_threads(args.threads)
    configs = Path(__file__).resolve().parents[2] / "configs"
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name=args.config_name, overrides=overrides)
    parts, houses, offset = [], [], 0
    for path in files:
        labels = read_lookahead_actions(path)
        trials = trial_values(labels).shape[1]  # before the replay: fail early
        transitions = training_demonstrations(cfg, [path], seed=cfg.seed, steps=trials)
        states = trial_states(transitions, labels)
        parts.append(states)
        houses.append(states.get(MAP_INDEX_KEY).reshape(-1) + offset)
        offset += len(labels["maps"])
    states, house = torch.cat(parts), torch.cat(houses)
    actor, _ = load_policy(args.init, num_envs=1)
    network = actor.module[0].module  # QValueActor -> TensorDictModule -> QNetwork
    if network.in_channels != states.get(OBSERVATION_KEY).shape[-3]:
        raise ValueError(
            f"{args.init} observes {network.in_channels} channels, the {args.config_name} env "
            f"{states.get(OBSERVATION_KEY).shape[-3]}: fit a policy of this observation"
        )
    by_step = gain_by_step(states.get("advantage"), states.get("step_count").reshape(-1))
    for row in by_step[:5]:
        print(
            f"step {row['step']}: {row['gain_share']:.0%} of the lookahead's gain, pays at "
            f"{row['paying_share']:.0%} of states, "
            f"best fixed action {row['best_fixed_action']:+.4f}",
            file=sys.stderr,
        )
    fit = dict(updates=args.updates, lr=args.lr, scale=args.scale)
    folds = cross_validate(network, states, house, args.folds, **fit)
    figures = {
        "files": [str(p) for p in files],
        "init": args.init,
        **fit,
        "gain_by_step": by_step,
        "folds": folds,
    }
    for k, fold in enumerate(folds):
        for name, row in fold.items():
            print(
                f"fold {k} {name}: {row['houses']} houses, lookahead gain per house "
                f"{row['lookahead_gain_per_house']:+.4f}, correlation {row['correlation']:.3f}; "
                + "; ".join(
                    f"tau {tau}: departs {t['departing_share']:.2%}, {t['gain_per_house']:+.4f}"
                    for tau, t in row["by_threshold"].items()
                ),
                file=sys.stderr,
            )
    if args.out is not None:
        args.out.write_text(json.dumps(figures, indent=1))
    return figures


if __name__ == "__main__":
    main()
