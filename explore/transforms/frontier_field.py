"""``FrontierFieldTransform``: which way the nearest frontier lies, as an egocentric image.

The image and how it is computed are those of :mod:`explore.transforms.field_torch` (its layer
codes ``FIELD_REACHABLE`` ... ``FIELD_FRONTIER`` included); this module is the TorchRL class
over those kernels, which also rewards progress along the field.

State: the field of each row's last observation is a
:class:`~explore.transforms.field_state.FieldState` (frontier and traversable blocks, geodesic
distances to the nearest frontier, the robot's own), kept as registered buffers and read as
:attr:`FrontierFieldTransform.field_state`; a
:class:`~explore.transforms.field_state.FrontierField` updates it. With ``update_radius_cells`` set,
the blocks are refreshed only around the robot after a step; ``None`` recomputes them from the
whole belief. ``forward`` (bare tensordicts, replay pipelines) is always stateless. On CPU the
update runs the numba kernels of :mod:`explore.transforms.field_numba` when numba imports
(``kernel="auto"``), with the same images and rewards as the torch kernels.
"""

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite

from explore.contract import BELIEF_KEY, FRONTIER_FIELD_KEY, FRONTIER_PROGRESS_KEY, POSE_KEY
from explore.sim.params import SimParams
from explore.transforms.common import BeliefImageTransform, BeliefPose
from explore.transforms.field_state import FieldState, FrontierField
from explore.transforms.field_torch import FIELD_FRONTIER


