"""``FrontierFieldTransform``: which way the nearest frontier lies, as an egocentric image.

The image and how it is computed are those of :mod:`explore.transforms.field_torch` (its layer
codes ``FIELD_REACHABLE`` ... ``FIELD_FRONTIER`` included); this module is the TorchRL class
over those kernels, which also measures the progress along the field (a reward term).

State: the field of each row's last observation is a
:class:`~explore.transforms.field_state.FieldState` (frontier and traversable blocks, geodesic
distances to the nearest frontier, the robot's own), kept as registered buffers and read as
:attr:`FrontierFieldTransform.field_state`; a
:class:`~explore.transforms.field_state.FrontierField` updates it. With ``update_radius_cells`` set,
the blocks are refreshed only around the robot after a step; ``None`` recomputes them from the
whole belief. ``forward`` (bare tensordicts, replay pipelines) is always stateless. On CPU the
update runs the numba kernels of :mod:`explore.transforms.field_numba` (``kernel="auto"``),
with the same images and progress as the torch kernels.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite

from explore.contract import BELIEF_KEY, FRONTIER_FIELD_KEY, FRONTIER_PROGRESS_KEY, POSE_KEY
from explore.sim.params import SimParams
from explore.transforms.common import (
    BeliefImageTransform,
    BeliefPose,
    EnvParts,
    check_range,
    make_settings,
    observed,
)
from explore.transforms.field_state import FieldState, FrontierField
from explore.transforms.field_torch import FIELD_FRONTIER


@dataclass
class FrontierFieldSettings:
    """The frontier field (``env.frontier_field``): its blocks shape the observation, its
    progress weight the reward."""

    block: int = observed(4)
    """planning block side, cells (4 = 0.25 m at the houseexpo preset; at most the robot's
    diameter, or walls may leak)"""
    min_frontier_cells: int = observed(2)
    """frontier cells a block needs to count as a frontier block"""
    progress_coef: float = 0.0
    """weight of the progress term in the reward, per metre (0: no progress term)"""

    def __post_init__(self) -> None:
        check_range("block", self.block, 1, 15)
        check_range("min_frontier_cells", self.min_frontier_cells, 1, self.block**2)
        check_range("progress_coef", self.progress_coef, 0.0)


class FrontierFieldTransform(BeliefImageTransform):
    """Write the ``[*B, 1, C, C]`` uint8 frontier-field image (see the module docstring), and
    with ``progress_coef > 0`` the progress along it, a reward term.

    Progress: after each step, ``progress`` (metres, written under ``progress_key`` as ``[*B,
    1]`` float32; 0 at a reset) is how much the step shortened the way to the nearest
    frontier, both ends measured on the field of the observation the action was chosen from:
    ``clamp(d_t(p_t) - d_t(p_{t+1}), -forward_m, forward_m)``, and ``-forward_m`` when the new
    position lies beyond that field's reach. Turns in place score 0, so do steps when no
    frontier was reachable. Unlike a potential on the current nearest frontier, revealing that
    frontier (which makes the next one farther) is never punished. The transform remembers the
    field of the last observation for this, so the progress needs the env loop (reset, step);
    ``forward`` only writes the image. The reward gains ``progress_coef * progress`` where a
    :class:`~explore.transforms.reward_terms.RewardTermsSum` adds :attr:`reward_terms`
    (:func:`explore.pipeline.make_env` does).

    Args:
        params: the env's simulator parameters (crop, turn step, robot radius, forward move).
        settings: block size, frontier threshold, progress weight
            (:class:`FrontierFieldSettings`); or pass its fields as keywords over its defaults.
        update_radius_cells: half-side of the square around the robot where one env step can
            change the belief's frontier cells (e.g. :func:`explore.sim.frontier.update_radius_for`
            for :class:`~explore.envs.GridExplorerEnv`): the transform keeps each row's blocks
            between steps and refreshes only there (a reset recomputes the reset rows). None
            (default) recomputes the blocks from the whole belief every time, which is right
            for envs whose beliefs can change anywhere.
        in_keys: ``(belief_key, pose_key)``.
        out_key: where the image goes.
        progress_key: where the progress goes (only with ``progress_coef > 0``).
        kernel: ``"auto"`` (default: numba on CPU, else torch), ``"torch"``
            (the reference) or ``"numba"`` (CPU only); see
            :class:`~explore.transforms.field_state.FrontierField`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from explore.contract import FREE, UNKNOWN
        >>> from explore.sim import SimParams
        >>> from explore.transforms.field_torch import FIELD_FRONTIER, FIELD_PATH
        >>> from explore.transforms import FrontierFieldSettings, FrontierFieldTransform
        >>> belief = torch.full((2, 128, 128), UNKNOWN, dtype=torch.uint8)
        >>> belief[:, 32:96, 32:96] = FREE
        >>> pose = torch.tensor([[64.5, 64.5, 0.0], [40.5, 40.5, 1.57]])
        >>> td = TensorDict({"belief": belief, "pose": pose}, batch_size=[2])
        >>> transform = FrontierFieldTransform(SimParams(), FrontierFieldSettings(block=4))
        >>> transform  # doctest: +NORMALIZE_WHITESPACE
        FrontierFieldTransform(block=4, min_frontier_cells=2, update_radius_cells=None,
            progress_coef=0.0, kernel='auto', in_keys=['belief', 'pose'],
            out_keys=['frontier_field'])
        >>> image = transform(td)["frontier_field"]
        >>> image.shape, image.dtype
        (torch.Size([2, 1, 64, 64]), torch.uint8)
        >>> int(image[0, 0, 32, 32]) == FIELD_PATH  # the way starts at the robot
        True
        >>> int(image.max()) == FIELD_FRONTIER
        True
    """

    _STATE = (
        "_frontier_blocks",
        "_traversable_blocks",
        "_last_distance",
        "_last_robot_distance",
        "_seen_belief",
    )
    """The buffers holding :attr:`field_state`, in the order of the fields of
    :class:`~explore.transforms.field_state.FieldState`."""

    def __init__(
        self,
        params: SimParams,
        settings: FrontierFieldSettings | None = None,
        *,
        update_radius_cells: int | None = None,
        in_keys: Sequence = (BELIEF_KEY, POSE_KEY),
        out_key: str = FRONTIER_FIELD_KEY,
        progress_key: str = FRONTIER_PROGRESS_KEY,
        kernel: str = "auto",
        **values,
    ) -> None:
        settings = make_settings(FrontierFieldSettings, settings, values)
        if len(in_keys) != 2:
            raise ValueError(f"in_keys must be (belief_key, pose_key), got {in_keys}")
        block, progress_coef = settings.block, settings.progress_coef
        out_keys = [out_key] + ([progress_key] if progress_coef > 0 else [])
        super().__init__(in_keys=list(in_keys), out_keys=out_keys)
        self.params = params
        self.block = block
        self.min_frontier_cells = settings.min_frontier_cells
        self.update_radius_cells = update_radius_cells
        self.progress_coef = progress_coef
        self.kernel = kernel
        self._field = FrontierField(
            params, block, self.min_frontier_cells, update_radius_cells, kernel
        )
        self._frontier_blocks: torch.Tensor | None
        self._traversable_blocks: torch.Tensor | None
        self._last_distance: torch.Tensor | None
        self._last_robot_distance: torch.Tensor | None
        self._seen_belief: torch.Tensor | None
        self._register_state(*self._STATE)

    def _settings(self) -> dict:
        return {
            "block": self.block,
            "min_frontier_cells": self.min_frontier_cells,
            "update_radius_cells": self.update_radius_cells,
            "progress_coef": self.progress_coef,
            "kernel": self.kernel,
        }

    @classmethod
    def for_env(cls, env: EnvParts, settings: FrontierFieldSettings) -> "FrontierFieldTransform":
        """The transform of a composed env: incremental."""
        return cls(env.params, settings, update_radius_cells=env.update_radius_cells)

    @property
    def reward_terms(self) -> dict:
        """The progress, weighted by ``progress_coef`` (none when it is 0)."""
        return {self.out_keys[1]: self.progress_coef} if self.progress_coef > 0 else {}

    @property
    def field_state(self) -> FieldState | None:
        """The field of every row's last observation in the env loop (None before the first
        reset): read it, e.g. ``field_state.distance`` for the geodesic distances (see
        :mod:`explore.transforms.field_state`), never write into it; the next step updates it in
        place."""
        if self._frontier_blocks is None:
            return None
        return FieldState(*(getattr(self, name) for name in self._STATE))

    def _keep(self, belief: torch.Tensor, state: FieldState) -> None:
        """Keep ``state`` as the field of every row, of beliefs ``[N, H, W]``."""
        for name, value in zip(self._STATE, state, strict=True):
            setattr(self, name, value)
        self._state_shape = tuple(belief.shape)

    def _kept(self, belief: torch.Tensor) -> FieldState | None:
        """The kept field, if it was made for beliefs of this shape and device."""
        return self.field_state if self._state_fits(belief, self._STATE[0]) else None

    def _progress(self, pose: torch.Tensor) -> torch.Tensor:
        """``[N]`` metres the last step shortened the way, on the kept (previous) field."""
        kept = self.field_state
        before, after = kept.robot_distance, self._field.distance_at(kept, pose)
        step = self.params.forward_m
        progress = ((before - after) * self.block * self.params.cell_size_m).clamp(-step, step)
        progress = torch.where(torch.isfinite(after), progress, -step)
        return torch.where(torch.isfinite(before), progress, 0.0)

    def _write(
        self, tensordict: TensorDictBase, inputs: BeliefPose, state: FieldState
    ) -> TensorDictBase:
        """Write the image of ``state`` seen from the poses."""
        image = self._field.image(state, inputs.pose, tuple(inputs.belief.shape[-2:]))
        tensordict.set(self.out_keys[0], image.view(*inputs.batch_shape, *image.shape[1:]))
        return tensordict

    def _write_progress(
        self, tensordict: TensorDictBase, inputs: BeliefPose, progress: torch.Tensor | None
    ) -> None:
        """Write ``progress`` ``[N]`` (None: zeros) when the transform measures it."""
        if self.progress_coef > 0:
            if progress is None:
                progress = torch.zeros(inputs.pose.shape[0], device=inputs.pose.device)
            tensordict.set(self.out_keys[1], progress.view(*inputs.batch_shape, 1))

    def _image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        return self._write(tensordict, inputs, self._field.reset(inputs.belief, inputs.pose))

    def _reset_image(
        self, tensordict: TensorDictBase, inputs: BeliefPose, rows: torch.Tensor
    ) -> TensorDictBase:
        self._write_progress(tensordict, inputs, None)
        kept = self._kept(inputs.belief)
        state = self._field.reset(inputs.belief, inputs.pose, kept, rows)
        self._keep(inputs.belief, state)
        return self._write(tensordict, inputs, state)

    def _step_image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        kept = self._kept(inputs.belief)
        progress = None if kept is None else self._progress(inputs.pose)
        self._write_progress(tensordict, inputs, progress)
        if kept is None:
            state = self._field.reset(inputs.belief, inputs.pose)
        else:
            state = self._field.step(kept, inputs.belief, inputs.pose)
        self._keep(inputs.belief, state)
        return self._write(tensordict, inputs, state)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """The image, and the progress (metres, declared as an observation like the APF
        term ``R_e``: a second reward key would make ``env.reward_key`` ambiguous)."""
        device = self._belief_device(observation_spec)
        side = self.params.crop_cells
        observation_spec[self.out_keys[0]] = Bounded(
            0,
            FIELD_FRONTIER,
            (*observation_spec.shape, 1, side, side),
            dtype=torch.uint8,
            device=device,
        )
        if self.progress_coef > 0:
            step = self.params.forward_m
            observation_spec[self.out_keys[1]] = Bounded(
                -step, step, (*observation_spec.shape, 1), dtype=torch.float32, device=device
            )
        return observation_spec
