"""Many robots of the batched simulator behind gymnasium's ``VectorEnv`` API.

``gymnasium.make_vec(explore.GYM_ENV_ID, num_envs=N, vectorization_mode="vector_entry_point")``
gives :class:`GridExplorerVectorEnv`: one batched TorchRL env (:func:`explore.pipeline.make_env`
at batch size ``N``, :attr:`GridExplorerVectorEnv.torchrl_env`) whose rows are the sub-envs,
numpy in and out, with the observation and options of the single env
(:class:`~explore.envs.gym.GridExplorerGymEnv`).

Autoreset: same-step (``metadata["autoreset_mode"] == AutoresetMode.SAME_STEP``). The batched
simulator steps every row in lock-step, so a row that ends its episode is reset within the
step that ended it (TorchRL's partial reset of the done rows): ``step`` returns the new
episode's first observation for that row, with the final observation in
``info["final_obs"]`` (an object array, None for the rows that go on; mask
``info["_final_obs"]``) and the final step's info in ``info["final_info"]``, as gymnasium's
``SyncVectorEnv(..., autoreset_mode="SameStep")`` returns them. Next-step autoreset would step
the other rows while the done rows wait, which lock-step rows cannot do.

Seeding is gymnasium's: ``reset(seed=s)`` seeds row ``i`` with ``s + i`` (a list seeds each row),
and each row draws its episodes' maps and starts from its own generator (as the single env
draws them from its :attr:`np_random`), so row ``i`` replays the single env seeded ``s + i``.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from explore.contract import BELIEF_KEY, NUM_ACTIONS, OBSERVATION_KEY
from explore.envs.gym import INFO_TYPES, draw_start, image_space, make_torchrl_env
from explore.maps import MapSet
from explore.sim.params import SimParams


class GridExplorerVectorEnv(VectorEnv):
    """``num_envs`` robots of the reference paper's training env as a gymnasium ``VectorEnv``.

    Args:
        num_envs: robots stepped together (the batch size).
        maps, params, with_belief, render_mode: as for
            :class:`~explore.envs.gym.GridExplorerGymEnv`.
        max_episode_steps: truncate episodes at this many steps (None: never); ``make_vec``
            passes the registered 200.
        device: where the simulator runs (observations come back as numpy either way).

    Spaces: ``single_observation_space`` ``Box([C, 64, 64], uint8)`` with each channel's true
    bounds; ``observation_space`` its batch ``[num_envs, C, 64, 64]``; actions
    ``MultiDiscrete([3] * num_envs)``. ``info`` holds ``coverage``, ``map_index``, ``collided``
    (``[num_envs]`` each, with gymnasium's ``_key`` masks) and ``belief [num_envs, H, W]``
    with ``with_belief=True``.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 10,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        maps: MapSet | None = None,
        params: SimParams | None = None,
        with_belief: bool = False,
        render_mode: str | None = None,
        max_episode_steps: int | None = 200,
        device: str = "cpu",
    ) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.num_envs = num_envs
        self.render_mode = render_mode
        self._env = make_torchrl_env(num_envs, maps, params, with_belief, max_episode_steps, device)
        self._with_belief = with_belief
        self.single_observation_space = image_space(self._env)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs: list[np.random.Generator] | None = None
        self._next_starts = np.zeros((2, num_envs), dtype=np.int64)  # map, seed of each row
        self._td: TensorDictBase | None = None

    @property
    def torchrl_env(self) -> TransformedEnv:
        """The composed TorchRL env this steps (batch size ``num_envs``)."""
        return self._env

    def _row_seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None or isinstance(seed, int | np.integer):
            return [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be an int or {self.num_envs} seeds, got {len(seeds)}")
        return seeds

    def _draw_next_starts(self, rows: np.ndarray) -> None:
        """Each row of ``rows`` draws the map and start of its next episode."""
        num_maps = len(self._env.base_env.maps)
        for row in rows:
            self._next_starts[:, row] = draw_start(self._rngs[row], num_maps)

    def _request_next_starts(self) -> None:
        """Rows the next reset starts afresh begin the episodes their generators drew."""
        starts = torch.from_numpy(self._next_starts)
        self._env.base_env.request_starts(starts[0], starts[1])

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode in every row; ``seed`` reseeds the rows' generators (an int
        ``s``: row ``i`` gets ``s + i``). No ``options`` are taken.

        Returns:
            ``(observation [num_envs, C, 64, 64] uint8, info)``.
        """
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        if seed is not None or self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in self._row_seeds(seed)]
            self._draw_next_starts(np.arange(self.num_envs))
        self._request_next_starts()
        self._td = self._env.reset()
        self._draw_next_starts(np.arange(self.num_envs))
        return self._td[OBSERVATION_KEY].cpu().numpy(), self._info(self._td)

    def _actions(self, actions: Any) -> torch.Tensor:
        """``actions`` as ``[num_envs]`` int64; raises ValueError naming what is wrong."""
        array = np.asarray(actions)
        if array.shape != (self.num_envs,) or not np.issubdtype(array.dtype, np.integer):
            raise ValueError(
                f"actions must be {self.num_envs} ints, got {array.dtype} of shape {array.shape}"
            )
        if array.min() < 0 or array.max() >= NUM_ACTIONS:
            raise ValueError(f"actions must be in [0, {NUM_ACTIONS}), got {array}")
        return torch.as_tensor(array, dtype=torch.int64, device=self._env.device)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One move per row (``[num_envs]`` ints: 0 forward, 1 turn left, 2 turn right).

        Returns:
            ``(observation, reward [num_envs] float64 (newly known area, m^2), terminated,
            truncated, info)``; rows that ended are already reset (same-step autoreset, see
            the module docstring).
        """
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        self._td["action"] = self._actions(actions)
        self._request_next_starts()
        stepped, self._td = self._env.step_and_maybe_reset(self._td)
        last = stepped["next"]
        terminated = last["terminated"].reshape(-1).cpu().numpy().copy()
        truncated = last["truncated"].reshape(-1).cpu().numpy().copy()
        reward = last["reward"].reshape(-1).cpu().numpy().astype(np.float64)
        info = self._info(self._td)
        done = terminated | truncated
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            observations = last[OBSERVATION_KEY].cpu().numpy()
            for row in np.flatnonzero(done):
                final_obs[row] = observations[row]
            info.update(
                final_obs=final_obs,
                _final_obs=done,
                final_info=self._info(last, done),
                _final_info=done.copy(),
            )
            self._draw_next_starts(np.flatnonzero(done))
        return self._td[OBSERVATION_KEY].cpu().numpy(), reward, terminated, truncated, info

    def _info(self, td: TensorDictBase, rows: np.ndarray | None = None) -> dict[str, Any]:
        """The info of ``rows`` (``[num_envs]`` bool; None: all) of ``td``, zeros elsewhere,
        with gymnasium's ``_key`` masks."""
        mask = np.ones(self.num_envs, dtype=bool) if rows is None else rows
        info: dict[str, Any] = {}
        for key, kind in INFO_TYPES.items():
            values = td[key].reshape(-1).cpu().numpy().astype(np.dtype(kind))
            info[key] = values if rows is None else np.where(mask, values, kind(0))
            info[f"_{key}"] = mask.copy()
        if self._with_belief:
            belief = td[BELIEF_KEY].cpu().numpy().copy()
            info[BELIEF_KEY] = belief if rows is None else belief * mask[:, None, None]
            info[f"_{BELIEF_KEY}"] = mask.copy()
        return info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Each row's ``[h, w, 3]`` uint8 picture (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        return tuple(self._env.base_env.render(row) for row in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        self._env.close()
