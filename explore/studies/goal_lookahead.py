"""How much better than ``nearest_frontier`` a choice of goals can do, knowing the map (a ceiling
for the goal-level env's action space): the lookahead of :mod:`explore.training.goal_demos` on
evaluation houses.

    python -m explore.studies.goal_lookahead env=houseexpo maps.id_file=small_medium_train_200 \\
        --trial-steps 40 --tried 4 --out goal_lookahead.json
"""

import argparse
import json

import torch

from explore.evaluation.paired import bootstrap_interval
from explore.evaluation.runner import study_setup
from explore.training.goal_demos import goal_lookahead


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trial-steps", type=int, default=40)
    parser.add_argument("--tried", type=int, default=4, help="candidates tried per decision")
    args, cfg, maps, params = study_setup(parser, argv)
    figures = goal_lookahead(maps, params, cfg.start_seed, cfg.steps, args.trial_steps, args.tried)
    planner = torch.tensor(figures["planner_auc"])
    lookahead = torch.tensor(figures["lookahead_auc"])
    low, high = bootstrap_interval(lookahead - planner)
    departures = sum(sum(c != 0 for c in choices) for choices in figures["choices"])
    tried = sum(len(choices) for choices in figures["choices"])
    print(
        f"{len(maps)} houses: nearest_frontier {planner.mean():.3f}, goal lookahead "
        f"{lookahead.mean():.3f} (+{(lookahead - planner).mean():.3f} [{low:+.3f}, {high:+.3f}]); "
        f"departed at {departures} of {tried} decisions tried"
    )
    figures["maps"] = list(maps.names)
    if args.out is not None:
        args.out.write_text(json.dumps(figures, indent=1))
    return figures


if __name__ == "__main__":
    main()
