"""``PlannerHintTransform``: the action a classical planner would take, for a policy to see.

A learned explorer is quick where its laser shows unknown area, and slow to learn the rest:
the way to a frontier several rooms away. A frontier planner knows that way. This transform
runs one next to the env (e.g. :class:`~explore.baselines.NearestFrontierPolicy` on the same
belief and pose) and writes its choice twice:

* ``action_key`` ``[*B]`` int64: the planner's action (``FORWARD``, ``TURN_LEFT``,
  ``TURN_RIGHT``), e.g. the demonstration of a margin loss (:func:`explore.agents.dqn.
  demo_margin_loss`);
* ``out_key`` ``[*B, 1, C, C]`` uint8: the same action as an image channel that can be
  concatenated with the egocentric crops: every pixel ``action + 1``.

The policy stays free to do something else; it only sees what the planner would do.

The planner is stateful (its goal, the frontiers it gave up, the cells it bumped into), so the
hint needs the env loop: a reset forgets the reset rows, a step reads ``collided``. A partial
reset asks the planner about every row, so the rows that did not reset plan once more on an
unchanged state (their goal stays; a stuck counter may count one extra step). ``forward`` (bare
tensordicts) asks a fresh copy of the planner, which has no memory of earlier steps.
"""

import copy
from collections.abc import Sequence
from dataclasses import dataclass, fields

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, Composite

from explore.baselines import PLANNERS
from explore.contract import (
    BELIEF_KEY,
    COLLIDED_KEY,
    NUM_ACTIONS,
    PLANNER_ACTION_KEY,
    PLANNER_HINT_KEY,
    POSE_KEY,
)
from explore.sim.params import SimParams
from explore.transforms.common import (
    BeliefImageTransform,
    BeliefPose,
    EnvParts,
    check_range,
    observed,
)

HINT_PLANNERS = ("greedy_frontier", "nearest_frontier", "info_gain_frontier", "explore_lite")
"""The planners a hint can name (:mod:`explore.baselines` names): ``greedy_frontier`` (block
moves) or one of the planners over real moves."""


@dataclass
class PlannerHintSettings:
    """Which planner the hint shows (``env.planner_hint``); every setting shapes the
    observation."""

    planner: str = observed("greedy_frontier")
    """greedy_frontier (block and min_cluster_cells below) or a planner over real moves with
    its defaults and min_cluster_cells (explore_lite sizes frontiers by its own
    min_frontier_size_m); the shipped dqn_houseexpo was trained with nearest_frontier"""
    block: int = observed(4)
    """greedy_frontier's block side, cells"""
    min_cluster_cells: int = observed(8)
    """smallest frontier cluster worth a visit, cells"""

    def __post_init__(self) -> None:
        if self.planner not in HINT_PLANNERS:
            raise ValueError(f"planner must be one of {HINT_PLANNERS}, got {self.planner!r}")
        check_range("block", self.block, 1)
        check_range("min_cluster_cells", self.min_cluster_cells, 1)


def hint_planner(params: SimParams, settings: PlannerHintSettings) -> TensorDictModuleBase:
    """The planner ``settings`` names, built for ``params`` with its own defaults and the hint's
    ``block`` and ``min_cluster_cells`` where its settings have them."""
    offered = {f.name for f in fields(PLANNERS[settings.planner].settings)}
    shared = {"block": settings.block, "min_cluster_cells": settings.min_cluster_cells}
    return PLANNERS.build(
        settings.planner, params, **{k: v for k, v in shared.items() if k in offered}
    )


