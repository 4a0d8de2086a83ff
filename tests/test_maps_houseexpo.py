"""HouseExpo loading: walls survive rasterisation, sources agree, the cache, and bad input."""

import io
import json
import logging
import os
import tarfile
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from explore.contract import FREE, OCCUPIED
from explore.maps import MapError, load_houseexpo, rasterise, read_ids

DATA = Path(
    os.environ.get(
        "EXPLORE_HOUSEEXPO_DIR", Path(__file__).resolve().parents[2] / "shared" / "houseexpo"
    )
)
ARCHIVE = DATA / "json.tar.gz"
TEST_IDS = DATA / "small_medium_test_100.txt"
needs_data = pytest.mark.skipif(not ARCHIVE.is_file(), reason=f"HouseExpo not found at {DATA}")

# A 4 m x 3 m house split by a 1 cm thin interior wall (a notch from the top edge to y = 2 m).
HOUSE = [[0, 0], [4, 0], [4, 3], [2.01, 3], [2.01, 1.0], [2.0, 1.0], [2.0, 3], [0, 3]]


def doc(verts=HOUSE, **extra) -> dict:
    xs, ys = zip(*verts, strict=True) if verts else ((0,), (0,))
    return {
        "id": "x",
        "verts": verts,
        "bbox": {"min": [min(xs), min(ys)], "max": [max(xs), max(ys)]},
        **extra,
    }


def write_dir(root: Path, docs: dict) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for name, content in docs.items():
        (root / f"{name}.json").write_text(
            content if isinstance(content, str) else json.dumps(content)
        )
    return root


@pytest.fixture(scope="module")
def test_docs() -> dict:
    """The raw JSON of the first 25 maps of small_medium_test_100.txt."""
    if not ARCHIVE.is_file():
        pytest.skip(f"HouseExpo not found at {DATA}")
    wanted = read_ids(TEST_IDS)[:25]
    with tarfile.open(ARCHIVE) as tar:
        found = {}
        for m in tar:
            stem = Path(m.name).stem
            if m.isfile() and stem in wanted:
                found[stem] = tar.extractfile(m).read()
                if len(found) == len(wanted):
                    break
    return {i: found[i] for i in wanted}


def test_rasterise_fills_the_inside_and_keeps_a_one_cell_thin_wall() -> None:
    grid = rasterise(np.array(HOUSE), 16.0)
    assert grid.shape == (3 * 16 + 3, 4 * 16 + 3)
    assert (grid[0] == OCCUPIED).all() and (grid[:, -1] == OCCUPIED).all()
    assert grid[10, 10] == FREE and grid[10, 60] == FREE
    # The 1 cm wall at x = 2.0 m (column 33) blocks every row from y = 1 m (row 17) down.
    assert (grid[18:49, 32:35] == OCCUPIED).any(axis=1).all()
    left, right = grid[18:49, :32], grid[18:49, 35:]
    assert (left == FREE).any() and (right == FREE).any()
    plain = rasterise(np.array(HOUSE), 16.0, draw_outline=False)
    assert not (plain[18:49, 32:35] == OCCUPIED).any(axis=1).all()  # a plain fill loses it


@pytest.mark.parametrize(
    "verts, problem",
    [
        ([[0, 0], [1, 1]], ">= 3"),
        ([[0, 0], [1, 1], [2, 2]], "zero area"),
        ([[0, 0], [1, float("nan")], [2, 0]], "non-finite"),
    ],
)
def test_rasterise_rejects_degenerate_polygons(verts, problem) -> None:
    with pytest.raises(MapError, match=problem):
        rasterise(verts, 16.0)


@needs_data
def test_houseexpo_walls_survive_rasterisation(test_docs) -> None:
    """Every 1 cm wall pixel lies within one cell of an occupied cell at 16 cells/m."""
    strict_misses = {True: [], False: []}
    for map_id, raw in test_docs.items():
        d = json.loads(raw)
        verts, bbox = np.array(d["verts"]), (d["bbox"]["min"], d["bbox"]["max"])
        fine = rasterise(verts, 100.0, bbox_m=bbox, draw_outline=False)
        rows, cols = np.nonzero(
            fine[1:-1, 1:-1] == OCCUPIED
        )  # inside the bbox, outside the polygon
        r16 = np.floor((rows + 0.5) / 100 * 16).astype(np.int64) + 1
        c16 = np.floor((cols + 0.5) / 100 * 16).astype(np.int64) + 1
        for outline in (True, False):
            coarse = rasterise(verts, 16.0, bbox_m=bbox, draw_outline=outline) == OCCUPIED
            near = ndimage.binary_dilation(coarse, np.ones((3, 3), bool))
            if outline:
                assert near[r16, c16].all(), map_id
            strict_misses[outline].append((~coarse[r16, c16]).mean())
    # Stricter: the wall pixel's own cell is occupied; a plain fill misses several percent.
    assert max(strict_misses[True]) < 1e-3
    assert np.mean(strict_misses[False]) > 0.01


