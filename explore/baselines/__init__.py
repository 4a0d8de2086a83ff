"""Classical exploration baselines as TorchRL policies over the same env as the learned ones.

:data:`PLANNERS` knows each by name, with its settings dataclass (declared next to its class):

* ``nearest_frontier``, ``info_gain_frontier``, ``gain_rate_frontier``, ``explore_lite``:
  frontier exploration planned over the robot's real moves to poses that see the frontier
  (:mod:`explore.baselines.motion_planners`);
* ``distance_advantage``: the cluster near the robot and far from the other clusters, on the
  same planning core (:mod:`explore.baselines.distance_advantage`);
* ``predicted_nearest_frontier``, ``predicted_info_gain_frontier``,
  ``predicted_distance_advantage``: those rules with the expected new area ``I(x)`` counted
  under the map predictor's probability of free (``reads_free_prior``); they read
  ``free_prior``, which :func:`explore.prediction.with_predicted_prior` (what ``eval.py``
  uses) puts in front of them;
* ``greedy_frontier``, ``greedy_info_gain_frontier``: the earlier planners that follow a block
  wavefront greedily one move at a time (:mod:`explore.baselines.frontier`; ``greedy_frontier``
  is the planner hint's default, the shipped ``dqn_houseexpo`` observes ``nearest_frontier``);
* ``random``: uniform random actions (:mod:`explore.baselines.uniform`).

``PLANNERS.build(name, params, **values)`` (or :func:`make_baseline`) builds one from its
settings' defaults overridden by ``values``.
"""

from typing import Any

from tensordict.nn import TensorDictModuleBase

from explore.baselines.distance_advantage import (
    DistanceAdvantagePlanner,
    DistanceAdvantageSettings,
    PredictedDistanceAdvantageSettings,
)
from explore.baselines.frontier import (
    FrontierPolicy,
    GreedyFrontierSettings,
    GreedyInfoGainSettings,
    InfoGainFrontierPolicy,
    NearestFrontierPolicy,
)
from explore.baselines.motion_planners import (
    ExploreLitePlanner,
    ExploreLiteSettings,
    GainRatePlanner,
    GainRateSettings,
    InfoGainFrontierPlanner,
    InfoGainFrontierSettings,
    MotionFrontierPlanner,
    MotionPlannerSettings,
    NearestFrontierPlanner,
    NearestFrontierSettings,
    PredictedInfoGainSettings,
    PredictedNearestFrontierSettings,
)
from explore.baselines.uniform import RandomPolicy, RandomSettings
from explore.registry import Registry
from explore.sim.params import SimParams

__all__ = [
    "BASELINES",
    "PLANNERS",
    "DistanceAdvantagePlanner",
    "DistanceAdvantageSettings",
    "ExploreLitePlanner",
    "ExploreLiteSettings",
    "FrontierPolicy",
    "GainRatePlanner",
    "GainRateSettings",
    "GreedyFrontierSettings",
    "GreedyInfoGainSettings",
    "InfoGainFrontierPlanner",
    "InfoGainFrontierPolicy",
    "InfoGainFrontierSettings",
    "MotionFrontierPlanner",
    "MotionPlannerSettings",
    "NearestFrontierPlanner",
    "NearestFrontierPolicy",
    "NearestFrontierSettings",
    "PredictedDistanceAdvantageSettings",
    "PredictedInfoGainSettings",
    "PredictedNearestFrontierSettings",
    "RandomPolicy",
    "RandomSettings",
    "make_baseline",
]

PLANNERS = Registry("planner")
"""Every baseline by name: ``PLANNERS[name].settings`` is its settings dataclass,
``PLANNERS.build(name, params, **values)`` builds it."""
PLANNERS.register("random", RandomPolicy, RandomSettings)
PLANNERS.register("nearest_frontier", NearestFrontierPlanner, NearestFrontierSettings)
PLANNERS.register("info_gain_frontier", InfoGainFrontierPlanner, InfoGainFrontierSettings)
PLANNERS.register("gain_rate_frontier", GainRatePlanner, GainRateSettings)
PLANNERS.register("explore_lite", ExploreLitePlanner, ExploreLiteSettings)
PLANNERS.register("distance_advantage", DistanceAdvantagePlanner, DistanceAdvantageSettings)
PLANNERS.register(
    "predicted_nearest_frontier", NearestFrontierPlanner, PredictedNearestFrontierSettings
)
PLANNERS.register(
    "predicted_info_gain_frontier", InfoGainFrontierPlanner, PredictedInfoGainSettings
)
PLANNERS.register(
    "predicted_distance_advantage", DistanceAdvantagePlanner, PredictedDistanceAdvantageSettings
)
PLANNERS.register("greedy_frontier", NearestFrontierPolicy, GreedyFrontierSettings)
PLANNERS.register("greedy_info_gain_frontier", InfoGainFrontierPolicy, GreedyInfoGainSettings)

BASELINES = tuple(PLANNERS)
"""The names :data:`PLANNERS` knows, in registration order."""


def make_baseline(name: str, params: SimParams, **values: Any) -> TensorDictModuleBase:
    """The baseline ``name`` for ``params``, its settings' defaults overridden by ``values``
    (:meth:`explore.registry.Registry.build` of :data:`PLANNERS`).

    Raises:
        ValueError: unknown ``name`` or setting, or a value its settings refuse.
    """
    return PLANNERS.build(name, params, **values)
