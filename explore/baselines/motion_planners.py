"""Frontier exploration planned over the robot's real moves, to poses that see the frontier.

One planning core (:mod:`explore.baselines.motion_search`, stepped for every row by the compiled
kernel of :mod:`explore.baselines.motion_rows`), four objectives, each a TorchRL policy with its
settings dataclass beside it:

* :class:`NearestFrontierPlanner` -- Yamauchi (1997): the nearest frontier, in steps: one A*
  whose goals are the viewing poses of every frontier cluster;
* :class:`InfoGainFrontierPlanner` -- the reference paper's equation 1: the cluster with the largest
  ``I(x) - lambda_ L(x)``;
* :class:`GainRatePlanner` -- the expected new area per metre of path, the cluster with the
  largest ``I(x) / (L(x) + path_offset_m)`` (the gain front-loaded for a fixed step budget);
* :class:`ExploreLitePlanner` -- ROS explore_lite's cost: the cluster with the smallest
  ``potential_scale L(x) - gain_scale size(x)``, clusters under ``min_frontier_size_m`` ignored.

``L(x)`` is the robot's path length to cluster ``x`` in metres (a chamfer geodesic over known
free cells, that may end in a gap too narrow for the robot but not pass one), ``I(x)`` the
unknown area in m^2 within laser range of the cluster cell nearest to the robot along that path
(with ``reads_free_prior``, each unknown cell counted by its probability of free in
``free_prior [B, H, W]``: the expected new area under a prior over the unseen map),
``size(x)`` the cluster's length in metres (cells x cell size). A fifth objective on the same
core, the distance advantage, is :mod:`explore.baselines.distance_advantage`.

Every policy reads ``belief [B, H, W]``, ``pose [B, 3]`` and ``collided [B, 1]`` (see
:mod:`explore.contract`), writes ``action [B]``, and keeps per-row state that :meth:`reset` or an
``is_init [B, 1]`` entry (TorchRL's ``InitTracker``) clears. A step, for each row:

1. update the known-map layers (where the robot disc fits on known free cells, frontier cells)
   inside the laser's reach of the robot (the only cells a step changes), around the cells that
   changed since the last step; a row whose layers and blacklist did not change keeps its
   target cells, their geodesic field and its laser casts for the next search (the search
   gives what it would give from scratch, only sooner);
2. **commit**: while the target (the unknown cell the planned viewing pose reveals) is still
   unknown, the plan is not used up and the robot is where the plan expects it, take the plan's
   next action; a forward move is checked again against the known map before it is issued (the
   env's sub-steps), and the plan is dropped when it is blocked or the robot collided;
3. **re-plan** otherwise: frontier clusters (8-connected, at least ``min_cluster_cells`` cells,
   not blacklisted), the objective's choice, then an A* over (cell, heading) to the nearest pose
   from which the env's laser reveals at least ``min_gain_cells`` unknown cells behind frontier
   cells of the choice, or the nearest that reveals any when none does
   (:func:`explore.baselines.motion_search.pose_search`). A choice with no reachable viewing pose
   is **blacklisted** (its cells) and the next one is tried, up to ``max_tries`` per step; so is a
   target still unknown once its plan is used up or after ``len(plan) + timeout_steps`` steps
   (the progress timeout; the motion is exact, so neither happens unless the map lied);
4. **no goal** when no cluster is left: the row says so (:attr:`no_goal`) and turns in place.
   Blacklisted cells are forgiven once the known map has grown by ``forgive_m2`` since the last
   time they were, so that a frontier given up early is tried again with more map, and never
   twice on the same map: the row cannot loop.

The rows are split among torch's threads (:func:`explore.sim.kernels.over_rows`); each thread
searches on its own scratch buffers, and a row's state and memo are its own, so its actions are
the same whatever the split.

**Escape rule.** A plan never enters a pocket with no way on: it only uses known free cells, and
every forward move it takes is reversible (turning round and driving forward retraces the same
sub-step positions backwards, to float32 rounding), so every pose the robot reaches on a plan
has a way back; a row whose plans all fail turns in place (no goal) instead of wandering.
"""

