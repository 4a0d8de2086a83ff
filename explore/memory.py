"""Keep freed memory in the process instead of returning it to the OS (glibc only).

Every env step hands out fresh output tensors (the full-size ``belief`` alone is 26 MB at B=256 on
320x320 maps). With glibc's defaults such large blocks are mapped and unmapped each time, and the
kernel faults and zeroes their pages on every reuse, which makes a small write into a freshly reset
env's state and each step slower. Raising glibc's mmap and trim thresholds makes it recycle those
blocks instead. The entry points (``train.py``, ``eval.py``, ``python -m explore.bench``) call
:func:`keep_freed_memory`; a library user may call it too. It changes nothing where glibc is not
the allocator.
"""

import ctypes
import ctypes.util
import sys
from pathlib import Path

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def keep_freed_memory(mmap_threshold_bytes: int = 32 << 20) -> bool:
    """Ask glibc to serve blocks below ``mmap_threshold_bytes`` (at most 32 MiB, glibc's limit on
    64-bit) from its heap, and to trim the heap only beyond 2 GiB of free memory.

    Returns:
        True if glibc accepted both settings.
    """
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    threshold = min(mmap_threshold_bytes, 32 << 20)
    return bool(mallopt(_M_MMAP_THRESHOLD, threshold)) and bool(
        mallopt(_M_TRIM_THRESHOLD, 2**31 - 1)
    )


def peak_rss_gb() -> float | None:
    """The most resident memory this process has held so far, in GB (10^9 bytes), or None
    where the OS does not report it (``resource`` is Unix-only)."""
    try:
        import resource
    except ImportError:
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak * (1 if sys.platform == "darwin" else 1024) / 1e9  # macOS: bytes; Linux: KiB


def anonymous_rss_gb() -> float | None:
    """The anonymous memory this process holds resident now (heap and tensors; not the file
    pages it has mapped, such as a replay buffer being written with ``dumps``), in GB (10^9
    bytes), from ``/proc/self/status``; None where there is no such file (not Linux).

    :func:`peak_rss_gb` counts those file pages too: saving a 1.9 GB buffer briefly adds up to
    its size there, pages the kernel can drop at any time."""
    status = Path("/proc/self/status")
    if not status.is_file():
        return None
    for line in status.read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1]) * 1024 / 1e9  # kB
    return None
