"""``make_env(cfg)``: the reference paper's training env, composed from TorchRL transforms.

``GridExplorerEnv`` -> ``StepCounter(max_steps)`` -> ``RewardSum`` (``episode_reward``: the
area explored so far, m^2) -> ``CatFrames(frames)`` over ``local_map``
-> ``GlobalMapTransform`` (if ``global_map``) -> ``FrontierFieldTransform`` (if
``frontier_field.enabled``) -> ``PlannerHintTransform`` (if ``planner_hint.enabled``)
-> ``APFRewardTransform`` (if ``apf.lambda_ > 0``)
-> ``CatTensors`` into ``observation [B, frames + C, 64, 64]`` uint8 -> ``ExcludeTransform`` of the
full-size ``belief`` and the intermediate images, so nothing that stores transitions ever holds a
full map.

The reference paper's three variants are one switch each: baseline (``global_map=false``,
``apf.lambda_=0``), + global observation (``global_map=true``), + APF reward (``apf.lambda_>0``);
ours adds the frontier field (``frontier_field.enabled=true``), the way to the nearest frontier,
and the planner hint (``planner_hint.enabled=true``), what nearest-frontier exploration would
do, whose action (``planner_action``) stays in the output for the margin loss.
"""

import logging
from collections.abc import Collection, Sequence
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.data import Categorical
from torchrl.envs import (
    CatFrames,
    CatTensors,
    Compose,
    ExcludeTransform,
    RewardSum,
    StepCounter,
    Transform,
    TransformedEnv,
)

from explore.baselines import make_baseline
from explore.contract import (
    BELIEF_KEY,
    EPISODE_REWARD_KEY,
    FRONTIER_FIELD_KEY,
    GLOBAL_MAP_KEY,
    LOCAL_FRAMES_KEY,
    LOCAL_MAP_KEY,
    OBSERVATION_KEY,
    PLANNER_ACTION_KEY,
    PLANNER_HINT_KEY,
)
from explore.envs.grid_explorer import GridExplorerEnv
from explore.maps import MapSet, make_mapset, read_ids
from explore.maps.mapset import preview_names
from explore.sim.frontier import update_radius_for
from explore.sim.params import SimParams
from explore.sim.word_window import WordWindowCache
from explore.transforms import (
    APFRewardTransform,
    FrontierFieldTransform,
    GlobalMapTransform,
    PlannerHintTransform,
)

logger = logging.getLogger(__name__)


def sim_params(cfg: DictConfig) -> SimParams:
    """``SimParams`` from the ``env.sim`` config group."""
    return SimParams(**OmegaConf.to_container(cfg.sim, resolve=True))


def load_maps(
    cfg: DictConfig,
    num_maps: int | None = None,
    seed: int = 0,
    id_file: str | Path | None = None,
    ids: Sequence[str] | None = None,
    exclude_ids: Collection[str] = (),
    limit: int | None = None,
) -> MapSet:
    """The one map loader from config: the maps of ``cfg.source`` at the resolution of
    ``cfg.sim``.

    Args:
        cfg: an ``env`` config group (``source``, ``sim``, ``houseexpo_path``, ``max_side_cells``).
        num_maps: procedural: how many plans; HouseExpo: keep the first ``num_maps`` ids left
            after ``exclude_ids`` (None: all).
        seed: procedural: the seed of the plans.
        id_file, ids: HouseExpo: the ids to load (``ids`` wins); ``id_file`` is a shipped id
            list name (:data:`explore.maps.ID_LISTS`) or a file. Maps that fail to load or
            exceed ``max_side_cells`` are skipped and logged.
        exclude_ids: HouseExpo ids never loaded (e.g. the held-out evaluation ids).
        limit: keep the first ``limit`` maps of the loaded set.

    Raises:
        FileNotFoundError: ``id_file`` is neither a shipped list nor a file.
        ValueError: no id is left once ``exclude_ids`` are removed.
    """
    params = sim_params(cfg)
    common = dict(cells_per_m=params.cells_per_m, robot_radius_m=params.robot_radius_m)
    if cfg.source == "procedural":
        maps = make_mapset("procedural", num_maps=num_maps, seed=seed, **common)
    else:
        if ids is None:
            if id_file is None:
                raise ValueError("HouseExpo maps need ids or an id_file")
            ids = read_ids(id_file)
        kept = [i for i in ids if i not in exclude_ids][:num_maps]
        if not kept:
            raise ValueError(
                f"no HouseExpo id left to load from {id_file or 'the given ids'} once the "
                f"{len(exclude_ids)} excluded ids are removed"
            )
        maps = make_mapset(
            cfg.source,
            path=cfg.houseexpo_path,
            ids=kept,
            max_side_cells=cfg.max_side_cells,
            on_error="skip",
            **common,
        )
        if maps.skipped:
            logger.warning("skipped %d maps: %s", len(maps.skipped), preview_names(maps.skipped))
    if limit is not None:
        maps = maps.subset(range(min(limit, len(maps))))
    return maps


