"""One step of the planners over real moves for every row, compiled with numba.

:func:`step_rows` runs, one row after another and without the GIL, the step of
:mod:`explore.baselines.motion_planners` (its module docstring numbers the stages): bring the
row's map layers up to date, follow the plan while it holds (commit), else re-plan with the
search of :mod:`explore.baselines.motion_search`. Its arrays come in named tuples: the rows'
state (:class:`RowState`), their memo of the last search (:class:`RowMemo`), the calling
thread's scratch (:class:`ThreadScratch`) and the planner's constants (:class:`PlannerConfig`).
"""

import math
import threading
from typing import NamedTuple

import numba
import numpy as np

from explore.baselines.geodesic import (
    FAR,
    FIELD_META,
    SIDE,
    GeodesicField,
    field_bound,
    field_open,
    field_restore,
    field_save,
    field_scratch,
    geodesic,
)
from explore.baselines.map_layers import (
    forward_ok,
    frontier_box,
    label_clusters,
    refresh_layers,
    update_layers,
)
from explore.baselines.motion_search import (
    SearchConfig,
    SearchScratch,
    SearchTables,
    pose_search,
    search_scratch,
)
from explore.contract import FORWARD, FREE, TURN_LEFT, UNKNOWN

NEAREST = 0
"""Objective: the nearest viewing pose over every cluster (Yamauchi)."""
INFO_GAIN = 1
"""Objective: the cluster maximising ``I(x) - lambda_ L(x)`` (the reference paper's eq. 1)."""
EXPLORE_LITE = 2
"""Objective: the cluster minimising ``potential_scale L(x) - gain_scale size(x)``."""
DISTANCE_ADVANTAGE = 3
"""Objective: the cluster maximising ``advantage_weight D(x) - L(x) + gain_weight I(x)``,
``D(x)`` the mean geodesic distance from the cluster to the other clusters (the distance
advantage)."""

GAIN_RATE = 4
"""Objective: the cluster maximising ``I(x) / (L(x) + path_offset_m)``, the expected new area
per metre of path."""

MAX_PLAN = 1024
"""Longest plan a row keeps, actions."""
_MEMO_SOURCES = 4096  # target cells a row's memo holds at most
_MEMO_CELLS = 16384  # geodesic field cells a row's memo holds at most
_MEMO_CASTS = 64  # laser casts (cast_view) a row's memo holds at most

OBJECTIVE_WEIGHTS = (
    "lambda_",
    "potential_scale",
    "gain_scale",
    "advantage_weight",
    "gain_weight",
    "path_offset_m",
)
"""The weights of the objectives in :class:`PlannerConfig` (0 where an objective has none)."""

# what _targets found
_FOUND = 0  # target cells, their field opened
_FORGIVEN = 1  # no cluster, the blacklist forgiven: look again
_NONE_LEFT = 2  # no cluster at all
_UNREACHABLE = 3  # the objective's choice cannot be reached (its cells blacklisted)


class PlannerConfig(NamedTuple):
    """A planner's constants, from its settings and the simulator parameters.

    Attributes:
        objective: :data:`NEAREST`, :data:`INFO_GAIN`, :data:`EXPLORE_LITE`,
            :data:`DISTANCE_ADVANTAGE` or :data:`GAIN_RATE`.
        cell_m: cell size, m.
        range_cells: laser range, cells.
        lambda_, potential_scale, gain_scale, advantage_weight, gain_weight, path_offset_m:
            the objective's weights (:data:`OBJECTIVE_WEIGHTS`).
        search: the bounds of each :func:`~explore.baselines.motion_search.pose_search`.
        margin: the env's occupied margin, cells (padded position = pose + margin).
        window: half side of the box around the robot whose layers a step may change, cells.
        min_cells: smallest frontier cluster, cells.
        max_tries: searches per row and step.
        timeout: progress timeout, steps past the plan's length.
        forgive_cells: known cells the map must have grown by before a forgiveness.
        min_gain: unknown cells a viewing pose should reveal.
        min_expected_m2: clusters whose expected new area is under this are left out of the
            choice (unless every cluster is), m^2.
    """

    objective: int
    cell_m: float
    range_cells: float
    lambda_: float
    potential_scale: float
    gain_scale: float
    advantage_weight: float
    gain_weight: float
    path_offset_m: float
    search: SearchConfig
    margin: int
    window: int
    min_cells: int
    max_tries: int
    timeout: int
    forgive_cells: int
    min_gain: int
    min_expected_m2: float


