"""Procedural floor plans: deterministic, well-formed, every room reachable through wide doors."""

import numpy as np
import pytest
from scipy import ndimage

from explore.contract import FREE, OCCUPIED
from explore.maps import generate_floor_plan, generate_layout, map_seed, procedural_mapset
from explore.maps.mapset import robot_fit_mask

CPM = 16.0
SEEDS = range(150)


@pytest.fixture(scope="module")
def plans():
    return [generate_layout(s) for s in SEEDS]


def test_same_seed_same_plan_and_different_seeds_differ() -> None:
    assert np.array_equal(generate_floor_plan(7), generate_floor_plan(7))
    a, b = generate_floor_plan(7), generate_floor_plan(8)
    assert a.shape != b.shape or not np.array_equal(a, b)


def test_plans_are_uint8_free_occupied_within_the_size_range(plans) -> None:
    for p in plans:
        assert p.grid.dtype == np.uint8
        assert set(np.unique(p.grid).tolist()) == {FREE, OCCUPIED}
        assert all(4 * CPM <= side <= 20 * CPM for side in p.grid.shape)
    small = generate_floor_plan(1, side_m=(5.0, 6.0), num_rooms=(2, 3))
    assert all(5 * CPM <= side <= 6 * CPM for side in small.shape)


def test_plans_have_an_occupied_border(plans) -> None:
    for p in plans:
        g = p.grid
        assert (g[0] == OCCUPIED).all() and (g[-1] == OCCUPIED).all()
        assert (g[:, 0] == OCCUPIED).all() and (g[:, -1] == OCCUPIED).all()


def test_room_count_within_range(plans) -> None:
    counts = [len(p.rooms) for p in plans]
    assert min(counts) >= 2 and max(counts) <= 12
    assert max(counts) >= 8  # the range is used, not just its low end
    assert all(2 <= len(generate_layout(s, num_rooms=(2, 3)).rooms) <= 3 for s in range(20))


def test_all_free_cells_form_one_4_connected_component(plans) -> None:
    for p in plans:
        _, n = ndimage.label(p.grid == FREE)
        assert n == 1


@pytest.mark.parametrize("radius_m", [0.2, 0.399])
def test_a_robot_up_to_0_8_m_wide_reaches_every_room(plans, radius_m: float) -> None:
    """Doors are at least 0.8 m: a 0.8 m wide disc's main region enters every room."""
    for p in plans:
        labels, _ = ndimage.label(robot_fit_mask(p.grid == FREE, radius_m * CPM))
        main = np.argmax(np.bincount(labels.ravel())[1:]) + 1
        for r0, r1, c0, c1 in p.rooms.tolist():
            assert (labels[r0:r1, c0:c1] == main).any(), (p.rooms, r0, c0)


def test_some_plans_have_corridors_and_non_rectangular_outlines(plans) -> None:
    assert any(p.corridor for p in plans)
    notched = [p for p in plans if (p.grid[1:-1, 1:-1] == OCCUPIED).mean() > 0.15]
    assert notched


@pytest.mark.parametrize(
    "params",
    [
        {"side_m": (6.0, 5.0)},
        {"side_m": (0.0, 5.0)},
        {"num_rooms": (0, 3)},
        {"num_rooms": (2.5, 3)},
        {"num_rooms": (40, 50), "side_m": (4.0, 5.0)},
        {"door_width_m": (2.0, 2.5)},
        {"wall_thickness_m": (0.2, float("nan"))},
        {"notch_prob": 1.5},
        {"side_m": 5.0},
    ],
)
def test_impossible_parameters_raise_value_error(params) -> None:
    with pytest.raises(ValueError):
        generate_floor_plan(0, **params)


def test_procedural_mapset_is_deterministic_and_uses_derived_seeds() -> None:
    a = procedural_mapset(4, seed=11)
    b = procedural_mapset(4, seed=11)
    assert a.names == ("procedural-11-0", "procedural-11-1", "procedural-11-2", "procedural-11-3")
    assert np.array_equal(a.occupancy.numpy(), b.occupancy.numpy())
    assert np.array_equal(a.grid(2), generate_floor_plan(map_seed(11, 2)))
    assert (a.component_free_cells == a.free_cells).all()  # one free component per plan


def test_resolution_scales_the_grid() -> None:
    coarse = generate_floor_plan(3, cells_per_m=8.0)
    assert all(4 * 8 <= side <= 20 * 8 for side in coarse.shape)
