"""``GridExplorerEnv``: a batched TorchRL environment of robots exploring 2D floor plans.

The env is a thin stateful shell over the pure kernels of :mod:`explore.sim`: it owns the padded
world and belief grids of its ``B`` robots, their poses and counters, and the specs; a step is a
fixed sequence of batched kernel calls with no Python loop over the batch.
"""

import secrets
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from explore.contract import (
    ACTION_MASK_KEY,
    BELIEF_KEY,
    COLLIDED_KEY,
    COVERAGE_KEY,
    FORWARD,
    FREE,
    LOCAL_MAP_KEY,
    MAP_INDEX_KEY,
    NUM_ACTIONS,
    OCCUPIED,
    POSE_KEY,
    START_MAP_KEY,
    START_SEED_KEY,
    UNKNOWN,
)
from explore.maps import MapSet
from explore.sim import fused_step as fused
from explore.sim.belief import scan
from explore.sim.belief_views import BeliefViews
from explore.sim.egocentric import crop_offsets, egocentric_crop
from explore.sim.geometry import disc_offsets
from explore.sim.grid import cell_of, flat_offsets, locate_windows
from explore.sim.kernels import numba_serves, over_rows
from explore.sim.motion import forward_known_blocked, move
from explore.sim.params import SimParams
from explore.sim.raycast import laser_tables, visible_cells
from explore.sim.render import render_frame
from explore.sim.spawn import draw_starts


