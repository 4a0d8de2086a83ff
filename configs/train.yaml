# python train.py [group=option] [key=value ...]   (Hydra, version_base 1.3)
# Defaults: Double DQN with proportional prioritized replay on procedural maps, CPU, ~20 min
# on a 2-core machine (600k frames, 14k gradient steps).
defaults:
  - env: procedural
  - model: qnet
  - collector: sync
  - buffer: prioritized
  - loss: double_dqn
  - optim: adam
  - logger: csv
  - _self_

seed: 0
threads: 2                  # torch.set_num_threads
total_frames: 600_000       # env steps collected (all robots)
init_random_frames: 10_240  # no learning before; uniform random actions (eps_init with model.action_mask)
updates_per_batch: 24       # gradient steps per collected batch of 1024 frames (replay ratio)
exploration:
  eps_init: 1.0
  eps_end: 0.05
  annealing_frames: 200_000
eval:
  interval_frames: 50_000   # greedy evaluation on held-out maps every this many frames
  num_envs: 32
checkpoint:
  dir: ${hydra:runtime.output_dir}/checkpoints
  interval_frames: 50_000
resume: null                # path of a checkpoint to continue from
hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