class RowState(NamedTuple):
    """The state of each of ``B`` rows on ``H x W`` maps, read and written by :func:`step_rows`.

    Attributes:
        reset: ``[B]`` bool rows to start afresh at the next step (cleared by the caller).
        seen: ``[B, H, W]`` uint8 the belief the layers were computed from.
        fits: ``[B, H, W]`` bool where the robot disc fits on known free cells.
        frontier: ``[B, H, W]`` bool frontier cells.
        box: ``[B, 4]`` int64 bounds of each row's frontier cells (rows, then cols, half-open).
        blacklist: ``[B, H, W]`` bool cells given up.
        plan: ``[B, MAX_PLAN]`` int8 planned actions.
        plan_position: ``[B, MAX_PLAN, 2]`` float32 padded position before each action.
        plan_heading: ``[B, MAX_PLAN]`` int64 heading index before each action.
        plan_len: ``[B]`` int64 actions in the plan (0: none).
        plan_pos: ``[B]`` int64 the next action's place in the plan.
        target_u: ``[B]`` int64 the flat unknown cell the plan is to reveal (-1: none).
        timer: ``[B]`` int64 steps since the plan was made.
        no_goal: ``[B]`` bool the row has no frontier left it can reach and see.
        known_at_forgive: ``[B]`` int64 known cells at the last forgiveness.
    """

    reset: np.ndarray
    seen: np.ndarray
    fits: np.ndarray
    frontier: np.ndarray
    box: np.ndarray
    blacklist: np.ndarray
    plan: np.ndarray
    plan_position: np.ndarray
    plan_heading: np.ndarray
    plan_len: np.ndarray
    plan_pos: np.ndarray
    target_u: np.ndarray
    timer: np.ndarray
    no_goal: np.ndarray
    known_at_forgive: np.ndarray


def row_state(num: int, height: int, width: int) -> RowState:
    """A :class:`RowState` of ``num`` rows that all start afresh at the next step."""
    return RowState(
        reset=np.ones(num, dtype=bool),
        seen=np.zeros((num, height, width), dtype=np.uint8),
        fits=np.zeros((num, height, width), dtype=bool),
        frontier=np.zeros((num, height, width), dtype=bool),
        box=np.zeros((num, 4), dtype=np.int64),
        blacklist=np.zeros((num, height, width), dtype=bool),
        plan=np.zeros((num, MAX_PLAN), dtype=np.int8),
        plan_position=np.zeros((num, MAX_PLAN, 2), dtype=np.float32),
        plan_heading=np.zeros((num, MAX_PLAN), dtype=np.int64),
        plan_len=np.zeros(num, dtype=np.int64),
        plan_pos=np.zeros(num, dtype=np.int64),
        target_u=np.full(num, -1, dtype=np.int64),
        timer=np.zeros(num, dtype=np.int64),
        no_goal=np.zeros(num, dtype=bool),
        known_at_forgive=np.full(num, -1, dtype=np.int64),
    )


