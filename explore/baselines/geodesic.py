"""Chamfer geodesic distances over known free cells, grown on demand (numba, one row at a time).

Distances are in fifths of a cell: 5 per side step, 7 per diagonal step between cells whose two
shared neighbours are free too. :func:`geodesic` computes a whole field; the planners' search
opens one (:func:`field_open`) and reads it cell by cell (:func:`field_value`), which grows it
only as far as those reads need, and can save and restore it (:func:`field_save`,
:func:`field_restore`).
"""

from typing import NamedTuple

import numba
import numpy as np

from explore.contract import FREE

SIDE = 5
"""Chamfer cost of a side step, in fifths of a cell (:func:`geodesic`)."""
DIAGONAL = 7
"""Chamfer cost of a diagonal step, in fifths of a cell."""
FAR = np.int32(2**30)
"""Geodesic distance of cells the field did not reach."""

_BUCKETS = 8  # a circular bucket per distance, more than the longest step (DIAGONAL)
FIELD_META = 7 + _BUCKETS
"""Length of a geodesic field's ``meta`` array (:func:`field_open`)."""


class GeodesicField(NamedTuple):
    """A chamfer geodesic field grown on demand (:func:`field_open`), over maps of ``H * W``
    cells.

    Attributes:
        dist: ``[H * W]`` int32 tentative distances, :data:`FAR` where not reached yet.
        buckets: ``[_BUCKETS, H * W]`` int32 the cells waiting at each distance (a cell enters
            a bucket at most once per distance).
        touched: ``[H * W]`` int64 the cells whose ``dist`` was set.
        meta: ``[FIELD_META]`` int64: cells waiting, stop bound (:data:`FAR` until the stop
            cell is settled), touched count, stop cell, slack, directed, the distance being
            settled, then the size of each bucket.
    """

    dist: np.ndarray
    buckets: np.ndarray
    touched: np.ndarray
    meta: np.ndarray


@numba.njit(cache=True, nogil=True)
def field_scratch(cells: int) -> GeodesicField:
    """An empty :class:`GeodesicField` for maps of ``cells`` cells."""
    return GeodesicField(
        np.full(cells, FAR, dtype=np.int32),
        np.empty((_BUCKETS, cells), dtype=np.int32),
        np.empty(cells, dtype=np.int64),
        np.zeros(FIELD_META, dtype=np.int64),
    )


@numba.njit(cache=True, nogil=True)
def field_open(
    sources: np.ndarray, directed: bool, stop_cell: int, slack: int, field: GeodesicField
) -> None:
    """Start the chamfer geodesic field of ``sources`` (``[S]`` int64 flat cells at distance 0;
    ``directed``, ``stop_cell``, ``slack``: :func:`geodesic`), to be grown on demand by
    :func:`field_value`; forgets the previous field held in the same scratch.

    The field grows as Dijkstra's algorithm with a bucket queue (Dial's): chamfer distances
    are integers and a step adds at most :data:`DIAGONAL`, so the cells waiting to be settled
    lie in ``_BUCKETS`` circular buckets, one per distance. ``field`` is the scratch it is
    grown in (:func:`field_scratch` before the first call).
    """
    dist, buckets, touched, meta = field
    for i in range(meta[2]):
        dist[touched[i]] = FAR
    meta[7:] = 0
    count = 0
    for s in sources:
        if dist[s] != 0:
            dist[s] = 0
            touched[count] = s
            count += 1
            buckets[0, meta[7]] = s
            meta[7] += 1
    meta[0], meta[1], meta[2] = count, FAR, count
    meta[3], meta[4], meta[5], meta[6] = stop_cell, slack, directed, 0


@numba.njit(cache=True, nogil=True)
def _field_grow(belief: np.ndarray, fits: np.ndarray, until: int, field: GeodesicField) -> None:
    """Settle the field's cells in order of distance until the next distance is at least
    ``until``, beyond the stop bound, or no cell waits (:func:`geodesic`)."""
    height, width = belief.shape
    dist, buckets, touched, meta = field
    waiting, bound, count, stop_cell, directed, d = (
        meta[0],
        meta[1],
        meta[2],
        meta[3],
        meta[5],
        meta[6],
    )
    while waiting > 0:
        slot = d % _BUCKETS
        if meta[7 + slot] == 0:
            d += 1
            continue
        if d >= until or d > bound:
            break
        while meta[7 + slot] > 0:  # a step adds at least SIDE: this bucket only shrinks
            meta[7 + slot] -= 1
            waiting -= 1
            cell = np.int64(buckets[slot, meta[7 + slot]])
            if d != dist[cell]:
                continue
            if cell == stop_cell:
                bound = 2 * d + meta[4]
            r, c = cell // width, cell % width
            open_from = fits[r, c] or d == 0 or not directed  # d == 0: a source
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    if dr == 0 and dc == 0:
                        continue
                    rr, cc = r + dr, c + dc
                    if rr < 0 or rr >= height or cc < 0 or cc >= width or belief[rr, cc] != FREE:
                        continue
                    if not open_from and fits[rr, cc]:
                        continue
                    if dr != 0 and dc != 0:
                        if belief[r, cc] != FREE or belief[rr, c] != FREE:
                            continue
                        nd = d + DIAGONAL
                    else:
                        nd = d + SIDE
                    nb = rr * width + cc
                    if nd < dist[nb]:
                        if dist[nb] == FAR:
                            touched[count] = nb
                            count += 1
                        dist[nb] = nd
                        to = 7 + nd % _BUCKETS
                        buckets[nd % _BUCKETS, meta[to]] = nb
                        meta[to] += 1
                        waiting += 1
        d += 1
    meta[0], meta[1], meta[2], meta[6] = waiting, bound, count, d


