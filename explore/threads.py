"""The entry points' thread setting: torch's threads, which the numba kernels share.

``threads=`` (``--threads``) sets ``torch.set_num_threads``, and every numba kernel splits its
robots among that many threads too (:func:`explore.sim.kernels.over_rows`). Beside another
busy process, more threads than the free cores gain nothing. :func:`use_threads` sets the
number, logs it with ``OMP_WAIT_POLICY``, and warns when other work holds the cores it would
use (:func:`busy_warning`).
"""

import logging
import os

import torch

logger = logging.getLogger(__name__)

#: load beyond the free cores that counts as other work on ours: a process busy for the whole
#: last minute adds about 1 to the load average; short jobs, or one that ended seconds ago,
#: add less and are no reason to run fewer threads
BUSY_MARGIN = 1.0


def load_average() -> float | None:
    """Runnable processes, averaged over the last minute (``os.getloadavg``), or None where
    the platform has no load average."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def own_load() -> float:
    """This process's own share of the last minute's load average at start-up: the CPU time
    it has used so far (all its threads, within its first minute) over a minute."""
    times = os.times()
    return (times.user + times.system) / 60


def busy_warning(threads: int, cores: int, load: float | None, own: float) -> str | None:
    """The warning to give when ``threads`` threads on ``cores`` cores would share them with
    other work, else None. Other work is the ``load`` average less this process's ``own``
    share; it holds our cores when it exceeds the ``cores - threads`` cores we leave free by
    :data:`BUSY_MARGIN` (one process busy the whole minute). One thread is never warned about
    (there is nothing fewer to suggest)."""
    if threads <= 1 or load is None:
        return None
    others = max(load - own, 0.0)
    if others < cores - threads + BUSY_MARGIN:
        return None
    fewer = max(1, min(threads - 1, cores - round(others)))
    return (
        f"other work holds the cores: the last minute's load average is {load:.1f} on {cores} "
        f"cores ({others:.1f} of it not this process), so {threads} threads are likely slower "
        f"than threads={fewer}"
    )


def use_threads(threads: int) -> None:
    """Set torch's (and so the kernels') thread count to ``threads``, log it, and log
    :func:`busy_warning` when there is one."""
    torch.set_num_threads(threads)
    logger.info(
        "torch threads %d (threads=), OMP_WAIT_POLICY=%s",
        torch.get_num_threads(),
        os.environ.get("OMP_WAIT_POLICY"),
    )
    warning = busy_warning(threads, os.cpu_count() or 1, load_average(), own_load())
    if warning is not None:
        logger.warning(warning)