class PlannerHintTransform(BeliefImageTransform):
    """Write the planner's action (``action_key``) and its image (``out_key``); see the module
    docstring.

    Args:
        params: the env's simulator parameters (the planner's and the image's size).
        planner: a module reading ``belief``, ``pose`` and ``collided`` and writing
            ``"action"``, with ``reset(mask)`` (``mask`` ``[N]`` bool rows, or None for all),
            e.g. :class:`~explore.baselines.NearestFrontierPolicy`.
        in_keys: ``(belief_key, pose_key, collided_key)``.
        out_key: where the image goes.
        action_key: where the action goes.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from explore.baselines import NearestFrontierPolicy
        >>> from explore.contract import FREE, UNKNOWN
        >>> from explore.sim import SimParams
        >>> from explore.transforms import PlannerHintTransform
        >>> params = SimParams()
        >>> belief = torch.full((2, 128, 128), UNKNOWN, dtype=torch.uint8)
        >>> belief[:, 32:96, 32:96] = FREE
        >>> pose = torch.tensor([[64.5, 64.5, 0.0], [40.5, 40.5, 1.57]])
        >>> td = TensorDict({"belief": belief, "pose": pose}, batch_size=[2])
        >>> transform = PlannerHintTransform(params, NearestFrontierPolicy(params))
        >>> transform  # doctest: +NORMALIZE_WHITESPACE
        PlannerHintTransform(planner='NearestFrontierPolicy',
            in_keys=['belief', 'pose', 'collided'],
            out_keys=['planner_hint', 'planner_action'])
        >>> td = transform(td)
        >>> td["planner_action"].shape, td["planner_hint"].shape
        (torch.Size([2]), torch.Size([2, 1, 64, 64]))
        >>> bool((td["planner_hint"] == td["planner_action"][:, None, None, None] + 1).all())
        True
    """

    def __init__(
        self,
        params: SimParams,
        planner: TensorDictModuleBase,
        in_keys: Sequence = (BELIEF_KEY, POSE_KEY, COLLIDED_KEY),
        out_key: str = PLANNER_HINT_KEY,
        action_key: str = PLANNER_ACTION_KEY,
    ) -> None:
        if len(in_keys) != 3:
            raise ValueError(f"in_keys must be (belief_key, pose_key, collided_key), got {in_keys}")
        super().__init__(in_keys=list(in_keys), out_keys=[out_key, action_key])
        self.params = params
        self.planner = planner

    def _settings(self) -> dict:
        return {"planner": type(self.planner).__name__}

    @classmethod
    def for_env(cls, env: EnvParts, settings: PlannerHintSettings) -> "PlannerHintTransform":
        """The transform of a composed env, with the planner ``settings`` names."""
        return cls(env.params, hint_planner(env.params, settings))

    @staticmethod
    def _inputs(inputs: BeliefPose) -> TensorDict:
        """The planner's input: the flattened belief and pose."""
        return TensorDict(
            {BELIEF_KEY: inputs.belief, POSE_KEY: inputs.pose},
            batch_size=[inputs.pose.shape[0]],
        )

    def _image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        """A fresh copy of the planner (no memory of earlier steps) decides."""
        planner = copy.deepcopy(self.planner)
        planner.reset()
        return self._write(tensordict, inputs, planner(self._inputs(inputs)))

    def _reset_image(
        self, tensordict: TensorDictBase, inputs: BeliefPose, rows: torch.Tensor
    ) -> TensorDictBase:
        self.planner.reset(rows)
        return self._write(tensordict, inputs, self.planner(self._inputs(inputs)))

    def _step_image(self, tensordict: TensorDictBase, inputs: BeliefPose) -> TensorDictBase:
        flat = self._inputs(inputs)
        collided = tensordict.get(self.in_keys[2], None)
        if collided is not None:
            flat.set(COLLIDED_KEY, collided.reshape(-1, 1))
        return self._write(tensordict, inputs, self.planner(flat))

    def _write(
        self, tensordict: TensorDictBase, inputs: BeliefPose, decided: TensorDictBase
    ) -> TensorDictBase:
        """Write the planner's ``action`` of the ``decided`` tensordict and its image."""
        batch_shape = inputs.batch_shape
        action = decided.get("action").reshape(batch_shape)
        side = self.params.crop_cells
        image = (
            (action + 1).to(torch.uint8)[..., None, None, None].expand(*batch_shape, 1, side, side)
        )
        tensordict.set(self.out_keys[0], image.clone())
        tensordict.set(self.out_keys[1], action)
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """The image (values 1-3) and the action (0-2)."""
        device = self._belief_device(observation_spec)
        shape = observation_spec.shape
        side = self.params.crop_cells
        observation_spec[self.out_keys[0]] = Bounded(
            1, NUM_ACTIONS, (*shape, 1, side, side), dtype=torch.uint8, device=device
        )
        observation_spec[self.out_keys[1]] = Bounded(
            0, NUM_ACTIONS - 1, shape, dtype=torch.int64, device=device
        )
        return observation_spec