class RowMemo(NamedTuple):
    """Each row's memo of its last search (``NEAREST`` only): where ``valid``, neither the
    layers nor the blacklist changed since, so its target cells are still those, and so are
    the geodesic field of them that the search grew and the laser casts it made; the next
    search starts from them instead of labelling clusters, growing the field and casting again.

    Attributes:
        valid: ``[B]`` bool.
        sources: ``[B, S]`` int64 target cells, ``count`` ``[B]`` int64 of them.
        cells, dist, meta: the saved field (:func:`~explore.baselines.geodesic.field_save`):
            ``[B, C]`` int32 reached cells and distances, ``[B, FIELD_META]`` int64.
        casts: ``[B]`` int64 laser casts saved: cell ``[B, M]``, mask ``[B, M]``, unknown cells
            and counts ``[B, M, K]`` (all int64).
    """

    valid: np.ndarray
    sources: np.ndarray
    count: np.ndarray
    cells: np.ndarray
    dist: np.ndarray
    meta: np.ndarray
    casts: np.ndarray
    cast_cell: np.ndarray
    cast_mask: np.ndarray
    cast_u: np.ndarray
    cast_count: np.ndarray


def row_memo(num: int, num_headings: int) -> RowMemo:
    """An empty (invalid) :class:`RowMemo` of ``num`` rows."""
    return RowMemo(
        valid=np.zeros(num, dtype=bool),
        sources=np.zeros((num, _MEMO_SOURCES), dtype=np.int64),
        count=np.zeros(num, dtype=np.int64),
        cells=np.zeros((num, _MEMO_CELLS), dtype=np.int32),
        dist=np.zeros((num, _MEMO_CELLS), dtype=np.int32),
        meta=np.zeros((num, FIELD_META), dtype=np.int64),
        casts=np.zeros(num, dtype=np.int64),
        cast_cell=np.zeros((num, _MEMO_CASTS), dtype=np.int64),
        cast_mask=np.zeros((num, _MEMO_CASTS), dtype=np.int64),
        cast_u=np.zeros((num, _MEMO_CASTS, num_headings), dtype=np.int64),
        cast_count=np.zeros((num, _MEMO_CASTS, num_headings), dtype=np.int64),
    )


class ThreadScratch(NamedTuple):
    """One stepping thread's scratch, shared by the rows it steps.

    Attributes:
        search: the A*'s (:func:`~explore.baselines.motion_search.search_scratch`).
        field: the geodesic field of the targets.
        label_seen: ``[H * W]`` int32, label_buffer ``[H * W]`` int64: of
            :func:`~explore.baselines.map_layers.label_clusters`.
        target: ``[H, W]`` bool target cells of the search, all False between searches.
    """

    search: SearchScratch
    field: GeodesicField
    label_seen: np.ndarray
    label_buffer: np.ndarray
    target: np.ndarray


def thread_scratch(
    height: int, width: int, num_headings: int, max_expansions: int
) -> ThreadScratch:
    """An empty :class:`ThreadScratch` for ``height x width`` maps."""
    cells = height * width
    return ThreadScratch(
        search=search_scratch(cells, num_headings, max_expansions),
        field=field_scratch(cells),
        label_seen=np.zeros(cells, dtype=np.int32),
        label_buffer=np.empty(cells, dtype=np.int64),
        target=np.zeros((height, width), dtype=bool),
    )


class ScratchByThread:
    """Each calling thread's :class:`ThreadScratch` for ``height x width`` maps and its next
    search stamp, made on the thread's first :meth:`mine` (rows stepped by several threads
    each search on their own buffers)."""

    def __init__(self, height: int, width: int, num_headings: int, max_expansions: int) -> None:
        self.shape = (height, width, num_headings, max_expansions)
        self._by_thread: dict[int, tuple[ThreadScratch, list[int]]] = {}

    def mine(self) -> tuple[ThreadScratch, list[int]]:
        """The calling thread's scratch and next stamp (a one-element list to update)."""
        ident = threading.get_ident()
        if ident not in self._by_thread:
            self._by_thread[ident] = (thread_scratch(*self.shape), [0])
        return self._by_thread[ident]


# ---------------------------------------------------------------------- kernels