@numba.njit(cache=True, nogil=True)
def field_value(belief: np.ndarray, fits: np.ndarray, cell: int, field: GeodesicField) -> int:
    """The field's distance at flat ``cell``, exactly as :func:`geodesic` gives it (fifths of a
    cell; :data:`FAR` where not reached or beyond the stop bound), growing the field as far as
    that needs: once the next cell to settle is no nearer than ``cell``, ``cell`` is final."""
    dist = field.dist
    while True:
        d = dist[cell]
        _field_grow(belief, fits, d, field)
        if dist[cell] == d:
            break
    return dist[cell] if dist[cell] <= field.meta[1] else FAR


@numba.njit(cache=True, nogil=True)
def field_bound(belief: np.ndarray, fits: np.ndarray, field: GeodesicField) -> int:
    """Settle the stop cell and return the stop bound ``2 d(stop cell) + slack`` (:data:`FAR`
    when the stop cell is not reached): the bound of :func:`geodesic`, from then on in force."""
    meta = field.meta
    d = field_value(belief, fits, meta[3], field)
    if meta[1] == FAR and d < FAR:
        meta[1] = 2 * d + meta[4]
    return meta[1]


@numba.njit(cache=True, nogil=True)
def field_save(
    field: GeodesicField, saved_cells: np.ndarray, saved_dist: np.ndarray, saved_meta: np.ndarray
) -> bool:
    """Copy the field held in the scratch (:func:`field_open`) into ``saved_cells``,
    ``saved_dist`` (``[C]`` int32: its reached cells and their distances) and ``saved_meta``
    (``[FIELD_META]`` int64), for :func:`field_restore`; False (nothing saved) when it has
    reached more than ``C`` cells."""
    dist, touched, meta = field.dist, field.touched, field.meta
    count = meta[2]
    if count > saved_cells.shape[0]:
        return False
    for i in range(count):
        saved_cells[i] = touched[i]
        saved_dist[i] = dist[touched[i]]
    saved_meta[:] = meta
    return True


@numba.njit(cache=True, nogil=True)
def field_restore(
    stop_cell: int,
    saved_cells: np.ndarray,
    saved_dist: np.ndarray,
    saved_meta: np.ndarray,
    field: GeodesicField,
) -> None:
    """Put a field saved by :func:`field_save` back into the scratch, as if just opened with
    the same sources on the same map but stopped at ``stop_cell``: its settled cells stay
    settled (their distances do not depend on the stop cell), the cells that were waiting
    wait again, and the stop bound is unknown until :func:`field_bound`."""
    dist, buckets, touched, meta = field
    for i in range(meta[2]):
        dist[touched[i]] = FAR
    count, level = saved_meta[2], saved_meta[6]
    meta[7:] = 0
    waiting = 0
    for i in range(count):
        cell, d = np.int64(saved_cells[i]), saved_dist[i]
        touched[i] = cell
        dist[cell] = d
        if d >= level:  # not settled yet
            slot = d % _BUCKETS
            buckets[slot, meta[7 + slot]] = cell
            meta[7 + slot] += 1
            waiting += 1
    meta[0], meta[1], meta[2], meta[3] = waiting, FAR, count, stop_cell
    meta[4], meta[5], meta[6] = saved_meta[4], saved_meta[5], level


@numba.njit(cache=True, nogil=True)
def geodesic(
    belief: np.ndarray,
    fits: np.ndarray,
    sources: np.ndarray,
    directed: bool,
    stop_cell: int,
    slack: int,
) -> np.ndarray:
    """Chamfer geodesic distance (fifths of a cell) over known free cells from ``sources``.

    Args:
        belief: ``[H, W]`` uint8; fits: ``[H, W]`` bool
            (:func:`~explore.baselines.map_layers.update_layers`).
        sources: ``[S]`` int64 flat cells at distance 0.
        directed: path distances of the robot: from a cell where the disc fits (or a source)
            any free neighbour may follow, from any other free cell only free cells where the
            disc does not fit either (a path may end in a gap too narrow for the robot, not go
            through it).
        stop_cell: once this flat cell is settled, stop at ``2 d(stop_cell) + slack`` (-1: run
            to the end).

    Returns:
        ``[H * W]`` int32, :data:`FAR` where not reached (and beyond the stop bound).
    """
    cells = belief.size
    field = field_scratch(cells)
    field_open(sources, directed, stop_cell, slack, field)
    _field_grow(belief, fits, FAR + 1, field)
    dist, bound = field.dist, field.meta[1]
    if bound < FAR:
        for i in range(cells):
            if dist[i] > bound:
                dist[i] = FAR
    return dist