def make_maps(cfg: DictConfig, which: str = "train") -> MapSet:
    """The maps of ``env`` (``which="train"``) or of its held-out evaluation set (``"eval"``).

    Procedural: ``num_maps`` plans from ``map_seed`` (train) or ``eval_num_maps`` from
    ``eval_map_seed``. HouseExpo: the first ``num_maps`` ids of ``id_file`` that are not in
    ``eval_id_file`` (all of them when null; train), or every id of ``eval_id_file`` (eval).
    """
    if which == "eval":
        return load_maps(cfg, cfg.eval_num_maps, cfg.eval_map_seed, id_file=cfg.eval_id_file)
    held_out = ()  # the periodic evaluation's maps are never trained on
    if cfg.source != "procedural" and cfg.eval_id_file:
        held_out = set(read_ids(cfg.eval_id_file))
    return load_maps(cfg, cfg.num_maps, cfg.map_seed, id_file=cfg.id_file, exclude_ids=held_out)


def make_frontier_field(
    cfg: DictConfig, params: SimParams, update_radius_cells: int | None = None
) -> FrontierFieldTransform:
    """The ``env.frontier_field`` transform (incremental with ``update_radius_cells``)."""
    field = cfg.frontier_field
    return FrontierFieldTransform(
        params,
        block=field.block,
        min_frontier_cells=field.min_frontier_cells,
        update_radius_cells=update_radius_cells,
        progress_coef=field.progress_coef,
        out_key=FRONTIER_FIELD_KEY,
    )


#: planners ``env.planner_hint.planner`` can name (``explore.baselines`` names)
HINT_PLANNERS = ("greedy_frontier", "nearest_frontier", "info_gain_frontier", "explore_lite")


def make_planner_hint(cfg: DictConfig, params: SimParams) -> PlannerHintTransform:
    """The ``env.planner_hint`` transform: ``planner_hint.planner`` next to the env
    (``greedy_frontier`` with ``block`` and ``min_cluster_cells``; a planner over real moves
    with its tuned defaults, and ``min_cluster_cells`` but for ``explore_lite``)."""
    hint = cfg.planner_hint
    if hint.planner == "greedy_frontier":
        planner = make_baseline(
            hint.planner, params, block=hint.block, min_cluster_cells=hint.min_cluster_cells
        )
    elif hint.planner == "explore_lite":  # it sizes frontiers by its min_frontier_size_m
        planner = make_baseline(hint.planner, params)
    else:
        planner = make_baseline(hint.planner, params, min_cluster_cells=hint.min_cluster_cells)
    return PlannerHintTransform(
        params, planner, out_key=PLANNER_HINT_KEY, action_key=PLANNER_ACTION_KEY
    )


def make_apf_reward(
    cfg: DictConfig,
    params: SimParams,
    update_radius_cells: int | None = None,
    word_windows: WordWindowCache | None = None,
) -> APFRewardTransform:
    """The ``env.apf`` reward transform (the reference paper's eqs 6-9)."""
    apf = cfg.apf
    return APFRewardTransform(
        theta=apf.theta,
        beta=apf.beta,
        xi=apf.xi,
        lambda_=apf.lambda_,
        cell_size_m=params.cell_size_m,
        sim_params=params,
        update_radius_cells=update_radius_cells,
        word_windows=word_windows,
    )