class GridExplorerEnv(EnvBase):
    """Robots mapping unknown floor plans with a 2D laser; one map per batch row.

    Args:
        maps: the :class:`~explore.maps.MapSet` episodes draw their maps from; its cell size and
            robot radius must match ``params``.
        batch_size: number of robots ``B`` (an int or a one-element sequence).
        params: simulator parameters (default: the ``houseexpo`` preset).
        device: where state and kernels live.
        seed: seed of the env's generator (maps and starts drawn at reset).
        kernel: ``"torch"`` steps with the batched torch kernels of :mod:`explore.sim` (any
            device; the reference), ``"numba"`` with the fused CPU kernel of
            :mod:`explore.sim.fused_step` (bit-identical outputs, several times faster on CPU),
            ``"auto"`` (default) the fused kernel on CPU, torch on other devices.

    Observations (see :mod:`explore.contract`): ``belief [B, H, W]`` uint8 over the map canvas,
    ``pose [B, 3]``, ``local_map [B, 1, C, C]``, ``coverage [B, 1]``, ``collided [B, 1]``,
    ``map_index [B, 1]`` (which map of ``maps`` each row explores) and ``action_mask [B, 3]``
    (forward masked when the belief shows it would collide). Reward: newly known area in
    m^2. ``terminated`` when coverage reaches ``params.coverage_threshold`` (never if it is
    None); the env never truncates (add ``StepCounter`` for a step budget).

    Reset: rows flagged by ``"_reset"`` (all rows if absent) start a new episode on a fresh map
    drawn from ``maps``. A reset tensordict may carry ``start_map [B, 1]`` and ``start_seed
    [B, 1]`` (-1 draws at random), or :meth:`request_starts` sets them through wrappers, to
    choose the map and the start; the start pose is a pure function of (map index, start seed),
    so an evaluation can replay the same starts.

    ``belief`` is read-only. The torch kernel returns a copy each step. The fused kernel returns
    a view of a buffer the env keeps equal to its belief (:mod:`explore.sim.belief_views`):
    no copy at all where nobody keeps the belief past the next step (a pipeline that drops it,
    as :func:`explore.pipeline.make_env` does), a replay of the changed cells where the last
    few are kept (``step_and_maybe_reset`` loops), and a full copy per step only where every
    belief is kept (``rollout()``). Either way every tensor handed out keeps the belief of its
    own step for as long as anyone holds it.
    """

    def __init__(
        self,
        maps: MapSet,
        batch_size: int | Sequence[int] = 1,
        params: SimParams | None = None,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        kernel: str = "auto",
    ) -> None:
        params = params or SimParams()
        if abs(maps.cell_size_m - params.cell_size_m) > 1e-9:
            raise ValueError(
                f"map cell size {maps.cell_size_m} m does not match SimParams.cells_per_m="
                f"{params.cells_per_m} (cell size {params.cell_size_m} m)"
            )
        if abs(maps.robot_radius_m - params.robot_radius_m) > 1e-9:
            raise ValueError(
                f"maps were prepared for robot radius {maps.robot_radius_m} m, "
                f"SimParams.robot_radius_m={params.robot_radius_m}"
            )
        if isinstance(batch_size, int):
            batch_size = (batch_size,)
        if len(batch_size) != 1 or batch_size[0] < 1:
            raise ValueError(f"batch_size must be one positive int, got {tuple(batch_size)}")
        super().__init__(batch_size=torch.Size(batch_size), device=device)
        kernel = "numba" if numba_serves(kernel, self.device) else "torch"
        self.kernel = kernel
        self.params = params
        self.maps = maps.to(self.device)
        num = batch_size[0]
        height, width = maps.height, maps.width
        margin = params.margin_cells
        self.margin = margin
        self.grid_shape = (height + 2 * margin, -(-(width + 2 * margin) // 8) * 8)
        dev = self.device
        self._world = torch.full((num, *self.grid_shape), OCCUPIED, dtype=torch.uint8, device=dev)
        self._belief = torch.zeros_like(self._world)
        self._position = torch.zeros(num, 2, device=dev)
        self._heading = torch.zeros(num, dtype=torch.int64, device=dev)
        self._map_index = torch.zeros(num, dtype=torch.int64, device=dev)
        self._known_free = torch.zeros(num, dtype=torch.int64, device=dev)
        self._component_free = torch.ones(num, dtype=torch.int64, device=dev)
        self._collided = torch.zeros(num, dtype=torch.bool, device=dev)
        crop = params.crop_cells
        self._local_map = torch.zeros(num, 1, crop, crop, dtype=torch.uint8, device=dev)
        self._laser = laser_tables(params, dev)
        radius = params.window_radius_cells
        window_width = locate_windows(torch.zeros(1, 2, dtype=torch.int64), (1, 8), radius).width
        self._laser_cells = flat_offsets(self._laser.cell_offsets, window_width)
        self._crop = flat_offsets(crop_offsets(params, dev), window_width).flatten(1)
        disc = torch.as_tensor(disc_offsets(params.robot_radius_cells), device=dev)
        self._disc = flat_offsets(disc, self.grid_shape[1])
        self._scanned = torch.arange(num, device=dev)  # rows of the latest scan
        self._generator = torch.Generator()
        self._requested: tuple[torch.Tensor, torch.Tensor] | None = None
        if kernel == "numba":
            self._init_fused(num, height, width)
        self._make_specs(num, height, width)
        self.set_seed(seed)

    def _init_fused(self, num: int, height: int, width: int) -> None:
        """State of the fused kernel beyond the torch path's: its tables, the belief views,
        each row's known-cell box and loaded map, and the latest outputs."""
        self._tables = fused.fused_tables(
            self.params, self.grid_shape, (height, width), self.margin
        )
        self._views = BeliefViews((num, height, width))
        self._box = fused.empty_box(num)
        self._loaded = np.full(num, -1, dtype=np.int64)
        self._all_rows = np.arange(num, dtype=np.int64)
        # cells each row revealed in the latest call, read by the belief views right after
        self._new_cells = np.empty((num, self._tables.cell_flat.shape[0]), dtype=np.int32)
        self._last = self._fused_outputs(None)  # before any reset: zeros

    def _make_specs(self, num: int, height: int, width: int) -> None:
        crop = self.params.crop_cells
        uint8 = torch.uint8
        self.observation_spec = Composite(
            {
                # three categories (unknown / free / occupied), not a box: a box keeps low and
                # high tensors of the whole shape, and each spec clone TorchRL makes copies and
                # compares them (minutes for a [1000, 320, 320] belief)
                BELIEF_KEY: Categorical(3, (num, height, width), dtype=uint8, device=self.device),
                LOCAL_MAP_KEY: Categorical(
                    3, (num, 1, crop, crop), dtype=uint8, device=self.device
                ),
                POSE_KEY: Unbounded((num, 3), dtype=torch.float32, device=self.device),
                COVERAGE_KEY: Bounded(0.0, 1.0, (num, 1), dtype=torch.float32, device=self.device),
                COLLIDED_KEY: Categorical(2, (num, 1), dtype=torch.bool, device=self.device),
                ACTION_MASK_KEY: Binary(
                    NUM_ACTIONS, (num, NUM_ACTIONS), device=self.device, dtype=torch.bool
                ),
                MAP_INDEX_KEY: Bounded(
                    0, len(self.maps) - 1, (num, 1), dtype=torch.int64, device=self.device
                ),
            },
            shape=(num,),
            device=self.device,
        )
        self.action_spec = Categorical(NUM_ACTIONS, (num,), dtype=torch.int64, device=self.device)
        self.reward_spec = Unbounded((num, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, (num, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(num,)
        )

    def _set_seed(self, seed: int | None) -> None:
        """Seed the env's own generator (None: fresh entropy; torch's global RNG is untouched)."""
        self._generator.manual_seed(int(seed) if seed is not None else secrets.randbits(31))

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        num = self.batch_size[0]
        rows = torch.arange(num, device=self.device)
        if tensordict is not None and "_reset" in tensordict.keys():
            rows = rows[tensordict.get("_reset").reshape(num)]
        map_index = self._reset_value(tensordict, START_MAP_KEY, rows, len(self.maps))
        start_seed = self._reset_value(tensordict, START_SEED_KEY, rows, 2**31 - 1)
        if map_index.numel() and map_index.max() >= len(self.maps):
            raise IndexError(f"{START_MAP_KEY} must be in [-1, {len(self.maps)}), got {map_index}")
        self._requested = None
        if self.kernel == "numba":
            out = self._fused_reset(rows, map_index, start_seed)
        else:
            self._fill_grids(rows, map_index)
            self._start_episodes(rows, map_index, start_seed)
            _, crop = self._sense(rows if rows.numel() < num else None)
            out = self._observation(crop, reward=None)
        # An episode whose first scan already reaches the threshold ends at its first step:
        # TorchRL requires a reset to leave every row not done.
        for key in ("done", "terminated"):
            out[key].zero_()
        return out

    def request_starts(self, start_map: torch.Tensor, start_seed: torch.Tensor) -> None:
        """Choose the map and start seed of each row's next reset (``[B]`` int64 each; -1 draws
        at random). Requests are used up by that reset.

        This is how an evaluation fixes maps and starts through wrappers such as
        ``TransformedEnv``, which pass only declared keys on to ``_reset``; with the bare env,
        ``start_map`` / ``start_seed`` entries of the reset tensordict do the same.
        """
        num = self.batch_size[0]
        self._requested = (
            start_map.reshape(num).to(self.device, torch.int64),
            start_seed.reshape(num).to(self.device, torch.int64),
        )

    def _reset_value(
        self, tensordict: TensorDictBase | None, key: str, rows: torch.Tensor, high: int
    ) -> torch.Tensor:
        """The requested ``key`` of each reset row, or a draw in ``[0, high)`` where it is -1."""
        draw = torch.randint(high, (rows.numel(),), generator=self._generator).to(self.device)
        if tensordict is not None and key in tensordict.keys():
            requested = tensordict.get(key).reshape(-1).to(self.device, torch.int64)
        elif self._requested is not None:
            requested = self._requested[(START_MAP_KEY, START_SEED_KEY).index(key)]
        else:
            return draw
        requested = requested[rows]
        if requested.numel() and requested.min() < -1:
            raise IndexError(f"{key} must be >= -1, got {requested}")
        return torch.where(requested >= 0, requested, draw)

    def _fill_grids(self, rows: torch.Tensor, map_index: torch.Tensor) -> None:
        """Torch path: the worlds of ``rows`` from their maps, their beliefs all unknown."""
        margin = self.margin
        height, width = self.maps.height, self.maps.width
        self._world[rows] = OCCUPIED
        self._world[rows, margin : margin + height, margin : margin + width] = (
            self.maps.occupancy_of(map_index)
        )
        self._belief[rows] = UNKNOWN

    def _start_episodes(
        self, rows: torch.Tensor, map_index: torch.Tensor, start_seed: torch.Tensor
    ) -> None:
        """Start poses and counters of ``rows`` (in place)."""
        maps, margin = self.maps, self.margin
        width = maps.width
        start, heading = draw_starts(
            map_index, start_seed, maps.spawn_bits, maps.spawn_row_ends, self.params.num_headings
        )
        cell = torch.stack([start // width, start % width], dim=-1) + margin
        self._position[rows] = cell.to(torch.float32) + 0.5
        self._heading[rows] = heading
        self._map_index[rows] = map_index
        self._component_free[rows] = maps.component_free_cells[map_index]
        self._known_free[rows] = 0
        self._collided[rows] = False

    def _sense(self, rows: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Scan with the lasers of ``rows`` (default: every robot), update their beliefs and cut
        the egocentric crops of every robot.

        Returns:
            newly known cells ``[R]`` int64 of the scanned rows and the crops
            ``[B, 1, C, C]`` uint8 (rows not scanned keep their last crop).
        """
        scanned = rows if rows is not None else torch.arange(self.batch_size[0], device=self.device)
        windows = locate_windows(
            cell_of(self._position[scanned]),
            self.grid_shape,
            self.params.window_radius_cells,
            grid_index=scanned,
        )
        world, belief = windows.cut(self._world), windows.cut(self._belief)
        heading = self._heading[scanned]
        newly_known, newly_free, _ = scan(
            world.view(-1), belief.view(-1), windows.base, heading, self._laser, self._laser_cells
        )
        windows.paste(self._belief, belief)
        self._known_free[scanned] += newly_free
        self._scanned = scanned
        crop = egocentric_crop(belief.view(-1), windows.base, heading, self._crop)
        if rows is None:
            self._local_map = crop
        else:
            self._local_map = self._local_map.clone()
            self._local_map[rows] = crop
        return newly_known, self._local_map

    # ------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(-1).to(torch.int64)
        if self.kernel == "numba":
            return self._fused_step(action)
        self._position, self._heading, self._collided = self._moved(action)
        newly_known, crop = self._sense()
        reward = newly_known.to(torch.float32) * self.params.cell_area_m2
        return self._observation(crop, reward)

    def _moved(self, action: torch.Tensor):
        """Every robot's ``(position, heading, collided)`` after ``action`` ``[B]`` (the torch
        kernel's motion, with the env's collision sub-steps)."""
        return move(
            self._world.view(-1),
            self._position,
            self._heading,
            action,
            self._disc,
            self.grid_shape,
            self.params,
        )

    def advance(self, action: torch.Tensor, rows: torch.Tensor) -> TensorDictBase:
        """One simulator step of only the robots ``rows``; the others stay as they are.

        This is the step of a caller that drives the robots itself and lets rows wait (a
        goal-level env whose rows reach their goals at different steps); it bypasses
        :meth:`step`'s TorchRL bookkeeping and returns what :meth:`_step` returns, for every row.

        Args:
            action: ``[B]`` int64 actions (read only in ``rows``).
            rows: ``[R]`` int64 distinct batch rows to step.

        Returns:
            the step's observations, ``reward [B, 1]`` (0 outside ``rows``) and done flags;
            rows outside ``rows`` report their latest observations unchanged.
        """
        num = self.batch_size[0]
        action = action.reshape(-1).to(self.device, torch.int64)
        rows = rows.reshape(-1).to(self.device, torch.int64)
        if action.shape[0] != num:
            raise ValueError(f"advance: action must have shape [{num}], got {list(action.shape)}")
        stepped = torch.zeros(num, dtype=torch.bool, device=self.device)
        if rows.numel() and (rows.min() < 0 or rows.max() >= num):
            raise IndexError(f"advance: rows must be in [0, {num}), got {rows.tolist()}")
        stepped[rows] = True
        if int(stepped.sum()) != rows.numel():
            raise ValueError(f"advance: rows must be distinct, got {rows.tolist()}")
        if self.kernel == "numba":
            rows_np = rows.cpu().numpy()
            out = self._fused_outputs(rows_np)
            self._fused_run(rows_np, out, action=action.contiguous().cpu().numpy())
            return self._fused_tensordict(out, reward=True)
        position, heading, collided = self._moved(action)
        self._position = torch.where(stepped[:, None], position, self._position)
        self._heading = torch.where(stepped, heading, self._heading)
        self._collided = torch.where(stepped, collided, self._collided)
        reward = torch.zeros(num, dtype=torch.float32, device=self.device)
        if rows.numel() == 0:  # nothing scans: the latest crops stand
            return self._observation(self._local_map, reward)
        newly_known, crop = self._sense(rows)
        reward[rows] = newly_known.to(torch.float32) * self.params.cell_area_m2
        return self._observation(crop, reward)

    def _canvas(self, grids: torch.Tensor) -> torch.Tensor:
        """``[B, Hp, Wp]`` padded grids -> ``[B, H, W]`` view over the map canvas."""
        height, width = self.maps.height, self.maps.width
        return grids[:, self.margin : self.margin + height, self.margin : self.margin + width]

    def _coverage(self) -> torch.Tensor:
        return self._known_free.to(torch.float32) / self._component_free.to(torch.float32)

    def _observation(self, crop: torch.Tensor, reward: torch.Tensor | None) -> TensorDictBase:
        num = self.batch_size[0]
        coverage = self._coverage()
        threshold = self.params.coverage_threshold
        terminated = (coverage >= (threshold if threshold is not None else torch.inf))[:, None]
        heading_rad = self._heading.to(torch.float32) * self.params.turn_rad
        action_mask = torch.ones(num, NUM_ACTIONS, dtype=torch.bool, device=self.device)
        action_mask[:, FORWARD] = ~forward_known_blocked(
            self._belief.view(-1),
            self._position,
            self._heading,
            self._disc,
            self.grid_shape,
            self.params,
        )
        out = {
            BELIEF_KEY: self._canvas(self._belief).clone(),
            ACTION_MASK_KEY: action_mask,
            LOCAL_MAP_KEY: crop,
            POSE_KEY: torch.cat([self._position - self.margin, heading_rad[:, None]], dim=-1),
            COVERAGE_KEY: coverage[:, None],
            COLLIDED_KEY: self._collided[:, None].clone(),
            MAP_INDEX_KEY: self._map_index[:, None].clone(),
            "terminated": terminated,
            "truncated": torch.zeros_like(terminated),
            "done": terminated.clone(),
        }
        if reward is not None:
            out["reward"] = reward[:, None]
        return TensorDict(out, batch_size=(num,), device=self.device)

    # ------------------------------------------------------------ fused kernel
    def _fused_outputs(self, rows: np.ndarray | None):
        """Fresh output arrays for :func:`~explore.sim.fused_step.fused_step`. For a partial
        reset (``rows`` given) the observations start as copies of the latest ones, and the
        kernel overwrites those of ``rows``."""
        num, crop = self.batch_size[0], self.params.crop_cells
        out = fused.StepOutputs(
            local_map=np.zeros((num, 1, crop, crop), dtype=np.uint8),
            action_mask=np.zeros((num, NUM_ACTIONS), dtype=np.bool_),
            pose=np.zeros((num, 3), dtype=np.float32),
            reward=np.zeros((num, 1), dtype=np.float32),
            coverage=np.zeros((num, 1), dtype=np.float32),
            collided=np.zeros((num, 1), dtype=np.bool_),
            terminated=np.zeros((num, 1), dtype=np.bool_),
            new_cells=self._new_cells,
            new_count=np.zeros(num, dtype=np.int64),
        )
        if rows is not None:
            for name in ("local_map", "action_mask", "pose", "coverage", "collided", "terminated"):
                np.copyto(getattr(out, name), getattr(self._last, name))
        return out

    def _fused_run(
        self,
        rows: np.ndarray,
        out,
        action: np.ndarray | None = None,
        start: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> None:
        """Run the fused kernel on ``rows``: a step with ``action`` ``[B]``, or the first scan of
        new episodes on maps and start seeds ``start`` (``[R]`` each); then record the write in
        the belief views."""
        observed = self._views.target()
        cleared_rows, cleared = rows[:0], np.zeros((0, 4), dtype=np.int64)
        if start is not None:
            map_index, start_seed = start
            cleared_rows = rows
            cleared = fused.start_rows(
                self._world.numpy(),
                self._belief.numpy(),
                observed,
                self._box,
                self._loaded,
                rows,
                map_index.numpy(),
                self.maps.occupancy_bits.numpy(),
                self.margin,
            )
            self._start_episodes(torch.from_numpy(rows), map_index, start_seed)
        state = fused.FusedState(
            world=self._world.numpy(),
            belief=self._belief.numpy(),
            observed=observed,
            position=self._position.numpy(),
            heading=self._heading.numpy(),
            known_free=self._known_free.numpy(),
            component_free=self._component_free.numpy(),
            box=self._box,
        )
        actions = self._all_rows if action is None else action  # read only when stepping
        moving = action is not None
        over_rows(
            rows.shape[0],
            lambda part: fused.fused_step(state, actions, rows[part], moving, self._tables, out),
        )
        self._views.commit(cleared_rows, cleared, out.new_cells, out.new_count, rows)
        self._last = out
        self._scanned = torch.from_numpy(rows)

    def _fused_reset(
        self, rows: torch.Tensor, map_index: torch.Tensor, start_seed: torch.Tensor
    ) -> TensorDictBase:
        rows_np = rows.numpy()
        full = rows_np.shape[0] == self.batch_size[0]
        out = self._fused_outputs(None if full else rows_np)
        self._fused_run(rows_np, out, start=(map_index, start_seed))
        return self._fused_tensordict(out, reward=False)

    def _fused_step(self, action: torch.Tensor) -> TensorDictBase:
        out = self._fused_outputs(None)
        self._fused_run(self._all_rows, out, action=action.contiguous().numpy())
        return self._fused_tensordict(out, reward=True)

    def _fused_tensordict(self, out, reward: bool) -> TensorDictBase:
        num = self.batch_size[0]
        terminated = torch.from_numpy(out.terminated)
        td = {
            BELIEF_KEY: self._views.view(),
            ACTION_MASK_KEY: torch.from_numpy(out.action_mask),
            LOCAL_MAP_KEY: torch.from_numpy(out.local_map),
            POSE_KEY: torch.from_numpy(out.pose),
            COVERAGE_KEY: torch.from_numpy(out.coverage),
            COLLIDED_KEY: torch.from_numpy(out.collided),
            MAP_INDEX_KEY: self._map_index[:, None].clone(),
            "terminated": terminated,
            "truncated": torch.zeros_like(terminated),
            "done": terminated.clone(),
        }
        if reward:
            td["reward"] = torch.from_numpy(out.reward)
        return TensorDict(td, batch_size=(num,), device=self.device)

    # ----------------------------------------------------------------- render
    def world(self) -> torch.Tensor:
        """``[B, H, W]`` uint8 true maps of the current episodes (over the map canvas)."""
        return self._canvas(self._world)

    def last_scan(self) -> torch.Tensor:
        """``[B, H, W]`` bool: the cells the latest laser scan revealed (or re-observed); rows
        that a partial reset did not touch show nothing. Cast again from the current poses
        with the torch kernels, which is what the scan saw: worlds do not change in an episode.
        """
        rows = self._scanned.to(self.device)
        windows = locate_windows(
            cell_of(self._position[rows]),
            self.grid_shape,
            self.params.window_radius_cells,
            grid_index=rows,
        )
        index = self._laser_cells[:, None] + windows.base[None, :]
        free = windows.cut(self._world).view(-1)[index] == FREE
        seen = visible_cells(free, self._heading[rows], self._laser)
        hits = torch.zeros(windows.shape, dtype=torch.bool, device=self.device).view(-1)
        hits[index] = seen
        grid = torch.zeros_like(self._world, dtype=torch.bool)
        windows.paste(grid.view(torch.uint8), hits.view(windows.shape).to(torch.uint8))
        return self._canvas(grid)

    def render(self, row: int = 0, frontier: torch.Tensor | None = None) -> np.ndarray:
        """``[h, w, 3]`` uint8 RGB picture of batch row ``row`` (its map's true size): world,
        belief, robot and the latest laser scan.

        Args:
            frontier: optional ``[H, W]`` bool frontier cells to draw.
        """
        margin = self.margin
        height, width = (int(x) for x in self.maps.sizes[self._map_index[row]])
        window = (slice(margin, margin + height), slice(margin, margin + width))
        pose = torch.cat(
            [self._position[row] - margin, self._heading[row : row + 1] * self.params.turn_rad]
        )
        return render_frame(
            self._world[row][window],
            self._belief[row][window],
            pose,
            laser=self.last_scan()[row][:height, :width],
            frontier=None if frontier is None else frontier[:height, :width],
            robot_radius_cells=self.params.robot_radius_cells,
        )
