"""``GoalExplorerEnv``: a goal-level TorchRL env over :class:`GridExplorerEnv`.

An action picks, for each row, one of up to ``K`` candidate goals: the frontier clusters nearest
to the robot along its path, as the planners' motion core labels them
(:class:`~explore.baselines.goal_driver.GoalDriver`). The motion core then drives the robot there,
one env step at a time, until the goal ends (its target cell revealed, the plan used up, blocked
or timed out, the robot collided) or the row's episode does. One step of this env advances every
row until each one's goal has ended: rows reach their goals after different numbers of env steps
(``decision_steps``), and a row whose goal ended waits for the others without taking steps.

The reward of a decision that took ``k`` env steps with rewards ``r_0 .. r_{k-1}`` (newly known
area, m^2) is ``sum_j gamma^j r_j``: the return of a semi-MDP, whose next value is discounted by
``gamma^k``, so that returns stay comparable with the per-step env's. The episode keeps the base
budget in env steps (``budget_steps``): it is truncated when a row has used it, terminated when
the base env terminates (coverage threshold).
"""

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, Transform

from explore.baselines.goal_driver import GoalDriver, GoalDriverSettings
from explore.baselines.settings_checks import check_at_least, check_within
from explore.contract import (
    ACTION_MASK_KEY,
    BELIEF_KEY,
    COLLIDED_KEY,
    COVERAGE_KEY,
    DECISION_STEPS_KEY,
    EPISODE_STEPS_KEY,
    FREE_PRIOR_KEY,
    GOAL_CELLS_KEY,
    GOAL_FEATURES_KEY,
    GOAL_MASK_KEY,
    IS_INIT_KEY,
    MAP_INDEX_KEY,
    POSE_KEY,
    START_MAP_KEY,
    START_SEED_KEY,
)
from explore.envs.grid_explorer import GridExplorerEnv

_PASSED_ON = (BELIEF_KEY, POSE_KEY, COVERAGE_KEY, COLLIDED_KEY, MAP_INDEX_KEY)
TRANSITION_KEYS = (
    GOAL_FEATURES_KEY,
    GOAL_MASK_KEY,
    ACTION_MASK_KEY,
    "action",
    ("next", GOAL_FEATURES_KEY),
    ("next", GOAL_MASK_KEY),
    ("next", ACTION_MASK_KEY),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
    ("next", DECISION_STEPS_KEY),
)
"""The entries of a goal-env transition that learning reads, as the replay buffer keeps them
(no map: about 0.5 KB)."""


@dataclass
class GoalEnvSettings(GoalDriverSettings):
    """Settings of :class:`GoalExplorerEnv`: its driver's (candidates, search, timeout,
    blacklist, smallest cluster) and the decision process's."""

    gamma: float = 0.99
    """discount per env step of the reward within a decision (``sum_j gamma^j r_j``)"""
    budget_steps: int = 200
    """env steps per episode; a row that has used them is truncated"""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_within(self, "gamma", 0.0, 1.0)
        check_at_least(self, 1, "budget_steps")


