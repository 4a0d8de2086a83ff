"""Frontier cells, clusters, closest cluster, the incremental tracker and the word windows
(explore.sim.frontier, explore.sim.clusters, explore.sim.word_window)."""

import numpy as np
import pytest
import scipy.ndimage as ndi
import torch

from explore.contract import FREE, OCCUPIED, UNKNOWN
from explore.envs import GridExplorerEnv
from explore.maps.procedural import procedural_mapset
from explore.sim.clusters import (
    closest_cluster,
    frontier_clusters,
    full_block_stats,
    label_components,
)
from explore.sim.frontier import frontier_mask, update_radius_for
from explore.sim.params import SimParams
from explore.sim.word_window import (
    CODE_FREE,
    CODE_FRONTIER,
    CODE_OCCUPIED,
    CODE_OTHER,
    word_window,
)
from explore.transforms.frontier_tracker import FrontierTracker


def brute_force_frontier(belief: np.ndarray, connectivity: int) -> np.ndarray:
    offsets = [(1, 0), (-1, 0), (0, 1), (0, -1)]
    if connectivity == 8:
        offsets += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
    *batch, height, width = belief.shape
    out = np.zeros(belief.shape, dtype=bool)
    for index in np.ndindex(*batch, height, width):
        *b, i, j = index
        if belief[index] != FREE:
            continue
        for di, dj in offsets:
            a, c = i + di, j + dj
            if 0 <= a < height and 0 <= c < width and belief[(*b, a, c)] == UNKNOWN:
                out[index] = True
    return out


