"""A goal-choosing Q-network as a policy of env steps, for ``eval.py`` and any env that writes
the key contract.

:class:`GoalPolicy` holds a :class:`~explore.baselines.goal_driver.GoalDriver` and a chooser (a
module reading ``goal_features [B, K, F]``, ``goal_mask [B, K]`` and ``action_mask [B, K]`` and
writing ``action [B]``, e.g. the greedy :class:`~torchrl.modules.QValueActor` over a
:class:`~explore.agents.goal_qnet.GoalQNetwork`). At each env step the driver steps every row
towards its goal; a row whose goal ended (or that has none yet) gets its candidates listed,
the chooser picks one, and the driver takes the first step towards it: the same decisions, at
the same env steps, as in :class:`~explore.envs.goal_env.GoalExplorerEnv`. A chooser that
writes ``follow_planner [B]`` bool commits those rows to candidate 0 at their next decision:
they then list only ``nearest_frontier``'s cluster, at a tenth of the cost (rollouts).

:func:`goal_actor` builds the greedy Q-value actor over a network; :func:`save_goal_policy` and
:func:`load_goal_policy` write and read a trained one (``kind: goal_dqn``).
"""

import pickle
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.data import Categorical
from torchrl.modules import QValueActor

from explore.agents.goal_qnet import GoalQNetSettings, GoalQNetwork, context_transform
from explore.baselines.goal_driver import GoalDriver, GoalDriverSettings
from explore.baselines.goal_rows import FEATURES
from explore.contract import (
    ACTION_MASK_KEY,
    BELIEF_KEY,
    COLLIDED_KEY,
    EPISODE_STEPS_KEY,
    FOLLOW_PLANNER_KEY,
    FREE_PRIOR_KEY,
    GLOBAL_MAP_KEY,
    GOAL_CELLS_KEY,
    GOAL_FEATURES_KEY,
    GOAL_MASK_KEY,
    IS_INIT_KEY,
    POSE_KEY,
    TURN_LEFT,
)
from explore.prediction.free_prior import decision_free_prior
from explore.sim.params import SimParams

NEAREST_POSE = FEATURES.index("nearest_pose")
DEPARTURE_PHASES = (0, 25, 50, 100, 150)
"""The first env step (from 0) of each episode phase that :class:`GoalPolicy` counts its
decisions and departures by: steps 1-25, 26-50, 51-100, 101-150, 151 on."""
GOAL_POLICY_KIND = "goal_dqn"
"""The ``kind`` entry of a saved goal policy (:func:`save_goal_policy`)."""


def goal_actor(net: GoalQNetwork, max_candidates: int) -> QValueActor:
    """The greedy Q-value actor over ``net``: ``goal_features``, ``goal_mask`` (and
    ``global_map`` for a network that reads the map image) -> ``action_value [*B, K]``,
    ``action [*B]``, never a goal that ``action_mask`` rules out."""
    in_keys = [GOAL_FEATURES_KEY, GOAL_MASK_KEY]
    if net.context is not None:
        in_keys.append(GLOBAL_MAP_KEY)
    module = TensorDictModule(net, in_keys=in_keys, out_keys=["action_value"])
    return QValueActor(
        module,
        in_keys=["action_value"],
        spec=Categorical(max_candidates, dtype=torch.int64),
        action_mask_key=ACTION_MASK_KEY,
    )


def action_mask_of(goal_mask: torch.Tensor) -> torch.Tensor:
    """``[B, K]`` bool: the listed candidates, and candidate 0 for a row with none (it turns
    in place), as :class:`~explore.envs.goal_env.GoalExplorerEnv` writes ``action_mask``."""
    mask = goal_mask.clone()
    mask[:, 0] |= ~goal_mask.any(dim=1)
    return mask


