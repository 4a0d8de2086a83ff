"""Classical exploration baselines as TorchRL policies over the same env as the learned ones.

``make_baseline(name, params, **kwargs)`` builds one by name (:data:`BASELINES`).
"""

from typing import Any

from tensordict.nn import TensorDictModuleBase

from explore.baselines.frontier import FrontierPolicy, InfoGainFrontierPolicy, NearestFrontierPolicy
from explore.baselines.uniform import RandomPolicy
from explore.sim.params import SimParams

__all__ = [
    "BASELINES",
    "FrontierPolicy",
    "InfoGainFrontierPolicy",
    "NearestFrontierPolicy",
    "RandomPolicy",
    "make_baseline",
]

BASELINES = ("random", "nearest_frontier", "info_gain_frontier")
"""Names :func:`make_baseline` knows."""


def make_baseline(name: str, params: SimParams, **kwargs: Any) -> TensorDictModuleBase:
    """The baseline ``name`` with its keyword arguments (``random``: ``seed``; the frontier
    policies: ``block``, ``min_cluster_cells``, ``face_deg``, and ``lambda_`` for
    ``info_gain_frontier``).

    Raises:
        ValueError: unknown ``name``.
    """
    if name == "random":
        return RandomPolicy(**kwargs)
    if name == "nearest_frontier":
        return NearestFrontierPolicy(params, **kwargs)
    if name == "info_gain_frontier":
        return InfoGainFrontierPolicy(params, **kwargs)
    raise ValueError(f"unknown baseline {name!r}; valid names: {', '.join(BASELINES)}")
