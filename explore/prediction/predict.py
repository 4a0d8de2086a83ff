"""Predictions of a :class:`~explore.prediction.model.MapPredictor` for batches of full
beliefs: the probability that each cell (or each ``c x c`` pixel) is free.

Planners that need the predicted map of a whole belief (e.g. the expected new area visible from
a viewing pose) call :func:`predict_free` at the belief's own cell resolution, or
:func:`predict_free_pixels` at the network's (``c`` cells per pixel, 0.25 m at the preset)."""

import torch
import torch.nn.functional as F

from explore.contract import FREE, UNKNOWN
from explore.prediction.encoding import check_grid, input_features, pixel_counts
from explore.prediction.model import MapPredictor


@torch.no_grad()
def pixel_probabilities(model: MapPredictor, counts: torch.Tensor, chunk: int = 16):
    """``[B, 3, h, w] uint8`` pixel counts (:func:`~explore.prediction.encoding.pixel_counts`,
    sides multiples of ``model.stride``) -> ``[B, h, w] float32`` probability of free, over
    forward passes of ``chunk`` beliefs (small passes keep the activations in the CPU's
    caches)."""
    model.eval()
    c = model.settings.cells_per_pixel
    parts = []
    for first in range(0, counts.shape[0], chunk):
        features = input_features(counts[first : first + chunk], c)
        logits = model(features.contiguous(memory_format=torch.channels_last))
        parts.append(torch.sigmoid(logits[:, 0]))
    if not parts:
        return torch.zeros(0, *counts.shape[-2:])
    return torch.cat(parts)


def predict_free_pixels(model: MapPredictor, belief: torch.Tensor, chunk: int = 16) -> torch.Tensor:
    """Probability of free per pixel of the padded belief.

    Args:
        model: the predictor (put in eval mode here).
        belief: ``[B, H, W]`` uint8.
        chunk: beliefs per forward pass (:func:`pixel_probabilities`).

    Returns:
        ``[B, h, w]`` float32 in ``[0, 1]``; pixel ``(i, j)`` covers cells
        ``[c i, c (i + 1)) x [c j, c (j + 1))`` (``c = model.settings.cells_per_pixel``), and
        ``h = ceil(H / (c * stride)) * stride`` (the belief is padded with ``OCCUPIED``).
    """
    check_grid(belief)
    counts = pixel_counts(belief, model.settings.cells_per_pixel, model.stride)
    return pixel_probabilities(model, counts, chunk)


def pixels_to_cells(pixels: torch.Tensor, shape: tuple[int, int], cells_per_pixel: int):
    """``[B, h, w]`` pixel probabilities -> ``[B, H, W]`` float32 cell probabilities
    (bilinear between pixel centres), cropped to ``shape = (H, W)``."""
    cells = F.interpolate(pixels[:, None], scale_factor=cells_per_pixel, mode="bilinear")
    return cells[:, 0, : shape[0], : shape[1]].contiguous()


def overlay_known(probability: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
    """``probability`` ``[B, H, W]`` float32 with the known cells of ``belief`` set to what they
    are: 1 for ``FREE``, 0 for ``OCCUPIED``."""
    return torch.where(belief == UNKNOWN, probability, belief == FREE)


def predict_free(model: MapPredictor, belief: torch.Tensor, chunk: int = 16) -> torch.Tensor:
    """Probability that each cell is free: ``[B, H, W]`` uint8 belief -> ``[B, H, W]``
    float32 in ``[0, 1]``; known cells are 1 (free) or 0 (occupied), unknown ones the network's
    prediction upsampled from its pixels (:func:`predict_free_pixels`)."""
    pixels = predict_free_pixels(model, belief, chunk)
    cells = pixels_to_cells(pixels, tuple(belief.shape[-2:]), model.settings.cells_per_pixel)
    return overlay_known(cells, belief)
