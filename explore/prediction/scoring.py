"""The held-out score of a map prediction, against trivial priors.

The cells scored are the **unknown cells within the laser's reach of a frontier** (Euclidean
distance from the cell's centre to a frontier cell's centre at most ``laser_range_cells``):
what the next scans can reveal, which is what a planner asks the prediction about. On them:

* **accuracy**: the fraction whose thresholded prediction (free when ``p > 0.5``) matches the
  true map;
* **free IoU**: ``|predicted free & truly free| / |predicted free | truly free|``;
* **Brier score**: the mean of ``(p - [truly free])^2`` (0 is perfect; a hard 0/1 prior's Brier
  score is its error rate).

Each is pooled over every scored cell of every belief. Outside the house counts as occupied,
as in the world maps. The trivial priors (:data:`PRIORS`): every unknown cell free, every
unknown cell occupied, and each unknown cell the value of its nearest known cell (Euclidean,
ties broken by :func:`scipy.ndimage.distance_transform_edt`).
"""

from collections.abc import Callable, Iterable

import numpy as np
import torch
from scipy import ndimage

from explore.contract import FREE, UNKNOWN
from explore.sim.frontier import frontier_mask

METRICS = ("accuracy", "free_iou", "brier")


def scored_cells(belief: torch.Tensor, reach_cells: float) -> torch.Tensor:
    """``[B, H, W]`` uint8 beliefs -> ``[B, H, W]`` bool: the unknown cells within
    ``reach_cells`` of a frontier cell (module docstring)."""
    frontier = frontier_mask(belief).numpy()
    region = np.zeros(frontier.shape, dtype=bool)
    for i, row in enumerate(frontier):
        if row.any():
            region[i] = ndimage.distance_transform_edt(~row) <= reach_cells
    return torch.from_numpy(region) & (belief == UNKNOWN)


def nearest_known_prior(belief: torch.Tensor) -> torch.Tensor:
    """``[B, H, W]`` uint8 -> ``[B, H, W]`` float32: 1 where the nearest known cell is free,
    else 0 (known cells: their own value; a belief with no known cell: all 0.5)."""
    out = torch.full(belief.shape, 0.5)
    for i, row in enumerate(belief.numpy()):
        unknown = row == UNKNOWN
        if unknown.all():
            continue
        index = ndimage.distance_transform_edt(unknown, return_distances=False, return_indices=True)
        out[i] = torch.from_numpy(row[index[0], index[1]] == FREE).float()
    return out


def _free_prior(belief: torch.Tensor) -> torch.Tensor:
    return torch.where(belief == FREE, 1.0, torch.where(belief == UNKNOWN, 1.0, 0.0))


def _occupied_prior(belief: torch.Tensor) -> torch.Tensor:
    return torch.where(belief == FREE, 1.0, 0.0)


PRIORS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "unknown_free": _free_prior,
    "unknown_occupied": _occupied_prior,
    "nearest_known": nearest_known_prior,
}
"""The trivial priors: ``[B, H, W]`` uint8 belief -> ``[B, H, W]`` float32 probability of free."""


class ScoreSums:
    """Running sums of the metrics over scored cells (pooled over beliefs)."""

    def __init__(self) -> None:
        self.cells = 0
        self.correct = 0
        self.intersection = 0
        self.union = 0
        self.squared_error = 0.0

    def add(self, probability: torch.Tensor, world: torch.Tensor, scored: torch.Tensor) -> None:
        """Add the scored cells ``[B, H, W] bool`` of a prediction ``[B, H, W]`` float32 against
        true maps ``[B, H, W]`` uint8."""
        p = probability[scored].double()
        free = world[scored] == FREE
        predicted = p > 0.5
        self.cells += int(scored.sum())
        self.correct += int((predicted == free).sum())
        self.intersection += int((predicted & free).sum())
        self.union += int((predicted | free).sum())
        self.squared_error += float(((p - free.double()) ** 2).sum())

    def result(self) -> dict[str, float]:
        """``{"accuracy", "free_iou", "brier", "cells"}``."""
        cells = max(self.cells, 1)
        return {
            "accuracy": self.correct / cells,
            "free_iou": self.intersection / max(self.union, 1),
            "brier": self.squared_error / cells,
            "cells": self.cells,
        }


def score(
    predictors: dict[str, Callable[[torch.Tensor], torch.Tensor]],
    pairs: Iterable[tuple[torch.Tensor, torch.Tensor]],
    reach_cells: float,
    chunk: int = 64,
) -> dict[str, dict[str, float]]:
    """Score each predictor (``[B, H, W]`` uint8 belief -> ``[B, H, W]`` float32 probability of
    free) and each trivial prior on ``pairs`` of ``(belief, world)`` ``[K, H, W]`` uint8.

    Returns:
        ``{name: {"accuracy", "free_iou", "brier", "cells"}}``, the predictors first.
    """
    everyone = {**predictors, **PRIORS}
    sums = {name: ScoreSums() for name in everyone}
    for belief_all, world_all in pairs:
        for first in range(0, belief_all.shape[0], chunk):
            belief = belief_all[first : first + chunk]
            world = world_all[first : first + chunk]
            scored = scored_cells(belief, reach_cells)
            for name, predict in everyone.items():
                sums[name].add(predict(belief), world, scored)
    return {name: total.result() for name, total in sums.items()}
