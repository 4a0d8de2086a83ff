"""explore: robot exploration on 2D floor plans with TorchRL."""

from explore.envs.gym import register_envs

register_envs()