@numba.njit(cache=True, nogil=True)
def _mean_cluster_distance_m(
    belief: np.ndarray,
    fits: np.ndarray,
    cells: np.ndarray,
    starts: np.ndarray,
    k: int,
    cell_m: float,
) -> float:
    """Mean over the other clusters reachable from cluster ``k`` of the geodesic distance (over
    known free cells, whether the robot fits or not) from ``k``'s cells to the nearest cell of
    each, m (clusters as :func:`label_clusters` gives them:
    ``cells [N]`` int64 flat, cluster ``j`` is ``cells[starts[j]:starts[j + 1]]``); 0 when no
    other cluster is reachable."""
    dist = geodesic(belief, fits, cells[starts[k] : starts[k + 1]], False, -1, 0)
    total, count = 0.0, 0
    for j in range(starts.shape[0] - 1):
        if j == k:
            continue
        nearest = FAR
        for i in range(starts[j], starts[j + 1]):
            nearest = min(nearest, dist[cells[i]])
        if nearest < FAR:
            total += nearest / SIDE * cell_m
            count += 1
    return total / count if count > 0 else 0.0


@numba.njit(cache=True, nogil=True)
def _expected_gain_m2(
    belief: np.ndarray, prior: np.ndarray, cell: int, range_cells: float, cell_m: float
) -> float:
    """``I(x)``: the expected free area among the unknown cells within ``range_cells`` of the
    flat cell ``cell``, m^2; each unknown cell counts its ``prior [H, W]`` probability of free,
    or 1 when ``prior`` is empty (``[0, 0]``: every unknown cell may be free)."""
    height, width = belief.shape
    reach = int(math.floor(range_cells))
    r0, c0 = cell // width, cell % width
    weighted = prior.shape[0] > 0
    total = 0.0
    for r in range(max(r0 - reach, 0), min(r0 + reach + 1, height)):
        for c in range(max(c0 - reach, 0), min(c0 + reach + 1, width)):
            if (r - r0) ** 2 + (c - c0) ** 2 <= range_cells**2 and belief[r, c] == UNKNOWN:
                total += prior[r, c] if weighted else 1.0
    return total * cell_m * cell_m


