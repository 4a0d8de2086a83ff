"""The goal driver's kernels (numba): candidate goals among the motion core's frontier
clusters, and one step of driving each row to the goal chosen for it.

A row's goal is one frontier cluster (as the planners of
:mod:`explore.baselines.motion_planners` label them: 8-connected, at least ``min_cells`` cells,
not blacklisted). :func:`candidate_rows` lists, for each row, the ``K`` clusters nearest to the
robot along its path and their features; :func:`drive_rows` searches a plan to the nearest
viewing pose of the chosen cluster (the planners' search, ``motion_rows._search``) and then
follows it with their commit stage (``motion_rows._commit``) until the goal ends. The map
layers, the blacklist and the plan live in the planners'
:class:`~explore.baselines.motion_rows.RowState`.
"""

import math
from typing import NamedTuple

import numba
import numpy as np

from explore.baselines.geodesic import FAR, SIDE, field_open, geodesic
from explore.baselines.motion_rows import (
    PlannerConfig,
    RowMemo,
    RowState,
    ThreadScratch,
    _commit,
    _expected_gain_m2,
    _mean_cluster_distance_m,
    _replan,
    _search,
    _update_row,
    adopt_plan,
    forgive,
    row_clusters,
)
from explore.baselines.motion_search import SearchTables
from explore.contract import TURN_LEFT

FEATURES = ("path_m", "gain_m2", "size_m", "spread_m", "forward_m", "left_m", "nearest_pose")
"""The features of a candidate goal, in order (:func:`candidate_rows`)."""
MAX_CANDIDATES = 127
"""Most candidates a row can list (their index is kept in an int8 map)."""


class GoalState(NamedTuple):
    """Each of ``B`` rows' candidates and goal (``K`` candidates at most, ``H x W`` maps).

    Attributes:
        candidate: ``[B, H, W]`` int8 the candidate index of each cell of the latest
            candidates' clusters, -1 elsewhere.
        cell: ``[B, K]`` int64 each candidate's cell nearest to the robot along its path (flat
            over ``H x W``), -1 past ``count``.
        count: ``[B]`` int64 candidates listed.
        goal: ``[B]`` int64 the chosen candidate (-1: none, the row turns in place).
        fresh: ``[B]`` bool a goal was chosen and has no plan yet.
        driving: ``[B]`` bool the row's goal has not ended.
        target: ``[B]`` int64 the unknown cell (flat) the latest goal's plan is to reveal (-1:
            none).
        planned: ``[B]`` bool candidate 0 is the cluster of the nearest viewing pose, and the
            row's plan (the planners' ``RowState``) goes there: choosing 0 follows it.
    """

    candidate: np.ndarray
    cell: np.ndarray
    count: np.ndarray
    goal: np.ndarray
    fresh: np.ndarray
    driving: np.ndarray
    target: np.ndarray
    planned: np.ndarray


def goal_state(num: int, height: int, width: int, max_candidates: int) -> GoalState:
    """A :class:`GoalState` of ``num`` rows with no candidates and no goal."""
    return GoalState(
        candidate=np.full((num, height, width), -1, dtype=np.int8),
        cell=np.full((num, max_candidates), -1, dtype=np.int64),
        count=np.zeros(num, dtype=np.int64),
        goal=np.full(num, -1, dtype=np.int64),
        fresh=np.zeros(num, dtype=bool),
        driving=np.zeros(num, dtype=bool),
        target=np.full(num, -1, dtype=np.int64),
        planned=np.zeros(num, dtype=bool),
    )


