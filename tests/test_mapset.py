"""MapSet packing: spawn cells, coverage denominators, canvas policy, subset and save/load."""

import logging

import numpy as np
import pytest
import torch

from explore.contract import FREE, OCCUPIED
from explore.maps import MapError, MapSet, make_mapset, procedural_mapset
from explore.sim.geometry import disc_offsets
from explore.sim.spawn import draw_starts, hash31

CELL = 1 / 16
RADIUS = 0.2


def room_grid(h: int, w: int) -> np.ndarray:
    """An ``h x w`` grid: free inside a one-cell occupied border."""
    g = np.full((h, w), OCCUPIED, dtype=np.uint8)
    g[1:-1, 1:-1] = FREE
    return g


def two_rooms(gap: int) -> np.ndarray:
    """A big room (rows 1-30) and a small one (rows 32-41) joined by a ``gap``-cell opening."""
    g = np.full((43, 40), OCCUPIED, dtype=np.uint8)
    g[1:31, 1:39] = FREE
    g[32:42, 1:39] = FREE
    g[31, 5 : 5 + gap] = FREE
    return g


@pytest.fixture(scope="module")
def maps() -> MapSet:
    return procedural_mapset(12, seed=3)


def test_spawn_cells_are_free_and_the_disc_fits(maps: MapSet) -> None:
    offsets = torch.from_numpy(disc_offsets(maps.robot_radius_m / maps.cell_size_m))
    for i in range(len(maps)):
        cells = maps.spawn_cells_of(i)
        assert cells.numel() > 0
        r, c = cells // maps.width, cells % maps.width
        h, w = maps.sizes[i].tolist()
        assert (r < h).all() and (c < w).all()
        foot = maps.occupancy[i, r[:, None] + offsets[:, 0], c[:, None] + offsets[:, 1]]
        assert (foot == FREE).all()


def test_counts_are_consistent_and_padding_is_occupied(maps: MapSet) -> None:
    assert maps.height % 8 == 0 and maps.width % 8 == 0
    assert maps.height >= maps.sizes[:, 0].max() and maps.width >= maps.sizes[:, 1].max()
    assert (maps.component_free_cells <= maps.free_cells).all()
    assert (maps.component_free_cells > 0).all()
    for i in range(len(maps)):
        assert maps.spawn_row_ends[i, -1] == maps.spawn_cells_of(i).numel()
    for i in range(len(maps)):
        h, w = maps.sizes[i].tolist()
        assert (maps.occupancy[i, h:] == OCCUPIED).all()
        assert (maps.occupancy[i, :, w:] == OCCUPIED).all()
        assert (maps.occupancy[i] == FREE).sum() == maps.free_cells[i]
    assert maps.occupancy.dtype == torch.uint8 and maps.spawn_cells_of(0).dtype == torch.int64


