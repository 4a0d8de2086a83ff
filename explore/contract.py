"""The key contract: cell values and tensordict keys that other TorchRL projects rely on.

Cell values (``uint8``), shared by world maps and beliefs:

* ``UNKNOWN = 0`` -- not yet observed (beliefs only);
* ``FREE = 1`` -- free space;
* ``OCCUPIED = 2`` -- wall or outside the map.

World maps use ``FREE`` and ``OCCUPIED`` only, so a belief is always ``world * known``.

Keys written by :class:`explore.envs.GridExplorerEnv` and read by the transforms:

* ``belief``: ``[*B, H, W]`` uint8 occupancy belief (values above);
* ``pose``: ``[*B, 3]`` float32 ``(row, col, heading)``; row and column in cells (cell centres at
  integer + 0.5, row 0 at the top of the map), heading in radians, counter-clockwise from the
  +column axis as the map is drawn with row 0 at the top (0 faces east, pi/2 faces north, i.e.
  towards row 0). The forward unit vector is ``(d_row, d_col) = (-sin(heading), cos(heading))``;
* ``local_map``: ``[*B, 1, 64, 64]`` uint8 egocentric crop of the belief, robot at cell (32, 32),
  facing up (towards crop row 0);
* ``coverage``: ``[*B, 1]`` float32 known free cells / free cells of the start's free component;
* ``collided``: ``[*B, 1]`` bool, the last forward move was blocked;
* ``map_index``: ``[*B, 1]`` int64, which map of the env's MapSet the row explores;
* ``action_mask``: ``[*B, 3]`` bool, the actions worth taking: ``FORWARD`` is False when the
  move would hit a cell the belief already knows to be occupied (turns are always True);
  TorchRL's ``QValueActor`` / ``EGreedyModule`` take it as ``action_mask_key``.

Reset requests: ``start_map`` and ``start_seed``, ``[*B, 1]`` int64 entries of a reset
tensordict (or ``GridExplorerEnv.request_starts`` through wrappers such as ``TransformedEnv``,
which pass only declared keys to ``_reset``) choose the map and the start of the rows being
reset; ``-1`` draws at random. The start pose is a pure function of (map, seed).

Keys the transforms and the composed training env (:func:`explore.pipeline.make_env`) add:

* ``local_frames``: ``[*B, F, 64, 64]`` uint8, the last ``F`` ``local_map`` crops (CatFrames);
* ``global_map``: ``[*B, C, 64, 64]`` uint8 (:class:`~explore.transforms.GlobalMapTransform`);
* ``frontier_field``: ``[*B, 1, 64, 64]`` uint8 and ``frontier_progress``: ``[*B, 1]`` float32
  metres (:class:`~explore.transforms.FrontierFieldTransform`);
* ``planner_hint``: ``[*B, 1, 64, 64]`` uint8 and ``planner_action``: ``[*B]`` int64
  (:class:`~explore.transforms.PlannerHintTransform`);
* ``apf_reward``: ``[*B, 1]`` float32, R_e (:class:`~explore.transforms.APFRewardTransform`);
* ``observation``: ``[*B, F + C (+ 1 + 1), 64, 64]`` uint8, the Q-network's input: the images
  above concatenated along channels;
* ``episode_reward``: ``[*B, 1]`` float32, the area explored so far this episode, m^2 (RewardSum).

Keys of the goal-level env (:class:`explore.envs.GoalExplorerEnv`), where an action picks one of
``K`` candidate goals:

* ``goal_features``: ``[*B, K, F]`` float32, each candidate's features
  (:data:`explore.baselines.goal_rows.FEATURES`), 0 where none is listed;
* ``goal_cells``: ``[*B, K]`` int64, each candidate's cluster cell nearest to the robot along
  its path (flat over the ``H x W`` canvas), -1 where none is listed;
* ``goal_mask``: ``[*B, K]`` bool, True exactly where a candidate is listed (its
  ``action_mask`` also lets a row with none pick 0: turn in place);
* ``decision_steps``: ``[*B, 1]`` int64, the env steps the last decision took;
* ``episode_steps``: ``[*B, 1]`` int64, the env steps taken so far this episode.
"""

from typing import Final

UNKNOWN: Final = 0
FREE: Final = 1
OCCUPIED: Final = 2

BELIEF_KEY: Final = "belief"
POSE_KEY: Final = "pose"
LOCAL_MAP_KEY: Final = "local_map"
COVERAGE_KEY: Final = "coverage"
COLLIDED_KEY: Final = "collided"
MAP_INDEX_KEY: Final = "map_index"
ACTION_MASK_KEY: Final = "action_mask"
START_MAP_KEY: Final = "start_map"
START_SEED_KEY: Final = "start_seed"
IS_INIT_KEY: Final = "is_init"  # TorchRL's InitTracker: the first step of an episode

# keys of the composed training env (explore.pipeline.make_env)
LOCAL_FRAMES_KEY: Final = "local_frames"
GLOBAL_MAP_KEY: Final = "global_map"
FRONTIER_FIELD_KEY: Final = "frontier_field"
PLANNER_HINT_KEY: Final = "planner_hint"
PLANNER_ACTION_KEY: Final = "planner_action"
FRONTIER_PROGRESS_KEY: Final = "frontier_progress"  # FrontierFieldTransform's progress, m
APF_REWARD_KEY: Final = "apf_reward"  # APFRewardTransform's R_e (the reference paper's eq 9)
PREDICTED_MAP_KEY: Final = "predicted_map"  # MapPredictionTransform's probability of free
FREE_PRIOR_KEY: Final = "free_prior"  # [*B, H, W] float32 probability of free, read by planners
OBSERVATION_KEY: Final = "observation"
EPISODE_REWARD_KEY: Final = "episode_reward"

# keys of the goal-level env (explore.envs.GoalExplorerEnv)
GOAL_FEATURES_KEY: Final = "goal_features"
GOAL_MASK_KEY: Final = "goal_mask"
GOAL_CELLS_KEY: Final = "goal_cells"
DECISION_STEPS_KEY: Final = "decision_steps"
EPISODE_STEPS_KEY: Final = "episode_steps"
# [B] bool a goal chooser may write: the row's next decision takes candidate 0 (nearest_frontier's
# cluster), so that only this candidate need be listed
FOLLOW_PLANNER_KEY: Final = "follow_planner"

FORWARD: Final = 0
TURN_LEFT: Final = 1
TURN_RIGHT: Final = 2
NUM_ACTIONS: Final = 3
