"""A gymnasium view of one robot, for users of other RL libraries.

``gymnasium.make(explore.GYM_ENV_ID)`` (``"explore/GridExplorer-v0"``, registered by
``import explore``) gives a single-robot env on procedural floor plans with a 200-step time
limit; the observation is a dict of the key contract's ``local_map``, ``pose`` and
``coverage`` (``belief`` too with ``with_belief=True``).
"""

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from explore.contract import (
    BELIEF_KEY,
    COVERAGE_KEY,
    LOCAL_MAP_KEY,
    NUM_ACTIONS,
    OCCUPIED,
    POSE_KEY,
)
from explore.envs.grid_explorer import GridExplorerEnv
from explore.maps import MapSet, procedural_mapset
from explore.sim.params import SimParams


class GridExplorerGymEnv(gymnasium.Env):
    """One robot of :class:`GridExplorerEnv` behind the gymnasium API.

    Args:
        maps: maps to draw episodes from (default: 100 procedural floor plans, seed 0).
        params: simulator parameters (default: the ``houseexpo`` preset).
        with_belief: also observe the full ``belief [H, W]``.
        render_mode: ``"rgb_array"`` or None.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        maps: MapSet | None = None,
        params: SimParams | None = None,
        with_belief: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._env = GridExplorerEnv(
            maps if maps is not None else procedural_mapset(100, seed=0), 1, params, seed=0
        )
        crop = self._env.params.crop_cells
        height, width = self._env.maps.height, self._env.maps.width
        pose_high = np.array([height, width, 2 * np.pi], dtype=np.float32)
        keys = {
            LOCAL_MAP_KEY: spaces.Box(0, OCCUPIED, (1, crop, crop), dtype=np.uint8),
            POSE_KEY: spaces.Box(np.zeros(3, np.float32), pose_high, dtype=np.float32),
            COVERAGE_KEY: spaces.Box(0.0, 1.0, (1,), dtype=np.float32),
        }
        if with_belief:
            keys[BELIEF_KEY] = spaces.Box(0, OCCUPIED, (height, width), dtype=np.uint8)
        self.observation_space = spaces.Dict(keys)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._td = None

    def _observe(self) -> dict[str, np.ndarray]:
        return {k: self._td[k][0].cpu().numpy() for k in self.observation_space.spaces}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode; ``seed`` reseeds the map and start-pose draws."""
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(seed)
        self._td = self._env.reset()
        return self._observe(), {"map_index": int(self._td["map_index"])}

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in [0, {NUM_ACTIONS}), got {action!r}")
        self._td["action"] = torch.tensor([int(action)])
        out = self._env.step(self._td)["next"]
        self._td = out
        info = {"collided": bool(out["collided"]), "coverage": float(out[COVERAGE_KEY])}
        return (
            self._observe(),
            float(out["reward"]),
            bool(out["terminated"]),
            bool(out["truncated"]),
            info,
        )

    def render(self) -> np.ndarray | None:
        return self._env.render(0) if self.render_mode == "rgb_array" else None
