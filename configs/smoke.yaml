# The whole pipeline in seconds (what the tests run): python train.py --config-name smoke
defaults:
  - train
  - _self_

total_frames: 2048
init_random_frames: 512
updates_per_batch: 2
env:
  num_maps: 8
  eval_num_maps: 4
  num_envs: 8
  max_steps: 40
collector:
  frames_per_batch: 256
buffer:
  capacity: 4096
  batch_size: 32
exploration:
  annealing_frames: 2048
eval:
  interval_frames: 1024
  num_envs: 4
checkpoint:
  interval_frames: 1024
