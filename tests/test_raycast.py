"""The laser kernel against a brute-force reference tracer, and its geometric guarantees.

The reference (:func:`reference_visible`) shares nothing with the kernel's DDA and trie: for each
beam it intersects the beam segment with every cell square in range (slab test), sorts the cells
it crosses with positive length by entry distance and reveals them up to and including the first
one that is not free. Beam angles come from the documented fan ``h * turn - fov / 2 + (i + 0.5) *
fov / num_beams``, cast from the centre of the robot's cell.

Parameter sets used for exact comparison have no beam at a multiple of 45 degrees, so no beam
passes exactly through a cell corner (where "crosses with positive length" and any tie-breaking
rule would legitimately differ); beams through corners are tested by the diagonal-wall tests.
"""

import math

import numpy as np
import pytest
import torch

from explore.sim.params import SimParams
from explore.sim.raycast import laser_tables, visible_cells

PRESET = SimParams()
# Non-preset parameter sets: other turns, fields of view (incl. 360), beam counts, ranges and
# resolutions. None has a beam at a multiple of 45 degrees.
OTHER_PARAMS = [
    SimParams(turn_deg=45, fov_deg=270, num_beams=90),
    SimParams(cells_per_m=10, turn_deg=30, fov_deg=90, num_beams=30, laser_range_m=2.55),
    SimParams(turn_deg=60, fov_deg=360, num_beams=72, laser_range_m=1.3),
]
# Parameter sets with beams exactly at 45 degrees (through cell corners), for the diagonal tests.
CORNER_PARAMS = [
    SimParams(num_beams=90),  # 2 degree spacing: beams at odd degrees, 45 among them
    SimParams(turn_deg=90, fov_deg=180, num_beams=2),  # beams at exactly +-45 degrees
]


def ids(params: SimParams) -> str:
    return f"turn{params.turn_deg:g}-fov{params.fov_deg:g}-beams{params.num_beams}"


# --------------------------------------------------------------------------- reference tracer
def reference_beam_angles(heading_idx: int, params: SimParams) -> np.ndarray:
    """Global beam angles (radians) of a robot with heading index ``heading_idx``."""
    i = np.arange(params.num_beams)
    deg = (
        heading_idx * params.turn_deg
        - params.fov_deg / 2
        + (i + 0.5) * params.fov_deg / (params.num_beams)
    )
    return np.radians(deg)


def reference_visible(
    free: np.ndarray, cell: tuple[int, int], heading_idx: int, params: SimParams
) -> set[tuple[int, int]]:
    """Cells revealed by a robot at ``cell`` (row, col) facing ``heading_idx``, brute force.

    Args:
        free: ``[H, W]`` bool grid; cells outside it count as not free.
    """
    rng = params.laser_range_cells
    reach = math.ceil(rng) + 1
    r0, c0 = cell
    d = np.arange(-reach, reach + 1)
    cell_r, cell_c = (x.ravel() for x in np.meshgrid(r0 + d, c0 + d, indexing="ij"))
    height, width = free.shape
    inside = (cell_r >= 0) & (cell_r < height) & (cell_c >= 0) & (cell_c < width)
    cell_free = np.zeros(cell_r.shape, dtype=bool)
    cell_free[inside] = free[cell_r[inside], cell_c[inside]]

    angles = reference_beam_angles(heading_idx, params)[:, None]
    dir_r, dir_c = -np.sin(angles), np.cos(angles)
    origin_r, origin_c = r0 + 0.5, c0 + 0.5
    with np.errstate(divide="ignore", invalid="ignore"):
        tr1, tr2 = (cell_r - origin_r) / dir_r, (cell_r + 1 - origin_r) / dir_r
        tc1, tc2 = (cell_c - origin_c) / dir_c, (cell_c + 1 - origin_c) / dir_c
    enter = np.maximum(np.minimum(tr1, tr2), np.minimum(tc1, tc2))
    leave = np.minimum(np.maximum(tr1, tr2), np.maximum(tc1, tc2))
    lo, hi = np.maximum(enter, 0.0), np.minimum(leave, rng)
    crossed = hi - lo > 1e-9  # [beams, cells]
    order = np.argsort(np.where(crossed, lo, np.inf), axis=1, kind="stable")
    crossed_sorted = np.take_along_axis(crossed, order, axis=1)
    blocking = crossed_sorted & ~cell_free[order]
    blockers_before = np.cumsum(blocking, axis=1) - blocking
    revealed = crossed_sorted & (blockers_before == 0)
    cells = np.unique(order[revealed])
    return set(zip(cell_r[cells].tolist(), cell_c[cells].tolist(), strict=True))