@numba.njit(cache=True, nogil=True)
def _clusters_worth_a_visit(
    belief: np.ndarray,
    prior: np.ndarray,
    cells: np.ndarray,
    starts: np.ndarray,
    config: PlannerConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The clusters (``cells``, ``starts`` as :func:`label_clusters` gives them) whose expected
    new area within laser range of their middle cell (:func:`_expected_gain_m2`) is at least
    ``config.min_expected_m2``; all of them when none is."""
    num = starts.shape[0] - 1
    keep = np.zeros(num, dtype=np.bool_)
    for k in range(num):
        middle = cells[(starts[k] + starts[k + 1]) // 2]
        gain_m2 = _expected_gain_m2(belief, prior, middle, config.range_cells, config.cell_m)
        keep[k] = gain_m2 >= config.min_expected_m2
    if not keep.any():
        return cells, starts
    out_cells = np.empty_like(cells)
    out_starts = np.zeros(int(keep.sum()) + 1, dtype=starts.dtype)
    n, j = 0, 0
    for k in range(num):
        if keep[k]:
            size = starts[k + 1] - starts[k]
            out_cells[n : n + size] = cells[starts[k] : starts[k + 1]]
            n += size
            j += 1
            out_starts[j] = n
    return out_cells[:n], out_starts


@numba.njit(cache=True, nogil=True)
def _choose(
    belief: np.ndarray,
    prior: np.ndarray,
    fits: np.ndarray,
    cells: np.ndarray,
    starts: np.ndarray,
    robot_dist: np.ndarray,
    config: PlannerConfig,
) -> int:
    """The cluster the objective prefers among those reachable (``robot_dist`` ``[H * W]``
    int32, :func:`geodesic` from the robot; ``fits [H, W]`` bool where the robot disc fits;
    ``prior`` as :func:`_expected_gain_m2`); -1: none."""
    cell_m, range_cells = config.cell_m, config.range_cells
    best, best_score = -1, -np.inf
    for k in range(starts.shape[0] - 1):
        near, near_d = -1, FAR
        for i in range(starts[k], starts[k + 1]):
            if robot_dist[cells[i]] < near_d:
                near, near_d = cells[i], robot_dist[cells[i]]
        if near < 0:
            continue
        length_m = near_d / SIDE * cell_m
        if config.objective == INFO_GAIN:
            gain_m2 = _expected_gain_m2(belief, prior, near, range_cells, cell_m)
            score = gain_m2 - config.lambda_ * length_m  # the reference paper's eq. 1
        elif config.objective == GAIN_RATE:
            gain_m2 = _expected_gain_m2(belief, prior, near, range_cells, cell_m)
            score = gain_m2 / (length_m + config.path_offset_m)
        elif config.objective == EXPLORE_LITE:
            size_m = (starts[k + 1] - starts[k]) * cell_m
            score = -(config.potential_scale * length_m - config.gain_scale * size_m)
        elif config.objective == DISTANCE_ADVANTAGE:
            spread_m = _mean_cluster_distance_m(belief, fits, cells, starts, k, cell_m)
            score = config.advantage_weight * spread_m - length_m
            if config.gain_weight > 0:
                gain_m2 = _expected_gain_m2(belief, prior, near, range_cells, cell_m)
                score += config.gain_weight * gain_m2
        else:
            score = -length_m
        if score > best_score:
            best, best_score = k, score
    return best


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


@numba.njit(cache=True, nogil=True)
def _update_row(
    b: int,
    belief: np.ndarray,
    cr: int,
    cc: int,
    state: RowState,
    memo: RowMemo,
    half_width: np.ndarray,
    window: int,
) -> None:
    """Stage 1 for row ``b`` (robot in map cell ``(cr, cc)``, ``belief [H, W]``): start it
    afresh, or bring its layers up to date within ``window`` cells of the robot and widen its
    frontier box to them."""
    height, width = belief.shape
    if state.reset[b]:
        update_layers(belief, state.fits[b], state.frontier[b], half_width, 0, height, 0, width)
        state.seen[b] = belief
        memo.valid[b] = False
        frontier_box(state.frontier[b], state.box[b])
        state.blacklist[b] = False
        state.plan_len[b] = 0
        state.target_u[b] = -1
        state.no_goal[b] = False
        state.known_at_forgive[b] = 0
        return
    r0, r1, c0, c1 = cr - window, cr + window + 1, cc - window, cc + window + 1
    if refresh_layers(
        belief, state.seen[b], state.fits[b], state.frontier[b], half_width, r0, r1, c0, c1
    ):
        memo.valid[b] = False
    box = state.box[b]
    box[0], box[1] = min(box[0], r0), max(box[1], r1)
    box[2], box[3] = min(box[2], c0), max(box[3], c1)


@numba.njit(cache=True, nogil=True)
def _commit(
    b: int,
    belief: np.ndarray,
    pos: np.ndarray,
    heading: int,
    state: RowState,
    memo: RowMemo,
    tables: SearchTables,
    config: PlannerConfig,
) -> int:
    """Stage 2 for row ``b`` at padded position ``pos`` ``[2]`` float32 and ``heading``: the
    plan's action if the plan still holds (then its step is taken), else -1 (re-plan); a target
    still unknown once its plan is used up or timed out is blacklisted."""
    # the plan step whose pose the robot is in: the next one, or the last one again when asked
    # twice about one state (a planner hint after a partial reset)
    step = -1
    plan_pos, plan_len = state.plan_pos[b], state.plan_len[b]
    for i in (plan_pos, plan_pos - 1):
        if 0 <= i < plan_len and state.plan_heading[b, i] == heading:
            if state.plan_position[b, i, 0] == pos[0] and state.plan_position[b, i, 1] == pos[1]:
                step = i
                break
    target_u = state.target_u[b]
    if target_u < 0 or belief.reshape(-1)[target_u] != UNKNOWN:
        return -1  # revealed: a new plan
    arrived = step < 0 and plan_pos == plan_len > 0
    if arrived or state.timer[b] > plan_len + config.timeout:  # blacklist: progress timeout
        _blacklist_around(state.blacklist[b], belief, target_u)
        memo.valid[b] = False
        return -1
    if step < 0:
        return -1
    act = state.plan[b, step]
    if act == FORWARD and not forward_ok(
        state.fits[b], pos[0], pos[1], heading, tables.substeps, config.margin
    ):
        return -1
    state.timer[b] += step == plan_pos
    state.plan_pos[b] = step + 1
    return act


@numba.njit(cache=True, nogil=True)
def row_clusters(
    b: int, state: RowState, config: PlannerConfig, scratch: ThreadScratch, stamp: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """Row ``b``'s frontier clusters of at least ``min_cells`` cells, not blacklisted
    (:func:`label_clusters`: ``cells``, ``starts``), and the next stamp."""
    stamp += 1
    cells, starts = label_clusters(
        state.frontier[b],
        state.blacklist[b],
        config.min_cells,
        state.box[b],
        scratch.label_seen,
        stamp,
        scratch.label_buffer,
    )
    return cells, starts, stamp


@numba.njit(cache=True, nogil=True)
def forgive(b: int, belief: np.ndarray, state: RowState, config: PlannerConfig) -> bool:
    """Stage 4's forgiveness for row ``b`` with no cluster left: clear its blacklist when it
    has one and the known map has grown by ``forgive_cells`` since the last forgiveness (so
    never twice on the same map). Returns whether it did."""
    blacklist = state.blacklist[b]
    if not blacklist.any():
        return False
    known = 0
    for value in belief.reshape(-1):
        known += value != UNKNOWN
    if known < state.known_at_forgive[b] + config.forgive_cells:
        return False
    blacklist[:] = False
    state.known_at_forgive[b] = known
    return True


@numba.njit(cache=True, nogil=True)
def _uses_memo(config: PlannerConfig) -> bool:
    """Whether a row's search may be kept for the next (:data:`NEAREST` over every cluster:
    its targets depend on the layers alone)."""
    return config.objective == NEAREST and config.min_expected_m2 == 0


@numba.njit(cache=True, nogil=True)
def _targets(
    b: int,
    belief: np.ndarray,
    prior: np.ndarray,
    robot: np.ndarray,
    state: RowState,
    memo: RowMemo,
    config: PlannerConfig,
    scratch: ThreadScratch,
    stamp: int,
) -> tuple[int, np.ndarray, int]:
    """Stage 3's choice for row ``b``: the target cells of the next search, with their
    geodesic field opened in ``scratch.field`` (from the memo when it is valid). Returns
    ``(what was found: _FOUND, _FORGIVEN, _NONE_LEFT or _UNREACHABLE; [S] int64 sorted target
    cells; the next stamp)``."""
    nothing = np.empty(0, dtype=np.int64)
    if _uses_memo(config) and memo.valid[b]:
        sources = memo.sources[b, : memo.count[b]].copy()
        field_restore(robot[0], memo.cells[b], memo.dist[b], memo.meta[b], scratch.field)
        return _FOUND, sources, stamp
    blacklist = state.blacklist[b]
    cells, starts, stamp = row_clusters(b, state, config, scratch, stamp)
    if starts.shape[0] == 1:  # no cluster
        if forgive(b, belief, state, config):
            memo.valid[b] = False
            return _FORGIVEN, nothing, stamp
        return _NONE_LEFT, nothing, stamp
    if config.min_expected_m2 > 0:
        cells, starts = _clusters_worth_a_visit(belief, prior, cells, starts, config)
    if config.objective == NEAREST:
        sources = np.sort(cells)
    else:
        robot_dist = geodesic(belief, state.fits[b], robot, True, -1, 0)
        chosen = _choose(belief, prior, state.fits[b], cells, starts, robot_dist, config)
        if chosen < 0:  # none reachable at all
            for i in range(cells.shape[0]):
                blacklist.reshape(-1)[cells[i]] = True
            return _UNREACHABLE, nothing, stamp
        sources = np.sort(cells[starts[chosen] : starts[chosen + 1]])
    search = config.search
    slack = int((search.offset + 2 * search.reach) * SIDE)
    field_open(sources, False, robot[0], slack, scratch.field)
    return _FOUND, sources, stamp


@numba.njit(cache=True, nogil=True)
def _search(
    b: int,
    belief: np.ndarray,
    pos: np.ndarray,
    heading: int,
    sources: np.ndarray,
    use_memo: bool,
    state: RowState,
    memo: RowMemo,
    tables: SearchTables,
    config: PlannerConfig,
    scratch: ThreadScratch,
    stamp: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """The search of stage 3 for row ``b`` to a viewing pose of ``sources`` (their field open
    in ``scratch.field``): one revealing ``min_gain`` cells, else any (the casts of the memo
    reused when ``use_memo``). Returns :func:`pose_search`'s results and the next stamp."""
    target = scratch.target.reshape(-1)
    for i in range(sources.shape[0]):
        target[sources[i]] = True
    field_bound(belief, state.fits[b], scratch.field)
    search = scratch.search
    gain = config.min_gain
    while True:  # a pose revealing min_gain cells, else any viewing pose
        stamp += 1
        for k in range(memo.casts[b] if use_memo else 0):
            cell = memo.cast_cell[b, k]
            search.cast_stamp[cell] = stamp
            search.cast_mask[cell] = memo.cast_mask[b, k]
            search.cast_u[cell] = memo.cast_u[b, k]
            search.cast_count[cell] = memo.cast_count[b, k]
        actions, positions, headings, u = pose_search(
            belief,
            state.fits[b],
            scratch.target,
            scratch.field,
            pos[0],
            pos[1],
            heading,
            tables,
            config.search,
            gain,
            search,
            stamp,
        )
        if actions.shape[0] > 0 or gain <= 1:
            break
        gain = 1
    for i in range(sources.shape[0]):
        target[sources[i]] = False
    return actions, positions, headings, u, stamp


