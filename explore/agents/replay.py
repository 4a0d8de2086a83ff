"""Replay memory that stores each transition in under 10 KB.

The Q-network's observation is ``[C, 64, 64]`` uint8: ``F`` stacked egocentric frames (belief
values 0-2) and ``C - F`` global channels of a few values each (the global map 0-5, the
frontier field 0-4). Stored naively, a transition holds that observation twice (``observation``
and ``("next", "observation")``), i.e. every frame 8 times over and 40 KB at C = 5.

:class:`CompactTransitions` is a replay-buffer transform: on ``extend`` (its ``inv``) it keeps
the current stack packed and, of the next observation, only what is new in it -- its newest
frame and its global channels -- because with 1-step targets the next stack's other frames are
the current stack's last ``F - 1`` frames. Each channel is packed on its own, as many pixels to
a byte as its number of values allows (:mod:`explore.agents.packing`: 5 belief pixels, 3 global
map or field pixels). The planner hint's channel (every pixel the planner's action + 1,
:class:`~explore.transforms.PlannerHintTransform`) is not stored at all: it is rebuilt from
``planner_action`` and ``("next", "planner_action")``. On ``sample`` (its ``forward``) it
rebuilds both observations exactly. Everything else but action, action mask, the planner's
actions, reward and done flags is dropped.

At the default preset that is 6,852 bytes per transition (9,584 with the frontier field's
channel, 9,600 with the planner hint too, which costs only its two actions). With n-step
returns (``shifted_next=False``) the next observation lies ``n`` steps ahead and its frames are
stored in full too, about 9.3 KB at the default preset.

Sampling rebuilds two ``[B, C, 64, 64]`` observations per batch. On CPU compiled kernels
(numba, :func:`_unpacker`) do it, straight from the packed bytes into the two output stacks
with no temporaries: one table lookup per packed byte, its values written out unrolled. They
write the stacks in ``torch.channels_last`` memory format, the one the Q-network's
convolutions read (converting a uint8 stack to it costs torch more than the whole rebuild),
the sampled transitions split among torch's threads (:func:`~explore.sim.kernels.over_rows`).
Their values are identical to the torch path's (:func:`~explore.agents.packing.unpack_levels`
and concatenations, NCHW), which stays the reference the tests hold them to and the path on
other devices. :class:`RowGatherStorage` gathers the sampled rows of the packed fields with
``index_select``.
"""

import functools
from collections.abc import Sequence

import numba
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage
from torchrl.envs.transforms import Transform

from explore.agents.packing import digits_per_byte, pack_levels, packed_size, unpack_levels
from explore.contract import OBSERVATION_KEY, PLANNER_ACTION_KEY
from explore.sim.kernels import check_kernel, numba_serves, over_rows

