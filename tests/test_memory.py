"""The allocator setting the entry points use is accepted by glibc."""

import platform

import pytest
import torch

from explore.memory import keep_freed_memory


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_glibc_accepts_the_thresholds_and_large_tensors_still_allocate():
    assert keep_freed_memory()
    big = torch.ones(40 << 20, dtype=torch.uint8)  # above the mmap threshold
    assert int(big.sum()) == 40 << 20
