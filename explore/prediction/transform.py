"""``MapPredictionTransform``: the map predictor's probability of free, as an image aligned with
``global_map``.

From ``belief`` the transform computes, for every cell, the probability that it is free: known
cells are 1 (free) or 0 (occupied), unknown ones the prediction of a
:class:`~explore.prediction.model.MapPredictor`
(:func:`~explore.prediction.predict.predict_free`). It writes that map as
``predicted_map [*B, 1, size, size] float32`` on the geometry of
:class:`~explore.transforms.GlobalMapTransform` of the same ``size``: the map centred on a square
canvas of ``size * s`` cells, ``s = ceil(max(H, W) / size)``, each pixel the mean over its
``s x s`` cells (cells of the canvas outside the map count as occupied, 0).

Refresh (the network dominates the cost): with ``every_k_steps = k``, the rows take turns,
so that each step costs the same: at the env's ``t``-th step the rows ``i`` with
``i % k == t % k`` are due (about ``N / k`` rows a step, each row once every ``k`` steps), and

* ``refresh="always"``: every due row is predicted again;
* ``refresh="changed"``: a due row is predicted again only when its network input (the belief's
  pixel counts) changed since its last prediction (within an episode a belief only gains known
  cells, so an unchanged input is an unchanged belief and image).

Between refreshes a row keeps its last image (registered buffers, so ``.to(device)`` and
``state_dict()`` carry them); a reset predicts the reset rows at once. ``forward`` (bare
tensordicts, replay buffers) always predicts. The transform reads ``belief`` only (``pose`` is
checked, as by every transform over the key contract, but the global alignment does not use it);
it never sees the true map.

Its image is not part of the Q-network's observation (:attr:`MapPredictionTransform.image_keys`
is empty): in the composed env (``env.map_prediction.enabled=true``) ``predicted_map`` is one
more key of the env's output, for planners and studies to read.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite

from explore.contract import BELIEF_KEY, POSE_KEY, PREDICTED_MAP_KEY
from explore.prediction.encoding import pixel_counts
from explore.prediction.model import MapPredictor, fold_batch_norm, load_predictor
from explore.prediction.predict import overlay_known, pixel_probabilities, pixels_to_cells
from explore.transforms.common import BeliefImageTransform, BeliefPose, EnvParts

SHIPPED_WEIGHTS = Path(__file__).parent / "houseexpo_predictor.pt"
"""The predictor trained on HouseExpo's train split (model card beside it)."""
REFRESH_MODES = ("always", "changed")
CHUNK_ROWS = 16
"""Rows predicted together: the temporaries of the network and of the cells stay in the CPU's
caches."""


@dataclass
class MapPredictionSettings:
    """Settings of :class:`MapPredictionTransform`.

    Attributes:
        weights: the predictor's weights file (None: :data:`SHIPPED_WEIGHTS`).
        size: output side in pixels (the ``global_map`` it aligns with).
        refresh: ``"always"`` or ``"changed"`` (module docstring).
        every_k_steps: steps between refreshes of a row, the rows taking turns (1: every
            row every step).
    """

    weights: str | None = None
    size: int = 64
    refresh: str = "always"
    every_k_steps: int = 1

    def __post_init__(self) -> None:
        if self.size < 2:
            raise ValueError(f"MapPredictionSettings.size must be >= 2, got {self.size}")
        if self.refresh not in REFRESH_MODES:
            raise ValueError(
                f"MapPredictionSettings.refresh must be one of {REFRESH_MODES}, "
                f"got {self.refresh!r}"
            )
        if self.weights is not None and not Path(self.weights).is_file():
            raise ValueError(
                f"MapPredictionSettings.weights: no file at {self.weights}; train the predictor "
                f"with `python -m explore.prediction` or leave it None for the shipped weights"
            )
        if self.every_k_steps < 1:
            raise ValueError(
                f"MapPredictionSettings.every_k_steps must be >= 1, got {self.every_k_steps}"
            )


