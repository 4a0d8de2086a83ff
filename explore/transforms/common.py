"""What the transforms over the key contract share: how their settings are declared and made,
what the env pipeline builds them from, the input-checking prologue, the rows a reset touches,
per-row state kept as registered buffers, and the TorchRL plumbing of the ones that write an
image of the belief."""

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple, TypeVar

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite
from torchrl.envs import Transform
from torchrl.envs.transforms.utils import _get_reset

from explore.sim.params import SimParams
from explore.sim.word_window import WordWindowCache

OBSERVED = "observed"
"""Field metadata key of the settings that decide the image a transform adds to the
observation (a policy trained with one value cannot read another's)."""

_Settings = TypeVar("_Settings")


def observed(default: Any) -> Any:
    """A settings field that decides the transform's image (see :data:`OBSERVED`)."""
    return field(default=default, metadata={OBSERVED: True})


def observed_fields(settings: type) -> tuple[str, ...]:
    """The names of the fields of the settings dataclass ``settings`` marked :func:`observed`."""
    return tuple(f.name for f in fields(settings) if f.metadata.get(OBSERVED))


def make_settings(
    kind: type[_Settings], settings: _Settings | None, values: Mapping[str, Any]
) -> _Settings:
    """A transform's settings: ``settings`` itself, or ``values`` over the defaults of ``kind``.

    Raises:
        ValueError: both are given, or a value ``kind`` refuses.
        TypeError: a name that is no field of ``kind``.
    """
    if settings is None:
        return kind(**values)
    if values:
        raise ValueError(f"pass either settings or {', '.join(values)}, not both")
    if not isinstance(settings, kind):
        raise TypeError(f"settings must be a {kind.__name__}, got {type(settings).__name__}")
    return settings


def check_range(name: str, value: float, low: float, high: float | None = None) -> None:
    """ValueError naming the setting ``name`` unless ``low <= value`` (``<= high``)."""
    if value < low or (high is not None and value > high):
        bounds = f"in [{low:g}, {high:g}]" if high is not None else f">= {low:g}"
        raise ValueError(f"{name} must be {bounds}, got {value}")


@dataclass(frozen=True)
class EnvParts:
    """What a transform of :func:`explore.pipeline.make_env` is built from besides its settings.

    Attributes:
        params: the env's simulator parameters.
        update_radius_cells: half-side of the square one step can change around the robot
            (:func:`explore.sim.frontier.update_radius_for`), or None to recompute everything.
        word_windows: the env step's shared window cache, or None.
    """

    params: SimParams = field(default_factory=SimParams)
    update_radius_cells: int | None = None
    word_windows: WordWindowCache | None = None


class BeliefPose(NamedTuple):
    """The checked ``belief`` and ``pose`` of a tensordict, the batch flattened to ``N`` rows.

    Attributes:
        belief: ``[N, H, W]`` uint8.
        pose: ``[N, 3]`` float32 ``(row, col, heading)``, cells and radians.
        batch_shape: the tensordict's ``*B`` (``N = prod(*B)``).
        source: ``[*B, H, W]`` uint8, the belief tensor as the tensordict holds it.
    """

    belief: torch.Tensor
    pose: torch.Tensor
    batch_shape: torch.Size
    source: torch.Tensor


