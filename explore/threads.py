"""The entry points' thread setting: torch's threads, which the numba kernels share.

``threads=`` (``--threads``) sets ``torch.set_num_threads``, and every numba kernel splits its
robots among that many threads too (:func:`explore.sim.kernels.over_rows`). On a quiet 2-core
machine two threads are 1.2-1.6x faster than one; beside another busy process they gain
nothing and the hinted env loses about 10% (README, "Benchmarks"). :func:`use_threads` sets
the number, logs it with ``OMP_WAIT_POLICY``, and warns when the load average shows other work
on the cores it would use.
"""

import logging
import os

import torch

logger = logging.getLogger(__name__)

#: load above the free cores that counts as another busy process: one process busy for the
#: whole minute adds about 1; a job that ended seconds ago, or this process's own start-up,
#: leaves less
BUSY_MARGIN = 0.8


def load_average() -> float | None:
    """Runnable processes, averaged over the last minute (``os.getloadavg``), or None where
    the platform has no load average."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def use_threads(threads: int) -> None:
    """Set torch's (and so the kernels') thread count to ``threads`` and log it; warn when the
    last minute's load average exceeds the ``cores - threads`` cores left free by at least
    :data:`BUSY_MARGIN` (about one process busy the whole minute on a core it would use), since
    then fewer threads are likely faster."""
    torch.set_num_threads(threads)
    logger.info(
        "torch threads %d (threads=), OMP_WAIT_POLICY=%s",
        torch.get_num_threads(),
        os.environ.get("OMP_WAIT_POLICY"),
    )
    cores, load = os.cpu_count() or 1, load_average()
    if threads > 1 and load is not None and load >= cores - threads + BUSY_MARGIN:
        logger.warning(
            "the last minute's load average is %.1f on %d cores: other work is running, and %d "
            "threads are likely slower beside it than threads=%d",
            load,
            cores,
            threads,
            max(1, cores - round(load)),
        )