def random_beliefs(shape, seed=0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(0, 3, shape, generator=generator, dtype=torch.uint8)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_frontier_cells_match_brute_force_definition(connectivity):
    belief = random_beliefs((2, 3, 13, 17))
    expected = brute_force_frontier(belief.numpy(), connectivity)
    np.testing.assert_array_equal(frontier_mask(belief, connectivity).numpy(), expected)


def exact_clusters(frontier: np.ndarray, min_size: int) -> list[tuple[int, float, float]]:
    labels, count = ndi.label(frontier, structure=np.ones((3, 3)))
    out = []
    for label in range(1, count + 1):
        rows, cols = np.nonzero(labels == label)
        if len(rows) >= min_size:
            out.append((len(rows), rows.mean() + 0.5, cols.mean() + 0.5))
    return sorted(out)


def test_clusters_are_8_connected_components_of_at_least_min_size():
    belief = random_beliefs((4, 19, 23), seed=1)
    clusters = frontier_clusters(belief, min_size=3)
    frontier = brute_force_frontier(belief.numpy(), 4)
    for row in range(4):
        expected = exact_clusters(frontier[row], 3)
        got = sorted(
            (int(s), float(c[0]), float(c[1]))
            for s, c in zip(clusters.sizes[row], clusters.centres[row], strict=True)
            if s > 0
        )
        assert len(got) == len(expected)
        np.testing.assert_allclose(np.array(got), np.array(expected), atol=1e-4)


def test_diagonal_frontier_cells_join_and_separated_ones_do_not():
    belief = torch.full((1, 9, 9), OCCUPIED, dtype=torch.uint8)
    # frontier cells are FREE with an UNKNOWN edge neighbour: (2, 2) and (3, 3) touch diagonally
    for free, unknown in [((2, 2), (2, 1)), ((3, 3), (3, 4)), ((6, 6), (6, 7))]:
        belief[0, free[0], free[1]] = FREE
        belief[0, unknown[0], unknown[1]] = UNKNOWN
    clusters = frontier_clusters(belief, min_size=1)
    assert sorted(clusters.sizes[0].tolist()) == [1, 2]
    assert frontier_clusters(belief, min_size=2).sizes.tolist() == [[2]]


def test_coarse_blocks_merge_clusters_without_losing_cells():
    belief = random_beliefs((3, 32, 40), seed=2)
    exact = frontier_clusters(belief, min_size=1, block=1)
    coarse = frontier_clusters(belief, min_size=1, block=4)
    assert torch.equal(exact.sizes.sum(-1), coarse.sizes.sum(-1))
    assert (coarse.valid.sum(-1) <= exact.valid.sum(-1)).all()


def test_closest_cluster_centre_on_hand_made_belief():
    belief = torch.full((2, 20, 20), FREE, dtype=torch.uint8)
    belief[:, :, 0] = UNKNOWN  # column 0 unknown: frontier at column 1, rows 0..19
    belief[:, 15:18, 15:18] = UNKNOWN  # a small unknown patch far right
    clusters = frontier_clusters(belief, min_size=4)
    position = torch.tensor([[10.0, 3.0], [16.0, 12.0]])
    centre, found = closest_cluster(clusters, position)
    assert found.all()
    # left frontier: column 1, rows 0..19 -> centre (10, 1.5); patch ring: 12 cells around it
    torch.testing.assert_close(centre[0], torch.tensor([10.0, 1.5]))
    torch.testing.assert_close(centre[1], torch.tensor([16.5, 16.5]))


def test_no_frontier_means_no_closest_cluster():
    belief = torch.full((2, 8, 8), FREE, dtype=torch.uint8)
    centre, found = closest_cluster(frontier_clusters(belief), torch.zeros(2, 2))
    assert not found.any()
    assert torch.equal(centre, torch.zeros(2, 2))


def test_labelling_empty_grids():
    flat, root = label_components(torch.zeros(2, 4, 4, dtype=torch.bool))
    assert flat.numel() == 0 and root.numel() == 0


@pytest.mark.parametrize("block, connectivity", [(1, 4), (4, 4), (8, 4), (8, 8)])
def test_incremental_frontier_state_equals_full_recomputation_after_env_steps(block, connectivity):
    params = SimParams()
    env = GridExplorerEnv(procedural_mapset(3, seed=5), batch_size=3, params=params, seed=3)
    tracker = FrontierTracker(
        block=block, connectivity=connectivity, update_radius_cells=update_radius_for(params)
    )
    td = env.reset()
    tracker.reset(td["belief"])
    generator = torch.Generator().manual_seed(0)
    for _ in range(40):
        td["action"] = torch.randint(0, 3, (3,), generator=generator)
        td = env.step(td)["next"]
        tracker.update(td["belief"], td["pose"][:, :2])
    full = full_block_stats(frontier_mask(td["belief"], connectivity), block)
    torch.testing.assert_close(tracker.stats, full)
    assert tracker.stats[..., 0].sum() > 0


def test_tracker_reset_recomputes_only_flagged_rows():
    belief = random_beliefs((3, 16, 16), seed=4)
    tracker = FrontierTracker(block=4, update_radius_cells=4)
    tracker.reset(belief)
    changed = belief.clone()
    changed[1] = FREE
    tracker.reset(changed, torch.tensor([False, True, False]))
    torch.testing.assert_close(tracker.stats, full_block_stats(frontier_mask(changed), 4))


def test_word_window_codes_match_cell_values_and_frontier():
    belief = random_beliefs((3, 96, 96), seed=6)
    belief[0, 40:50, 40:50] = 200  # values outside the contract are flagged, not guessed
    cell = torch.tensor([[48, 48], [5, 90], [90, 3]])
    for connectivity in (4, 8):
        window = word_window(belief, cell, 20, connectivity)
        codes = window.codes.view(torch.uint8)
        frontier = frontier_mask(belief, connectivity)
        for n in range(3):
            for i in range(codes.shape[1]):
                r = int(window.row0[n]) + i
                cols = slice(int(window.col0[n]), int(window.col0[n]) + codes.shape[2])
                value, got = belief[n, r, cols], codes[n, i]
                assert torch.equal(got & CODE_FREE > 0, value == FREE)
                assert torch.equal(got & CODE_OCCUPIED > 0, value == OCCUPIED)
                assert torch.equal(got & CODE_OTHER > 0, value > OCCUPIED)
                near = (abs(r - int(cell[n, 0])) <= 20) & (
                    (torch.arange(cols.start, cols.stop) - cell[n, 1]).abs() <= 20
                )
                assert torch.equal((got & CODE_FRONTIER > 0)[near], frontier[n, r, cols][near])
