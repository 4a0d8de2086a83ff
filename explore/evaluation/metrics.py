"""Metrics of exploration curves: per map, then summarised per policy.

Curves come from :func:`explore.evaluation.protocol.run_episodes`: ``coverage [E, T + 1]``
(index 0 after reset, index ``t`` after step ``t``), ``collisions [E, T]``. Conventions:

* **coverage at step t**: ``coverage[:, t]``;
* **AUC**: the area under the coverage curve, normalised: mean coverage over steps ``1..T``
  (1.0 = everything known from the first step on);
* **steps to x**: the first step ``t >= 0`` with ``coverage[:, t] >= x``; an episode that never
  gets there counts as ``T + 1`` (the budget plus one), so medians stay defined and a median of
  ``T + 1`` reads "not reached by most episodes";
* **reached x**: the share of episodes that reach coverage ``x`` within the budget;
* **collisions**: blocked forward moves per episode.

With several start poses per map, each per-map figure is its mean over the starts
(:func:`mean_over_starts`). Summaries give the mean, the standard deviation (population,
``ddof=0``) and the median over maps, for all maps and per house-size tercile (by free area
of the start's component, see :func:`size_terciles`).
"""

import math
from collections.abc import Sequence

import torch

COVERAGE_STEPS = (25, 50, 100, 150, 200)
THRESHOLDS = (0.90, 0.95)
TERCILES = ("small", "medium", "large")


def coverage_at(coverage: torch.Tensor, step: int) -> torch.Tensor:
    """``[E]`` coverage after ``step`` steps (clamped to the budget) of ``[E, T + 1]`` curves."""
    return coverage[:, min(step, coverage.shape[1] - 1)]


def coverage_auc(coverage: torch.Tensor) -> torch.Tensor:
    """``[E]`` mean coverage over steps ``1..T`` of ``[E, T + 1]`` curves."""
    return coverage[:, 1:].mean(1)


def steps_to(coverage: torch.Tensor, threshold: float) -> torch.Tensor:
    """``[E]`` int64 first step with coverage ``>= threshold``; ``T + 1`` where never."""
    reached = coverage >= threshold
    budget = coverage.shape[1] - 1
    first = torch.where(reached.any(1), reached.to(torch.int8).argmax(1), budget + 1)
    return first.to(torch.int64)


def per_map_metrics(
    coverage: torch.Tensor,
    collisions: torch.Tensor,
    steps: Sequence[int] = COVERAGE_STEPS,
    thresholds: Sequence[float] = THRESHOLDS,
) -> dict[str, torch.Tensor]:
    """Every per-episode metric of the module docstring, each ``[E]``.

    Keys: ``coverage_<t>`` for ``t`` in ``steps`` up to the budget ``T``, ``auc``,
    ``reached_<pct>`` (float 0/1) and ``steps_to_<pct>`` for each threshold (``pct`` in percent,
    e.g. ``steps_to_95``), ``collisions``.
    """
    budget = coverage.shape[1] - 1
    out = {f"coverage_{t}": coverage_at(coverage, t) for t in steps if t <= budget}
    out["auc"] = coverage_auc(coverage)
    for x in thresholds:
        pct = round(100 * x)
        out[f"reached_{pct}"] = (coverage >= x).any(1).to(torch.float32)
        out[f"steps_to_{pct}"] = steps_to(coverage, x)
    out["collisions"] = collisions.sum(1).to(torch.int64)
    return out


def mean_over_starts(per_start: Sequence[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The :func:`per_map_metrics` of several evaluations of the same ``E`` maps from different
    start poses, averaged per map: each ``[E]`` float64 (one evaluation: returned as it is)."""
    if len(per_start) == 1:
        return per_start[0]
    return {
        key: torch.stack([m[key].to(torch.float64) for m in per_start]).mean(0)
        for key in per_start[0]
    }


def size_terciles(free_area_m2: torch.Tensor) -> list[str]:
    """House-size tercile of each map: ``small`` / ``medium`` / ``large`` by rank of ``[E]``
    free area (ties broken by position), the first third of the ranks small."""
    num = free_area_m2.numel()
    order = torch.argsort(free_area_m2, stable=True)
    rank = torch.empty_like(order)
    rank[order] = torch.arange(num)
    return [TERCILES[min(2, (3 * int(r)) // max(num, 1))] for r in rank]


def _stats(values: torch.Tensor) -> dict[str, float]:
    values = values.to(torch.float64)
    if values.numel() == 0:
        return {"mean": math.nan, "std": math.nan, "median": math.nan}
    return {
        "mean": values.mean().item(),
        "std": values.std(correction=0).item(),
        "median": values.median().item() if values.numel() % 2 else _even_median(values),
    }


def _even_median(values: torch.Tensor) -> float:
    """The mean of the two middle values (torch's median returns the lower one)."""
    ordered = values.sort().values
    mid = values.numel() // 2
    return (ordered[mid - 1] + ordered[mid]).item() / 2


def summarise(metrics: dict[str, torch.Tensor], groups: Sequence[str] | None = None) -> dict:
    """Mean, std and median of every per-map metric, over all maps (``"all"``) and per group.

    Args:
        metrics: output of :func:`per_map_metrics`.
        groups: optional ``E`` group names (e.g. :func:`size_terciles`).

    Returns:
        ``{group: {"maps": n, metric: {"mean", "std", "median"}}}`` with group ``"all"`` first,
        then the groups in :data:`TERCILES` order (others sorted).
    """
    num = next(iter(metrics.values())).numel()
    out = {"all": {"maps": num, **{k: _stats(v) for k, v in metrics.items()}}}
    if groups is not None:
        names = [g for g in TERCILES if g in groups] + sorted(set(groups) - set(TERCILES))
        for name in names:
            index = torch.tensor([g == name for g in groups])
            out[name] = {
                "maps": int(index.sum()),
                **{k: _stats(v[index]) for k, v in metrics.items()},
            }
    return out
