"""Paired comparisons: per-map differences against a reference policy with bootstrap intervals."""

import pytest
import torch

from explore.evaluation.paired import bootstrap_interval, paired_differences, paired_markdown


def test_a_constant_difference_has_a_zero_width_interval_at_that_value():
    low, high = bootstrap_interval(torch.full((40,), 0.05))
    assert low == pytest.approx(0.05) and high == pytest.approx(0.05)


def test_the_interval_holds_the_mean_narrows_with_more_maps_and_is_reproducible():
    generator = torch.Generator().manual_seed(0)
    few = torch.randn(20, generator=generator) * 0.1 + 0.02
    many = torch.randn(2000, generator=generator) * 0.1 + 0.02
    low, high = bootstrap_interval(few)
    assert low < few.mean().item() < high
    assert bootstrap_interval(few) == (low, high)  # seeded
    low_many, high_many = bootstrap_interval(many)
    assert high_many - low_many < (high - low) / 4
    assert low_many < 0.02 < high_many


def test_differences_are_per_map_against_the_reference_by_group():
    metrics = {
        "planner": {"auc": torch.tensor([0.5, 0.6, 0.7, 0.8])},
        "learned": {"auc": torch.tensor([0.6, 0.6, 0.6, 0.9])},
    }
    groups = ["small", "small", "large", "large"]
    paired = paired_differences(metrics, "planner", groups, resamples=200)
    assert set(paired) == {"learned"}
    assert list(paired["learned"]) == ["all", "small", "large"]
    every = paired["learned"]["all"]["auc"]
    assert every["mean"] == pytest.approx(0.025)
    assert (every["better"], every["worse"], every["maps"]) == (2, 1, 4)
    small = paired["learned"]["small"]["auc"]
    assert small["mean"] == pytest.approx(0.05) and small["maps"] == 2
    assert "coverage_100" not in every  # metrics not evaluated are skipped
    table = paired_markdown(paired, "planner")
    assert "**learned** minus **planner**" in table and "| all (4) | auc | +0.025 |" in table


def test_an_unknown_reference_is_refused_by_name():
    with pytest.raises(KeyError, match="'greedy'"):
        paired_differences({"a": {"auc": torch.zeros(2)}}, "greedy", ["small", "large"])
