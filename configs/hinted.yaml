# The shipped policy's config (explore/policies/dqn_houseexpo.md), with the strong planner's hint:
#   python train.py --config-name hinted [key=value ...]
# HouseExpo's train split (without the validation list), the frontier field and its progress
# reward, the nearest_frontier planner's action as an observed channel and as the demonstration
# of DQfD's margin loss, and masked forward moves into known walls.
defaults:
  - train
  - override env: houseexpo
  - _self_

env:
  frontier_field:
    enabled: true
    progress_coef: 1.0
  planner_hint:
    enabled: true
    planner: nearest_frontier
model:
  action_mask: true
loss:
  demo_weight: 1.0
  demo_margin: 2.0