@numba.njit(cache=True, nogil=True)
def _remember(
    b: int, sources: np.ndarray, memo: RowMemo, scratch: ThreadScratch, stamp: int
) -> None:
    """Save row ``b``'s search (``NEAREST``): its target cells, its field and the casts of the
    search ``stamp``, when they fit the memo."""
    if sources.shape[0] > memo.sources.shape[1]:
        return
    memo.sources[b, : sources.shape[0]] = sources
    memo.count[b] = sources.shape[0]
    field = scratch.field
    memo.valid[b] = field_save(field, memo.cells[b], memo.dist[b], memo.meta[b])
    search = scratch.search
    casts = 0
    for i in range(field.meta[2]):  # the search casts only on cells the field reached
        cell = field.touched[i]
        if search.cast_stamp[cell] == stamp and casts < memo.cast_cell.shape[1]:
            memo.cast_cell[b, casts] = cell
            memo.cast_mask[b, casts] = search.cast_mask[cell]
            memo.cast_u[b, casts] = search.cast_u[cell]
            memo.cast_count[b, casts] = search.cast_count[cell]
            casts += 1
    memo.casts[b] = casts


@numba.njit(cache=True, nogil=True)
def adopt_plan(
    b: int,
    sources: np.ndarray,
    actions: np.ndarray,
    positions: np.ndarray,
    headings: np.ndarray,
    u: int,
    state: RowState,
) -> bool:
    """Make a search's result row ``b``'s plan (to reveal flat cell ``u``); a search that found
    nothing, or a plan longer than :data:`MAX_PLAN`, blacklists its target cells ``sources``
    instead. Returns whether the plan was adopted."""
    count = actions.shape[0]
    if count == 0 or count > state.plan.shape[1]:
        for i in range(sources.shape[0]):
            state.blacklist[b].reshape(-1)[sources[i]] = True
        return False
    state.plan[b, :count] = actions
    state.plan_position[b, :count] = positions
    state.plan_heading[b, :count] = headings
    state.plan_len[b] = count
    state.plan_pos[b] = 1
    state.timer[b] = 1
    state.target_u[b] = u
    return True


