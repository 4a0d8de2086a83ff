"""TorchRL environments."""

from explore.envs.grid_explorer import GridExplorerEnv

__all__ = ["GridExplorerEnv"]
