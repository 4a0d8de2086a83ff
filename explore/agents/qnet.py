"""The Q-network: a small convolutional net over the stacked uint8 observation."""

import torch
from torch import nn

from explore.contract import OCCUPIED


class QNetwork(nn.Module):
    """Q-values of the three actions from a ``[*B, C, 64, 64]`` uint8 observation.

    The input is the belief-valued stack (4 egocentric frames plus the global channel(s)), scaled
    to ``[0, 1]`` inside by ``1 / OCCUPIED``. A Nature-DQN-shaped trunk (three convolutions and a
    hidden layer, narrower by default for CPU training), optionally with a dueling head
    ``Q = V + A - mean(A)`` (Wang et al., 2016).

    Args:
        in_channels: channels ``C`` of the observation.
        num_actions: output size.
        channels: output channels of the three convolutions.
        hidden: width of the hidden layer.
        dueling: use a dueling head.
        input_size: spatial size of the (square) input.
    """

    def __init__(
        self,
        in_channels: int = 5,
        num_actions: int = 3,
        channels: tuple[int, int, int] = (32, 64, 64),
        hidden: int = 512,
        dueling: bool = False,
        input_size: int = 64,
    ) -> None:
        super().__init__()
        c1, c2, c3 = channels
        self.trunk = nn.Sequential(
            nn.Conv2d(in_channels, c1, 8, stride=4),
            nn.ReLU(),
            nn.Conv2d(c1, c2, 4, stride=2),
            nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=1),
            nn.ReLU(),
            nn.Flatten(),
        )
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

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """``[*B, C, H, W]`` uint8 -> ``[*B, num_actions]`` float32 Q-values."""
        if observation.shape[-3] != self.in_channels:
            raise ValueError(
                f"observation has {observation.shape[-3]} channels, the Q-network expects "
                f"{self.in_channels} (shape {tuple(observation.shape)})"
            )
        batch = observation.shape[:-3]
        x = observation.reshape(-1, *observation.shape[-3:]).to(torch.float32) / OCCUPIED
        features = self.trunk(x)
        advantage = self.advantage(features)
        if self.value is None:
            q = advantage
        else:
            q = self.value(features) + advantage - advantage.mean(-1, keepdim=True)
        return q.reshape(*batch, -1)
