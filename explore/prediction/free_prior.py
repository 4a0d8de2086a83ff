"""The map predictor's probability of free for every cell of the belief, for the planners whose
gain term reads it (``reads_free_prior``: the ``predicted_*`` planners of
:mod:`explore.baselines`).

:class:`FreePriorModule` writes ``free_prior [B, H, W] float32``
(:func:`~explore.prediction.predict.predict_free`: known cells 1 or 0, unknown ones the
network's prediction). The network runs for a row at its first step and then every
``every_k_steps`` steps (or, with ``every_k_steps=None``, only when the row is flagged); in
between, the row keeps its last prediction for the cells still unknown and takes the belief's
value for the cells seen since (the gain term only counts unknown cells, so a stale prediction
only ages where the map has not been seen yet).

:class:`WithFreePrior` is a planner with its prior in front: one policy for
:func:`~explore.evaluation.protocol.run_episodes` (``reset`` reaches both);
:func:`with_predicted_prior` puts the shipped predictor in front of a planner that reads it
(the ``predicted_*`` baselines, as ``eval.py`` runs them); :func:`decision_free_prior` makes the
prior of a goal driver that reads it, predicted afresh at every decision.
"""

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from explore.baselines.motion_planners import GainPriorSettings
from explore.contract import BELIEF_KEY, FREE_PRIOR_KEY, IS_INIT_KEY
from explore.prediction.model import MapPredictor, fold_batch_norm, load_predictor
from explore.prediction.predict import overlay_known, predict_free
from explore.prediction.transform import SHIPPED_WEIGHTS


class FreePriorModule(TensorDictModuleBase):
    """``belief [B, H, W] uint8`` -> ``free_prior [B, H, W] float32`` (module docstring).

    Args:
        predictor: the map predictor (a copy with its BatchNorms folded is used).
        every_k_steps: steps between two predictions of a row (1: every step; None: only the
            rows flagged).

    Rows flagged by :meth:`reset` or by an ``is_init [B, 1]`` entry are predicted at their next
    step, as is every row when the batch or map shape changes.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from explore.contract import FREE, UNKNOWN
        >>> from explore.prediction import MapPredictor
        >>> from explore.prediction.free_prior import FreePriorModule
        >>> belief = torch.full((2, 64, 64), UNKNOWN, dtype=torch.uint8)
        >>> belief[:, 20:40, 20:40] = FREE
        >>> prior = FreePriorModule(MapPredictor(), every_k_steps=5)
        >>> out = prior(TensorDict({"belief": belief}, batch_size=[2]))["free_prior"]
        >>> out.shape, float(out[0, 30, 30])
        (torch.Size([2, 64, 64]), 1.0)
    """

    def __init__(self, predictor: MapPredictor, every_k_steps: int | None = 10) -> None:
        super().__init__()
        if every_k_steps is not None and every_k_steps < 1:
            raise ValueError(f"every_k_steps must be >= 1, got {every_k_steps}")
        self.in_keys = [BELIEF_KEY]
        self.out_keys = [FREE_PRIOR_KEY]
        self.predictor = fold_batch_norm(predictor)  # the same predictions, sooner
        self.predictor.requires_grad_(False)
        self.every_k_steps = every_k_steps
        self._due_age = every_k_steps or torch.iinfo(torch.int64).max  # age that predicts
        self._prior: torch.Tensor | None = None  # [B, H, W] float32, the last prediction
        self._age: torch.Tensor | None = None  # [B] int64 steps since the row's prediction

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Predict the rows flagged by ``mask`` ``[B]`` bool (all rows if None) at their next
        step."""
        if self._age is None:
            return
        if mask is None:
            self._age[:] = self._due_age
        else:
            self._age[mask.reshape(-1).to(self._age.device)] = self._due_age

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        belief = tensordict.get(BELIEF_KEY)
        if self._prior is None or self._prior.shape != belief.shape:
            self._prior = torch.zeros(belief.shape, dtype=torch.float32, device=belief.device)
            self._age = torch.full((belief.shape[0],), self._due_age, device=belief.device)
        if IS_INIT_KEY in tensordict.keys():
            self.reset(tensordict.get(IS_INIT_KEY))
        due = self._age >= self._due_age
        if due.any():
            self._prior[due] = predict_free(self.predictor, belief[due])
            self._age[due] = 0
        self._prior = overlay_known(self._prior, belief)
        self._age += 1
        tensordict.set(FREE_PRIOR_KEY, self._prior.clone())
        return tensordict


class WithFreePrior(TensorDictModuleBase):
    """``planner`` (reading ``free_prior``) after ``prior`` (writing it), as one policy.

    Args:
        prior: a module writing ``free_prior`` (e.g. :class:`FreePriorModule`).
        planner: a planner whose settings read it (``reads_free_prior``).
    """

    def __init__(self, prior: TensorDictModuleBase, planner: TensorDictModuleBase) -> None:
        super().__init__()
        self.prior = prior
        self.planner = planner
        self.in_keys = list(prior.in_keys) + [k for k in planner.in_keys if k != FREE_PRIOR_KEY]
        self.out_keys = list(planner.out_keys)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Reset the rows ``mask`` ``[B]`` bool (all if None) of the prior and the planner."""
        for module in (self.prior, self.planner):
            if callable(getattr(module, "reset", None)):
                module.reset(mask)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.planner(self.prior(tensordict))


def with_predicted_prior(
    planner: TensorDictModuleBase, predictor: MapPredictor | None = None
) -> TensorDictModuleBase:
    """``planner`` with a :class:`FreePriorModule` of ``predictor`` (None: the shipped one) in
    front when its settings read ``free_prior`` (``reads_free_prior``, refreshed every
    ``prior_every_k_steps``); any other planner as it is."""
    if not getattr(planner, "reads_free_prior", False):
        return planner
    predictor = load_predictor(SHIPPED_WEIGHTS) if predictor is None else predictor
    every = planner.settings.prior_every_k_steps
    return WithFreePrior(FreePriorModule(predictor, every), planner)


def decision_free_prior(
    settings: GainPriorSettings, predictor: MapPredictor | None = None
) -> FreePriorModule | None:
    """The prior of a goal driver whose ``settings`` read it (``reads_free_prior``): a
    :class:`FreePriorModule` of ``predictor`` (None: the shipped one) that predicts only the
    rows flagged by ``is_init``, which the goal env and
    :class:`~explore.agents.goal_policy.GoalPolicy` flag when the rows decide; None for settings
    that do not read it."""
    if not settings.reads_free_prior:
        return None
    predictor = load_predictor(SHIPPED_WEIGHTS) if predictor is None else predictor
    return FreePriorModule(predictor, every_k_steps=None)
