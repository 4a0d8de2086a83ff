"""The prior-ceiling study: the oracle reads the true map, and every rule runs with each prior."""

import json

import pytest
import torch

from explore.contract import FREE, FREE_PRIOR_KEY
from explore.envs import GridExplorerEnv
from explore.maps import MapSet, generate_floor_plan
from explore.sim.params import SimParams
from explore.studies.prior_ceiling import TrueMapPrior, main, parse_rule


def test_the_oracle_prior_is_the_true_map_free_cells_over_the_belief_canvas():
    grids = [generate_floor_plan(s, 16.0, side_m=(7.0, 10.0), num_rooms=(3, 4)) for s in (3, 8)]
    maps = MapSet.from_grids(grids, ["h3", "h8"], 1 / 16, 0.2)
    env = GridExplorerEnv(maps, batch_size=2, params=SimParams(), seed=0)
    td = TrueMapPrior(env)(env.reset())
    prior = td[FREE_PRIOR_KEY]
    assert prior.shape == td["belief"].shape and prior.dtype == torch.float32
    assert torch.equal(prior, (env.world() == FREE).float())
    assert bool((prior[td["belief"] == FREE] == 1).all())  # what the robot saw free is free


def test_a_rule_names_a_planner_and_its_settings():
    assert parse_rule("info_gain_frontier") == ("info_gain_frontier", {})
    assert parse_rule("distance_advantage:gain_weight=0.25,min_cluster_cells=4") == (
        "distance_advantage",
        {"gain_weight": 0.25, "min_cluster_cells": 4},
    )
    with pytest.raises(ValueError, match="not key=value"):
        parse_rule("info_gain_frontier:lambda_")


def test_every_rule_runs_with_every_prior_beside_the_reference(tmp_path, capsys):
    out = tmp_path / "ceiling.json"
    rules = ["--rule", "info_gain_frontier", "--rule", "distance_advantage:gain_weight=0.5"]
    main([*rules, "--out", str(out), "maps.num_maps=3", "steps=30"])
    figures = json.loads(out.read_text())
    runs = list(figures["summaries"])
    assert runs[0] == "nearest_frontier (belief)"
    for rule in ("info_gain_frontier", "distance_advantage[gain_weight=0.5]"):
        assert [f"{rule} ({p})" in runs for p in ("belief", "predicted", "oracle")] == [True] * 3
    assert set(figures["paired"]) == set(runs[1:])
    assert all(len(v) == 3 for v in figures["auc_per_map"].values())
    gains = figures["prior_gains"]["info_gain_frontier (belief)"]
    assert set(gains) == {"info_gain_frontier (predicted)", "info_gain_frontier (oracle)"}
    assert len(figures["terciles"]) == 3
    printed = capsys.readouterr().out
    assert "| info_gain_frontier (oracle) |" in printed
    assert "| distance_advantage[gain_weight=0.5] | oracle |" in printed