import math
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from explore.baselines.motion_rows import (
    DISTANCE_ADVANTAGE,
    EXPLORE_LITE,
    GAIN_RATE,
    INFO_GAIN,
    NEAREST,
    OBJECTIVE_WEIGHTS,
    PlannerConfig,
    RowMemo,
    RowState,
    ScratchByThread,
    row_memo,
    row_state,
    step_rows,
)
from explore.baselines.motion_search import (
    SearchConfig,
    heuristic_offset,
    search_tables,
    step_reach,
)
from explore.baselines.settings_checks import check_at_least
from explore.contract import BELIEF_KEY, COLLIDED_KEY, FREE_PRIOR_KEY, IS_INIT_KEY, POSE_KEY
from explore.sim.kernels import over_rows
from explore.sim.params import SimParams


@dataclass
class MotionPlannerSettings:
    """Settings every planner over the robot's real moves has (:class:`MotionFrontierPlanner`)."""

    view_margin_m: float = 0.875
    """a viewing pose reveals an unknown cell at most ``laser range - margin`` away, m (less
    than the laser range)"""
    min_gain_cells: int = 30
    """the search goes to the nearest pose whose laser reveals at least this many unknown cells
    behind target frontier cells (counted per beam-tree node), and to the nearest that reveals
    any when none does"""
    timeout_steps: int = 10
    """progress timeout: steps past the plan's length before its target is blacklisted"""
    max_expansions: int = 200_000
    """A* states expanded per search before it gives up"""
    max_tries: int = 3
    """searches per row and step (a failed choice is blacklisted, the next tried)"""
    forgive_m2: float = 1.0
    """blacklisted cells are forgiven when no cluster is left and the known area has grown by
    at least this much since the last forgiveness, m^2"""

    def __post_init__(self) -> None:
        check_at_least(self, 1, "min_gain_cells", "max_expansions", "max_tries")
        check_at_least(self, 0, "view_margin_m", "timeout_steps", "forgive_m2")


@dataclass
class GainPriorSettings:
    """The settings of the expected new area ``I(x)`` of a cluster and the prior it counts
    (the rules with a gain term, and any rule with ``min_expected_gain_m2``)."""

    reads_free_prior: bool = False
    """``I(x)`` counts each unknown cell's probability of free, read from
    ``free_prior [B, H, W]`` (the map predictor's, put in front of the planner by
    :func:`explore.prediction.free_prior.with_predicted_prior`); False: every unknown cell
    counts 1"""
    prior_every_k_steps: int = 10
    """steps between two predictions of a row's map by that predictor"""
    min_expected_gain_m2: float = 0.0
    """clusters whose expected new area ``I(x)`` is under this are left out of the choice
    (unless every cluster is), m^2; 0: none is"""

    def __post_init__(self) -> None:
        check_at_least(self, 1, "prior_every_k_steps")
        check_at_least(self, 0, "min_expected_gain_m2")


@dataclass
class NearestFrontierSettings(MotionPlannerSettings, GainPriorSettings):
    """Settings of :class:`NearestFrontierPlanner`."""

    min_cluster_cells: int = 8
    """smallest frontier cluster worth a visit, cells"""

    def __post_init__(self) -> None:
        super().__post_init__()
        GainPriorSettings.__post_init__(self)
        check_at_least(self, 1, "min_cluster_cells")


@dataclass
class InfoGainFrontierSettings(NearestFrontierSettings):
    """Settings of :class:`InfoGainFrontierPlanner`."""

    lambda_: float = 4.0
    """the reference paper's eq. 1: I(x) - lambda_ L(x); m^2 of unknown area per m of path"""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_at_least(self, 0, "lambda_")


@dataclass
class PredictedNearestFrontierSettings(NearestFrontierSettings):
    """Settings of ``predicted_nearest_frontier``: :class:`NearestFrontierPlanner` over the
    clusters the map predictor expects to reveal at least ``min_expected_gain_m2``."""

    reads_free_prior: bool = True
    min_expected_gain_m2: float = 1.0


