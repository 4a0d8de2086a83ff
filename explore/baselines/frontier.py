"""Classical frontier exploration as TorchRL policies: nearest frontier and information gain.

Both policies read ``belief [B, H, W]``, ``pose [B, 3]`` and ``collided [B, 1]`` (see
:mod:`explore.contract`) and write ``action [B]``; they plan on the robot's known map only and
keep per-row state (goal, blocked cells, abandoned frontiers), reset by :meth:`reset` or by an
``is_init [B, 1]`` entry (TorchRL's ``InitTracker``).

One step of a policy, batched over rows:

1. frontier cells (:func:`explore.sim.frontier.frontier_mask`) form clusters, their 8-connected
   components (:func:`explore.sim.clusters.label_components`, the exact clusters of
   :mod:`explore.sim.clusters`); the candidate goals are the blocks of ``block x block`` cells
   that hold cells of clusters of at least ``min_cluster_cells`` cells, less abandoned blocks;
2. re-plan rows without a goal or whose goal block is no candidate any more: a wavefront from
   the robot (:mod:`explore.sim.planning`, obstacles inflated by the robot radius) gives
   the path length ``L`` of every candidate block, and the objective picks one: the nearest
   (Yamauchi, 1997), or the largest ``I(x) - lambda L(x)`` (the reference paper's equation 1);
3. a wavefront from the goal gives every block its path length to the goal; the robot follows
   it with the three actions only: among the 12 headings whose forward move (checked in the
   env's sub-steps with the robot disc) stays on known free cells, take the one whose landing
   block is closest to the goal; turn towards it, or move forward when it is the current
   heading;
4. when no forward move gets closer and the goal is within laser range, it is reached: the
   robot turns to face it, and a frontier still there once faced (it cannot be seen from here)
   is abandoned. Beyond laser range the robot is stuck (1 m moves on 30 degree headings do not
   fit the path from where it stands): it takes the free move that lands closest, at most
   ``max_escapes`` steps per goal, then gives the goal up the same way.

A forward move that collides (the known map was wrong) marks the cells ahead as occupied for
the rest of the episode. Rows without any candidate turn in place.
"""

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from explore.baselines.settings_checks import check_at_least, check_within
from explore.contract import (
    BELIEF_KEY,
    COLLIDED_KEY,
    FORWARD,
    FREE,
    IS_INIT_KEY,
    OCCUPIED,
    POSE_KEY,
    TURN_LEFT,
    TURN_RIGHT,
    UNKNOWN,
)
from explore.sim.clusters import label_components
from explore.sim.frontier import frontier_mask, gather_windows
from explore.sim.geometry import disc_offsets
from explore.sim.motion import heading_vectors
from explore.sim.params import SimParams
from explore.sim.planning import (
    block_any,
    block_counts,
    block_grid_shape,
    goal_distance,
    traversable_blocks,
    wavefront,
)


@dataclass
class GreedyFrontierSettings:
    """Settings of the greedy frontier policies (:class:`FrontierPolicy`)."""

    block: int = 4
    """planning block side, cells (0.25 m at the houseexpo preset)"""
    min_cluster_cells: int = 8
    """smallest frontier cluster worth a visit, cells"""
    face_deg: float = 45.0
    """a reached goal counts as faced when its bearing is within this angle of the heading"""
    max_escapes: int = 4
    """steps allowed per goal towards a free move that gets no closer to it, when no move does
    and the goal is beyond laser range; then the goal is abandoned once faced"""

    def __post_init__(self) -> None:
        check_at_least(self, 1, "block", "min_cluster_cells")
        check_at_least(self, 0, "max_escapes")
        check_within(self, "face_deg", 0.0, 180.0)


@dataclass
class GreedyInfoGainSettings(GreedyFrontierSettings):
    """Settings of :class:`InfoGainFrontierPolicy`."""

    lambda_: float = 1.0
    """the reference paper's eq. 1: I(x) - lambda_ L(x); m^2 of unknown area per m of path"""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_at_least(self, 0, "lambda_")