@needs_data
def test_by_ids_by_id_file_dir_and_tar_give_the_same_grids(test_docs, tmp_path) -> None:
    ids = list(test_docs)[:6]
    id_file = tmp_path / "split.txt"
    id_file.write_text("# a split\n" + "\n".join(ids) + "\n\n")
    json_dir = tmp_path / "json"
    json_dir.mkdir()
    for i in ids:
        (json_dir / f"{i}.json").write_bytes(test_docs[i])
    kw = {"cache": False, "progress": False}
    by_ids = load_houseexpo(ARCHIVE, ids, **kw)
    by_file = load_houseexpo(ARCHIVE, id_file=id_file, **kw)
    from_dir = load_houseexpo(tmp_path, ids, **kw)  # finds json/ inside
    all_in_dir = load_houseexpo(json_dir, **kw)
    assert by_ids.names == tuple(ids) and all_in_dir.names == tuple(sorted(ids))
    for other in (by_file, from_dir, all_in_dir.subset([sorted(ids).index(i) for i in ids])):
        assert other.names == by_ids.names
        assert np.array_equal(other.occupancy.numpy(), by_ids.occupancy.numpy())
        assert np.array_equal(other.spawn_bits.numpy(), by_ids.spawn_bits.numpy())


@needs_data
def test_split_ids_missing_from_the_data_are_skipped_and_counted(test_docs, caplog) -> None:
    ids = [*list(test_docs)[:2], "0" * 32]
    with caplog.at_level(logging.WARNING):
        ms = load_houseexpo(ARCHIVE, ids, cache=False, progress=False)
    assert ms.names == tuple(ids[:2]) and ms.skipped == ("0" * 32,)
    assert "1 requested id(s) not in" in caplog.text


def test_cache_returns_identical_packs_keyed_by_resolution(tmp_path, monkeypatch) -> None:
    src = write_dir(tmp_path / "maps", {"a": doc(), "b": doc([[0, 0], [3, 0], [3, 2], [0, 2]])})
    cache = tmp_path / "cache"
    first = load_houseexpo(src, cache_dir=cache, progress=False)
    assert len(list(cache.glob("*.pt"))) == 1
    # A second load must come from the cache, not from rasterising again.
    import explore.maps.houseexpo as he

    def boom(*args, **kwargs):
        raise AssertionError("rasterised again instead of reading the cache")

    monkeypatch.setattr(he, "parse_houseexpo_json", boom)
    second = load_houseexpo(src, cache_dir=cache, progress=False)
    assert second.names == first.names
    for name, tensor in first._tensors().items():
        assert np.array_equal(getattr(second, name).numpy(), tensor.numpy()), name
    monkeypatch.undo()
    coarse = load_houseexpo(src, cache_dir=cache, cells_per_m=8.0, progress=False)
    assert len(list(cache.glob("*.pt"))) == 2
    assert coarse.sizes[0].tolist() == [3 * 8 + 3, 4 * 8 + 3]