class MapPredictionTransform(BeliefImageTransform):
    """Write ``predicted_map [*B, 1, size, size] float32`` (see the module docstring).

    Args:
        settings: :class:`MapPredictionSettings` (default: its defaults).
        predictor: the network; None loads ``settings.weights``.
        in_keys: ``(belief_key, pose_key)``.
        out_key: where the image goes.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from explore.contract import FREE, OCCUPIED, UNKNOWN
        >>> from explore.prediction import MapPredictionTransform, MapPredictor
        >>> belief = torch.full((2, 128, 128), UNKNOWN, dtype=torch.uint8)
        >>> belief[:, 32:96, 32:96] = FREE
        >>> belief[:, 32:96, 30:32] = OCCUPIED  # a wall of two cells (one pixel) thick
        >>> pose = torch.tensor([[64.5, 64.5, 0.0], [40.5, 40.5, 1.57]])
        >>> td = TensorDict({"belief": belief, "pose": pose}, batch_size=[2])
        >>> transform = MapPredictionTransform(predictor=MapPredictor())
        >>> image = transform(td)["predicted_map"]
        >>> image.shape, image.dtype
        (torch.Size([2, 1, 64, 64]), torch.float32)
        >>> float(image[0, 0, 32, 32]), float(image[0, 0, 32, 15])  # 2 x 2 cells: free, wall
        (1.0, 0.0)
        >>> bool(((image >= 0) & (image <= 1)).all())
        True
    """

    def __init__(
        self,
        settings: MapPredictionSettings | None = None,
        predictor: MapPredictor | None = None,
        in_keys: Sequence = (BELIEF_KEY, POSE_KEY),
        out_key: str = PREDICTED_MAP_KEY,
    ) -> None:
        if len(in_keys) != 2:
            raise ValueError(f"in_keys must be (belief_key, pose_key), got {in_keys}")
        super().__init__(in_keys=list(in_keys), out_keys=[out_key])
        self.settings = settings or MapPredictionSettings()
        if predictor is None:
            predictor = _load_weights(self.settings.weights)
        self.predictor = fold_batch_norm(predictor)
        """The network in inference form (:func:`~explore.prediction.model.fold_batch_norm`)."""
        self.predictor.requires_grad_(False)
        self._image_state: torch.Tensor | None  # [N, 1, size, size] float32
        self._counts: torch.Tensor | None  # [N, 3, h, w] uint8: the input of that image
        self._register_state("_image_state", "_counts")
        # env steps taken: the clock of the rows' turns
        self.register_buffer("_steps", torch.zeros((), dtype=torch.int64))

    @classmethod
    def for_env(cls, env: EnvParts, settings: MapPredictionSettings) -> "MapPredictionTransform":
        """The transform of a composed env (it needs nothing of ``env``)."""
        return cls(settings)

    @property
    def image_keys(self) -> list:
        """None: the Q-network does not observe ``predicted_map`` (module docstring)."""
        return []

    def _settings(self) -> dict:
        s = self.settings
        return {"size": s.size, "refresh": s.refresh, "every_k_steps": s.every_k_steps}

    # ----------------------------------------------------------------- images
    def _counts_of(self, belief: torch.Tensor) -> torch.Tensor:
        """``[N, H, W]`` beliefs -> ``[N, 3, h, w]`` uint8 pixel counts, the network's input
        (:func:`~explore.prediction.encoding.pixel_counts`), :data:`CHUNK_ROWS` rows at a time."""
        c, stride = self.predictor.settings.cells_per_pixel, self.predictor.stride
        return torch.cat([pixel_counts(rows, c, stride) for rows in belief.split(CHUNK_ROWS)])

    def _predict(self, belief: torch.Tensor, counts: torch.Tensor) -> torch.Tensor:
        """``[N, H, W]`` beliefs and their pixel counts -> ``[N, 1, size, size]`` images, in
        chunks of :data:`CHUNK_ROWS` rows (:meth:`_predict_chunk`)."""
        chunks = zip(belief.split(CHUNK_ROWS), counts.split(CHUNK_ROWS), strict=True)
        return torch.cat([self._predict_chunk(*chunk) for chunk in chunks])

    def _predict_chunk(self, belief: torch.Tensor, counts: torch.Tensor) -> torch.Tensor:
        """``[n, H, W]`` beliefs and their pixel counts -> ``[n, 1, size, size]``: the cells'
        probabilities (:func:`~explore.prediction.predict.predict_free`) on the global map's
        canvas, averaged over each pixel's ``s x s`` cells (module docstring)."""
        num, height, width = belief.shape
        size = self.settings.size
        scale = -(-max(height, width) // size)
        side = scale * size
        pixels = pixel_probabilities(self.predictor, counts)
        cells = pixels_to_cells(pixels, (height, width), self.predictor.settings.cells_per_pixel)
        canvas = overlay_known(cells, belief)
        if (height, width) != (side, side):
            top, left = (side - height) // 2, (side - width) // 2
            canvas = F.pad(canvas, (left, side - width - left, top, side - height - top))
        return F.avg_pool2d(canvas[:, None], scale)

    def _fresh(self, belief: torch.Tensor):
        counts = self._counts_of(belief)
        return self._predict(belief, counts), counts

    def _refresh(self, belief: torch.Tensor) -> None:
        """A step: predict again the rows whose turn it is (module docstring)."""
        self._steps += 1
        k = self.settings.every_k_steps
        rows = torch.arange(belief.shape[0], device=belief.device)[int(self._steps) % k :: k]
        if not rows.numel():
            return
        due = belief[rows]
        counts = self._counts_of(due)
        if self.settings.refresh == "changed":
            changed = (counts != self._counts[rows]).flatten(1).any(1).nonzero().squeeze(1)
            rows, due, counts = rows[changed], due[changed], counts[changed]
        if rows.numel():
            self._image_state[rows] = self._predict(due, counts)
            self._counts[rows] = counts

    _STATE = ("_image_state", "_counts")

    def _write(self, tensordict: TensorDictBase, inputs: BeliefPose, image: torch.Tensor):
        """Set ``image`` ``[N, 1, size, size]`` as the out key in the tensordict's batch shape."""
        tensordict.set(self.out_keys[0], image.view(*inputs.batch_shape, *image.shape[1:]))
        return tensordict

    def _image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        """Stateless: the prediction of the tensordict's own beliefs."""
        image = self._predict(inputs.belief, self._counts_of(inputs.belief))
        return self._write(tensordict, inputs, image)

    def _reset_image(
        self, tensordict: TensorDictBase, inputs: BeliefPose, rows: torch.Tensor
    ) -> TensorDictBase:
        """Predict the reset ``rows`` ``[N]`` bool afresh (all rows when the state does not fit)."""
        self._reset_state(self._STATE, self._fresh, inputs.belief, rows)
        return self._write(tensordict, inputs, self._image_state.clone())

    def _step_image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        """Refresh the rows whose turn it is (:meth:`_refresh`)."""
        if self._state_fits(inputs.belief, "_image_state"):
            self._refresh(inputs.belief)
        else:
            self._reset_state(self._STATE, self._fresh, inputs.belief, None)
        return self._write(tensordict, inputs, self._image_state.clone())

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        device = self._belief_device(observation_spec)
        size = self.settings.size
        observation_spec[self.out_keys[0]] = Bounded(
            0.0,
            1.0,
            (*observation_spec.shape, 1, size, size),
            dtype=torch.float32,
            device=device,
        )
        return observation_spec


def _load_weights(weights: str | None) -> MapPredictor:
    path = Path(weights) if weights is not None else SHIPPED_WEIGHTS
    if not path.is_file():
        raise FileNotFoundError(
            f"map predictor weights not found at {path}; train them with "
            f"`python -m explore.prediction` or pass MapPredictionSettings.weights"
        )
    return load_predictor(path)
