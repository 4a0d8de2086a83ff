"""Test-wide settings."""

import pytest
import torch

from explore.sim import kernels

# One thread: on small shared CI machines torch's default threading makes tiny ops take
# milliseconds when other jobs share the cores.
torch.set_num_threads(1)


@pytest.fixture
def rows_in_threads(monkeypatch):
    """Every :func:`explore.sim.kernels.over_rows` call in the test splits its robots among
    three threads, however few there are (one robot a thread at least)."""
    monkeypatch.setattr(kernels, "MIN_ROWS_PER_THREAD", 1)
    torch.set_num_threads(3)
    yield
    torch.set_num_threads(1)
