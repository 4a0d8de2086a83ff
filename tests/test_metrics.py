"""Metrics of coverage curves, on hand-made curves."""

import math

import pytest
import torch

from explore.evaluation.metrics import (
    coverage_at,
    coverage_auc,
    per_map_metrics,
    size_terciles,
    steps_to,
    summarise,
)


def ramp(final: float, steps: int = 200) -> torch.Tensor:
    """Coverage rising linearly from 0 after reset to ``final`` after the last step."""
    return torch.linspace(0.0, final, steps + 1)


def test_steps_to_is_first_step_at_threshold_and_budget_plus_one_when_never():
    coverage = torch.stack([ramp(1.0), ramp(0.5), torch.full((201,), 0.97)])
    assert steps_to(coverage, 0.9).tolist() == [180, 201, 0]
    assert steps_to(coverage, 0.95).tolist() == [190, 201, 0]


def test_auc_is_mean_coverage_over_the_steps():
    coverage = torch.stack([torch.ones(201), ramp(1.0)])
    coverage[0, 0] = 0.0  # the reset value is not part of the area
    auc = coverage_auc(coverage)
    assert auc[0].item() == pytest.approx(1.0)
    assert auc[1].item() == pytest.approx(sum(range(1, 201)) / 200 / 200)


def test_coverage_at_reads_after_step_t():
    coverage = ramp(1.0, steps=100)[None]
    assert coverage_at(coverage, 25).item() == pytest.approx(0.25)
    assert coverage_at(coverage, 100).item() == pytest.approx(1.0)


def test_per_map_metrics_and_summary_on_three_curves():
    coverage = torch.stack([ramp(1.0), ramp(0.5), ramp(0.92)])
    collisions = torch.zeros(3, 200, dtype=torch.bool)
    collisions[1, :4] = True
    metrics = per_map_metrics(coverage, collisions)
    assert metrics["coverage_100"].tolist() == pytest.approx([0.5, 0.25, 0.46])
    assert metrics["reached_90"].tolist() == [1.0, 0.0, 1.0]
    assert metrics["reached_95"].tolist() == [1.0, 0.0, 0.0]
    assert metrics["collisions"].tolist() == [0, 4, 0]
    summary = summarise(metrics)["all"]
    assert summary["maps"] == 3
    assert summary["reached_90"]["mean"] == pytest.approx(2 / 3)
    assert summary["steps_to_95"]["median"] == 201  # two of three never reach 95 %
    assert summary["coverage_200"]["median"] == pytest.approx(0.92)
    assert summary["collisions"]["std"] == pytest.approx(math.sqrt(32 / 9))


def test_even_count_median_is_mean_of_middle_values():
    metrics = {"x": torch.tensor([1.0, 2.0, 4.0, 10.0])}
    assert summarise(metrics)["all"]["x"]["median"] == pytest.approx(3.0)


def test_metrics_stop_at_the_budget():
    metrics = per_map_metrics(ramp(1.0, steps=40)[None], torch.zeros(1, 40, dtype=torch.bool))
    assert "coverage_25" in metrics and "coverage_50" not in metrics


def test_size_terciles_split_by_rank_and_summaries_by_group():
    area = torch.tensor([50.0, 10.0, 200.0, 30.0, 120.0, 80.0])
    groups = size_terciles(area)
    assert groups == ["medium", "small", "large", "small", "large", "medium"]
    summary = summarise({"a": area}, groups)
    assert list(summary) == ["all", "small", "medium", "large"]
    assert summary["small"]["a"]["mean"] == pytest.approx(20.0)
    assert summary["large"]["maps"] == 2