# --------------------------------------------------------------------------- helpers
def random_world(rng: np.random.Generator, size: int, density: float, walls: int) -> np.ndarray:
    """``[size, size]`` bool free mask: random occupied cells and wall segments (straight and
    staircase-diagonal), inside an occupied border."""
    free = rng.random((size, size)) >= density
    for _ in range(walls):
        r, c = rng.integers(1, size - 1, 2)
        length = rng.integers(4, size // 2)
        dr, dc = [(0, 1), (1, 0), (1, 1), (1, -1)][rng.integers(4)]
        for k in range(length):
            rr, cc = r + k * dr, c + k * dc
            if 0 <= rr < size and 0 <= cc < size:
                free[rr, cc] = False
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = False
    return free


def kernel_visible(
    free: np.ndarray, cells: list[tuple[int, int]], headings: list[int], params: SimParams
) -> list[set[tuple[int, int]]]:
    """Cells revealed by ``visible_cells`` for each (cell, heading), as absolute cell sets."""
    tables = laser_tables(params)
    offsets = tables.cell_offsets.numpy()
    robots = np.array(cells)
    rows = robots[None, :, 0] + offsets[:, None, 0]
    cols = robots[None, :, 1] + offsets[:, None, 1]
    height, width = free.shape
    inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    cell_free = np.zeros(rows.shape, dtype=bool)
    cell_free[inside] = free[rows[inside], cols[inside]]
    seen = visible_cells(
        torch.from_numpy(cell_free), torch.tensor(headings, dtype=torch.int64), tables
    ).numpy()
    return [
        set(zip(rows[seen[:, b], b].tolist(), cols[seen[:, b], b].tolist(), strict=True))
        for b in range(len(cells))
    ]


def random_free_cells(rng: np.random.Generator, free: np.ndarray, n: int) -> list[tuple]:
    r, c = np.nonzero(free)
    pick = rng.choice(r.size, n, replace=False)
    return list(zip(r[pick].tolist(), c[pick].tolist(), strict=True))


# --------------------------------------------------------------------------- tests
@pytest.mark.parametrize("params", [PRESET, *OTHER_PARAMS], ids=ids)
def test_kernel_reveals_exactly_what_a_brute_force_tracer_reveals(params: SimParams) -> None:
    rng = np.random.default_rng(1234)
    for trial in range(2):
        free = random_world(rng, size=90, density=0.06 + 0.04 * trial, walls=12)
        poses = random_free_cells(rng, free, 3)
        cells = [p for p in poses for _ in range(params.num_headings)]
        headings = [h for _ in poses for h in range(params.num_headings)]
        got = kernel_visible(free, cells, headings, params)
        for cell, heading, revealed in zip(cells, headings, got, strict=True):
            expected = reference_visible(free, cell, heading, params)
            assert revealed == expected, (
                f"cell {cell} heading {heading}: kernel-only {sorted(revealed - expected)}, "
                f"reference-only {sorted(expected - revealed)}"
            )


def test_laser_stops_at_first_wall_in_a_corridor() -> None:
    # A one-cell corridor running east from the robot; wall 7 cells east of it.
    free = np.zeros((40, 80), dtype=bool)
    free[20, 10:17] = True
    (revealed,) = kernel_visible(free, [(20, 10)], [0], PRESET)
    assert {(20, c) for c in range(10, 18)} <= revealed  # free run and the wall cell
    assert not any(c > 17 for r, c in revealed if r == 20)
    assert all(free[r, c] or (r, c) == (20, 17) or abs(r - 20) == 1 for r, c in revealed)


@pytest.mark.parametrize("params", [PRESET, *OTHER_PARAMS, *CORNER_PARAMS], ids=ids)
def test_nothing_beyond_laser_range_is_revealed(params: SimParams) -> None:
    free = np.ones((121, 121), dtype=bool)
    centre = (60, 60)
    rng = params.laser_range_cells
    for heading in range(params.num_headings):
        (revealed,) = kernel_visible(free, [centre], [heading], params)
        for r, c in revealed:
            # nearest point of the cell square to the ray origin (centre of the robot's cell)
            near_r = max(r - (centre[0] + 0.5), 0.0, centre[0] + 0.5 - (r + 1))
            near_c = max(c - (centre[1] + 0.5), 0.0, centre[1] + 0.5 - (c + 1))
            assert math.hypot(near_r, near_c) <= rng + 1e-9, (heading, (r, c))
        # and the laser does reach its range: some revealed cell touches the range circle
        far = max(math.hypot(r + 0.5 - 60.5, c + 0.5 - 60.5) for r, c in revealed)
        assert far >= rng - 1.5


@pytest.mark.parametrize(
    "params",
    [PRESET, SimParams(turn_deg=30, fov_deg=90, num_beams=30), SimParams(num_beams=90)],
    ids=ids,
)
def test_nothing_outside_the_field_of_view_is_revealed_but_the_robot_cell(
    params: SimParams,
) -> None:
    free = np.ones((121, 121), dtype=bool)
    centre = (60, 60)
    half = math.radians(params.fov_deg / 2)
    corners = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], dtype=float)
    for heading in range(params.num_headings):
        (revealed,) = kernel_visible(free, [centre], [heading], params)
        assert centre in revealed
        theta = heading * math.radians(params.turn_deg)
        for r, c in revealed - {centre}:
            rel = corners + [r - 60.5, c - 60.5]  # the cell's corners relative to the origin
            # a cell is out of view when it lies wholly outside one of the two edge half-planes
            for edge in (theta + half, theta - half):
                # outward normal of the edge (pointing away from the wedge), in (row, col)
                side = 1 if edge > theta else -1
                normal = np.array([-math.cos(edge), -math.sin(edge)]) * side
                assert (rel @ normal).min() < 1e-9, (heading, (r, c))


