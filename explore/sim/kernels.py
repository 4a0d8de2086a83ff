"""The ``kernel=`` switch of every component that has a compiled CPU path.

The env step (:mod:`explore.sim.fused_step`), the transforms' per-step work
(:mod:`explore.sim.transform_kernels`), the frontier field (:mod:`explore.sim.field_kernels`)
and the replay memory's rebuild each have batched torch code -- the reference, and the path on
every device -- and numba kernels for the CPU that give the same results. They all take
``kernel=`` from :data:`KERNELS` and decide with :func:`numba_serves`.
"""

import torch

try:  # numba is optional: without it everything runs the torch code
    import numba  # noqa: F401

    HAVE_NUMBA = True
except ImportError:
    HAVE_NUMBA = False

KERNELS = ("auto", "torch", "numba")
"""``kernel=`` choices: ``"torch"`` the batched torch code (any device; the reference),
``"numba"`` the compiled CPU kernels (CPU tensors only), ``"auto"`` numba on CPU when it
imports, else torch."""


def check_kernel(kernel: str) -> None:
    """ValueError unless ``kernel`` is one of :data:`KERNELS`; ImportError for ``"numba"``
    without numba."""
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")
    if kernel == "numba" and not HAVE_NUMBA:
        raise ImportError("kernel='numba' needs numba (pip install numba)")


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
    return HAVE_NUMBA
