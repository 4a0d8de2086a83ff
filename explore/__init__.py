"""explore: robot exploration on 2D floor plans with TorchRL.

Importing the package registers the gymnasium env :data:`GYM_ENV_ID` by its entry-point strings,
so ``gymnasium.make(GYM_ENV_ID)`` and ``gymnasium.make_vec(GYM_ENV_ID, num_envs)`` work after
``import explore`` while importing a kernel
module (``import explore.sim``) loads torch and nothing heavier: TorchRL and the env classes
load only when the env is made.

It also sets ``OMP_WAIT_POLICY=PASSIVE`` unless the environment already sets it, before torch
is imported through explore: with OpenMP's default spin-waiting, torch's threads ran 4-9x
slower than one thread on a 2-core machine shared with another process (``python -m
explore.bench``, base env at B=256); passive waiting recovered the speed.
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import gymnasium  # noqa: E402  (after the OpenMP setting, which must precede torch)

GYM_ENV_ID = "explore/GridExplorer-v0"
"""The reference paper's training env behind the gymnasium API: ``gymnasium.make`` gives one
robot (:mod:`explore.envs.gym`), ``gymnasium.make_vec(..., vectorization_mode=
"vector_entry_point")`` many robots in one batched simulator (:mod:`explore.envs.gym_vector`)."""

if GYM_ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=GYM_ENV_ID,
        entry_point="explore.envs.gym:GridExplorerGymEnv",
        vector_entry_point="explore.envs.gym_vector:GridExplorerVectorEnv",
        max_episode_steps=200,
    )