class GoalPolicy(TensorDictModuleBase):
    """Goals chosen by ``chooser``, driven by the motion core, one env step at a time (module
    docstring). Reads ``belief``, ``pose``, ``collided`` (and ``is_init``), writes ``action``.

    Args:
        chooser: ``goal_features``, ``goal_mask``, ``action_mask`` -> ``action`` (an index).
        params: the env's simulator parameters.
        settings: the driver's (:class:`GoalDriverSettings`; None: the defaults).
        context: a transform that adds the map image the chooser reads (``global_map``, from
            ``belief`` and ``pose``: :func:`~explore.agents.goal_qnet.context_transform`);
            None: the chooser reads none.
        free_prior: a module ``belief``, ``is_init [B, 1]`` (True for the rows deciding) ->
            ``free_prior [B, H, W]`` float32 run at each decision, whose probability of free
            the driver counts (``gain_m2``, and the clusters left out under
            ``min_expected_gain_m2``), as :class:`~explore.envs.goal_env.GoalExplorerEnv` does
            with the same module (:func:`~explore.prediction.free_prior.decision_free_prior`);
            None: none.
    """

    def __init__(
        self,
        chooser: TensorDictModuleBase,
        params: SimParams,
        settings: GoalDriverSettings | None = None,
        context: TensorDictModuleBase | None = None,
        free_prior: TensorDictModuleBase | None = None,
    ) -> None:
        super().__init__()
        self.in_keys = [BELIEF_KEY, POSE_KEY, COLLIDED_KEY]
        self.out_keys = ["action"]
        self.chooser = chooser
        self.context, self.free_prior = context, free_prior
        self.driver = GoalDriver(params, settings)
        self.decisions = torch.zeros(len(DEPARTURE_PHASES), dtype=torch.int64)
        """``[P]`` goals chosen since the last :meth:`reset` of every row, by the episode
        phase (:data:`DEPARTURE_PHASES`) of the env step they were chosen at"""
        self.departures = torch.zeros(len(DEPARTURE_PHASES), dtype=torch.int64)
        """``[P]`` of those, the choices of another cluster than the nearest viewing pose's
        (``nearest_frontier``'s, or ``predicted_nearest_frontier``'s with the predictor's
        prior: candidate 0 when it is flagged)"""
        self._steps: torch.Tensor | None = None  # [B] env steps of each row's episode so far
        self._follow: torch.Tensor | None = None  # [B] rows whose next choice is candidate 0

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Forget the goals (and maps) of the rows flagged by ``mask`` ``[B]`` bool (all if
        None)."""
        self.driver.reset(mask)
        if mask is None:
            self.decisions.zero_()
            self.departures.zero_()
            self._steps = self._follow = None
        elif self._steps is not None:
            self._steps[mask.reshape(-1).cpu()] = 0
            self._follow[mask.reshape(-1).cpu()] = False

    def _choose(self, belief: torch.Tensor, pose: torch.Tensor, rows: torch.Tensor) -> None:
        """List the candidates of ``rows`` ``[B]`` bool, let the chooser pick, give the goals.
        The chooser sees the whole batch (``belief``, ``pose``, ``goal_cells``,
        ``episode_steps``, the candidates, none listed outside ``rows``, and the ``context``
        image); only the choices of ``rows`` are taken."""
        index = rows.nonzero().reshape(-1)
        prior = None
        if self.free_prior is not None:
            deciding = TensorDict(
                {BELIEF_KEY: belief, IS_INIT_KEY: rows[:, None]}, batch_size=[rows.shape[0]]
            )
            prior = self.free_prior(deciding).get(FREE_PRIOR_KEY)
        features, goal_mask = self.driver.candidates(
            belief, pose, index, free_prior=prior, planner_only=self._follow
        )
        inputs = TensorDict(
            {
                BELIEF_KEY: belief,
                POSE_KEY: pose,
                GOAL_FEATURES_KEY: features,
                GOAL_MASK_KEY: goal_mask,
                GOAL_CELLS_KEY: torch.where(goal_mask, self.driver.goal_cells, -1),
                ACTION_MASK_KEY: action_mask_of(goal_mask),
                EPISODE_STEPS_KEY: self._steps[:, None].clone(),
            },
            batch_size=[rows.shape[0]],
        )
        if self.context is not None:
            inputs = self.context(inputs)
        chosen = self.chooser(inputs)
        choice = chosen.get("action").reshape(-1).to(torch.int64).cpu()
        if FOLLOW_PLANNER_KEY in chosen.keys():
            follow = chosen.get(FOLLOW_PLANNER_KEY).reshape(-1).cpu()
            self._follow[index] = follow[index]
        self.driver.choose(choice, index)
        phase = torch.bucketize(self._steps[index], torch.tensor(DEPARTURE_PHASES), right=True)
        departed = (choice[index] != 0) & (features[index, 0, NEAREST_POSE] > 0)
        self.decisions += torch.bincount(phase - 1, minlength=len(DEPARTURE_PHASES))
        self.departures += torch.bincount(phase[departed] - 1, minlength=len(DEPARTURE_PHASES))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        belief, pose = tensordict.get(BELIEF_KEY), tensordict.get(POSE_KEY)
        collided = tensordict.get(COLLIDED_KEY, None)
        if self._steps is None or self._steps.shape[0] != belief.shape[0]:
            self._steps = torch.zeros(belief.shape[0], dtype=torch.int64)
            self._follow = torch.zeros(belief.shape[0], dtype=torch.bool)
        if IS_INIT_KEY in tensordict.keys():
            self.reset(tensordict.get(IS_INIT_KEY).reshape(-1))
        action = self.driver.act(belief, pose, collided)
        ended = action < 0
        if ended.any():
            self._choose(belief, pose, ended)
            fresh = self.driver.act(belief, pose, collided, rows=ended)
            action = torch.where(ended, fresh, action)
        action = torch.where(action < 0, TURN_LEFT, action)
        self._steps += 1
        tensordict.set("action", action.to(belief.device))
        return tensordict


def save_goal_policy(path: str | Path, net: GoalQNetwork, config: dict, figures: dict) -> None:
    """Write ``net`` with the config that trained it (``config["goal"]`` the driver's
    settings, ``config["env"]`` the env's) and ``figures`` (decisions, updates, ...)."""
    torch.save(
        {
            "kind": GOAL_POLICY_KIND,
            "num_features": net.embed[0].in_features,
            "model": vars(net.settings),
            "state_dict": net.state_dict(),
            "config": config,
            "figures": figures,
        },
        path,
    )


def is_goal_policy(path: str | Path) -> bool:
    """Whether ``path`` is a file written by :func:`save_goal_policy`."""
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError):  # not a file torch can read safely
        return False
    return isinstance(saved, dict) and saved.get("kind") == GOAL_POLICY_KIND


