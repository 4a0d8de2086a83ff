"""The on-disk cache of training pairs: shards of uint8 arrays written as the rollouts run.

A cache is a directory named by a hash of everything that makes its pairs (map names, simulator
parameters, rollout settings, seed, resolution), so a change of any of them writes a new one.
It holds ``meta.json`` and shards ``part-00000.npz``, ... of ``shard_batches`` rollout batches
each (:func:`explore.prediction.rollouts.rollout_pairs`), each with

* ``counts [K, 3, h, w] uint8``: :func:`~explore.prediction.encoding.pixel_counts` of the
  beliefs, and ``target [K, h, w] uint8``: :func:`~explore.prediction.encoding.target_free` of
  the true maps;
* ``map_index [K]``, ``step [K]`` int64;
* with ``keep_cells`` (the validation pairs that are scored cell by cell): ``belief`` and
  ``world`` ``[K, H, W] uint8`` as well (compressed).

A build that stops keeps its finished shards; the same call resumes after the last one.
"""

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from tqdm.auto import tqdm

from explore.maps import MapSet
from explore.prediction.encoding import pixel_counts, target_free
from explore.prediction.rollouts import Pairs, RolloutSettings, num_batches, rollout_pairs
from explore.sim import SimParams

SHARD_BATCHES = 8
"""Rollout batches per shard."""


class CoarsePairs(NamedTuple):
    """Training pairs at the coarse resolution: ``counts [N, 3, h, w] uint8`` and
    ``target [N, h, w] uint8`` (free cells per pixel of the true map)."""

    counts: torch.Tensor
    target: torch.Tensor


def cache_dir(
    root: str | Path,
    maps: MapSet,
    params: SimParams,
    rollout: RolloutSettings,
    seed: int,
    cells_per_pixel: int,
    keep_cells: bool,
) -> Path:
    """The directory of the cache of these pairs under ``root``."""
    meta = _meta(maps, params, rollout, seed, cells_per_pixel, keep_cells)
    digest = hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()[:16]
    return Path(root) / f"pairs-{len(maps)}maps-{digest}"


def _meta(maps, params, rollout, seed, cells_per_pixel, keep_cells) -> dict:
    names = hashlib.sha256("\n".join(maps.names).encode()).hexdigest()
    return {
        "maps": len(maps),
        "map_names_sha256": names,
        "sim": asdict(params),
        "rollout": asdict(rollout),
        "seed": seed,
        "cells_per_pixel": cells_per_pixel,
        "keep_cells": keep_cells,
        "format": 1,
    }


def _shard_arrays(pairs: list[Pairs], cells_per_pixel: int, keep_cells: bool) -> dict:
    belief = torch.cat([p.belief for p in pairs])
    world = torch.cat([p.world for p in pairs])
    arrays = {
        "counts": pixel_counts(belief, cells_per_pixel).numpy(),
        "target": target_free(world, cells_per_pixel).numpy(),
        "map_index": torch.cat([p.map_index for p in pairs]).numpy(),
        "step": torch.cat([p.step for p in pairs]).numpy(),
    }
    if keep_cells:
        arrays |= {"belief": belief.numpy(), "world": world.numpy()}
    return arrays


def build_cache(
    root: str | Path,
    maps: MapSet,
    params: SimParams,
    rollout: RolloutSettings,
    seed: int,
    cells_per_pixel: int,
    keep_cells: bool = False,
    progress: bool = True,
) -> Path:
    """Make (or finish) the cache of the pairs of ``maps`` and return its directory.

    ``keep_cells`` also stores the full-resolution beliefs and true maps.
    """
    directory = cache_dir(root, maps, params, rollout, seed, cells_per_pixel, keep_cells)
    directory.mkdir(parents=True, exist_ok=True)
    meta = _meta(maps, params, rollout, seed, cells_per_pixel, keep_cells)
    (directory / "meta.json").write_text(json.dumps(meta, indent=1, sort_keys=True))
    total = num_batches(maps, rollout)
    shards = -(-total // SHARD_BATCHES)
    done = next((i for i in range(shards) if not _shard_path(directory, i).is_file()), shards)
    if done == shards:
        return directory
    batches = rollout_pairs(maps, params, rollout, seed, first_batch=done * SHARD_BATCHES)
    bar = tqdm(
        total=total,
        initial=done * SHARD_BATCHES,
        desc=f"pairs {directory.name}",
        unit="batch",
        disable=not progress,
    )
    with bar:
        for shard in range(done, shards):
            count = min(SHARD_BATCHES, total - shard * SHARD_BATCHES)
            pairs = []
            for _ in range(count):
                pairs.append(next(batches))
                bar.update()
            _save_shard(directory, shard, _shard_arrays(pairs, cells_per_pixel, keep_cells))
    return directory


def _shard_path(directory: Path, shard: int) -> Path:
    return directory / f"part-{shard:05d}.npz"


def _save_shard(directory: Path, shard: int, arrays: dict) -> None:
    """Write a shard atomically (a stopped build never leaves half a shard)."""
    tmp = directory / f"part-{shard:05d}.tmp.npz"
    np.savez_compressed(tmp, **arrays)
    tmp.rename(_shard_path(directory, shard))


def shard_paths(directory: str | Path) -> list[Path]:
    """The finished shards of a cache, in order.

    Raises:
        FileNotFoundError: no shard in ``directory``.
    """
    paths = sorted(Path(directory).glob("part-[0-9][0-9][0-9][0-9][0-9].npz"))
    if not paths:
        raise FileNotFoundError(f"no pair shards in {directory}; build the cache first")
    return paths


def load_coarse(directory: str | Path) -> CoarsePairs:
    """Every coarse pair of a cache, concatenated."""
    counts, target = [], []
    for path in shard_paths(directory):
        with np.load(path) as shard:
            counts.append(torch.from_numpy(shard["counts"]))
            target.append(torch.from_numpy(shard["target"]))
    return CoarsePairs(torch.cat(counts), torch.cat(target))


def iter_cells(directory: str | Path):
    """Yield ``(belief, world)`` ``[K, H, W] uint8`` shard by shard from a ``keep_cells``
    cache.

    Raises:
        ValueError: the cache was built without ``keep_cells``.
    """
    for path in shard_paths(directory):
        with np.load(path) as shard:
            if "belief" not in shard.files:
                raise ValueError(f"{directory} holds coarse pairs only (built without keep_cells)")
            yield torch.from_numpy(shard["belief"]), torch.from_numpy(shard["world"])
