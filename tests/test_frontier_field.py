"""FrontierFieldTransform: the egocentric way to the nearest frontier."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

from explore.contract import FORWARD, FREE, OCCUPIED, UNKNOWN
from explore.envs import GridExplorerEnv
from explore.maps.procedural import procedural_mapset
from explore.sim.frontier import update_radius_for
from explore.sim.params import SimParams
from explore.transforms import FrontierFieldTransform, RewardTermsSum
from explore.transforms.field_torch import (
    FIELD_CLOSER,
    FIELD_FRONTIER,
    FIELD_PATH,
    FIELD_REACHABLE,
    frontier_field,
)

PARAMS = SimParams()
CENTRE = PARAMS.crop_cells // 2
NORTH = math.pi / 2  # facing row 0: crop row 0 is north, crop column 63 is east


def house_with_a_door(door_east: bool) -> torch.Tensor:
    """96 x 96 known free cells; unknown above row 16; a wall along row 48 with one door
    (16 cells = 1 m) at the east or the west end."""
    belief = torch.full((1, 96, 96), FREE, dtype=torch.uint8)
    belief[0, :16] = UNKNOWN
    belief[0, 46:50] = OCCUPIED
    door = slice(80, 96) if door_east else slice(0, 16)
    belief[0, 46:50, door] = FREE
    return belief


def field_of(belief: torch.Tensor, row: float, col: float, heading: float) -> torch.Tensor:
    pose = torch.tensor([[row, col, heading]])
    td = TensorDict(belief=belief, pose=pose, batch_size=[1])
    return FrontierFieldTransform(PARAMS)(td)["frontier_field"][0, 0]


@pytest.mark.parametrize("door_east", [True, False])
def test_field_leads_through_the_door_not_through_the_wall(door_east):
    """The frontier is straight north behind a wall: a step towards the door shortens the way
    there, a step away from the door does not, whichever side the door is on."""
    image = field_of(house_with_a_door(door_east), 72.5, 48.5, NORTH)
    towards, away = (CENTRE + 16, CENTRE - 16) if door_east else (CENTRE - 16, CENTRE + 16)
    assert image[CENTRE, towards] in (FIELD_CLOSER, FIELD_PATH)
    path_cols = (image == FIELD_PATH).nonzero()[:, 1].float()
    assert len(path_cols) > 100  # the way leaves the crop: 4 x 4 pixel blocks, 10+ of them
    assert (path_cols.mean() - CENTRE) * (1 if door_east else -1) > 8  # it heads for the door
    assert image[CENTRE, away] in (0, FIELD_REACHABLE)
    assert image[CENTRE + 16, CENTRE] in (0, FIELD_REACHABLE)  # backwards (south) is never shorter
    assert image[CENTRE, CENTRE] == FIELD_PATH  # the way starts at the robot's own block


def test_frontier_blocks_are_marked_and_walls_read_zero():
    image = field_of(house_with_a_door(True), 40.5, 48.5, NORTH)  # north of the wall
    assert image[CENTRE - 24, CENTRE] == FIELD_FRONTIER  # row 16.5: free cells next to unknown ones
    assert image[CENTRE + 8, CENTRE - 16] == 0  # row 48.5: the wall, no path through it
    assert image[CENTRE - 8, CENTRE] == FIELD_PATH  # straight north


def test_no_frontier_no_field():
    belief = torch.full((1, 64, 64), FREE, dtype=torch.uint8)
    belief[0, [0, -1]] = OCCUPIED
    belief[0, :, [0, -1]] = OCCUPIED
    image = field_of(belief, 32.5, 32.5, 0.0)
    assert not image.any()


def test_field_turns_with_the_robot():
    """A quarter turn of the house and of the robot leaves the egocentric image unchanged."""
    belief = house_with_a_door(True)
    image = field_of(belief, 72.5, 40.5, NORTH)
    turned = torch.rot90(belief, 1, dims=(1, 2))  # (r, c) -> (95 - c, r)
    image_turned = field_of(turned, 96 - 40.5, 72.5, NORTH + math.pi / 2)
    assert torch.equal(image, image_turned)
    assert (image == FIELD_PATH).any()


def test_incremental_field_equals_full_recompute_along_an_episode_with_resets():
    maps = procedural_mapset(3, seed=5)
    transform = FrontierFieldTransform(PARAMS, update_radius_cells=update_radius_for(PARAMS))
    env = TransformedEnv(GridExplorerEnv(maps, batch_size=3, seed=2), transform)
    td = env.reset()
    generator = torch.Generator().manual_seed(0)
    for step in range(60):
        td["action"] = torch.randint(0, 3, (3,), generator=generator)
        if step % 25 == 24:  # a partial reset of row 1
            td["_reset"] = torch.tensor([[False], [True], [False]])
            td = env.reset(td)
        else:
            td = env.step(td)["next"]
        full = frontier_field(td["belief"], td["pose"], PARAMS)
        assert torch.equal(td["frontier_field"], full), f"step {step}"
    assert (td["frontier_field"] == FIELD_PATH).any() and (
        td["frontier_field"] == FIELD_CLOSER
    ).any()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(block=0), "block must be in"),
        (dict(block=4, min_frontier_cells=17), "min_frontier_cells must be in"),
        (dict(in_keys=("belief",)), "in_keys must be"),
    ],
)
def test_impossible_settings_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FrontierFieldTransform(PARAMS, **kwargs)


class WalkingEnv(EnvBase):
    """A fixed belief (the house with an east door) and a robot walking 1 m a step in one
    direction whatever the action; reward 1 a step."""

    def __init__(self, d_col: float):
        super().__init__(batch_size=torch.Size([1]))
        self.observation_spec = Composite(
            belief=Bounded(0, 2, (1, 96, 96), dtype=torch.uint8),
            pose=Unbounded((1, 3), dtype=torch.float32),
            shape=(1,),
        )
        self.action_spec = Categorical(3, (1,))
        self.reward_spec = Unbounded((1, 1))
        self.d_col = d_col
        self._pose = torch.tensor([[72.5, 48.5, NORTH]])

    def _observe(self) -> TensorDict:
        done = torch.zeros(1, 1, dtype=torch.bool)
        return TensorDict(
            belief=house_with_a_door(True),
            pose=self._pose.clone(),
            done=done,
            terminated=done.clone(),
            batch_size=[1],
        )

    def _reset(self, tensordict=None, **kwargs):
        self._pose = torch.tensor([[72.5, 48.5, NORTH]])
        return self._observe()

    def _step(self, tensordict):
        self._pose[0, 1] += self.d_col
        out = self._observe()
        out["reward"] = torch.ones(1, 1)
        return out

    def _set_seed(self, seed):
        pass


@pytest.mark.parametrize("d_col, sign", [(16.0, 1), (-16.0, -1), (0.0, 0)])
def test_progress_reward_is_the_shortening_of_the_way(d_col, sign):
    """Walking towards the door shortens the way to the frontier (by up to the 1 m step),
    walking away lengthens it, standing still (a turn) leaves it: the reward is 1 + 0.5 x that."""
    field = FrontierFieldTransform(PARAMS, progress_coef=0.5)
    env = TransformedEnv(WalkingEnv(d_col), Compose(field, RewardTermsSum(field.reward_terms)))
    check_env_specs(env)
    td = env.rollout(2)
    progress = td["next", "frontier_progress"]
    torch.testing.assert_close(td["next", "reward"], 1 + 0.5 * progress)
    if sign == 0:
        assert (progress == 0).all()
    else:
        assert (sign * progress > 0.25).all() and (progress.abs() <= 1.0).all()


def test_progress_reward_along_an_episode_turns_score_zero():
    maps = procedural_mapset(2, seed=3)
    transform = FrontierFieldTransform(
        PARAMS, update_radius_cells=update_radius_for(PARAMS), progress_coef=1.0
    )
    env = TransformedEnv(GridExplorerEnv(maps, batch_size=2, seed=1), transform)
    td = env.rollout(60, break_when_any_done=False)
    progress = td["next", "frontier_progress"]
    turned = td["action"] != FORWARD
    assert (progress[turned] == 0).all()
    assert (progress[~turned] > 0).any()
    assert (td["next", "reward"] >= 0).all()  # the env's newly known area, left alone
