"""A prior over the unseen map in the planners' gain term, and the module that predicts it."""

import doctest
import importlib

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from explore.baselines import PLANNERS
from explore.contract import FREE, FREE_PRIOR_KEY, OCCUPIED, UNKNOWN
from explore.prediction import MapPredictor, predict_free
from explore.prediction.free_prior import FreePriorModule, WithFreePrior
from explore.sim.params import SimParams
from tests.driving import columns_driven

PARAMS = SimParams(coverage_threshold=None)
START_COL = 121.5


def open_corridor(prior_west: float, prior_east: float) -> TensorDict:
    """A belief ``[1, 80, 260]``: a known corridor (rows 30-50, cols 48-193) open to the unknown
    at both ends, the robot 73 cells from the west end and 72 from the east end, facing east;
    ``free_prior`` is ``prior_west`` west of the robot and ``prior_east`` east of it."""
    belief = np.full((80, 260), UNKNOWN, dtype=np.uint8)
    belief[29:52, 48:194] = OCCUPIED
    belief[30:51, 48:194] = FREE
    prior = torch.full((1, 80, 260), prior_west)
    prior[..., 122:] = prior_east
    return TensorDict(
        {
            "belief": torch.from_numpy(belief)[None],
            "pose": torch.tensor([[40.5, START_COL, 0.0]]),
            "collided": torch.zeros(1, 1, dtype=torch.bool),
            FREE_PRIOR_KEY: prior,
        },
        batch_size=[1],
    )


@pytest.mark.parametrize(
    ("name", "values"),
    [
        ("info_gain_frontier", {}),
        ("gain_rate_frontier", {}),
        ("distance_advantage", {"gain_weight": 1.0}),
    ],
)
def test_the_gain_term_follows_the_prior_to_the_end_that_is_free(name, values):
    planner = PLANNERS.build(name, PARAMS, **values, reads_free_prior=True)
    east = columns_driven(planner, open_corridor(prior_west=0.0, prior_east=1.0), PARAMS, 12)
    planner = PLANNERS.build(name, PARAMS, **values, reads_free_prior=True)
    west = columns_driven(planner, open_corridor(prior_west=1.0, prior_east=0.0), PARAMS, 12)
    assert east.min() >= START_COL and east.max() > START_COL + 40
    assert west.max() <= START_COL and west.min() < START_COL - 40


def test_a_prior_of_one_everywhere_is_the_belief_only_rule():
    belief_only = PLANNERS.build("info_gain_frontier", PARAMS)
    with_prior = PLANNERS.build("info_gain_frontier", PARAMS, reads_free_prior=True)
    td = open_corridor(1.0, 1.0)
    expected = columns_driven(belief_only, td.exclude(FREE_PRIOR_KEY), PARAMS, 20)
    assert torch.equal(columns_driven(with_prior, open_corridor(1.0, 1.0), PARAMS, 20), expected)


def test_a_planner_that_reads_the_prior_says_so_when_it_is_missing():
    planner = PLANNERS.build("info_gain_frontier", PARAMS, reads_free_prior=True)
    with pytest.raises(KeyError, match="free_prior"):
        planner(open_corridor(1.0, 1.0).exclude(FREE_PRIOR_KEY))


def test_a_rule_without_a_gain_term_refuses_to_read_a_prior():
    with pytest.raises(ValueError, match="no gain term"):
        PLANNERS.build("distance_advantage", PARAMS, reads_free_prior=True)


def walled_room(batch: int) -> torch.Tensor:
    belief = torch.full((batch, 64, 64), UNKNOWN, dtype=torch.uint8)
    belief[:, 16:48, 16:48] = OCCUPIED
    belief[:, 17:47, 17:47] = FREE
    return belief


