"""The allocator setting the entry points use is accepted by glibc; the memory figures a run
logs count what they say."""

import os
import platform
from pathlib import Path

import pytest
import torch

from explore.memory import anonymous_rss_gb, keep_freed_memory, peak_rss_gb


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_glibc_accepts_the_thresholds_and_large_tensors_still_allocate():
    assert keep_freed_memory()
    big = torch.ones(40 << 20, dtype=torch.uint8)  # above the mmap threshold
    assert int(big.sum()) == 40 << 20


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs Linux /proc")
def test_peak_rss_covers_memory_just_touched():
    """After touching more memory than the old peak, the peak is at least the resident size."""
    page = os.sysconf("SC_PAGE_SIZE")
    resident = int(Path("/proc/self/statm").read_text().split()[1]) * page / 1e9
    extra = max(peak_rss_gb() - resident, 0.0) + 0.1
    block = torch.ones(int(extra * 1e9), dtype=torch.uint8)
    resident = int(Path("/proc/self/statm").read_text().split()[1]) * page / 1e9
    assert int(block[::4096].sum()) == block[::4096].numel()
    assert peak_rss_gb() >= resident * 0.99


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_anonymous_rss_counts_tensors_and_not_a_file_mapped_from_disk(tmp_path):
    before = anonymous_rss_gb()
    block = torch.ones(200 << 20, dtype=torch.uint8)  # 0.21 GB of anonymous pages
    held = anonymous_rss_gb()
    assert held - before >= 0.9 * block.numel() / 1e9
    path = tmp_path / "dump.bin"
    path.write_bytes(bytes(100 << 20))
    mapped = torch.from_file(str(path), shared=True, size=100 << 20, dtype=torch.uint8)
    assert int(mapped[::4096].sum()) == 0  # every page of the file read, so resident
    assert anonymous_rss_gb() - held < 0.05  # file pages are not anonymous memory
