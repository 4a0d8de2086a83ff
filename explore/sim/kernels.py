"""The ``kernel=`` switch of every component that has a compiled CPU path.

The env step (:mod:`explore.sim.fused_step`), the word window
(:mod:`explore.sim.word_window_numba`), the transforms' per-step work and the replay memory's
rebuild each have batched torch code -- the reference, and the path on every device -- and
numba kernels for the CPU that give the same results. They all take ``kernel=`` from
:data:`KERNELS` and decide with :func:`numba_serves`.

The numba kernels work one robot at a time and release the GIL, so :func:`over_rows` splits a
batch's robots among as many threads as torch may use (``torch.get_num_threads()``, the
``threads=`` setting of every entry point): each thread runs the same kernel on its own robots,
so the results are the same whatever the split.
"""

import itertools
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np
import torch

KERNELS = ("auto", "torch", "numba")
"""``kernel=`` choices: ``"torch"`` the batched torch code (any device; the reference),
``"numba"`` the compiled CPU kernels (CPU tensors only), ``"auto"`` numba on CPU, torch
elsewhere."""


def check_kernel(kernel: str) -> None:
    """ValueError unless ``kernel`` is one of :data:`KERNELS`."""
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")


def numba_serves(kernel: str, device: torch.device) -> bool:
    """Whether the numba kernels run for tensors on ``device`` under ``kernel`` (checked
    with :func:`check_kernel`); ValueError for ``"numba"`` off the CPU."""
    check_kernel(kernel)
    if kernel == "torch":
        return False
    if device.type != "cpu":
        if kernel == "numba":
            raise ValueError(f"kernel='numba' runs on CPU only, not on {device}")
        return False
    return True


#: the fewest robots a thread of :func:`over_rows` takes: below it the hand-off costs more than
#: the thread saves (a kernel call is a few microseconds a robot)
MIN_ROWS_PER_THREAD = 32

#: slices of the rows per thread that :func:`over_rows` hands out one at a time
SLICES_PER_THREAD = 4

_T = TypeVar("_T")
_Arrays = TypeVar("_Arrays", bound=tuple)
_pool: tuple[int, ThreadPoolExecutor] | None = None  # (pid that made it, the pool)
_pool_lock = threading.Lock()


def _threads_pool(workers: int) -> ThreadPoolExecutor:
    """A pool of ``workers`` threads, made anew in a forked child (whose copy of the parent's
    pool has no threads) or when ``workers`` changed."""
    global _pool
    with _pool_lock:
        if _pool is None or _pool[0] != os.getpid() or _pool[1]._max_workers != workers:
            if _pool is not None and _pool[0] == os.getpid():
                _pool[1].shutdown(wait=False)
            _pool = (os.getpid(), ThreadPoolExecutor(workers, thread_name_prefix="explore-rows"))
        return _pool[1]


def over_rows(num: int, run: Callable[[slice], _T], threads: int | None = None) -> list[_T]:
    """``run(rows)`` over contiguous slices ``rows`` that cover ``range(num)`` in order;
    returns their results in that order.

    ``run`` must touch only its own rows' data (a GIL-free numba kernel on the slices of its
    arrays), so the threads run side by side and the result is the same whatever the split.
    ``threads`` defaults to ``torch.get_num_threads()``; each thread takes at least
    :data:`MIN_ROWS_PER_THREAD` robots, so small batches run in one call on this thread.
    The rows are cut into :data:`SLICES_PER_THREAD` slices a thread, which the threads take
    one at a time, so that a thread the OS holds back (another process on its core) leaves
    its share to the others instead of keeping them waiting."""
    threads = torch.get_num_threads() if threads is None else threads
    parts = max(1, min(threads, num // MIN_ROWS_PER_THREAD))
    if parts == 1:
        return [run(slice(0, num))]
    count = min(parts * SLICES_PER_THREAD, num)
    bounds = [num * k // count for k in range(count + 1)]
    results: list = [None] * count
    order = itertools.count()  # next() is atomic under the GIL

    def take() -> None:
        while (k := next(order)) < count:
            results[k] = run(slice(bounds[k], bounds[k + 1]))

    pool = _threads_pool(parts - 1)
    others = [pool.submit(take) for _ in range(parts - 1)]
    take()
    for future in others:
        future.result()
    return results


def rows_of(arrays: _Arrays, rows: slice) -> _Arrays:
    """A structured kernel argument (a ``NamedTuple``) for the robots ``rows``: each numpy
    array field cut to ``rows`` along its first axis, the other fields (scalars) as they are.
    Such a structure holds per-robot arrays only (robots first); what every robot shares
    goes in another argument."""
    return type(arrays)(*(x[rows] if isinstance(x, np.ndarray) else x for x in arrays))
