"""TorchRL environments."""

from explore.envs.goal_env import GoalEnvSettings, GoalExplorerEnv
from explore.envs.grid_explorer import GridExplorerEnv

__all__ = ["GoalEnvSettings", "GoalExplorerEnv", "GridExplorerEnv"]
