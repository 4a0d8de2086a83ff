"""The houses the predictor learns from and is scored on, and the guard on the test split.

Training houses: HouseExpo's official train split (``train_id_file``) less the validation list
(``val_id_file``, ``small_medium_train_200``); validation houses: that list, which chooses
checkpoints and carries the held-out score. The official test split (``map_id_test``, which
holds ``small_medium_test_100``) is refused: it is kept for final evaluations. Procedural plans
(two disjoint seeds) stand in when HouseExpo is not downloaded.
"""

from dataclasses import dataclass

import numpy as np

from explore.maps import MapSet, load_houseexpo, procedural_mapset, read_ids
from explore.sim import SimParams

SOURCES = ("procedural", "houseexpo")
SPLITS = ("train", "val")
TEST_ID_FILE = "map_id_test"
"""HouseExpo's official test split: never used by the predictor."""


@dataclass
class HouseSettings:
    """Which houses make the training and validation pairs.

    Attributes:
        source: ``"procedural"`` or ``"houseexpo"``.
        houseexpo_path: HouseExpo's ``json.tar.gz`` (or its ``json/`` directory).
        train_id_file, val_id_file: id lists (shipped names or files); the training houses are
            ``train_id_file`` less ``val_id_file``.
        num_train_houses, num_val_houses: keep this many (None: all); the training ids are
            shuffled with ``seed`` first, the validation ids keep their order.
        max_side_cells: HouseExpo maps with a longer side are left out.
        procedural_train_maps, procedural_val_maps: plans per split (procedural source); the
            splits use the seeds ``seed`` and ``seed + 1``.
        seed: the shuffle of the training ids and the procedural seeds.
    """

    source: str = "procedural"
    houseexpo_path: str = "data/houseexpo/json.tar.gz"
    train_id_file: str = "map_id_train"
    val_id_file: str = "small_medium_train_200"
    num_train_houses: int | None = None
    num_val_houses: int | None = None
    max_side_cells: int = 320
    procedural_train_maps: int = 64
    procedural_val_maps: int = 16
    seed: int = 0

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"HouseSettings.source must be one of {SOURCES}, got {self.source!r}")
        for name in ("num_train_houses", "num_val_houses"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"HouseSettings.{name} must be >= 1 or None, got {value}")
        for name in ("procedural_train_maps", "procedural_val_maps", "max_side_cells"):
            if getattr(self, name) < 1:
                raise ValueError(f"HouseSettings.{name} must be >= 1, got {getattr(self, name)}")


def refuse_test_ids(ids: list[str], id_file: str) -> None:
    """Raise ValueError when any of ``ids`` (from ``id_file``) belongs to HouseExpo's test
    split."""
    test = set(read_ids(TEST_ID_FILE))
    clash = [i for i in ids if i in test]
    if clash:
        raise ValueError(
            f"{id_file!r} holds {len(clash)} ids of HouseExpo's test split ({TEST_ID_FILE}, e.g. "
            f"{clash[0]}): the map predictor never trains or chooses settings on test houses; "
            f"use the train split (map_id_train) and the validation list small_medium_train_200"
        )


def split_ids(settings: HouseSettings, split: str) -> list[str]:
    """The HouseExpo ids of ``split`` (``"train"`` or ``"val"``), checked against the test
    split."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    val = read_ids(settings.val_id_file)
    refuse_test_ids(val, settings.val_id_file)
    if split == "val":
        return val[: settings.num_val_houses]
    train = read_ids(settings.train_id_file)
    refuse_test_ids(train, settings.train_id_file)
    held_out = set(val)
    train = [i for i in train if i not in held_out]
    order = np.random.default_rng(settings.seed).permutation(len(train))
    return [train[i] for i in order[: settings.num_train_houses]]


def load_houses(settings: HouseSettings, split: str, params: SimParams) -> MapSet:
    """The :class:`MapSet` of ``split`` at the resolution of ``params``."""
    common = dict(cells_per_m=params.cells_per_m, robot_radius_m=params.robot_radius_m)
    if settings.source == "procedural":
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        train = split == "train"
        num = settings.procedural_train_maps if train else settings.procedural_val_maps
        return procedural_mapset(num, seed=settings.seed + (0 if train else 1), **common)
    return load_houseexpo(
        settings.houseexpo_path,
        split_ids(settings, split),
        max_side_cells=settings.max_side_cells,
        on_error="skip",
        **common,
    )
