"""The simulator's kernels: batched torch functions (no Python loop over the batch; the
reference, on any device) and, for the CPU, numba kernels that give the same results
(:mod:`~explore.sim.fused_step`, :mod:`~explore.sim.belief_views`,
:mod:`~explore.sim.word_window_numba`, :mod:`~explore.sim.motion_search`), chosen by the
``kernel=`` switch of :mod:`~explore.sim.kernels`.

Frontier kernels by job: :mod:`~explore.sim.frontier` (frontier cells and the cell windows the
incremental kernels read), :mod:`~explore.sim.clusters` (block statistics, labelling,
clusters) and :mod:`~explore.sim.word_window` (the same tests 8 cells per int64 word, and the
per-step :class:`~explore.sim.word_window.WordWindowCache`); :mod:`~explore.sim.planning` the
block grids and wavefronts the planners and the frontier field share. Importing any of them
loads torch and numba and nothing heavier.
"""

from explore.sim.params import SimParams

__all__ = ["SimParams"]
