"""What the transforms over the key contract share: input checks, reset rows, and the
TorchRL plumbing of the ones that write an image of the belief."""

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import Transform


def check_belief_pose(
    belief: torch.Tensor | None, pose: torch.Tensor | None, keys: Sequence, owner: str
) -> tuple[torch.Tensor, torch.Tensor]:
    """Check ``belief [*B, H, W] uint8`` and ``pose [*B, 3] float32``; raise naming the key."""
    belief_key, pose_key = keys
    if belief is None or pose is None:
        missing = belief_key if belief is None else pose_key
        raise KeyError(f"{owner}: input key {missing!r} not found")
    if belief.dtype != torch.uint8 or belief.ndim < 2:
        raise ValueError(
            f"{owner}: {belief_key!r} must be a [*B, H, W] uint8 tensor, got shape "
            f"{tuple(belief.shape)} and dtype {belief.dtype}"
        )
    if pose.dtype != torch.float32 or tuple(pose.shape) != (*belief.shape[:-2], 3):
        raise ValueError(
            f"{owner}: {pose_key!r} must be a [*B, 3] float32 tensor with *B = "
            f"{tuple(belief.shape[:-2])} (from {belief_key!r}), got shape {tuple(pose.shape)} "
            f"and dtype {pose.dtype}"
        )
    return belief, pose


def reset_rows(tensordict: TensorDictBase | None, batch_shape: torch.Size) -> torch.Tensor | None:
    """The flattened ``[N]`` bool rows a reset touches, or None when it resets every row."""
    if tensordict is None or "_reset" not in tensordict.keys():
        return None
    flag = tensordict.get("_reset")
    return flag.reshape(*batch_shape, -1).any(-1).reshape(-1)


class BeliefImageTransform(Transform):
    """Base of the transforms that write an image of ``belief`` and ``pose``: subclasses
    implement ``_image(tensordict, mode, reset_td)`` for ``mode`` ``"stateless"`` (bare
    tensordicts, replay buffers, ``forward``), ``"reset"`` (``reset_td`` carries the
    ``"_reset"`` flags) and ``"step"``; this class routes TorchRL's hooks to it."""

    def _image(
        self, tensordict: TensorDictBase, mode: str, reset_td: TensorDictBase | None = None
    ) -> TensorDictBase:
        raise NotImplementedError

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._image(next_tensordict, "stateless")

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Stateless: the image of the tensordict's own ``belief`` and ``pose``."""
        return self._image(tensordict, "stateless")

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._image(tensordict_reset, "reset", tensordict)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._image(next_tensordict, "step")

    def _belief_device(self, observation_spec: Composite) -> torch.device:
        """The device of the env's ``belief`` spec; KeyError naming it when there is none."""
        belief_key = self.in_keys[0]
        if belief_key not in observation_spec.keys(True):
            raise KeyError(f"{type(self).__name__}: the env has no {belief_key!r} observation")
        return observation_spec[belief_key].device