@numba.njit(cache=True, nogil=True)
def _replan(
    b: int,
    belief: np.ndarray,
    prior: np.ndarray,
    pos: np.ndarray,
    heading: int,
    robot: np.ndarray,
    state: RowState,
    memo: RowMemo,
    tables: SearchTables,
    config: PlannerConfig,
    scratch: ThreadScratch,
    stamp: int,
) -> tuple[int, int]:
    """Stages 3 and 4 for row ``b`` (robot in flat map cell ``robot [1]``): up to
    ``max_tries`` choices and searches; the first search that finds a viewing pose becomes the
    plan. Returns ``(the action, the next stamp)``: the plan's first, or ``TURN_LEFT``."""
    state.plan_len[b] = 0
    state.plan_pos[b] = 0
    state.target_u[b] = -1
    state.timer[b] = 0
    act = TURN_LEFT
    tries = 0
    while tries < config.max_tries:
        use_memo = _uses_memo(config) and memo.valid[b]
        found, sources, stamp = _targets(
            b, belief, prior, robot, state, memo, config, scratch, stamp
        )
        if found == _FORGIVEN:
            continue
        if found == _NONE_LEFT:
            break
        tries += 1
        if found == _UNREACHABLE:
            continue
        actions, positions, headings, u, stamp = _search(
            b, belief, pos, heading, sources, use_memo, state, memo, tables, config, scratch, stamp
        )
        if _uses_memo(config):
            _remember(b, sources, memo, scratch, stamp)
        if not adopt_plan(b, sources, actions, positions, headings, u, state):
            memo.valid[b] = False
            continue
        act = actions[0]
        break
    state.no_goal[b] = state.plan_len[b] == 0
    return act, stamp


