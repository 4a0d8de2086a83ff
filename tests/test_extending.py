"""docs/extending.md's planner example works as written: one file's code plus one registry line
make a planner that builds by name, refuses a bad setting, and explores in the env."""

import re
from pathlib import Path

import pytest

from explore.envs import GridExplorerEnv
from explore.maps import procedural_mapset
from explore.registry import Registry
from explore.sim import SimParams

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"
BLOCKS = re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)


def test_the_planner_example_registers_builds_and_runs():
    namespace: dict = {}
    exec(compile(BLOCKS[0], str(PAGE), "exec"), namespace)
    planners = Registry("planner")
    namespace["PLANNERS"] = planners
    exec(compile(BLOCKS[1], str(PAGE), "exec"), namespace)
    params = SimParams()
    planner = planners.build("wall_follower", params, turn_every=2)
    env = GridExplorerEnv(procedural_mapset(2, seed=0), batch_size=2, params=params, seed=0)
    rollout = env.rollout(6, planner, break_when_any_done=False)
    assert rollout["action"][:, 1::2].eq(1).all() and rollout["action"][:, ::2].eq(0).all()
    with pytest.raises(ValueError, match="turn_every"):
        planners.build("wall_follower", params, turn_every=0)
