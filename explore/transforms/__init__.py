"""TorchRL transforms over the key contract (``belief``, ``pose``): usable on any env that
writes these keys (see :mod:`explore.contract`)."""

from explore.transforms.apf import APFRewardTransform
from explore.transforms.frontier_field import FrontierFieldTransform
from explore.transforms.global_map import LAYERS, GlobalMapTransform
from explore.transforms.planner_hint import PlannerHintTransform

__all__ = [
    "LAYERS",
    "APFRewardTransform",
    "FrontierFieldTransform",
    "GlobalMapTransform",
    "PlannerHintTransform",
]
