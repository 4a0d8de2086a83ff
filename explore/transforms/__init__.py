"""TorchRL transforms over the key contract (``belief``, ``pose``): usable on any env that
writes these keys (see :mod:`explore.contract`).

:data:`TRANSFORMS` knows the optional transforms of the training env by name, each with its
settings dataclass; :func:`explore.pipeline.make_env` builds the enabled ones in this order
(``factory(EnvParts, settings)``), and :mod:`explore.config` makes one ``env.<name>`` node of
each (its settings and ``enabled``). Their reward terms are added by one
:class:`RewardTermsSum`. :mod:`explore.prediction` registers one more, ``map_prediction``, last:
it builds on :mod:`explore.transforms.common`, so its line lives there (this package importing it
back would be a circle), and :mod:`explore.config` imports it.
"""

from collections.abc import Mapping
from typing import Any

from torchrl.envs import Transform

from explore.registry import Registry
from explore.transforms.apf import APFRewardTransform, APFSettings
from explore.transforms.common import EnvParts, observed_fields
from explore.transforms.frontier_field import FrontierFieldSettings, FrontierFieldTransform
from explore.transforms.global_map import LAYERS, GlobalMapSettings, GlobalMapTransform
from explore.transforms.planner_hint import PlannerHintSettings, PlannerHintTransform
from explore.transforms.reward_terms import RewardTermsSum

TRANSFORMS = Registry("transform")
"""The training env's optional transforms, in pipeline order (images in observation order)."""
TRANSFORMS.register("global_map", GlobalMapTransform.for_env, GlobalMapSettings)
TRANSFORMS.register("frontier_field", FrontierFieldTransform.for_env, FrontierFieldSettings)
TRANSFORMS.register("planner_hint", PlannerHintTransform.for_env, PlannerHintSettings)
TRANSFORMS.register("apf", APFRewardTransform.for_env, APFSettings)


def build_transform(name: str, node: Mapping[str, Any], parts: EnvParts) -> Transform:
    """The transform ``name`` of :data:`TRANSFORMS` from its ``env.<name>`` config node: its
    settings, and ``enabled``, the pipeline's switch (not a setting).

    Raises:
        ValueError: an unknown name or setting, or a value the settings refuse.
    """
    values = {key: value for key, value in node.items() if key != "enabled"}
    return TRANSFORMS.build(name, parts, **values)


__all__ = [
    "LAYERS",
    "TRANSFORMS",
    "APFRewardTransform",
    "APFSettings",
    "EnvParts",
    "FrontierFieldSettings",
    "FrontierFieldTransform",
    "GlobalMapSettings",
    "GlobalMapTransform",
    "PlannerHintSettings",
    "PlannerHintTransform",
    "RewardTermsSum",
    "build_transform",
    "observed_fields",
]
