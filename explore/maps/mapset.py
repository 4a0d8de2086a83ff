"""A set of world maps packed into one tensor, with what the simulator needs about each map.

:class:`MapSet` holds ``N`` occupancy grids (``FREE`` / ``OCCUPIED`` from :mod:`explore.contract`)
in one ``[N, H, W]`` uint8 tensor, plus per-map facts computed once at load time: true sizes,
free-cell counts, the cells where a robot may start and the coverage denominator.

Canvas policy
-------------
* Each map sits at the top-left corner of the canvas (map cell ``(r, c)`` is canvas cell
  ``(r, c)``); the rest of the canvas is ``OCCUPIED``.
* The canvas is the largest height and the largest width in the set, each rounded up to a multiple
  of 8 cells. One huge map therefore inflates the memory of the whole pack: pass
  ``max_side_cells`` to drop maps with a side over the limit. Dropped maps are logged (a
  ``logging`` warning with their count and names) and recorded in :attr:`MapSet.skipped` with the
  reason in :attr:`MapSet.skip_reasons`.
* Every map must be enclosed: its outermost ring of cells must be ``OCCUPIED``, so that nothing
  in the simulator can leave a map through its edge.

Start cells and coverage
------------------------
The robot fits at a cell when every cell of its footprint
(:func:`explore.sim.geometry.disc_offsets` of ``robot_radius_m / cell_size_m`` cells) is ``FREE``.
The map's *main region* is the largest 4-connected component of that robot-fits mask (ties go to
the component met first in row-major order); the spawn cells are the cells of the main region.
The coverage denominator, :attr:`MapSet.component_free_cells`, is the number of ``FREE`` cells of
the 4-connected free component of the occupancy that contains the main region. A map where the
robot fits nowhere raises :class:`MapError` (or is skipped with ``on_error="skip"``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from scipy import ndimage

from explore.contract import FREE, OCCUPIED
from explore.maps.errors import MapError
from explore.sim.geometry import disc_offsets
from explore.sim.grid import unpack_cells

__all__ = ["MapSet", "MapStats", "analyse_grid", "robot_fit_mask"]

logger = logging.getLogger(__name__)

OnError = Literal["raise", "skip"]
CANVAS_MULTIPLE = 8
_SAVE_FORMAT = 2  # 2: bit-packed occupancy and spawn cells


def preview_names(names: Sequence[str], limit: int = 10) -> str:
    """Up to ``limit`` names, comma-separated, then how many more (for log messages)."""
    shown = ", ".join(names[:limit])
    more = len(names) - limit
    return f"{shown}, ... ({more} more; see MapSet.skipped)" if more > 0 else shown


def robot_fit_mask(free: np.ndarray, radius_cells: float) -> np.ndarray:
    """Where the robot disc fits: every footprint cell is free.

    Args:
        free: ``[H, W]`` bool, True on free cells. Cells beyond the grid count as not free.
        radius_cells: robot radius in cells.

    Returns:
        ``[H, W]`` bool. Equal to ``scipy.ndimage.binary_erosion`` of ``free`` by the disc
        footprint with ``border_value=0``, computed as an AND of shifted views (about 10x faster).
    """
    offsets = disc_offsets(radius_cells)
    pad = int(np.abs(offsets).max())
    h, w = free.shape
    padded = np.pad(free, pad, constant_values=False)
    fits = free.copy()
    for dr, dc in offsets[1:]:
        fits &= padded[pad + dr : pad + dr + h, pad + dc : pad + dc + w]
    return fits


@dataclass(frozen=True)
class MapStats:
    """What :func:`analyse_grid` finds about one map.

    Attributes:
        free_cells: number of FREE cells.
        spawn_bits: ``[H, ceil(W / 8)]`` uint8 the cells of the main region, one bit per cell
            (``np.packbits(..., axis=-1, bitorder="little")`` of the map's ``[H, W]`` mask).
        component_free_cells: FREE cells of the free component containing the main region.
    """

    free_cells: int
    spawn_bits: np.ndarray
    component_free_cells: int


def analyse_grid(grid: np.ndarray, radius_cells: float, name: str = "map") -> MapStats:
    """Validate one occupancy grid and find its main region (see the module docstring).

    Args:
        grid: ``[H, W]`` uint8 grid of FREE / OCCUPIED.
        radius_cells: robot radius in cells.
        name: map name used in error messages.

    Raises:
        MapError: wrong shape or values, free cells on the outer ring, or no place where the
            robot fits.
    """
    if grid.ndim != 2 or min(grid.shape) < 1:
        raise MapError(f"{name}: expected a 2D grid, got shape {tuple(grid.shape)}")
    bad = (grid != FREE) & (grid != OCCUPIED)
    if bad.any():
        raise MapError(
            f"{name}: grid values must be FREE={FREE} or OCCUPIED={OCCUPIED}, "
            f"found {np.unique(grid[bad]).tolist()}"
        )
    free = grid == FREE
    if free[0].any() or free[-1].any() or free[:, 0].any() or free[:, -1].any():
        raise MapError(f"{name}: free cells on the map border; pad the map with OCCUPIED")
    fits = robot_fit_mask(free, radius_cells)
    fit_labels, n_fit = ndimage.label(fits)
    if n_fit == 0:
        raise MapError(
            f"{name}: the robot (radius {radius_cells:g} cells) fits nowhere in the map "
            f"({int(free.sum())} free cells)"
        )
    main = int(np.argmax(np.bincount(fit_labels.ravel())[1:])) + 1
    spawn = fit_labels == main
    free_labels, _ = ndimage.label(free)
    component = free_labels.ravel()[np.argmax(spawn)]
    return MapStats(
        free_cells=int(free.sum()),
        spawn_bits=np.packbits(spawn, axis=-1, bitorder="little"),
        component_free_cells=int(np.count_nonzero(free_labels == component)),
    )


@dataclass(frozen=True, eq=False)
class MapSet:
    """``N`` world maps packed on a common canvas (policy in the module docstring).

    Attributes:
        occupancy_bits: ``[N, H, W / 8]`` uint8, one bit per cell (1: OCCUPIED, 0: FREE), cell
            ``(r, 8 k + j)`` in bit ``j`` of byte ``k`` of row ``r``; map ``i`` at the top-left,
            padded with OCCUPIED. :attr:`occupancy` and :meth:`occupancy_of` unpack it.
        sizes: ``[N, 2]`` int64 true ``(height, width)`` of each map, in cells.
        free_cells: ``[N]`` int64 FREE cells of each map.
        spawn_bits: ``[N, H, W / 8]`` uint8 the cells of each map's main region (where the
            robot disc fits), packed like ``occupancy_bits``; :meth:`spawn_cells_of` lists them.
        spawn_row_ends: ``[N, H]`` int32 spawn cells of each map in canvas rows ``0 .. r``
            (a running count; ``[:, -1]`` is each map's total), which lets
            :func:`explore.sim.spawn.draw_starts` find the ``k``-th spawn cell without listing
            them. Bits and counts take about 27 KB per 320 x 320 canvas, a tenth of the
            cell list (21,000 int64 per HouseExpo map) they replace.
        component_free_cells: ``[N]`` int64 FREE cells of the free component that contains the
            main region (the coverage denominator); ``<= free_cells``.
        cell_size_m: edge of one cell in metres.
        robot_radius_m: robot radius in metres used for the spawn cells.
        names: ``N`` map names.
        skipped: names of the maps that were asked for but left out (bad, too big, missing).
        skip_reasons: one reason per entry of ``skipped``, same order.
    """

    occupancy_bits: torch.Tensor
    sizes: torch.Tensor
    free_cells: torch.Tensor
    spawn_bits: torch.Tensor
    spawn_row_ends: torch.Tensor
    component_free_cells: torch.Tensor
    cell_size_m: float
    robot_radius_m: float
    names: tuple[str, ...]
    skipped: tuple[str, ...] = ()
    skip_reasons: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        bits = self.occupancy_bits
        if bits.ndim != 3 or bits.dtype != torch.uint8:
            raise ValueError(f"occupancy_bits must be [N, H, W / 8] uint8, got {bits.shape}")
        n, height = bits.shape[:2]
        if (
            len(self.names) != n
            or self.sizes.shape != (n, 2)
            or self.spawn_bits.shape != bits.shape
            or self.spawn_row_ends.shape != (n, height)
        ):
            raise ValueError("names, sizes and the spawn tables must match the maps")
        if len(self.skipped) != len(self.skip_reasons):
            raise ValueError("skipped and skip_reasons must have the same length")

    def __len__(self) -> int:
        return self.occupancy_bits.shape[0]

    @property
    def height(self) -> int:
        """Canvas height in cells."""
        return self.occupancy_bits.shape[1]

    @property
    def width(self) -> int:
        """Canvas width in cells."""
        return self.occupancy_bits.shape[2] * 8

    def occupancy_of(self, index: torch.Tensor | Sequence[int]) -> torch.Tensor:
        """``[K, H, W]`` uint8 FREE / OCCUPIED canvases of the maps at ``index`` ``[K]``."""
        bits = unpack_cells(self.occupancy_bits[torch.as_tensor(index, device=self.device)])
        return torch.where(bits, OCCUPIED, FREE).to(torch.uint8)

    @property
    def occupancy(self) -> torch.Tensor:
        """``[N, H, W]`` uint8 FREE / OCCUPIED canvases of every map: ``N * H * W`` bytes
        (2.5 GB for 24,000 HouseExpo maps), so for a few maps use :meth:`occupancy_of`."""
        return self.occupancy_of(torch.arange(len(self), device=self.device))

    def spawn_cells_of(self, index: int) -> torch.Tensor:
        """``[S]`` int64 flat canvas indices ``r * W + c`` of map ``index``'s spawn cells,
        ascending."""
        return torch.nonzero(unpack_cells(self.spawn_bits[index]).flatten())[:, 0]

    @property
    def device(self) -> torch.device:
        return self.occupancy_bits.device

    def to(self, device: torch.device | str) -> MapSet:
        """A copy with every tensor on ``device``."""
        return dataclasses.replace(self, **{k: v.to(device) for k, v in self._tensors().items()})

    def subset(self, indices: Sequence[int] | torch.Tensor) -> MapSet:
        """The maps at ``indices`` (in that order, repeats allowed), on the same canvas."""
        idx = torch.as_tensor(indices, dtype=torch.int64).reshape(-1)
        n = len(self)
        if idx.numel() and (idx.min() < -n or idx.max() >= n):
            raise IndexError(f"subset indices out of range for {n} maps")
        idx = (idx % max(n, 1)).to(self.device)
        return dataclasses.replace(
            self,
            **{k: v[idx] for k, v in self._tensors().items()},
            names=tuple(self.names[i] for i in idx.tolist()),
        )

    def grid(self, index: int) -> np.ndarray:
        """Map ``index`` cut to its true size: ``[h, w]`` uint8 numpy array."""
        h, w = self.sizes[index].tolist()
        return self.occupancy_of([index])[0, :h, :w].cpu().numpy()

    def _tensors(self) -> dict[str, torch.Tensor]:
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), torch.Tensor)
        }

    def save(self, path: str | Path) -> None:
        """Write the set to ``path`` with :func:`torch.save` (plain tensors and metadata only)."""
        payload = {k: v.cpu() for k, v in self._tensors().items()}
        payload["meta"] = {
            "format": _SAVE_FORMAT,
            "cell_size_m": self.cell_size_m,
            "robot_radius_m": self.robot_radius_m,
            "names": list(self.names),
            "skipped": list(self.skipped),
            "skip_reasons": list(self.skip_reasons),
        }
        torch.save(payload, path)

    @classmethod
    def load(cls, path: str | Path, map_location: torch.device | str = "cpu") -> MapSet:
        """Read a set written by :meth:`save` (``torch.load(weights_only=True)``)."""
        payload = torch.load(path, map_location=map_location, weights_only=True)
        meta = payload.pop("meta")
        if meta.get("format") != _SAVE_FORMAT:
            raise ValueError(f"{path}: unsupported MapSet format {meta.get('format')!r}")
        return cls(
            **payload,
            cell_size_m=float(meta["cell_size_m"]),
            robot_radius_m=float(meta["robot_radius_m"]),
            names=tuple(meta["names"]),
            skipped=tuple(meta["skipped"]),
            skip_reasons=tuple(meta["skip_reasons"]),
        )

    @classmethod
    def from_grids(
        cls,
        grids: Sequence[np.ndarray],
        names: Sequence[str],
        cell_size_m: float,
        robot_radius_m: float,
        *,
        max_side_cells: int | None = None,
        on_error: OnError = "raise",
        skipped: Sequence[tuple[str, str]] = (),
    ) -> MapSet:
        """Pack occupancy grids into a :class:`MapSet`.

        Args:
            grids: ``N`` arrays ``[h_i, w_i]`` of FREE / OCCUPIED (any integer dtype).
            names: ``N`` map names.
            cell_size_m: cell edge in metres.
            robot_radius_m: robot radius in metres (footprint ``disc_offsets(radius / cell)``).
            max_side_cells: drop maps whose height or width exceeds this many cells.
            on_error: ``"raise"``: a bad map raises :class:`MapError`; ``"skip"``: it is left
                out, logged and listed in ``skipped``.
            skipped: ``(name, reason)`` pairs left out earlier (e.g. by a loader), carried into
                the report.

        Raises:
            MapError: a bad map with ``on_error="raise"``, or no usable map at all.
        """
        if len(grids) != len(names):
            raise ValueError(f"got {len(grids)} grids but {len(names)} names")
        if on_error not in ("raise", "skip"):
            raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
        if not (cell_size_m > 0 and math.isfinite(cell_size_m)):
            raise ValueError(f"cell_size_m must be a positive number, got {cell_size_m}")
        if not (robot_radius_m >= 0 and math.isfinite(robot_radius_m)):
            raise ValueError(f"robot_radius_m must be >= 0, got {robot_radius_m}")
        skips = [(str(n), str(r)) for n, r in skipped]
        kept, dropped = _usable_maps(
            grids, names, robot_radius_m / cell_size_m, max_side_cells, on_error
        )
        skips += dropped
        if not kept:
            raise MapError(f"no usable map among {len(grids)} (skipped: {len(skips)})")
        occupancy_bits, spawn_bits, spawn_row_ends = _pack(kept)
        return cls(
            occupancy_bits=torch.from_numpy(occupancy_bits),
            sizes=torch.tensor([g.shape for _, g, _ in kept], dtype=torch.int64),
            free_cells=torch.tensor([s.free_cells for *_, s in kept], dtype=torch.int64),
            spawn_bits=torch.from_numpy(spawn_bits),
            spawn_row_ends=torch.from_numpy(spawn_row_ends),
            component_free_cells=torch.tensor(
                [s.component_free_cells for *_, s in kept], dtype=torch.int64
            ),
            cell_size_m=float(cell_size_m),
            robot_radius_m=float(robot_radius_m),
            names=tuple(n for n, _, _ in kept),
            skipped=tuple(n for n, _ in skips),
            skip_reasons=tuple(r for _, r in skips),
        )


_Kept = tuple[str, np.ndarray, MapStats]


def _usable_maps(
    grids: Sequence[np.ndarray],
    names: Sequence[str],
    radius_cells: float,
    max_side_cells: int | None,
    on_error: OnError,
) -> tuple[list[_Kept], list[tuple[str, str]]]:
    """The maps :meth:`MapSet.from_grids` keeps, as ``(name, uint8 grid, stats)``, and the
    ``(name, reason)`` of those it drops (too big, or bad with ``on_error="skip"``), logged."""
    too_big: list[str] = []
    bad: list[str] = []
    skips: list[tuple[str, str]] = []
    kept: list[_Kept] = []
    for grid, name in zip(grids, names, strict=True):
        grid = np.asarray(grid)
        if max_side_cells is not None and grid.ndim == 2 and max(grid.shape) > max_side_cells:
            too_big.append(name)
            skips.append((name, f"side {max(grid.shape)} cells > max_side_cells"))
            continue
        try:
            stats = analyse_grid(grid, radius_cells, name)
        except MapError as err:
            if on_error == "raise":
                raise
            bad.append(name)
            skips.append((name, str(err)))
            continue
        kept.append((name, grid.astype(np.uint8, copy=False), stats))
    if too_big:
        logger.warning(
            "dropped %d map(s) with a side over max_side_cells=%d: %s",
            len(too_big),
            max_side_cells,
            preview_names(too_big),
        )
    if bad:
        logger.warning("skipped %d bad map(s): %s", len(bad), preview_names(bad))
    return kept, skips


def _pack(kept: Sequence[_Kept]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The canvas policy: the kept maps' ``[N, H, W / 8]`` occupancy and spawn bits and their
    ``[N, H]`` int32 running spawn counts per row (:class:`MapSet`'s attributes)."""
    height = _round_up(max(g.shape[0] for _, g, _ in kept))
    width = _round_up(max(g.shape[1] for _, g, _ in kept))
    occupancy = np.zeros((len(kept), height, width // 8), dtype=np.uint8)
    spawn = np.zeros_like(occupancy)
    row_ends = np.zeros((len(kept), height), dtype=np.int32)
    canvas = np.empty((height, width), dtype=bool)
    for i, (_, g, stats) in enumerate(kept):
        h, w = g.shape
        canvas[:] = True
        canvas[:h, :w] = g == OCCUPIED
        occupancy[i] = np.packbits(canvas, axis=-1, bitorder="little")
        canvas[:] = False
        canvas[:h, :w] = np.unpackbits(stats.spawn_bits, axis=-1, count=w, bitorder="little")
        spawn[i] = np.packbits(canvas, axis=-1, bitorder="little")
        row_ends[i] = np.cumsum(canvas.sum(1))
    return occupancy, spawn, row_ends


def _round_up(n: int) -> int:
    return -(-n // CANVAS_MULTIPLE) * CANVAS_MULTIPLE
