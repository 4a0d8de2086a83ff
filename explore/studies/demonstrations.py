"""The one-step lookahead's episodes replayed in a training env, as demonstrations.

:mod:`explore.evaluation.lookahead` finds, with the map known, the few steps where leaving the
planner pays:

    python -m explore.evaluation.lookahead env=houseexpo maps.id_file=my_train_ids.txt \\
        --trial-steps 40 --actions lookahead_actions.pt

Its ``--actions`` file holds every map's actions. :func:`record_demonstrations` replays them
in the training env from the same starts and returns the transitions, each with the
lookahead's action under ``demo_action`` (:data:`~explore.contract.DEMO_ACTION_KEY`);
:mod:`explore.evaluation.departure_values` asks how much of the lookahead's choices those
observations show. The observation a robot has at those states is the belief alone; the labels
come from the map.
"""

from pathlib import Path

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import step_mdp
from tqdm import tqdm

from explore.contract import ACTION_MASK_KEY, DEMO_ACTION_KEY, PLANNER_ACTION_KEY
from explore.envs.grid_explorer import GridExplorerEnv
from explore.maps.houseexpo import read_ids
from explore.maps.mapset import preview_names
from explore.pipeline import load_maps, make_env, make_maps

_FIELDS = {"maps": list, "start_seed": int, "planner": str, "actions": torch.Tensor}


def read_lookahead_actions(path: str | Path) -> dict:
    """The lookahead's ``--actions`` file: ``maps`` (names, ``E``), ``start_seed``, ``planner``,
    ``actions`` and ``planner_actions`` (``[E, T]``, stored int8, returned int64), and where the
    file has them (written since they were added) the trials' values ``trial_auc`` (``[E, N,
    A]`` float, ``N <= T`` trial steps).

    Raises:
        ValueError: the file is not one, naming what is missing or malformed.
    """
    try:
        labels = torch.load(path, weights_only=True)
    except Exception as err:
        raise ValueError(f"{path}: not a lookahead --actions file ({err})") from None
    if not isinstance(labels, dict):
        raise ValueError(f"{path}: not a lookahead --actions file (a {type(labels).__name__})")
    for key, kind in {**_FIELDS, "planner_actions": torch.Tensor}.items():
        if not isinstance(labels.get(key), kind):
            raise ValueError(f"{path}: {key!r} is missing or not a {kind.__name__}")
    shape = (len(labels["maps"]), labels["actions"].shape[-1])
    for key in ("actions", "planner_actions"):
        if labels[key].ndim != 2 or tuple(labels[key].shape) != shape:
            raise ValueError(f"{path}: {key} must be [maps, steps] = {list(shape)}")
        labels[key] = labels[key].to(torch.int64)  # stored as int8
    values = labels.get("trial_auc")
    if values is not None and not (
        isinstance(values, torch.Tensor)
        and values.ndim == 3
        and values.shape[0] == shape[0]
        and values.shape[1] <= shape[1]
    ):
        raise ValueError(f"{path}: trial_auc must be [maps, trial steps <= {shape[1]}, actions]")
    return labels


def record_demonstrations(env: EnvBase, labels: dict) -> TensorDictBase:
    """Replay the lookahead's actions ``labels`` (:func:`read_lookahead_actions`) in ``env``,
    one row per map (its maps in the order of ``labels["maps"]``), from the labels' start seed.

    Returns the transitions ``[N]`` of every row until its episode ends (the training env's own
    coverage threshold or step budget), as the collector writes them, with the lookahead's
    action as ``action`` and as ``demo_action``; but not the steps whose action the env's
    action mask rules out (a forward move into a known wall, which the lookahead only keeps
    where its planner takes it): a masked Q-network can neither take nor value it.

    Raises:
        ValueError: ``env``'s maps are not the labels' maps, or its planner hint (when it has
            one) disagrees with the planner the lookahead followed: the labels belong to
            another map set, start or planner.
    """
    base = env
    while not isinstance(base, GridExplorerEnv):
        base = base.base_env
    maps = list(labels["maps"])
    if list(base.maps.names) != maps or env.batch_size != (len(maps),):
        raise ValueError(
            f"the env must run the labels' {len(maps)} maps, one per row, in their order"
        )
    num = len(maps)
    base.request_starts(torch.arange(num), torch.full((num,), int(labels["start_seed"])))
    td = env.reset()
    alive = torch.ones(num, dtype=torch.bool)
    transitions = []
    steps = tqdm(
        enumerate(labels["actions"].unbind(1)),
        total=labels["actions"].shape[1],
        desc=f"replaying {num} houses' demonstrations",
        unit="step",
        leave=False,
    )
    for step, action in steps:
        if PLANNER_ACTION_KEY in td.keys():
            seen, followed = td[PLANNER_ACTION_KEY].reshape(num), labels["planner_actions"][:, step]
            if (seen != followed)[alive].any():
                raise ValueError(
                    f"step {step}: the env's planner hint differs from the {labels['planner']} "
                    "actions the lookahead followed (another planner, simulator or start)"
                )
        td["action"] = action.clone()
        allowed = td[ACTION_MASK_KEY].reshape(num, -1).gather(1, action[:, None]).squeeze(1)
        td = env.step(td)
        kept = alive & allowed
        transition = td[kept].clone()
        transition.set(DEMO_ACTION_KEY, action[kept].clone())
        transitions.append(transition)
        alive &= ~td["next", "done"].reshape(num)
        td = step_mdp(td)
        if not alive.any():
            break
    steps.close()
    return torch.cat(transitions)


def training_demonstrations(
    cfg: DictConfig, paths: list[str | Path], seed: int = 0, steps: int | None = None
) -> TensorDictBase:
    """The transitions of the lookahead ``--actions`` files at ``paths``, recorded in the
    training env of ``cfg`` (a ``train.py`` config) on the files' maps; of each episode's first
    ``steps`` steps only, if given.

    Raises:
        ValueError: a file's maps are not training maps of ``cfg.env`` (held-out, test-split or
            unknown), or its labels do not match the env (:func:`record_demonstrations`).
    """
    forbidden = set(read_ids("map_id_test"))
    if cfg.env.source != "procedural" and cfg.env.eval_id_file:
        forbidden |= set(read_ids(cfg.env.eval_id_file))
    procedural = make_maps(cfg.env, "train") if cfg.env.source == "procedural" else None
    recorded = []
    for path in paths:
        labels = read_lookahead_actions(path)
        if steps is not None:
            cut = {key: labels[key][:, :steps] for key in ("actions", "planner_actions")}
            labels = {**labels, **cut}
        names = list(labels["maps"])
        if held_out := sorted(set(names) & forbidden):
            raise ValueError(
                f"{path}: {len(held_out)} of its maps are held-out or test-split houses "
                f"({preview_names(held_out)}); demonstrations come from training maps only"
            )
        if procedural is None:
            maps = load_maps(cfg.env, ids=names)
        else:
            known = {name: i for i, name in enumerate(procedural.names)}
            if unknown := [n for n in names if n not in known]:
                raise ValueError(
                    f"{path}: maps {preview_names(unknown)} are not among the env's "
                    f"{len(known)} procedural training plans"
                )
            maps = procedural.subset([known[n] for n in names])
        if list(maps.names) != names:
            raise ValueError(f"{path}: some of its maps could not be loaded")
        env = make_env(cfg.env, maps, seed=seed, num_envs=len(names))
        recorded.append(record_demonstrations(env, labels))
    return torch.cat(recorded)
