"""Every planner of the registry builds from its own default settings, refuses impossible ones
by name, and is configured by exactly those settings under ``baselines.<name>``."""

from dataclasses import fields

import pytest
from omegaconf import OmegaConf

from explore.baselines import PLANNERS
from explore.config import EvalConfig, eval_config_problems
from explore.contract import NUM_ACTIONS
from explore.envs import GridExplorerEnv
from explore.maps import MapSet, generate_floor_plan
from explore.prediction import with_predicted_prior
from explore.sim.params import SimParams

PARAMS = SimParams(coverage_threshold=None)


def test_every_planner_builds_from_its_defaults_and_acts():
    grids = [generate_floor_plan(3, 16.0, side_m=(7.0, 10.0), num_rooms=(3, 4))]
    maps = MapSet.from_grids(grids, ["h3"], 1 / 16, 0.2)
    for name, entry in PLANNERS.items():
        planner = PLANNERS.build(name, PARAMS)
        assert planner.settings == entry.settings(), name
        env = GridExplorerEnv(maps, batch_size=2, params=PARAMS, seed=0)
        action = with_predicted_prior(planner)(env.reset())["action"]
        assert action.shape == (2,) and bool(((action >= 0) & (action < NUM_ACTIONS)).all())


@pytest.mark.parametrize(
    ("name", "setting"),
    [
        (name, f.name)
        for name, entry in PLANNERS.items()
        for f in fields(entry.settings)
        if f.type is not bool
    ],
)
def test_an_impossible_setting_is_refused_by_its_name(name, setting):
    # every setting of these planners but a switch is a count, a length, a weight or a seed
    with pytest.raises(ValueError, match=f"\\.{setting}=-1 must be"):
        PLANNERS.build(name, PARAMS, **{setting: -1})
    with pytest.raises(ValueError, match=f"{name} has no setting no_such_setting"):
        PLANNERS.build(name, PARAMS, no_such_setting=1)


def test_a_view_margin_beyond_the_laser_is_refused_with_the_simulator():
    with pytest.raises(ValueError, match="view_margin_m=2.5 must be less than the laser range"):
        PLANNERS.build("nearest_frontier", PARAMS, view_margin_m=2.5)


def test_the_eval_config_offers_each_planner_its_own_settings():
    cfg = OmegaConf.structured(EvalConfig)
    assert list(cfg.baselines) == list(PLANNERS)
    for name, entry in PLANNERS.items():
        assert OmegaConf.to_object(cfg.baselines[name]) == entry.settings()
    cfg.baselines.explore_lite.gain_scale = -1.0
    cfg.baselines.random.seed = -1
    found = [line for line in eval_config_problems(cfg) if line.startswith("baselines.")]
    assert found == [
        "baselines.random: RandomSettings.seed=-1 must be >= 0",
        "baselines.explore_lite: ExploreLiteSettings.gain_scale=-1.0 must be >= 0",
    ]
    assert "min_cluster_cells" not in cfg.baselines.explore_lite
