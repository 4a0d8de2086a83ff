"""A Q-network over candidate goals, for the goal-level env (:mod:`explore.envs.goal_env`).

:class:`GoalQNetwork` scores each of ``K`` candidates with one shared head from the candidate's
own features, the mean of every listed candidate's (what the others offer) and, optionally, an
image of the whole map (``global_map``, :func:`context_transform`): ``Q [*B, K]``. The
candidates are scored alike whatever their number or order, so ``K`` can vary from map to map
and from step to step.
"""

from dataclasses import dataclass

import torch
from torch import nn

from explore.transforms.global_map import LAYERS, GlobalMapTransform

GOAL_FEATURE_SCALE = (10.0, 10.0, 5.0, 10.0, 10.0, 10.0, 1.0)
"""What each goal feature is divided by before the network (m, m^2, m, m, m, m, 1: path, gain,
size, spread, forward, left, nearest pose; :mod:`explore.envs.goal_env`), so that all are of
order one."""


@dataclass
class GoalQNetSettings:
    """The shape of :class:`GoalQNetwork`."""

    hidden: int = 128
    """width of the candidate embedding and of the head"""
    context_size: int = 0
    """side in pixels of the image of the whole map the network also reads (``global_map``,
    :func:`context_transform`); 0: none"""

    def __post_init__(self) -> None:
        if self.hidden < 1:
            raise ValueError(f"GoalQNetSettings.hidden must be >= 1, got {self.hidden}")
        if self.context_size != 0 and self.context_size < 8:
            raise ValueError(
                f"GoalQNetSettings.context_size must be 0 (no map image) or >= 8 pixels, got "
                f"{self.context_size}"
            )


CONTEXT_SCALE = 2.0
"""What the map image is divided by before the network: the largest value of the ``layers``
encoding (the robot's pixel)."""


def context_transform(settings: GoalQNetSettings) -> GlobalMapTransform | None:
    """The transform that writes the map image a network of ``settings`` reads: ``global_map
    [*B, 4, S, S]`` uint8, ``S = context_size``, the ``layers`` encoding of
    :class:`~explore.transforms.GlobalMapTransform` (obstacle, frontier, robot, known free),
    the whole map recomputed at each call (None: the network reads no image)."""
    if not settings.context_size:
        return None
    return GlobalMapTransform(encoding="layers", size=settings.context_size)


def _mlp(inputs: int, hidden: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, outputs), nn.ReLU()
    )


class GoalQNetwork(nn.Module):
    """``(goal_features [*B, K, F] float32, goal_mask [*B, K] bool[, global_map [*B, 4, S, S]
    uint8]) -> Q [*B, K] float32`` (module docstring).

    Args:
        num_features: ``F``, the features of a candidate (the first ``len(GOAL_FEATURE_SCALE)``
            are scaled by it).
        settings: :class:`GoalQNetSettings` (None: the defaults).

    Examples:
        >>> import torch
        >>> from explore.agents.goal_qnet import GoalQNetwork
        >>> net = GoalQNetwork(num_features=7)
        >>> features, mask = torch.rand(2, 8, 7), torch.ones(2, 8, dtype=torch.bool)
        >>> net(features, mask).shape
        torch.Size([2, 8])
        >>> order = torch.randperm(8)  # candidates scored alike in any order
        >>> torch.allclose(net(features[:, order], mask)[:, :], net(features, mask)[:, order])
        True
    """

    def __init__(self, num_features: int, settings: GoalQNetSettings | None = None) -> None:
        super().__init__()
        self.settings = settings or GoalQNetSettings()
        hidden = self.settings.hidden
        scale = torch.ones(num_features)
        known = min(num_features, len(GOAL_FEATURE_SCALE))
        scale[:known] = torch.tensor(GOAL_FEATURE_SCALE[:known])
        self.register_buffer("scale", scale)
        self.embed = _mlp(num_features, hidden, hidden)
        parts = 2
        self.context = None
        if self.settings.context_size:
            self.context = nn.Sequential(
                nn.Conv2d(len(LAYERS), 16, 5, stride=2, padding=2),
                nn.ReLU(),
                nn.Conv2d(16, 32, 5, stride=2, padding=2),
                nn.ReLU(),
                nn.Conv2d(32, 32, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.AdaptiveAvgPool2d(4),
                nn.Flatten(),
                nn.Linear(32 * 16, hidden),
                nn.ReLU(),
            )
            parts = 3
        self.head = nn.Sequential(
            nn.Linear(parts * hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1)
        )

    def forward(
        self, features: torch.Tensor, mask: torch.Tensor, context: torch.Tensor | None = None
    ) -> torch.Tensor:
        x = self.embed(features / self.scale)
        listed = mask.unsqueeze(-1).to(x.dtype)
        pooled = (x * listed).sum(-2) / listed.sum(-2).clamp_min(1.0)
        parts = [x, pooled.unsqueeze(-2).expand_as(x)]
        if self.context is not None:
            if context is None:
                raise ValueError("this GoalQNetwork reads a map image: pass global_map")
            batch = context.shape[:-3]
            image = context.reshape(-1, *context.shape[-3:]).to(x.dtype) / CONTEXT_SCALE
            code = self.context(image).reshape(*batch, -1)
            parts.append(code.unsqueeze(-2).expand_as(x))
        return self.head(torch.cat(parts, -1)).squeeze(-1)