@numba.njit(cache=True, nogil=True)
def step_rows(
    belief: np.ndarray,
    free_prior: np.ndarray,
    pos: np.ndarray,
    heading: np.ndarray,
    collided: np.ndarray,
    state: RowState,
    memo: RowMemo,
    tables: SearchTables,
    config: PlannerConfig,
    scratch: ThreadScratch,
    stamp: int,
    action: np.ndarray,
) -> int:
    """One policy step for every row (:mod:`explore.baselines.motion_planners`); writes
    ``action [B]`` int64 and the rows' ``state`` and ``memo`` in place, returns the next search
    stamp.

    Args:
        belief: ``[B, H, W]`` uint8 the rows' beliefs.
        free_prior: ``[B, H, W]`` float32 each cell's probability of free, that the gain term
            ``I(x)`` counts over unknown cells, or ``[B, 0, 0]``: every unknown cell counts 1.
        pos: ``[B, 2]`` float32 padded positions (pose + margin, as the env holds them).
        heading: ``[B]`` int64 heading indices.
        collided: ``[B]`` bool the last forward move collided (the plan is dropped).
        scratch: the calling thread's; ``stamp``: its next search stamp.

    A plan is followed only while the robot is in the pose the plan expects (padded float32
    position and heading, bit for bit): a robot that does something else (a policy that only
    reads the planner's hint) gets a new plan.
    """
    width = belief.shape[2]
    margin = config.margin
    for b in range(belief.shape[0]):
        row_belief = belief[b]
        cr = np.int64(np.floor(pos[b, 0])) - margin
        cc = np.int64(np.floor(pos[b, 1])) - margin
        _update_row(b, row_belief, cr, cc, state, memo, tables.disc_half_width, config.window)
        if collided[b]:
            state.plan_len[b] = 0
        act = _commit(b, row_belief, pos[b], heading[b], state, memo, tables, config)
        if act >= 0:
            action[b] = act
            continue
        robot = np.array([cr * width + cc], dtype=np.int64)
        action[b], stamp = _replan(
            b,
            row_belief,
            free_prior[b],
            pos[b],
            heading[b],
            robot,
            state,
            memo,
            tables,
            config,
            scratch,
            stamp,
        )
    return stamp
