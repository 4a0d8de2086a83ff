"""Uniform random actions, reproducible per episode."""

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from explore.baselines.settings_checks import check_at_least
from explore.contract import IS_INIT_KEY, MAP_INDEX_KEY, NUM_ACTIONS
from explore.sim.params import SimParams
from explore.sim.spawn import hash31


@dataclass
class RandomSettings:
    """Settings of :class:`RandomPolicy`."""

    seed: int = 0
    """the actions' seed: another seed, other actions on the same maps"""

    def __post_init__(self) -> None:
        check_at_least(self, 0, "seed")


class RandomPolicy(TensorDictModuleBase):
    """Uniform random actions: the action of a row at step ``t`` of its episode is a hash of
    ``(seed, map_index, t)``, so an episode's actions do not depend on the batch it runs in.

    Reads ``map_index [B, 1]`` (0 for every row if absent), writes ``action [B]`` int64 in
    ``[0, NUM_ACTIONS)``. The step counters reset with :meth:`reset` or an ``is_init [B, 1]``
    entry.

    Args:
        params: the env's simulator parameters (unused: the actions do not depend on them; the
            argument every planner takes).
        settings: :class:`RandomSettings` (None: the defaults).
    """

    def __init__(self, params: SimParams | None = None, settings: RandomSettings | None = None):
        super().__init__()
        self.in_keys = [MAP_INDEX_KEY]
        self.out_keys = ["action"]
        self.settings = RandomSettings() if settings is None else settings
        self._step: torch.Tensor | None = None  # [B] int64 steps taken in the episode

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Restart the step counters of the rows flagged by ``mask`` ``[B]`` bool (all if None)."""
        if self._step is None or mask is None:
            self._step = None
        else:
            self._step[mask.reshape(-1).to(self._step.device)] = 0

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        num = tensordict.batch_size[0]
        device = tensordict.device
        if self._step is None or self._step.shape != (num,):
            self._step = torch.zeros(num, dtype=torch.int64, device=device)
        if IS_INIT_KEY in tensordict.keys():
            self.reset(tensordict.get(IS_INIT_KEY))
        if MAP_INDEX_KEY in tensordict.keys():
            map_index = tensordict.get(MAP_INDEX_KEY).reshape(num).to(torch.int64)
        else:
            map_index = torch.zeros(num, dtype=torch.int64, device=device)
        seed = torch.full_like(map_index, self.settings.seed)
        action = hash31(seed, map_index, self._step) % NUM_ACTIONS
        self._step += 1
        tensordict.set("action", action)
        return tensordict
