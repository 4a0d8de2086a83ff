"""HouseExpo floor plans (Li et al., 2019): JSON polygons -> occupancy grids -> :class:`MapSet`.

HouseExpo is research-only data; get it from https://github.com/TeaganLi/HouseExpo and point
:func:`load_houseexpo` at the ``json/`` directory or at ``json.tar.gz`` (read in place, never
extracted). Each JSON holds ``verts``: one polygon in metres whose inside is free space; interior
walls (about 0.12 m thick) are thin notches of that outline.

Grid convention: column ``c`` covers ``x`` in ``[x_min + (c - 1) / cpm, x_min + c / cpm)`` and row
``r`` covers ``y`` in ``[y_min + (r - 1) / cpm, y_min + r / cpm)``, with ``(x_min, y_min)`` the
bounding-box minimum and ``cpm`` cells per metre: one occupied margin cell surrounds the map, and
rows grow with ``y`` (the plan appears mirrored top-to-bottom against a y-up drawing).

Rasterisation keeps every wall: a plain fill of the polygon (cell centres inside) erases notches
thinner than a cell where they miss every cell centre (about 8% of the wall cells at 16 cells/m).
:func:`rasterise` fills the polygon and then draws its outline as OCCUPIED, sampling every edge at
a quarter of a cell, so a wall of any thickness leaves at least one occupied cell.

Packs are cached on disk (``cache_dir``, default ``$EXPLORE_CACHE_DIR`` or ``~/.cache/explore``)
under a hash of the source path, its size and mtime, the id list, the resolution, the robot
radius, ``max_side_cells``, ``on_error`` and a format version.

Speed (this 2-core CPU): the official test split (``map_id_test.txt``, 10,538 ids, 468 missing
from the archive) with ``max_side_cells=320, on_error="skip"`` (2,208 larger maps dropped, 7,862
kept) loads from ``json.tar.gz`` in 34 s the first time and from the cache in 5.7 s. The
train split less the validation list (18,442 maps kept) loads in 66 s the first time into a
496 MB pack (27 KB a map: bit-packed cells and spawn cells; 5.0 GB before they were packed).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import tarfile
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path, PurePosixPath

import numpy as np
from tqdm.auto import tqdm

from explore.contract import FREE, OCCUPIED
from explore.maps.errors import MapError
from explore.maps.mapset import MapSet, OnError, preview_names

__all__ = [
    "GET_HOUSEEXPO",
    "ID_LISTS",
    "default_cache_dir",
    "id_list_path",
    "load_houseexpo",
    "parse_houseexpo_json",
    "rasterise",
    "read_ids",
]

logger = logging.getLogger(__name__)

CACHE_FORMAT_VERSION = 2  # 2: MapSet format 2 (bit-packed cells)
HOUSEEXPO_URL = "https://github.com/TeaganLi/HouseExpo"
_OUTLINE_STEP_CELLS = 0.25
_PROGRESS_MIN_MAPS = 100


def default_cache_dir() -> Path:
    """``$EXPLORE_CACHE_DIR`` if set, else ``~/.cache/explore``."""
    env = os.environ.get("EXPLORE_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "explore"


def _fill(verts: np.ndarray, height: int, width: int) -> np.ndarray:
    """Even-odd scanline fill: cells whose centre lies inside the polygon.

    Args:
        verts: ``[V, 2]`` float64 polygon vertices ``(col, row)`` in continuous cell units (cell
            ``(r, c)`` spans ``[r, r + 1) x [c, c + 1)``), implicitly closed.

    Returns:
        ``[height, width]`` bool.
    """
    x0, y0 = verts[:, 0], verts[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    yc = np.arange(height, dtype=np.float64)[:, None] + 0.5
    # Half-open rule on y so a vertex on a scanline is counted once.
    crosses = (y0 <= yc) != (y1 <= yc)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = x0 + (yc - y0) * (x1 - x0) / (y1 - y0)
    rows, edges = np.nonzero(crosses)
    # A crossing at x toggles every cell centre c + 0.5 > x.
    first = np.clip(np.ceil(xi[rows, edges] - 0.5), 0, width).astype(np.int64)
    toggles = np.zeros((height, width + 1), dtype=np.int64)
    np.add.at(toggles, (rows, first), 1)
    return (np.cumsum(toggles[:, :width], axis=1) % 2).astype(bool)


def _outline(verts: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Cells touched by the closed polygon outline, sampled at ``_OUTLINE_STEP_CELLS``.

    Returns:
        ``(rows, cols)`` int64 arrays.
    """
    start = verts
    delta = np.roll(verts, -1, axis=0) - verts
    steps = np.maximum(1, np.ceil(np.abs(delta).max(1) / _OUTLINE_STEP_CELLS)).astype(np.int64)
    edge = np.repeat(np.arange(len(verts)), steps + 1)
    frac = (np.arange(edge.size) - np.repeat(np.cumsum(steps + 1) - (steps + 1), steps + 1)) / (
        np.repeat(steps, steps + 1)
    )
    pts = start[edge] + frac[:, None] * delta[edge]
    cols = np.clip(np.floor(pts[:, 0]).astype(np.int64), 0, width - 1)
    rows = np.clip(np.floor(pts[:, 1]).astype(np.int64), 0, height - 1)
    return rows, cols