@dataclass
class PredictedInfoGainSettings(InfoGainFrontierSettings):
    """Settings of ``predicted_info_gain_frontier``: :class:`InfoGainFrontierPlanner` whose
    ``I(x)`` is the expected new area under the map predictor."""

    reads_free_prior: bool = True


@dataclass
class GainRateSettings(NearestFrontierSettings):
    """Settings of :class:`GainRatePlanner`."""

    path_offset_m: float = 1.0
    """added to the path length before dividing, m: the cost of the look at a cluster next to
    the robot (keeps ``I(x) / L(x)`` from going to infinity there)"""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_at_least(self, 0.01, "path_offset_m")


@dataclass
class ExploreLiteSettings(MotionPlannerSettings):
    """Settings of :class:`ExploreLitePlanner` (ROS explore_lite's cost and defaults); its
    smallest cluster follows from ``min_frontier_size_m``."""

    potential_scale: float = 3.0
    """weight of the path length, per m (explore_lite's default 3.0)"""
    gain_scale: float = 1.0
    """weight of the frontier's length, per m (explore_lite's default 1.0)"""
    min_frontier_size_m: float = 0.75
    """shorter frontiers are ignored, m (explore_lite's 0.75)"""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_at_least(self, 0, "potential_scale", "gain_scale", "min_frontier_size_m")


def prior_array(free_prior: torch.Tensor | None, shape: torch.Size) -> np.ndarray:
    """``free_prior [B, H, W]`` as the kernels read it (float32 numpy on the CPU), or
    ``[B, 0, 0]`` when None (every unknown cell counts 1); raises ValueError naming both shapes
    when it is not the belief's ``shape``."""
    if free_prior is None:
        return np.zeros((shape[0], 0, 0), dtype=np.float32)
    if free_prior.shape != shape:
        raise ValueError(
            f"{FREE_PRIOR_KEY} must have the belief's shape {list(shape)}, "
            f"got {list(free_prior.shape)}"
        )
    return np.ascontiguousarray(free_prior.to("cpu", torch.float32).numpy())


