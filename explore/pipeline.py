"""``make_env(cfg)``: the reference paper's training env, composed from TorchRL transforms.

``GridExplorerEnv`` -> ``StepCounter(max_steps)`` -> ``RewardSum`` (``episode_reward``: the
area explored so far, m^2) -> ``CatFrames(frames)`` over ``local_map`` -> each transform of
:data:`explore.transforms.TRANSFORMS` whose ``env.<name>.enabled`` is set, in the registry's
order (``GlobalMapTransform``, ``FrontierFieldTransform``, ``PlannerHintTransform``,
``APFRewardTransform``) -> ``RewardTermsSum`` (``reward`` += the enabled transforms' weighted
terms: the frontier progress, the APF's ``R_e``) -> ``CatTensors`` of their images into
``observation [B, frames + C, 64, 64]`` uint8 -> ``ExcludeTransform`` of the full-size
``belief`` and the intermediate images, so nothing that stores transitions ever holds a full
map.

The reference paper's three variants are one switch each: baseline
(``global_map.enabled=false``), + global observation (``global_map.enabled=true``, the
default), + APF reward (``apf.enabled=true``); ours adds the frontier field
(``frontier_field.enabled=true``), the way to the nearest frontier, and the planner hint
(``planner_hint.enabled=true``), what nearest-frontier exploration would do, whose action
(``planner_action``) stays in the output for the margin loss.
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

from explore.contract import (
    BELIEF_KEY,
    EPISODE_REWARD_KEY,
    LOCAL_FRAMES_KEY,
    LOCAL_MAP_KEY,
    OBSERVATION_KEY,
)
from explore.envs.grid_explorer import GridExplorerEnv
from explore.maps import MapSet, make_mapset, read_ids
from explore.maps.mapset import preview_names
from explore.sim.frontier import update_radius_for
from explore.sim.params import SimParams
from explore.sim.word_window import WordWindowCache
from explore.transforms import TRANSFORMS, EnvParts, RewardTermsSum, build_transform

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
    held_out = held_out_ids(cfg)
    return load_maps(cfg, cfg.num_maps, cfg.map_seed, id_file=cfg.id_file, exclude_ids=held_out)


def held_out_ids(cfg: DictConfig) -> set[str]:
    """The HouseExpo ids that training on ``env`` never reads: those of its ``eval_id_file``
    (its periodic evaluation's and checkpoint choice's; none for procedural maps)."""
    if cfg.source == "procedural" or not cfg.eval_id_file:
        return set()
    return set(read_ids(cfg.eval_id_file))


def env_parts(params: SimParams) -> EnvParts:
    """What the env's transforms are built from: incremental updates over one shared
    :class:`~explore.sim.word_window.WordWindowCache` (the global map and the APF tracker read
    the same cells after each step)."""
    return EnvParts(params, update_radius_for(params), WordWindowCache())


def observation_transforms(cfg: DictConfig, params: SimParams) -> tuple[list[Transform], list]:
    """The transforms of ``cfg`` that write the Q-network's images or reward terms, in order
    (the registry's, then one :class:`~explore.transforms.RewardTermsSum` of every term), and
    the keys of the images they write (the ``observation``'s channels, in order)."""
    parts = env_parts(params)
    transforms: list[Transform] = [
        CatFrames(N=cfg.frames, dim=-3, in_keys=[LOCAL_MAP_KEY], out_keys=[LOCAL_FRAMES_KEY])
    ]
    images, terms = [LOCAL_FRAMES_KEY], {}
    for name in TRANSFORMS:
        if cfg[name].enabled:
            transform = build_transform(name, cfg[name], parts)
            transforms.append(transform)
            images += transform.image_keys
            terms.update(transform.reward_terms)
    if terms:
        transforms.append(RewardTermsSum(terms))
    return transforms, images


def planner_hint_channel(cfg: DictConfig) -> int | None:
    """The planner hint's channel in ``observation``: the last one (the hint is the last
    image transform of :data:`~explore.transforms.TRANSFORMS`), or None without the hint."""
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
    env["apf"]["enabled"] = False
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
