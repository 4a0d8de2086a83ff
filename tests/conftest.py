"""Test-wide settings."""

import torch

# One thread: on small shared CI machines torch's default threading makes tiny ops take
# milliseconds when other jobs share the cores.
torch.set_num_threads(1)
