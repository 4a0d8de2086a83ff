"""A prior over the unseen house: a small network that predicts the true occupancy of the
unknown cells of a belief, trained by supervision on simulated (belief, true map) pairs.

* :mod:`~explore.prediction.rollouts` and :mod:`~explore.prediction.dataset`: the pairs, made by
  ``nearest_frontier`` rollouts with random actions on training houses, cached as uint8 shards;
* :mod:`~explore.prediction.encoding`: beliefs at the network's coarse resolution;
* :mod:`~explore.prediction.model`: :class:`MapPredictor`, a small U-Net;
* :mod:`~explore.prediction.training`: the supervised loop (progress bar, checkpoints, resume);
* :mod:`~explore.prediction.scoring`: the held-out score against trivial priors;
* :mod:`~explore.prediction.predict`: :func:`predict_free` for batches of full beliefs;
* :mod:`~explore.prediction.transform`: :class:`MapPredictionTransform` (``predicted_map``),
  registered here in :data:`explore.transforms.TRANSFORMS` as ``map_prediction`` (the
  ``env.map_prediction`` config node). The line lives here, not in :mod:`explore.transforms`:
  this package builds on the transforms' common base, so the transforms cannot import it back;
* :mod:`~explore.prediction.free_prior`: :class:`FreePriorModule` (``free_prior [B, H, W]``
  for the planners that read it) and :func:`with_predicted_prior`.

``python -m explore.prediction`` runs the stages (``configs/predict_train.yaml``).
"""

from explore.prediction.free_prior import FreePriorModule, WithFreePrior, with_predicted_prior
from explore.prediction.model import MapPredictor, PredictorSettings, load_predictor
from explore.prediction.predict import predict_free, predict_free_pixels
from explore.prediction.transform import (
    SHIPPED_WEIGHTS,
    MapPredictionSettings,
    MapPredictionTransform,
)
from explore.transforms import TRANSFORMS

TRANSFORMS.register("map_prediction", MapPredictionTransform.for_env, MapPredictionSettings)

__all__ = [
    "SHIPPED_WEIGHTS",
    "FreePriorModule",
    "WithFreePrior",
    "with_predicted_prior",
    "MapPredictionSettings",
    "MapPredictionTransform",
    "MapPredictor",
    "PredictorSettings",
    "load_predictor",
    "predict_free",
    "predict_free_pixels",
]