@pytest.mark.parametrize("params", [PRESET, *CORNER_PARAMS], ids=ids)
@pytest.mark.parametrize("orientation", ["falling", "rising"])
def test_beams_never_pass_between_diagonal_wall_cells(params: SimParams, orientation: str) -> None:
    """A staircase wall whose cells touch only at corners is never seen through."""
    size, centre = 101, (50, 50)
    for gap in range(0, 12):
        for side in (1, -1):
            rows, cols = np.mgrid[:size, :size]
            # falling: cells with c - r = k (NW-SE staircase); rising: r + c = k (NE-SW)
            coord = cols - rows if orientation == "falling" else cols + rows
            wall_at = coord[centre] + side * (gap + 1)
            free = coord != wall_at
            beyond = side * (coord - wall_at) > 0
            headings = list(range(params.num_headings))
            results = kernel_visible(free, [centre] * len(headings), headings, params)
            for heading, revealed in zip(headings, results, strict=True):
                leaked = [cell for cell in revealed if beyond[cell]]
                assert not leaked, (orientation, gap, side, heading, leaked[:5])
            assert any(not free[cell] for revealed in results for cell in revealed)


def test_each_robot_result_is_independent_of_the_rest_of_the_batch() -> None:
    rng = np.random.default_rng(7)
    free = random_world(rng, size=90, density=0.08, walls=10)
    cells = random_free_cells(rng, free, 13)  # not a multiple of 8 byte lanes
    headings = rng.integers(0, PRESET.num_headings, 13).tolist()
    together = kernel_visible(free, cells, headings, PRESET)
    alone = [
        kernel_visible(free, [c], [h], PRESET)[0] for c, h in zip(cells, headings, strict=True)
    ]
    assert together == alone


def test_robot_cell_is_revealed_even_when_boxed_in() -> None:
    free = np.zeros((81, 81), dtype=bool)
    free[40, 40] = True
    for heading in range(PRESET.num_headings):
        (revealed,) = kernel_visible(free, [(40, 40)], [heading], PRESET)
        assert (40, 40) in revealed
        # only the four edge neighbours and (at most) diagonal ones can be reached: all occupied
        assert all(max(abs(r - 40), abs(c - 40)) <= 1 for r, c in revealed)