def test_cache_dir_defaults_to_env_var(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("EXPLORE_CACHE_DIR", str(tmp_path / "envcache"))
    load_houseexpo(write_dir(tmp_path / "maps", {"a": doc()}), progress=False)
    assert len(list((tmp_path / "envcache").glob("houseexpo-*.pt"))) == 1


BAD_INPUTS = {
    "malformed": ("{not json", "malformed JSON"),
    "noverts": ({"id": "n", "bbox": {"min": [0, 0], "max": [1, 1]}}, r"missing field.*verts"),
    "line": (doc([[0, 0], [1, 1]]), "degenerate polygon"),
    "flat": (doc([[0, 0], [1, 0], [2, 0]]), "zero area"),
    "nan": (doc([[0, 0], [1, 0], [1, float("nan")]]), "non-finite"),
    "closet": (doc([[0, 0], [0.3, 0], [0.3, 0.3], [0, 0.3]]), "fits nowhere"),
}


@pytest.mark.parametrize("name", list(BAD_INPUTS))
def test_bad_input_raises_map_error_naming_the_file(name, tmp_path) -> None:
    content, problem = BAD_INPUTS[name]
    src = write_dir(tmp_path / "maps", {"good": doc(), name: content})
    with pytest.raises(MapError, match=problem) as err:
        load_houseexpo(src, cache=False, progress=False)
    assert name in str(err.value)


def test_skip_mode_reports_the_bad_maps(tmp_path, caplog) -> None:
    docs = {"good": doc()}
    for name, (content, _) in BAD_INPUTS.items():
        docs[name] = content
    src = write_dir(tmp_path / "maps", docs)
    with caplog.at_level(logging.WARNING):
        ms = load_houseexpo(src, on_error="skip", cache=False, progress=False)
    assert ms.names == ("good",)
    assert sorted(ms.skipped) == sorted(BAD_INPUTS)
    assert len(ms.skip_reasons) == len(BAD_INPUTS)
    assert "skipped 5 malformed" in caplog.text and "skipped 1 bad map" in caplog.text


@pytest.mark.parametrize("member", ["../../evil.json", "/tmp/abs.json", "json/../../x.json"])
def test_archive_member_with_unsafe_path_is_refused(member, tmp_path) -> None:
    archive = tmp_path / "maps.tar.gz"
    payload = json.dumps(doc()).encode()
    with tarfile.open(archive, "w:gz") as tar:
        for name in ("json/good.json", member):
            info = tarfile.TarInfo(name)
            info.size = len(payload)
            tar.addfile(info, io.BytesIO(payload))
    before = set(tmp_path.rglob("*"))
    with pytest.raises(MapError, match="unsafe path"):
        load_houseexpo(archive, cache_dir=tmp_path / "cache", progress=False)
    assert set(tmp_path.rglob("*")) - before <= {tmp_path / "cache"}


def test_tar_archive_reads_without_extracting(tmp_path) -> None:
    archive = tmp_path / "maps.tar.gz"
    payload = json.dumps(doc()).encode()
    with tarfile.open(archive, "w:gz") as tar:
        info = tarfile.TarInfo("json/house.json")
        info.size = len(payload)
        tar.addfile(info, io.BytesIO(payload))
    ms = load_houseexpo(archive, cache=False, progress=False)
    assert ms.names == ("house",)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps.tar.gz"]


def test_missing_path_says_where_it_looked_and_how_to_get_houseexpo(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match=r"(?s)nowhere.*github.com/TeaganLi/HouseExpo"):
        load_houseexpo(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="no.txt.* is neither a shipped list"):
        load_houseexpo(write_dir(tmp_path / "m", {"a": doc()}), id_file=tmp_path / "no.txt")


def test_shipped_id_lists_are_read_by_name() -> None:
    from explore.maps import ID_LISTS

    assert {"map_id_train", "map_id_test", "small_medium_test_100"} <= ID_LISTS.keys()
    test_ids = read_ids("small_medium_test_100")
    assert len(test_ids) == len(set(test_ids)) == 100
    # the project's test houses come from HouseExpo's test split, its validation ones from train
    assert set(test_ids) <= set(read_ids("map_id_test"))
    assert set(read_ids("small_medium_train_200")) <= set(read_ids("map_id_train"))
    assert not set(read_ids("map_id_train")) & set(read_ids("map_id_test"))


def test_a_run_that_skips_many_maps_logs_a_bounded_preview(tmp_path, caplog) -> None:
    """Thousands of skipped ids must not become one log line naming them all."""
    from hydra import compose, initialize_config_dir

    import explore.config  # noqa: F401  (registers the config schema with Hydra)
    from explore.pipeline import load_maps

    bad = {f"closet{i:02d}": BAD_INPUTS["closet"][0] for i in range(30)}
    src = write_dir(tmp_path / "maps", {"good": doc(), **bad})
    configs = Path(__file__).resolve().parents[1] / "configs"
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["env=houseexpo", f"env.houseexpo_path={src}"])
    with caplog.at_level(logging.WARNING):
        maps = load_maps(cfg.env, ids=["good", *bad])
    assert maps.names == ("good",)
    summary = [r.getMessage() for r in caplog.records if r.name == "explore.pipeline"]
    assert len(summary) == 1 and summary[0].startswith("skipped 30 maps")
    assert "(20 more; see MapSet.skipped)" in summary[0]
    assert max(len(r.getMessage()) for r in caplog.records) < 1_000