class BeliefTransform(Transform):
    """Base of the transforms whose first two ``in_keys`` are ``(belief_key, pose_key)``.

    It holds what they share:

    * :meth:`_belief_pose`: read, check (``belief [*B, H, W] uint8``, ``pose [*B, 3]
      float32``, errors naming the key) and flatten the inputs;
    * :meth:`_reset_rows`: the ``[N]`` bool rows a reset touches, read with TorchRL's
      ``_get_reset`` under the parent env's reset key (``"_reset"`` without a parent);
    * per-row state as registered buffers (:meth:`_register_state`), so ``.to(device)`` and
      ``state_dict()`` see it, with :meth:`_state_fits` and :meth:`_reset_state`;
    * ``__repr__`` from :meth:`_settings`.
    """

    _state_shape: tuple[int, ...] | None = None
    """``(N, H, W)`` of the beliefs the per-row state was built for."""

    def _settings(self) -> dict[str, Any]:
        """The constructor settings ``__repr__`` shows (besides the keys)."""
        return {}

    @property
    def image_keys(self) -> list[NestedKey]:
        """The images this transform adds to the observation, in order (none by default)."""
        return []

    @property
    def reward_terms(self) -> dict[NestedKey, float]:
        """The reward terms this transform writes, each with its weight in the reward
        (:class:`~explore.transforms.reward_terms.RewardTermsSum` adds them); none by default."""
        return {}

    def __repr__(self) -> str:
        settings = {**self._settings(), "in_keys": self.in_keys, "out_keys": self.out_keys}
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in settings.items())})"

    # ------------------------------------------------------------------ inputs
    def _belief_pose(self, tensordict: TensorDictBase) -> BeliefPose:
        """The tensordict's checked ``belief`` and ``pose``, flattened; KeyError naming a
        missing key, ValueError naming a malformed one."""
        belief_key, pose_key = self.in_keys[:2]
        owner = type(self).__name__
        belief = tensordict.get(belief_key, None)
        pose = tensordict.get(pose_key, None)
        if belief is None or pose is None:
            missing = belief_key if belief is None else pose_key
            raise KeyError(f"{owner}: input key {missing!r} not found")
        if belief.dtype != torch.uint8 or belief.ndim < 2:
            raise ValueError(
                f"{owner}: {belief_key!r} must be a [*B, H, W] uint8 tensor, got shape "
                f"{tuple(belief.shape)} and dtype {belief.dtype}"
            )
        batch_shape = belief.shape[:-2]
        if pose.dtype != torch.float32 or tuple(pose.shape) != (*batch_shape, 3):
            raise ValueError(
                f"{owner}: {pose_key!r} must be a [*B, 3] float32 tensor with *B = "
                f"{tuple(batch_shape)} (from {belief_key!r}), got shape {tuple(pose.shape)} "
                f"and dtype {pose.dtype}"
            )
        flat_belief = belief.reshape(-1, *belief.shape[-2:])
        return BeliefPose(flat_belief, pose.reshape(-1, 3), batch_shape, belief)

    @property
    def reset_key(self) -> NestedKey:
        """The parent env's reset key (``"_reset"`` when the transform has no parent)."""
        parent = self.parent
        keys = parent.reset_keys if parent is not None else ["_reset"]
        if len(keys) != 1:
            raise RuntimeError(f"{type(self).__name__}: expected one reset key, got {keys}")
        return keys[0]

    def _reset_rows(self, tensordict: TensorDictBase, batch_shape: torch.Size) -> torch.Tensor:
        """``[N]`` bool: the flattened rows the reset request ``tensordict`` touches (all of
        them when it carries no reset flags)."""
        flags = _get_reset(self.reset_key, tensordict)
        return flags.reshape(*batch_shape, -1).any(-1).reshape(-1)

    # --------------------------------------------------------------- row state
    def _register_state(self, *names: str) -> None:
        """Declare per-row state buffers (None until first set)."""
        for name in names:
            self.register_buffer(name, None)

    def _state_fits(self, belief: torch.Tensor, name: str) -> bool:
        """Whether buffer ``name`` was built for beliefs of this ``[N, H, W]`` shape and device."""
        state = getattr(self, name)
        return (
            state is not None
            and state.device == belief.device
            and self._state_shape == tuple(belief.shape)
        )

    def _reset_state(
        self,
        names: Sequence[str],
        compute: Callable[[torch.Tensor], Sequence[torch.Tensor]],
        belief: torch.Tensor,
        rows: torch.Tensor | None,
    ) -> None:
        """Set the state buffers ``names`` to ``compute(belief)`` (one tensor per name, rows
        first) for the rows flagged by ``rows`` ``[N]`` bool; every row when ``rows`` is None
        or the state does not fit ``belief`` ``[N, H, W]``."""
        if rows is None or not self._state_fits(belief, names[0]):
            for name, value in zip(names, compute(belief), strict=True):
                setattr(self, name, value)
            self._state_shape = tuple(belief.shape)
        elif bool(rows.any()):
            index = rows.nonzero().squeeze(1)
            for name, fresh in zip(names, compute(belief[index]), strict=True):
                getattr(self, name)[index] = fresh

    def _belief_device(self, observation_spec: Composite) -> torch.device:
        """The device of the env's ``belief`` spec; KeyError naming it when there is none."""
        belief_key = self.in_keys[0]
        if belief_key not in observation_spec.keys(True):
            raise KeyError(f"{type(self).__name__}: the env has no {belief_key!r} observation")
        return observation_spec[belief_key].device


class BeliefImageTransform(BeliefTransform):
    """Base of the transforms that write an image of ``belief`` and ``pose``. TorchRL's hooks
    call one method each, with ``inputs`` the checked :class:`BeliefPose` of ``tensordict``:

    * :meth:`_image` from scratch: bare tensordicts, replay buffers, ``forward``, ``_call``;
    * :meth:`_reset_image` after a reset of the rows ``rows`` ``[N]`` bool (default:
      :meth:`_image`);
    * :meth:`_step_image` after an env step (default: :meth:`_image`).

    Each writes the image (the first out key) into ``tensordict`` and returns it.
    """

    @property
    def image_keys(self) -> list[NestedKey]:
        return [self.out_keys[0]]

    def _image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        raise NotImplementedError

    def _reset_image(
        self, tensordict: TensorDictBase, inputs: BeliefPose, rows: torch.Tensor
    ) -> TensorDictBase:
        return self._image(tensordict, inputs)

    def _step_image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        return self._image(tensordict, inputs)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._image(next_tensordict, self._belief_pose(next_tensordict))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Stateless: the image of the tensordict's own ``belief`` and ``pose``."""
        return self._image(tensordict, self._belief_pose(tensordict))

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        inputs = self._belief_pose(tensordict_reset)
        rows = self._reset_rows(tensordict, inputs.batch_shape)
        return self._reset_image(tensordict_reset, inputs, rows)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._step_image(next_tensordict, self._belief_pose(next_tensordict))