@numba.njit(cache=True, nogil=True)
def _frontier_clusters(
    b: int,
    belief: np.ndarray,
    state: RowState,
    memo: RowMemo,
    config: PlannerConfig,
    scratch: ThreadScratch,
    stamp: int,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Row ``b``'s frontier clusters (:func:`label_clusters`: ``cells``, ``starts``), the
    blacklist forgiven first when none is left and the known map has grown by
    ``forgive_cells`` since the last forgiveness (the planners' stage 4). Returns them and the
    next stamp."""
    cells, starts, stamp = row_clusters(b, state, config, scratch, stamp)
    if starts.shape[0] > 1 or not forgive(b, belief, state, config):
        return cells, starts, stamp
    memo.valid[b] = False
    cells, starts, stamp = row_clusters(b, state, config, scratch, stamp)
    return cells, starts, stamp


@numba.njit(cache=True, nogil=True)
def _nearest_cells(
    cells: np.ndarray, starts: np.ndarray, robot_dist: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each cluster's cell nearest to the robot (``robot_dist [H * W]`` int32) and its
    distance: ``[C]`` int64 (-1 where unreachable) and ``[C]`` int64 (:data:`FAR` there)."""
    count = starts.shape[0] - 1
    near = np.full(count, -1, dtype=np.int64)
    near_d = np.full(count, FAR, dtype=np.int64)
    for k in range(count):
        for i in range(starts[k], starts[k + 1]):
            if robot_dist[cells[i]] < near_d[k]:
                near[k], near_d[k] = cells[i], robot_dist[cells[i]]
    return near, near_d


@numba.njit(cache=True, nogil=True)
def _nearest_clusters(near_d: np.ndarray, most: int) -> np.ndarray:
    """Up to ``most`` reachable clusters in order of distance ``near_d [C]`` (ties: the
    earlier cluster first), ``[N]`` int64."""
    taken = near_d >= FAR
    order = np.empty(min(most, near_d.shape[0]), dtype=np.int64)
    count = 0
    while count < order.shape[0]:
        best, best_d = -1, FAR
        for k in range(near_d.shape[0]):
            if not taken[k] and near_d[k] < best_d:
                best, best_d = k, near_d[k]
        if best < 0:
            break
        taken[best] = True
        order[count] = best
        count += 1
    return order[:count]


@numba.njit(cache=True, nogil=True)
def _planned_candidate(candidate: np.ndarray, target_u: int, width: int) -> int:
    """The candidate whose cluster borders the unknown cell ``target_u`` (flat; the cell the
    nearest viewing pose reveals): the lowest index among the cells within 2 of it in
    ``candidate [H * W]`` int8; -1 when there is no target or no candidate there."""
    if target_u < 0:
        return -1
    height = candidate.shape[0] // width
    r0, c0 = target_u // width, target_u % width
    best = -1
    for r in range(max(r0 - 2, 0), min(r0 + 3, height)):
        for c in range(max(c0 - 2, 0), min(c0 + 3, width)):
            j = candidate[r * width + c]
            if j >= 0 and (best < 0 or j < best):
                best = j
    return best


@numba.njit(cache=True, nogil=True)
def _mark_candidates(candidate: np.ndarray, cells, starts, order) -> None:
    """Write candidate index ``j`` on the cells of cluster ``order[j]``, -1 elsewhere."""
    candidate[:] = -1
    for j in range(order.shape[0]):
        k = order[j]
        for i in range(starts[k], starts[k + 1]):
            candidate[cells[i]] = j


@numba.njit(cache=True, nogil=True)
def _list_candidates(
    b: int,
    belief: np.ndarray,
    prior: np.ndarray,
    pos: np.ndarray,
    angle: float,
    state: RowState,
    memo: RowMemo,
    goals: GoalState,
    config: PlannerConfig,
    scratch: ThreadScratch,
    stamp: int,
    features: np.ndarray,
    mask: np.ndarray,
) -> int:
    """Row ``b``'s candidates (:func:`candidate_rows`), its layers up to date and its plan the
    nearest viewing pose's."""
    width = belief.shape[1]
    cell_m = config.cell_m
    cells, starts, stamp = _frontier_clusters(b, belief, state, memo, config, scratch, stamp)
    row, col = pos[0] - config.margin, pos[1] - config.margin
    robot = np.array([int(math.floor(row)) * width + int(math.floor(col))], dtype=np.int64)
    robot_dist = geodesic(belief, state.fits[b], robot, True, -1, 0)
    near, near_d = _nearest_cells(cells, starts, robot_dist)
    order = _nearest_clusters(near_d, goals.cell.shape[1])
    candidate = goals.candidate[b].reshape(-1)
    _mark_candidates(candidate, cells, starts, order)
    planned = -1
    if state.plan_len[b] > 0:
        planned = _planned_candidate(candidate, state.target_u[b], width)
    if planned > 0:  # the nearest viewing pose's cluster goes first
        first = order[planned]
        order[1 : planned + 1] = order[:planned].copy()
        order[0] = first
        _mark_candidates(candidate, cells, starts, order)
    goals.planned[b] = planned >= 0
    goals.cell[b] = -1
    features[b] = 0.0
    mask[b] = False
    forward_r, forward_c = -math.sin(angle), math.cos(angle)
    for j in range(order.shape[0]):
        k = order[j]
        goals.cell[b, j] = near[k]
        d_row = near[k] // width + 0.5 - row
        d_col = near[k] % width + 0.5 - col
        features[b, j, 0] = near_d[k] / SIDE * cell_m
        features[b, j, 1] = _expected_gain_m2(belief, prior, near[k], config.range_cells, cell_m)
        features[b, j, 2] = (starts[k + 1] - starts[k]) * cell_m
        features[b, j, 3] = _mean_cluster_distance_m(
            belief, state.fits[b], cells, starts, k, cell_m
        )
        features[b, j, 4] = (d_row * forward_r + d_col * forward_c) * cell_m
        features[b, j, 5] = (-d_row * forward_c + d_col * forward_r) * cell_m
        features[b, j, 6] = 1.0 if j == 0 and planned >= 0 else 0.0
        mask[b, j] = True
    goals.count[b] = order.shape[0]
    return stamp


@numba.njit(cache=True, nogil=True)
def _list_planned(
    b: int, state: RowState, goals: GoalState, features: np.ndarray, mask: np.ndarray
) -> None:
    """Row ``b``'s one candidate when it follows the planner: the cluster of its plan (the
    nearest viewing pose's), flagged ``nearest_pose``, with no other feature; its cell is the
    unknown cell the plan reveals."""
    goals.planned[b] = True
    goals.cell[b] = -1
    goals.cell[b, 0] = state.target_u[b]
    goals.count[b] = 1
    features[b] = 0.0
    features[b, 0, 6] = 1.0
    mask[b] = False
    mask[b, 0] = True


@numba.njit(cache=True, nogil=True)
def candidate_rows(
    belief: np.ndarray,
    free_prior: np.ndarray,
    pos: np.ndarray,
    heading: np.ndarray,
    angle: np.ndarray,
    rows: np.ndarray,
    planner_only: np.ndarray,
    state: RowState,
    memo: RowMemo,
    goals: GoalState,
    tables: SearchTables,
    config: PlannerConfig,
    scratch: ThreadScratch,
    stamp: int,
    features: np.ndarray,
    mask: np.ndarray,
) -> int:
    """The candidate goals of each row of ``rows``: its frontier clusters that the robot can
    reach, the ``K`` nearest along its path, in that order, except that the cluster of the
    nearest viewing pose (the one ``nearest_frontier`` goes to: its search, with its memo, is
    made first and kept as the row's plan) comes first. Brings the rows' layers up to date,
    writes ``goals`` (their clusters, cells, counts and whether candidate 0 is planned),
    ``features [B, K, F]`` float32 (:data:`FEATURES`) and ``mask [B, K]`` bool (True where a
    candidate is listed) of ``rows``; returns the next search stamp.

    Features of a candidate (a cluster ``x``, its cell ``c`` nearest to the robot along the
    path): ``path_m`` the robot's path length ``L(x)`` to ``c``, m; ``gain_m2`` the expected
    new area ``I(x)`` within laser range of ``c`` (each unknown cell counted by its
    ``free_prior`` probability of free, or 1 when ``free_prior`` is ``[B, 0, 0]``), m^2;
    ``size_m`` the cluster's cells x cell size, m; ``spread_m`` its mean geodesic distance to
    the other clusters, m; ``forward_m``, ``left_m`` the offset from the robot to ``c`` in the
    robot's frame (ahead, to its left), m; ``nearest_pose`` 1 for the cluster of the nearest
    viewing pose, else 0.

    A row flagged in ``planner_only`` ``[B]`` bool that has a plan lists only its plan's
    cluster (:func:`_list_planned`): the same moves for candidate 0, at the cost of the
    planner's search alone.

    Args:
        belief: ``[B, H, W]`` uint8; pos: ``[B, 2]`` float32 padded positions; heading: ``[B]``
            int64 heading indices and ``angle [B]`` float64 the same in rad; rows: ``[R]``
            int64 distinct rows.
    """
    margin = config.margin
    width = belief.shape[2]
    for b in rows:
        cr = np.int64(np.floor(pos[b, 0])) - margin
        cc = np.int64(np.floor(pos[b, 1])) - margin
        _update_row(b, belief[b], cr, cc, state, memo, tables.disc_half_width, config.window)
        state.reset[b] = False
        robot = np.array([cr * width + cc], dtype=np.int64)
        _, stamp = _replan(
            b,
            belief[b],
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
        if planner_only[b] and state.plan_len[b] > 0:
            _list_planned(b, state, goals, features, mask)
            continue
        stamp = _list_candidates(
            b,
            belief[b],
            free_prior[b],
            pos[b],
            angle[b],
            state,
            memo,
            goals,
            config,
            scratch,
            stamp,
            features,
            mask,
        )
    return stamp


@numba.njit(cache=True, nogil=True)
def _start_goal(
    b: int,
    belief: np.ndarray,
    pos: np.ndarray,
    heading: int,
    state: RowState,
    memo: RowMemo,
    goals: GoalState,
    tables: SearchTables,
    config: PlannerConfig,
    scratch: ThreadScratch,
    stamp: int,
) -> tuple[int, int]:
    """A plan for row ``b`` to the nearest viewing pose of its chosen cluster (the planners'
    search; for candidate 0 when it is planned, the plan already made). Returns ``(the plan's
    first action, or -1 when there is no goal or no plan, the next stamp)``; a cluster with no
    plan is blacklisted."""
    if goals.goal[b] == 0 and goals.planned[b]:
        goals.target[b] = state.target_u[b]
        return state.plan[b, 0], stamp
    goals.target[b] = -1
    state.plan_len[b] = 0
    state.plan_pos[b] = 0
    state.target_u[b] = -1
    state.timer[b] = 0
    if goals.goal[b] < 0:
        return -1, stamp
    sources = np.nonzero(goals.candidate[b].reshape(-1) == goals.goal[b])[0]
    width = belief.shape[1]
    robot = (np.int64(np.floor(pos[0])) - config.margin) * width
    robot += np.int64(np.floor(pos[1])) - config.margin
    slack = int((config.search.offset + 2 * config.search.reach) * SIDE)
    field_open(sources, False, robot, slack, scratch.field)
    actions, positions, headings, u, stamp = _search(
        b, belief, pos, heading, sources, False, state, memo, tables, config, scratch, stamp
    )
    if not adopt_plan(b, sources, actions, positions, headings, u, state):
        memo.valid[b] = False
        return -1, stamp
    goals.target[b] = u
    return actions[0], stamp


@numba.njit(cache=True, nogil=True)
def drive_rows(
    belief: np.ndarray,
    pos: np.ndarray,
    heading: np.ndarray,
    collided: np.ndarray,
    rows: np.ndarray,
    state: RowState,
    memo: RowMemo,
    goals: GoalState,
    tables: SearchTables,
    config: PlannerConfig,
    scratch: ThreadScratch,
    stamp: int,
    action: np.ndarray,
) -> int:
    """One step towards each goal of ``rows``: writes ``action [B]`` int64 of ``rows`` (-1 where
    the goal ended before this step) and ends goals in ``goals.driving``; returns the next
    search stamp.

    A freshly chosen goal gets a plan (:func:`_start_goal`) and its first action; with no goal
    or no plan the row turns in place for this one step and its goal ends. Afterwards the plan
    is followed while it holds (the planners' commit stage): the goal ends when its target cell
    is revealed, the plan is used up or timed out (then blacklisted), blocked by the known map,
    or the robot collided or is not where the plan expects it.

    Args:
        belief: ``[B, H, W]`` uint8; pos: ``[B, 2]`` float32 padded positions; heading: ``[B]``
            int64 indices; collided: ``[B]`` bool the last forward move collided; rows: ``[R]``
            int64 distinct rows whose goal has not ended.
    """
    margin = config.margin
    for b in rows:
        row_belief = belief[b]
        cr = np.int64(np.floor(pos[b, 0])) - margin
        cc = np.int64(np.floor(pos[b, 1])) - margin
        _update_row(b, row_belief, cr, cc, state, memo, tables.disc_half_width, config.window)
        if collided[b]:
            state.plan_len[b] = 0
        if goals.fresh[b]:
            goals.fresh[b] = False
            act, stamp = _start_goal(
                b,
                row_belief,
                pos[b],
                heading[b],
                state,
                memo,
                goals,
                tables,
                config,
                scratch,
                stamp,
            )
            state.no_goal[b] = act < 0
            if act < 0:
                act = TURN_LEFT
                goals.driving[b] = False
        else:
            act = _commit(b, row_belief, pos[b], heading[b], state, memo, tables, config)
            if act < 0:
                goals.driving[b] = False
        action[b] = act
    return stamp


@numba.njit(cache=True, nogil=True)
def gains_at(
    belief: np.ndarray,
    free_prior: np.ndarray,
    cells: np.ndarray,
    range_cells: float,
    cell_m: float,
    gains: np.ndarray,
) -> None:
    """The expected new area within ``range_cells`` of each cell of ``cells [B, K]`` int64
    (flat; -1 for none): ``gains [B, K]`` float32, m^2, each unknown cell of ``belief
    [B, H, W]`` counted by its ``free_prior [B, H, W]`` float32 probability of free (as the
    ``gain_m2`` feature counts it); 0 where there is no cell."""
    for b in range(cells.shape[0]):
        for j in range(cells.shape[1]):
            cell = cells[b, j]
            gains[b, j] = 0.0
            if cell >= 0:
                gains[b, j] = _expected_gain_m2(belief[b], free_prior[b], cell, range_cells, cell_m)
