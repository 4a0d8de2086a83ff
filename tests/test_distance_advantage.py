"""The distance advantage rule: a frontier near the robot and far from the others first."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from explore.baselines import (
    PLANNERS,
    DistanceAdvantagePlanner,
    DistanceAdvantageSettings,
    NearestFrontierPlanner,
)
from explore.contract import FREE, OCCUPIED, UNKNOWN
from explore.sim.params import SimParams
from tests.driving import columns_driven as driven

PARAMS = SimParams(coverage_threshold=None)


def corridor_with_a_side_room() -> TensorDict:
    """A belief ``[1, 80, 260]``: a known corridor (rows 30-50, cols 48-193) open to the unknown
    at both ends, and a known side corridor going up from it near its east end, open to the
    unknown at its top; the robot in the corridor 73 cells from the west end, 71 from the east
    end, facing east. The west frontier is the isolated one: the two others are close together.
    """
    belief = np.full((80, 260), UNKNOWN, dtype=np.uint8)
    belief[29:52, 48:194] = OCCUPIED
    belief[30:51, 48:194] = FREE
    belief[5:30, 159:178] = OCCUPIED
    belief[5:30, 160:177] = FREE
    td = TensorDict(
        {
            "belief": torch.from_numpy(belief)[None],
            "pose": torch.tensor([[40.5, 121.5, 0.0]]),
            "collided": torch.zeros(1, 1, dtype=torch.bool),
        },
        batch_size=[1],
    )
    return td


def columns_driven(planner, steps: int = 24) -> torch.Tensor:
    """``[steps]`` the columns ``planner`` drives to on :func:`corridor_with_a_side_room`."""
    return driven(planner, corridor_with_a_side_room(), PARAMS, steps)


START_COL = 121.5


def test_it_heads_for_the_isolated_frontier_where_nearest_frontier_does_not():
    nearest = columns_driven(NearestFrontierPlanner(PARAMS))
    advantage = columns_driven(PLANNERS.build("distance_advantage", PARAMS))
    assert nearest.min() >= START_COL and nearest.max() > START_COL + 48
    assert advantage.min() < START_COL - 32


def test_without_the_advantage_it_goes_to_the_nearest_cluster_as_nearest_frontier_does():
    settings = DistanceAdvantageSettings(advantage_weight=0.0)
    cols = columns_driven(DistanceAdvantagePlanner(PARAMS, settings))
    assert cols.min() >= START_COL and cols.max() > START_COL + 48


def test_settings_refuse_a_negative_weight():
    with pytest.raises(ValueError, match="advantage_weight"):
        DistanceAdvantageSettings(advantage_weight=-0.5)