def test_the_prior_is_predicted_every_k_steps_and_takes_what_the_belief_sees_between():
    torch.manual_seed(0)
    predictor = MapPredictor().eval()
    module = FreePriorModule(predictor, every_k_steps=3)
    belief = walled_room(2)
    first = module(TensorDict({"belief": belief.clone()}, batch_size=[2]))[FREE_PRIOR_KEY]
    assert torch.allclose(first, predict_free(predictor, belief))
    belief[:, 5:10, 5:10] = FREE  # seen since: the prior takes the belief's value there
    second = module(TensorDict({"belief": belief.clone()}, batch_size=[2]))[FREE_PRIOR_KEY]
    assert bool((second[:, 5:10, 5:10] == 1).all())
    unknown = belief == UNKNOWN
    assert torch.equal(second[unknown], first[unknown])  # not predicted again
    module(TensorDict({"belief": belief.clone()}, batch_size=[2]))
    fourth = module(TensorDict({"belief": belief.clone()}, batch_size=[2]))[FREE_PRIOR_KEY]
    assert torch.allclose(fourth, predict_free(predictor, belief))  # step k + 1: predicted


def test_a_reset_row_is_predicted_at_its_next_step():
    torch.manual_seed(0)
    predictor = MapPredictor().eval()
    module = FreePriorModule(predictor, every_k_steps=50)
    belief = walled_room(2)
    module(TensorDict({"belief": belief.clone()}, batch_size=[2]))
    belief[:, 0:16] = FREE
    is_init = torch.tensor([[True], [False]])
    out = module(TensorDict({"belief": belief.clone(), "is_init": is_init}, batch_size=[2]))
    fresh = predict_free(predictor, belief)
    assert torch.allclose(out[FREE_PRIOR_KEY][0], fresh[0])
    assert not torch.allclose(out[FREE_PRIOR_KEY][1], fresh[1])


def test_without_a_period_only_the_flagged_rows_are_predicted_however_many_steps_pass():
    torch.manual_seed(0)
    predictor = MapPredictor().eval()
    module = FreePriorModule(predictor, every_k_steps=None)
    belief = walled_room(2)
    first = module(TensorDict({"belief": belief.clone()}, batch_size=[2]))[FREE_PRIOR_KEY]
    belief[:, 0:16] = FREE
    for _ in range(20):
        out = module(TensorDict({"belief": belief.clone()}, batch_size=[2]))[FREE_PRIOR_KEY]
    unknown = belief == UNKNOWN
    assert torch.equal(out[unknown], first[unknown])  # never predicted again unflagged
    is_init = torch.tensor([[False], [True]])
    out = module(TensorDict({"belief": belief.clone(), "is_init": is_init}, batch_size=[2]))
    fresh = predict_free(predictor, belief)
    assert torch.allclose(out[FREE_PRIOR_KEY][1], fresh[1])
    assert not torch.allclose(out[FREE_PRIOR_KEY][0], fresh[0])


def test_with_free_prior_is_one_policy_that_resets_both():
    planner = PLANNERS.build("info_gain_frontier", PARAMS, reads_free_prior=True)
    policy = WithFreePrior(FreePriorModule(MapPredictor(), every_k_steps=5), planner)
    td = open_corridor(1.0, 1.0).exclude(FREE_PRIOR_KEY)
    assert policy(td)["action"].shape == (1,)
    assert FREE_PRIOR_KEY in td.keys()
    policy.reset()
    assert bool((policy.prior._age >= 5).all()) and bool(planner._state.reset.all())


def test_clusters_expected_to_reveal_too_little_are_left_out_of_the_nearest_choice():
    nearest = PLANNERS.build("nearest_frontier", PARAMS)
    east = columns_driven(nearest, open_corridor(prior_west=1.0, prior_east=0.0), PARAMS, 12)
    filtered = PLANNERS.build(
        "nearest_frontier", PARAMS, reads_free_prior=True, min_expected_gain_m2=1.0
    )
    west = columns_driven(filtered, open_corridor(prior_west=1.0, prior_east=0.0), PARAMS, 12)
    assert east.min() >= START_COL and east.max() > START_COL + 40
    assert west.max() <= START_COL and west.min() < START_COL - 40


def test_the_examples_of_the_free_prior_module_run():
    result = doctest.testmod(importlib.import_module("explore.prediction.free_prior"))
    assert result.attempted > 0 and result.failed == 0
