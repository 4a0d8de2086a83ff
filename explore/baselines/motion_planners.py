"""Frontier exploration planned over the robot's real moves, to poses that see the frontier.

One planning core (:mod:`explore.sim.motion_search`), three objectives, each a TorchRL policy:

* :class:`NearestFrontierPlanner` -- Yamauchi (1997): the nearest frontier, in steps: one A*
  whose goals are the viewing poses of every frontier cluster;
* :class:`InfoGainFrontierPlanner` -- the reference paper's equation 1: the cluster with the largest
  ``I(x) - lambda_ L(x)``;
* :class:`ExploreLitePlanner` -- ROS explore_lite's cost: the cluster with the smallest
  ``potential_scale L(x) - gain_scale size(x)``, clusters under ``min_frontier_size_m`` ignored.

``L(x)`` is the robot's path length to cluster ``x`` in metres (a chamfer geodesic over known
free cells, that may end in a gap too narrow for the robot but not pass one), ``I(x)`` the
unknown area in m^2 within laser range of the cluster cell nearest to the robot along that path,
``size(x)`` the cluster's length in metres (cells x cell size).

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
   (:func:`explore.sim.motion_search.pose_search`). A choice with no reachable viewing pose is
   **blacklisted** (its cells) and the next one is tried, up to ``max_tries`` per step; so is a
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
import threading
from dataclasses import dataclass

import numba
import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from explore.baselines.settings_checks import check_at_least
from explore.contract import (
    BELIEF_KEY,
    COLLIDED_KEY,
    FORWARD,
    FREE,
    IS_INIT_KEY,
    POSE_KEY,
    TURN_LEFT,
    UNKNOWN,
)
from explore.sim.kernels import over_rows
from explore.sim.motion_search import (
    FAR,
    SIDE,
    field_bound,
    field_open,
    field_restore,
    field_save,
    field_scratch,
    forward_ok,
    frontier_box,
    geodesic,
    heuristic_offset,
    label_clusters,
    pose_search,
    refresh_layers,
    search_scratch,
    search_tables,
    step_reach,
    update_layers,
)
from explore.sim.params import SimParams

NEAREST = 0
INFO_GAIN = 1
EXPLORE_LITE = 2

_MAX_PLAN = 1024
_MEMO_SOURCES = 4096  # target cells a row's memo holds at most
_MEMO_CELLS = 16384  # geodesic field cells a row's memo holds at most
_MEMO_CASTS = 64  # laser casts (cast_view) a row's memo holds at most


#: the per-row state that ``_step_rows`` reads and writes after ``reset`` and ``collided``, in
#: its argument order
_ROW_STATE = (
    "seen",
    "fits",
    "frontier",
    "box",
    "blacklist",
    "plan",
    "plan_position",
    "plan_heading",
    "plan_len",
    "plan_pos",
    "target_u",
    "timer",
    "no_goal",
    "known_at_forgive",
)
#: its search scratch, one set per thread (shared by the rows a thread steps)
_SCRATCH = (
    "scratch_g",
    "scratch_stamp",
    "scratch_parent",
    "scratch_pos",
    "cast_stamp",
    "cast_mask",
    "cast_u",
    "cast_count",
    "search_heap",
    "label_seen",
    "label_buffer",
    "target",
    "field_dist",
    "field_buckets",
    "field_touched",
    "field_meta",
)
#: and its per-row memo of the last search
_MEMO_STATE = (
    "memo_valid",
    "memo_sources",
    "memo_count",
    "memo_cells",
    "memo_dist",
    "memo_meta",
    "memo_casts",
    "memo_cast_cell",
    "memo_cast_mask",
    "memo_cast_u",
    "memo_cast_count",
)


@numba.njit(cache=True, nogil=True)
def _choose(
    objective: int,
    belief: np.ndarray,
    cells: np.ndarray,
    starts: np.ndarray,
    robot_dist: np.ndarray,
    tried: np.ndarray,
    cell_m: float,
    range_cells: float,
    lambda_: float,
    potential_scale: float,
    gain_scale: float,
) -> int:
    """The cluster the objective prefers among those reachable (``robot_dist`` ``[H * W]``
    int32, :func:`geodesic` from the robot) and not ``tried`` ``[C]`` bool; -1: none."""
    height, width = belief.shape
    reach = int(math.floor(range_cells))
    best, best_score = -1, -np.inf
    for k in range(starts.shape[0] - 1):
        if tried[k]:
            continue
        near, near_d = -1, FAR
        for i in range(starts[k], starts[k + 1]):
            if robot_dist[cells[i]] < near_d:
                near, near_d = cells[i], robot_dist[cells[i]]
        if near < 0:
            continue
        length_m = near_d / SIDE * cell_m
        if objective == INFO_GAIN:
            r0, c0 = near // width, near % width
            unknown = 0
            for r in range(max(r0 - reach, 0), min(r0 + reach + 1, height)):
                for c in range(max(c0 - reach, 0), min(c0 + reach + 1, width)):
                    if (r - r0) ** 2 + (c - c0) ** 2 <= range_cells**2 and belief[r, c] == UNKNOWN:
                        unknown += 1
            score = unknown * cell_m * cell_m - lambda_ * length_m  # the reference paper's eq. 1
        elif objective == EXPLORE_LITE:
            size_m = (starts[k + 1] - starts[k]) * cell_m
            score = -(potential_scale * length_m - gain_scale * size_m)
        else:
            score = -length_m
        if score > best_score:
            best, best_score = k, score
    return best


@numba.njit(cache=True, nogil=True)
def _step_rows(
    belief: np.ndarray,
    pos: np.ndarray,
    heading: np.ndarray,
    reset: np.ndarray,
    collided: np.ndarray,
    seen: np.ndarray,
    fits: np.ndarray,
    frontier: np.ndarray,
    box: np.ndarray,
    blacklist: np.ndarray,
    plan: np.ndarray,
    plan_position: np.ndarray,
    plan_heading: np.ndarray,
    plan_len: np.ndarray,
    plan_pos: np.ndarray,
    target_u: np.ndarray,
    timer: np.ndarray,
    no_goal: np.ndarray,
    known_at_forgive: np.ndarray,
    objective: int,
    config: np.ndarray,
    int_config: np.ndarray,
    substeps: np.ndarray,
    disc_half_width: np.ndarray,
    node_dr: np.ndarray,
    node_dc: np.ndarray,
    node_parent: np.ndarray,
    node_sector: np.ndarray,
    node_dist2: np.ndarray,
    node_skip: np.ndarray,
    node_rank: np.ndarray,
    node_reach2: np.ndarray,
    view_mask: np.ndarray,
    scratch_g: np.ndarray,
    scratch_stamp: np.ndarray,
    scratch_parent: np.ndarray,
    scratch_pos: np.ndarray,
    cast_stamp: np.ndarray,
    cast_mask: np.ndarray,
    cast_u: np.ndarray,
    cast_count: np.ndarray,
    search_heap: np.ndarray,
    label_seen: np.ndarray,
    label_buffer: np.ndarray,
    target: np.ndarray,
    field_dist: np.ndarray,
    field_buckets: np.ndarray,
    field_touched: np.ndarray,
    field_meta: np.ndarray,
    memo_valid: np.ndarray,
    memo_sources: np.ndarray,
    memo_count: np.ndarray,
    memo_cells: np.ndarray,
    memo_dist: np.ndarray,
    memo_meta: np.ndarray,
    memo_casts: np.ndarray,
    memo_cast_cell: np.ndarray,
    memo_cast_mask: np.ndarray,
    memo_cast_u: np.ndarray,
    memo_cast_count: np.ndarray,
    stamp: int,
    action: np.ndarray,
) -> int:
    """One policy step for every row (module docstring); writes ``action [B]`` int64 and the
    row state in place, returns the next search stamp. ``seen [B, H, W]`` uint8 is the belief
    the layers were computed from (:func:`~explore.sim.motion_search.refresh_layers`);
    ``box [B, 4]`` int64 bounds each row's frontier cells
    (:func:`~explore.sim.motion_search.label_clusters`); ``target [H, W]`` bool is all False
    between calls; the arguments from ``scratch_g`` to ``field_meta`` are
    scratch. ``memo_*`` (``NEAREST`` only): where ``memo_valid [B]``, neither the layers nor
    the blacklist changed since the row's last search, so its target cells (``memo_sources
    [B, S]``, ``memo_count [B]``) are still those, and so is the geodesic field of them that
    the search grew (:func:`~explore.sim.motion_search.field_save`), and so are the laser casts
    it made (``memo_casts [B]`` of them: cell ``[B, M]``, mask ``[B, M]``, unknown cells and
    counts ``[B, M, K]``); the next search starts from them instead of labelling clusters,
    growing the field and casting there again. A plan is followed only while the robot
    is in the pose the plan expects (padded float32 position and heading, bit for bit): a robot
    that does something else (a policy that only reads the planner's hint) gets a new plan.

    ``config`` float64: cell size m, laser range cells, view range^2 cells^2, heuristic offset
    and reach (cells), lambda_, potential_scale, gain_scale; ``int_config`` int64: margin,
    layer window radius, min cluster cells, max expansions, max tries, timeout steps, forgive
    cells, min gain cells.
    """
    num, height, width = belief.shape
    cell_m, range_cells, view_range2, offset, reach = (
        config[0],
        config[1],
        config[2],
        config[3],
        config[4],
    )
    lambda_, potential_scale, gain_scale = config[5], config[6], config[7]
    margin, window, min_cells = int_config[0], int_config[1], int_config[2]
    max_expansions, max_tries, timeout = int_config[3], int_config[4], int_config[5]
    forgive_cells, min_gain = int_config[6], int_config[7]
    for b in range(num):
        row_belief = belief[b]
        cr = np.int64(np.floor(pos[b, 0])) - margin
        cc = np.int64(np.floor(pos[b, 1])) - margin
        if reset[b]:
            update_layers(row_belief, fits[b], frontier[b], disc_half_width, 0, height, 0, width)
            seen[b] = row_belief
            memo_valid[b] = False
            frontier_box(frontier[b], box[b])
            blacklist[b] = False
            plan_len[b] = 0
            target_u[b] = -1
            no_goal[b] = False
            known_at_forgive[b] = 0
        elif refresh_layers(
            row_belief,
            seen[b],
            fits[b],
            frontier[b],
            disc_half_width,
            cr - window,
            cr + window + 1,
            cc - window,
            cc + window + 1,
        ):
            memo_valid[b] = False
        if not reset[b]:
            box[b, 0], box[b, 1] = min(box[b, 0], cr - window), max(box[b, 1], cr + window + 1)
            box[b, 2], box[b, 3] = min(box[b, 2], cc - window), max(box[b, 3], cc + window + 1)
        if collided[b]:
            plan_len[b] = 0
        # 2. commit. The plan step whose pose the robot is in: the next one, or the last one
        # again when asked twice about one state (a planner hint after a partial reset).
        step = -1
        for i in (plan_pos[b], plan_pos[b] - 1):
            if 0 <= i < plan_len[b] and plan_heading[b, i] == heading[b]:
                if plan_position[b, i, 0] == pos[b, 0] and plan_position[b, i, 1] == pos[b, 1]:
                    step = i
                    break
        if target_u[b] >= 0 and row_belief.reshape(-1)[target_u[b]] == UNKNOWN:
            arrived = step < 0 and plan_pos[b] == plan_len[b] > 0
            if arrived or timer[b] > plan_len[b] + timeout:  # blacklist: progress timeout
                _blacklist_around(blacklist[b], row_belief, target_u[b])
                memo_valid[b] = False
                step = -1
        else:
            step = -1  # revealed: a new plan
        if step >= 0:
            act = plan[b, step]
            if act != FORWARD or forward_ok(
                fits[b], pos[b, 0], pos[b, 1], heading[b], substeps, margin
            ):
                action[b] = act
                timer[b] += step == plan_pos[b]
                plan_pos[b] = step + 1
                continue
        # 3. re-plan
        plan_len[b] = 0
        plan_pos[b] = 0
        target_u[b] = -1
        timer[b] = 0
        action[b] = TURN_LEFT
        robot = np.array([cr * width + cc], dtype=np.int64)
        slack = int((offset + 2 * reach) * SIDE)
        tries = 0
        while tries < max_tries:
            memo = objective == NEAREST and memo_valid[b]
            if memo:
                sources = memo_sources[b, : memo_count[b]].copy()
                field_restore(
                    robot[0],
                    memo_cells[b],
                    memo_dist[b],
                    memo_meta[b],
                    field_dist,
                    field_buckets,
                    field_touched,
                    field_meta,
                )
            else:
                stamp += 1
                cells, starts = label_clusters(
                    frontier[b], blacklist[b], min_cells, box[b], label_seen, stamp, label_buffer
                )
                num_clusters = starts.shape[0] - 1
                if num_clusters == 0:
                    known = 0
                    for value in row_belief.reshape(-1):
                        known += value != UNKNOWN
                    if blacklist[b].any() and known >= known_at_forgive[b] + forgive_cells:
                        blacklist[b] = False  # 4. forgive once per map
                        known_at_forgive[b] = known
                        memo_valid[b] = False
                        continue
                    break
                if objective == NEAREST:
                    sources = np.sort(cells)
                else:
                    robot_dist = geodesic(row_belief, fits[b], robot, True, -1, 0)
                    tried = np.zeros(num_clusters, dtype=np.bool_)
                    chosen = _choose(
                        objective,
                        row_belief,
                        cells,
                        starts,
                        robot_dist,
                        tried,
                        cell_m,
                        range_cells,
                        lambda_,
                        potential_scale,
                        gain_scale,
                    )
                    if chosen < 0:  # none reachable at all
                        for i in range(cells.shape[0]):
                            blacklist[b].reshape(-1)[cells[i]] = True
                        tries += 1
                        continue
                    sources = np.sort(cells[starts[chosen] : starts[chosen + 1]])
                field_open(
                    sources,
                    False,
                    robot[0],
                    slack,
                    field_dist,
                    field_buckets,
                    field_touched,
                    field_meta,
                )
            for i in range(sources.shape[0]):
                target.reshape(-1)[sources[i]] = True
            field_bound(row_belief, fits[b], field_dist, field_buckets, field_touched, field_meta)
            gain = min_gain
            while True:  # a pose revealing min_gain cells, else any viewing pose
                stamp += 1
                for k in range(memo_casts[b] if memo else 0):
                    cell = memo_cast_cell[b, k]
                    cast_stamp[cell] = stamp
                    cast_mask[cell] = memo_cast_mask[b, k]
                    cast_u[cell] = memo_cast_u[b, k]
                    cast_count[cell] = memo_cast_count[b, k]
                actions, positions, headings, u = pose_search(
                    row_belief,
                    fits[b],
                    target,
                    field_dist,
                    field_buckets,
                    field_touched,
                    field_meta,
                    pos[b, 0],
                    pos[b, 1],
                    heading[b],
                    substeps,
                    margin,
                    node_dr,
                    node_dc,
                    node_parent,
                    node_sector,
                    node_dist2,
                    node_skip,
                    node_rank,
                    node_reach2,
                    view_mask,
                    view_range2,
                    gain,
                    offset,
                    reach,
                    max_expansions,
                    scratch_g,
                    scratch_stamp,
                    scratch_parent,
                    scratch_pos,
                    cast_stamp,
                    cast_mask,
                    cast_u,
                    cast_count,
                    search_heap,
                    stamp,
                )
                if actions.shape[0] > 0 or gain <= 1:
                    break
                gain = 1
            for i in range(sources.shape[0]):
                target.reshape(-1)[sources[i]] = False
            if objective == NEAREST and sources.shape[0] <= memo_sources.shape[1]:
                memo_sources[b, : sources.shape[0]] = sources
                memo_count[b] = sources.shape[0]
                memo_valid[b] = field_save(
                    field_dist, field_touched, field_meta, memo_cells[b], memo_dist[b], memo_meta[b]
                )
                casts = 0
                for i in range(field_meta[2]):  # the search casts only on cells the field reached
                    cell = field_touched[i]
                    if cast_stamp[cell] == stamp and casts < memo_cast_cell.shape[1]:
                        memo_cast_cell[b, casts] = cell
                        memo_cast_mask[b, casts] = cast_mask[cell]
                        memo_cast_u[b, casts] = cast_u[cell]
                        memo_cast_count[b, casts] = cast_count[cell]
                        casts += 1
                memo_casts[b] = casts
            tries += 1
            if actions.shape[0] == 0 or actions.shape[0] > plan.shape[1]:
                for i in range(sources.shape[0]):
                    blacklist[b].reshape(-1)[sources[i]] = True
                memo_valid[b] = False
                continue
            count = actions.shape[0]
            plan[b, :count] = actions
            plan_position[b, :count] = positions
            plan_heading[b, :count] = headings
            plan_len[b] = count
            plan_pos[b] = 1
            timer[b] = 1
            target_u[b] = u
            action[b] = actions[0]
            break
        no_goal[b] = plan_len[b] == 0
    return stamp


@numba.njit(cache=True, nogil=True)
def _blacklist_around(blacklist: np.ndarray, belief: np.ndarray, cell: int) -> None:
    """Blacklist the free cells within 2 cells of flat ``cell``: the frontier cells next to an
    unknown cell a plan did not reveal."""
    height, width = belief.shape
    r0, c0 = cell // width, cell % width
    for r in range(max(r0 - 2, 0), min(r0 + 3, height)):
        for c in range(max(c0 - 2, 0), min(c0 + 3, width)):
            if belief[r, c] == FREE:
                blacklist[r, c] = True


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
class NearestFrontierSettings(MotionPlannerSettings):
    """Settings of :class:`NearestFrontierPlanner`."""

    min_cluster_cells: int = 8
    """smallest frontier cluster worth a visit, cells"""

    def __post_init__(self) -> None:
        super().__post_init__()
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


class MotionFrontierPlanner(TensorDictModuleBase):
    """Frontier exploration planned over the robot's real moves (module docstring); subclasses
    fix the objective and the smallest cluster.

    Args:
        params: the env's simulator parameters (motion, robot, laser, cell size, margin).
        settings: the subclass's settings (a :class:`MotionPlannerSettings`).
        min_cluster_cells: smallest frontier cluster worth a visit, cells.

    Raises:
        ValueError: ``settings.view_margin_m`` is not less than the laser range.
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
        view_margin_m = settings.view_margin_m
        max_expansions, max_tries = settings.max_expansions, settings.max_tries
        timeout_steps, forgive_m2 = settings.timeout_steps, settings.forgive_m2
        min_gain_cells = settings.min_gain_cells
        self.settings = settings
        self.in_keys = [BELIEF_KEY, POSE_KEY, COLLIDED_KEY]
        self.out_keys = ["action"]
        self.params = params
        self.min_cluster_cells = min_cluster_cells
        self.view_margin_m = view_margin_m
        self.tables = search_tables(params)
        view_range = params.laser_range_cells - view_margin_m * params.cells_per_m
        self._config = np.array(
            [
                params.cell_size_m,
                params.laser_range_cells,
                view_range**2,
                heuristic_offset(view_range),
                step_reach(params),
                *self._objective_config(),
            ]
        )
        window = math.ceil(params.laser_range_cells) + math.ceil(params.robot_radius_cells) + 3
        self._int_config = np.array(
            [
                self.tables.margin,
                window,
                min_cluster_cells,
                max_expansions,
                max_tries,
                timeout_steps,
                math.ceil(forgive_m2 / params.cell_area_m2),
                min_gain_cells,
            ],
            dtype=np.int64,
        )
        self._state: dict[str, np.ndarray] | None = None
        # each stepping thread's search scratch (over_rows), by thread id: the arrays of
        # _SCRATCH and the next search stamp
        self._scratch: dict[int, tuple[dict[str, np.ndarray], list[int]]] = {}

    def _objective_config(self) -> tuple[float, float, float]:
        """``(lambda_, potential_scale, gain_scale)`` of the objective."""
        return 0.0, 0.0, 0.0

    @property
    def no_goal(self) -> torch.Tensor:
        """``[B]`` bool: the row has no frontier left that it can reach and see (it turns in
        place); all False before the first step."""
        if self._state is None:
            return torch.zeros(0, dtype=torch.bool)
        return torch.from_numpy(self._state["no_goal"].copy())

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Forget the plans, blacklists and map layers of the rows flagged by ``mask`` ``[B]``
        bool (all rows if None)."""
        if self._state is None:
            return
        if mask is None:
            self._state["reset"][:] = True
        else:
            self._state["reset"] |= mask.reshape(-1).cpu().numpy().astype(bool)

    def _ensure_state(self, num: int, height: int, width: int) -> None:
        state = self._state
        if state is not None and state["fits"].shape == (num, height, width):
            return
        cells = height * width
        states = cells * self.tables.num_headings
        if states >= 1 << 23:
            raise ValueError(f"maps of {height}x{width} cells are too large for the planner")
        self._state = {
            "reset": np.ones(num, dtype=bool),
            "seen": np.zeros((num, height, width), dtype=np.uint8),
            "fits": np.zeros((num, height, width), dtype=bool),
            "frontier": np.zeros((num, height, width), dtype=bool),
            "box": np.zeros((num, 4), dtype=np.int64),
            "blacklist": np.zeros((num, height, width), dtype=bool),
            "plan": np.zeros((num, _MAX_PLAN), dtype=np.int8),
            "plan_position": np.zeros((num, _MAX_PLAN, 2), dtype=np.float32),
            "plan_heading": np.zeros((num, _MAX_PLAN), dtype=np.int64),
            "plan_len": np.zeros(num, dtype=np.int64),
            "plan_pos": np.zeros(num, dtype=np.int64),
            "target_u": np.full(num, -1, dtype=np.int64),
            "timer": np.zeros(num, dtype=np.int64),
            "no_goal": np.zeros(num, dtype=bool),
            "known_at_forgive": np.full(num, -1, dtype=np.int64),
        }
        self._state.update(
            memo_valid=np.zeros(num, dtype=bool),
            memo_sources=np.zeros((num, _MEMO_SOURCES), dtype=np.int64),
            memo_count=np.zeros(num, dtype=np.int64),
            memo_cells=np.zeros((num, _MEMO_CELLS), dtype=np.int32),
            memo_dist=np.zeros((num, _MEMO_CELLS), dtype=np.int32),
            memo_meta=np.zeros((num, field_scratch(1)[3].shape[0]), dtype=np.int64),
            memo_casts=np.zeros(num, dtype=np.int64),
            memo_cast_cell=np.zeros((num, _MEMO_CASTS), dtype=np.int64),
            memo_cast_mask=np.zeros((num, _MEMO_CASTS), dtype=np.int64),
            memo_cast_u=np.zeros((num, _MEMO_CASTS, self.tables.num_headings), dtype=np.int64),
            memo_cast_count=np.zeros((num, _MEMO_CASTS, self.tables.num_headings), dtype=np.int64),
        )
        self._scratch = {}

    def _thread_scratch(self, height: int, width: int) -> tuple[dict[str, np.ndarray], list[int]]:
        """The calling thread's search scratch for ``height x width`` maps, made on its first
        call since the state was made, and its next search stamp (a one-element list)."""
        ident = threading.get_ident()
        if ident not in self._scratch:
            cells = height * width
            scratch = search_scratch(cells, self.tables.num_headings, int(self._int_config[3]))
            scratch |= {
                "label_seen": np.zeros(cells, dtype=np.int32),
                "label_buffer": np.empty(cells, dtype=np.int64),
                "target": np.zeros((height, width), dtype=bool),
            }
            fields = ("field_dist", "field_buckets", "field_touched", "field_meta")
            scratch.update(zip(fields, field_scratch(cells), strict=True))
            self._scratch[ident] = (scratch, [0])
        return self._scratch[ident]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        belief_t = tensordict.get(BELIEF_KEY)
        device = belief_t.device
        num, height, width = belief_t.shape
        self._ensure_state(num, height, width)
        state = self._state
        if IS_INIT_KEY in tensordict.keys():
            self.reset(tensordict.get(IS_INIT_KEY))
        belief = np.ascontiguousarray(belief_t.cpu().numpy())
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
        tables = self.tables
        per_row = (belief, pos, heading, state["reset"], collided)
        per_row += tuple(state[key] for key in _ROW_STATE)
        settings = (
            self.objective,
            self._config,
            self._int_config,
            tables.substeps,
            tables.disc_half_width,
            tables.node_dr,
            tables.node_dc,
            tables.node_parent,
            tables.node_sector,
            tables.node_dist2,
            tables.node_skip,
            tables.node_rank,
            tables.node_reach2,
            tables.view_mask,
        )
        memo = tuple(state[key] for key in _MEMO_STATE)

        def step(rows: slice) -> None:
            """``_step_rows`` of ``rows`` on this thread's scratch."""
            scratch, stamp = self._thread_scratch(height, width)
            stamp[0] = _step_rows(
                *(x[rows] for x in per_row),
                *settings,
                *(scratch[key] for key in _SCRATCH),
                *(x[rows] for x in memo),
                stamp[0],
                action[rows],
            )

        over_rows(num, step)
        state["reset"][:] = False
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

    def _objective_config(self) -> tuple[float, float, float]:
        return self.lambda_, 0.0, 0.0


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

    def _objective_config(self) -> tuple[float, float, float]:
        return 0.0, self.potential_scale, self.gain_scale