_KEPT = (
    "action",
    "action_mask",  # Double DQN's next action respects the mask
    PLANNER_ACTION_KEY,  # the demonstration of the margin loss (PlannerHintTransform)
    ("next", PLANNER_ACTION_KEY),  # rebuilds the next observation's hint channel
    ("next", "action_mask"),
    "steps_to_next_obs",  # n-step returns (torchrl.data.postprocs.MultiStep)
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


#: the planner actions that rebuild the two observations' hint channels
_HINT_KEYS = (PLANNER_ACTION_KEY, ("next", PLANNER_ACTION_KEY))


def unpack_table(levels: int) -> np.ndarray:
    """``[256]`` uint64 words: byte ``j`` of entry ``b`` (little-endian) is digit ``j`` of the
    ``digits_per_byte(levels)`` that :func:`~explore.agents.packing.pack_levels` packs into
    byte ``b``."""
    digits = unpack_levels(torch.arange(256, dtype=torch.uint8)[:, None], levels, 8).numpy()
    shifts = 8 * np.arange(digits.shape[1], dtype=np.uint64)
    return (digits.astype(np.uint64) << shifts).sum(1).astype(np.uint64)


@functools.cache
def _unpacker(per_byte: int):
    """The compiled unpacking kernel for ``per_byte`` values a byte (a compile-time constant,
    so that the store of each value is unrolled)."""

    @numba.njit(cache=True, nogil=True)
    def unpack(packed: np.ndarray, table: np.ndarray, out: np.ndarray, channels: np.ndarray):
        """``packed`` ``[N, K * S]`` uint8 (``S = ceil(H * W / per_byte)`` bytes a channel) ->
        ``out[:, :, channels[k]]`` for ``k < K``, ``out`` the ``[N, H * W, C]`` uint8 stacks
        (channels last)."""
        pixels_per_channel = out.shape[1]
        full = pixels_per_channel // per_byte
        size = -(-pixels_per_channel // per_byte)
        for n in range(packed.shape[0]):
            pixels = out[n]
            for k in range(channels.shape[0]):
                channel, start = channels[k], k * size
                for s in range(full):
                    word = table[packed[n, start + s]]
                    for j in range(per_byte):
                        pixels[per_byte * s + j, channel] = (word >> (8 * j)) & 0xFF
                if full < size:  # the channel's last byte is partly padding
                    word = table[packed[n, start + full]]
                    for j in range(pixels_per_channel - per_byte * full):
                        pixels[per_byte * full + j, channel] = (word >> (8 * j)) & 0xFF

    return unpack


@numba.njit(cache=True, nogil=True)
def _fill_channel(out: np.ndarray, channel: int, values: np.ndarray) -> None:
    """``out[n, :, channel] = values[n]`` for ``[N, H * W, C]`` uint8 ``out``."""
    for n in range(out.shape[0]):
        out[n, :, channel] = values[n]


class CompactTransitions(Transform):
    """Packs transitions for the replay buffer and rebuilds them on sampling.

    Args:
        observation_shape: ``(C, H, W)`` of the observation.
        observation_key: the stacked ``[*, C, H, W]`` uint8 observation.
        num_frames: ``F``, the leading channels that are stacked frames (shifted by one each
            step); the remaining channels are stored in full for both observations.
        levels: how many values each of the ``C`` channels takes (pixels lie in ``[0,
            levels[c])``; the frames must share one); default 3 for the frames (belief
            values) and 16 for the others. :func:`~explore.agents.dqn.make_buffer` reads them
            from the observation spec.
        shifted_next: the next stack is the current one shifted by a frame (1-step
            transitions); False stores the next stack in full (n-step transitions).
        hint_channel: the channel that holds the planner hint (``planner_action + 1`` at every
            pixel), rebuilt from the stored actions instead of stored; None when there is none.
        kernel: how sampling rebuilds the observations: ``"torch"`` (any device; the
            reference), ``"numba"`` (CPU, :func:`_unpacker`; identical values, in
            ``channels_last`` memory format, several times faster), ``"auto"`` (default) numba
            for CPU tensors, else torch.
    """

    def __init__(
        self,
        observation_shape: tuple[int, int, int],
        observation_key: str = OBSERVATION_KEY,
        num_frames: int = 4,
        levels: Sequence[int] | None = None,
        shifted_next: bool = True,
        hint_channel: int | None = None,
        kernel: str = "auto",
    ) -> None:
        super().__init__(in_keys=[], out_keys=[])
        check_kernel(kernel)
        self.kernel = kernel
        channels = observation_shape[0]
        if not 0 < num_frames <= channels:
            raise ValueError(f"num_frames={num_frames} must be in [1, {channels}]")
        if hint_channel is not None:
            hint_channel %= channels
            if hint_channel < num_frames:
                raise ValueError(f"hint_channel={hint_channel} is one of the {num_frames} frames")
        self.hint_channel = hint_channel
        self.observation_shape = tuple(observation_shape)
        self.observation_key = observation_key
        self.num_frames = num_frames
        if levels is None:
            levels = [3] * num_frames + [16] * (channels - num_frames)
        self.levels = tuple(int(v) for v in levels)
        if len(self.levels) != channels or len(set(self.levels[:num_frames])) != 1:
            raise ValueError(
                f"levels must give one value count for each of the {channels} channels, the "
                f"{num_frames} frames sharing one; got {self.levels}"
            )
        for count in self.levels:
            digits_per_byte(count)  # in [2, 256]
        self.shifted_next = shifted_next
        kept = [c for c in range(num_frames, channels) if c != self.hint_channel]
        self._global_channels = np.array(kept, dtype=np.int64)
        self._tables = {count: unpack_table(count) for count in set(self.levels)}

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Called by ``ReplayBuffer.extend``: ``[N]`` transitions -> their packed form."""
        key, frames = self.observation_key, self.num_frames
        obs = tensordict.get(key)
        next_obs = tensordict.get(("next", key))
        if tuple(obs.shape[-3:]) != self.observation_shape or obs.dtype != torch.uint8:
            raise ValueError(
                f"{key} must be uint8 [*, {self.observation_shape}], got {obs.dtype} "
                f"{tuple(obs.shape)}"
            )
        self._check_levels(obs)
        self._check_levels(next_obs)
        packed = tensordict.select(*_KEPT, strict=False).clone(recurse=False)
        if self.hint_channel is not None:
            self._check_hint(obs, tensordict.get(PLANNER_ACTION_KEY))
            self._check_hint(next_obs, tensordict.get(("next", PLANNER_ACTION_KEY)))
        packed.set("frames", self._pack(obs, range(frames)))
        packed.set("global", self._pack(obs, self._global_channels.tolist()))
        next_frames = range(frames - 1 if self.shifted_next else 0, frames)
        packed.set(("next", "frame"), self._pack(next_obs, next_frames))
        packed.set(("next", "global"), self._pack(next_obs, self._global_channels.tolist()))
        return packed

    def packed_widths(self) -> dict[str | tuple[str, str], int]:
        """Bytes per transition of each packed field ``inv`` stores (a stored buffer of another
        observation or packing has other widths)."""
        pixels = self.observation_shape[1] * self.observation_shape[2]
        frame = packed_size(pixels, self.levels[0])
        glob = sum(packed_size(pixels, self.levels[c]) for c in self._global_channels.tolist())
        newest = 1 if self.shifted_next else self.num_frames
        return {
            "frames": self.num_frames * frame,
            "global": glob,
            ("next", "frame"): newest * frame,
            ("next", "global"): glob,
        }

    def _check_levels(self, obs: torch.Tensor) -> None:
        """Every channel ``c`` of ``[*, C, H, W]`` must lie in ``[0, levels[c])``."""
        if not obs.numel():
            return
        high = obs.reshape(-1, *obs.shape[-3:]).amax(dim=(0, 2, 3)).tolist()  # no copy
        for channel, (value, count) in enumerate(zip(high, self.levels, strict=True)):
            if value >= count:
                raise ValueError(
                    f"channel {channel} of {self.observation_key} holds value {value}, but "
                    f"levels[{channel}] = {count}"
                )

    def _pack(self, obs: torch.Tensor, channels: Sequence[int]) -> torch.Tensor:
        """``channels`` of ``[*, C, H, W]``, each packed on its own, concatenated: ``[*, sum_c
        packed_size(H * W, levels[c])]`` uint8."""
        pixels = obs.flatten(-2)
        parts = [pack_levels(pixels[..., c, :], self.levels[c]) for c in channels]
        return torch.cat(parts, dim=-1) if parts else pixels[..., 0, :0]

    def _unpack(self, packed: torch.Tensor, channels: Sequence[int]) -> torch.Tensor:
        """Inverse of :meth:`_pack`: ``[*, bytes]`` -> ``[*, len(channels), H, W]`` uint8."""
        height, width = self.observation_shape[1:]
        pixels, start, out = height * width, 0, []
        for c in channels:
            size = packed_size(pixels, self.levels[c])
            out.append(unpack_levels(packed[..., start : start + size], self.levels[c], pixels))
            start += size
        return torch.stack(out, dim=-2).unflatten(-1, (height, width))

    def _globals(self, obs: torch.Tensor) -> torch.Tensor:
        """The stored non-frame channels of ``[*, C, H, W]``: all but the hint's."""
        return obs[..., self._global_channels.tolist(), :, :]

    def _check_hint(self, obs: torch.Tensor, action: torch.Tensor | None) -> None:
        """The hint channel must be ``action + 1`` everywhere, or it could not be rebuilt."""
        hint = obs[..., self.hint_channel, :, :]
        if action is None or not torch.equal(hint, self._hint(action, hint.shape[-2:])):
            raise ValueError(
                f"channel {self.hint_channel} of {self.observation_key} is not the planner hint "
                f"({PLANNER_ACTION_KEY} + 1 at every pixel)"
            )

    @staticmethod
    def _hint(action: torch.Tensor, size: torch.Size) -> torch.Tensor:
        """``[*N]`` int64 planner actions -> their ``[*N, H, W]`` uint8 hint channel."""
        return (action + 1).to(torch.uint8)[..., None, None].expand(*action.shape, *size)

    def _with_hint(self, glob: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``[*, C - F - 1, H, W]`` stored channels -> ``[*, C - F, H, W]`` with the hint."""
        if self.hint_channel is None:
            return glob
        at = self.hint_channel - self.num_frames
        hint = self._hint(action, glob.shape[-2:])[..., None, :, :]
        return torch.cat([glob[..., :at, :, :], hint, glob[..., at:, :, :]], dim=-3)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Called on sampled data: rebuilds ``observation`` and ``("next", "observation")``."""
        if self._numba_for(tensordict.get("frames").device):
            obs, next_obs = self._unpack_numba(tensordict)
        else:
            obs, next_obs = self._unpack_torch(tensordict)
        out = tensordict.exclude("frames", "global", ("next", "frame"), ("next", "global"))
        out.set(self.observation_key, obs)
        out.set(("next", self.observation_key), next_obs)
        return out

    def _numba_for(self, device: torch.device) -> bool:
        """Whether sampled data on ``device`` is rebuilt by the numba kernels (CPU only)."""
        return numba_serves(self.kernel, device)

    def _unpack_torch(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """The reference rebuild: ``[*N]`` packed -> two ``[*N, C, H, W]`` uint8 stacks."""
        frames = self.num_frames
        kept = self._global_channels.tolist()
        stack = self._unpack(tensordict.get("frames"), range(frames))
        glob = self._unpack(tensordict.get("global"), kept)
        newest = [frames - 1] if self.shifted_next else range(frames)
        next_frames = self._unpack(tensordict.get(("next", "frame")), newest)
        if self.shifted_next:
            next_frames = torch.cat([stack[..., 1:, :, :], next_frames], dim=-3)
        next_glob = self._unpack(tensordict.get(("next", "global")), kept)
        if self.hint_channel is not None:
            glob = self._with_hint(glob, tensordict.get(PLANNER_ACTION_KEY))
            next_glob = self._with_hint(next_glob, tensordict.get(("next", PLANNER_ACTION_KEY)))
        return torch.cat([stack, glob], dim=-3), torch.cat([next_frames, next_glob], dim=-3)

    def _unpack_numba(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`_unpack_torch` by the numba kernels, into ``channels_last`` stacks."""
        channels, height, width = self.observation_shape
        frames, shape, num = self.num_frames, tensordict.batch_size, tensordict.batch_size.numel()
        obs = np.empty((num, height * width, channels), dtype=np.uint8)
        next_obs = np.empty_like(obs)

        def unpack(out: np.ndarray, packed: np.ndarray, rows: Sequence[int]) -> None:
            """Channels ``rows`` of ``out`` from ``packed`` (one after the other)."""
            start = 0
            for row in rows:
                count = self.levels[row]
                size = packed_size(height * width, count)
                kernel = _unpacker(digits_per_byte(count))
                kernel(packed[:, start : start + size], self._tables[count], out, np.array([row]))
                start += size

        def packed(key) -> np.ndarray:
            return tensordict.get(key).reshape(num, -1).numpy()

        stack, glob = packed("frames"), packed("global")
        next_frame, next_glob = packed(("next", "frame")), packed(("next", "global"))
        kept = self._global_channels.tolist()
        hints = None
        if self.hint_channel is not None:
            hints = [self._hint_values(tensordict.get(key)) for key in _HINT_KEYS]

        def rebuild(n: slice) -> None:
            """Both stacks of the sampled transitions ``n``."""
            unpack(obs[n], stack[n], range(frames))
            unpack(obs[n], glob[n], kept)
            if self.shifted_next:  # the next stack's first F - 1 frames are this one's last
                first = packed_size(height * width, self.levels[0])
                unpack(next_obs[n], stack[n, first:], range(frames - 1))
                unpack(next_obs[n], next_frame[n], [frames - 1])
            else:
                unpack(next_obs[n], next_frame[n], range(frames))
            unpack(next_obs[n], next_glob[n], kept)
            if hints is not None:
                for out, values in zip((obs, next_obs), hints, strict=True):
                    _fill_channel(out[n], self.hint_channel, values[n])

        over_rows(num, rebuild)
        return tuple(
            torch.from_numpy(x).reshape(*shape, height, width, channels).movedim(-1, -3)
            for x in (obs, next_obs)
        )

    @staticmethod
    def _hint_values(action: torch.Tensor) -> np.ndarray:
        """``[*N]`` int64 planner actions -> ``[N]`` uint8 hint values."""
        return (action + 1).to(torch.uint8).reshape(-1).numpy()

    _call = forward
    inv = _inv_call


class RowGatherStorage(LazyTensorStorage):
    """``LazyTensorStorage`` whose ``get`` of a 1-D tensor of row indices gathers each field
    with ``index_select``: for ``[capacity, K]`` uint8 fields that is about 10x faster than the
    advanced indexing ``LazyTensorStorage.get`` does (measured at 128 rows of 4,096 bytes).
    Every other index goes to ``LazyTensorStorage.get``."""

    def get(self, index):
        """``[N]`` transitions at ``index``; rows are checked to be in ``[0, len)``."""
        if not (
            isinstance(index, torch.Tensor)
            and index.ndim == 1
            and not index.dtype.is_floating_point
            and index.dtype != torch.bool
            and self.initialized
            and self.ndim == 1
        ):
            return super().get(index)
        if index.numel() and not 0 <= int(index.min()) <= int(index.max()) < len(self):
            raise IndexError(f"rows {index.tolist()} out of range [0, {len(self)})")
        stored = self._storage if self._is_full else self._storage[: self._len_along_dim0]
        index = index.to(stored.device)  # the sampler's rows are on the CPU
        return stored.apply(lambda field: field.index_select(0, index), batch_size=index.shape)


def bytes_per_transition(packed: TensorDictBase) -> float:
    """Mean bytes one stored (packed) transition takes in a tensordict of ``[N]`` transitions."""
    total = sum(v.numel() * v.element_size() for v in packed.values(True, True))
    return total / max(packed.numel(), 1)