class FrontierFieldTransform(BeliefImageTransform):
    """Write the ``[*B, 1, C, C]`` uint8 frontier-field image (see the module docstring), and
    optionally reward progress along it.

    Progress reward (``progress_coef > 0``): after each step the reward gains
    ``progress_coef * progress``, where ``progress`` (metres, also written under
    ``progress_key`` as ``[*B, 1]`` float32) is how much the step shortened the way to the
    nearest frontier, both ends measured on the field of the observation the action was chosen
    from: ``clamp(d_t(p_t) - d_t(p_{t+1}), -forward_m, forward_m)``, and ``-forward_m`` when the
    new position lies beyond that field's reach. Turns in place score 0, so do steps when no
    frontier was reachable. Unlike a potential on the current nearest frontier, revealing that
    frontier (which makes the next one farther) is never punished. The transform remembers the
    field of the last observation for this, so the reward needs the env loop (reset, step);
    ``forward`` only writes the image.

    Args:
        params: the env's simulator parameters (crop, turn step, robot radius, forward move).
        block: planning block side in cells (4 = 0.25 m at the ``houseexpo`` preset; at most
            the robot's diameter, or walls may leak).
        min_frontier_cells: frontier cells a block needs to count as a frontier block.
        update_radius_cells: half-side of the square around the robot where one env step can
            change the belief's frontier cells (e.g. :func:`explore.sim.frontier.update_radius_for`
            for :class:`~explore.envs.GridExplorerEnv`): the transform keeps each row's blocks
            between steps and refreshes only there (a reset recomputes the reset rows). None
            (default) recomputes the blocks from the whole belief every time, which is right
            for envs whose beliefs can change anywhere.
        progress_coef: weight of the progress reward (0: the reward is left alone).
        in_keys: ``(belief_key, pose_key)``; the reward is the env's ``"reward"``.
        out_key: where the image goes.
        progress_key: where the progress goes (only with ``progress_coef > 0``).
        kernel: ``"auto"`` (default: numba on CPU when it imports, else torch), ``"torch"``
            (the reference) or ``"numba"`` (CPU only); see
            :class:`~explore.transforms.field_state.FrontierField`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from explore.contract import FREE, UNKNOWN
        >>> from explore.sim import SimParams
        >>> from explore.transforms.field_torch import FIELD_FRONTIER, FIELD_PATH
        >>> from explore.transforms import FrontierFieldTransform
        >>> belief = torch.full((2, 128, 128), UNKNOWN, dtype=torch.uint8)
        >>> belief[:, 32:96, 32:96] = FREE
        >>> pose = torch.tensor([[64.5, 64.5, 0.0], [40.5, 40.5, 1.57]])
        >>> td = TensorDict({"belief": belief, "pose": pose}, batch_size=[2])
        >>> transform = FrontierFieldTransform(SimParams(), block=4)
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
        block: int = 4,
        min_frontier_cells: int = 2,
        update_radius_cells: int | None = None,
        progress_coef: float = 0.0,
        in_keys: Sequence = (BELIEF_KEY, POSE_KEY),
        out_key: str = FRONTIER_FIELD_KEY,
        progress_key: str = FRONTIER_PROGRESS_KEY,
        kernel: str = "auto",
    ) -> None:
        if block < 1 or block > 15:
            raise ValueError(f"block must be in [1, 15] cells, got {block}")
        if not 1 <= min_frontier_cells <= block * block:
            raise ValueError(
                f"min_frontier_cells must be in [1, block**2 = {block * block}], got "
                f"{min_frontier_cells}"
            )
        if progress_coef < 0:
            raise ValueError(f"progress_coef must be >= 0, got {progress_coef}")
        if len(in_keys) != 2:
            raise ValueError(f"in_keys must be (belief_key, pose_key), got {in_keys}")
        out_keys = [out_key] + ([progress_key] if progress_coef > 0 else [])
        super().__init__(in_keys=list(in_keys), out_keys=out_keys)
        self.params = params
        self.block = block
        self.min_frontier_cells = min_frontier_cells
        self.update_radius_cells = update_radius_cells
        self.progress_coef = progress_coef
        self.kernel = kernel
        self._field = FrontierField(params, block, min_frontier_cells, update_radius_cells, kernel)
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

    @property
    def field_state(self) -> FieldState | None:
        """The field of every row's last observation in the env loop (None before the first
        reset): read it, e.g. ``field_state.distance`` for the geodesic distances (see
        :mod:`explore.transforms.field_state`), never write into it; the next step updates it in
        place."""
        if self._frontier_blocks is None:
            return None
        return FieldState(*(getattr(self, name) for name in self._STATE))

    def _update(
        self, belief: torch.Tensor, pose: torch.Tensor, mode: str, rows: torch.Tensor | None
    ) -> FieldState:
        """The field of ``belief`` ``[N, H, W]`` and ``pose`` ``[N, 3]``: from scratch
        (``"stateless"``), or from the kept one, which it replaces."""
        if mode == "stateless":
            return self._field.reset(belief, pose)
        kept = self.field_state if self._state_fits(belief, self._STATE[0]) else None
        if mode == "step" and kept is not None:
            state = self._field.step(kept, belief, pose)
        else:
            state = self._field.reset(belief, pose, kept, rows)
        for name, value in zip(self._STATE, state, strict=True):
            setattr(self, name, value)
        self._state_shape = tuple(belief.shape)
        return state

    def _progress(self, pose: torch.Tensor) -> torch.Tensor:
        """``[N]`` metres the last step shortened the way, on the kept (previous) field."""
        kept = self.field_state
        before, after = kept.robot_distance, self._field.distance_at(kept, pose)
        step = self.params.forward_m
        progress = ((before - after) * self.block * self.params.cell_size_m).clamp(-step, step)
        progress = torch.where(torch.isfinite(after), progress, -step)
        return torch.where(torch.isfinite(before), progress, 0.0)

    def _image(
        self,
        tensordict: TensorDictBase,
        inputs: BeliefPose,
        mode: str,
        rows: torch.Tensor | None = None,
    ) -> TensorDictBase:
        """Write the image (and on a step the progress reward) into ``tensordict``; ``mode``
        is ``"stateless"``, ``"reset"`` (of the ``rows``) or ``"step"``."""
        flat_belief, flat_pose, batch_shape = inputs.belief, inputs.pose, inputs.batch_shape
        if self.progress_coef > 0 and mode != "stateless":
            progress = torch.zeros(flat_pose.shape[0], device=flat_pose.device)
            if mode == "step" and self._state_fits(flat_belief, self._STATE[0]):
                progress = self._progress(flat_pose)
                reward = tensordict.get("reward")
                tensordict.set("reward", reward + self.progress_coef * progress.view_as(reward))
            tensordict.set(self.out_keys[1], progress.view(*batch_shape, 1))
        state = self._update(flat_belief, flat_pose, mode, rows)
        image = self._field.image(state, flat_pose, tuple(flat_belief.shape[-2:]))
        tensordict.set(self.out_keys[0], image.view(*batch_shape, *image.shape[1:]))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """The image, and the progress (metres, declared as an observation like the APF
        reward's ``R_e``: a second reward key would make ``env.reward_key`` ambiguous)."""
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
