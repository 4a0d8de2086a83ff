"""Paired comparisons of policies evaluated on the same maps from the same starts.

Every policy of an evaluation runs on the same maps from the same start poses, so the honest
comparison of two policies is per map: the mean of the per-map differences, with a percentile
bootstrap interval over maps (resampling maps with replacement), and how many maps each side
wins. :func:`paired_differences` does this against one reference policy, over all maps and per
house-size tercile; :func:`paired_markdown` prints it. ``eval.py compare_to=<policy>`` writes both
into the report (``paired.json``, ``paired.md``).
"""

from collections.abc import Mapping, Sequence

import torch

from explore.evaluation.metrics import TERCILES

PAIRED_METRICS = ("auc", "coverage_100", "coverage_200")
"""The metrics compared by default: AUC and coverage after 100 and 200 steps."""


def bootstrap_interval(
    differences: torch.Tensor, resamples: int = 10_000, level: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``[E]`` per-map differences.

    Draws ``resamples`` sets of ``E`` maps with replacement (a seeded generator, so the same
    inputs give the same interval) and returns the ``(1 - level) / 2`` and ``(1 + level) / 2``
    quantiles of their means. ``(nan, nan)`` for no maps.
    """
    num = differences.numel()
    if num == 0:
        return float("nan"), float("nan")
    values = differences.to(torch.float64).flatten()
    generator = torch.Generator().manual_seed(seed)
    picks = torch.randint(num, (resamples, num), generator=generator)
    means = values[picks].mean(1)
    tails = torch.tensor([(1 - level) / 2, (1 + level) / 2], dtype=torch.float64)
    low, high = torch.quantile(means, tails).tolist()
    return low, high


def paired_differences(
    metrics: Mapping[str, Mapping[str, torch.Tensor]],
    reference: str,
    groups: Sequence[str],
    names: Sequence[str] = PAIRED_METRICS,
    resamples: int = 10_000,
    seed: int = 0,
) -> dict:
    """Every policy of ``metrics`` but ``reference`` against ``reference``, map by map.

    Args:
        metrics: ``{policy: {metric: [E]}}``, :func:`~explore.evaluation.metrics.per_map_metrics`
            of each policy on the same ``E`` maps in the same order.
        reference: the policy the others are compared with.
        groups: ``E`` group names (:func:`~explore.evaluation.metrics.size_terciles`).
        names: the metrics to compare (those missing from ``metrics`` are skipped).

    Returns:
        ``{policy: {group: {metric: {"mean", "low", "high", "better", "worse", "maps"}}}}``,
        group ``"all"`` first, then the terciles present: mean difference ``policy -
        reference``, its bootstrap interval, and the number of maps where the policy scores
        higher / lower.

    Raises:
        KeyError: ``reference`` is not one of the policies.
    """
    if reference not in metrics:
        raise KeyError(f"reference policy {reference!r} is not among {list(metrics)}")
    group_index = {"all": torch.ones(len(groups), dtype=torch.bool)}
    for group in TERCILES:
        mask = torch.tensor([g == group for g in groups], dtype=torch.bool)
        if mask.any():
            group_index[group] = mask
    base = metrics[reference]
    out = {}
    for policy, values in metrics.items():
        if policy == reference:
            continue
        out[policy] = {}
        for group, mask in group_index.items():
            figures = {}
            for name in names:
                if name not in values or name not in base:
                    continue
                diff = (values[name].to(torch.float64) - base[name].to(torch.float64))[mask]
                low, high = bootstrap_interval(diff, resamples, seed=seed)
                figures[name] = {
                    "mean": diff.mean().item(),
                    "low": low,
                    "high": high,
                    "better": int((diff > 0).sum()),
                    "worse": int((diff < 0).sum()),
                    "maps": diff.numel(),
                }
            out[policy][group] = figures
    return out


def paired_markdown(paired: Mapping, reference: str) -> str:
    """Markdown tables of :func:`paired_differences`: one per policy, a row per (group,
    metric) with the mean difference, its 95% interval and the maps better / worse."""
    parts = []
    for policy, groups in paired.items():
        lines = [
            f"**{policy}** minus **{reference}**, paired over maps (95% bootstrap interval)",
            "",
            "| houses | metric | difference | 95% interval | better / worse |",
            "|---|---|---|---|---|",
        ]
        for group, figures in groups.items():
            for name, f in figures.items():
                lines.append(
                    f"| {group} ({f['maps']}) | {name} | {f['mean']:+.3f} | "
                    f"[{f['low']:+.3f}, {f['high']:+.3f}] | {f['better']} / {f['worse']} |"
                )
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"
