"""The planning core over the robot's real moves: A* against brute force, viewing poses against
the env's own laser."""

import numpy as np
import torch
from tensordict import TensorDict

from explore.baselines.geodesic import (
    FAR,
    SIDE,
    field_bound,
    field_open,
    field_scratch,
    field_value,
    geodesic,
)
from explore.baselines.map_layers import forward_ok, frontier_box, label_clusters, update_layers
from explore.baselines.motion_search import (
    SearchConfig,
    cast_view,
    heuristic_offset,
    pose_search,
    search_scratch,
    search_tables,
    step_reach,
)
from explore.contract import FORWARD, FREE, OCCUPIED, TURN_LEFT, TURN_RIGHT, UNKNOWN
from explore.envs import GridExplorerEnv
from explore.maps import MapSet, generate_floor_plan
from explore.sim.frontier import frontier_mask
from explore.sim.geometry import disc_offsets
from explore.sim.params import SimParams

PARAMS = SimParams(coverage_threshold=None)
TABLES = search_tables(PARAMS)
VIEW_RANGE = PARAMS.laser_range_cells - 8.0
VIEW_RANGE2 = VIEW_RANGE**2


def layers(belief: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    fits = np.zeros(belief.shape, dtype=bool)
    frontier = np.zeros(belief.shape, dtype=bool)
    update_layers(
        belief, fits, frontier, TABLES.disc_half_width, 0, belief.shape[0], 0, belief.shape[1]
    )
    return fits, frontier


def search(belief, target, start, heading, stamp=1, work=None):
    """pose_search as the planners call it; ``start`` is the canvas position ``(row, col)``."""
    fits, _ = layers(belief)
    work = work or search_scratch(belief.size, TABLES.num_headings, 200_000)
    offset, reach = heuristic_offset(VIEW_RANGE), step_reach(PARAMS)
    width = belief.shape[1]
    robot = int(np.floor(start[0])) * width + int(np.floor(start[1]))
    slack = int((offset + 2 * reach) * SIDE)
    sources = np.flatnonzero(target)
    field = field_scratch(belief.size)
    field_open(sources, False, robot, slack, field)
    field_bound(belief, fits, field)
    padded = np.float32(start[0]) + TABLES.margin, np.float32(start[1]) + TABLES.margin
    config = SearchConfig(VIEW_RANGE2, offset, reach, 200_000)
    return pose_search(
        belief,
        fits,
        target,
        field,
        np.float32(padded[0]),
        np.float32(padded[1]),
        heading,
        TABLES,
        config,
        1,
        work,
        stamp,
    )


def cast_from(belief, target, r, c):
    """:func:`cast_view` from map cell ``(r, c)``: the seeing sectors' bit mask, and per sector
    the first unknown cell it reveals and how many (``[headings]`` int64 each)."""
    u = np.zeros(TABLES.num_headings, dtype=np.int64)
    count = np.zeros(TABLES.num_headings, dtype=np.int64)
    mask = cast_view(belief, target, r, c, TABLES, VIEW_RANGE2, u, count)
    return mask, u, count


def sees(belief, target, padded_r, padded_c, heading, work) -> bool:
    r = int(np.floor(padded_r)) - TABLES.margin
    c = int(np.floor(padded_c)) - TABLES.margin
    mask, _, _ = cast_from(belief, target, r, c)
    return bool(mask & TABLES.view_mask[heading])


def cast_in_laser_order(belief, target, r, c):
    """:func:`cast_view` by its definition, walking every trie node in the laser's order."""
    height, width = belief.shape
    passes, mask = {}, 0
    u, count = np.zeros(TABLES.num_headings, dtype=np.int64), np.zeros(TABLES.num_headings, int)
    for n in np.argsort(TABLES.node_rank):
        parent = TABLES.node_parent[n]
        passes[n] = False
        if parent >= 0 and not passes[parent]:
            continue
        rr, cc = r + TABLES.node_dr[n], c + TABLES.node_dc[n]
        if not (0 <= rr < height and 0 <= cc < width):
            continue
        seen_from = r + TABLES.node_dr[parent], c + TABLES.node_dc[parent]
        if belief[rr, cc] == UNKNOWN and parent >= 0 and TABLES.node_dist2[n] <= VIEW_RANGE2:
            if target[seen_from]:
                sector = TABLES.node_sector[n]
                if not (mask >> sector) & 1:
                    mask |= 1 << sector
                    u[sector] = rr * width + cc
                count[sector] += 1
        passes[n] = belief[rr, cc] == FREE
    return mask, u, count


def test_cast_view_walks_the_trie_depth_first_as_the_laser_order_defines_it():
    rng = np.random.default_rng(3)
    belief = rng.choice([UNKNOWN, FREE, FREE, FREE, FREE, OCCUPIED], size=(70, 80)).astype(np.uint8)
    belief[20:50, 25:55] = FREE
    belief[30:34, 20:60] = UNKNOWN
    _, frontier = layers(belief)
    seeing = 0
    for r, c in [(25, 40), (40, 30), (45, 50), (5, 5), (35, 75)]:
        mask, u, count = cast_from(belief, frontier, r, c)
        expected_mask, expected_u, expected_count = cast_in_laser_order(belief, frontier, r, c)
        assert mask == expected_mask
        sectors = [s for s in range(TABLES.num_headings) if (mask >> s) & 1]
        assert u[sectors].tolist() == expected_u[sectors].tolist()
        assert count.tolist() == expected_count.tolist()
        seeing += len(sectors)
    assert seeing > 10


def brute_force_steps(belief, target, start, heading, max_depth=40) -> int | None:
    """Fewest steps to a viewing pose: breadth-first over exact float32 poses, nothing merged."""
    fits, _ = layers(belief)
    work = search_scratch(belief.size, TABLES.num_headings, 200_000)
    last = TABLES.substeps.shape[1] - 1
    frontier = {
        (np.float32(start[0] + TABLES.margin), np.float32(start[1] + TABLES.margin), heading)
    }
    seen = set(frontier)
    for depth in range(max_depth + 1):
        if any(sees(belief, target, r, c, h, work) for r, c, h in frontier):
            return depth
        nxt = set()
        for r, c, h in frontier:
            moves = [(r, c, (h + 1) % 12), (r, c, (h - 1) % 12)]
            if forward_ok(fits, r, c, h, TABLES.substeps, TABLES.margin):
                moves.append(
                    (
                        np.float32(r + TABLES.substeps[h, last, 0]),
                        np.float32(c + TABLES.substeps[h, last, 1]),
                        h,
                    )
                )
            nxt.update(m for m in moves if m not in seen)
        seen |= nxt
        frontier = nxt
        if not frontier:
            return None
    return None


def random_room(rng: np.random.Generator, size: int = 56) -> np.ndarray:
    """A known room with a few random wall blocks and an unknown patch (the frontier)."""
    belief = np.full((size, size), FREE, dtype=np.uint8)
    belief[[0, -1], :] = OCCUPIED
    belief[:, [0, -1]] = OCCUPIED
    for _ in range(rng.integers(2, 5)):
        r, c = rng.integers(4, size - 10, 2)
        belief[r : r + rng.integers(2, 10), c : c + rng.integers(2, 10)] = OCCUPIED
    r, c = rng.integers(4, size - 14, 2)
    belief[r : r + 10, c : c + 10] = UNKNOWN
    return belief


def random_start(rng, belief):
    fits, _ = layers(belief)
    cells = np.argwhere(fits)
    r, c = cells[rng.integers(len(cells))]
    return (r + 0.5, c + 0.5), int(rng.integers(12))


def test_pose_search_finds_as_few_steps_as_brute_force_over_real_moves():
    rng = np.random.default_rng(0)
    compared = 0
    for _ in range(12):
        belief = random_room(rng)
        _, frontier = layers(belief)
        start, heading = random_start(rng, belief)
        actions, _, _, u = search(belief, frontier, start, heading)
        expected = brute_force_steps(belief, frontier, start, heading)
        if expected is None:
            assert len(actions) == 0 and u == -1
            continue
        compared += 1
        assert len(actions) == expected
    assert compared >= 8


def replay(env: GridExplorerEnv, actions) -> TensorDict:
    td = None
    for a in actions:
        td = env.step(TensorDict({"action": torch.tensor([int(a)])}, batch_size=[1]))["next"]
        assert not bool(td["collided"].any())
    return td


def test_a_viewing_pose_reveals_its_frontier_with_the_env_laser():
    """Property over random houses and poses: the planned moves never collide, and the laser at
    the end of the plan reveals the unknown cell the plan was made to see."""
    checked = 0
    for seed in range(6):
        grid = generate_floor_plan(seed, 16.0, side_m=(6.0, 9.0), num_rooms=(2, 4))
        maps = MapSet.from_grids([grid], [f"p{seed}"], 1 / 16, 0.2)
        env = GridExplorerEnv(maps, batch_size=1, params=PARAMS, seed=seed)
        td = env.reset()
        rng = np.random.default_rng(seed)
        for _ in range(rng.integers(0, 4)):  # a few random turns first
            td = replay(env, [TURN_LEFT if rng.random() < 0.5 else TURN_RIGHT])
        belief = td["belief"][0].numpy()
        pose = td["pose"][0]
        heading = int(torch.round(pose[2] / PARAMS.turn_rad)) % 12
        frontier = frontier_mask(td["belief"])[0].numpy()
        actions, _, _, u = search(belief, frontier, (float(pose[0]), float(pose[1])), heading)
        if len(actions) == 0:
            continue
        assert belief.reshape(-1)[u] == UNKNOWN
        end = replay(env, actions)
        assert end["belief"][0].reshape(-1)[u] != UNKNOWN
        checked += 1
    assert checked >= 4


def test_no_viewing_pose_behind_a_wall():
    belief = np.full((48, 80), FREE, dtype=np.uint8)
    belief[[0, -1], :] = OCCUPIED
    belief[:, [0, -1]] = OCCUPIED
    belief[:, 40] = OCCUPIED  # a wall with the frontier behind it, seen through nothing
    belief[10:30, 60:70] = UNKNOWN
    _, frontier = layers(belief)
    target = frontier.copy()
    target[:, :40] = False
    actions, _, _, u = search(belief, target, (24.5, 20.5), 0)
    assert len(actions) == 0 and u == -1


def test_label_clusters_keeps_clusters_of_the_minimum_size():
    frontier = np.zeros((20, 20), dtype=bool)
    frontier[2, 2:10] = True  # 8 cells
    frontier[3, 10] = True  # diagonal neighbour: same cluster, 9 cells
    frontier[15, 15:18] = True  # 3 cells: dropped
    blacklist = np.zeros_like(frontier)
    cells, starts = clusters(frontier, blacklist, 5, [0, 20, 0, 20], mark=1)
    assert starts.tolist() == [0, 9]
    blacklist[2, 2:6] = True
    cells, starts = clusters(frontier, blacklist, 5, [0, 20, 0, 20], mark=2)
    assert starts.tolist() == [0, 5]


SEEN = np.zeros(400 * 400, dtype=np.int32)


def clusters(frontier, blacklist, min_cells, box, mark):
    return label_clusters(
        frontier,
        blacklist,
        min_cells,
        np.array(box, dtype=np.int64),
        SEEN,
        mark,
        np.empty(frontier.size, dtype=np.int64),
    )


def test_clusters_in_the_frontier_box_are_those_of_the_whole_map():
    rng = np.random.default_rng(5)
    frontier = np.zeros((60, 70), dtype=bool)
    frontier[12:40, 20:55] = rng.random((28, 35)) < 0.3
    blacklist = rng.random(frontier.shape) < 0.1
    box = np.zeros(4, dtype=np.int64)
    frontier_box(frontier, box)
    rows, cols = np.nonzero(frontier)
    assert box.tolist() == [rows.min(), rows.max() + 1, cols.min(), cols.max() + 1]
    whole = clusters(frontier, blacklist, 3, [0, 60, 0, 70], mark=3)
    inside = clusters(frontier, blacklist, 3, box, mark=4)
    assert len(whole[1]) > 3
    for a, b in zip(whole, inside, strict=True):
        np.testing.assert_array_equal(a, b)


def test_field_grown_on_demand_gives_the_geodesic_distances():
    """A field read cell by cell (:func:`field_value`, as the A* reads it) gives what
    :func:`geodesic` gives at once, for the targets' field and the robot's directed one, on
    real beliefs of a rollout; one scratch serves several fields in turn."""
    grid = generate_floor_plan(4, 16.0, side_m=(7.0, 9.0), num_rooms=(3, 4))
    maps = MapSet.from_grids([grid], ["p4"], 1 / 16, 0.2)
    env = GridExplorerEnv(maps, batch_size=1, params=PARAMS, seed=0)
    td = env.reset()
    rng = np.random.default_rng(0)
    field = field_scratch(env.grid_shape[0] * env.grid_shape[1])
    checked = 0
    for step in range(30):
        action = FORWARD if step % 3 else TURN_LEFT
        td = env.step(td.set("action", torch.tensor([action])))["next"]
        belief = env._belief[0].numpy()
        fits, frontier = layers(belief)
        free = np.flatnonzero(belief == FREE)
        robot = int(rng.choice(free))
        for sources, directed, stop, slack in (
            (np.flatnonzero(frontier), False, robot, 300),
            (np.array([robot]), True, -1, 0),
        ):
            expected = geodesic(belief, fits, sources, directed, stop, slack)
            field_open(sources, directed, stop, slack, field)
            if stop >= 0:
                d = expected[stop]
                assert field_bound(belief, fits, field) == (FAR if d >= FAR else 2 * d + slack)
            cells = rng.permutation(belief.size)[:3000]
            got = [field_value(belief, fits, int(cell), field) for cell in cells]
            np.testing.assert_array_equal(got, expected[cells])
            checked += int((expected[cells] < FAR).sum())
    assert checked > 1000


def test_forward_ok_matches_the_env_move_on_the_known_map():
    """The planner's check is the env's: where it allows a forward move on a fully known map,
    the env moves the full metre without collision, and where it refuses, the env collides."""
    grid = generate_floor_plan(3, 16.0, side_m=(6.0, 8.0), num_rooms=(2, 3))
    maps = MapSet.from_grids([grid], ["p3"], 1 / 16, 0.2)
    env = GridExplorerEnv(maps, batch_size=1, params=PARAMS, seed=0)
    fits, _ = layers(maps.occupancy[0].numpy().copy())
    outcomes = set()
    for _ in range(40):
        td = env.reset()
        pose = td["pose"][0]
        heading = int(torch.round(pose[2] / PARAMS.turn_rad)) % 12
        ok = forward_ok(
            fits,
            np.float32(pose[0]) + TABLES.margin,
            np.float32(pose[1]) + TABLES.margin,
            heading,
            TABLES.substeps,
            TABLES.margin,
        )
        nxt = env.step(TensorDict({"action": torch.tensor([FORWARD])}, batch_size=[1]))["next"]
        assert bool(nxt["collided"][0]) == (not ok)
        outcomes.add(bool(ok))
    assert outcomes == {True, False}


def test_layers_match_the_disc_footprint_and_update_in_windows():
    rng = np.random.default_rng(2)
    belief = rng.choice([UNKNOWN, FREE, FREE, FREE, OCCUPIED], size=(40, 50)).astype(np.uint8)
    fits, frontier = layers(belief)
    disc = disc_offsets(PARAMS.robot_radius_cells)
    for r, c in np.ndindex(belief.shape):
        cells = [(r + dr, c + dc) for dr, dc in disc]
        expected = all(0 <= i < 40 and 0 <= j < 50 and belief[i, j] == FREE for i, j in cells)
        assert fits[r, c] == expected
    assert np.array_equal(frontier, frontier_mask(torch.from_numpy(belief)).numpy())
    changed = belief.copy()
    changed[10:20, 20:30] = FREE
    update_layers(changed, fits, frontier, TABLES.disc_half_width, 6, 24, 16, 34)
    assert np.array_equal((fits, frontier), layers(changed))