class MotionFrontierPlanner(TensorDictModuleBase):
    """Frontier exploration planned over the robot's real moves (module docstring); subclasses
    fix the objective and the smallest cluster.

    Args:
        params: the env's simulator parameters (motion, robot, laser, cell size, margin).
        settings: the subclass's settings (a :class:`MotionPlannerSettings`).
        min_cluster_cells: smallest frontier cluster worth a visit, cells.

    Raises:
        ValueError: ``settings.view_margin_m`` is not less than the laser range, or
            ``settings.reads_free_prior`` for an objective without a gain term.
    """

    objective = NEAREST

    def __init__(
        self, params: SimParams, settings: MotionPlannerSettings, min_cluster_cells: int
    ) -> None:
        super().__init__()
        if settings.view_margin_m >= params.laser_range_m:
            raise ValueError(
                f"view_margin_m={settings.view_margin_m} must be less than the laser range "
                f"{params.laser_range_m} m"
            )
        self.in_keys = [BELIEF_KEY, POSE_KEY, COLLIDED_KEY]
        # ExploreLite's settings have none of the gain's
        gain = settings if isinstance(settings, GainPriorSettings) else GainPriorSettings()
        self.reads_free_prior = gain.reads_free_prior
        if self.reads_free_prior:
            self.in_keys.append(FREE_PRIOR_KEY)
        self.out_keys = ["action"]
        self.params = params
        self.settings = settings
        self.min_cluster_cells = min_cluster_cells
        self.tables = search_tables(params)
        view_range = params.laser_range_cells - settings.view_margin_m * params.cells_per_m
        weights = {**dict.fromkeys(OBJECTIVE_WEIGHTS, 0.0), **self._objective_weights()}
        min_gain_m2 = gain.min_expected_gain_m2
        if self.reads_free_prior and not (min_gain_m2 > 0 or self._counts_gain(weights)):
            raise ValueError(
                f"reads_free_prior=True: {type(self).__name__} has no gain term to weigh "
                "(and min_expected_gain_m2 is 0)"
            )
        self._config = PlannerConfig(
            objective=self.objective,
            cell_m=float(params.cell_size_m),
            range_cells=float(params.laser_range_cells),
            **{name: float(value) for name, value in weights.items()},
            search=SearchConfig(
                view_range2=float(view_range**2),
                offset=float(heuristic_offset(view_range)),
                reach=float(step_reach(params)),
                max_expansions=int(settings.max_expansions),
            ),
            margin=int(self.tables.margin),
            window=math.ceil(params.laser_range_cells) + math.ceil(params.robot_radius_cells) + 3,
            min_cells=int(min_cluster_cells),
            max_tries=int(settings.max_tries),
            timeout=int(settings.timeout_steps),
            forgive_cells=math.ceil(settings.forgive_m2 / params.cell_area_m2),
            min_gain=int(settings.min_gain_cells),
            min_expected_m2=float(min_gain_m2),
        )
        self._state: RowState | None = None
        self._memo: RowMemo | None = None
        # each stepping thread's search scratch (over_rows), by thread id, and its next stamp
        self._scratch: ScratchByThread | None = None

    def _objective_weights(self) -> dict[str, float]:
        """The objective's weights, by name (:data:`OBJECTIVE_WEIGHTS`; those not given are 0)."""
        return {}

    def _counts_gain(self, weights: dict[str, float]) -> bool:
        """Whether the objective with ``weights`` has the gain term ``I(x)``."""
        return self.objective in (INFO_GAIN, GAIN_RATE) or (
            self.objective == DISTANCE_ADVANTAGE and weights["gain_weight"] > 0
        )

    def _free_prior(self, tensordict: TensorDictBase, shape: torch.Size) -> np.ndarray:
        """``[B, H, W]`` float32 ``free_prior`` when the settings read it, else ``[B, 0, 0]``."""
        if not self.reads_free_prior:
            return np.zeros((shape[0], 0, 0), dtype=np.float32)
        if FREE_PRIOR_KEY not in tensordict.keys():
            raise KeyError(
                f"{type(self).__name__} reads {FREE_PRIOR_KEY!r} [B, H, W] (reads_free_prior="
                "True): put a FreePriorModule before it (explore.prediction.free_prior)"
            )
        return prior_array(tensordict.get(FREE_PRIOR_KEY), shape)

    @property
    def no_goal(self) -> torch.Tensor:
        """``[B]`` bool: the row has no frontier left that it can reach and see (it turns in
        place); all False before the first step."""
        if self._state is None:
            return torch.zeros(0, dtype=torch.bool)
        return torch.from_numpy(self._state.no_goal.copy())

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Forget the plans, blacklists and map layers of the rows flagged by ``mask`` ``[B]``
        bool (all rows if None)."""
        if self._state is None:
            return
        if mask is None:
            self._state.reset[:] = True
        else:
            self._state.reset[:] |= mask.reshape(-1).cpu().numpy().astype(bool)

    def _ensure_state(self, num: int, height: int, width: int) -> None:
        if self._state is not None and self._state.fits.shape == (num, height, width):
            return
        if height * width * self.tables.num_headings >= 1 << 23:
            raise ValueError(f"maps of {height}x{width} cells are too large for the planner")
        self._state = row_state(num, height, width)
        self._memo = row_memo(num, self.tables.num_headings)
        self._scratch = ScratchByThread(
            height, width, self.tables.num_headings, self.settings.max_expansions
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        belief_t = tensordict.get(BELIEF_KEY)
        device = belief_t.device
        num, height, width = belief_t.shape
        self._ensure_state(num, height, width)
        state, memo = self._state, self._memo
        if IS_INIT_KEY in tensordict.keys():
            self.reset(tensordict.get(IS_INIT_KEY))
        belief = np.ascontiguousarray(belief_t.cpu().numpy())
        prior = self._free_prior(tensordict, belief_t.shape)
        pose = tensordict.get(POSE_KEY).to("cpu", torch.float32)
        # padded float32 positions, as the env holds them (pose = padded - margin, exactly)
        pos = (pose[:, :2] + float(self.tables.margin)).numpy()
        turns = torch.round(pose[:, 2] / self.params.turn_rad).to(torch.int64)
        heading = (turns % self.params.num_headings).numpy()
        if COLLIDED_KEY in tensordict.keys():
            collided = tensordict.get(COLLIDED_KEY).reshape(-1).cpu().numpy().astype(bool)
        else:
            collided = np.zeros(num, dtype=bool)
        action = np.empty(num, dtype=np.int64)

        def step(rows: slice) -> None:
            """:func:`step_rows` of ``rows`` on this thread's scratch."""
            scratch, stamp = self._scratch.mine()
            stamp[0] = step_rows(
                belief[rows],
                prior[rows],
                pos[rows],
                heading[rows],
                collided[rows],
                RowState._make(x[rows] for x in state),
                RowMemo._make(x[rows] for x in memo),
                self.tables,
                self._config,
                scratch,
                stamp[0],
                action[rows],
            )

        over_rows(num, step)
        state.reset[:] = False
        tensordict.set("action", torch.from_numpy(action).to(device))
        return tensordict