def test_spawn_region_is_the_largest_fit_component_and_coverage_counts_its_free_component() -> None:
    closed = MapSet.from_grids([two_rooms(gap=0)], ["closed"], CELL, RADIUS)
    narrow = MapSet.from_grids([two_rooms(gap=3)], ["narrow"], CELL, RADIUS)
    wide = MapSet.from_grids([two_rooms(gap=12)], ["wide"], CELL, RADIUS)
    big_room = 30 * 38
    for ms in (closed, narrow):  # the robot cannot pass a 3-cell gap: spawn in the big room only
        rows = ms.spawn_cells_of(0) // ms.width
        assert (rows <= 30).all()
    assert closed.component_free_cells.item() == big_room
    # A gap too narrow for the robot still joins the free component (the laser sees through it).
    assert narrow.component_free_cells.item() == big_room + 3 + 10 * 38
    assert ((wide.spawn_cells_of(0) // wide.width) > 31).any()


def test_robot_fits_nowhere_raises_naming_the_map() -> None:
    with pytest.raises(MapError, match="closet.*fits nowhere"):
        MapSet.from_grids([room_grid(6, 40)], ["closet"], CELL, RADIUS)


def test_skip_mode_reports_bad_maps(caplog: pytest.LogCaptureFixture) -> None:
    bad_values = room_grid(20, 20)
    bad_values[5, 5] = 7
    free_border = room_grid(20, 20)
    free_border[0, 5] = FREE
    grids = [room_grid(20, 20), room_grid(5, 5), bad_values, free_border]
    with caplog.at_level(logging.WARNING):
        ms = MapSet.from_grids(
            grids, ["ok", "tiny", "values", "border"], CELL, RADIUS, on_error="skip"
        )
    assert ms.names == ("ok",)
    assert ms.skipped == ("tiny", "values", "border")
    assert "fits nowhere" in ms.skip_reasons[0]
    assert "values" in ms.skip_reasons[1] and "border" in ms.skip_reasons[2]
    assert "skipped 3 bad map(s)" in caplog.text
    with pytest.raises(MapError, match="border"):
        MapSet.from_grids([free_border], ["border"], CELL, RADIUS)


def test_max_side_cells_drops_big_maps_and_sets_the_canvas(
    caplog: pytest.LogCaptureFixture,
) -> None:
    grids = [room_grid(20, 30), room_grid(100, 20), room_grid(21, 17)]
    with caplog.at_level(logging.WARNING):
        ms = MapSet.from_grids(grids, ["a", "big", "c"], CELL, RADIUS, max_side_cells=64)
    assert ms.names == ("a", "c") and ms.skipped == ("big",)
    assert (ms.height, ms.width) == (24, 32)
    assert "dropped 1 map(s)" in caplog.text and "big" in caplog.text


def test_no_usable_map_raises() -> None:
    with pytest.raises(MapError, match="no usable map"):
        MapSet.from_grids([room_grid(5, 5)], ["tiny"], CELL, RADIUS, on_error="skip")


def test_subset_reorders_maps_and_their_spawn_cells(maps: MapSet) -> None:
    sub = maps.subset([5, 1, 5])
    assert sub.names == (maps.names[5], maps.names[1], maps.names[5])
    for j, i in enumerate([5, 1, 5]):
        assert torch.equal(sub.occupancy[j], maps.occupancy[i])
        assert torch.equal(sub.spawn_cells_of(j), maps.spawn_cells_of(i))
    assert sub.component_free_cells.tolist() == maps.component_free_cells[[5, 1, 5]].tolist()
    with pytest.raises(IndexError):
        maps.subset([len(maps)])


def test_save_load_round_trip(maps: MapSet, tmp_path) -> None:
    path = tmp_path / "maps.pt"
    maps.save(path)
    back = MapSet.load(path)
    for name, tensor in maps._tensors().items():
        assert torch.equal(getattr(back, name), tensor), name
    assert (back.names, back.cell_size_m, back.robot_radius_m) == (
        maps.names,
        maps.cell_size_m,
        maps.robot_radius_m,
    )
    assert len(back) == len(maps) and back.to("cpu").device.type == "cpu"


def test_grid_returns_the_map_at_its_true_size(maps: MapSet) -> None:
    g = maps.grid(0)
    assert g.shape == tuple(maps.sizes[0].tolist())


def test_make_mapset_rejects_unknown_source_listing_valid_ones() -> None:
    with pytest.raises(ValueError, match="houseexpo, procedural"):
        make_mapset("gibson")
    assert len(make_mapset("procedural", num_maps=2, seed=1)) == 2


def test_grids_round_trip_through_the_bit_packed_canvas() -> None:
    grids = [room_grid(20, 13), two_rooms(gap=12), room_grid(9, 41)]
    packed = MapSet.from_grids(grids, ["a", "b", "c"], CELL, RADIUS)
    for i, grid in enumerate(grids):
        assert np.array_equal(packed.grid(i), grid)
    assert torch.equal(packed.occupancy_of([2, 0]), packed.occupancy[[2, 0]])


def test_draw_starts_picks_the_hashed_spawn_cell_in_row_major_order(maps: MapSet) -> None:
    """The k-th cell of the row-major spawn list, k = hash % count (the documented draw)."""
    map_index = torch.arange(len(maps)).repeat_interleave(20)
    seed = torch.arange(map_index.numel()) * 7919
    start, heading = draw_starts(map_index, seed, maps.spawn_bits, maps.spawn_row_ends, 8)
    for m, s, cell, h in zip(map_index, seed, start.tolist(), heading.tolist(), strict=True):
        cells = maps.spawn_cells_of(int(m))
        assert cell == cells[hash31(m, s, torch.tensor(0)) % cells.numel()]
        assert h == hash31(m, s, torch.tensor(1)) % 8