def observation_transforms(cfg: DictConfig, params: SimParams) -> tuple[list[Transform], list]:
    """The transforms of ``cfg`` that write the Q-network's images or shape the reward, in
    order, and the keys of the images they write (the ``observation``'s channels, in order).

    One :class:`~explore.sim.word_window.WordWindowCache` is shared by the global map and the
    APF tracker, which read the same cells after each step.
    """
    radius = update_radius_for(params)
    word_windows = WordWindowCache()
    transforms: list[Transform] = [
        CatFrames(N=cfg.frames, dim=-3, in_keys=[LOCAL_MAP_KEY], out_keys=[LOCAL_FRAMES_KEY])
    ]
    images = [LOCAL_FRAMES_KEY]
    if cfg.global_map:
        transforms.append(
            GlobalMapTransform(
                size=params.crop_cells,
                encoding=cfg.global_encoding,
                update_radius_cells=radius,
                out_key=GLOBAL_MAP_KEY,
                word_windows=word_windows,
            )
        )
        images.append(GLOBAL_MAP_KEY)
    if cfg.frontier_field.enabled:
        transforms.append(make_frontier_field(cfg, params, radius))
        images.append(FRONTIER_FIELD_KEY)
    if cfg.planner_hint.enabled:
        transforms.append(make_planner_hint(cfg, params))
        images.append(PLANNER_HINT_KEY)
    if cfg.apf.lambda_ > 0:
        transforms.append(make_apf_reward(cfg, params, radius, word_windows))
    return transforms, images


def planner_hint_channel(cfg: DictConfig) -> int | None:
    """The planner hint's channel in ``observation``: the last one (it is the last image
    :func:`observation_transforms` adds), or None without the hint."""
    return -1 if cfg.planner_hint.enabled else None


def make_env(
    cfg: DictConfig,
    maps: MapSet,
    seed: int = 0,
    num_envs: int | None = None,
    device: str | None = None,
    keep_belief: bool = False,
) -> TransformedEnv:
    """The composed training env over ``maps`` (see the module docstring).

    Args:
        cfg: the ``env`` config group.
        num_envs, device: override ``cfg.num_envs`` / ``cfg.device`` (e.g. for evaluation).
        keep_belief: keep the full-size ``belief`` in the output (evaluation: frontiers in GIFs).
    """
    params = sim_params(cfg)
    base = GridExplorerEnv(
        maps,
        batch_size=num_envs or cfg.num_envs,
        params=params,
        device=device or cfg.device,
        seed=seed,
        kernel=cfg.kernel,
    )
    images_and_rewards, images = observation_transforms(cfg, params)
    transforms = [
        StepCounter(max_steps=cfg.max_steps),
        RewardSum(in_keys=["reward"], out_keys=[EPISODE_REWARD_KEY]),
        *images_and_rewards,
        CatTensors(in_keys=images, out_key=OBSERVATION_KEY, dim=-3, del_keys=False, sort=False),
        ExcludeTransform(*([] if keep_belief else [BELIEF_KEY]), LOCAL_MAP_KEY, *images),
    ]
    return TransformedEnv(base, Compose(*transforms))


def eval_env_config(env_cfg: DictConfig, steps: int) -> DictConfig:
    """``env_cfg`` for evaluation: no early termination, no reward shaping, a ``steps`` budget."""
    env = OmegaConf.to_container(env_cfg, resolve=True)
    env["sim"]["coverage_threshold"] = None
    env["apf"]["lambda_"] = 0.0
    env["frontier_field"]["progress_coef"] = 0.0
    env["max_steps"] = steps
    return OmegaConf.create(env)


def observation_levels(env: TransformedEnv) -> tuple[int, ...]:
    """How many values each channel of ``env``'s ``observation`` takes (``[0, high]``), from
    the specs of the images :class:`~torchrl.envs.CatTensors` concatenates (its own output
    spec keeps no bounds): 3 for a belief frame, 6 for the global map, 5 for the frontier
    field, 4 for the planner hint. The replay memory packs each channel by it."""
    cat = next(t for t in env.transform if isinstance(t, CatTensors))
    spec = env.base_env.full_observation_spec.clone()
    for transform in env.transform:
        if transform is cat:
            break
        spec = transform.transform_observation_spec(spec)
    levels = []
    for key in cat.in_keys:
        if isinstance(spec[key], Categorical):  # values 0 .. n - 1 in every channel
            levels += [int(spec[key].space.n)] * spec[key].shape[-3]
            continue
        high = spec[key].space.high.flatten(0, -4).amax((0, -1, -2))  # [channels]
        levels += (high.to(torch.int64) + 1).tolist()
    return tuple(levels)
