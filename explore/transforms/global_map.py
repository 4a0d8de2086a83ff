"""``GlobalMapTransform``: a fixed-size image of the explored map with frontiers and robot pose.

The reference paper (section 4.2, Fig. 4) feeds the agent an image of the whole explored map on
which the frontiers, the obstacles and the robot's pose are drawn. This transform renders it
from ``belief`` and ``pose`` at ``size x size`` pixels:

* the map is placed, centred, on a square canvas of ``size * s`` cells with
  ``s = ceil(max(H, W) / size)`` (padding, never stretching, so the aspect ratio is kept), and
  every pixel pools an ``s x s`` block of cells: a pixel shows a layer when *any* of its cells
  does, so downsampling never erases a one-cell wall or frontier;
* frontier cells are those of :func:`explore.sim.frontier.frontier_mask` (all of them, whatever
  their cluster size);
* the robot is drawn at the pixel holding its position, and its heading as the neighbouring
  pixel one step along the forward vector ``(-sin h, cos h)`` (rounded to the 8-neighbourhood).

Encodings (``encoding=``):

* ``"single"`` -- ``C = 1``: ``UNKNOWN=0``, ``FREE=1``, ``OCCUPIED=2`` (as in the belief),
  ``GLOBAL_FRONTIER=3``, ``GLOBAL_ROBOT=4``, ``GLOBAL_HEADING=5``; a pixel whose block holds
  several kinds shows the highest value (robot > heading > frontier > obstacle > free >
  unknown), so a wall and a frontier in the same block show as frontier -- use ``"layers"``
  to keep both;
* ``"layers"`` -- ``C = 4`` binary channels in the order of :data:`LAYERS`: obstacle, frontier,
  robot (2 at the robot's pixel, 1 at its heading pixel), known free.

Incremental state: with ``update_radius_cells`` set (e.g.
:func:`explore.sim.frontier.update_radius_for` for :class:`~explore.envs.GridExplorerEnv`),
the transform keeps the pooled map of each env row between steps (a registered buffer) and
after a step recomputes only the pixels whose blocks meet the square of that half-side around
the new pose; a reset recomputes the reset rows. The cells of that square come from a
:func:`~explore.sim.word_window.word_window`, which a
:class:`~explore.sim.word_window.WordWindowCache` handed to ``word_windows`` shares with the
other transforms of the step (:func:`explore.pipeline.make_env` does so). ``None`` (default)
recomputes the whole image every time, which is right for envs whose beliefs can change
anywhere. ``forward`` (bare tensordicts, replay buffers, ``nn.Sequential``) is always
stateless.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite

from explore.contract import BELIEF_KEY, FREE, GLOBAL_MAP_KEY, OCCUPIED, POSE_KEY
from explore.sim.frontier import OUTSIDE, check_connectivity, window_frontier
from explore.sim.kernels import check_kernel, numba_serves, over_rows, rows_of
from explore.sim.word_window import (
    CODE_FREE,
    CODE_FRONTIER,
    CODE_OCCUPIED,
    CODE_OTHER,
    WordWindow,
    WordWindowCache,
    word_window,
    word_window_applies,
)
from explore.transforms import global_map_numba
from explore.transforms.common import (
    BeliefImageTransform,
    BeliefPose,
    EnvParts,
    make_settings,
    observed,
)

GLOBAL_FRONTIER = 3
"""``"single"`` encoding: a pixel holding a frontier cell (above ``UNKNOWN``, ``FREE``,
``OCCUPIED``, the belief's own values)."""
GLOBAL_ROBOT = 4
"""``"single"`` encoding: the robot's pixel."""
GLOBAL_HEADING = 5
"""``"single"`` encoding: the pixel one step ahead of the robot; the image's largest value."""
LAYERS = ("obstacle", "frontier", "robot", "free")
"""``"layers"`` encoding: the channels, in order."""
ENCODINGS = ("single", "layers")


@dataclass
class GlobalMapSettings:
    """What the global map shows (``env.global_map``); both shape the observation."""

    encoding: str = observed("single")
    """single (1 channel: the codes above) | layers (4 binary channels, :data:`LAYERS`)"""
    connectivity: int = observed(4)
    """4 or 8, the frontier test's neighbourhood"""

    def __post_init__(self) -> None:
        if self.encoding not in ENCODINGS:
            raise ValueError(f"encoding must be one of {ENCODINGS}, got {self.encoding!r}")
        check_connectivity(self.connectivity)


class GlobalMapTransform(BeliefImageTransform):
    """Write a ``[*B, C, size, size]`` uint8 global map image (see the module docstring).

    Args:
        settings: the encoding and the frontier test (:class:`GlobalMapSettings`); or pass
            its fields as keywords (``encoding="layers"``) over its defaults.
        size: image side in pixels.
        update_radius_cells: half-side of the square around the robot refreshed after a step
            (cells), or None to recompute the whole image each time.
        in_keys: ``(belief_key, pose_key)``.
        out_key: where the image goes.
        word_windows: the env step's shared
            :class:`~explore.sim.word_window.WordWindowCache`; None (default) computes the
            window alone.
        kernel: :data:`~explore.sim.kernels.KERNELS`: what does the incremental refresh
            (``"auto"``: the numba kernels of :mod:`explore.transforms.global_map_numba` on CPU);
            the image is the same.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from explore.contract import FREE, UNKNOWN
        >>> from explore.transforms import GlobalMapTransform
        >>> belief = torch.full((2, 128, 128), UNKNOWN, dtype=torch.uint8)
        >>> belief[:, 32:96, 32:96] = FREE
        >>> pose = torch.tensor([[64.5, 64.5, 0.0], [40.5, 40.5, 1.57]])
        >>> td = TensorDict({"belief": belief, "pose": pose}, batch_size=[2])
        >>> transform = GlobalMapTransform(size=32)
        >>> transform  # doctest: +NORMALIZE_WHITESPACE
        GlobalMapTransform(size=32, encoding='single', update_radius_cells=None,
            connectivity=4, kernel='auto', in_keys=['belief', 'pose'], out_keys=['global_map'])
        >>> image = transform(td)["global_map"]
        >>> image.shape, image.dtype
        (torch.Size([2, 1, 32, 32]), torch.uint8)
        >>> int(image[0, 0, 16, 16]), int(image[0, 0, 16, 17])  # robot, then heading (east)
        (4, 5)
        >>> int(image[0, 0, 16, 8])  # the frontier: free cells at the edge of the unknown
        3
    """

    def __init__(
        self,
        settings: GlobalMapSettings | None = None,
        *,
        size: int = 64,
        update_radius_cells: int | None = None,
        in_keys: Sequence = (BELIEF_KEY, POSE_KEY),
        out_key: str = GLOBAL_MAP_KEY,
        word_windows: WordWindowCache | None = None,
        kernel: str = "auto",
        **values,
    ) -> None:
        settings = make_settings(GlobalMapSettings, settings, values)
        check_kernel(kernel)
        if size < 2:
            raise ValueError(f"size must be >= 2, got {size}")
        if len(in_keys) != 2:
            raise ValueError(f"in_keys must be (belief_key, pose_key), got {in_keys}")
        super().__init__(in_keys=list(in_keys), out_keys=[out_key])
        self.size = size
        self.encoding = settings.encoding
        self.update_radius_cells = update_radius_cells
        self.connectivity = settings.connectivity
        self.word_windows = word_windows
        self.kernel = kernel
        self._pooled: torch.Tensor | None  # [N, L, size, size] uint8 (see _pool)
        self._register_state("_pooled")

    def _settings(self) -> dict:
        return {
            "size": self.size,
            "encoding": self.encoding,
            "update_radius_cells": self.update_radius_cells,
            "connectivity": self.connectivity,
            "kernel": self.kernel,
        }

    @classmethod
    def for_env(cls, env: EnvParts, settings: GlobalMapSettings) -> "GlobalMapTransform":
        """The transform of a composed env: the crop's size, incremental, sharing the window."""
        return cls(
            settings,
            size=env.params.crop_cells,
            update_radius_cells=env.update_radius_cells,
            word_windows=env.word_windows,
        )

    @property
    def channels(self) -> int:
        return 1 if self.encoding == "single" else len(LAYERS)

    # ---------------------------------------------------------------- geometry
    def _geometry(self, height: int, width: int) -> tuple[int, int, int]:
        """Cells per pixel ``s`` and the map's offset ``(row, col)`` on the canvas."""
        scale = -(-max(height, width) // self.size)
        side = scale * self.size
        return scale, (side - height) // 2, (side - width) // 2

    def _pool(self, belief: torch.Tensor, first: torch.Tensor, span: int) -> torch.Tensor:
        """Pixels ``first .. first + span`` (per row and column) of each map.

        Args:
            belief: ``[N, H, W]`` uint8.
            first: ``[N, 2]`` int64 first pixel ``(row, col)`` of each window.

        Returns:
            ``[N, L, span, span]`` uint8 pooled layers without the robot: ``L = 1`` code
            (``single``) or ``L = 3`` (obstacle, frontier, free).
        """
        scale, off_row, off_col = self._geometry(*belief.shape[1:])
        offset = torch.tensor([off_row, off_col], device=belief.device)
        side = span * scale
        cells, frontier = window_frontier(
            belief, first * scale - offset, (side, side), self.connectivity
        )
        num = belief.shape[0]
        if self.encoding == "single":
            code = cells.masked_fill(cells == OUTSIDE, 0).masked_fill_(frontier, GLOBAL_FRONTIER)
            code = code.view(num, span, scale, span, scale).amax(4).amax(2)
            return code[:, None]
        layers = torch.stack([cells == OCCUPIED, frontier, cells == FREE], dim=1)
        return layers.view(num, 3, span, scale, span, scale).any(5).any(3).to(torch.uint8)

    def _full(self, belief: torch.Tensor) -> torch.Tensor:
        first = torch.zeros(belief.shape[0], 2, dtype=torch.int64, device=belief.device)
        return self._pool(belief, first, self.size)

    def _robot_pixels(self, pose: torch.Tensor, map_shape: tuple[int, int]) -> torch.Tensor:
        """``[N, 3]`` pose -> ``[N, 2, 2]`` int64 pixels ``(row, col)`` of robot and heading."""
        scale, off_row, off_col = self._geometry(*map_shape)
        offset = torch.tensor([off_row, off_col], device=pose.device, dtype=pose.dtype)
        centre = torch.floor((pose[:, :2] + offset) / scale).to(torch.int64)
        step = torch.stack([-torch.sin(pose[:, 2]), torch.cos(pose[:, 2])], dim=-1)
        heading = centre + torch.round(step).to(torch.int64)
        return torch.stack([centre, heading], dim=1).clamp(0, self.size - 1)

    def _render(
        self, pooled: torch.Tensor, pose: torch.Tensor, map_shape: tuple[int, int]
    ) -> torch.Tensor:
        """Pooled layers ``[N, L, S, S]`` + pose ``[N, 3]`` -> image ``[N, C, S, S]`` uint8."""
        num, size = pooled.shape[0], self.size
        pixels = self._robot_pixels(pose, map_shape)
        flat_pixel = pixels[..., 0] * size + pixels[..., 1]  # [N, 2]: robot, heading
        rows = torch.arange(num, device=pose.device)
        if self.encoding == "single":
            image = pooled.clone()
            values = (GLOBAL_HEADING, GLOBAL_ROBOT)
        else:
            zeros = torch.zeros_like(pooled[:, :1])
            image = torch.cat([pooled[:, :2], zeros, pooled[:, 2:]], dim=1)
            rows = rows * len(LAYERS) + LAYERS.index("robot")
            values = (1, 2)
        flat = image.view(-1, size * size)
        flat[rows, flat_pixel[:, 1]] = values[0]
        flat[rows, flat_pixel[:, 0]] = values[1]
        return image

    # ------------------------------------------------------------------ state
    def _refresh_words(
        self, belief: torch.Tensor, pose: torch.Tensor, source: torch.Tensor
    ) -> bool:
        """:meth:`_refresh` from a :func:`~explore.sim.word_window.word_window` of the cells
        around each robot (shared through ``word_windows``); only the pixels that meet the
        square are rewritten. False (nothing done) where it cannot serve."""
        height, width = belief.shape[1:]
        scale, off_row, off_col = self._geometry(height, width)
        radius = self.update_radius_cells
        reach = radius + max(8, scale)
        if not word_window_applies(belief, reach):
            return False
        cell = torch.floor(pose[:, :2]).to(torch.int64)
        window = word_window(
            belief, cell, reach, self.connectivity, self.word_windows, source, self.kernel
        )
        span = min(self.size, 2 * radius // scale + 2)
        if numba_serves(self.kernel, belief.device):
            arrays, cells, pooled = window.arrays(np.uint8), cell.numpy(), self._pooled.numpy()
            geometry = global_map_numba.PoolGeometry(
                (height, width), (off_row, off_col), scale, radius, span, self.encoding == "single"
            )
            # a part that returns False leaves its rows alone; _refresh then redoes them all
            return all(
                over_rows(
                    cells.shape[0],
                    lambda rows: global_map_numba.refresh_global_map(
                        rows_of(arrays, rows), cells[rows], geometry, pooled[rows]
                    ),
                )
            )
        return self._pool_words(window, cell, (height, width), span)

    def _pool_words(
        self, window: WordWindow, cell: torch.Tensor, map_shape: tuple[int, int], span: int
    ) -> bool:
        """The torch path of :meth:`_refresh_words`: pool the ``span x span`` pixels around
        each robot ``cell`` ``[N, 2]`` int64 from its ``window``, rewrite those that meet the
        refreshed square; False (nothing done) where a cell holds a value outside the
        contract (``"single"``)."""
        height, width = map_shape
        scale, off_row, off_col = self._geometry(height, width)
        radius = self.update_radius_cells
        codes = window.codes
        num, win_rows, win_words = codes.shape
        size, device = self.size, codes.device
        offset = torch.tensor([off_row, off_col], device=device)
        first = torch.div(cell + offset - radius, scale, rounding_mode="floor")
        first = first.clamp(0, size - span)
        pixel = first[..., None] + torch.arange(span, device=device)  # [N, 2, span]
        low = pixel * scale - offset[:, None]  # first map cell of each pixel row / column
        meets = (low + scale > (cell - radius)[..., None]) & (low <= (cell + radius)[..., None])
        inner = torch.arange(scale, device=device)
        # rows: OR the words of each pixel's cell rows (off-map rows read 0)
        map_row = low[:, 0, :, None] + inner  # [N, span, scale]
        local = (map_row - window.row0[:, None, None]).clamp(0, win_rows - 1)
        picked = codes.gather(1, local.view(num, -1, 1).expand(-1, -1, win_words))
        picked = picked.view(num, span, scale, win_words)
        picked = picked * ((map_row >= 0) & (map_row < height))[..., None]
        pooled = picked[:, :, 0].clone()
        for i in range(1, scale):
            pooled |= picked[:, :, i]
        # columns: the same on the bytes of the pooled rows
        cells = pooled.view(torch.uint8)  # [N, span, 8 * words]
        map_col = low[:, 1, :, None] + inner  # [N, span, scale]
        local = (map_col - window.col0[:, None, None]).clamp(0, cells.shape[2] - 1)
        picked = cells.gather(2, local.view(num, 1, -1).expand(-1, span, -1))
        in_map = ((map_col >= 0) & (map_col < width)).view(num, 1, -1)
        picked = (picked * in_map).view(num, span, span, scale)
        bits = picked[..., 0].clone()
        for i in range(1, scale):
            bits |= picked[..., i]
        if self.encoding == "single":
            if bool((bits & CODE_OTHER).any()):
                return False  # cells outside the contract's values: the exact slow path
            lut = torch.tensor([0, 1, 2, 2, 3, 3, 3, 3], dtype=torch.uint8, device=device)
            window_px = lut[(bits & 7).long()][:, None]  # free 1, occupied 2, frontier 3
        else:
            window_px = torch.stack(
                [bits & CODE_OCCUPIED, bits & CODE_FRONTIER, bits & CODE_FREE], dim=1
            ).clamp_(max=1)
        layers = window_px.shape[1]
        base = torch.arange(num * layers, device=device).view(num, layers, 1, 1) * size
        rows, cols = pixel[:, None, 0, :, None], pixel[:, None, 1, None, :]
        index = ((base + rows) * size + cols).view(-1)
        keep = (meets[:, None, 0, :, None] & meets[:, None, 1, None, :]).expand_as(window_px)
        flat = self._pooled.view(-1)
        values = torch.where(keep.reshape(-1), window_px.reshape(-1), flat[index])
        flat.index_copy_(0, index, values)
        return True

    def _refresh(self, belief: torch.Tensor, pose: torch.Tensor) -> None:
        """Recompute the pixels near each robot of the stored pooled maps."""
        scale, off_row, off_col = self._geometry(*belief.shape[1:])
        radius = self.update_radius_cells
        span = min(self.size, 2 * radius // scale + 2)
        offset = torch.tensor([off_row, off_col], device=belief.device)
        cell = torch.floor(pose[:, :2]).to(torch.int64) + offset
        first = torch.div(cell - radius, scale, rounding_mode="floor")
        first = first.clamp(0, self.size - span)
        window = self._pool(belief, first, span)
        num, layers = window.shape[:2]
        device = belief.device
        rows = first[:, :1] + torch.arange(span, device=device)
        cols = first[:, 1:] + torch.arange(span, device=device)
        base = torch.arange(num * layers, device=device).view(num, layers, 1, 1) * self.size
        index = (base + rows[:, None, :, None]) * self.size + cols[:, None, None, :]
        self._pooled.view(-1).index_copy_(0, index.view(-1), window.reshape(-1))

    def _write(
        self, tensordict: TensorDictBase, inputs: BeliefPose, pooled: torch.Tensor
    ) -> TensorDictBase:
        """Render the ``pooled`` layers with the robots and write the image."""
        image = self._render(pooled, inputs.pose, tuple(inputs.belief.shape[-2:]))
        tensordict.set(self.out_keys[0], image.view(*inputs.batch_shape, *image.shape[1:]))
        return tensordict

    def _image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        return self._write(tensordict, inputs, self._full(inputs.belief))

    def _reset_image(
        self, tensordict: TensorDictBase, inputs: BeliefPose, rows: torch.Tensor
    ) -> TensorDictBase:
        if self.update_radius_cells is None:
            return self._image(tensordict, inputs)
        self._reset_state(("_pooled",), lambda b: (self._full(b),), inputs.belief, rows)
        return self._write(tensordict, inputs, self._pooled)

    def _step_image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        belief, pose = inputs.belief, inputs.pose
        if self.update_radius_cells is None:
            return self._image(tensordict, inputs)
        if not self._state_fits(belief, "_pooled"):
            self._reset_state(("_pooled",), lambda b: (self._full(b),), belief, None)
        elif not self._refresh_words(belief, pose, inputs.source):
            self._refresh(belief, pose)
        return self._write(tensordict, inputs, self._pooled)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        device = self._belief_device(observation_spec)
        high = GLOBAL_HEADING if self.encoding == "single" else 2
        observation_spec[self.out_keys[0]] = Bounded(
            0,
            high,
            (*observation_spec.shape, self.channels, self.size, self.size),
            dtype=torch.uint8,
            device=device,
        )
        return observation_spec