class GoalExplorerEnv(EnvBase):
    """Robots that explore by choosing goals among candidate frontiers (module docstring).

    Args:
        base: the env the robots move in (on the CPU); this env owns it from now on.
        settings: :class:`GoalEnvSettings` (None: the defaults).
        free_prior: a module ``belief [B, H, W]`` (and ``is_init [B, 1]``, True for the rows
            that list candidates now: just reset, or deciding) -> ``free_prior [B, H, W]``
            float32 probability of free, run once per step of this env, whose prior the
            ``gain_m2`` feature counts over unknown cells (e.g.
            :class:`~explore.prediction.free_prior.FreePriorModule`, which predicts the rows
            flagged); None: each unknown cell counts 1.
        map_image: a transform that adds an image of the map to every output, from its
            ``belief`` and ``pose`` (e.g. :class:`~explore.transforms.GlobalMapTransform`,
            as :func:`~explore.agents.goal_qnet.context_transform` makes it), with its spec;
            None: none. Inside the env rather than composed over it, so that random goals
            keep drawing from the action mask.

    Observations: ``goal_features [B, K, F]`` float32, ``goal_mask [B, K]`` bool (True exactly
    where a candidate is listed), ``goal_cells [B, K]`` int64 (each candidate's cell nearest to
    the robot, flat; -1 past those listed), ``action_mask [B, K]`` bool (``goal_mask``, and
    candidate 0 for a row with none: it turns in place for one env step), ``decision_steps
    [B, 1]`` and
    ``episode_steps [B, 1]`` int64, and the base env's ``belief``, ``pose``, ``coverage``,
    ``collided``, ``map_index`` (see :mod:`explore.contract`). Action: ``[B]`` int64 in
    ``[0, K)``; an index past the candidates listed turns in place. Reward ``[B, 1]``: the
    discounted area of the decision, m^2.

    Reset: rows flagged by ``"_reset"`` (all if absent) start new episodes of the base env;
    ``start_map`` / ``start_seed`` entries or :meth:`request_starts` choose them as there.
    """

    def __init__(
        self,
        base: GridExplorerEnv,
        settings: GoalEnvSettings | None = None,
        free_prior: TensorDictModuleBase | None = None,
        map_image: Transform | None = None,
    ) -> None:
        settings = GoalEnvSettings() if settings is None else settings
        if base.device.type != "cpu":
            raise ValueError(f"GoalExplorerEnv drives on the CPU, got a base env on {base.device}")
        super().__init__(batch_size=base.batch_size, device=base.device)
        self.base, self.settings = base, settings
        self.driver = GoalDriver(base.params, settings)
        self.free_prior, self.map_image = free_prior, map_image
        num, k = base.batch_size[0], settings.max_candidates
        self._features = torch.zeros(num, k, GoalDriver.num_features)
        self._goal_mask = torch.zeros(num, k, dtype=torch.bool)
        self._goal_cells = torch.full((num, k), -1, dtype=torch.int64)
        self._episode_steps = torch.zeros(num, dtype=torch.int64)
        self._latest: TensorDictBase | None = None  # the base env's latest outputs
        self._make_specs(num, k)

    def _make_specs(self, num: int, k: int) -> None:
        base_obs = self.base.observation_spec
        budget = self.settings.budget_steps
        steps = Bounded(0, budget, (num, 1), dtype=torch.int64)
        features = (num, k, GoalDriver.num_features)
        self.observation_spec = Composite(
            {
                GOAL_FEATURES_KEY: Unbounded(features, dtype=torch.float32),
                GOAL_MASK_KEY: Binary(k, (num, k), dtype=torch.bool),
                GOAL_CELLS_KEY: Unbounded((num, k), dtype=torch.int64),
                ACTION_MASK_KEY: Binary(k, (num, k), dtype=torch.bool),
                DECISION_STEPS_KEY: steps,
                EPISODE_STEPS_KEY: steps.clone(),
                **{key: base_obs[key].clone() for key in _PASSED_ON},
            },
            shape=(num,),
        )
        if self.map_image is not None:
            self.observation_spec = self.map_image.transform_observation_spec(self.observation_spec)
        self.action_spec = Categorical(k, (num,), dtype=torch.int64)
        self.reward_spec = Unbounded((num, 1), dtype=torch.float32)
        self.done_spec = self.base.done_spec.clone()

    def _set_seed(self, seed: int | None) -> None:
        """Seed the base env's generator (maps and starts drawn at reset)."""
        self.base.set_seed(seed)

    def request_starts(self, start_map: torch.Tensor, start_seed: torch.Tensor) -> None:
        """Choose the maps and start seeds of the next reset
        (:meth:`GridExplorerEnv.request_starts`)."""
        self.base.request_starts(start_map, start_seed)

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        num = self.batch_size[0]
        rows = torch.ones(num, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            rows = tensordict.get("_reset").reshape(num).clone()
        request = TensorDict({"_reset": rows[:, None]}, batch_size=[num])
        for key in (START_MAP_KEY, START_SEED_KEY):
            if tensordict is not None and key in tensordict.keys():
                request.set(key, tensordict.get(key))
        self._latest = self.base.reset(request)
        self.driver.reset(rows)
        self._episode_steps[rows] = 0
        self._list_candidates(rows)
        return self._outputs(None, torch.zeros(num, dtype=torch.int64))

    # ------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        num = self.batch_size[0]
        self.driver.choose(tensordict.get("action").reshape(num))
        reward = torch.zeros(num, dtype=torch.float64)
        discount = torch.ones(num, dtype=torch.float64)
        decision_steps = torch.zeros(num, dtype=torch.int64)
        latest = self._latest
        while True:
            ended = self._episode_steps >= self.settings.budget_steps
            self.driver.stop(ended | latest.get("terminated").reshape(num))
            action = self.driver.act(latest[BELIEF_KEY], latest[POSE_KEY], latest[COLLIDED_KEY])
            rows = (action >= 0).nonzero().reshape(-1)
            if rows.numel() == 0:
                break
            latest = self.base.advance(action.clamp(min=0), rows)
            reward += discount * latest.get("reward").reshape(num).to(torch.float64)
            discount[rows] *= self.settings.gamma
            decision_steps[rows] += 1
            self._episode_steps[rows] += 1
        self._latest = latest
        moved = decision_steps > 0  # the others' maps and poses did not change
        self._list_candidates(moved)
        return self._outputs(reward.to(torch.float32), decision_steps)

    def _list_candidates(self, rows: torch.Tensor) -> None:
        """New candidates of the rows flagged by ``rows`` ``[B]`` bool, from the latest belief
        (and the prior's, told by ``is_init`` that those rows list now)."""
        latest = self._latest
        prior = None
        if self.free_prior is not None:
            num = self.batch_size[0]
            inputs = {BELIEF_KEY: latest[BELIEF_KEY], IS_INIT_KEY: rows[:, None]}
            prior = self.free_prior(TensorDict(inputs, batch_size=[num])).get(FREE_PRIOR_KEY)
        index = rows.nonzero().reshape(-1)
        features, mask = self.driver.candidates(
            latest[BELIEF_KEY], latest[POSE_KEY], index, free_prior=prior
        )
        self._features[rows], self._goal_mask[rows] = features[rows], mask[rows]
        self._goal_cells[rows] = self.driver.goal_cells[rows]

    def _outputs(self, reward: torch.Tensor | None, decision_steps: torch.Tensor) -> TensorDictBase:
        """The env's tensordict: the latest base outputs, candidates, counters and (after a
        step) ``reward [B]``."""
        num = self.batch_size[0]
        latest = self._latest
        action_mask = self._goal_mask.clone()
        action_mask[:, 0] |= ~self._goal_mask.any(dim=1)
        self.action_spec.update_mask(action_mask)
        terminated = latest.get("terminated").reshape(num, 1).clone()
        truncated = (self._episode_steps >= self.settings.budget_steps)[:, None]
        out = {
            GOAL_FEATURES_KEY: self._features.clone(),
            GOAL_MASK_KEY: self._goal_mask.clone(),
            GOAL_CELLS_KEY: self._goal_cells.clone(),
            ACTION_MASK_KEY: action_mask,
            DECISION_STEPS_KEY: decision_steps[:, None],
            EPISODE_STEPS_KEY: self._episode_steps[:, None].clone(),
            **{key: latest.get(key) for key in _PASSED_ON},
            "terminated": terminated,
            "truncated": truncated,
            "done": terminated | truncated,
        }
        if reward is not None:
            out["reward"] = reward[:, None]
        out = TensorDict(out, batch_size=(num,), device=self.device)
        return out if self.map_image is None else self.map_image(out)
