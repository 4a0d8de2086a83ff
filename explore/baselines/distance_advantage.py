"""Distance advantage (Ericson, Pedro & Jensfelt 2025, "Information Gain Is Not All You Need")
on the planning core of :mod:`explore.baselines.motion_planners`.

Nearest frontier takes the cluster with the largest ``-L(x)``; distance advantage subtracts
what going there saves against going elsewhere: the cluster with the largest

    ``advantage_weight D(x) - L(x) + gain_weight I(x)``,

``L(x)`` the robot's path length to cluster ``x`` and ``D(x)`` the mean geodesic distance from
``x`` to the other reachable clusters, both in metres, and ``I(x)`` the expected new area of
the information-gain rule (m^2; off by default). A frontier near the robot and far from
the others is finished first, before it becomes a detour to come back for. The viewing pose of
the chosen cluster, the plan, commit, blacklist and forgiveness are those of every planner over
real moves.
"""

from dataclasses import dataclass

from explore.baselines.motion_planners import NearestFrontierPlanner, NearestFrontierSettings
from explore.baselines.motion_rows import DISTANCE_ADVANTAGE
from explore.baselines.settings_checks import check_at_least
from explore.sim.params import SimParams


@dataclass
class DistanceAdvantageSettings(NearestFrontierSettings):
    """Settings of :class:`DistanceAdvantagePlanner`."""

    advantage_weight: float = 1.0
    """weight of ``D(x)``, the cluster's mean distance to the other clusters, against the path
    length ``L(x)`` (1: the distance advantage ``D(x) - L(x)``; 0: the nearest cluster)"""
    gain_weight: float = 0.0
    """metres of path that one m^2 of expected new area ``I(x)`` is worth (0: no gain term,
    the distance advantage alone)"""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_at_least(self, 0, "advantage_weight", "gain_weight")


class DistanceAdvantagePlanner(NearestFrontierPlanner):
    """The cluster maximising ``advantage_weight D(x) - L(x)`` (module docstring), then the
    nearest of its viewing poses.

    Args:
        params: as :class:`~explore.baselines.motion_planners.MotionFrontierPlanner`.
        settings: :class:`DistanceAdvantageSettings` (None: the defaults).
    """

    objective = DISTANCE_ADVANTAGE

    def __init__(
        self, params: SimParams, settings: DistanceAdvantageSettings | None = None
    ) -> None:
        settings = DistanceAdvantageSettings() if settings is None else settings
        self.advantage_weight = settings.advantage_weight
        self.gain_weight = settings.gain_weight
        super().__init__(params, settings)

    def _objective_weights(self) -> dict[str, float]:
        return {"advantage_weight": self.advantage_weight, "gain_weight": self.gain_weight}


@dataclass
class PredictedDistanceAdvantageSettings(DistanceAdvantageSettings):
    """Settings of ``predicted_distance_advantage``: :class:`DistanceAdvantagePlanner` with the
    gain term, ``I(x)`` the expected new area under the map predictor."""

    gain_weight: float = 0.5
    reads_free_prior: bool = True
