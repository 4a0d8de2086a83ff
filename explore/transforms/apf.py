"""``APFRewardTransform``: the reference paper's artificial-potential-field reward (section 4.3.2).

With the robot at ``p`` (cells, converted to metres by ``cell_size_m``), the goal ``g`` the
centre of the frontier cluster closest to the robot at time ``t`` and ``o(p)`` the known
obstacle cell nearest to ``p``:

* eqs 6-7, the potential: ``E(p) = theta * d^2(p, g) + beta / (d^2(p, o(p)) + xi)``;
* eq 8, each action's drop in potential: ``delta(a) = E(p_t) - E(p_{t+1} | a)``;
* eq 9, the shaping term: ``R_e = softmax_a(delta)[a_t]`` at the action performed, written under
  ``out_key`` (``"apf_reward"``, ``[*B, 1]`` float32);
* the reward becomes ``reward + lambda_ * R_e``: the transform declares that term
  (:attr:`APFRewardTransform.reward_terms`) and
  :class:`~explore.transforms.reward_terms.RewardTermsSum` adds it, with the other terms, in
  one place (:func:`explore.pipeline.make_env` puts one at the end of its transforms).

Choices:

* **no frontier** (no cluster of at least ``min_cluster_size`` cells): ``R_e = 0``;
* **obstacle distance**: to the centre of the nearest ``OCCUPIED`` belief cell, searched within
  ``obstacle_radius_m``; farther (or no) obstacles count as at ``obstacle_radius_m`` (the
  repulsion's influence radius);
* **candidate poses**: ``candidate_poses_fn(pose [*B, 3]) -> [*B, A, 3]`` in action order; the
  default is :func:`explore.sim.motion.candidate_poses` with ``sim_params`` (kinematics only: a
  forward move into a known wall is scored where it would land; the repulsive term already
  penalises ending near walls). With this default both turns keep the position, so their
  ``delta`` is 0;
* ``delta`` uses the belief and pose at time ``t`` (the root tensordict of ``_step``).

State: with ``update_radius_cells`` set (e.g. :func:`explore.sim.frontier.update_radius_for`
for :class:`~explore.envs.GridExplorerEnv`), a
:class:`~explore.transforms.frontier_tracker.FrontierTracker` keeps each row's frontier
blocks and refreshes only around the robot (reading the step's shared
:class:`~explore.sim.word_window.WordWindowCache` where one is handed to ``word_windows``);
the ``delta`` of every new observation is computed when it arrives (reset or step) and used
at the next step. The blocks and the ``delta`` are registered buffers. ``None`` (default)
recomputes everything from the root tensordict at each step (any env).

Like TorchRL's own reward transforms, ``forward`` on a bare tensordict reads the step's keys
at its root: ``belief``, ``pose`` and ``action`` of time ``t``, and writes ``out_key`` there
(statelessly), so it also runs in ``Compose``, in front of a model and in a replay buffer.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite

from explore.contract import APF_REWARD_KEY, BELIEF_KEY, OCCUPIED, POSE_KEY
from explore.sim.frontier import check_connectivity, gather_cells
from explore.sim.kernels import check_kernel, numba_serves, over_rows
from explore.sim.motion import candidate_poses
from explore.sim.params import SimParams
from explore.sim.word_window import WordWindowCache
from explore.transforms import apf_numba
from explore.transforms.common import BeliefTransform, EnvParts, check_range, make_settings
from explore.transforms.frontier_tracker import FrontierTracker


def nearest_obstacle_dist2(
    belief: torch.Tensor, points: torch.Tensor, radius_cells: float, kernel: str = "auto"
) -> torch.Tensor:
    """Squared distance from points to the nearest ``OCCUPIED`` cell centre, capped.

    Each point reads the square of cells within ``radius_cells`` of it, its columns ordered by
    distance from the point, so the nearest occupied cell of a row is its first one.

    Args:
        belief: ``[N, H, W]`` uint8.
        points: ``[N, P, 2]`` float ``(row, col)`` in cells.
        radius_cells: search radius; the result is at most ``radius_cells ** 2``.
        kernel: :data:`~explore.sim.kernels.KERNELS` (the same result).

    Returns:
        ``[N, P]`` float32 squared distances in cells^2.
    """
    if numba_serves(kernel, belief.device):
        out = torch.empty(points.shape[:2], dtype=torch.float32)
        grids, at, dist2 = (
            belief.numpy(),
            points.to(torch.float32).contiguous().numpy(),
            out.numpy(),
        )
        over_rows(
            grids.shape[0],
            lambda rows: apf_numba.nearest_obstacle_dist2(
                grids[rows], at[rows], radius_cells, dist2[rows]
            ),
        )
        return out
    num, count = points.shape[:2]
    device = belief.device
    flat = points.reshape(-1, 2).to(torch.float32)
    cell = torch.floor(flat).to(torch.int64)
    reach = int(radius_cells) + 1
    offsets = torch.arange(-reach, reach + 1, device=device)
    # 0, -1, 1, -2, 2, ... (point in the left half of its cell) or 0, 1, -1, 2, -2, ...
    by_distance = offsets[torch.argsort(offsets.abs() * 2 - (offsets < 0).long(), stable=True)]
    right_half = (flat[:, 1:] - cell[:, 1:]) >= 0.5
    cols = cell[:, 1:] + torch.where(right_half, -by_distance, by_distance)
    rows = cell[:, :1] + offsets
    grid = torch.arange(num, device=device).repeat_interleave(count)
    occupied = gather_cells(belief, rows, cols, grid_index=grid) == OCCUPIED  # [M, S, S]
    first = occupied.to(torch.uint8).argmax(2, keepdim=True)  # nearest occupied column per row
    hit = occupied.gather(2, first).squeeze(2)
    d_col = (cols.to(torch.float32) + 0.5 - flat[:, 1:]).square().gather(1, first.squeeze(2))
    d_row = (rows.to(torch.float32) + 0.5 - flat[:, :1]).square()
    dist2 = (d_row + d_col).masked_fill_(~hit, float("inf")).amin(1)
    return dist2.clamp_(max=radius_cells**2).view(num, count)


@dataclass
class APFSettings:
    """The artificial-potential-field reward, eqs 6-9 (``env.apf``); none shapes the
    observation."""

    lambda_: float = 1.0
    """weight of R_e in the reward"""
    theta: float = 1.0
    """eqs 6-7: attraction weight (per m^2), E = theta d^2(p, goal) + beta / (d^2(p, o) + xi)"""
    beta: float = 1.0
    """repulsion weight (m^2)"""
    xi: float = 0.1
    """repulsion softening (m^2), keeps E finite at an obstacle"""
    min_cluster_size: int = 8
    """smallest frontier cluster that can be the goal, cells"""
    cluster_block: int = 8
    """block side of the clustering grid, cells (1: exact 8-connectivity)"""
    obstacle_radius_m: float = 1.0
    """influence radius of the repulsion, m"""
    connectivity: int = 4
    """4 or 8, the frontier test's neighbourhood"""

    def __post_init__(self) -> None:
        for name in ("lambda_", "theta", "beta"):
            check_range(name, getattr(self, name), 0.0)
        for name in ("xi", "obstacle_radius_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        check_range("min_cluster_size", self.min_cluster_size, 1)
        check_range("cluster_block", self.cluster_block, 1)
        check_connectivity(self.connectivity)


class APFRewardTransform(BeliefTransform):
    """Write the artificial-potential-field term ``R_e`` of the reward ``reward + lambda_ *
    R_e`` (see the module docstring).

    Args:
        settings: the potential's weights, the goal's clusters, the weight ``lambda_`` of
            ``R_e`` (:class:`APFSettings`); or pass its fields as keywords over its defaults.
        cell_size_m: cell side in metres (distances are taken in metres).
        candidate_poses_fn: ``pose [*B, 3] -> [*B, A, 3]`` next pose per action; default the
            kinematics of ``sim_params``.
        sim_params: motion parameters of the default candidates (default: ``houseexpo``).
        update_radius_cells: see the module docstring; None recomputes each step.
        in_keys: ``(belief_key, pose_key, action_key)``.
        out_key: where ``R_e`` goes.
        word_windows: the env step's shared
            :class:`~explore.sim.word_window.WordWindowCache` (for the tracker's 8-cell
            blocks); None (default) computes the window alone.
        kernel: :data:`~explore.sim.kernels.KERNELS`: what refreshes the frontier blocks
            and finds the goal and obstacle distances (``"auto"``: the numba kernels of
            :mod:`explore.transforms.frontier_tracker_numba` and
            :mod:`explore.transforms.apf_numba` on CPU); the reward is the same.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from explore.contract import FORWARD, FREE, UNKNOWN
        >>> from explore.transforms import APFRewardTransform, APFSettings, RewardTermsSum
        >>> belief = torch.full((2, 128, 128), UNKNOWN, dtype=torch.uint8)
        >>> belief[:, 32:96, 32:96] = FREE
        >>> pose = torch.tensor([[64.5, 64.5, 0.0], [40.5, 40.5, 1.57]])
        >>> td = TensorDict(
        ...     {
        ...         "belief": belief,
        ...         "pose": pose,
        ...         "action": torch.full((2,), FORWARD),
        ...         "reward": torch.zeros(2, 1),
        ...     },
        ...     batch_size=[2],
        ... )
        >>> transform = APFRewardTransform(APFSettings(lambda_=0.5))
        >>> transform  # doctest: +NORMALIZE_WHITESPACE
        APFRewardTransform(theta=1.0, beta=1.0, xi=0.1, lambda_=0.5, cell_size_m=0.0625,
            min_cluster_size=8, cluster_block=8, obstacle_radius_m=1.0,
            update_radius_cells=None, connectivity=4, kernel='auto',
            in_keys=['belief', 'pose', 'action'], out_keys=['apf_reward'])
        >>> r_e = transform(td)["apf_reward"]
        >>> r_e.shape, bool(((r_e >= 0) & (r_e <= 1)).all())
        (torch.Size([2, 1]), True)
        >>> transform.reward_terms
        {'apf_reward': 0.5}
        >>> summed = RewardTermsSum(transform.reward_terms)(td)["reward"]
        >>> torch.equal(summed, 0.5 * r_e)
        True
    """

    def __init__(
        self,
        settings: APFSettings | None = None,
        *,
        cell_size_m: float = 0.0625,
        candidate_poses_fn: Callable[[torch.Tensor], torch.Tensor] | None = None,
        sim_params: SimParams | None = None,
        update_radius_cells: int | None = None,
        in_keys: Sequence = (BELIEF_KEY, POSE_KEY, "action"),
        out_key: str = APF_REWARD_KEY,
        word_windows: WordWindowCache | None = None,
        kernel: str = "auto",
        **values,
    ) -> None:
        settings = make_settings(APFSettings, settings, values)
        check_kernel(kernel)
        if len(in_keys) != 3:
            raise ValueError(f"in_keys must be (belief, pose, action) keys, got {in_keys}")
        if cell_size_m <= 0:
            raise ValueError(f"cell_size_m must be > 0, got {cell_size_m}")
        super().__init__(in_keys=list(in_keys), out_keys=[out_key])
        self.theta, self.beta, self.xi = settings.theta, settings.beta, settings.xi
        self.lambda_ = settings.lambda_
        self.cell_size_m = cell_size_m
        self.min_cluster_size = settings.min_cluster_size
        self.obstacle_radius_m = settings.obstacle_radius_m
        self.obstacle_radius_cells = settings.obstacle_radius_m / cell_size_m
        if candidate_poses_fn is None:
            candidate_poses_fn = partial(candidate_poses, params=sim_params or SimParams())
        self.candidate_poses_fn = candidate_poses_fn
        self.update_radius_cells = update_radius_cells
        self.kernel = kernel
        self._tracker = FrontierTracker(
            settings.cluster_block,
            settings.connectivity,
            update_radius_cells,
            word_windows,
            kernel,
        )
        # per row, prepared when an observation arrives: delta [N, A] (eq 8), found [N] bool
        self._delta: torch.Tensor | None
        self._found: torch.Tensor | None
        self._register_state("_delta", "_found")

    @classmethod
    def for_env(cls, env: EnvParts, settings: APFSettings) -> "APFRewardTransform":
        """The transform of a composed env: its cells and moves, incremental, sharing the
        window."""
        return cls(
            settings,
            cell_size_m=env.params.cell_size_m,
            sim_params=env.params,
            update_radius_cells=env.update_radius_cells,
            word_windows=env.word_windows,
        )

    @property
    def reward_terms(self) -> dict:
        """``R_e`` with its weight ``lambda_``."""
        return {self.out_keys[0]: self.lambda_}

    def _settings(self) -> dict:
        return {
            "theta": self.theta,
            "beta": self.beta,
            "xi": self.xi,
            "lambda_": self.lambda_,
            "cell_size_m": self.cell_size_m,
            "min_cluster_size": self.min_cluster_size,
            "cluster_block": self._tracker.block,
            "obstacle_radius_m": self.obstacle_radius_m,
            "update_radius_cells": self.update_radius_cells,
            "connectivity": self._tracker.connectivity,
            "kernel": self.kernel,
        }

    # ------------------------------------------------------------- the maths
    def _deltas(
        self, belief: torch.Tensor, pose: torch.Tensor, tracker: FrontierTracker
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``delta`` ``[N, A]`` (eq 8) and frontier-found ``[N]`` for beliefs ``[N, H, W]`` and
        poses ``[N, 3]``, with ``tracker`` holding these beliefs' frontier blocks."""
        goal, found = tracker.closest(pose[:, :2], self.min_cluster_size)
        candidates = self.candidate_poses_fn(pose)
        if candidates.shape[:-2] != pose.shape[:-1] or candidates.shape[-1] != 3:
            raise ValueError(
                f"candidate_poses_fn must map [*B, 3] poses to [*B, A, 3], got "
                f"{tuple(candidates.shape)} for {tuple(pose.shape)}"
            )
        points = torch.cat([pose[:, None, :2], candidates[..., :2]], dim=1)  # [N, 1 + A, 2]
        # candidates that stay where the robot is (turns) share its obstacle distance
        moved = (candidates[..., :2] != pose[:, None, :2]).any(-1).any(0).tolist()
        which = [0] + [1 + a for a, m in enumerate(moved) if m]
        searched = nearest_obstacle_dist2(
            belief, points[:, which], self.obstacle_radius_cells, self.kernel
        )
        obstacle2 = searched[:, :1].expand(-1, points.shape[1]).clone()
        obstacle2[:, which] = searched
        goal2 = (points - goal[:, None, :]).square().sum(-1)
        area = self.cell_size_m**2
        # eqs 6-7: E(p) = theta * d^2(p, goal) + beta / (d^2(p, obstacle) + xi), in metres
        energy = self.theta * goal2 * area + self.beta / (obstacle2 * area + self.xi)
        # eq 8: delta(a) = E(p_t) - E(p_{t+1} | a)
        return energy[:, :1] - energy[:, 1:], found

    def _shaping(
        self, delta: torch.Tensor, found: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """eq 9: ``R_e = softmax_a(delta)[a_t]``, 0 where no frontier; ``[N]`` float32."""
        probs = torch.softmax(delta, dim=-1)
        r_e = probs.gather(1, action[:, None]).squeeze(1)
        return torch.where(found, r_e, 0.0)

    # ----------------------------------------------------------------- inputs
    def _action(self, tensordict: TensorDictBase, batch_shape: torch.Size) -> torch.Tensor:
        """The performed action as ``[N]`` int64 indices (index, ``[*B, 1]`` or one-hot)."""
        key = self.in_keys[2]
        action = tensordict.get(key, None)
        if action is None:
            raise KeyError(f"{type(self).__name__}: input key {key!r} not found")
        shape = tuple(action.shape)
        if shape == tuple(batch_shape) or shape == (*batch_shape, 1):
            if action.dtype.is_floating_point or action.dtype == torch.bool:
                raise ValueError(
                    f"{type(self).__name__}: {key!r} indices must be integers, got {action.dtype}"
                )
            return action.reshape(-1).to(torch.int64)
        if len(shape) == len(batch_shape) + 1 and shape[:-1] == tuple(batch_shape):
            return action.reshape(-1, shape[-1]).to(torch.float32).argmax(-1)
        raise ValueError(
            f"{type(self).__name__}: {key!r} must be [*B] or [*B, 1] action indices or "
            f"[*B, A] one-hot with *B = {tuple(batch_shape)}, got shape {shape}"
        )

    def _write(
        self, tensordict: TensorDictBase, r_e: torch.Tensor, batch_shape: torch.Size
    ) -> TensorDictBase:
        """Write ``R_e`` ``[N]`` as ``[*B, 1]`` float32."""
        tensordict.set(self.out_keys[0], r_e.view(*batch_shape, 1).to(torch.float32))
        return tensordict

    def _stateless_deltas(
        self, belief: torch.Tensor, pose: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        tracker = FrontierTracker(
            self._tracker.block, self._tracker.connectivity, kernel=self.kernel
        )
        tracker.reset(belief)
        return self._deltas(belief, pose, tracker)

    def _stateful(self) -> bool:
        return self.update_radius_cells is not None

    def _stateless_term(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``R_e`` ``[N]`` of the transition whose time-``t`` keys are at ``tensordict``'s root,
        from scratch."""
        belief, pose, batch_shape, _ = self._belief_pose(tensordict)
        action = self._action(tensordict, batch_shape)
        delta, found = self._stateless_deltas(belief, pose)
        return self._shaping(delta, found, action)

    # ------------------------------------------------------------ transform API
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Stateless: ``R_e`` of the step whose ``belief``, ``pose`` and ``action`` are at the
        root, written at the root."""
        batch_shape = self._belief_pose(tensordict).batch_shape
        return self._write(tensordict, self._stateless_term(tensordict), batch_shape)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        """Stateful mode uses the ``delta`` prepared when time ``t``'s observation arrived, so
        the root tensordict needs only the action (the env may drop ``belief`` from it)."""
        flat_belief, flat_pose, batch_shape, belief = self._belief_pose(next_tensordict)
        cached = self._delta
        if not self._stateful() or cached is None or cached.shape[0] != flat_pose.shape[0]:
            return self._write(next_tensordict, self._stateless_term(tensordict), batch_shape)
        action = self._action(tensordict, batch_shape)
        self._write(next_tensordict, self._shaping(cached, self._found, action), batch_shape)
        self._tracker.update(flat_belief, flat_pose[:, :2], belief)
        self._delta, self._found = self._deltas(flat_belief, flat_pose, self._tracker)
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        flat_belief, flat_pose, batch_shape, _ = self._belief_pose(tensordict_reset)
        if self._stateful():
            self._tracker.reset(flat_belief, self._reset_rows(tensordict, batch_shape))
            self._delta, self._found = self._deltas(flat_belief, flat_pose, self._tracker)
        zeros = torch.zeros(*batch_shape, 1, dtype=torch.float32, device=flat_belief.device)
        tensordict_reset.set(self.out_keys[0], zeros)
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """``R_e`` in ``[0, 1]`` is declared as an observation, not a reward: a second reward key
        would make ``env.reward_key`` ambiguous for TorchRL's losses and transforms."""
        for key in self.in_keys[:2]:
            if key not in observation_spec.keys(True):
                raise KeyError(f"{type(self).__name__}: the env has no {key!r} observation")
        observation_spec[self.out_keys[0]] = Bounded(
            0.0,
            1.0,
            (*observation_spec.shape, 1),
            dtype=torch.float32,
            device=observation_spec[self.in_keys[0]].device,
        )
        return observation_spec