class NearestFrontierPlanner(MotionFrontierPlanner):
    """Yamauchi's nearest frontier: the viewing pose that the fewest steps reach, over every
    frontier cluster (one A*).

    Args:
        params: as :class:`MotionFrontierPlanner`.
        settings: :class:`NearestFrontierSettings` (None: the defaults).
    """

    objective = NEAREST

    def __init__(self, params: SimParams, settings: NearestFrontierSettings | None = None) -> None:
        settings = NearestFrontierSettings() if settings is None else settings
        super().__init__(params, settings, settings.min_cluster_cells)


class InfoGainFrontierPlanner(NearestFrontierPlanner):
    """The reference paper's equation 1: the cluster maximising ``I(x) - lambda_ L(x)`` (module
    docstring), then the nearest of its viewing poses.

    Args:
        params: as :class:`MotionFrontierPlanner`.
        settings: :class:`InfoGainFrontierSettings` (None: the defaults).
    """

    objective = INFO_GAIN

    def __init__(self, params: SimParams, settings: InfoGainFrontierSettings | None = None) -> None:
        settings = InfoGainFrontierSettings() if settings is None else settings
        self.lambda_ = settings.lambda_
        super().__init__(params, settings)

    def _objective_weights(self) -> dict[str, float]:
        return {"lambda_": self.lambda_}


class GainRatePlanner(NearestFrontierPlanner):
    """The cluster maximising the expected new area per metre of path,
    ``I(x) / (L(x) + path_offset_m)`` (the gain front-loaded, for a fixed step budget), then
    the nearest of its viewing poses.

    Args:
        params: as :class:`MotionFrontierPlanner`.
        settings: :class:`GainRateSettings` (None: the defaults).
    """

    objective = GAIN_RATE

    def __init__(self, params: SimParams, settings: GainRateSettings | None = None) -> None:
        settings = GainRateSettings() if settings is None else settings
        self.path_offset_m = settings.path_offset_m
        super().__init__(params, settings)

    def _objective_weights(self) -> dict[str, float]:
        return {"path_offset_m": self.path_offset_m}


class ExploreLitePlanner(MotionFrontierPlanner):
    """ROS explore_lite's frontier cost: the cluster minimising
    ``potential_scale L(x) - gain_scale size(x)`` (module docstring), clusters shorter than
    ``min_frontier_size_m`` ignored, then the nearest of its viewing poses.

    Args:
        params: as :class:`MotionFrontierPlanner`.
        settings: :class:`ExploreLiteSettings` (None: the defaults).
    """

    objective = EXPLORE_LITE

    def __init__(self, params: SimParams, settings: ExploreLiteSettings | None = None) -> None:
        settings = ExploreLiteSettings() if settings is None else settings
        self.potential_scale = settings.potential_scale
        self.gain_scale = settings.gain_scale
        self.min_frontier_size_m = settings.min_frontier_size_m
        cells = max(1, math.ceil(settings.min_frontier_size_m * params.cells_per_m - 1e-9))
        super().__init__(params, settings, cells)

    def _objective_weights(self) -> dict[str, float]:
        return {"potential_scale": self.potential_scale, "gain_scale": self.gain_scale}
