"""The Q-network: a small convolutional net over the stacked uint8 observation."""

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from explore.contract import OCCUPIED


@dataclass
class QNetSettings:
    """The Q-network's shape (``configs/model/``): three convolutions and a hidden layer."""

    channels: list[int] = field(default_factory=lambda: [16, 32, 32])
    """output channels of each convolution"""
    kernels: list[int] = field(default_factory=lambda: [4, 4, 3])
    """kernel side of each convolution: the first, 4x4 at stride 4, sees non-overlapping
    patches (``model=qnet_nature``: Nature DQN's [8, 4, 3])"""
    strides: list[int] = field(default_factory=lambda: [4, 2, 1])
    """stride of each convolution"""
    hidden: int = 256
    """width of the fully connected layer"""
    dueling: bool = False
    """a dueling head ``Q = V + A - mean(A)`` (Wang et al., 2016)"""

    def __post_init__(self) -> None:
        for name in ("channels", "kernels", "strides"):
            values = list(getattr(self, name))
            if len(values) != 3 or min(values) < 1:
                raise ValueError(f"{name}={values} must be three values >= 1")
        if self.hidden < 1:
            raise ValueError(f"hidden={self.hidden} must be >= 1")


class QNetwork(nn.Module):
    """Q-values of the three actions from a ``[*B, C, 64, 64]`` uint8 observation.

    The input is the belief-valued stack (4 egocentric frames plus the global channel(s)), scaled
    to ``[0, 1]`` inside by ``1 / OCCUPIED``. A Nature-DQN-shaped trunk (three convolutions and a
    hidden layer, narrower by default for CPU training), optionally with a dueling head
    ``Q = V + A - mean(A)`` (Wang et al., 2016).

    The convolutions run in ``torch.channels_last`` (weights and input): oneDNN's CPU kernels
    for these small-channel convolutions are about 1.5x faster in it than in NCHW. The memory
    format changes neither the parameters' names and shapes nor the ``state_dict``. The input
    scale is folded into the first convolution's weights, ``conv(x, w) / OCCUPIED = conv(x, w /
    OCCUPIED)``, which saves a pass over the float input and is exact (every product and
    partial sum only changes by the power of two ``OCCUPIED``).

    Args:
        in_channels: channels ``C`` of the observation.
        num_actions: output size.
        settings: its shape (:class:`QNetSettings`; None: the defaults).
        input_size: spatial size of the (square) input.
    """

    def __init__(
        self,
        in_channels: int = 5,
        num_actions: int = 3,
        settings: QNetSettings | None = None,
        input_size: int = 64,
    ) -> None:
        super().__init__()
        settings = QNetSettings() if settings is None else settings
        channels, kernels, strides = settings.channels, settings.kernels, settings.strides
        hidden, dueling = settings.hidden, settings.dueling
        layers = []
        for c_in, c_out, kernel, stride in zip(
            (in_channels, *channels[:-1]), channels, kernels, strides, strict=True
        ):
            layers += [nn.Conv2d(c_in, c_out, kernel, stride=stride), nn.ReLU(inplace=True)]
        self.trunk = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            features = self.trunk(torch.zeros(1, in_channels, input_size, input_size)).shape[1]
        self.in_channels = in_channels
        self.dueling = dueling
        self.advantage = nn.Sequential(
            nn.Linear(features, hidden), nn.ReLU(), nn.Linear(hidden, num_actions)
        )
        self.value = (
            nn.Sequential(nn.Linear(features, hidden), nn.ReLU(), nn.Linear(hidden, 1))
            if dueling
            else None
        )
        self.to(memory_format=torch.channels_last)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """``[*B, C, H, W]`` uint8 -> ``[*B, num_actions]`` float32 Q-values."""
        if observation.shape[-3] != self.in_channels:
            raise ValueError(
                f"observation has {observation.shape[-3]} channels, the Q-network expects "
                f"{self.in_channels} (shape {tuple(observation.shape)})"
            )
        batch = observation.shape[:-3]
        x = observation.reshape(-1, *observation.shape[-3:])
        x = x.contiguous(memory_format=torch.channels_last).to(torch.float32)
        features = self._features(x)
        advantage = self.advantage(features)
        if self.value is None:
            q = advantage
        else:
            q = self.value(features) + advantage - advantage.mean(-1, keepdim=True)
        return q.reshape(*batch, -1)

    def _features(self, x: torch.Tensor) -> torch.Tensor:
        """``self.trunk(x / OCCUPIED)`` of ``[N, C, H, W]`` float32 pixel values, the scale
        folded into the first convolution."""
        first = self.trunk[0]
        x = F.conv2d(x, first.weight * (1.0 / OCCUPIED), first.bias, first.stride)
        for layer in self.trunk[1:]:
            x = layer(x)
        return x
