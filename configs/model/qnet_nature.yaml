# Nature DQN's 8x8 / 4 first convolution (the shipped dqn_houseexpo policy has it).
# Select it with `model=qnet_nature`.
defaults:
  - qnet
  - _self_

kernels: [8, 4, 3]