def rasterise(
    verts_m: np.ndarray | Sequence[Sequence[float]],
    cells_per_m: float,
    *,
    bbox_m: tuple[Sequence[float], Sequence[float]] | None = None,
    draw_outline: bool = True,
) -> np.ndarray:
    """Rasterise a HouseExpo polygon so that every wall survives.

    Args:
        verts_m: ``[V, 2]`` polygon vertices ``(x, y)`` in metres, closed implicitly; inside is
            free space.
        cells_per_m: resolution.
        bbox_m: ``((x_min, y_min), (x_max, y_max))`` in metres; the vertex bounds by default.
        draw_outline: draw the outline as OCCUPIED after the fill (False gives the plain fill).

    Returns:
        ``[H, W]`` uint8 FREE / OCCUPIED with ``H = floor((y_max - y_min) * cells_per_m) + 3`` and
        ``W`` likewise (one occupied margin cell on each side; convention in the module
        docstring).

    Raises:
        MapError: fewer than 3 vertices, non-finite coordinates, zero area, vertices outside
            ``bbox_m``.
    """
    if not (math.isfinite(cells_per_m) and cells_per_m > 0):
        raise ValueError(f"cells_per_m must be a positive number, got {cells_per_m!r}")
    verts = np.asarray(verts_m, dtype=np.float64)
    if verts.ndim != 2 or verts.shape[1] != 2 or len(verts) < 3:
        raise MapError(f"degenerate polygon: need >= 3 (x, y) vertices, got shape {verts.shape}")
    if not np.isfinite(verts).all():
        raise MapError("degenerate polygon: non-finite vertex coordinates")
    x, y = verts[:, 0], verts[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    if area <= 1e-12:
        raise MapError("degenerate polygon: zero area")
    lo, hi = verts.min(0), verts.max(0)
    if bbox_m is not None:
        blo, bhi = (np.asarray(v, dtype=np.float64).reshape(2) for v in bbox_m)
        tol = 1e-6
        if not (np.isfinite(blo).all() and np.isfinite(bhi).all()):
            raise MapError("degenerate bbox: non-finite coordinates")
        if (lo < blo - tol).any() or (hi > bhi + tol).any():
            raise MapError(f"polygon {lo.tolist()}..{hi.tolist()} exceeds its bbox")
        lo, hi = blo, bhi
    height, width = (np.floor((hi - lo) * cells_per_m + 1e-9).astype(np.int64) + 3)[::-1]
    cells = (verts - lo) * cells_per_m + 1.0
    grid = np.where(_fill(cells, height, width), FREE, OCCUPIED).astype(np.uint8)
    if draw_outline:
        grid[_outline(cells, height, width)] = OCCUPIED
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    return grid


def parse_houseexpo_json(data: bytes | str, cells_per_m: float, name: str) -> np.ndarray:
    """One HouseExpo JSON document -> ``[H, W]`` uint8 grid (see :func:`rasterise`).

    Raises:
        MapError: malformed JSON, missing or mistyped ``verts`` / ``bbox``, degenerate polygon;
            the message starts with ``name``.
    """
    try:
        doc = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise MapError(f"{name}: malformed JSON: {err}") from None
    if not isinstance(doc, dict):
        raise MapError(f"{name}: expected a JSON object, got {type(doc).__name__}")
    missing = [k for k in ("verts", "bbox") if k not in doc]
    if missing:
        raise MapError(f"{name}: missing field(s) {missing}")
    try:
        verts = np.asarray(doc["verts"], dtype=np.float64)
        bbox = doc["bbox"]
        bbox_m = (bbox["min"], bbox["max"])
        np.asarray(bbox_m, dtype=np.float64).reshape(2, 2)
    except (TypeError, ValueError, KeyError) as err:
        raise MapError(f"{name}: bad 'verts' or 'bbox' ({err!r})") from None
    try:
        return rasterise(verts, cells_per_m, bbox_m=bbox_m)
    except MapError as err:
        raise MapError(f"{name}: {err}") from None


ID_LISTS = {path.stem: path for path in sorted((Path(__file__).parent / "ids").glob("*.txt"))}
"""Id lists shipped with explore (ids are facts about the public data; the maps are not shipped):

* ``map_id_train`` (24,588 ids) and ``map_id_test`` (10,538): HouseExpo's official, disjoint
  split;
* ``missing_json_ids`` (1,409): split ids that have no file in HouseExpo's ``json.tar.gz``;
* ``small_medium_train_200`` / ``small_medium_test_100``: ids of the train / test split whose
  maps are 4-20 m on both sides with at least 2 rooms (this project's validation and test houses).
"""


def id_list_path(id_file: str | Path) -> Path:
    """The file of a shipped id list name (:data:`ID_LISTS`) or of a path.

    Raises:
        FileNotFoundError: neither, naming the shipped lists.
    """
    if str(id_file) in ID_LISTS:
        return ID_LISTS[str(id_file)]
    path = Path(id_file)
    if not path.is_file():
        raise FileNotFoundError(
            f"id list {str(id_file)!r} is neither a shipped list ({', '.join(ID_LISTS)}) nor a file"
        )
    return path


def read_ids(id_file: str | Path) -> list[str]:
    """Map ids of an id list (a shipped list name or a file): one per line; blank lines and
    ``#`` comments ignored."""
    lines = id_list_path(id_file).read_text().splitlines()
    return [s for s in (ln.split("#", 1)[0].strip() for ln in lines) if s]


HOUSEEXPO_PATH_VARIABLE = "EXPLORE_HOUSEEXPO"
"""Environment variable the configs read for the HouseExpo download (``env.houseexpo_path``)."""

GET_HOUSEEXPO = (
    "Download HouseExpo's json.tar.gz (the maps are not shipped with explore) with "
    "`python -m explore.maps.download`, which puts it at data/houseexpo/json.tar.gz (or at "
    f"${HOUSEEXPO_PATH_VARIABLE} if set), or point ${HOUSEEXPO_PATH_VARIABLE} (or "
    f"env.houseexpo_path) at a copy or at its unpacked json/ directory ({HOUSEEXPO_URL})."
)
"""What to do about a missing HouseExpo download."""


def _missing_data_error(path: Path, why: str) -> FileNotFoundError:
    return FileNotFoundError(
        f"HouseExpo data not found: {why} (looked at {path.resolve()}). {GET_HOUSEEXPO}"
    )


def _resolve_source(path: Path) -> tuple[Path, bool]:
    """``(source, is_archive)``: a JSON directory or a tar archive."""
    if path.is_file():
        return path, True
    if not path.is_dir():
        raise _missing_data_error(path, "no such file or directory")
    if (path / "json").is_dir():
        return path / "json", False
    if any(path.glob("*.json")):
        return path, False
    if (path / "json.tar.gz").is_file():
        return path / "json.tar.gz", True
    raise _missing_data_error(path, "no *.json files, json/ directory or json.tar.gz")


def _safe_member(source: Path, member: tarfile.TarInfo) -> None:
    parts = PurePosixPath(member.name).parts
    if member.name.startswith(("/", "\\")) or ".." in parts or (parts and ":" in parts[0]):
        raise MapError(f"{source}: refusing archive member with an unsafe path {member.name!r}")
    if member.issym() or member.islnk():
        raise MapError(f"{source}: refusing link member {member.name!r}")


def _iter_archive(source: Path, wanted: set[str] | None) -> Iterator[tuple[str, bytes]]:
    """``(id, bytes)`` of the ``*.json`` members of a tar archive, read in place."""
    try:
        with tarfile.open(source, "r:*") as tar:
            remaining = None if wanted is None else set(wanted)
            for member in tar:
                _safe_member(source, member)
                name = PurePosixPath(member.name)
                if not member.isfile() or name.suffix != ".json":
                    continue
                if remaining is not None and name.stem not in remaining:
                    continue
                yield name.stem, tar.extractfile(member).read()
                if remaining is not None:
                    remaining.discard(name.stem)
                    if not remaining:
                        return
    except tarfile.TarError as err:
        raise MapError(f"{source}: unreadable archive: {err}") from None


def _list_ids(source: Path, is_archive: bool) -> list[str]:
    if not is_archive:
        return sorted(p.stem for p in source.glob("*.json"))
    ids = []
    with tarfile.open(source, "r:*") as tar:
        for member in tar:
            _safe_member(source, member)
            name = PurePosixPath(member.name)
            if member.isfile() and name.suffix == ".json":
                ids.append(name.stem)
    return sorted(ids)


def _cache_key(source: Path, ids: Sequence[str], **params) -> str:
    st = source.stat()
    blob = json.dumps(
        {
            "source": str(source.resolve()),
            "size": st.st_size,
            "mtime_ns": st.st_mtime_ns,
            "ids": list(ids),
            "format": CACHE_FORMAT_VERSION,
            **params,
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def _wanted_ids(
    source: Path, is_archive: bool, ids: Sequence[str] | None, id_file: str | Path | None
) -> list[str]:
    """The ids to load, in order, without repeats: ``ids``, or those of ``id_file``, or every
    map in ``source`` sorted by id."""
    if id_file is not None:
        ids = read_ids(id_file)
    return _list_ids(source, is_archive) if ids is None else list(dict.fromkeys(ids))


def _read_documents(
    source: Path, is_archive: bool, wanted: list[str]
) -> tuple[dict[str, bytes], list[str]]:
    """The JSON bytes of each ``wanted`` id found in ``source``, and the ids not there (logged)."""
    if is_archive:
        docs = dict(_iter_archive(source, set(wanted)))
    else:
        docs = {
            i: (source / f"{i}.json").read_bytes()
            for i in wanted
            if (source / f"{i}.json").is_file()
        }
    missing = [i for i in wanted if i not in docs]
    if missing:
        logger.warning(
            "%d requested id(s) not in %s; skipped: %s",
            len(missing),
            source,
            preview_names(missing),
        )
    return docs, missing


def _rasterise_documents(
    docs: dict[str, bytes],
    wanted: list[str],
    source: Path,
    is_archive: bool,
    cells_per_m: float,
    on_error: OnError,
    progress: bool,
) -> tuple[list[np.ndarray], list[str], list[tuple[str, str]]]:
    """Grids and names of the ``wanted`` ids in ``docs``, in that order, and the ``(id,
    reason)`` of the malformed ones (left out with ``on_error="skip"``, else raised)."""
    grids, names, malformed = [], [], []
    bar = tqdm(
        [i for i in wanted if i in docs],
        desc="rasterising HouseExpo",
        unit="map",
        disable=not progress or len(docs) < _PROGRESS_MIN_MAPS,
    )
    for map_id in bar:
        label = f"{source}/{map_id}.json" if not is_archive else f"{source}:{map_id}.json"
        try:
            grids.append(parse_houseexpo_json(docs[map_id], cells_per_m, label))
        except MapError as err:
            if on_error == "raise":
                raise
            malformed.append((map_id, str(err)))
            continue
        names.append(map_id)
    if malformed:
        bad = [i for i, _ in malformed]
        logger.warning("skipped %d malformed HouseExpo map(s): %s", len(bad), preview_names(bad))
    return grids, names, malformed


def _save_atomically(mapset: MapSet, cache_file: Path) -> None:
    """Write ``mapset`` to ``cache_file`` through a temporary file: never a partial pack."""
    cache_file.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=cache_file.parent, suffix=".tmp")
    os.close(fd)
    try:
        mapset.save(tmp)
        os.replace(tmp, cache_file)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def load_houseexpo(
    path: str | Path,
    ids: Sequence[str] | None = None,
    *,
    id_file: str | Path | None = None,
    cells_per_m: float = 16.0,
    robot_radius_m: float = 0.2,
    on_error: OnError = "raise",
    cache_dir: str | Path | None = None,
    cache: bool = True,
    max_side_cells: int | None = None,
    progress: bool = True,
) -> MapSet:
    """Load HouseExpo maps into a :class:`MapSet`.

    Args:
        path: a directory of ``<id>.json`` files (or one holding ``json/`` or ``json.tar.gz``), or
            the ``json.tar.gz`` archive itself (read in place).
        ids: map ids to load, in this order; or ``id_file``: a split file (e.g.
            ``map_id_test.txt``); neither: every map in ``path``, sorted by id.
        cells_per_m: resolution (16 for the ``houseexpo`` preset).
        robot_radius_m: robot radius for the spawn cells.
        on_error: ``"raise"``: a bad map raises :class:`MapError`; ``"skip"``: bad maps are left
            out, logged and listed in ``MapSet.skipped`` / ``skip_reasons``. Requested ids absent
            from the data are always skipped and reported that way, never an error.
        cache_dir: where packs are cached (default :func:`default_cache_dir`).
        cache: read and write the cache.
        max_side_cells: drop maps with a side over this many cells (see :class:`MapSet`).
        progress: show a tqdm bar when reading at least 100 maps.

    Raises:
        FileNotFoundError: ``path`` or ``id_file`` does not exist.
        MapError: a bad map (with ``on_error="raise"``), an unsafe archive member (always), or no
            usable map.
    """
    if ids is not None and id_file is not None:
        raise ValueError("pass ids or id_file, not both")
    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
    path = Path(path).expanduser()
    if not path.exists():
        raise _missing_data_error(path, "no such file or directory")
    source, is_archive = _resolve_source(path)
    wanted = _wanted_ids(source, is_archive, ids, id_file)
    cache_file = None
    if cache:
        key = _cache_key(
            source,
            wanted,
            cells_per_m=float(cells_per_m),
            robot_radius_m=float(robot_radius_m),
            max_side_cells=max_side_cells,
            on_error=on_error,
        )
        cache_file = Path(cache_dir or default_cache_dir()).expanduser() / f"houseexpo-{key}.pt"
        if cache_file.is_file():
            logger.info("loading cached HouseExpo pack %s", cache_file)
            return MapSet.load(cache_file)

    docs, missing = _read_documents(source, is_archive, wanted)
    grids, names, malformed = _rasterise_documents(
        docs, wanted, source, is_archive, cells_per_m, on_error, progress
    )
    mapset = MapSet.from_grids(
        grids,
        names,
        1.0 / cells_per_m,
        robot_radius_m,
        max_side_cells=max_side_cells,
        on_error=on_error,
        skipped=[(i, f"not in {source}") for i in missing] + malformed,
    )
    if cache_file is not None:
        _save_atomically(mapset, cache_file)
    return mapset
