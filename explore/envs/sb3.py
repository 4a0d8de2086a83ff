"""Stable-Baselines3's ``VecEnv`` over a gymnasium ``VectorEnv`` that autoresets in the same step.

SB3 batches environments through its own ``VecEnv`` interface (``reset() -> obs``,
``step_wait() -> (obs, rewards, dones, infos)`` with one info dict per row and the final
observation of an ended episode in ``infos[i]["terminal_observation"]``), not through
gymnasium's ``VectorEnv``. :class:`SB3VecEnv` adapts the second to the first, e.g. for the
batched explorer::

    import gymnasium, explore
    from stable_baselines3 import PPO
    from explore.envs.sb3 import SB3VecEnv

    envs = gymnasium.make_vec(explore.GYM_ENV_ID, 16, vectorization_mode="vector_entry_point")
    model = PPO("CnnPolicy", SB3VecEnv(envs), policy_kwargs={"normalize_images": False})

(``normalize_images=False``: the observation's channels hold cell classes 0-2 and 0-5, not
0-255 pixels.) Needs ``stable-baselines3`` (``pip install -e ".[sb3]"``).
"""

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

#: entries of a gymnasium vector info that are not per-row values of the current step
_AUTORESET_KEYS = ("final_obs", "final_info")


def row_infos(info: dict[str, Any], num_envs: int) -> list[dict[str, Any]]:
    """Gymnasium's batched ``info`` (arrays with ``_key`` masks) as one dict per row."""
    rows: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, values in info.items():
        if key.startswith("_") or key in _AUTORESET_KEYS:
            continue
        mask = info.get(f"_{key}", np.ones(num_envs, dtype=bool))
        for row in np.flatnonzero(mask):
            rows[row][key] = values[row]
    return rows


class SB3VecEnv(VecEnv):
    """SB3's ``VecEnv`` view of ``env``, a gymnasium ``VectorEnv`` whose
    ``metadata["autoreset_mode"]`` is ``AutoresetMode.SAME_STEP`` (SB3's own convention).

    ``infos[i]`` holds row ``i``'s info; for a row whose episode ended it is the final step's
    info with ``terminal_observation`` and ``TimeLimit.truncated`` (truncated, not terminated:
    SB3 bootstraps its value). Seeds set by ``seed()`` go to the next ``reset``. Attributes and
    methods are the vector env's, shared by every row.
    """

    def __init__(self, env: VectorEnv) -> None:
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"SB3VecEnv needs a vector env with same-step autoreset, got autoreset_mode={mode}"
            )
        self.vector_env = env
        self._actions: np.ndarray | None = None
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(seed is not None for seed in self._seeds) else None
        options = self._options[0] or None
        observation, info = self.vector_env.reset(seed=seeds, options=options)
        self.reset_infos = row_infos(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return observation

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        observation, reward, terminated, truncated, info = self.vector_env.step(self._actions)
        dones = terminated | truncated
        infos = row_infos(info, self.num_envs)
        if dones.any():
            final = row_infos(info["final_info"], self.num_envs)
            for row in np.flatnonzero(dones):
                infos[row] = final[row]
                infos[row]["terminal_observation"] = info["final_obs"][row]
                infos[row]["TimeLimit.truncated"] = bool(truncated[row] and not terminated[row])
        return observation, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.vector_env.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.vector_env.render()
        return list(frames) if frames is not None else [None] * self.num_envs

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.vector_env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.vector_env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        result = getattr(self.vector_env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