def goal_policy_config(path: str | Path) -> dict:
    """The training config stored in a goal policy file (its ``env`` and ``goal`` groups)."""
    return torch.load(path, map_location="cpu", weights_only=True)["config"]


def load_goal_policy(path: str | Path, params: SimParams) -> GoalPolicy:
    """The greedy :class:`GoalPolicy` of a file written by :func:`save_goal_policy`, for an env
    with ``params``.

    Raises:
        ValueError: the file is not a goal policy, its network settings are not this version's,
            or its network does not fit its features.
    """
    saved = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(saved, dict) or saved.get("kind") != GOAL_POLICY_KIND:
        raise ValueError(f"{path} is not a goal policy (kind {GOAL_POLICY_KIND!r})")
    if saved["num_features"] != len(FEATURES):
        raise ValueError(
            f"{path}: its network reads {saved['num_features']} goal features, the driver "
            f"lists {len(FEATURES)}"
        )
    try:
        model = GoalQNetSettings(**saved["model"])
    except TypeError as error:
        raise ValueError(
            f"{path}: its network settings {sorted(saved['model'])} are not those of this "
            f"version's GoalQNetSettings ({error})"
        ) from None
    net = GoalQNetwork(saved["num_features"], model)
    net.load_state_dict(saved["state_dict"])
    settings = GoalDriverSettings(**saved["config"]["goal"])
    actor = goal_actor(net.eval(), settings.max_candidates)
    context, prior = context_transform(net.settings), decision_free_prior(settings)
    return GoalPolicy(actor, params, settings, context, prior)