class FrontierPolicy(TensorDictModuleBase):
    """Frontier exploration over the known map (see the module docstring); subclasses choose
    the goal by :meth:`goal_scores`.

    Args:
        params: the env's simulator parameters (motion, robot radius, laser range, cell size).
        settings: :class:`GreedyFrontierSettings` (None: the defaults).
    """

    def __init__(self, params: SimParams, settings: GreedyFrontierSettings | None = None) -> None:
        super().__init__()
        settings = GreedyFrontierSettings() if settings is None else settings
        self.in_keys = [BELIEF_KEY, POSE_KEY, COLLIDED_KEY]
        self.out_keys = ["action"]
        self.params = params
        self.settings = settings
        self.block = settings.block
        self.min_cluster_cells = settings.min_cluster_cells
        self.face_rad = math.radians(settings.face_deg)
        self.max_escapes = settings.max_escapes
        self._disc = torch.as_tensor(disc_offsets(params.robot_radius_cells))
        num_sub = max(1, math.ceil(params.forward_cells / params.robot_radius_cells - 1e-9))
        self._fractions = torch.arange(1, num_sub + 1, dtype=torch.float32) / num_sub
        self._headings = torch.arange(params.num_headings)
        self._goal: torch.Tensor | None = None  # [B] int64 flat goal block, -1: none
        self._abandoned: torch.Tensor | None = None  # [B, h, w] bool
        self._blocked: torch.Tensor | None = None  # [B, H, W] bool cells that caused collisions
        self._stuck: torch.Tensor | None = None  # [B] int64 escape moves towards the goal

    # ------------------------------------------------------------------ state
    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Forget goals, abandoned frontiers and blocked cells of the rows flagged by ``mask``
        ``[B]`` bool (all rows if None)."""
        if self._goal is None:
            return
        if mask is None:
            self._goal = None
            return
        mask = mask.reshape(-1).to(self._goal.device)
        self._goal[mask] = -1
        self._stuck[mask] = 0
        self._abandoned[mask] = False
        self._blocked[mask] = False

    def _ensure_state(self, belief: torch.Tensor) -> None:
        num, height, width = belief.shape
        device = belief.device
        blocks = block_grid_shape(height, width, self.block)
        if self._blocked is not None and self._goal is not None:
            if self._blocked.shape == belief.shape and self._blocked.device == device:
                return
        self._goal = torch.full((num,), -1, dtype=torch.int64, device=device)
        self._stuck = torch.zeros(num, dtype=torch.int64, device=device)
        self._abandoned = torch.zeros(num, *blocks, dtype=torch.bool, device=device)
        self._blocked = torch.zeros(num, height, width, dtype=torch.bool, device=device)

    # --------------------------------------------------------------- objective
    def goal_scores(
        self, belief: torch.Tensor, length_m: torch.Tensor, candidates: torch.Tensor
    ) -> torch.Tensor:
        """Score of each candidate block (higher is better).

        Args:
            belief: ``[R, H, W]`` uint8 beliefs of the re-planning rows.
            length_m: ``[R, h, w]`` float32 path length from the robot to each block, metres
                (``inf``: unreachable).
            candidates: ``[R, h, w]`` bool frontier blocks that may become the goal.

        Returns:
            ``[R, h, w]`` float32; only finite scores of candidates are considered.
        """
        raise NotImplementedError

    # ------------------------------------------------------------------- step
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        belief = tensordict.get(BELIEF_KEY)
        pose = tensordict.get(POSE_KEY).to(torch.float32)
        self._ensure_state(belief)
        if IS_INIT_KEY in tensordict.keys():
            self.reset(tensordict.get(IS_INIT_KEY))
        if COLLIDED_KEY in tensordict.keys():
            self._mark_collisions(pose, tensordict.get(COLLIDED_KEY).reshape(-1))
        belief = belief.masked_fill(self._blocked, OCCUPIED)
        action = self._act(belief, pose)
        tensordict.set("action", action)
        return tensordict

    def _heading_index(self, pose: torch.Tensor) -> torch.Tensor:
        turns = torch.round(pose[:, 2] / self.params.turn_rad).to(torch.int64)
        return turns % self.params.num_headings

    def _mark_collisions(self, pose: torch.Tensor, collided: torch.Tensor) -> None:
        """Cells just ahead of a robot whose last forward move was blocked: 3x3 cells one robot
        diameter ahead of its centre, treated as occupied from now on."""
        if not bool(collided.any()):
            return
        rows = collided.nonzero().squeeze(1)
        ahead = heading_vectors(self._heading_index(pose[rows]), self.params)
        cell = torch.floor(pose[rows, :2] + ahead * 2 * self.params.robot_radius_cells).long()
        height, width = self._blocked.shape[1:]
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r = (cell[:, 0] + dr).clamp(0, height - 1)
                c = (cell[:, 1] + dc).clamp(0, width - 1)
                self._blocked[rows, r, c] = True

    def _abandon(self, rows: torch.Tensor, goal: torch.Tensor) -> None:
        """Abandon the goal blocks ``goal [R]`` of ``rows [R]`` and their 8 neighbours: what is
        left of a frontier the robot faced from close by is out of its laser's sight."""
        height, width = self._abandoned.shape[1:]
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r = (goal // width + dr).clamp(0, height - 1)
                c = (goal % width + dc).clamp(0, width - 1)
                self._abandoned[rows, r, c] = True

    def _goal_centroid(
        self, frontier: torch.Tensor, goal: torch.Tensor, blocks_shape: torch.Size
    ) -> torch.Tensor:
        """``[R, 2]`` float32 mean cell centre of the frontier cells of each row's goal block,
        from ``frontier [R, H, W]`` bool and ``goal [R]`` flat block indices."""
        block = self.block
        origin = torch.stack([goal // blocks_shape[1], goal % blocks_shape[1]], dim=-1) * block
        cells = gather_windows(frontier.to(torch.uint8), origin, (block, block)) == 1
        offsets = torch.arange(block, device=goal.device, dtype=torch.float32) + 0.5
        weight = cells.to(torch.float32)
        count = weight.sum((1, 2)).clamp(min=1.0)
        row = (weight.sum(2) * offsets).sum(1) / count
        col = (weight.sum(1) * offsets).sum(1) / count
        return origin.to(torch.float32) + torch.stack([row, col], dim=-1)

    def _candidates(self, frontier: torch.Tensor) -> torch.Tensor:
        """``[B, h, w]`` bool blocks holding frontier cells of clusters (8-connected, exact) of at
        least ``min_cluster_cells`` cells (``frontier [B, H, W]`` bool), not abandoned."""
        flat, root = label_components(frontier)
        size = torch.bincount(root, minlength=root.numel())
        kept = torch.zeros(frontier.numel(), dtype=torch.bool, device=frontier.device)
        kept[flat] = size[root] >= self.min_cluster_cells
        return block_any(kept.view(frontier.shape), self.block) & ~self._abandoned

    def _act(self, belief: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
        """One step of the policy (module docstring): ``[B]`` int64 actions."""
        num = belief.shape[0]
        frontier = frontier_mask(belief)
        candidates = self._candidates(frontier)  # step 1
        robot_flat, robot_mask = self._robot_blocks(pose, candidates.shape[1:])
        traversable = traversable_blocks(belief, self.block, self.params.robot_radius_cells)
        traversable |= robot_mask
        goal = self._replan(belief, candidates, traversable, robot_mask)  # step 2
        action = torch.full((num,), TURN_LEFT, dtype=torch.int64, device=belief.device)
        rows = (goal >= 0).nonzero().squeeze(1)
        if rows.numel():
            action[rows], done = self._follow(  # steps 3 and 4
                rows,
                goal[rows],
                belief[rows],
                pose[rows],
                frontier[rows],
                traversable[rows],
                robot_mask[rows],
                robot_flat[rows],
            )
            if bool(done.any()):
                gone = rows[done]
                self._abandon(gone, goal[gone])
                goal[gone] = -1
        self._goal = goal
        return action

    def _robot_blocks(
        self, pose: torch.Tensor, blocks_shape: torch.Size
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The block under each robot: ``[B]`` int64 flat index and ``[B, h, w]`` bool mask."""
        num = pose.shape[0]
        robot_block = torch.floor(pose[:, :2] / self.block).long()
        robot_block[:, 0].clamp_(0, blocks_shape[0] - 1)
        robot_block[:, 1].clamp_(0, blocks_shape[1] - 1)
        robot_flat = robot_block[:, 0] * blocks_shape[1] + robot_block[:, 1]
        robot_mask = torch.zeros(num, blocks_shape.numel(), dtype=torch.bool, device=pose.device)
        robot_mask[torch.arange(num, device=pose.device), robot_flat] = True
        return robot_flat, robot_mask.view(num, *blocks_shape)

    def _replan(
        self,
        belief: torch.Tensor,
        candidates: torch.Tensor,
        traversable: torch.Tensor,
        robot_mask: torch.Tensor,
    ) -> torch.Tensor:
        """Step 2: ``[B]`` int64 goal blocks: the current goal while it is a candidate, else a
        new one from :meth:`_select` (-1: none reachable)."""
        num = belief.shape[0]
        goal = self._goal
        valid = (goal >= 0) & candidates.view(num, -1).gather(1, goal.clamp(min=0)[:, None])[:, 0]
        replan = (~valid).nonzero().squeeze(1)
        goal = torch.where(valid, goal, -1)
        if replan.numel():
            self._stuck[replan] = 0
            goal[replan] = self._select(
                belief[replan], candidates[replan], traversable[replan], robot_mask[replan]
            )
        return goal

    def _follow(
        self,
        rows: torch.Tensor,
        goal: torch.Tensor,
        belief: torch.Tensor,
        pose: torch.Tensor,
        frontier: torch.Tensor,
        traversable: torch.Tensor,
        robot_mask: torch.Tensor,
        robot_flat: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Steps 3 and 4 for the rows ``rows [R]`` that have a goal ``goal [R]`` (the other
        arguments cut to those rows): ``[R]`` int64 actions, and ``[R]`` bool rows whose goal is
        reached (no move gets closer, and it is faced) and is to be abandoned."""
        blocks_shape = traversable.shape[1:]
        sources = torch.zeros(
            rows.numel(), blocks_shape.numel(), dtype=torch.bool, device=rows.device
        )
        sources[torch.arange(rows.numel(), device=rows.device), goal] = True
        sources = sources.view(-1, *blocks_shape)
        extra = math.ceil(self.params.forward_cells / self.block) + 2
        distance = wavefront(sources, traversable, stop_at=robot_mask, extra_sweeps=extra)
        to_goal = self._goal_centroid(frontier, goal, blocks_shape) - pose[:, :2]
        far = to_goal.norm(dim=1) > self.params.laser_range_cells
        steer, moves = self._steer(rows, belief, pose, distance, robot_flat, far)
        # 4. reached (or stuck for good): face the goal's frontier cells, then abandon them
        # if they are still there
        bearing = torch.atan2(-to_goal[:, 0], to_goal[:, 1])
        error = torch.remainder(bearing - pose[:, 2] + math.pi, 2 * math.pi) - math.pi
        faced = error.abs() <= self.face_rad
        face = torch.where(error > 0, TURN_LEFT, TURN_RIGHT)
        action = torch.where(moves, steer, torch.where(faced, TURN_LEFT, face))
        return action, ~moves & faced

    def _steer(
        self,
        rows: torch.Tensor,
        belief: torch.Tensor,
        pose: torch.Tensor,
        distance: torch.Tensor,
        robot_flat: torch.Tensor,
        far: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Step 3 down the goal's wavefront ``distance [R, h, w]``: ``[R]`` int64 action towards
        the best heading, and ``[R]`` bool whether to take it (a move gets closer, or an escape
        move while the goal is ``far [R]``; escapes are counted in ``_stuck``)."""
        params = self.params
        here = distance.view(rows.numel(), -1).gather(1, robot_flat[:, None])[:, 0]
        landing = self._landing_distance(belief, pose, distance)  # [R, K]
        heading = self._heading_index(pose)
        turns = (self._headings.to(rows.device) - heading[:, None]) % params.num_headings
        turn_size = torch.minimum(turns, params.num_headings - turns)
        # steps to the goal: the turns, then the forward moves left from the landing block
        blocks_per_move = params.forward_cells / self.block
        free = torch.isfinite(landing)
        progress = landing < here[:, None] - 0.5
        cost = torch.where(progress, turn_size + landing / blocks_per_move, math.inf)
        # stuck far from the goal (the 1 m moves do not fit the path from here): the free
        # move whose landing is closest, a limited number of times per goal
        escape = torch.where(free, turn_size + landing / blocks_per_move, math.inf)
        improves = progress.any(1)
        escapes = ~improves & far & free.any(1) & (self._stuck[rows] < self.max_escapes)
        self._stuck[rows] += escapes.to(self._stuck.dtype)
        best = torch.where(improves, cost.argmin(1), escape.argmin(1))
        best_turn = turns.gather(1, best[:, None])[:, 0]
        steer = torch.where(
            best_turn == 0,
            FORWARD,
            torch.where(best_turn <= params.num_headings // 2, TURN_LEFT, TURN_RIGHT),
        )
        return steer, improves | escapes

    def _select(
        self,
        belief: torch.Tensor,
        candidates: torch.Tensor,
        traversable: torch.Tensor,
        robot_mask: torch.Tensor,
    ) -> torch.Tensor:
        """``[R]`` int64 flat goal block of each re-planning row (-1: no reachable candidate)."""
        distance = wavefront(robot_mask, traversable, stop_at=self._stop_selection(candidates))
        length_m = goal_distance(distance) * (self.block * self.params.cell_size_m)
        score = self.goal_scores(belief, length_m, candidates)
        score = torch.where(candidates & torch.isfinite(length_m), score, -math.inf)
        flat = score.flatten(1)
        best = flat.argmax(1)
        found = torch.isfinite(flat.gather(1, best[:, None])[:, 0])
        return torch.where(found, best, -1)

    def _stop_selection(self, candidates: torch.Tensor) -> torch.Tensor | None:
        """Where the selection wavefront may stop (None: it runs until it settles)."""
        return None

    def _landing_distance(
        self, belief: torch.Tensor, pose: torch.Tensor, distance: torch.Tensor
    ) -> torch.Tensor:
        """Distance to the goal of the block each heading's forward move lands in.

        Args:
            belief: ``[R, H, W]`` uint8; pose ``[R, 3]``; distance ``[R, h, w]`` float32.

        Returns:
            ``[R, K]`` float32 (``K`` headings), ``inf`` where the move would leave known free
            cells at any of its sub-steps (the env's collision check on the known map).
        """
        num, height, width = belief.shape
        device = belief.device
        params = self.params
        heading = self._headings.to(device)
        step = heading_vectors(heading, params) * params.forward_cells  # [K, 2]
        fractions = self._fractions.to(device)
        sub = pose[:, None, None, :2] + fractions[None, None, :, None] * step[None, :, None, :]
        cell = torch.floor(sub).long()[..., None, :] + self._disc.to(device)  # [R, K, S, D, 2]
        inside = (
            (cell[..., 0] >= 0)
            & (cell[..., 0] < height)
            & (cell[..., 1] >= 0)
            & (cell[..., 1] < width)
        )
        flat = cell[..., 0].clamp(0, height - 1) * width + cell[..., 1].clamp(0, width - 1)
        values = belief.view(num, -1).gather(1, flat.view(num, -1)).view(flat.shape)
        free = ((values == FREE) & inside).flatten(2).all(2)  # [R, K]
        land = torch.floor(sub[:, :, -1] / self.block).long()  # [R, K, 2]
        land[..., 0].clamp_(0, distance.shape[1] - 1)
        land[..., 1].clamp_(0, distance.shape[2] - 1)
        land_flat = land[..., 0] * distance.shape[2] + land[..., 1]
        landing = distance.view(num, -1).gather(1, land_flat)
        return torch.where(free, landing, math.inf)


class NearestFrontierPolicy(FrontierPolicy):
    """Yamauchi's frontier exploration: the goal is the frontier block with the shortest path
    from the robot (among clusters of at least ``min_cluster_cells`` cells)."""

    def goal_scores(
        self, belief: torch.Tensor, length_m: torch.Tensor, candidates: torch.Tensor
    ) -> torch.Tensor:
        return -length_m

    def _stop_selection(self, candidates: torch.Tensor) -> torch.Tensor:
        # a few sweeps past the first frontier reached settle the diagonal shortcuts
        return F.max_pool2d(candidates[:, None].float(), 3, 1, 1)[:, 0] > 0


class InfoGainFrontierPolicy(FrontierPolicy):
    """Frontier exploration with the reference paper's objective, equation 1: the goal maximises
    ``I(x) - lambda_ L(x)``, ``I`` the unknown area (m^2) within laser range of the frontier
    block ``x`` (what a full turn of the laser there could reveal, counted on blocks), ``L`` the
    path length to it (m).

    Args:
        params: as :class:`FrontierPolicy`.
        settings: :class:`GreedyInfoGainSettings` (None: the defaults).
    """

    def __init__(self, params: SimParams, settings: GreedyInfoGainSettings | None = None) -> None:
        settings = GreedyInfoGainSettings() if settings is None else settings
        super().__init__(params, settings)
        self.lambda_ = settings.lambda_
        radius = params.laser_range_cells / self.block
        reach = math.floor(radius)
        d = torch.arange(-reach, reach + 1, dtype=torch.float32)
        self._kernel = ((d[:, None] ** 2 + d[None, :] ** 2) <= radius**2).float()[None, None]

    def information_gain(self, belief: torch.Tensor) -> torch.Tensor:
        """``I(x)``: unknown area (m^2) within laser range of each block centre,
        ``[R, H, W]`` uint8 -> ``[R, h, w]`` float32."""
        unknown = block_counts(belief == UNKNOWN, self.block).to(torch.float32)[:, None]
        kernel = self._kernel.to(belief.device)
        seen = F.conv2d(unknown, kernel, padding=kernel.shape[-1] // 2)[:, 0]
        return seen * self.params.cell_area_m2

    def goal_scores(
        self, belief: torch.Tensor, length_m: torch.Tensor, candidates: torch.Tensor
    ) -> torch.Tensor:
        return self.information_gain(belief) - self.lambda_ * length_m  # eq. 1
