"""Pure batched torch kernels of the simulator (no Python loop over the batch)."""

from explore.sim.params import SimParams

__all__ = ["SimParams"]
